//! # `mesh.ply`: the semantic mesh on disk
//!
//! Binary little-endian PLY 1.0, because every mesh tool (trimesh, Open3D, MeshLab,
//! Blender) opens it and it stores f64 positions and f32 probabilities without loss:
//!
//! ```text
//! ply
//! format binary_little_endian 1.0
//! comment trackletmapper <version> semantic mesh; frame: world, metres, z up; ...
//! element vertex N
//! property double x          \
//! property double y           | world frame, metres
//! property double z          /
//! property uchar red         \
//! property uchar green        | colour of the argmax class (core `classes` table)
//! property uchar blue        /
//! property uchar class         argmax train id (ties to the lower id)
//! property float p_obstacle  \
//! property float p_road       | class probabilities, train-id order
//! property float p_pedestrian |
//! property float p_crossing  /
//! element face M
//! property list uchar int vertex_indices   always 3, counter-clockwise seen from +z
//! end_header
//! ```
//!
//! 44 bytes per vertex, 13 per face. [`write_ply`] writes atomically (fsutil). [`read_ply`]
//! reads exactly this layout back (the reprojection stage loads the map's mesh with it) and
//! refuses anything else with an error naming the file and what it expected: another
//! magic or format, a missing/extra/mistyped property, other elements, truncated data,
//! trailing bytes, non-triangles, face indices out of range, non-finite numbers. The PLY
//! type aliases (`float64` for `double`, `uint8` for `uchar`, ...) are accepted. Colour and
//! class are derived from the probabilities, so the reader checks their presence but
//! does not keep them.

use std::io::Write;
use std::path::Path;

use trackletmapper_core::classes::{train_id_colour, NUM_CLASSES};

use super::{MeshError, SemanticMesh};
use crate::fsutil;

/// The vertex properties, in file order, as (PLY type, name).
const VERTEX_PROPERTIES: [(&str, &str); 11] = [
    ("double", "x"),
    ("double", "y"),
    ("double", "z"),
    ("uchar", "red"),
    ("uchar", "green"),
    ("uchar", "blue"),
    ("uchar", "class"),
    ("float", "p_obstacle"),
    ("float", "p_road"),
    ("float", "p_pedestrian"),
    ("float", "p_crossing"),
];
const VERTEX_BYTES: usize = 3 * 8 + 4 + NUM_CLASSES * 4;
const FACE_BYTES: usize = 1 + 3 * 4;
/// A header longer than this is not ours (ours is ~500 bytes).
const MAX_HEADER_BYTES: usize = 64 * 1024;
const FACE_PROPERTY: &str = "property list uchar int vertex_indices";

/// Writes `mesh` to `path` as binary PLY (layout in the module doc), atomically.
pub fn write_ply(path: &Path, mesh: &SemanticMesh) -> Result<(), MeshError> {
    mesh.validate()?;
    let max = i32::MAX as usize; // face indices are PLY `int`
    if mesh.positions.len() > max {
        return Err(MeshError::TooManyVertices {
            count: mesh.positions.len(),
            max,
        });
    }
    let mut header = String::new();
    header.push_str("ply\nformat binary_little_endian 1.0\n");
    header.push_str(&format!(
        "comment trackletmapper {} semantic mesh; frame: world, metres, z up; \
         faces counter-clockwise seen from +z\n",
        env!("CARGO_PKG_VERSION")
    ));
    header.push_str(&format!("element vertex {}\n", mesh.positions.len()));
    for (ty, name) in VERTEX_PROPERTIES {
        header.push_str(&format!("property {ty} {name}\n"));
    }
    header.push_str(&format!(
        "element face {}\n{FACE_PROPERTY}\nend_header\n",
        mesh.faces.len()
    ));

    fsutil::write_atomic(path, |w: &mut dyn Write| {
        w.write_all(header.as_bytes())?;
        let mut record = [0u8; VERTEX_BYTES];
        for (v, (p, probs)) in mesh.positions.iter().zip(&mesh.probabilities).enumerate() {
            let class = mesh.class_of(v).unwrap_or(0);
            for k in 0..3 {
                record[8 * k..8 * k + 8].copy_from_slice(&p[k].to_le_bytes());
            }
            record[24..27].copy_from_slice(&train_id_colour(class));
            record[27] = class;
            for (k, q) in probs.iter().enumerate() {
                record[28 + 4 * k..32 + 4 * k].copy_from_slice(&q.to_le_bytes());
            }
            w.write_all(&record)?;
        }
        let mut record = [0u8; FACE_BYTES];
        record[0] = 3;
        for f in &mesh.faces {
            for k in 0..3 {
                // < i32::MAX vertices (checked above), so the index is a valid `int`.
                record[1 + 4 * k..5 + 4 * k].copy_from_slice(&(f[k] as i32).to_le_bytes());
            }
            w.write_all(&record)?;
        }
        Ok(())
    })?;
    Ok(())
}

/// Reads a `mesh.ply` written by [`write_ply`] (strict: see the module doc).
pub fn read_ply(path: &Path) -> Result<SemanticMesh, MeshError> {
    let bytes = std::fs::read(path).map_err(|source| MeshError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    parse_ply(path, &bytes)
}

/// Parses the bytes of a `mesh.ply` read from `path` (named in errors), as [`read_ply`].
pub fn parse_ply(path: &Path, bytes: &[u8]) -> Result<SemanticMesh, MeshError> {
    let format = |detail: String| MeshError::PlyFormat {
        path: path.to_path_buf(),
        detail,
    };
    let (vertex_count, face_count, body) = parse_header(bytes).map_err(format)?;
    // Bytes of `count` records of `each` bytes, if the `available` bytes hold them (then the
    // product fits in memory: it is no more than the file we just read).
    let element_bytes = |element: &'static str, count: u64, each: usize, available: usize| {
        let needed = (count as u128) * each as u128;
        if needed > available as u128 {
            return Err(MeshError::PlyTruncated {
                path: path.to_path_buf(),
                element,
                expected: u64::try_from(needed).unwrap_or(u64::MAX),
                found: available as u64,
            });
        }
        Ok(needed as usize)
    };

    let vertex_bytes = element_bytes("vertex", vertex_count, VERTEX_BYTES, body.len())?;
    let vertex_count = vertex_count as usize;
    if vertex_count > i32::MAX as usize {
        return Err(format(format!(
            "{vertex_count} vertices, expected at most {} (face indices are `int`)",
            i32::MAX
        )));
    }
    let mut mesh = SemanticMesh {
        positions: Vec::with_capacity(vertex_count),
        probabilities: Vec::with_capacity(vertex_count),
        faces: Vec::new(),
    };
    for (v, record) in body[..vertex_bytes].chunks_exact(VERTEX_BYTES).enumerate() {
        let f64_at = |k: usize| f64::from_le_bytes(le_array(&record[8 * k..8 * k + 8]));
        let position = [f64_at(0), f64_at(1), f64_at(2)];
        let probs: [f32; NUM_CLASSES] =
            std::array::from_fn(|k| f32::from_le_bytes(le_array(&record[28 + 4 * k..32 + 4 * k])));
        if let Some(k) = position.iter().position(|c| !c.is_finite()) {
            return Err(format(format!(
                "vertex {v}: {} is {}, expected a finite coordinate",
                VERTEX_PROPERTIES[k].1, position[k]
            )));
        }
        if let Some(k) = probs.iter().position(|p| !p.is_finite()) {
            return Err(format(format!(
                "vertex {v}: {} is {}, expected a finite probability",
                VERTEX_PROPERTIES[7 + k].1,
                probs[k]
            )));
        }
        mesh.positions.push(position);
        mesh.probabilities.push(probs);
    }

    let faces = &body[vertex_bytes..];
    let face_bytes = element_bytes("face", face_count, FACE_BYTES, faces.len())?;
    if faces.len() > face_bytes {
        return Err(format(format!(
            "{} bytes after the {face_count} faces, expected the end of the file",
            faces.len() - face_bytes
        )));
    }
    mesh.faces.reserve_exact(face_count as usize);
    for (face, record) in faces.chunks_exact(FACE_BYTES).enumerate() {
        if record[0] != 3 {
            return Err(format(format!(
                "face {face} has {} vertex indices, expected 3 (a triangle)",
                record[0]
            )));
        }
        let mut corners = [0u32; 3];
        for k in 0..3 {
            let index = i32::from_le_bytes(le_array(&record[1 + 4 * k..5 + 4 * k]));
            if index < 0 || index as usize >= vertex_count {
                return Err(MeshError::PlyFaceIndex {
                    path: path.to_path_buf(),
                    face,
                    index: i64::from(index),
                    vertex_count,
                });
            }
            corners[k] = index as u32;
        }
        mesh.faces.push(corners);
    }
    Ok(mesh)
}

/// Copies a slice of known length into an array (callers slice exactly N bytes).
fn le_array<const N: usize>(bytes: &[u8]) -> [u8; N] {
    let mut out = [0u8; N];
    out.copy_from_slice(bytes);
    out
}

/// Canonical PLY scalar type name (`float32` → `float`, ...).
fn canonical_type(ty: &str) -> &str {
    match ty {
        "int8" => "char",
        "uint8" => "uchar",
        "int16" => "short",
        "uint16" => "ushort",
        "int32" => "int",
        "uint32" => "uint",
        "float32" => "float",
        "float64" => "double",
        other => other,
    }
}

/// Parses and checks the header; returns (vertex count, face count, the bytes after it).
fn parse_header(bytes: &[u8]) -> Result<(u64, u64, &[u8]), String> {
    const END: &[u8] = b"end_header\n";
    if !bytes.starts_with(b"ply\n") && !bytes.starts_with(b"ply\r\n") {
        let shown: String = String::from_utf8_lossy(&bytes[..bytes.len().min(8)]).into();
        return Err(format!(
            "wrong magic: expected the file to start with the line `ply`, found {shown:?}"
        ));
    }
    let window = &bytes[..bytes.len().min(MAX_HEADER_BYTES)];
    let end = window
        .windows(END.len())
        .position(|w| w == END)
        .ok_or_else(|| format!("no `end_header` line in the first {MAX_HEADER_BYTES} bytes"))?;
    let body = &bytes[end + END.len()..];
    let header =
        std::str::from_utf8(&window[..end]).map_err(|_| "header is not ASCII text".to_string())?;

    let mut lines = header.lines().map(str::trim_end).skip(1);
    let format = lines.next().unwrap_or("");
    if format != "format binary_little_endian 1.0" {
        return Err(format!(
            "expected the line `format binary_little_endian 1.0`, found `{format}`"
        ));
    }
    // (element name, count, property lines normalised)
    let mut elements: Vec<(String, u64, Vec<String>)> = Vec::new();
    for line in lines {
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.as_slice() {
            [] => {}
            ["comment", ..] | ["obj_info", ..] => {}
            ["element", name, count] => {
                let count: u64 = count.parse().map_err(|_| {
                    format!("element {name}: count `{count}`, expected a non-negative integer")
                })?;
                elements.push(((*name).to_string(), count, Vec::new()));
            }
            ["property", "list", count_ty, index_ty, name] => {
                let (_, _, props) = elements
                    .last_mut()
                    .ok_or_else(|| format!("`{line}` before any `element` line"))?;
                props.push(format!(
                    "property list {} {} {name}",
                    canonical_type(count_ty),
                    canonical_type(index_ty)
                ));
            }
            ["property", ty, name] => {
                let (_, _, props) = elements
                    .last_mut()
                    .ok_or_else(|| format!("`{line}` before any `element` line"))?;
                props.push(format!("property {} {name}", canonical_type(ty)));
            }
            _ => return Err(format!("unexpected header line `{line}`")),
        }
    }

    let names: Vec<&str> = elements.iter().map(|(n, _, _)| n.as_str()).collect();
    if names != ["vertex", "face"] {
        return Err(format!(
            "elements {names:?}, expected exactly `vertex` then `face`"
        ));
    }
    let expected: Vec<String> = VERTEX_PROPERTIES
        .iter()
        .map(|(ty, name)| format!("property {ty} {name}"))
        .collect();
    let (_, vertex_count, vertex_props) = &elements[0];
    for (k, want) in expected.iter().enumerate() {
        match vertex_props.get(k) {
            Some(got) if got == want => {}
            Some(got) => {
                return Err(format!(
                    "element vertex: property {k} is `{got}`, expected `{want}`"
                ))
            }
            None => return Err(format!("element vertex: missing property `{want}`")),
        }
    }
    if let Some(extra) = vertex_props.get(expected.len()) {
        return Err(format!(
            "element vertex: unexpected property `{extra}` after `{}`",
            expected[expected.len() - 1]
        ));
    }
    let (_, face_count, face_props) = &elements[1];
    if face_props.len() != 1 || face_props[0] != FACE_PROPERTY {
        return Err(format!(
            "element face: properties {face_props:?}, expected exactly `{FACE_PROPERTY}`"
        ));
    }
    Ok((*vertex_count, *face_count, body))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> SemanticMesh {
        SemanticMesh {
            positions: vec![
                [1.0e5 + 0.125, -3.5, 0.25],
                [1.0e5 + 1.125, -3.5, 0.3],
                [1.0e5 + 0.125, -2.5, -0.1],
                [1.0e5 + 1.125, -2.5, 0.0],
            ],
            probabilities: vec![
                [0.7, 0.1, 0.1, 0.1],
                [0.1, 0.7, 0.1, 0.1],
                [0.1, 0.1, 0.7, 0.1],
                [0.1, 0.1, 0.1, 0.7],
            ],
            faces: vec![[0, 1, 3], [0, 3, 2]],
        }
    }

    #[test]
    fn round_trip_is_exact() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("mesh.ply");
        let mesh = sample();
        write_ply(&path, &mesh).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let header_end = bytes
            .windows(11)
            .position(|w| w == b"end_header\n")
            .unwrap()
            + 11;
        assert_eq!(bytes.len() - header_end, 4 * VERTEX_BYTES + 2 * FACE_BYTES);
        // Vertex 1 is road: colour and class bytes follow the three doubles.
        let v1 = header_end + VERTEX_BYTES;
        assert_eq!(&bytes[v1 + 24..v1 + 28], &[128, 148, 255, 1]);
        assert_eq!(read_ply(&path).unwrap(), mesh);
        let empty = SemanticMesh::default();
        write_ply(&path, &empty).unwrap();
        assert_eq!(read_ply(&path).unwrap(), empty);
    }

    fn write_sample(dir: &Path) -> (std::path::PathBuf, Vec<u8>) {
        let path = dir.join("mesh.ply");
        write_ply(&path, &sample()).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        (path, bytes)
    }

    fn error_of(path: &Path, bytes: &[u8]) -> String {
        std::fs::write(path, bytes).unwrap();
        let err = read_ply(path).unwrap_err().to_string();
        assert!(
            err.contains("mesh.ply"),
            "error does not name the file: {err}"
        );
        err
    }

    #[test]
    fn bad_files_give_errors_that_say_what_was_expected() {
        let dir = tempfile::tempdir().unwrap();
        let (path, good) = write_sample(dir.path());
        let text = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
        let replace = |from: &str, to: &str| -> Vec<u8> {
            let header_end = good.windows(11).position(|w| w == b"end_header\n").unwrap();
            let mut out = text(&good[..header_end]).replacen(from, to, 1).into_bytes();
            out.extend_from_slice(&good[header_end..]);
            out
        };

        let err = error_of(&path, b"PK\x03\x04 not a ply");
        assert!(err.contains("wrong magic"), "{err}");
        let err = error_of(&path, &replace("binary_little_endian", "ascii"));
        assert!(
            err.contains("expected the line `format binary_little_endian 1.0`"),
            "{err}"
        );
        let err = error_of(&path, &replace("property float p_crossing\n", ""));
        assert!(
            err.contains("missing property `property float p_crossing`"),
            "{err}"
        );
        let err = error_of(&path, &replace("property double z", "property float z"));
        assert!(
            err.contains("property 2 is `property float z`, expected `property double z`"),
            "{err}"
        );
        let err = error_of(&path, &replace("list uchar int", "list uchar uint"));
        assert!(err.contains("element face"), "{err}");
        // Type aliases are fine.
        std::fs::write(&path, replace("property double x", "property float64 x")).unwrap();
        assert_eq!(read_ply(&path).unwrap(), sample());

        let err = error_of(&path, &good[..good.len() - 5]);
        assert!(err.contains("truncated in face data"), "{err}");
        let err = error_of(&path, &good[..good.len() - 2 * FACE_BYTES - 7]);
        assert!(err.contains("truncated in vertex data"), "{err}");
        let mut trailing = good.clone();
        trailing.push(0);
        let err = error_of(&path, &trailing);
        assert!(err.contains("expected the end of the file"), "{err}");

        let mut out_of_range = good.clone();
        let n = out_of_range.len();
        out_of_range[n - 4..].copy_from_slice(&4i32.to_le_bytes());
        let err = error_of(&path, &out_of_range);
        assert!(
            err.contains("face 1 names vertex 4, expected an index in 0..4"),
            "{err}"
        );
        out_of_range[n - 4..].copy_from_slice(&(-1i32).to_le_bytes());
        let err = error_of(&path, &out_of_range);
        assert!(err.contains("names vertex -1"), "{err}");

        let mut quad = good.clone();
        quad[n - FACE_BYTES] = 4;
        let err = error_of(&path, &quad);
        assert!(err.contains("expected 3"), "{err}");

        let err = error_of(
            &path,
            &replace("element vertex 4", "element vertex 4000000000000"),
        );
        assert!(err.contains("truncated in vertex data"), "{err}");
        let err = error_of(
            &path,
            b"ply\nformat binary_little_endian 1.0\nelement vertex 1\n",
        );
        assert!(err.contains("no `end_header`"), "{err}");

        let missing = dir.path().join("absent.ply");
        let err = read_ply(&missing).unwrap_err().to_string();
        assert!(err.contains("absent.ply"), "{err}");
    }

    #[test]
    fn inconsistent_meshes_are_not_written() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("mesh.ply");
        let mut mesh = sample();
        mesh.faces.push([0, 1, 9]);
        assert!(matches!(
            write_ply(&path, &mesh),
            Err(MeshError::FaceIndex { .. })
        ));
        assert!(!path.exists());
    }
}
