//! # Reading ROS `map_server` maps (YAML + PGM/PNG/BMP/JPEG) exactly as nav2 does
//!
//! The conversion follows `nav2_map_server/src/map_io.cpp` (`loadMapYaml`,
//! `loadMapFromFile`) for the image → `nav_msgs/OccupancyGrid` step and
//! `nav2_costmap_2d/plugins/static_layer.cpp` (`StaticLayer::interpretValue`) for the
//! occupancy → nav2 cost step, so a map gives the planner the costs nav2's global costmap
//! would hold:
//!
//! 1. per pixel, `shade` = mean of its colour channels / 255 (a grey pixel: its value);
//!    in `trinary` mode an image with an alpha channel averages the alpha (255 = opaque)
//!    in as a fourth channel, as nav2 does "to preserve existing behavior";
//! 2. `occ = 1 − shade`, or `occ = shade` when `negate` is set;
//! 3. `trinary` (the default): `occ > occupied_thresh` → 100, `occ < free_thresh` → 0,
//!    else −1 (unknown). `scale`: a pixel that is not fully opaque → −1, then the same
//!    thresholds, and in between `rint(100 · (occ − free) / (occupied − free))` (ties to
//!    even, the default rounding mode). `raw`: `round(255 · shade)` when it is 0..=100,
//!    else −1 (negate is ignored, as in nav2);
//! 4. row 0 of the image is the top (north, largest y); the grid is stored bottom-up like
//!    an `OccupancyGrid` (`origin` is the pose of the lower-left pixel's corner);
//! 5. nav2 cost (static layer, `trinary_costmap: false`, `track_unknown_space: true`,
//!    `lethal_cost_threshold: 100`): −1 → 255 (no information), ≥ 100 → 254 (lethal),
//!    `v` in 0..=99 → `trunc(v / 100 · 254)` (0..=251).
//!
//! The planner then gives "no information" the configured unknown cost (passable at a
//! price, DESIGN.md §3). The costmaps that `trackletmapper map` and `plan` export are
//! `mode: raw` files whose pixels *are* nav2 costs (nav2 itself would read their values
//! above 100 as unknown); [`PixelMeaning::Auto`] recognises them by the PGM header comment
//! they carry ([`TRACKLETMAPPER_PGM_COMMENT`]) and reads their pixels as costs.
//!
//! # Inputs accepted
//!
//! YAML: no YAML crate is in the workspace, so this is a small strict parser for the flat
//! `key: value` files map_server uses — one key per line, `#` comments, plain or quoted
//! scalars, `[a, b, c]` flow lists; an indented (nested) line or a repeated key is an
//! error, unknown keys are ignored (nav2 ignores them too). Required keys, as in nav2:
//! `image`, `resolution`, `origin`, `negate`, `occupied_thresh`, `free_thresh`; `mode`
//! defaults to `trinary`. Beyond nav2 we refuse what would silently give a wrong map:
//! a yaw ≠ 0 (a rotated grid: the planner works on axis-aligned cells, and nav2's own
//! static costmap layer ignores the yaw — it reads only `origin.position` — so taking it
//! as 0 would silently misplace every cell; rotating would resample them), a non-finite
//! origin or resolution, thresholds outside `0 ≤ free ≤ occupied ≤ 1`.
//!
//! Images, recognised by their first bytes: PGM `P5` (binary) and `P2` (ASCII) with maxval
//! 255; PNG, BMP and JPEG (through the `image` crate) 8-bit grey, grey + alpha, RGB or
//! RGBA — the formats nav2's maps come in (nav2 reads whatever GraphicsMagick decodes; its
//! own test map ships as PNG, BMP and PGM, and all three read to its expected cells). A
//! JPEG is lossy: its decoders differ by a grey level or two, which only matters for a
//! pixel within that distance of a threshold. 16-bit images and other maxvals are refused
//! (nav2's GraphicsMagick would rescale them; we would rather say so). Every error names
//! the file and the field.

use std::path::{Path, PathBuf};

use super::PlanError;

/// The comment line `trackletmapper map` and `plan` write into their costmap PGMs.
pub const TRACKLETMAPPER_PGM_COMMENT: &str = "TrackletMapper costmap";

/// nav2 `OccupancyGrid` value of an unknown cell.
pub const OCC_UNKNOWN: i8 = -1;
/// nav2 `OccupancyGrid` value of an occupied cell.
pub const OCC_OCCUPIED: i8 = 100;

/// map_server `mode`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MapMode {
    Trinary,
    Scale,
    Raw,
}

/// How to read the pixels of a map_server image.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PixelMeaning {
    /// Costs for TrackletMapper's own `mode: raw` exports, occupancy (nav2 rules) otherwise.
    #[default]
    Auto,
    /// Always the nav2 rules (module doc).
    Occupancy,
    /// Pixels are nav2 costs (`mode: raw` only).
    Costs,
}

/// The YAML of a map_server map.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct MapYaml {
    /// The image path, resolved against the YAML's directory.
    pub image: PathBuf,
    pub resolution: f64,
    /// x, y (metres) of the lower-left pixel's corner, yaw (must be 0).
    pub origin: [f64; 3],
    pub negate: bool,
    pub occupied_thresh: f64,
    pub free_thresh: f64,
    pub mode: MapMode,
}

/// A decoded image: 8-bit channels, row 0 = top.
#[derive(Clone, Debug, PartialEq)]
pub struct MapImage {
    pub width: usize,
    pub height: usize,
    /// Colour channels per pixel (1 grey or 3 RGB).
    pub colour_channels: usize,
    pub has_alpha: bool,
    /// Interleaved `colour_channels (+1 alpha)` bytes per pixel, row-major from the top.
    pub data: Vec<u8>,
    /// PGM comment lines (without `#`), empty for PNG.
    pub comments: Vec<String>,
}

/// A map_server map read into nav2's representations.
#[derive(Clone, Debug)]
pub struct MapServerMap {
    pub yaml_path: PathBuf,
    pub yaml: MapYaml,
    pub width: usize,
    pub height: usize,
    /// `nav_msgs/OccupancyGrid` data (row 0 = bottom); `None` when the pixels were read as costs.
    pub occupancy: Option<Vec<i8>>,
    /// nav2 costs, row 0 = bottom, 255 = no information.
    pub costs: Vec<u8>,
    /// True when the pixels were read as nav2 costs.
    pub pixels_are_costs: bool,
}

fn bad(path: &Path, field: &str, reason: impl Into<String>) -> PlanError {
    PlanError::MapServer {
        path: path.to_path_buf(),
        field: field.to_string(),
        reason: reason.into(),
    }
}

/// A scalar or a flow list, as written.
#[derive(Clone, Debug, PartialEq)]
enum YamlValue {
    Scalar(String),
    List(Vec<String>),
}

fn unquote(s: &str) -> String {
    let t = s.trim();
    if t.len() >= 2
        && ((t.starts_with('"') && t.ends_with('"')) || (t.starts_with('\'') && t.ends_with('\'')))
    {
        t[1..t.len() - 1].to_string()
    } else {
        t.to_string()
    }
}

/// Strips a trailing ` # comment` outside quotes.
fn strip_comment(line: &str) -> &str {
    let mut quote: Option<char> = None;
    let mut prev_space = true;
    for (i, ch) in line.char_indices() {
        match quote {
            Some(q) if ch == q => quote = None,
            Some(_) => {}
            None if ch == '"' || ch == '\'' => quote = Some(ch),
            None if ch == '#' && prev_space => return &line[..i],
            None => {}
        }
        prev_space = ch.is_whitespace();
    }
    line
}

/// Parses the flat `key: value` YAML of a map_server map (module doc).
fn parse_flat_yaml(path: &Path, text: &str) -> Result<Vec<(String, YamlValue)>, PlanError> {
    let mut out: Vec<(String, YamlValue)> = Vec::new();
    for (n, raw) in text.lines().enumerate() {
        let line_no = n + 1;
        let line = strip_comment(raw);
        if line.trim().is_empty() || line.trim() == "---" {
            continue;
        }
        if line.starts_with(char::is_whitespace) {
            return Err(bad(
                path,
                &format!("line {line_no}"),
                "an indented (nested) line: only flat `key: value` lines are supported",
            ));
        }
        let Some((key, value)) = line.split_once(':') else {
            return Err(bad(
                path,
                &format!("line {line_no}"),
                format!("expected `key: value`, found {:?}", line.trim()),
            ));
        };
        let key = unquote(key);
        let value = value.trim();
        if out.iter().any(|(k, _)| *k == key) {
            return Err(bad(path, &key, format!("repeated on line {line_no}")));
        }
        let parsed = if let Some(inner) = value.strip_prefix('[') {
            let Some(inner) = inner.strip_suffix(']') else {
                return Err(bad(
                    path,
                    &key,
                    format!("line {line_no}: a list must be written `[a, b, c]` on one line"),
                ));
            };
            if inner.trim().is_empty() {
                YamlValue::List(Vec::new())
            } else {
                YamlValue::List(inner.split(',').map(unquote).collect())
            }
        } else {
            YamlValue::Scalar(unquote(value))
        };
        out.push((key, parsed));
    }
    Ok(out)
}

fn parse_number(path: &Path, field: &str, s: &str) -> Result<f64, PlanError> {
    let t = s.trim();
    // YAML 1.1 spellings of the special floats (yaml-cpp reads them too).
    let v = match t {
        ".nan" | ".NaN" | ".NAN" => f64::NAN,
        ".inf" | ".Inf" | ".INF" | "+.inf" => f64::INFINITY,
        "-.inf" | "-.Inf" | "-.INF" => f64::NEG_INFINITY,
        _ => t
            .parse::<f64>()
            .map_err(|_| bad(path, field, format!("expected a number, found {t:?}")))?,
    };
    Ok(v)
}

/// Reads and checks a map_server YAML (module doc).
pub fn read_yaml(path: &Path) -> Result<MapYaml, PlanError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| bad(path, "file", format!("cannot read: {e}")))?;
    parse_yaml(path, &text)
}

/// Parses and checks map_server YAML `text` read from `path` (named in errors; the image
/// path is resolved relative to its directory).
pub fn parse_yaml(path: &Path, text: &str) -> Result<MapYaml, PlanError> {
    let entries = parse_flat_yaml(path, text)?;
    let get = |key: &str| entries.iter().find(|(k, _)| k == key).map(|(_, v)| v);
    let scalar = |key: &str| -> Result<String, PlanError> {
        match get(key) {
            Some(YamlValue::Scalar(s)) if !s.is_empty() => Ok(s.clone()),
            Some(YamlValue::Scalar(_)) => Err(bad(path, key, "empty value")),
            Some(YamlValue::List(_)) => {
                Err(bad(path, key, "expected a single value, found a list"))
            }
            None => Err(bad(path, key, "missing (a required map_server key)")),
        }
    };
    let number = |key: &str| -> Result<f64, PlanError> { parse_number(path, key, &scalar(key)?) };

    let image = scalar("image")?;
    let image_path = {
        let p = PathBuf::from(&image);
        if p.is_absolute() {
            p
        } else {
            path.parent().unwrap_or(Path::new(".")).join(p)
        }
    };
    let resolution = number("resolution")?;
    if !(resolution.is_finite() && resolution > 0.0) {
        return Err(bad(
            path,
            "resolution",
            format!("expected a positive number of metres per cell, found {resolution}"),
        ));
    }
    let origin = match get("origin") {
        Some(YamlValue::List(items)) if items.len() == 3 => {
            let mut o = [0.0; 3];
            for (slot, s) in o.iter_mut().zip(items) {
                *slot = parse_number(path, "origin", s)?;
            }
            o
        }
        Some(YamlValue::List(items)) => {
            return Err(bad(
                path,
                "origin",
                format!("expected [x, y, yaw], found {} elements", items.len()),
            ))
        }
        Some(YamlValue::Scalar(s)) => {
            return Err(bad(
                path,
                "origin",
                format!("expected [x, y, yaw], found {s:?}"),
            ))
        }
        None => return Err(bad(path, "origin", "missing (a required map_server key)")),
    };
    if !(origin[0].is_finite() && origin[1].is_finite() && origin[2].is_finite()) {
        return Err(bad(
            path,
            "origin",
            format!(
                "expected finite numbers, found [{}, {}, {}]",
                origin[0], origin[1], origin[2]
            ),
        ));
    }
    if origin[2] != 0.0 {
        return Err(bad(
            path,
            "origin",
            format!(
                "yaw {} rad is not supported: the planner needs an axis-aligned grid (yaw 0; \
                 nav2's costmap ignores the yaw too); rotate the image instead",
                origin[2]
            ),
        ));
    }
    let negate_text = scalar("negate")?;
    let negate = match negate_text.as_str() {
        "true" | "True" | "TRUE" | "yes" | "Yes" | "on" => true,
        "false" | "False" | "FALSE" | "no" | "No" | "off" => false,
        s => match s.parse::<i64>() {
            Ok(v) => v != 0,
            Err(_) => {
                return Err(bad(
                    path,
                    "negate",
                    format!("expected 0, 1, true or false, found {s:?}"),
                ))
            }
        },
    };
    let occupied_thresh = number("occupied_thresh")?;
    let free_thresh = number("free_thresh")?;
    let mode = match get("mode") {
        None => MapMode::Trinary,
        Some(_) => match scalar("mode")?.as_str() {
            "trinary" => MapMode::Trinary,
            "scale" => MapMode::Scale,
            "raw" => MapMode::Raw,
            s => {
                return Err(bad(
                    path,
                    "mode",
                    format!("expected trinary, scale or raw, found {s:?}"),
                ))
            }
        },
    };
    if !(occupied_thresh.is_finite() && (0.0..=1.0).contains(&occupied_thresh)) {
        return Err(bad(
            path,
            "occupied_thresh",
            format!("expected a number in 0..=1, found {occupied_thresh}"),
        ));
    }
    if !(free_thresh.is_finite() && (0.0..=occupied_thresh).contains(&free_thresh)) {
        return Err(bad(
            path,
            "free_thresh",
            format!(
                "expected a number in 0..=occupied_thresh ({occupied_thresh}), found {free_thresh}"
            ),
        ));
    }
    if mode == MapMode::Scale && free_thresh >= occupied_thresh {
        return Err(bad(
            path,
            "free_thresh",
            "mode scale needs free_thresh < occupied_thresh",
        ));
    }
    Ok(MapYaml {
        image: image_path,
        resolution,
        origin,
        negate,
        occupied_thresh,
        free_thresh,
        mode,
    })
}

/// Reads the next PGM header token, collecting comments.
fn pgm_token(bytes: &[u8], pos: &mut usize, comments: &mut Vec<String>) -> Option<String> {
    loop {
        while *pos < bytes.len() && bytes[*pos].is_ascii_whitespace() {
            *pos += 1;
        }
        if *pos < bytes.len() && bytes[*pos] == b'#' {
            let start = *pos + 1;
            while *pos < bytes.len() && bytes[*pos] != b'\n' && bytes[*pos] != b'\r' {
                *pos += 1;
            }
            comments.push(
                String::from_utf8_lossy(&bytes[start..*pos])
                    .trim()
                    .to_string(),
            );
            continue;
        }
        break;
    }
    let start = *pos;
    while *pos < bytes.len() && !bytes[*pos].is_ascii_whitespace() && bytes[*pos] != b'#' {
        *pos += 1;
    }
    (start < *pos).then(|| String::from_utf8_lossy(&bytes[start..*pos]).into_owned())
}

fn read_pgm(path: &Path, bytes: &[u8]) -> Result<MapImage, PlanError> {
    let mut pos = 0;
    let mut comments = Vec::new();
    let magic = pgm_token(bytes, &mut pos, &mut comments).unwrap_or_default();
    let mut field = |name: &str| -> Result<usize, PlanError> {
        let t = pgm_token(bytes, &mut pos, &mut comments)
            .ok_or_else(|| bad(path, name, "the PGM header ends early"))?;
        t.parse::<usize>().map_err(|_| {
            bad(
                path,
                name,
                format!("expected a positive integer, found {t:?}"),
            )
        })
    };
    let width = field("PGM width")?;
    let height = field("PGM height")?;
    let maxval = field("PGM maxval")?;
    if width == 0 || height == 0 {
        return Err(bad(
            path,
            "PGM size",
            format!("{width} × {height}: empty image"),
        ));
    }
    if maxval != 255 {
        return Err(bad(
            path,
            "PGM maxval",
            format!(
                "{maxval}: unsupported depth (only 8-bit PGMs, maxval 255, are read{})",
                if maxval > 255 {
                    "; this is a 16-bit PGM"
                } else {
                    ""
                }
            ),
        ));
    }
    let n = width
        .checked_mul(height)
        .ok_or_else(|| bad(path, "PGM size", "too large"))?;
    // Bounded by the file, not its header: a P5 raster is n bytes, a P2 value at least two
    // (a digit and a separator), so a header claiming more fails before allocating.
    let room = bytes.len().saturating_sub(pos);
    let room = if magic == "P5" { room } else { room / 2 + 1 };
    if n > room {
        return Err(bad(
            path,
            "PGM raster",
            format!(
                "{width} × {height} = {n} pixels expected, the file has room for at most {room}"
            ),
        ));
    }
    let data = if magic == "P5" {
        // Exactly one whitespace byte separates the header from the raster.
        let start = pos + 1;
        let raster = bytes.get(start..).unwrap_or(&[]);
        if raster.len() < n {
            return Err(bad(
                path,
                "PGM raster",
                format!(
                    "{width} × {height} = {n} bytes expected, found {}",
                    raster.len()
                ),
            ));
        }
        raster[..n].to_vec()
    } else {
        let mut data = Vec::with_capacity(n);
        for i in 0..n {
            let t = pgm_token(bytes, &mut pos, &mut comments).ok_or_else(|| {
                bad(
                    path,
                    "PGM raster",
                    format!("{n} values expected, found {i}"),
                )
            })?;
            let v = t.parse::<u16>().ok().filter(|v| *v <= 255).ok_or_else(|| {
                bad(
                    path,
                    "PGM raster",
                    format!("value {i}: {t:?} is not 0..=255"),
                )
            })?;
            data.push(v as u8);
        }
        data
    };
    Ok(MapImage {
        width,
        height,
        colour_channels: 1,
        has_alpha: false,
        data,
        comments,
    })
}

/// Reads a map image: PGM (P5/P2, maxval 255) or PNG (8-bit L, LA, RGB, RGBA).
pub fn read_image(path: &Path) -> Result<MapImage, PlanError> {
    let bytes = std::fs::read(path)
        .map_err(|e| bad(path, "file", format!("cannot read the map image: {e}")))?;
    decode_image(path, &bytes)
}

/// At most this many decoded bytes per byte of a compressed map image (PNG's deflate
/// reaches 1032:1, a uniform JPEG about 1500:1), and never more than [`MAX_DECODED_BYTES`]:
/// a header that claims a gigantic image fails before the allocation.
pub const MAX_DECODED_PER_FILE_BYTE: u64 = 4096;
/// The largest decoded map image: 512 MiB (an RGBA map of 11,585² cells).
pub const MAX_DECODED_BYTES: u64 = 512 << 20;

/// Decodes a map image's `bytes` (read from `path`, named in errors): PGM, PNG, BMP or JPEG.
pub fn decode_image(path: &Path, bytes: &[u8]) -> Result<MapImage, PlanError> {
    if bytes.starts_with(b"P5") || bytes.starts_with(b"P2") {
        return read_pgm(path, bytes);
    }
    if bytes.starts_with(b"P") && bytes.get(1).is_some_and(u8::is_ascii_digit) {
        return Err(bad(
            path,
            "PGM magic",
            format!(
                "{:?}: only grey PGMs (P5 binary, P2 ASCII) are read",
                String::from_utf8_lossy(&bytes[..2])
            ),
        ));
    }
    let undecodable = |e: image::ImageError| {
        bad(
            path,
            "image",
            format!("cannot decode (PGM, PNG, BMP or JPEG expected): {e}"),
        )
    };
    let mut reader = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| bad(path, "image", format!("cannot read: {e}")))?;
    let max_alloc = (bytes.len() as u64)
        .saturating_mul(MAX_DECODED_PER_FILE_BYTE)
        .min(MAX_DECODED_BYTES);
    let mut limits = image::Limits::default();
    limits.max_alloc = Some(max_alloc);
    reader.limits(limits);
    let img = reader.decode().map_err(|e| match e {
        // Say what the header claims: "memory limit exceeded" alone reads like our fault.
        image::ImageError::Limits(_) => {
            let claimed = image::ImageReader::new(std::io::Cursor::new(bytes))
                .with_guessed_format()
                .ok()
                .and_then(|r| r.into_dimensions().ok())
                .map_or_else(String::new, |(w, h)| format!("{w} × {h} pixels, "));
            bad(
                path,
                "image size",
                format!(
                    "the header claims {claimed}more than the {max_alloc} decoded bytes allowed \
                     for a {}-byte file (at most {MAX_DECODED_PER_FILE_BYTE} per byte)",
                    bytes.len()
                ),
            )
        }
        other => undecodable(other),
    })?;
    let (width, height) = (img.width() as usize, img.height() as usize);
    let (colour_channels, has_alpha, data) = match img {
        image::DynamicImage::ImageLuma8(i) => (1, false, i.into_raw()),
        image::DynamicImage::ImageLumaA8(i) => (1, true, i.into_raw()),
        image::DynamicImage::ImageRgb8(i) => (3, false, i.into_raw()),
        image::DynamicImage::ImageRgba8(i) => (3, true, i.into_raw()),
        other => {
            return Err(bad(
                path,
                "image depth",
                format!(
                    "{:?}: unsupported (only 8-bit grey, grey+alpha, RGB or RGBA images are read)",
                    other.color()
                ),
            ))
        }
    };
    Ok(MapImage {
        width,
        height,
        colour_channels,
        has_alpha,
        data,
        comments: Vec::new(),
    })
}

/// nav2's occupancy value of one pixel (`loadMapFromFile`, module doc). `colour` holds
/// the colour channels, `alpha` the alpha channel if the image has one (255 = opaque).
pub fn occupancy_of_pixel(yaml: &MapYaml, colour: &[u8], alpha: Option<u8>) -> i8 {
    // A grey pixel is R = G = B for ImageMagick: average three equal channels.
    let colour_sum: u32 = if colour.len() == 1 {
        3 * u32::from(colour[0])
    } else {
        colour.iter().map(|&c| u32::from(c)).sum()
    };
    let (sum, n) = match (yaml.mode, alpha) {
        (MapMode::Trinary, Some(a)) => (colour_sum + u32::from(a), 4u32),
        _ => (colour_sum, 3u32),
    };
    let shade = (f64::from(sum) / f64::from(n)) / 255.0;
    let occ = if yaml.negate { shade } else { 1.0 - shade };
    match yaml.mode {
        MapMode::Trinary => {
            if yaml.occupied_thresh < occ {
                OCC_OCCUPIED
            } else if occ < yaml.free_thresh {
                0
            } else {
                OCC_UNKNOWN
            }
        }
        MapMode::Scale => {
            if alpha.is_some_and(|a| a != 255) {
                OCC_UNKNOWN
            } else if yaml.occupied_thresh < occ {
                OCC_OCCUPIED
            } else if occ < yaml.free_thresh {
                0
            } else {
                let r = (occ - yaml.free_thresh) / (yaml.occupied_thresh - yaml.free_thresh);
                (r * 100.0).round_ties_even().clamp(0.0, 100.0) as i8
            }
        }
        MapMode::Raw => {
            let p = (shade * 255.0).round();
            if (0.0..=100.0).contains(&p) {
                p as i8
            } else {
                OCC_UNKNOWN
            }
        }
    }
}

/// nav2's static-layer cost of an occupancy value (module doc, step 5).
pub fn cost_of_occupancy(v: i8) -> u8 {
    if v < 0 {
        // -1 read as an unsigned char is 255 = unknown_cost_value; other negative values
        // (never produced by map_server) are >= the lethal threshold as unsigned chars.
        if v == OCC_UNKNOWN {
            trackletmapper_core::costmap::COST_NO_INFORMATION
        } else {
            trackletmapper_core::costmap::COST_LETHAL
        }
    } else if v >= OCC_OCCUPIED {
        trackletmapper_core::costmap::COST_LETHAL
    } else {
        (f64::from(v) / 100.0 * 254.0) as u8
    }
}

/// Reads a map_server map (YAML + image) into occupancy and nav2 costs (module doc).
pub fn read_map_server(yaml_path: &Path, meaning: PixelMeaning) -> Result<MapServerMap, PlanError> {
    let yaml = read_yaml(yaml_path)?;
    let img = read_image(&yaml.image)?;
    let ours = img
        .comments
        .iter()
        .any(|c| c.contains(TRACKLETMAPPER_PGM_COMMENT));
    let as_costs = match meaning {
        PixelMeaning::Occupancy => false,
        PixelMeaning::Costs => true,
        PixelMeaning::Auto => ours && yaml.mode == MapMode::Raw,
    };
    if as_costs && (yaml.mode != MapMode::Raw || img.colour_channels != 1 || img.has_alpha) {
        return Err(bad(
            yaml_path,
            "mode",
            "pixels can be read as nav2 costs only from a grey image in mode raw",
        ));
    }
    let (w, h) = (img.width, img.height);
    let stride = img.colour_channels + usize::from(img.has_alpha);
    let mut occupancy = (!as_costs).then(|| vec![OCC_UNKNOWN; w * h]);
    let mut costs = vec![0u8; w * h];
    for row in 0..h {
        // Image row 0 is the top; grid row 0 the bottom.
        let grid_row = h - 1 - row;
        for col in 0..w {
            let p = (row * w + col) * stride;
            let Some(px) = img.data.get(p..p + stride) else {
                return Err(bad(&yaml.image, "image", "truncated pixel data"));
            };
            let i = grid_row * w + col;
            if let Some(occ) = occupancy.as_mut() {
                let alpha = img.has_alpha.then(|| px[stride - 1]);
                let v = occupancy_of_pixel(&yaml, &px[..img.colour_channels], alpha);
                occ[i] = v;
                costs[i] = cost_of_occupancy(v);
            } else {
                costs[i] = px[0];
            }
        }
    }
    Ok(MapServerMap {
        yaml_path: yaml_path.to_path_buf(),
        yaml,
        width: w,
        height: h,
        occupancy,
        costs,
        pixels_are_costs: as_costs,
    })
}

/// A grid of nav2 costs to export (row 0 = bottom, `origin` = its south-west corner).
#[derive(Clone, Copy, Debug)]
pub struct CostLayer<'a> {
    pub costs: &'a [u8],
    pub width: usize,
    pub height: usize,
    pub resolution: f64,
    pub origin: (f64, f64),
}

/// Writes a [`CostLayer`] as a `mode: raw` map_server map `dir/NAME.pgm` + `dir/NAME.yaml`
/// whose pixels are the costs (the format of `trackletmapper map`'s `costmap.pgm`, read
/// back as costs by [`PixelMeaning::Auto`]); `what` goes into the YAML's comment.
pub fn write_cost_map(
    dir: &Path,
    name: &str,
    layer: &CostLayer<'_>,
    what: &str,
) -> Result<(), PlanError> {
    let CostLayer {
        costs,
        width,
        height,
        resolution,
        origin,
    } = *layer;
    let mut pgm = format!(
        "P5\n# {TRACKLETMAPPER_PGM_COMMENT} (nav2 costs, mode raw)\n{width} {height}\n255\n"
    )
    .into_bytes();
    for row in (0..height).rev() {
        pgm.extend_from_slice(costs.get(row * width..(row + 1) * width).unwrap_or(&[]));
    }
    let pgm_name = format!("{name}.pgm");
    crate::fsutil::write_bytes_atomic(&dir.join(&pgm_name), &pgm)?;
    let yaml = format!(
        "# ROS map_server map of the TrackletMapper costmap: pixel = nav2 cost (0 free ... 252,\n\
         # 253 inscribed, 254 lethal, 255 no information). {what}\n\
         image: {pgm_name}\nmode: raw\nresolution: {resolution}\norigin: [{}, {}, 0.0]\nnegate: 0\n\
         occupied_thresh: 0.65\nfree_thresh: 0.196\n",
        origin.0, origin.1
    );
    crate::fsutil::write_bytes_atomic(&dir.join(format!("{name}.yaml")), yaml.as_bytes())?;
    Ok(())
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    fn yaml(mode: MapMode, negate: bool) -> MapYaml {
        MapYaml {
            image: PathBuf::from("x.pgm"),
            resolution: 0.1,
            origin: [0.0; 3],
            negate,
            occupied_thresh: 0.65,
            free_thresh: 0.196,
            mode,
        }
    }

    #[test]
    fn pixel_rules() {
        let t = yaml(MapMode::Trinary, false);
        assert_eq!(occupancy_of_pixel(&t, &[0], None), 100);
        assert_eq!(occupancy_of_pixel(&t, &[254], None), 0);
        assert_eq!(occupancy_of_pixel(&t, &[205], None), -1);
        let n = yaml(MapMode::Trinary, true);
        assert_eq!(occupancy_of_pixel(&n, &[0], None), 0);
        assert_eq!(occupancy_of_pixel(&n, &[255], None), 100);
        let s = yaml(MapMode::Scale, false);
        assert_eq!(occupancy_of_pixel(&s, &[128], None), 67);
        assert_eq!(occupancy_of_pixel(&s, &[128], Some(254)), -1);
        let r = yaml(MapMode::Raw, true);
        assert_eq!(occupancy_of_pixel(&r, &[100], None), 100);
        assert_eq!(occupancy_of_pixel(&r, &[101], None), -1);
        assert_eq!(cost_of_occupancy(-1), 255);
        assert_eq!(cost_of_occupancy(100), 254);
        assert_eq!(cost_of_occupancy(99), 251);
        assert_eq!(cost_of_occupancy(50), 127);
    }

    #[test]
    fn a_header_claiming_a_gigantic_image_fails_before_allocating() {
        let path = Path::new("huge.pgm");
        for bytes in [
            &b"P5 100000 100000 255\n\0\0"[..],
            &b"P2 100000 100000 255\n0 0 0"[..],
        ] {
            let e = decode_image(path, bytes)
                .err()
                .map(|e| e.to_string())
                .unwrap_or_default();
            assert!(
                e.contains("huge.pgm") && e.contains("room for at most"),
                "{e}"
            );
        }
        // A PNG header claiming 100000 × 100000 (IHDR only): refused by the decode limit.
        let mut png = Vec::new();
        png.extend_from_slice(b"\x89PNG\r\n\x1a\n\0\0\0\x0dIHDR");
        png.extend_from_slice(&100_000u32.to_be_bytes());
        png.extend_from_slice(&100_000u32.to_be_bytes());
        png.extend_from_slice(&[8, 0, 0, 0, 0]);
        let crc = !png[12..].iter().fold(!0u32, |c, &b| {
            (0..8).fold(c ^ u32::from(b), |c, _| {
                (c >> 1) ^ (0xEDB8_8320 & (c & 1).wrapping_neg())
            })
        });
        png.extend_from_slice(&crc.to_be_bytes());
        assert!(decode_image(Path::new("huge.png"), &png).is_err());
    }

    #[test]
    fn flat_yaml() {
        let p = Path::new("m.yaml");
        let e = parse_flat_yaml(
            p,
            "image: 'a #b.pgm'  # comment\norigin: [1, -2.5, 0]\n# x\nmode: raw\n",
        )
        .unwrap();
        assert_eq!(e[0], ("image".into(), YamlValue::Scalar("a #b.pgm".into())));
        assert_eq!(
            e[1].1,
            YamlValue::List(vec!["1".into(), "-2.5".into(), "0".into()])
        );
        assert!(parse_flat_yaml(p, "a: 1\na: 2\n").is_err());
        assert!(parse_flat_yaml(p, "origin:\n  - 1\n").is_err());
    }
}
