//! Geometry for 6D pose estimation (dissertation ch. 4): `mean_shift` over
//! keypoint votes, `kabsch` (the weighted least-squares rigid fit of eq. 4.2),
//! `pose_distance` (ADD, eq. 4.6; ADD-S, eq. 4.7), `unproject_depth` (the
//! multi-view cloud of ch. 4.4.1), and the ADD(-S) AUC metric. Kernels:
//! shaders/geometry.wgsl.
//!
//! Pinned:
//! - Mean shift: Gaussian kernel exp(-d^2 / (2 bw^2)); every valid point is a
//!   seed; standard (PVN3D: seeds move to the weighted mean of the input
//!   points) by default, blurring (the points themselves move) as an option;
//!   stop when the largest shift < bandwidth * 1e-3 or after max_iter; the
//!   winner is the mode with most valid input points strictly within the
//!   bandwidth, ties to the lowest index; inliers: valid points strictly
//!   within the bandwidth of the winner. No valid point: mode 0, no inliers.
//!   Valid: mask nonzero (when given) and all three coordinates finite, so
//!   a NaN or infinite vote is ignored like a masked one.
//! - Fit: Horn's quaternion method (no scale, det R = +1 by construction, the
//!   reflection case gives the best proper rotation); negative weights count
//!   as 0; degenerate input (zero total weight, or source or destination of
//!   rank below 2: fewer than three non-collinear points) sets the flag and
//!   gives R = I, t = weighted centroid difference — never NaN. A
//!   correspondence with a non-finite coordinate or weight counts with
//!   weight 0 (so NaN input never reaches the result).
//! - ADD: mean_i |(R x_i + t) - (R' x_i + t')|; ADD-S: mean_i min_j
//!   |(R x_i + t) - (R' x_j + t')|; AUC of accuracy vs threshold up to 0.1 m.
//! - Unprojection: pixel (u, v) = (column, row); y_n = (v - cy) / fy,
//!   x_n = (u - cx - skew y_n) / fx, p = cam_to_ref (x_n z, y_n z, z); depth
//!   not positive or not finite: point 0, valid 0.

use super::kernel::{LOOP_BUDGET, u32_of};
use super::testdata::{normal, uniform};
use super::uniforms::{FitParams, MeanShiftParams, PoseParams, UnprojectParams};
use super::{AttrSpec, Attrs, Dispatch, EncodeCtx, Op, OpRef, OpSpec, Sample, Slot, Tol, expect_inputs};
use crate::graph::{Graph, ValueId};
use crate::tensor::{DType, Tensor, TensorInfo};
use crate::{Error, Result, shape_err};
use std::sync::Arc;

fn check_f32(op: &str, what: &str, t: &TensorInfo, dims: &[usize]) -> Result<()> {
    if t.dtype != DType::F32 || t.shape.dims() != dims {
        return Err(shape_err!("{op}: {what} is {t}, expected f32 {dims:?}"));
    }
    Ok(())
}

fn budget(op: &str, what: &str, n: usize) -> Result<()> {
    if n > LOOP_BUDGET {
        return Err(shape_err!("{op}: {n} {what} exceed the kernels' {LOOP_BUDGET} (the loop budget of kernel.rs)"));
    }
    Ok(())
}

fn d2(a: [f32; 3], b: [f32; 3]) -> f32 {
    let (x, y, z) = (a[0] - b[0], a[1] - b[1], a[2] - b[2]);
    (x * x + y * y) + z * z
}

fn at3(v: &[f32], i: usize) -> [f32; 3] {
    [v[i * 3], v[i * 3 + 1], v[i * 3 + 2]]
}

// ---------------------------------------------------------------- mean shift

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeanShift {
    pub bandwidth: f32,
    pub max_iter: usize,
    pub blurring: bool,
}

impl MeanShift {
    /// The most iterations (two dispatches each, encoded up front): mean
    /// shift converges in tens; PVN3D stops at 300.
    pub const MAX_ITER: usize = 10_000;

    fn params(&self, b: usize, n: usize, has_mask: bool, iter: usize) -> MeanShiftParams {
        let bw2 = self.bandwidth * self.bandwidth;
        let stop = self.bandwidth * 1e-3;
        MeanShiftParams {
            b: b as u32,
            n: n as u32,
            has_mask: has_mask as u32,
            blurring: self.blurring as u32,
            inv_2bw2: 1.0 / (2.0 * bw2),
            bw2,
            stop2: stop * stop,
            one: 1.0,
            iter: iter as u32,
            _p0: 0,
            _p1: 0,
            _p2: 0,
        }
    }
}

impl Op for MeanShift {
    fn name(&self) -> &'static str {
        "mean_shift"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("mean_shift", inputs, 1, 2)?;
        let (b, n) = super::neighbors::cloud_dims("mean_shift", "points", &inputs[0])?;
        if let Some(m) = inputs.get(1)
            && (m.dtype != DType::U32 || m.shape.dims() != [b, n])
        {
            return Err(shape_err!("mean_shift: mask is {m}, expected u32 [{b}, {n}] (nonzero = valid)"));
        }
        if !(self.bandwidth > 0.0 && self.bandwidth.is_finite())
            || self.max_iter == 0
            || self.max_iter > MeanShift::MAX_ITER
        {
            return Err(Error::Attr(format!(
                "mean_shift: bandwidth must be positive and max_iter 1..{}, got {} and {}",
                MeanShift::MAX_ITER,
                self.bandwidth,
                self.max_iter
            )));
        }
        budget("mean_shift", "points per cloud", n)?;
        u32_of(b * n * 4, "elements")?;
        Ok(vec![TensorInfo::new(DType::F32, [b, 3]), TensorInfo::new(DType::U32, [b, n])])
    }
    fn scratch(&self, inputs: &[TensorInfo], _outputs: &[TensorInfo]) -> Vec<TensorInfo> {
        let (b, n) = (inputs[0].shape.dims()[0], inputs[0].shape.dims()[1]);
        let bn = (b * n).max(1);
        vec![
            TensorInfo::new(DType::F32, [bn * 4]),
            TensorInfo::new(DType::F32, [bn * 4]),
            TensorInfo::new(DType::F32, [bn]),
            TensorInfo::new(DType::U32, [b.max(1)]),
            TensorInfo::new(DType::U32, [bn]),
        ]
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let pts = inputs[0].as_f32()?;
        let (b, n) = (inputs[0].dims()[0], inputs[0].dims()[1]);
        let mask = inputs.get(1).map(|m| m.as_u32()).transpose()?;
        let bw2 = self.bandwidth * self.bandwidth;
        let inv = 1.0 / (2.0 * bw2);
        let stop = self.bandwidth * 1e-3;
        let (mut modes_out, mut inliers) = (Vec::with_capacity(b * 3), vec![0u32; b * n]);
        for bi in 0..b {
            // Non-finite votes are invalid, like masked ones.
            let valid: Vec<bool> = (0..n)
                .map(|j| mask.is_none_or(|m| m[bi * n + j] != 0) && at3(pts, bi * n + j).iter().all(|v| v.is_finite()))
                .collect();
            let input: Vec<[f32; 3]> = (0..n).map(|j| at3(pts, bi * n + j)).collect();
            let mut cur = input.clone();
            for _ in 0..self.max_iter {
                let mut next = cur.clone();
                let mut worst = 0.0f32;
                for i in (0..n).filter(|&i| valid[i]) {
                    let (mut num, mut den) = ([0.0f32; 3], 0.0f32);
                    for j in (0..n).filter(|&j| valid[j]) {
                        let a = if self.blurring { cur[j] } else { input[j] };
                        let w = (-d2(cur[i], a) * inv).exp();
                        for c in 0..3 {
                            num[c] += a[c] * w;
                        }
                        den += w;
                    }
                    next[i] = [num[0] / den, num[1] / den, num[2] / den];
                    worst = worst.max(d2(next[i], cur[i]));
                }
                cur = next;
                if worst < stop * stop {
                    break;
                }
            }
            let count = |i: usize| (0..n).filter(|&j| valid[j] && d2(cur[i], input[j]) < bw2).count();
            let mut best: Option<(usize, usize)> = None;
            for i in (0..n).filter(|&i| valid[i]) {
                let c = count(i);
                if best.is_none_or(|(bc, _)| c > bc) {
                    best = Some((c, i));
                }
            }
            let mode = best.map_or([0.0; 3], |(_, i)| cur[i]);
            modes_out.extend(mode);
            if best.is_some() {
                for j in (0..n).filter(|&j| valid[j]) {
                    inliers[bi * n + j] = (d2(mode, input[j]) < bw2) as u32;
                }
            }
        }
        Ok(vec![Tensor::from_f32([b, 3], modes_out)?, Tensor::from_u32([b, n], inliers)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let (b, n) = (cx.inputs[0].shape.dims()[0], cx.inputs[0].shape.dims()[1]);
        if b * n == 0 {
            return Ok(Vec::new());
        }
        if b > cx.caps.max_workgroups_per_dim as usize {
            return Err(shape_err!("mean_shift: batch {b} exceeds the adapter's workgroups per dimension"));
        }
        let has_mask = cx.inputs.len() == 2;
        let (pts, mask) = (Slot::In(0), if has_mask { Slot::In(1) } else { Slot::In(0) });
        let s = Slot::Scratch;
        let (shift, done, counts) = (s(2), s(3), s(4));
        let p0 = self.params(b, n, has_mask, 0);
        let mut v = vec![
            Dispatch::new("geometry", "mean_shift_init")
                .uniforms(p0)
                .read(pts)
                .read(mask)
                .write(s(0))
                .write(done)
                .groups(cx.grid(b * n, 256)),
        ];
        // One dispatch per iteration (the loop budget); converged clouds copy through.
        for it in 0..self.max_iter {
            let (cur, next) = if it % 2 == 0 { (s(0), s(1)) } else { (s(1), s(0)) };
            let p = self.params(b, n, has_mask, it);
            v.push(
                Dispatch::new("geometry", "mean_shift_step")
                    .uniforms(p)
                    .read(pts)
                    .read(cur)
                    .write(next)
                    .write(shift)
                    .read(done)
                    .groups(cx.grid(b * n, 64)),
            );
            v.push(
                Dispatch::new("geometry", "mean_shift_check")
                    .uniforms(p)
                    .read(shift)
                    .write(done)
                    .groups([b as u32, 1, 1]),
            );
        }
        let modes = if self.max_iter.is_multiple_of(2) { s(0) } else { s(1) };
        v.push(
            Dispatch::new("geometry", "mean_shift_count")
                .uniforms(p0)
                .read(pts)
                .read(mask)
                .read(modes)
                .write(counts)
                .groups(cx.grid(b * n, 64)),
        );
        v.push(
            Dispatch::new("geometry", "mean_shift_select")
                .uniforms(p0)
                .read(pts)
                .read(mask)
                .read(modes)
                .read(counts)
                .write(Slot::Out(0))
                .write(Slot::Out(1))
                .groups([b as u32, 1, 1]),
        );
        Ok(v)
    }
}

// -------------------------------------------------------------------- kabsch

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Kabsch;

/// Horn's fit in f64: (R row-major, t, degenerate).
#[allow(clippy::neg_cmp_op_on_partial_ord)] // !(a > b) is also true for NaN, on purpose
pub fn horn_fit(src: &[[f64; 3]], dst: &[[f64; 3]], w: Option<&[f64]>) -> ([f64; 9], [f64; 3], bool) {
    let k = src.len();
    // A correspondence with a non-finite coordinate or weight takes no part
    // (weight 0, points read as 0), as in the kernel.
    let ok: Vec<bool> = (0..k)
        .map(|i| src[i].iter().chain(&dst[i]).all(|v| v.is_finite()) && w.is_none_or(|w| w[i].is_finite()))
        .collect();
    let zeroed = |p: &[[f64; 3]]| -> Vec<[f64; 3]> {
        p.iter().zip(&ok).map(|(q, &ok)| if ok { *q } else { [0.0; 3] }).collect()
    };
    let (src, dst) = (&zeroed(src)[..], &zeroed(dst)[..]);
    let wt = |i: usize| if ok[i] { w.map_or(1.0, |w| w[i].max(0.0)) } else { 0.0 };
    let ws: f64 = (0..k).map(wt).sum();
    let mut cs = [0.0; 3];
    let mut cd = [0.0; 3];
    for i in 0..k {
        for a in 0..3 {
            cs[a] += src[i][a] * wt(i);
            cd[a] += dst[i][a] * wt(i);
        }
    }
    if ws > 0.0 {
        for a in 0..3 {
            cs[a] /= ws;
            cd[a] /= ws;
        }
    } else {
        cs = [0.0; 3];
        cd = [0.0; 3];
    }
    let mut h = [[0.0f64; 3]; 3];
    let (mut ss, mut sd) = ([[0.0f64; 3]; 3], [[0.0f64; 3]; 3]);
    for i in 0..k {
        let s: Vec<f64> = (0..3).map(|a| src[i][a] - cs[a]).collect();
        let d: Vec<f64> = (0..3).map(|a| dst[i][a] - cd[a]).collect();
        for r in 0..3 {
            for c in 0..3 {
                h[r][c] += wt(i) * s[r] * d[c];
                ss[r][c] += wt(i) * s[r] * s[c];
                sd[r][c] += wt(i) * d[r] * d[c];
            }
        }
    }
    let rank_below_2 = |m: &[[f64; 3]; 3]| {
        let tr = m[0][0] + m[1][1] + m[2][2];
        let i2 = (m[0][0] * m[1][1] - m[0][1] * m[0][1])
            + (m[0][0] * m[2][2] - m[0][2] * m[0][2])
            + (m[1][1] * m[2][2] - m[1][2] * m[1][2]);
        !(i2 > 1e-6 * tr * tr)
    };
    let degenerate = ws <= 0.0 || rank_below_2(&ss) || rank_below_2(&sd);
    let [[sxx, sxy, sxz], [syx, syy, syz], [szx, szy, szz]] = h;
    let n = [
        [sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
        [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
        [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
        [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz],
    ];
    let (vals, vecs) = jacobi4(n);
    let top = (1..4).fold(0, |t, j| if vals[j] > vals[t] { j } else { t });
    let mut q = [vecs[0][top], vecs[1][top], vecs[2][top], vecs[3][top]];
    let norm = q.iter().map(|x| x * x).sum::<f64>().sqrt();
    let sign = if q[0] < 0.0 { -1.0 } else { 1.0 };
    q.iter_mut().for_each(|x| *x *= sign / norm);
    let [qw, qx, qy, qz] = q;
    let r = if degenerate {
        [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    } else {
        [
            1.0 - 2.0 * (qy * qy + qz * qz),
            2.0 * (qx * qy - qw * qz),
            2.0 * (qx * qz + qw * qy),
            2.0 * (qx * qy + qw * qz),
            1.0 - 2.0 * (qx * qx + qz * qz),
            2.0 * (qy * qz - qw * qx),
            2.0 * (qx * qz - qw * qy),
            2.0 * (qy * qz + qw * qx),
            1.0 - 2.0 * (qx * qx + qy * qy),
        ]
    };
    let t = [0, 1, 2].map(|a| cd[a] - (r[a * 3] * cs[0] + r[a * 3 + 1] * cs[1] + r[a * 3 + 2] * cs[2]));
    (r, t, degenerate)
}

/// Eigen-decomposition of a symmetric 4x4 by cyclic Jacobi: (values, vectors as columns).
fn jacobi4(mut a: [[f64; 4]; 4]) -> ([f64; 4], [[f64; 4]; 4]) {
    let mut v = [[0.0; 4]; 4];
    for (i, row) in v.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    for _ in 0..30 {
        for p in 0..4 {
            for q in p + 1..4 {
                if a[p][q].abs() < 1e-300 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let t = if theta == 0.0 { 1.0 } else { theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt()) };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for r in 0..4 {
                    let (x, y) = (a[r][p], a[r][q]);
                    a[r][p] = c * x - s * y;
                    a[r][q] = s * x + c * y;
                }
                for r in 0..4 {
                    let (x, y) = (a[p][r], a[q][r]);
                    a[p][r] = c * x - s * y;
                    a[q][r] = s * x + c * y;
                }
                for row in v.iter_mut() {
                    let (x, y) = (row[p], row[q]);
                    row[p] = c * x - s * y;
                    row[q] = s * x + c * y;
                }
            }
        }
    }
    ([a[0][0], a[1][1], a[2][2], a[3][3]], v)
}

impl Op for Kabsch {
    fn name(&self) -> &'static str {
        "kabsch"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("kabsch", inputs, 2, 3)?;
        let (b, k) = super::neighbors::cloud_dims("kabsch", "src", &inputs[0])?;
        check_f32("kabsch", "dst", &inputs[1], &[b, k, 3])?;
        if let Some(w) = inputs.get(2) {
            check_f32("kabsch", "weights", w, &[b, k])?;
        }
        budget("kabsch", "points per problem", 2 * k)?;
        u32_of(b * k * 3, "elements")?;
        Ok(vec![
            TensorInfo::new(DType::F32, [b, 3, 3]),
            TensorInfo::new(DType::F32, [b, 3]),
            TensorInfo::new(DType::U32, [b]),
        ])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (src, dst) = (inputs[0].as_f32()?, inputs[1].as_f32()?);
        let (b, k) = (inputs[0].dims()[0], inputs[0].dims()[1]);
        let w = inputs.get(2).map(|w| w.as_f32()).transpose()?;
        let (mut rot, mut trans, mut deg) = (Vec::new(), Vec::new(), Vec::new());
        for bi in 0..b {
            let pts = |v: &[f32]| (0..k).map(|i| at3(v, bi * k + i).map(f64::from)).collect::<Vec<_>>();
            let wb: Option<Vec<f64>> = w.map(|w| w[bi * k..(bi + 1) * k].iter().map(|&x| x as f64).collect());
            let (r, t, d) = horn_fit(&pts(src), &pts(dst), wb.as_deref());
            rot.extend(r.map(|x| x as f32));
            trans.extend(t.map(|x| x as f32));
            deg.push(d as u32);
        }
        Ok(vec![Tensor::from_f32([b, 3, 3], rot)?, Tensor::from_f32([b, 3], trans)?, Tensor::from_u32([b], deg)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let (b, k) = (cx.inputs[0].shape.dims()[0], cx.inputs[0].shape.dims()[1]);
        let has_w = cx.inputs.len() == 3;
        let p = FitParams { b: b as u32, k: k as u32, has_weights: has_w as u32, one: 1.0 };
        let w = if has_w { Slot::In(2) } else { Slot::In(0) };
        Ok(vec![
            Dispatch::new("geometry", "kabsch")
                .uniforms(p)
                .read(Slot::In(0))
                .read(Slot::In(1))
                .read(w)
                .write(Slot::Out(0))
                .write(Slot::Out(1))
                .write(Slot::Out(2))
                .groups(cx.grid(b, 64)),
        ])
    }
}

// ------------------------------------------------------------- pose distance

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PoseDistance {
    pub symmetric: bool,
}

impl Op for PoseDistance {
    fn name(&self) -> &'static str {
        "pose_distance"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("pose_distance", inputs, 5, 5)?;
        let m = &inputs[0];
        if m.dtype != DType::F32 || m.shape.rank() != 2 || m.shape.dims()[1] != 3 || m.shape.dims()[0] == 0 {
            return Err(shape_err!("pose_distance: model points are {m}, expected f32 [P, 3] with P >= 1"));
        }
        let b = inputs[1].shape.dims().first().copied().unwrap_or(0);
        for (what, t, dims) in [
            ("pred rotation", &inputs[1], vec![b, 3, 3]),
            ("pred translation", &inputs[2], vec![b, 3]),
            ("gt rotation", &inputs[3], vec![b, 3, 3]),
            ("gt translation", &inputs[4], vec![b, 3]),
        ] {
            check_f32("pose_distance", what, t, &dims)?;
        }
        let pts = m.shape.dims()[0];
        budget("pose_distance", "model points", pts)?;
        u32_of(b * pts * 8, "elements")?;
        Ok(vec![TensorInfo::new(DType::F32, [b])])
    }
    fn scratch(&self, inputs: &[TensorInfo], _outputs: &[TensorInfo]) -> Vec<TensorInfo> {
        let bp = (inputs[1].shape.dims()[0] * inputs[0].shape.dims()[0]).max(1);
        vec![TensorInfo::new(DType::F32, [bp * 8]), TensorInfo::new(DType::F32, [bp])]
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let model = inputs[0].as_f32()?;
        let [rp, tp, rg, tg] = [1, 2, 3, 4].map(|i| inputs[i].as_f32());
        let (rp, tp, rg, tg) = (rp?, tp?, rg?, tg?);
        let pts = inputs[0].dims()[0];
        let b = inputs[1].dims()[0];
        let tf = |r: &[f32], t: &[f32], x: [f32; 3]| -> [f32; 3] {
            [0, 1, 2].map(|a| ((r[a * 3] * x[0] + r[a * 3 + 1] * x[1]) + r[a * 3 + 2] * x[2]) + t[a])
        };
        let mut out = Vec::with_capacity(b);
        for bi in 0..b {
            let (r1, t1, r2, t2) = (&rp[bi * 9..][..9], &tp[bi * 3..][..3], &rg[bi * 9..][..9], &tg[bi * 3..][..3]);
            let gt: Vec<[f32; 3]> = (0..pts).map(|j| tf(r2, t2, at3(model, j))).collect();
            let mut s = 0.0f32;
            for i in 0..pts {
                let p = tf(r1, t1, at3(model, i));
                let mut d = d2(p, gt[i]).sqrt();
                if self.symmetric {
                    for g in &gt {
                        d = d.min(d2(p, *g).sqrt());
                    }
                }
                s += d;
            }
            out.push(s / pts as f32);
        }
        Ok(vec![Tensor::from_f32([b], out)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let pts = cx.inputs[0].shape.dims()[0];
        let b = cx.inputs[1].shape.dims()[0];
        let p = PoseParams { b: b as u32, pts: pts as u32, symmetric: self.symmetric as u32, one: 1.0 };
        let (moved, terms) = (Slot::Scratch(0), Slot::Scratch(1));
        let mut t = Dispatch::new("geometry", "pose_transform").uniforms(p);
        for i in 0..5 {
            t = t.read(Slot::In(i));
        }
        Ok(vec![
            t.write(moved).groups(cx.grid(b * pts, 64)),
            Dispatch::new("geometry", "pose_terms").uniforms(p).read(moved).write(terms).groups(cx.grid(b * pts, 64)),
            Dispatch::new("geometry", "pose_mean").uniforms(p).read(terms).write(Slot::Out(0)).groups(cx.grid(b, 64)),
        ])
    }
}

/// The area under the accuracy-vs-threshold curve for thresholds 0..max_threshold,
/// normalised to [0, 1] (the YCB-Video / PVN3D AUC of ADD(-S), max 0.1 m).
pub fn add_auc(distances: &[f32], max_threshold: f32) -> f32 {
    if distances.is_empty() {
        return 0.0;
    }
    let mut d: Vec<f32> = distances.iter().map(|&x| if x.is_nan() { f32::INFINITY } else { x }).collect();
    d.sort_by(f32::total_cmp);
    let n = d.len() as f64;
    // Accuracy is a step function: (k + 1) / n from d[k] on; integrate it to the threshold.
    let max = max_threshold as f64;
    let mut area = 0.0;
    for (k, &x) in d.iter().enumerate() {
        let from = (x as f64).max(0.0);
        if from >= max {
            break;
        }
        let to = d.get(k + 1).map_or(max, |&y| (y as f64).min(max));
        area += (to - from).max(0.0) * (k + 1) as f64 / n;
    }
    (area / max) as f32
}

// ----------------------------------------------------------- unproject depth

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UnprojectDepth;

impl Op for UnprojectDepth {
    fn name(&self) -> &'static str {
        "unproject_depth"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("unproject_depth", inputs, 3, 3)?;
        let d = &inputs[0];
        if d.dtype != DType::F32 || d.shape.rank() != 3 {
            return Err(shape_err!("unproject_depth: depth is {d}, expected f32 [V, H, W] in metres"));
        }
        let [v, h, w] = [d.shape.dims()[0], d.shape.dims()[1], d.shape.dims()[2]];
        check_f32("unproject_depth", "intrinsics", &inputs[1], &[v, 3, 3])?;
        check_f32("unproject_depth", "cam_to_ref", &inputs[2], &[v, 4, 4])?;
        let n = v * h * w;
        u32_of(n * 3, "point elements")?;
        Ok(vec![TensorInfo::new(DType::F32, [n, 3]), TensorInfo::new(DType::U32, [n])])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (depth, k, pose) = (inputs[0].as_f32()?, inputs[1].as_f32()?, inputs[2].as_f32()?);
        let [v, h, w] = [inputs[0].dims()[0], inputs[0].dims()[1], inputs[0].dims()[2]];
        let n = v * h * w;
        let (mut pts, mut valid) = (Vec::with_capacity(n * 3), Vec::with_capacity(n));
        for e in 0..n {
            let view = e / (h * w);
            let (u, vv) = ((e % w) as f32, ((e / w) % h) as f32);
            let z = depth[e];
            let ok = z > 0.0 && z < 3e38;
            let kk = &k[view * 9..][..9];
            let yn = (vv - kk[5]) / kk[4];
            let xn = (u - kk[2] - kk[1] * yn) / kk[0];
            let c = [xn * z, yn * z, z];
            let t = &pose[view * 16..][..16];
            let r = [0, 1, 2].map(|a| ((t[a * 4] * c[0] + t[a * 4 + 1] * c[1]) + t[a * 4 + 2] * c[2]) + t[a * 4 + 3]);
            pts.extend(if ok { r } else { [0.0; 3] });
            valid.push(ok as u32);
        }
        Ok(vec![Tensor::from_f32([n, 3], pts)?, Tensor::from_u32([n], valid)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let d = cx.inputs[0].shape.dims();
        let n = d[0] * d[1] * d[2];
        let p = UnprojectParams { v: d[0] as u32, h: d[1] as u32, w: d[2] as u32, one: 1.0 };
        Ok(vec![
            Dispatch::new("geometry", "unproject_depth")
                .uniforms(p)
                .read(Slot::In(0))
                .read(Slot::In(1))
                .read(Slot::In(2))
                .write(Slot::Out(0))
                .write(Slot::Out(1))
                .groups(cx.grid(n, 256)),
        ])
    }
}

impl Graph {
    /// (mode [B, 3], inliers [B, N]) of the votes [B, N, 3].
    pub fn mean_shift(&mut self, points: ValueId, mask: Option<ValueId>, op: MeanShift) -> Result<(ValueId, ValueId)> {
        let inputs: Vec<ValueId> = [points].into_iter().chain(mask).collect();
        let v = self.apply(Arc::new(op), &inputs)?;
        Ok((v[0], v[1]))
    }
    /// (rotation [B, 3, 3], translation [B, 3], degenerate [B]) minimising sum w |dst - (R src + t)|^2.
    pub fn kabsch(
        &mut self,
        src: ValueId,
        dst: ValueId,
        weights: Option<ValueId>,
    ) -> Result<(ValueId, ValueId, ValueId)> {
        let inputs: Vec<ValueId> = [src, dst].into_iter().chain(weights).collect();
        let v = self.apply(Arc::new(Kabsch), &inputs)?;
        Ok((v[0], v[1], v[2]))
    }
}

pub fn specs() -> Vec<OpSpec> {
    vec![
        OpSpec {
            name: "mean_shift",
            summary: "Gaussian mean shift over votes [B,N,3]: the mode with most inliers",
            inputs: &["points", "mask?"],
            outputs: &["mode", "inliers"],
            attrs: &[
                AttrSpec { name: "bandwidth", doc: "float > 0" },
                AttrSpec { name: "max_iter", doc: "integer 1..10000 = 300" },
                AttrSpec { name: "variant", doc: "standard | blurring = standard" },
            ],
            build: |a: &Attrs| -> Result<OpRef> {
                let blurring = match a.string("variant", "standard")?.as_str() {
                    "standard" => false,
                    "blurring" => true,
                    other => {
                        return Err(Error::Attr(format!(
                            "mean_shift: variant must be standard or blurring, got '{other}'"
                        )));
                    }
                };
                Ok(Arc::new(MeanShift {
                    bandwidth: a.float("bandwidth", 0.0)? as f32,
                    max_iter: a.usize("max_iter", 300)?,
                    blurring,
                }))
            },
        },
        OpSpec {
            name: "kabsch",
            summary: "weighted least-squares rotation and translation dst ~ R src + t (eq. 4.2)",
            inputs: &["src", "dst", "weights?"],
            outputs: &["rotation", "translation", "degenerate"],
            attrs: &[],
            build: |_: &Attrs| -> Result<OpRef> { Ok(Arc::new(Kabsch)) },
        },
        OpSpec {
            name: "pose_distance",
            summary: "ADD (eq. 4.6) or ADD-S (eq. 4.7) between predicted and true poses",
            inputs: &["model_points", "pred_rotation", "pred_translation", "gt_rotation", "gt_translation"],
            outputs: &["distance"],
            attrs: &[AttrSpec { name: "symmetric", doc: "bool = false (true: ADD-S)" }],
            build: |a: &Attrs| -> Result<OpRef> {
                Ok(Arc::new(PoseDistance { symmetric: a.bool("symmetric", false)? }))
            },
        },
        OpSpec {
            name: "unproject_depth",
            summary: "depth maps [V,H,W] to one cloud in the reference camera's frame",
            inputs: &["depth", "intrinsics", "cam_to_ref"],
            outputs: &["points", "valid"],
            attrs: &[],
            build: |_: &Attrs| -> Result<OpRef> { Ok(Arc::new(UnprojectDepth)) },
        },
    ]
}

/// A rotation from Euler angles (z, y, x), row-major.
pub fn rotation_zyx(z: f64, y: f64, x: f64) -> [f64; 9] {
    let (cz, sz, cy, sy, cx, sx) = (z.cos(), z.sin(), y.cos(), y.sin(), x.cos(), x.sin());
    [
        cz * cy,
        cz * sy * sx - sz * cx,
        cz * sy * cx + sz * sx,
        sz * cy,
        sz * sy * sx + cz * cx,
        sz * sy * cx - cz * sx,
        -sy,
        cy * sx,
        cy * cx,
    ]
}

/// Clusters of votes around `centres` (spread `sigma`), plus uniform outliers.
pub fn vote_clusters(b: usize, n: usize, centres: &[[f32; 3]], sigma: f32, seed: u64) -> Tensor {
    let noise = normal([b, n, 3], seed);
    let out = uniform([b, n, 3], -2.0, 2.0, seed + 1);
    let (z, o) = (noise.as_f32().expect("f32"), out.as_f32().expect("f32"));
    let mut v = Vec::with_capacity(b * n * 3);
    for e in 0..b * n {
        // Cluster sizes differ (the first centre is the largest), a tenth are outliers.
        let c = match e % 10 {
            0 => None,
            1..=5 => Some(0),
            _ => Some(1 + (e % 10) % (centres.len().max(2) - 1)),
        };
        for a in 0..3 {
            v.push(match c {
                Some(ci) => centres[ci.min(centres.len() - 1)][a] + sigma * z[e * 3 + a],
                None => o[e * 3 + a],
            });
        }
    }
    Tensor::from_f32([b, n, 3], v).expect("shape")
}

pub fn samples() -> Vec<Sample> {
    let mut v = Vec::new();
    let centres = [[0.5, -0.3, 1.0], [-1.0, 0.8, 0.2], [1.2, 1.2, -0.8]];
    for (b, n, bw, blurring) in [(1, 50, 0.3, false), (2, 500, 0.25, false), (1, 300, 0.3, true), (1, 1, 0.1, false)] {
        let pts = vote_clusters(b, n, &centres, 0.05, 1800 + n as u64);
        v.push(Sample {
            name: format!("mean_shift B={b} N={n} bw={bw} blurring={blurring}"),
            op: Arc::new(MeanShift { bandwidth: bw, max_iter: 300, blurring }),
            inputs: vec![pts],
            tol: Tol::new(1e-4, 1e-4),
            edge_case: false,
        });
    }
    let pts = vote_clusters(2, 200, &centres, 0.05, 1810);
    let mask = Tensor::from_u32([2, 200], (0..400).map(|i| if i >= 200 { 0 } else { (i % 3 != 0) as u32 }).collect())
        .expect("mask");
    v.push(Sample {
        name: "mean_shift masked (one cloud empty)".into(),
        op: Arc::new(MeanShift { bandwidth: 0.3, max_iter: 300, blurring: false }),
        inputs: vec![pts, mask],
        tol: Tol::new(1e-4, 1e-4),
        edge_case: false,
    });
    // Non-finite votes are ignored like masked ones (both modes); a cloud of
    // nothing but NaN has no valid point: mode 0, no inliers.
    let mut bad = vote_clusters(2, 120, &centres, 0.05, 1811).as_f32().expect("f32").to_vec();
    for (k, j) in [3usize, 40, 77, 119].into_iter().enumerate() {
        bad[j * 3 + k % 3] = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, f32::NAN][k];
    }
    for x in &mut bad[360..] {
        *x = f32::NAN;
    }
    let bad = Tensor::from_f32([2, 120, 3], bad).expect("bad");
    for blurring in [false, true] {
        v.push(Sample {
            name: format!("mean_shift non-finite votes (one cloud all NaN) blurring={blurring}"),
            op: Arc::new(MeanShift { bandwidth: 0.3, max_iter: 300, blurring }),
            inputs: vec![bad.clone()],
            tol: Tol::new(1e-4, 1e-4),
            edge_case: false,
        });
    }
    // Fits: exact rigid motions with noise, weights, a reflection, collinear and coincident points.
    let src = normal([6, 8, 3], 1820);
    let s = src.as_f32().expect("f32");
    let mut dst = Vec::with_capacity(6 * 24);
    for bi in 0..6 {
        let r = rotation_zyx(0.3 * bi as f64 + 0.1, -0.7 + 0.2 * bi as f64, 1.1);
        for i in 0..8 {
            let x = at3(s, bi * 8 + i);
            for a in 0..3 {
                let mut y = (r[a * 3] * x[0] as f64 + r[a * 3 + 1] * x[1] as f64 + r[a * 3 + 2] * x[2] as f64) as f32
                    + [0.5, -1.0, 2.0][a];
                if bi == 3 && a == 0 {
                    y = -y; // a reflection: the best proper rotation, not a mirror
                }
                dst.push(y);
            }
        }
    }
    let mut src_v = s.to_vec();
    for i in 0..8 {
        // Problem 4: collinear sources; problem 5: all points coincide.
        let t = i as f32;
        src_v[(4 * 8 + i) * 3..][..3].copy_from_slice(&[t, 2.0 * t, -t]);
        src_v[(5 * 8 + i) * 3..][..3].copy_from_slice(&[1.0, 1.0, 1.0]);
    }
    let src = Tensor::from_f32([6, 8, 3], src_v).expect("src");
    let dst = Tensor::from_f32([6, 8, 3], dst).expect("dst");
    let w = uniform([6, 8], 0.0, 2.0, 1821);
    v.push(Sample {
        name: "kabsch rigid, reflection, collinear, coincident".into(),
        op: Arc::new(Kabsch),
        inputs: vec![src.clone(), dst.clone()],
        tol: Tol::new(2e-5, 1e-4),
        edge_case: false,
    });
    v.push(Sample {
        name: "kabsch weighted".into(),
        op: Arc::new(Kabsch),
        inputs: vec![src, dst, w],
        tol: Tol::new(2e-5, 1e-4),
        edge_case: false,
    });
    let big_src = normal([64, 8, 3], 1822);
    let big_dst = Tensor::from_f32(
        [64, 8, 3],
        big_src
            .as_f32()
            .expect("f32")
            .iter()
            .zip(normal([64, 8, 3], 1823).as_f32().expect("f32"))
            .map(|(a, b)| a + 0.01 * b)
            .collect(),
    )
    .expect("dst");
    v.push(Sample {
        name: "kabsch 64 objects x 8 keypoints".into(),
        op: Arc::new(Kabsch),
        inputs: vec![big_src, big_dst],
        tol: Tol::new(2e-5, 1e-4),
        edge_case: false,
    });
    // Pose distances.
    let model = uniform([300, 3], -0.1, 0.1, 1830);
    let mut rp = Vec::new();
    let mut rg = Vec::new();
    for bi in 0..3 {
        rp.extend(rotation_zyx(0.1 * bi as f64, 0.2, 0.3).map(|x| x as f32));
        rg.extend(rotation_zyx(0.1 * bi as f64 + 0.05, 0.2, 0.3).map(|x| x as f32));
    }
    let rp = Tensor::from_f32([3, 3, 3], rp).expect("r");
    let rg = Tensor::from_f32([3, 3, 3], rg).expect("r");
    let tp = uniform([3, 3], -0.5, 0.5, 1831);
    let tg = uniform([3, 3], -0.5, 0.5, 1832);
    for symmetric in [false, true] {
        v.push(Sample {
            name: format!("pose_distance symmetric={symmetric}"),
            op: Arc::new(PoseDistance { symmetric }),
            inputs: vec![model.clone(), rp.clone(), tp.clone(), rg.clone(), tg.clone()],
            tol: Tol::new(1e-6, 1e-5),
            edge_case: false,
        });
    }
    // Two views with invalid (0, negative, NaN, inf) depths.
    let mut depth = uniform([2, 24, 32], 0.3, 2.0, 1840).as_f32().expect("f32").to_vec();
    for (i, x) in [(0, 0.0), (5, -1.0), (40, f32::NAN), (700, f32::INFINITY)] {
        depth[i] = x;
    }
    let k = Tensor::from_f32(
        [2, 3, 3],
        vec![30.0, 0.0, 16.0, 0.0, 31.0, 12.0, 0.0, 0.0, 1.0, 28.0, 0.5, 15.5, 0.0, 29.0, 11.5, 0.0, 0.0, 1.0],
    )
    .expect("k");
    let mut pose = vec![1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0];
    let r = rotation_zyx(0.4, -0.2, 0.1);
    pose.extend(
        [r[0], r[1], r[2], 0.3, r[3], r[4], r[5], -0.1, r[6], r[7], r[8], 0.05, 0.0, 0.0, 0.0, 1.0].map(|x| x as f32),
    );
    let depth = Tensor::from_f32([2, 24, 32], depth).expect("depth");
    let pose = Tensor::from_f32([2, 4, 4], pose).expect("pose");
    v.push(Sample {
        name: "unproject_depth 2 views with invalid depths".into(),
        op: Arc::new(UnprojectDepth),
        inputs: vec![depth, k, pose],
        tol: Tol::new(1e-6, 1e-6),
        edge_case: false,
    });
    v
}
