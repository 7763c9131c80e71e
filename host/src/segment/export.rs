//! ONNX export of a trained [`SurfaceNet`] with `burn-onnx` (opset 18, dynamic batch axis,
//! static H×W) and the JSON sidecar beside it. Both files are written atomically; the
//! sidecar last, so a model file never lacks the description of its input.

use std::path::Path;

use burn::module::Module;
use burn::tensor::{Device, Tensor};
use burn_onnx::export::{AxisSpec, InputSpec, OnnxExporter};

use trackletmapper_core::classes::SurfaceClass;

use super::model::SurfaceNet;
use super::{ModelSidecar, Normalisation, SegmentError};

/// The ONNX bytes of `model` for `[height, width]` inputs (batch dynamic).
pub fn export_onnx(
    model: &SurfaceNet,
    input_size: [usize; 2],
    path_for_errors: &Path,
) -> Result<Vec<u8>, SegmentError> {
    let [h, w] = input_size;
    let device = Device::flex();
    let model = model.valid().to_device(&device);
    let sample = Tensor::<4>::zeros([1, 3, h, w], &device);
    let validation = Tensor::<4>::zeros([2, 3, h, w], &device);
    let specs = [InputSpec::new([
        AxisSpec::dynamic("batch"),
        AxisSpec::Static,
        AxisSpec::Static,
        AxisSpec::Static,
    ])];
    let failed = |reason: String| SegmentError::Model {
        path: path_for_errors.to_path_buf(),
        reason: format!("ONNX export failed: {reason}"),
    };
    let onnx = OnnxExporter::new()
        .export_dynamic(&model, sample, validation, &specs, SurfaceNet::forward)
        .map_err(|e| failed(e.to_string()))?;
    canonical_value_names(onnx.as_bytes()).map_err(failed)
}

/// The model with its values renamed `tensor_0`, `tensor_1`, … in order of first
/// appearance (graph inputs, initializers, node inputs and outputs, graph outputs).
/// burn-onnx names each value `tensor_<id>` after burn's process-wide tensor counter, so
/// the same weights exported after other work in the process (the demo trains three
/// models in one) would get other names, and other bytes.
fn canonical_value_names(bytes: &[u8]) -> Result<Vec<u8>, String> {
    use onnx_ir::{Message, ModelProto};
    use std::collections::HashMap;
    let mut model = ModelProto::parse_from_bytes(bytes).map_err(|e| e.to_string())?;
    let mut names: HashMap<String, String> = HashMap::new();
    let mut rename = |name: &mut String| {
        if name.starts_with("tensor_") {
            let next = names.len();
            *name = names
                .entry(std::mem::take(name))
                .or_insert_with(|| format!("tensor_{next}"))
                .clone();
        }
    };
    let graph = model.graph.mut_or_insert_default();
    graph.input.iter_mut().for_each(|v| rename(&mut v.name));
    graph
        .initializer
        .iter_mut()
        .for_each(|t| rename(&mut t.name));
    for node in &mut graph.node {
        node.input
            .iter_mut()
            .chain(&mut node.output)
            .for_each(&mut rename);
    }
    graph.output.iter_mut().for_each(|v| rename(&mut v.name));
    graph
        .value_info
        .iter_mut()
        .for_each(|v| rename(&mut v.name));
    model.write_to_bytes().map_err(|e| e.to_string())
}

/// A sidecar for one of our models.
pub fn sidecar_for(input_size: [usize; 2], parameters: usize) -> ModelSidecar {
    ModelSidecar {
        input_size,
        normalisation: Normalisation::default(),
        channel_order: "RGB".into(),
        classes: SurfaceClass::ALL
            .iter()
            .map(|c| c.name().to_string())
            .collect(),
        class_map: None,
        outputs_are_logits: true,
        architecture: None,
        parameters: Some(parameters),
        training: None,
        metrics: None,
    }
}

/// Writes `MODEL.onnx` and `MODEL.json`.
pub fn write_model(path: &Path, onnx: &[u8], sidecar: &ModelSidecar) -> Result<(), SegmentError> {
    crate::fsutil::write_bytes_atomic(path, onnx)?;
    sidecar.write(&ModelSidecar::path_for(path))
}
