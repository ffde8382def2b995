//! Pictures: the Fig. 5.3-style grid (rows K = 0..3: the views, the target,
//! samples) and `percept fuse`'s completions of a user's images. Tiles are
//! 32x32 grey images drawn 3x; a missing view is a dark blue tile.

use super::job::task_inputs;
use crate::data::fusion::{MAX_VIEWS, Task};
use crate::data::mnist::{PIXELS, SIDE};
use crate::graph::Executor;
use crate::tensor::Tensor;
use crate::{Error, Result};
use image::{Rgb, RgbImage};
use std::path::Path;

const ZOOM: u32 = 3;
const GAP: u32 = 4;
const EMPTY: Rgb<u8> = Rgb([24, 28, 64]);
const BACKGROUND: Rgb<u8> = Rgb([255, 255, 255]);

/// Tiles in rows (None: an empty slot), separated by gaps; an extra gap
/// before column `split` sets the inputs apart from the outputs.
pub fn grid(rows: &[Vec<Option<[f32; PIXELS]>>], split: usize) -> RgbImage {
    let cols = rows.iter().map(Vec::len).max().unwrap_or(0) as u32;
    let tile = SIDE as u32 * ZOOM;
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
                            let v = (im[(y / ZOOM) as usize * SIDE + (x / ZOOM) as usize].clamp(0.0, 1.0) * 255.0).round() as u8;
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

/// `samples` mean images for each task given its first `k` views (offsets 0..samples).
pub fn sample_means<G: Executor>(generate: &mut G, batch: usize, tasks: &[Task], k: usize, samples: usize) -> Result<Vec<Vec<[f32; PIXELS]>>> {
    let mut out = vec![Vec::new(); tasks.len()];
    for (ci, chunk) in tasks.chunks(batch).enumerate() {
        let mut padded = chunk.to_vec();
        padded.resize(batch, chunk[0].clone());
        for s in 0..samples {
            let inputs = task_inputs(&padded, k, 1000 + s as u64, false)?;
            let feed: Vec<(&str, &Tensor)> = inputs.iter().map(|(n, t)| (n.as_str(), t)).collect();
            let res = generate.run(&feed)?;
            let mean = res.get("mean")?.as_f32()?;
            for i in 0..chunk.len() {
                let mut im = [0.0f32; PIXELS];
                im.copy_from_slice(&mean[i * PIXELS..(i + 1) * PIXELS]);
                out[ci * batch + i].push(im);
            }
        }
    }
    Ok(out)
}

/// Fig. 5.3: for K = 0..3, `per_k` rows of [views (K shown), target, 3 samples].
pub fn figure<G: Executor>(generate: &mut G, batch: usize, tasks: &[Task], per_k: usize) -> Result<RgbImage> {
    let mut rows = Vec::new();
    for k in 0..=MAX_VIEWS {
        let chosen: Vec<Task> = tasks.iter().skip(k * per_k).take(per_k).cloned().collect();
        let samples = sample_means(generate, batch, &chosen, k, 3)?;
        for (t, s) in chosen.iter().zip(samples) {
            let mut row: Vec<Option<[f32; PIXELS]>> = (0..MAX_VIEWS).map(|v| (v < k).then_some(t.views[v])).collect();
            row.push(Some(t.target));
            row.extend(s.into_iter().map(Some));
            rows.push(row);
        }
    }
    Ok(grid(&rows, MAX_VIEWS))
}

/// Writes a PNG atomically.
pub fn save_png(img: &RgbImage, path: &Path) -> Result<()> {
    let mut bytes = std::io::Cursor::new(Vec::new());
    img.write_to(&mut bytes, image::ImageFormat::Png).map_err(|e| Error::file(path, format!("cannot encode PNG: {e}")))?;
    crate::fsutil::write_atomic(path, bytes.get_ref())
}

/// A user's image as a 32x32 grey view in [0, 1]: any size or colour type is
/// converted to grey and resized (triangle filter).
pub fn load_view(path: &Path) -> Result<[f32; PIXELS]> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let img = image::load_from_memory(&bytes).map_err(|e| Error::file(path, format!("not a readable image: {e}")))?;
    let grey = image::imageops::resize(&img.to_luma8(), SIDE as u32, SIDE as u32, image::imageops::FilterType::Triangle);
    let mut out = [0.0f32; PIXELS];
    for (o, p) in out.iter_mut().zip(grey.pixels()) {
        *o = p.0[0] as f32 / 255.0;
    }
    Ok(out)
}

/// `percept fuse`: completions of 0-3 user views. Row 1: the views; then
/// the samples, four per row.
pub fn fuse<G: Executor>(generate: &mut G, views: &[[f32; PIXELS]], samples: usize) -> Result<(RgbImage, Vec<[f32; PIXELS]>)> {
    if views.len() > MAX_VIEWS {
        return Err(Error::Invalid(format!("at most {MAX_VIEWS} input images, got {}", views.len())));
    }
    let mut task = Task { target: [0.0; PIXELS], views: [[0.0; PIXELS]; MAX_VIEWS] };
    for (slot, v) in task.views.iter_mut().zip(views) {
        *slot = *v;
    }
    let means = sample_means(generate, 1, &[task], views.len(), samples)?.remove(0);
    let mut rows: Vec<Vec<Option<[f32; PIXELS]>>> = vec![(0..MAX_VIEWS).map(|v| views.get(v).copied()).collect()];
    for chunk in means.chunks(4) {
        rows.push(chunk.iter().copied().map(Some).collect());
    }
    Ok((grid(&rows, 0), means))
}
