//! `depth_normals`: a surface normal per pixel of depth maps [V, H, W] (m)
//! with intrinsics [V, 3, 3], in each camera's frame: the point cloud
//! features of MV6D (sec. 4.4.1; PVN3D and FFB6D feed normals too). Kernel:
//! shaders/normals.wgsl.
//!
//! Pinned:
//! - A pixel's point is unproject_depth's: y_n = (v - cy) / fy,
//!   x_n = (u - cx - skew y_n) / fx, p = (x_n z, y_n z, z).
//! - Differences along each image axis: next - previous where both
//!   neighbours have depth, else the one-sided difference with the one that
//!   has (next - p or p - previous); n = d_u x d_v, normalised.
//! - Facing the camera: n . p <= 0 (flipped otherwise).
//! - No depth (not positive or not finite): normal (0, 0, 0). Depth but no
//!   neighbour with depth along an axis, or a zero cross product: the
//!   normal faces the camera along the ray, -p / |p|.

use super::Attrs;
use super::kernel::u32_of;
use super::testdata::uniform;
use super::uniforms::NormalParams;
use super::{Dispatch, EncodeCtx, Op, OpRef, OpSpec, Sample, Slot, Tol, expect_inputs};
use crate::graph::{Graph, ValueId};
use crate::tensor::{DType, Tensor, TensorInfo};
use crate::{Result, shape_err};
use std::sync::Arc;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DepthNormals;

fn has_depth(z: f32) -> bool {
    z > 0.0 && z < 3e38
}

/// The camera-frame point of pixel (x, y) at depth z (`unproject_depth`'s formula; `k` row-major 3x3).
pub fn point_at(k: &[f32], x: usize, y: usize, z: f32) -> [f32; 3] {
    let yn = (y as f32 - k[5]) / k[4];
    let xn = (x as f32 - k[2] - k[1] * yn) / k[0];
    [xn * z, yn * z, z]
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// The normal of pixel (x, y) of one view's depth map (`depth` [H, W], `k` row-major 3x3): see the module notes.
pub fn normal_at(depth: &[f32], w: usize, h: usize, k: &[f32], x: usize, y: usize) -> [f32; 3] {
    let z = depth[y * w + x];
    if !has_depth(z) {
        return [0.0; 3];
    }
    let p = point_at(k, x, y, z);
    let at = |xx: i64, yy: i64| -> Option<[f32; 3]> {
        if xx < 0 || yy < 0 || xx >= w as i64 || yy >= h as i64 {
            return None;
        }
        let zz = depth[yy as usize * w + xx as usize];
        has_depth(zz).then(|| point_at(k, xx as usize, yy as usize, zz))
    };
    let diff = |prev: Option<[f32; 3]>, next: Option<[f32; 3]>| match (prev, next) {
        (Some(a), Some(b)) => Some(sub(b, a)),
        (None, Some(b)) => Some(sub(b, p)),
        (Some(a), None) => Some(sub(p, a)),
        (None, None) => None,
    };
    let (x, y) = (x as i64, y as i64);
    let du = diff(at(x - 1, y), at(x + 1, y));
    let dv = diff(at(x, y - 1), at(x, y + 1));
    let norm2 = |v: [f32; 3]| (v[0] * v[0] + v[1] * v[1]) + v[2] * v[2];
    let mut n = match (du, dv) {
        (Some(a), Some(b)) => {
            let c = [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
            let l2 = norm2(c);
            (l2 > 0.0 && l2 < 3e38).then(|| c.map(|v| v / l2.sqrt()))
        }
        _ => None,
    }
    .unwrap_or_else(|| {
        let l = norm2(p).sqrt();
        p.map(|v| -v / l)
    });
    if (n[0] * p[0] + n[1] * p[1]) + n[2] * p[2] > 0.0 {
        n = n.map(|v| -v);
    }
    n
}

impl Op for DepthNormals {
    fn name(&self) -> &'static str {
        "depth_normals"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("depth_normals", inputs, 2, 2)?;
        let d = &inputs[0];
        if d.dtype != DType::F32 || d.shape.rank() != 3 {
            return Err(shape_err!("depth_normals: depth is {d}, expected f32 [V, H, W] in metres"));
        }
        let [v, h, w] = [d.shape.dims()[0], d.shape.dims()[1], d.shape.dims()[2]];
        let k = &inputs[1];
        if k.dtype != DType::F32 || k.shape.dims() != [v, 3, 3] {
            return Err(shape_err!("depth_normals: intrinsics are {k}, expected f32 [{v}, 3, 3]"));
        }
        u32_of(v * h * w * 3, "normal elements")?;
        Ok(vec![TensorInfo::new(DType::F32, [v, h, w, 3])])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (depth, k) = (inputs[0].as_f32()?, inputs[1].as_f32()?);
        let [v, h, w] = [inputs[0].dims()[0], inputs[0].dims()[1], inputs[0].dims()[2]];
        let mut out = Vec::with_capacity(v * h * w * 3);
        for view in 0..v {
            let (d, kk) = (&depth[view * h * w..][..h * w], &k[view * 9..][..9]);
            for y in 0..h {
                for x in 0..w {
                    out.extend(normal_at(d, w, h, kk, x, y));
                }
            }
        }
        Ok(vec![Tensor::from_f32([v, h, w, 3], out)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let d = cx.inputs[0].shape.dims();
        let n = d[0] * d[1] * d[2];
        let p = NormalParams { v: d[0] as u32, h: d[1] as u32, w: d[2] as u32, one: 1.0 };
        Ok(vec![
            Dispatch::new("normals", "depth_normals")
                .uniforms(p)
                .read(Slot::In(0))
                .read(Slot::In(1))
                .write(Slot::Out(0))
                .groups(cx.grid(n, 256)),
        ])
    }
}

impl Graph {
    /// Normals [V, H, W, 3] of depth maps [V, H, W] with intrinsics [V, 3, 3].
    pub fn depth_normals(&mut self, depth: ValueId, intrinsics: ValueId) -> Result<ValueId> {
        self.apply1(Arc::new(DepthNormals), &[depth, intrinsics])
    }
}

pub fn specs() -> Vec<OpSpec> {
    vec![OpSpec {
        name: "depth_normals",
        summary: "a surface normal per pixel of depth maps [V,H,W], facing the camera",
        inputs: &["depth", "intrinsics"],
        outputs: &["normals"],
        attrs: &[],
        build: |_: &Attrs| -> Result<OpRef> { Ok(Arc::new(DepthNormals)) },
    }]
}

/// A tilted plane with a bump and holes (no depth, NaN, inf, a lone pixel), two views, one with skew.
pub fn samples() -> Vec<Sample> {
    let (v, h, w) = (2, 24, 32);
    let noise = uniform([v, h, w], -0.002, 0.002, 1850);
    let noise = noise.as_f32().expect("f32");
    let mut depth = Vec::with_capacity(v * h * w);
    for view in 0..v {
        for y in 0..h {
            for x in 0..w {
                let (a, b) = (x as f32 / w as f32 - 0.5, y as f32 / h as f32 - 0.5);
                let bump = 0.05 * (-(a * a + b * b) * 20.0).exp();
                depth.push(0.8 + 0.3 * a * (view as f32 + 1.0) - 0.2 * b - bump + noise[(view * h + y) * w + x]);
            }
        }
    }
    for (i, z) in
        [(0, 0.0), (33, f32::NAN), (70, f32::INFINITY), (100, -1.0), (101, 0.0), (133, 0.0), (69, 0.0), (800, 0.0)]
    {
        depth[i] = z;
    }
    // A lone pixel with depth among holes.
    for i in [w * 10 + 5 - 1, w * 10 + 5 + 1, w * 9 + 5, w * 11 + 5] {
        depth[i] = 0.0;
    }
    let depth = Tensor::from_f32([v, h, w], depth).expect("depth");
    let k = Tensor::from_f32(
        [2, 3, 3],
        vec![30.0, 0.0, 16.0, 0.0, 31.0, 12.0, 0.0, 0.0, 1.0, 28.0, 0.5, 15.5, 0.0, 29.0, 11.5, 0.0, 0.0, 1.0],
    )
    .expect("k");
    vec![Sample {
        name: "depth_normals 2 views, a bump, holes and a lone pixel".into(),
        op: Arc::new(DepthNormals),
        inputs: vec![depth, k],
        tol: Tol::new(1e-5, 1e-5),
        edge_case: false,
    }]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_plane_gives_its_normal_and_holes_give_the_pinned_values() {
        // The plane z = 1 + 0.5 x (camera frame) seen by a 40 x 30 camera.
        let (w, h) = (40, 30);
        let k = [50.0, 0.0, 19.5, 0.0, 50.0, 14.5, 0.0, 0.0, 1.0];
        let mut depth: Vec<f32> = (0..w * h).map(|i| 1.0 / (1.0 - 0.5 * ((i % w) as f32 - k[2]) / k[0])).collect();
        let want = [0.5f32, 0.0, -1.0].map(|v| v / 1.25f32.sqrt());
        for (x, y) in [(20, 15), (0, 0), (39, 29)] {
            let n = normal_at(&depth, w, h, &k, x, y);
            assert!((0..3).all(|a| (n[a] - want[a]).abs() < 1e-3), "({x}, {y}): {n:?} vs {want:?}");
        }
        depth[5] = 0.0;
        assert_eq!(normal_at(&depth, w, h, &k, 5, 0), [0.0; 3], "no depth: zero");
        // A lone pixel: along the ray, towards the camera.
        for i in [3, 5, w + 4] {
            depth[i] = f32::NAN;
        }
        let n = normal_at(&depth, w, h, &k, 4, 0);
        let p = point_at(&k, 4, 0, depth[4]);
        let l = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        assert!((0..3).all(|a| (n[a] + p[a] / l).abs() < 1e-6), "{n:?}");
    }
}
