//! Target `map_server`: the map_server YAML parser and map image decoder
//! (`plan::map_server::{parse_yaml, decode_image}`: PGM P5/P2 by hand, PNG, BMP, JPEG
//! through the `image` crate), then nav2's pixel → occupancy → cost rules on every pixel.
//!
//! Properties: no panic; errors name the file; a decoded image holds exactly width ×
//! height × channels bytes and never more than the stated limit derived from the file's
//! size (a header claiming 100000 × 100000 fails before allocating); occupancy is in
//! {−1} ∪ 0..=100 and its cost in 0..=255 with −1 → 255, 100 → 254.
//!
//! The first byte splits the input: that many (× 4) bytes of YAML text, the rest an image.

use std::path::Path;

use trackletmapper::plan::map_server::{
    cost_of_occupancy, decode_image, occupancy_of_pixel, parse_yaml, MAX_DECODED_BYTES,
    MAX_DECODED_PER_FILE_BYTE,
};

pub fn check(data: &[u8]) {
    let Some((&split, rest)) = data.split_first() else {
        return;
    };
    let cut = (usize::from(split) * 4).min(rest.len());
    let (yaml, image) = rest.split_at(cut);
    let yaml_path = Path::new("fuzz/map.yaml");
    let parsed = parse_yaml(yaml_path, &String::from_utf8_lossy(yaml));
    if let Err(e) = &parsed {
        assert!(e.to_string().contains("map.yaml"), "{e}");
    }
    let image_path = Path::new("fuzz/map.img");
    let img = match decode_image(image_path, image) {
        Ok(img) => img,
        Err(e) => {
            assert!(e.to_string().contains("map.img"), "{e}");
            return;
        }
    };
    let channels = img.colour_channels + usize::from(img.has_alpha);
    assert_eq!(img.data.len(), img.width * img.height * channels);
    let limit = (image.len() as u64 * MAX_DECODED_PER_FILE_BYTE).min(MAX_DECODED_BYTES);
    assert!(img.data.len() as u64 <= limit.max(image.len() as u64));
    let Ok(yaml) = parsed else {
        return;
    };
    for px in img.data.chunks_exact(channels) {
        let (colour, alpha) = if img.has_alpha {
            (&px[..channels - 1], px.last().copied())
        } else {
            (px, None)
        };
        let occ = occupancy_of_pixel(&yaml, colour, alpha);
        assert!(occ == -1 || (0..=100).contains(&occ), "{occ}");
        let cost = cost_of_occupancy(occ);
        match occ {
            -1 => assert_eq!(cost, 255),
            100 => assert_eq!(cost, 254),
            _ => assert!(cost <= 251),
        }
    }
}
