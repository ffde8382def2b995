//! Pictures: the Fig. 5.3-style grid (rows K = 0..3: the views, the target,
//! samples) and `percept fuse`'s completions of a user's images, drawn by
//! `viz::grid` (a missing view is a dark blue tile).

use super::job::run_tasks;
use crate::data::fusion::{MAX_VIEWS, Task};
use crate::data::mnist::{PIXELS, SIDE};
use crate::graph::Executor;
use crate::viz;
use crate::{Error, Result};
use image::RgbImage;
use std::path::Path;

fn tiles(rows: &[Vec<Option<[f32; PIXELS]>>], split: usize) -> RgbImage {
    let refs: Vec<Vec<Option<&[f32]>>> =
        rows.iter().map(|r| r.iter().map(|t| t.as_ref().map(|a| &a[..])).collect()).collect();
    viz::grid(&refs, SIDE, split)
}

pub use viz::save_png;

/// `samples` mean images for each task given its first `k` views (offsets 0..samples).
pub fn sample_means<G: Executor>(
    generate: &mut G,
    batch: usize,
    tasks: &[Task],
    k: usize,
    samples: usize,
) -> Result<Vec<Vec<[f32; PIXELS]>>> {
    let mut out = vec![Vec::new(); tasks.len()];
    for (ci, chunk) in tasks.chunks(batch).enumerate() {
        for s in 0..samples {
            let res = run_tasks(generate, batch, chunk, k, 1000 + s as u64, false)?;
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
    let shown = (MAX_VIEWS + 1) * per_k;
    for k in 0..=MAX_VIEWS {
        // Tasks spread over the list (the test targets are sorted by class).
        let chosen: Vec<Task> = (0..per_k).map(|j| tasks[(k * per_k + j) * tasks.len() / shown].clone()).collect();
        let samples = sample_means(generate, batch, &chosen, k, 3)?;
        for (t, s) in chosen.iter().zip(samples) {
            let mut row: Vec<Option<[f32; PIXELS]>> = (0..MAX_VIEWS).map(|v| (v < k).then_some(t.views[v])).collect();
            row.push(Some(t.target));
            row.extend(s.into_iter().map(Some));
            rows.push(row);
        }
    }
    Ok(tiles(&rows, MAX_VIEWS))
}

/// The largest side of an image `load_view` decodes.
pub const MAX_VIEW_SIDE: u32 = 8192;

/// A user's image as a 32x32 grey view in [0, 1]: any size or colour type is
/// converted to grey and resized (triangle filter).
pub fn load_view(path: &Path) -> Result<[f32; PIXELS]> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    view_from_bytes(&bytes).map_err(|m| Error::file(path, m))
}

/// `load_view` on the bytes of an image file (PNG or any common format).
pub fn view_from_bytes(bytes: &[u8]) -> std::result::Result<[f32; PIXELS], String> {
    // The size first, from the header: a view is shrunk to 32x32 anyway, so
    // a huge image is refused before it is decoded.
    let reader = || {
        image::ImageReader::new(std::io::Cursor::new(bytes))
            .with_guessed_format()
            .map_err(|e| format!("not a readable image: {e}"))
    };
    let (w, h) = reader()?.into_dimensions().map_err(|e| format!("not a readable image: {e}"))?;
    if w.max(h) > MAX_VIEW_SIDE {
        return Err(format!("is {w}x{h} pixels; views may be at most {MAX_VIEW_SIDE} pixels on a side"));
    }
    let img = reader()?.decode().map_err(|e| format!("not a readable image: {e}"))?;
    let grey =
        image::imageops::resize(&img.to_luma8(), SIDE as u32, SIDE as u32, image::imageops::FilterType::Triangle);
    let mut out = [0.0f32; PIXELS];
    for (o, p) in out.iter_mut().zip(grey.pixels()) {
        *o = p.0[0] as f32 / 255.0;
    }
    Ok(out)
}

/// `percept fuse`: completions of 0-3 user views. Row 1: the views; then
/// the samples, four per row.
pub fn fuse<G: Executor>(
    generate: &mut G,
    views: &[[f32; PIXELS]],
    samples: usize,
) -> Result<(RgbImage, Vec<[f32; PIXELS]>)> {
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
    Ok((tiles(&rows, 0), means))
}
