//! ONNX Runtime through `ort` (`load-dynamic`): library discovery, one process-wide
//! environment, and a [`OnnxSegmenter`] that checks a model's input/output contract once and
//! then runs NCHW float batches.
//!
//! Library discovery, in order: `ORT_DYLIB_PATH` (what `scripts/test.sh` exports); then
//! `.ort/onnxruntime/capi/libonnxruntime.so*` (what `scripts/setup.sh` installs from the
//! `onnxruntime==1.32.0` wheel) in the current directory or any ancestor, beside the
//! executable or any ancestor of it, and in the repository this crate was built from. The
//! library is loaded once per process; the first successful load wins.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use ort::session::builder::GraphOptimizationLevel;
use ort::session::Session;
use ort::value::{Tensor, ValueType};

use super::SegmentError;

/// Where the ONNX Runtime shared library was looked for, for error messages.
fn candidate_dirs() -> Vec<PathBuf> {
    let mut roots = Vec::new();
    if let Ok(cwd) = std::env::current_dir() {
        roots.extend(cwd.ancestors().map(Path::to_path_buf));
    }
    if let Ok(exe) = std::env::current_exe() {
        roots.extend(exe.ancestors().skip(1).map(Path::to_path_buf));
    }
    // The repository this crate was built in (host/..).
    roots.push(Path::new(env!("CARGO_MANIFEST_DIR")).join(".."));
    roots
        .into_iter()
        .map(|r| r.join(".ort").join("onnxruntime").join("capi"))
        .collect()
}

/// Finds `libonnxruntime.so*` (or the platform's equivalent): `ORT_DYLIB_PATH` first, then
/// `.ort/` as described in the module docs.
pub fn find_ort_library() -> Result<PathBuf, SegmentError> {
    if let Some(path) = std::env::var_os("ORT_DYLIB_PATH") {
        let path = PathBuf::from(path);
        if path.is_file() {
            return Ok(path);
        }
        return Err(SegmentError::OrtLibrary(format!(
            "ORT_DYLIB_PATH={} is not a file; run scripts/setup.sh (installs onnxruntime 1.32.0 into .ort/) or point ORT_DYLIB_PATH at libonnxruntime.so",
            path.display()
        )));
    }
    let dirs = candidate_dirs();
    for dir in &dirs {
        let Ok(entries) = std::fs::read_dir(dir) else {
            continue;
        };
        let mut libs: Vec<PathBuf> = entries
            .filter_map(Result::ok)
            .map(|e| e.path())
            .filter(|p| {
                p.file_name().and_then(|n| n.to_str()).is_some_and(|n| {
                    n.starts_with("libonnxruntime.so")
                        || n == "libonnxruntime.dylib"
                        || n == "onnxruntime.dll"
                })
            })
            .collect();
        libs.sort();
        // Prefer the fully versioned file (libonnxruntime.so.1.32.0) over symlinks.
        if let Some(lib) = libs.pop() {
            return Ok(lib);
        }
    }
    Err(SegmentError::OrtLibrary(format!(
        "ONNX Runtime library not found: set ORT_DYLIB_PATH or run scripts/setup.sh (looked in {})",
        dirs.first()
            .map_or_else(String::new, |d| d.display().to_string())
    )))
}

static ENVIRONMENT: OnceLock<Result<ort::environment::Environment, String>> = OnceLock::new();

/// The process-wide ONNX Runtime environment (loads the library on first use).
pub fn environment() -> Result<&'static ort::environment::Environment, SegmentError> {
    let env = ENVIRONMENT.get_or_init(|| {
        let lib = find_ort_library().map_err(|e| e.to_string())?;
        let builder = ort::init_from(&lib)
            .map_err(|e| format!("loading ONNX Runtime from {}: {e}", lib.display()))?;
        builder
            .with_name("trackletmapper")
            .build()
            .map_err(|e| format!("creating the ONNX Runtime environment: {e}"))
    });
    env.as_ref()
        .map_err(|e| SegmentError::OrtLibrary(e.clone()))
}

/// A loaded ONNX segmentation model: NCHW float input with 3 channels, output `N×K×H'×W'`
/// float logits (or scores). H/W may be fixed by the model or dynamic.
pub struct OnnxSegmenter {
    session: Session,
    input_name: String,
    output_name: String,
    /// Fixed input height and width if the model declares them.
    pub input_hw: Option<[usize; 2]>,
    /// Declared output channel count (K), if static.
    pub channels: Option<usize>,
    /// Fixed batch size if the model declares one (otherwise dynamic).
    pub fixed_batch: Option<usize>,
    model_path: PathBuf,
}

fn ort_err(path: &Path, what: &str, e: impl std::fmt::Display) -> SegmentError {
    SegmentError::Model {
        path: path.to_path_buf(),
        reason: format!("{what}: {e}"),
    }
}

fn dim(shape: &[i64], i: usize) -> Option<usize> {
    shape
        .get(i)
        .and_then(|&d| usize::try_from(d).ok())
        .filter(|&d| d > 0)
}

impl OnnxSegmenter {
    /// Loads `path` and checks its contract: one float tensor input of rank 4 whose channel
    /// axis (1) is 3, and a float tensor output of rank 4. `threads` = intra-op threads
    /// (0 = ONNX Runtime's default).
    pub fn load(path: &Path, threads: usize) -> Result<Self, SegmentError> {
        let env = environment()?;
        let bytes = std::fs::read(path)
            .map_err(|e| SegmentError::Io(crate::fsutil::PathError::new(path, e)))?;
        let mut builder = Session::builder(env).map_err(|e| ort_err(path, "session builder", e))?;
        builder = builder
            .with_optimization_level(GraphOptimizationLevel::Level3)
            .map_err(|e| ort_err(path, "optimisation level", e))?;
        if threads > 0 {
            builder = builder
                .with_intra_threads(threads)
                .map_err(|e| ort_err(path, "intra threads", e))?;
        }
        let session = builder
            .commit_from_memory(&bytes)
            .map_err(|e| ort_err(path, "not a loadable ONNX model", e))?;
        let inputs = session.inputs();
        let outputs = session.outputs();
        if inputs.len() != 1 {
            return Err(SegmentError::Model {
                path: path.to_path_buf(),
                reason: format!(
                    "expected exactly 1 input (NCHW float image), found {}",
                    inputs.len()
                ),
            });
        }
        let Some(output) = outputs.first() else {
            return Err(SegmentError::Model {
                path: path.to_path_buf(),
                reason: "model has no outputs".into(),
            });
        };
        let input = &inputs[0];
        let (in_shape, out_shape) = match (input.dtype(), output.dtype()) {
            (
                ValueType::Tensor {
                    ty: ti, shape: si, ..
                },
                ValueType::Tensor {
                    ty: to, shape: so, ..
                },
            ) => {
                use ort::value::TensorElementType::Float32;
                if *ti != Float32 || *to != Float32 {
                    return Err(SegmentError::Model {
                        path: path.to_path_buf(),
                        reason: format!("input and output must be float32 tensors, found input {ti:?}, output {to:?}"),
                    });
                }
                (si.to_vec(), so.to_vec())
            }
            (a, b) => {
                return Err(SegmentError::Model {
                    path: path.to_path_buf(),
                    reason: format!(
                        "input and output must be tensors, found input {a:?}, output {b:?}"
                    ),
                })
            }
        };
        if in_shape.len() != 4 {
            return Err(SegmentError::Model {
                path: path.to_path_buf(),
                reason: format!(
                    "input '{}' must be NCHW (rank 4), found shape {in_shape:?}",
                    input.name()
                ),
            });
        }
        if in_shape[1] != 3 && in_shape[1] >= 0 {
            return Err(SegmentError::Model {
                path: path.to_path_buf(),
                reason: format!(
                    "input '{}' must have 3 channels (RGB) on axis 1, found shape {in_shape:?}",
                    input.name()
                ),
            });
        }
        if out_shape.len() != 4 {
            return Err(SegmentError::Model {
                path: path.to_path_buf(),
                reason: format!(
                    "output '{}' must be N×K×H×W (rank 4), found shape {out_shape:?}",
                    output.name()
                ),
            });
        }
        let input_hw = match (dim(&in_shape, 2), dim(&in_shape, 3)) {
            (Some(h), Some(w)) => Some([h, w]),
            _ => None,
        };
        Ok(OnnxSegmenter {
            input_name: input.name().to_string(),
            output_name: output.name().to_string(),
            input_hw,
            channels: dim(&out_shape, 1),
            fixed_batch: dim(&in_shape, 0),
            session,
            model_path: path.to_path_buf(),
        })
    }

    /// Runs one batch: `input` is `n×3×h×w` floats (row-major NCHW). Returns the output
    /// shape `[n, k, h', w']` and its data.
    pub fn run(
        &mut self,
        input: Vec<f32>,
        n: usize,
        h: usize,
        w: usize,
    ) -> Result<([usize; 4], Vec<f32>), SegmentError> {
        let path = self.model_path.clone();
        if input.len() != n * 3 * h * w {
            return Err(SegmentError::Shape(format!(
                "input buffer has {} floats, expected {n}×3×{h}×{w}",
                input.len()
            )));
        }
        let tensor = Tensor::from_array(([n, 3, h, w], input))
            .map_err(|e| ort_err(&path, "input tensor", e))?;
        let outputs = self
            .session
            .run(ort::inputs![self.input_name.as_str() => tensor])
            .map_err(|e| ort_err(&path, "inference", e))?;
        let value = outputs.get(self.output_name.as_str()).ok_or_else(|| {
            ort_err(
                &path,
                "inference",
                format!("output '{}' missing", self.output_name),
            )
        })?;
        let (shape, data) = value
            .try_extract_tensor::<f32>()
            .map_err(|e| ort_err(&path, "output", e))?;
        let dims: Vec<usize> = shape.iter().map(|&d| d.max(0) as usize).collect();
        let [on, k, oh, ow] = match dims.as_slice() {
            &[a, b, c, d] => [a, b, c, d],
            _ => {
                return Err(SegmentError::Model {
                    path,
                    reason: format!("output must be rank 4, got shape {dims:?}"),
                })
            }
        };
        if on != n {
            return Err(SegmentError::Model {
                path,
                reason: format!("output batch {on} differs from input batch {n}"),
            });
        }
        Ok(([on, k, oh, ow], data.to_vec()))
    }
}
