//! SyMFM6D's XYZ-map ops as bench cases, on the XYZ maps of a fixcam scene
//! rendered in memory (3 views, in the first camera's frame, NaN without
//! depth): xyz_resize to the CNN levels, and pixel_knn (K = 16) of the fused
//! cloud's points against every level's pixels, brute force and grid.

use super::{Case, single};
use crate::Result;
use crate::data::rgbd_scene::Preset;
use crate::models::mv6d::sample::synthetic_scene;
use crate::ops::Op;
use crate::ops::neighbors::Search;
use crate::ops::xyz_maps::{PixelKnn, XyzResize};
use crate::tensor::{DType, Tensor};
use std::sync::Arc;

/// The XYZ maps [V, 3, h, w] of scene 0 of the fixcam preset (seed 7) at w x h.
pub fn scene_maps(w: usize, h: usize) -> Result<Tensor> {
    let (scene, _) = synthetic_scene(Preset::FixCam, 7, 0, w, h)?;
    let reference = scene.views[0].w2c;
    let mut maps = Vec::with_capacity(scene.views.len() * 3 * w * h);
    for v in &scene.views {
        let to_ref = reference.after(&v.w2c.inverse());
        let k = [v.k[0], 0.0, v.k[2], 0.0, v.k[1], v.k[3], 0.0, 0.0, 1.0];
        let points: Vec<[f32; 3]> = (0..w * h)
            .map(|p| match v.depth[p] {
                z if z > 0.0 => {
                    let local = crate::ops::normals::point_at(&k, p % w, p / w, z);
                    (to_ref.r * glam::Vec3::from(local) + to_ref.t).to_array()
                }
                _ => [f32::NAN; 3],
            })
            .collect();
        for c in 0..3 {
            maps.extend(points.iter().map(|q| q[c]));
        }
    }
    Tensor::from_f32([scene.views.len(), 3, h, w], maps)
}

/// `n` of the maps' valid pixels, evenly spaced (repeating when there are fewer): a fused cloud of the scene.
fn cloud_of(maps: &Tensor, n: usize) -> Result<Tensor> {
    let d = maps.dims();
    let (hw, m) = (d[2] * d[3], maps.as_f32()?);
    let valid: Vec<[f32; 3]> = (0..d[0] * hw)
        .map(|e| {
            let at = (e / hw) * 3 * hw + e % hw;
            [m[at], m[at + hw], m[at + 2 * hw]]
        })
        .filter(|q| q.iter().all(|v| v.is_finite()))
        .collect();
    let pick = |i: usize| if n <= valid.len() { i * valid.len() / n } else { i % valid.len() };
    let v = (0..n).flat_map(|i| valid[pick(i)]).collect();
    Tensor::from_f32([1, n, 3], v)
}

pub fn cases() -> Result<Vec<Case>> {
    // 160 x 120 maps: stride 2 gives the 80 x 60 level, 4 and 8 the coarser ones.
    let fine = scene_maps(160, 120)?;
    let mut v = Vec::new();
    for stride in [2, 4, 8] {
        let x = crate::ops::xyz_maps::maps_with_holes([3, 3, 120, 160], -1.0, 1.0, 20, 2200);
        v.push(single(
            &format!("xyz_resize 3x3x120x160 stride {stride}"),
            |g| {
                let xi = g.input("x", DType::F32, [3, 3, 120, 160])?;
                Ok((vec![("x".into(), x)], g.xyz_resize(xi, stride)?))
            },
            false,
        )?);
    }
    for (stride, counts) in [(2, &[3072, 12288][..]), (4, &[3072][..]), (8, &[3072][..])] {
        let maps = XyzResize { stride }.cpu(&[&fine])?.remove(0);
        let (h, w) = (maps.dims()[2], maps.dims()[3]);
        for &n in counts {
            let points = cloud_of(&fine, n)?;
            for search in [Search::Brute, Search::Grid] {
                let (p, m) = (points.clone(), maps.clone());
                v.push(single(
                    &format!("pixel_knn k=16 {search:?} N={n} vs 3x{w}x{h} pixels"),
                    |g| {
                        let pi = g.input("points", DType::F32, [1, n, 3])?;
                        let mi = g.input("maps", DType::F32, [3, 3, h, w])?;
                        let out = g.apply(Arc::new(PixelKnn { views: 3, k: 16, search }), &[pi, mi])?;
                        Ok((vec![("points".into(), p), ("maps".into(), m)], out[0]))
                    },
                    false,
                )?);
            }
        }
    }
    Ok(v)
}
