//! Anchor-based detection heads (SECOND, PointPillars; dissertation sec.
//! 3.3.3 and 3.4.2): `box_encode` / `box_decode` (the residual coding of eq.
//! 3.1), `box_residual_delta` (the differences eq. 3.5's smooth L1 takes,
//! sin() on the angle) and `anchor_targets` (positives, negatives and
//! regression targets from the ground truth). Kernels: shaders/anchors.wgsl.
//!
//! Pinned:
//! - rows are (x, y, z, l, w, h, yaw), z the box centre; with d = sqrt(l_a² + w_a²)
//!   the code is ((x - x_a) / d, (y - y_a) / d, (z - z_a) / h_a, ln(l / l_a),
//!   ln(w / w_a), ln(h / h_a), yaw - yaw_a); decoding inverts it; angles are
//!   not wrapped (the loss takes sin of the difference);
//! - `box_residual_delta(pred, target)` = pred - target on columns 0-5 and
//!   sin(pred - target) on column 6;
//! - `anchor_targets`: IoU is the exact rotated BEV IoU; an anchor's box is the
//!   one of highest IoU (lowest index on ties); it is positive when that IoU
//!   reaches pos_iou or when it holds some box's highest IoU (> 0, ties all count),
//!   negative when not positive and below neg_iou, ignored otherwise
//!   (weight 0). Ground-truth rows with zero length or width are padding: they
//!   match nothing. Outputs: labels (1 positive, else 0), weights (1 positive
//!   or negative, 0 ignored), targets (the code of the matched box, 0 unless
//!   positive) and matched (box index, 0xFFFFFFFF unless positive).

use super::boxes::{LOOPS_PER_CLIP, Rect, intersection_area, iou_of};
use super::kernel::{LOOP_BUDGET, u32_of};
use super::testdata::uniform;
use super::uniforms::AnchorParams;
use super::{AttrSpec, Attrs, Dispatch, EncodeCtx, Op, OpRef, OpSpec, Sample, Slot, Tol, expect_inputs};
use crate::graph::{Graph, ValueId};
use crate::tensor::{DType, Tensor, TensorInfo};
use crate::{Result, shape_err};
use std::sync::Arc;

/// A row that matches no anchor.
pub const UNMATCHED: u32 = u32::MAX;
/// Ground-truth boxes one anchor_targets call takes at most (the assign loop).
pub const MAX_GT: usize = 4096;

/// Checks that every input is an f32 [A, 7] of one shape; returns A.
fn rows7(op: &str, inputs: &[TensorInfo], names: &[&str]) -> Result<usize> {
    let first = &inputs[0];
    for (t, name) in inputs.iter().zip(names) {
        let d = t.shape.dims();
        if t.dtype != DType::F32 || d.len() != 2 || d[1] != 7 || t.shape != first.shape {
            return Err(shape_err!(
                "{op}: {name} is {t}, expected f32 [A, 7] rows (x, y, z, l, w, h, yaw) like {}",
                first
            ));
        }
    }
    let a = first.shape.dims()[0];
    u32_of(a * 7, "box values")?;
    Ok(a)
}

fn params(n: usize, m: usize, c: (usize, usize), pos: f32, neg: f32) -> AnchorParams {
    AnchorParams {
        n: n as u32,
        m: m as u32,
        c0: c.0 as u32,
        c1: c.1 as u32,
        pos_iou: pos,
        neg_iou: neg,
        one: 1.0,
        _p0: 0,
    }
}

/// The residual code of `b` against anchor `a` (eq. 3.1).
pub fn encode_row(a: &[f32], b: &[f32]) -> [f32; 7] {
    let diag = (a[3] * a[3] + a[4] * a[4]).sqrt();
    [
        (b[0] - a[0]) / diag,
        (b[1] - a[1]) / diag,
        (b[2] - a[2]) / a[5],
        (b[3] / a[3]).ln(),
        (b[4] / a[4]).ln(),
        (b[5] / a[5]).ln(),
        b[6] - a[6],
    ]
}

/// The box of code `r` against anchor `a`.
pub fn decode_row(a: &[f32], r: &[f32]) -> [f32; 7] {
    let diag = (a[3] * a[3] + a[4] * a[4]).sqrt();
    [
        r[0] * diag + a[0],
        r[1] * diag + a[1],
        r[2] * a[5] + a[2],
        r[3].exp() * a[3],
        r[4].exp() * a[4],
        r[5].exp() * a[5],
        r[6] + a[6],
    ]
}

fn map_rows(a: &Tensor, b: &Tensor, f: impl Fn(&[f32], &[f32]) -> [f32; 7]) -> Result<Tensor> {
    let (av, bv) = (a.as_f32()?, b.as_f32()?);
    let out: Vec<f32> = av.chunks_exact(7).zip(bv.chunks_exact(7)).flat_map(|(x, y)| f(x, y)).collect();
    Tensor::from_f32(a.shape().clone(), out)
}

/// One invocation per item (rows for the coding kernels, elements for the delta kernels).
fn per_item(entry: &'static str, cx: &EncodeCtx, items: usize, reads: usize, writes: usize) -> Result<Vec<Dispatch>> {
    let mut d = Dispatch::new("anchors", entry).uniforms(params(items, 0, (0, 0), 0.0, 0.0));
    for i in 0..reads {
        d = d.read(Slot::In(i));
    }
    for o in 0..writes {
        d = d.write(Slot::Out(o));
    }
    Ok(vec![d.groups(cx.grid(items, 64))])
}

fn rows(cx: &EncodeCtx) -> usize {
    cx.inputs[0].shape.dims()[0]
}

/// (anchors [A, 7], boxes [A, 7]) -> codes [A, 7]. Targets only: no gradient.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BoxEncode;

impl Op for BoxEncode {
    fn name(&self) -> &'static str {
        "box_encode"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("box_encode", inputs, 2, 2)?;
        rows7("box_encode", inputs, &["anchors", "boxes"])?;
        Ok(vec![inputs[0].clone()])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        Ok(vec![map_rows(inputs[0], inputs[1], encode_row)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        per_item("box_encode", cx, rows(cx), 2, 1)
    }
}

/// (anchors [A, 7], codes [A, 7]) -> boxes [A, 7]; differentiable in the codes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BoxDecode;

impl Op for BoxDecode {
    fn name(&self) -> &'static str {
        "box_decode"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("box_decode", inputs, 2, 2)?;
        rows7("box_decode", inputs, &["anchors", "codes"])?;
        Ok(vec![inputs[0].clone()])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        Ok(vec![map_rows(inputs[0], inputs[1], decode_row)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        per_item("box_decode", cx, rows(cx), 2, 1)
    }
    fn backward(
        &self,
        g: &mut Graph,
        inputs: &[ValueId],
        _outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        let Some(dy) = d[0] else { return Ok(vec![None, None]) };
        let dx = g.apply1(Arc::new(BoxDecodeBackward), &[inputs[0], inputs[1], dy])?;
        Ok(vec![None, Some(dx)])
    }
}

/// d(codes) of box_decode from (anchors, codes, dy).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BoxDecodeBackward;

impl Op for BoxDecodeBackward {
    fn name(&self) -> &'static str {
        "box_decode_backward"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("box_decode_backward", inputs, 3, 3)?;
        rows7("box_decode_backward", inputs, &["anchors", "codes", "dy"])?;
        Ok(vec![inputs[0].clone()])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (a, r, g) = (inputs[0].as_f32()?, inputs[1].as_f32()?, inputs[2].as_f32()?);
        let mut out = Vec::with_capacity(a.len());
        for ((a, r), g) in a.chunks_exact(7).zip(r.chunks_exact(7)).zip(g.chunks_exact(7)) {
            let diag = (a[3] * a[3] + a[4] * a[4]).sqrt();
            out.extend([
                g[0] * diag,
                g[1] * diag,
                g[2] * a[5],
                g[3] * (r[3].exp() * a[3]),
                g[4] * (r[4].exp() * a[4]),
                g[5] * (r[5].exp() * a[5]),
                g[6],
            ]);
        }
        Ok(vec![Tensor::from_f32(inputs[0].shape().clone(), out)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        per_item("box_decode_backward", cx, rows(cx), 3, 1)
    }
}

/// (pred [A, 7], target [A, 7]) -> pred - target, sin() on the angle column.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BoxResidualDelta;

fn delta_ref(i: usize, p: f32, t: f32) -> f32 {
    let d = p - t;
    if i % 7 == 6 { d.sin() } else { d }
}

impl Op for BoxResidualDelta {
    fn name(&self) -> &'static str {
        "box_residual_delta"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("box_residual_delta", inputs, 2, 2)?;
        rows7("box_residual_delta", inputs, &["pred", "target"])?;
        Ok(vec![inputs[0].clone()])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (p, t) = (inputs[0].as_f32()?, inputs[1].as_f32()?);
        let out = (0..p.len()).map(|i| delta_ref(i, p[i], t[i])).collect();
        Ok(vec![Tensor::from_f32(inputs[0].shape().clone(), out)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        per_item("residual_delta", cx, cx.inputs[0].shape.numel(), 2, 1)
    }
    fn backward(
        &self,
        g: &mut Graph,
        inputs: &[ValueId],
        _outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        let Some(dy) = d[0] else { return Ok(vec![None, None]) };
        let v = g.apply(Arc::new(BoxResidualDeltaBackward), &[inputs[0], inputs[1], dy])?;
        Ok(vec![Some(v[0]), Some(v[1])])
    }
}

/// (d pred, d target) of box_residual_delta from (pred, target, dy).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BoxResidualDeltaBackward;

impl Op for BoxResidualDeltaBackward {
    fn name(&self) -> &'static str {
        "box_residual_delta_backward"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("box_residual_delta_backward", inputs, 3, 3)?;
        rows7("box_residual_delta_backward", inputs, &["pred", "target", "dy"])?;
        Ok(vec![inputs[0].clone(), inputs[0].clone()])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (p, t, g) = (inputs[0].as_f32()?, inputs[1].as_f32()?, inputs[2].as_f32()?);
        let dp: Vec<f32> = (0..p.len()).map(|i| g[i] * if i % 7 == 6 { (p[i] - t[i]).cos() } else { 1.0 }).collect();
        let dt = dp.iter().map(|v| -v).collect();
        let s = inputs[0].shape().clone();
        Ok(vec![Tensor::from_f32(s.clone(), dp)?, Tensor::from_f32(s, dt)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        per_item("residual_delta_backward", cx, cx.inputs[0].shape.numel(), 3, 2)
    }
}

/// (anchors [A, 7], gt [G, 7]) -> (labels [A], weights [A], targets [A, 7], matched u32 [A]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AnchorTargets {
    pub pos_iou: f32,
    pub neg_iou: f32,
}

/// Rotated BEV IoU of two (x, y, z, l, w, h, yaw) rows.
pub fn bev_iou7(a: &[f32], b: &[f32]) -> f32 {
    let (ra, rb) = (Rect::new(a[0], a[1], a[3], a[4], a[6]), Rect::new(b[0], b[1], b[3], b[4], b[6]));
    iou_of(intersection_area(&ra, &rb), ra.area, rb.area)
}

impl Op for AnchorTargets {
    fn name(&self) -> &'static str {
        "anchor_targets"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("anchor_targets", inputs, 2, 2)?;
        let a = rows7("anchor_targets", &inputs[..1], &["anchors"])?;
        let gd = inputs[1].shape.dims();
        if inputs[1].dtype != DType::F32 || gd.len() != 2 || gd[1] != 7 {
            return Err(shape_err!(
                "anchor_targets: gt is {}, expected f32 [G, 7] rows (x, y, z, l, w, h, yaw)",
                inputs[1]
            ));
        }
        if gd[0] == 0 || gd[0] > MAX_GT {
            return Err(shape_err!(
                "anchor_targets: gt has {} rows; it takes 1 to {MAX_GT} (pad with zero rows: zero-size boxes match \
                    nothing)",
                gd[0]
            ));
        }
        // Written so that NaN thresholds fail too.
        let ordered = self.neg_iou >= 0.0 && self.neg_iou <= self.pos_iou && self.pos_iou <= 1.0;
        if !ordered {
            return Err(shape_err!(
                "anchor_targets: needs 0 <= neg_iou <= pos_iou <= 1, got {} and {}",
                self.neg_iou,
                self.pos_iou
            ));
        }
        u32_of(a * gd[0], "anchor x box pairs")?;
        let v = |s: Vec<usize>, d: DType| TensorInfo::new(d, s);
        Ok(vec![v(vec![a], DType::F32), v(vec![a], DType::F32), v(vec![a, 7], DType::F32), v(vec![a], DType::U32)])
    }
    fn scratch(&self, inputs: &[TensorInfo], _outputs: &[TensorInfo]) -> Vec<TensorInfo> {
        let (a, g) = (inputs[0].shape.dims()[0], inputs[1].shape.dims()[0]);
        vec![TensorInfo::new(DType::F32, vec![a * g]), TensorInfo::new(DType::U32, vec![g])]
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (anchors, gt) = (inputs[0].as_f32()?, inputs[1].as_f32()?);
        let (a, m) = (anchors.len() / 7, gt.len() / 7);
        let iou: Vec<f32> = (0..a * m).map(|o| bev_iou7(&anchors[o / m * 7..][..7], &gt[o % m * 7..][..7])).collect();
        let best: Vec<f32> = (0..m).map(|g| (0..a).map(|i| iou[i * m + g]).fold(0.0, f32::max)).collect();
        let (mut labels, mut weights, mut targets, mut matched) =
            (vec![0.0; a], vec![0.0; a], vec![0.0; a * 7], vec![UNMATCHED; a]);
        for i in 0..a {
            let (mut top, mut arg, mut forced) = (0.0f32, None, false);
            for g in 0..m {
                let v = iou[i * m + g];
                if v > top {
                    top = v;
                    arg = Some(g);
                }
                forced |= v > 0.0 && v == best[g];
            }
            let pos = arg.is_some() && (forced || top >= self.pos_iou);
            let neg = !pos && top < self.neg_iou;
            labels[i] = if pos { 1.0 } else { 0.0 };
            weights[i] = if pos || neg { 1.0 } else { 0.0 };
            if let (true, Some(g)) = (pos, arg) {
                matched[i] = g as u32;
                targets[i * 7..][..7].copy_from_slice(&encode_row(&anchors[i * 7..][..7], &gt[g * 7..][..7]));
            }
        }
        Ok(vec![
            Tensor::from_f32([a], labels)?,
            Tensor::from_f32([a], weights)?,
            Tensor::from_f32([a, 7], targets)?,
            Tensor::from_u32([a], matched)?,
        ])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let (a, m) = (cx.inputs[0].shape.dims()[0], cx.inputs[1].shape.dims()[0]);
        let p = |c: (usize, usize)| params(a, m, c, self.pos_iou, self.neg_iou);
        // One invocation per anchor runs through the boxes c0..c1 of its
        // dispatch (llvmpipe's loop limiter): its own corners once (4 loop
        // steps), then per box a skip or an outer step, the box's corners and
        // one clipping.
        let mut v = Vec::new();
        let boxes_per_dispatch = (LOOP_BUDGET - 4) / (2 + 4 + LOOPS_PER_CLIP);
        let mut c0 = 0;
        while c0 < m {
            let c1 = (c0 + boxes_per_dispatch).min(m);
            v.push(
                Dispatch::new("anchors", "anchor_iou")
                    .uniforms(p((c0, c1)))
                    .read(Slot::In(0))
                    .read(Slot::In(1))
                    .write(Slot::Scratch(0))
                    .groups(cx.grid(a, 64)),
            );
            c0 = c1;
        }
        // Each box's best IoU, LOOP_BUDGET anchors per dispatch (llvmpipe's loop limiter).
        let mut c0 = 0;
        while c0 < a {
            let c1 = (c0 + LOOP_BUDGET).min(a);
            v.push(
                Dispatch::new("anchors", "gt_best")
                    .uniforms(p((c0, c1)))
                    .read(Slot::Scratch(0))
                    .write(Slot::Scratch(1))
                    .groups(cx.grid(m, 64)),
            );
            c0 = c1;
        }
        v.push(
            Dispatch::new("anchors", "assign")
                .uniforms(p((0, 0)))
                .read(Slot::In(0))
                .read(Slot::In(1))
                .read(Slot::Scratch(0))
                .read(Slot::Scratch(1))
                .write(Slot::Out(0))
                .write(Slot::Out(1))
                .write(Slot::Out(2))
                .write(Slot::Out(3))
                .groups(cx.grid(a, 64)),
        );
        Ok(v)
    }
}

impl Graph {
    pub fn box_encode(&mut self, anchors: ValueId, boxes: ValueId) -> Result<ValueId> {
        self.apply1(Arc::new(BoxEncode), &[anchors, boxes])
    }
    pub fn box_decode(&mut self, anchors: ValueId, codes: ValueId) -> Result<ValueId> {
        self.apply1(Arc::new(BoxDecode), &[anchors, codes])
    }
    pub fn box_residual_delta(&mut self, pred: ValueId, target: ValueId) -> Result<ValueId> {
        self.apply1(Arc::new(BoxResidualDelta), &[pred, target])
    }
    /// (labels, weights, targets, matched); see the module notes.
    pub fn anchor_targets(
        &mut self,
        anchors: ValueId,
        gt: ValueId,
        pos_iou: f32,
        neg_iou: f32,
    ) -> Result<(ValueId, ValueId, ValueId, ValueId)> {
        let v = self.apply(Arc::new(AnchorTargets { pos_iou, neg_iou }), &[anchors, gt])?;
        Ok((v[0], v[1], v[2], v[3]))
    }
}

/// Anchors on a BEV grid, rows in (cell, rotation) order — cell = iy * nx + ix
/// with centres at (x0 + (ix + 0.5) dx, y0 + (iy + 0.5) dy) — as the detection
/// head's [rotations, ny, nx] maps are laid out after a transpose.
pub fn anchor_grid(
    origin: [f32; 2],
    cell: [f32; 2],
    nx: usize,
    ny: usize,
    size: [f32; 3],
    z: f32,
    rotations: &[f32],
) -> Result<Tensor> {
    let mut v = Vec::with_capacity(nx * ny * rotations.len() * 7);
    for iy in 0..ny {
        for ix in 0..nx {
            for &r in rotations {
                v.extend([
                    origin[0] + (ix as f32 + 0.5) * cell[0],
                    origin[1] + (iy as f32 + 0.5) * cell[1],
                    z,
                    size[0],
                    size[1],
                    size[2],
                    r,
                ]);
            }
        }
    }
    Tensor::from_f32([nx * ny * rotations.len(), 7], v)
}

pub fn specs() -> Vec<OpSpec> {
    vec![
        OpSpec {
            name: "box_encode",
            summary: "residual code of boxes against anchors (SECOND, eq. 3.1)",
            inputs: &["anchors", "boxes"],
            outputs: &["codes"],
            attrs: &[],
            build: |_: &Attrs| -> Result<OpRef> { Ok(Arc::new(BoxEncode)) },
        },
        OpSpec {
            name: "box_decode",
            summary: "boxes from anchors and residual codes (inverse of box_encode)",
            inputs: &["anchors", "codes"],
            outputs: &["boxes"],
            attrs: &[],
            build: |_: &Attrs| -> Result<OpRef> { Ok(Arc::new(BoxDecode)) },
        },
        OpSpec {
            name: "box_residual_delta",
            summary: "pred - target per code, sin() on the angle (eq. 3.5)",
            inputs: &["pred", "target"],
            outputs: &["delta"],
            attrs: &[],
            build: |_: &Attrs| -> Result<OpRef> { Ok(Arc::new(BoxResidualDelta)) },
        },
        OpSpec {
            name: "anchor_targets",
            summary: "positive / negative / ignored anchors and regression targets by rotated BEV IoU",
            inputs: &["anchors", "gt"],
            outputs: &["labels", "weights", "targets", "matched"],
            attrs: &[
                AttrSpec { name: "pos_iou", doc: "float = 0.6" },
                AttrSpec { name: "neg_iou", doc: "float = 0.45" },
            ],
            build: |a: &Attrs| -> Result<OpRef> {
                Ok(Arc::new(AnchorTargets {
                    pos_iou: a.float("pos_iou", 0.6)? as f32,
                    neg_iou: a.float("neg_iou", 0.45)? as f32,
                }))
            },
        },
    ]
}

/// Anchors of a small grid and ground-truth boxes near them (some padding rows).
pub fn scene_sample(nx: usize, ny: usize, g: usize, pad: usize, seed: u64) -> (Tensor, Tensor) {
    let anchors = anchor_grid(
        [0.0, -0.4 * ny as f32],
        [0.8, 0.8],
        nx,
        ny,
        [3.9, 1.6, 1.56],
        -1.0,
        &[0.0, std::f32::consts::FRAC_PI_2],
    )
    .expect("anchors");
    let u = uniform([g, 7], 0.0, 1.0, seed);
    let u = u.as_f32().expect("f32");
    let mut v = Vec::new();
    for r in u.chunks_exact(7) {
        let (x, y) = (r[0] * 0.8 * nx as f32, (r[1] - 0.5) * 0.8 * ny as f32);
        v.extend([x, y, -1.0 + 0.4 * (r[2] - 0.5), 3.4 + r[3], 1.4 + 0.4 * r[4], 1.4 + 0.3 * r[5], (r[6] - 0.5) * 6.0]);
    }
    v.extend(std::iter::repeat_n(0.0, pad * 7));
    (anchors, Tensor::from_f32([g + pad, 7], v).expect("gt"))
}

fn codes(a: usize, seed: u64) -> Tensor {
    let u = uniform([a, 7], -1.0, 1.0, seed);
    Tensor::from_f32([a, 7], u.as_f32().expect("f32").iter().map(|x| 0.5 * x).collect()).expect("codes")
}

pub fn samples() -> Vec<Sample> {
    let mut v = Vec::new();
    // The last: 700 boxes on 24 anchors, every pair clipped, over two anchor_iou dispatches.
    for (nx, ny, g, pad, seed) in [(4, 3, 1, 0, 1u64), (30, 20, 12, 4, 2), (60, 50, 30, 10, 3), (4, 3, 700, 0, 4)] {
        let (anchors, gt) = scene_sample(nx, ny, g, pad, 2300 + seed);
        let a = anchors.dims()[0];
        v.push(Sample {
            name: format!("anchor_targets {a} anchors x {} boxes", g + pad),
            op: Arc::new(AnchorTargets { pos_iou: 0.6, neg_iou: 0.45 }),
            inputs: vec![anchors.clone(), gt],
            // Labels and indices exact; codes to float rounding (log, division).
            tol: Tol::new(1e-5, 1e-5),
            edge_case: false,
        });
        let boxes = Tensor::from_f32(
            [a, 7],
            (0..a)
                .flat_map(|i| {
                    decode_row(
                        &anchors.as_f32().expect("f32")[i * 7..][..7],
                        &codes(a, 2400 + seed).as_f32().expect("f32")[i * 7..][..7],
                    )
                })
                .collect(),
        )
        .expect("boxes");
        v.push(Sample {
            name: format!("box_encode {a}"),
            op: Arc::new(BoxEncode),
            inputs: vec![anchors.clone(), boxes],
            tol: Tol::new(1e-5, 1e-5),
            edge_case: false,
        });
        v.push(Sample {
            name: format!("box_decode {a}"),
            op: Arc::new(BoxDecode),
            inputs: vec![anchors.clone(), codes(a, 2500 + seed)],
            tol: Tol::new(1e-5, 1e-5),
            edge_case: false,
        });
        v.push(Sample {
            name: format!("box_decode_backward {a}"),
            op: Arc::new(BoxDecodeBackward),
            inputs: vec![anchors.clone(), codes(a, 2600 + seed), codes(a, 2650 + seed)],
            tol: Tol::new(1e-5, 1e-5),
            edge_case: false,
        });
        let (p, t) = (uniform([a, 7], -4.0, 4.0, 2700 + seed), uniform([a, 7], -4.0, 4.0, 2750 + seed));
        v.push(Sample {
            name: format!("box_residual_delta {a}"),
            op: Arc::new(BoxResidualDelta),
            inputs: vec![p.clone(), t.clone()],
            tol: Tol::new(1e-5, 1e-5),
            edge_case: false,
        });
        v.push(Sample {
            name: format!("box_residual_delta_backward {a}"),
            op: Arc::new(BoxResidualDeltaBackward),
            inputs: vec![p, t, codes(a, 2800 + seed)],
            tol: Tol::new(1e-5, 1e-5),
            edge_case: false,
        });
    }
    v
}
