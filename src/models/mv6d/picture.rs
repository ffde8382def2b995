//! Pose overlays (as Fig. 4.9 and B.3 show results): a view's RGB image with
//! the contour of every object's model drawn at its ground-truth pose (green)
//! and at the estimated pose (a colour per object), enlarged to at least 480
//! pixels wide so that thin contours stay visible.

use crate::data::bop::Rgb8;
use crate::data::mesh::Mesh;
use crate::data::raster::{Pinhole, Placed, rasterize};
use crate::data::rgbd_scene::Rigid;
use crate::{Error, Result};
use std::collections::BTreeMap;
use std::path::Path;

const GT_COLOUR: [u8; 3] = [40, 230, 60];
/// Estimate colours, by object id.
const PALETTE: [[u8; 3]; 8] = [
    [255, 60, 60],
    [60, 140, 255],
    [255, 200, 40],
    [230, 80, 230],
    [40, 230, 230],
    [255, 140, 40],
    [160, 100, 255],
    [255, 255, 255],
];

/// The models of a dataset as meshes in metres, for drawing.
pub fn load_meshes(dataset: &Path, ids: &[u32]) -> Result<BTreeMap<u32, Mesh>> {
    ids.iter()
        .map(|&id| {
            Ok((
                id,
                crate::data::mesh::read_ply(&dataset.join("models").join(format!("obj_{id:06}.ply")))?.scaled(0.001),
            ))
        })
        .collect()
}

/// The silhouette boundary of a mesh placed in a camera: pixels of the mask with a neighbour outside it.
fn contour(cam: &Pinhole, mesh: &Mesh, pose: &Rigid) -> Vec<usize> {
    let f = rasterize(cam, &[Placed { mesh, r: pose.r, t: pose.t, id: 1 }], 2);
    let (w, h) = (cam.width, cam.height);
    let inside =
        |x: i64, y: i64| x >= 0 && y >= 0 && x < w as i64 && y < h as i64 && f.ids[y as usize * w + x as usize] == 1;
    (0..w * h)
        .filter(|&i| {
            let (x, y) = ((i % w) as i64, (i / w) as i64);
            inside(x, y) && [(1, 0), (-1, 0), (0, 1), (0, -1)].iter().any(|(dx, dy)| !inside(x + dx, y + dy))
        })
        .collect()
}

/// One view with contours: `truth` and `estimates` are (object id, model to this camera).
pub fn overlay(
    rgb: &Rgb8,
    cam: &Pinhole,
    meshes: &BTreeMap<u32, Mesh>,
    truth: &[(u32, Rigid)],
    estimates: &[(u32, Rigid)],
) -> Rgb8 {
    let mut img = rgb.clone();
    // Dim the photo a little so that the contours stand out.
    for x in img.data.iter_mut() {
        *x = (*x as f32 * 0.75) as u8;
    }
    let mut paint = |pixels: Vec<usize>, c: [u8; 3]| {
        for p in pixels {
            img.data[p * 3..p * 3 + 3].copy_from_slice(&c);
        }
    };
    for (id, pose) in truth {
        if let Some(m) = meshes.get(id) {
            paint(contour(cam, m, pose), GT_COLOUR);
        }
    }
    for (id, pose) in estimates {
        if let Some(m) = meshes.get(id) {
            paint(contour(cam, m, pose), PALETTE[*id as usize % PALETTE.len()]);
        }
    }
    enlarge(&img, 480)
}

/// Nearest-neighbour enlargement by the smallest integer factor reaching `min_width`.
pub fn enlarge(img: &Rgb8, min_width: usize) -> Rgb8 {
    let f = min_width.div_ceil(img.width.max(1)).max(1);
    let (w, h) = (img.width * f, img.height * f);
    let mut data = Vec::with_capacity(w * h * 3);
    for y in 0..h {
        for x in 0..w {
            let s = ((y / f) * img.width + x / f) * 3;
            data.extend_from_slice(&img.data[s..s + 3]);
        }
    }
    Rgb8 { width: w, height: h, data }
}

/// Images side by side (same height), with a 4-pixel gap.
pub fn side_by_side(images: &[Rgb8]) -> Result<Rgb8> {
    let h = images.first().map(|i| i.height).ok_or_else(|| Error::Invalid("no image to lay out".into()))?;
    let gap = 4;
    let w: usize = images.iter().map(|i| i.width).sum::<usize>() + gap * (images.len() - 1);
    let mut data = vec![255u8; w * h * 3];
    let mut x0 = 0;
    for img in images {
        for y in 0..h.min(img.height) {
            let dst = (y * w + x0) * 3;
            data[dst..dst + img.width * 3].copy_from_slice(&img.data[y * img.width * 3..(y + 1) * img.width * 3]);
        }
        x0 += img.width + gap;
    }
    Ok(Rgb8 { width: w, height: h, data })
}

/// A scene's views as a contact sheet: the RGB images above, the depth maps
/// (hue from red near to blue far, black where the sensor gave none) and the
/// visible instance masks below.
pub fn scene_sheet(scene: &super::sample::LoadedScene) -> Result<Rgb8> {
    let mut rows = [Vec::new(), Vec::new(), Vec::new()];
    for v in &scene.views {
        let (w, h) = (v.width, v.height);
        rows[0].push(enlarge(&Rgb8 { width: w, height: h, data: v.rgb.clone() }, 320));
        let valid: Vec<f32> = v.depth.iter().copied().filter(|&d| d > 0.0).collect();
        let (lo, hi) = valid.iter().fold((f32::INFINITY, 0.0f32), |(a, b), &d| (a.min(d), b.max(d)));
        let depth: Vec<u8> = v
            .depth
            .iter()
            .flat_map(|&d| {
                if d > 0.0 { crate::viz::bev::hsv(0.66 * (d - lo) / (hi - lo).max(1e-6), 0.8, 1.0) } else { [0; 3] }
            })
            .collect();
        rows[1].push(enlarge(&Rgb8 { width: w, height: h, data: depth }, 320));
        let masks: Vec<u8> = v
            .instance
            .iter()
            .flat_map(|&i| if i == 0 { [30; 3] } else { crate::viz::bev::hsv((i as f32 * 0.618).fract(), 0.7, 1.0) })
            .collect();
        rows[2].push(enlarge(&Rgb8 { width: w, height: h, data: masks }, 320));
    }
    let rows: Vec<Rgb8> = rows.iter().map(|r| side_by_side(r)).collect::<Result<_>>()?;
    let w = rows[0].width;
    let mut data = Vec::new();
    for (i, r) in rows.iter().enumerate() {
        data.extend_from_slice(&r.data);
        if i + 1 < rows.len() {
            data.extend(std::iter::repeat_n(255u8, w * 4 * 3));
        }
    }
    let h = data.len() / (w * 3);
    Ok(Rgb8 { width: w, height: h, data })
}
