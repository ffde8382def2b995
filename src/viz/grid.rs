//! A grid of square grey tiles drawn 3x, separated by white gaps; a missing
//! tile (an absent input) is drawn dark blue.

use crate::{Error, Result};
use image::{Rgb, RgbImage};
use std::path::Path;

const ZOOM: u32 = 3;
const GAP: u32 = 4;
const EMPTY: Rgb<u8> = Rgb([24, 28, 64]);
const BACKGROUND: Rgb<u8> = Rgb([255, 255, 255]);

/// Tiles (row-major grey values in [0, 1], `side` x `side`) in rows; an
/// extra gap before column `split` sets inputs apart from outputs (0: none).
pub fn grid(rows: &[Vec<Option<&[f32]>>], side: usize, split: usize) -> RgbImage {
    let cols = rows.iter().map(Vec::len).max().unwrap_or(0) as u32;
    let tile = side as u32 * ZOOM;
    let extra = if split > 0 && (split as u32) < cols { 2 * GAP } else { 0 };
    let w = cols * (tile + GAP) + GAP + extra;
    let h = rows.len() as u32 * (tile + GAP) + GAP;
    let mut img = RgbImage::from_pixel(w.max(1), h.max(1), BACKGROUND);
    for (r, row) in rows.iter().enumerate() {
        for (c, t) in row.iter().enumerate() {
            let x0 = GAP + c as u32 * (tile + GAP) + if c >= split { extra } else { 0 };
            let y0 = GAP + r as u32 * (tile + GAP);
            for y in 0..tile {
                for x in 0..tile {
                    let px = match t {
                        Some(im) => {
                            let v = (im[(y / ZOOM) as usize * side + (x / ZOOM) as usize].clamp(0.0, 1.0) * 255.0)
                                .round() as u8;
                            Rgb([v, v, v])
                        }
                        None => EMPTY,
                    };
                    img.put_pixel(x0 + x, y0 + y, px);
                }
            }
        }
    }
    img
}

/// Writes a PNG atomically (never a half-written file).
pub fn save_png(img: &RgbImage, path: &Path) -> Result<()> {
    let mut bytes = std::io::Cursor::new(Vec::new());
    img.write_to(&mut bytes, image::ImageFormat::Png)
        .map_err(|e| Error::file(path, format!("cannot encode PNG: {e}")))?;
    crate::fsutil::write_atomic(path, bytes.get_ref())
}
