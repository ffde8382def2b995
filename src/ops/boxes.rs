//! Rotated boxes: `bev_iou_rotated` (boxes x, y, l, w, yaw), `iou3d_rotated`
//! (x, y, z, l, w, h, yaw with z the box centre) and `nms_rotated`.
//! Kernels: shaders/boxes.wgsl.
//!
//! Pinned:
//! - the BEV intersection is exact polygon clipping (Sutherland-Hodgman of
//!   one rectangle by the other, edges inclusive); corners are (+-l/2, +-w/2)
//!   rotated by yaw (counter-clockwise from x) about (x, y);
//! - IoU = intersection / (area_a + area_b - intersection), 0 when the union
//!   is 0 (degenerate boxes); coincident boxes give 1, contained ones the
//!   area ratio, touching ones 0;
//! - a box is valid when its sizes (l, w; and h in 3D) are positive and all
//!   its values finite; an invalid box has area 0 and IoU 0 with every box,
//!   itself included (so IoU is symmetric in its arguments whatever the
//!   input); IoU computes each pair scaled by a power of two that brings its
//!   largest magnitude to [1, 2), which changes no bit of ordinary boxes and
//!   keeps huge or tiny but finite ones exact (a 1e30 m box has IoU 1 with
//!   itself); NMS clips in the boxes' own units;
//! - NMS is greedy by score (descending; ties to the lowest index; NaN scores
//!   last), a box is suppressed when its IoU with a kept box is > threshold;
//!   keep holds up to max_out original indices in order, then 0xFFFFFFFF;
//!   count [1] is how many were kept; at most `NmsRotated::MAX_BOXES` boxes
//!   (131072), more are refused.
//!
//! The GPU's greedy pass tests a kept box only against the boxes of the
//! spatial blocks (64 boxes in Morton order of their centres) its circle can
//! reach, so its work is kept x nearby boxes; the pairs it tests get the same
//! circle test and clipping as the CPU's, so the result is the same bits.

use super::kernel::{LOOP_BUDGET, u32_of};
use super::sort::{KeyKind, radix_scratch, sort_rows};
use super::testdata::uniform;
use super::uniforms::BoxParams;
use super::{AttrSpec, Attrs, Dispatch, EncodeCtx, Op, OpRef, OpSpec, Sample, Slot, Tol, expect_inputs};
use crate::graph::{Graph, ValueId};
use crate::tensor::{DType, Tensor, TensorInfo};
use crate::{Error, Result, shape_err};
use std::sync::Arc;

/// Loop iterations of one clipping in shaders/boxes.wgsl at most.
pub(crate) const LOOPS_PER_CLIP: usize = 4 + 4 * (8 + 9) + 8;

/// Candidates per spatial block of NMS, and lanes of its greedy workgroup
/// (NMS_BLOCK, NMS_WG in shaders/boxes.wgsl).
const NMS_BLOCK: usize = 64;
const NMS_LANES: usize = 64;

/// A rectangle's corners (counter-clockwise) and area.
#[derive(Clone, Copy, Debug)]
pub struct Rect {
    pub c: [[f32; 2]; 4],
    pub area: f32,
}

impl Rect {
    pub fn new(x: f32, y: f32, l: f32, w: f32, yaw: f32) -> Rect {
        let (cs, sn) = (yaw.cos(), yaw.sin());
        let hx = [0.5 * l, -0.5 * l, -0.5 * l, 0.5 * l];
        let hy = [0.5 * w, 0.5 * w, -0.5 * w, -0.5 * w];
        let c = std::array::from_fn(|k| [x + (hx[k] * cs - hy[k] * sn), y + (hx[k] * sn + hy[k] * cs)]);
        let valid = l > 0.0 && w > 0.0 && [x, y, l, w, yaw].iter().all(|v| v.is_finite());
        Rect { c, area: if valid { l * w } else { 0.0 } }
    }
    /// A box row (x, y, l, w, yaw) or (x, y, z, l, w, h, yaw).
    pub fn of(b: &[f32]) -> Rect {
        if b.len() == 7 { Rect::new(b[0], b[1], b[3], b[4], b[6]) } else { Rect::new(b[0], b[1], b[2], b[3], b[4]) }
    }
}

fn cross2(a: [f32; 2], b: [f32; 2]) -> f32 {
    a[0] * b[1] - a[1] * b[0]
}

fn sub(a: [f32; 2], b: [f32; 2]) -> [f32; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

/// Area of a ∩ b, clipping a by the edges of b (the kernel's algorithm).
pub fn intersection_area(a: &Rect, b: &Rect) -> f32 {
    if a.area <= 0.0 || b.area <= 0.0 {
        return 0.0;
    }
    let mut poly: Vec<[f32; 2]> = a.c.to_vec();
    for e in 0..4 {
        let (e0, e1) = (b.c[e], b.c[(e + 1) % 4]);
        let dir = sub(e1, e0);
        let mut out = Vec::with_capacity(8);
        for k in 0..poly.len() {
            let (cur, nxt) = (poly[k], poly[(k + 1) % poly.len()]);
            let (sc, sn) = (cross2(dir, sub(cur, e0)), cross2(dir, sub(nxt, e0)));
            if sc >= 0.0 {
                out.push(cur);
            }
            if (sc >= 0.0) != (sn >= 0.0) {
                let t = sc / (sc - sn);
                out.push([cur[0] + (nxt[0] - cur[0]) * t, cur[1] + (nxt[1] - cur[1]) * t]);
            }
        }
        out.truncate(8);
        poly = out;
        if poly.is_empty() {
            return 0.0;
        }
    }
    // The kernel's summation order over 8 terms (0 past the last vertex).
    let n = poly.len();
    let t = |k: usize| if k < n { cross2(poly[k], poly[(k + 1) % n]) } else { 0.0 };
    let s = ((((t(0) + t(1)) + t(2)) + t(3)) + ((t(4) + t(5)) + t(6))) + t(7);
    (0.5 * s).abs()
}

/// Do the circles through the corners of two rectangles meet? (The kernel's
/// test, squared: centres no farther apart than the sum of the radii.)
fn circles_meet(a: &Rect, b: &Rect) -> bool {
    let centre = |r: &Rect| [0.5 * (r.c[0][0] + r.c[2][0]), 0.5 * (r.c[0][1] + r.c[2][1])];
    let radius = |r: &Rect| {
        let d = sub(r.c[0], r.c[2]);
        0.5 * (d[0] * d[0] + d[1] * d[1]).sqrt()
    };
    let d = sub(centre(a), centre(b));
    let reach = radius(a) + radius(b);
    d[0] * d[0] + d[1] * d[1] <= reach * reach
}

pub fn iou_of(inter: f32, a: f32, b: f32) -> f32 {
    let union = a + b - inter;
    if union > 0.0 { inter / union } else { 0.0 }
}

/// Is a box row valid: positive sizes, every value finite?
pub fn box_valid(r: &[f32]) -> bool {
    let sizes: &[f32] = if r.len() == 7 { &r[3..6] } else { &r[2..4] };
    r.iter().all(|v| v.is_finite()) && sizes.iter().all(|&v| v > 0.0)
}

/// The power of two that brings the largest magnitude of a pair of valid
/// box rows (all but the yaw) to [1, 2): IoU is scale-free, and scaling by a
/// power of two rounds exactly, so only overflow and underflow change.
pub fn pair_scale(a: &[f32], b: &[f32]) -> f32 {
    let m = a[..a.len() - 1].iter().chain(&b[..b.len() - 1]).fold(0.0f32, |m, v| m.max(v.abs()));
    // floor(log2 m) from the exponent bits (subnormals count as 2^-127).
    let e = (m.to_bits() >> 23) as i32 - 127;
    f32::from_bits(((127 - e) as u32) << 23)
}

/// The BEV IoU of two rectangles in their own units (NMS).
pub fn rect_iou(a: &Rect, b: &Rect) -> f32 {
    iou_of(intersection_area(a, b), a.area, b.area)
}

/// IoU of two box rows (5 values: BEV; 7 values: 3D).
pub fn box_iou(a: &[f32], b: &[f32]) -> f32 {
    if !box_valid(a) || !box_valid(b) {
        return 0.0;
    }
    let s = pair_scale(a, b);
    let yaw = a.len() - 1;
    let scaled =
        |r: &[f32]| -> Vec<f32> { r.iter().enumerate().map(|(k, &v)| if k == yaw { v } else { v * s }).collect() };
    let (a, b) = (&scaled(a)[..], &scaled(b)[..]);
    let (ra, rb) = (Rect::of(a), Rect::of(b));
    let inter = intersection_area(&ra, &rb);
    if a.len() == 7 {
        let (ha, hb) = (a[5], b[5]);
        let overlap = ((a[2] + 0.5 * ha).min(b[2] + 0.5 * hb) - (a[2] - 0.5 * ha).max(b[2] - 0.5 * hb)).max(0.0);
        iou_of(inter * overlap, ra.area * ha, rb.area * hb)
    } else {
        iou_of(inter, ra.area, rb.area)
    }
}

/// IoU matrix [N, M] of boxes with `dims` values each (5 or 7).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct IouRotated {
    pub dims: usize,
}

impl IouRotated {
    fn op_name(&self) -> &'static str {
        if self.dims == 7 { "iou3d_rotated" } else { "bev_iou_rotated" }
    }
}

fn box_count(op: &str, what: &str, t: &TensorInfo, dims: usize) -> Result<usize> {
    let d = t.shape.dims();
    if t.dtype != DType::F32 || d.len() != 2 || d[1] != dims {
        let layout = if dims == 7 { "x, y, z, l, w, h, yaw" } else { "x, y, l, w, yaw" };
        return Err(shape_err!("{op}: {what} are {t}, expected f32 [N, {dims}] ({layout})"));
    }
    Ok(d[0])
}

impl Op for IouRotated {
    fn name(&self) -> &'static str {
        self.op_name()
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs(self.op_name(), inputs, 2, 2)?;
        let n = box_count(self.op_name(), "boxes_a", &inputs[0], self.dims)?;
        let m = box_count(self.op_name(), "boxes_b", &inputs[1], self.dims)?;
        u32_of(n * m, "IoU elements")?;
        Ok(vec![TensorInfo::new(DType::F32, [n, m])])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (a, b) = (inputs[0].as_f32()?, inputs[1].as_f32()?);
        let (n, m, d) = (inputs[0].dims()[0], inputs[1].dims()[0], self.dims);
        let mut out = Vec::with_capacity(n * m);
        for i in 0..n {
            for j in 0..m {
                out.push(box_iou(&a[i * d..][..d], &b[j * d..][..d]));
            }
        }
        Ok(vec![Tensor::from_f32([n, m], out)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let (n, m) = (cx.inputs[0].shape.dims()[0], cx.inputs[1].shape.dims()[0]);
        let p = BoxParams { n: n as u32, m: m as u32, dims: self.dims as u32, one: 1.0, ..Default::default() };
        Ok(vec![
            Dispatch::new("boxes", "iou_matrix")
                .uniforms(p)
                .read(Slot::In(0))
                .read(Slot::In(1))
                .write(Slot::Out(0))
                .groups(cx.grid(n * m, 64)),
        ])
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NmsRotated {
    pub iou_threshold: f32,
    pub max_out: usize,
}

impl NmsRotated {
    /// Boxes refused beyond this: the greedy kernel lists the blocks a kept
    /// box can reach in workgroup memory (NMS_MAX_BLOCKS x NMS_BLOCK).
    pub const MAX_BOXES: usize = 2048 * NMS_BLOCK;

    /// `m` carries the block count, `c0` the loop budget a dispatch may start a candidate within.
    fn params(&self, n: usize, blocks: usize, limit: usize, first: bool, last: bool) -> BoxParams {
        BoxParams {
            n: n as u32,
            m: blocks as u32,
            dims: 5,
            _words: 0,
            threshold: self.iou_threshold,
            max_out: self.max_out as u32,
            c0: limit as u32,
            c1: 0,
            one: 1.0,
            first: first as u32,
            last: last as u32,
            _p0: 0,
        }
    }
    /// The greedy order: by score descending, NaN last, ties to the lowest index.
    pub fn order(scores: &[f32]) -> Vec<usize> {
        let key = |s: f32| if s.is_nan() { f32::NEG_INFINITY } else { s };
        let mut order: Vec<usize> = (0..scores.len()).collect();
        order.sort_by(|&a, &b| key(scores[b]).total_cmp(&key(scores[a])));
        order
    }
}

impl Op for NmsRotated {
    fn name(&self) -> &'static str {
        "nms_rotated"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("nms_rotated", inputs, 2, 2)?;
        let n = box_count("nms_rotated", "boxes", &inputs[0], 5)?;
        let s = &inputs[1];
        if s.dtype != DType::F32 || s.shape.dims() != [n] {
            return Err(shape_err!("nms_rotated: scores are {s}, expected f32 [{n}]"));
        }
        u32_of(n * 12, "box elements")?;
        if n > NmsRotated::MAX_BOXES {
            return Err(shape_err!(
                "nms_rotated: {n} boxes exceed the limit of {} (take the top-scoring ones first)",
                NmsRotated::MAX_BOXES
            ));
        }
        if self.max_out == 0 || !self.iou_threshold.is_finite() {
            return Err(Error::Attr(format!(
                "nms_rotated: max_out must be at least 1 and iou_threshold finite, got {} and {}",
                self.max_out, self.iou_threshold
            )));
        }
        Ok(vec![TensorInfo::new(DType::U32, [self.max_out]), TensorInfo::new(DType::U32, [1])])
    }
    fn scratch(&self, inputs: &[TensorInfo], _outputs: &[TensorInfo]) -> Vec<TensorInfo> {
        // Score keys, the sorts' scratch, the score order, the rectangles, the
        // removed flags; Morton keys and order, block entries and boxes, the
        // carried state and the centres' bounds.
        let n = inputs[0].shape.dims()[0].max(1);
        let blocks = n.div_ceil(NMS_BLOCK);
        let mut v = vec![TensorInfo::new(DType::F32, [n])];
        v.extend(radix_scratch(n));
        v.push(TensorInfo::new(DType::U32, [n]));
        v.push(TensorInfo::new(DType::F32, [n * 12]));
        v.push(TensorInfo::new(DType::U32, [n]));
        v.push(TensorInfo::new(DType::U32, [n]));
        v.push(TensorInfo::new(DType::U32, [n]));
        v.push(TensorInfo::new(DType::F32, [blocks * NMS_BLOCK * 4]));
        v.push(TensorInfo::new(DType::F32, [blocks * 4]));
        v.push(TensorInfo::new(DType::U32, [4]));
        v.push(TensorInfo::new(DType::F32, [4]));
        v
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (boxes, scores) = (inputs[0].as_f32()?, inputs[1].as_f32()?);
        let order = NmsRotated::order(scores);
        let mut removed = vec![false; order.len()];
        let mut keep = Vec::new();
        for (s, &i) in order.iter().enumerate() {
            if removed[s] || keep.len() >= self.max_out {
                continue;
            }
            keep.push(i as u32);
            let ra = Rect::of(&boxes[i * 5..][..5]);
            for (t, &j) in order.iter().enumerate().skip(s + 1) {
                // The kernel's bounding-circle test: far pairs are not clipped.
                let b = &boxes[j * 5..][..5];
                if !circles_meet(&ra, &Rect::of(b)) {
                    continue;
                }
                if rect_iou(&ra, &Rect::of(b)) > self.iou_threshold {
                    removed[t] = true;
                }
            }
        }
        let count = keep.len() as u32;
        keep.resize(self.max_out, u32::MAX);
        Ok(vec![Tensor::from_u32([self.max_out], keep)?, Tensor::from_u32([1], vec![count])?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let n = cx.inputs[0].shape.dims()[0];
        let s = Slot::Scratch;
        let (keys, order, rects, removed) = (s(0), s(6), s(7), s(8));
        let (mkeys, morder, entries, boxes, state, bounds) = (s(9), s(10), s(11), s(12), s(13), s(14));
        let blocks = n.div_ceil(NMS_BLOCK);
        let p = self.params(n, blocks, 0, true, true);
        let (keep, count) = (Slot::Out(0), Slot::Out(1));
        let mut v = Vec::new();
        if n > 0 {
            v.push(
                Dispatch::new("boxes", "nms_keys").uniforms(p).read(Slot::In(1)).write(keys).groups(cx.grid(n, 256)),
            );
            v.extend(sort_rows(cx, n, n, KeyKind::F32, true, 32, keys, 1, order)?);
            v.push(
                Dispatch::new("boxes", "nms_rects")
                    .uniforms(p)
                    .read(Slot::In(0))
                    .read(order)
                    .write(rects)
                    .groups(cx.grid(n, 256)),
            );
            // The spatial blocks: Morton order of the circle centres.
            v.push(Dispatch::new("boxes", "nms_bounds").uniforms(p).read(rects).write(bounds).groups([1, 1, 1]));
            v.push(
                Dispatch::new("boxes", "nms_morton")
                    .uniforms(p)
                    .read(rects)
                    .read(bounds)
                    .write(mkeys)
                    .groups(cx.grid(n, 256)),
            );
            v.extend(sort_rows(cx, n, n, KeyKind::U32, false, 32, mkeys, 1, morder)?);
            v.push(
                Dispatch::new("boxes", "nms_blocks")
                    .uniforms(p)
                    .read(rects)
                    .read(morder)
                    .write(entries)
                    .write(boxes)
                    .groups(cx.grid(blocks, 64)),
            );
        }
        // The greedy pass stops a dispatch before a candidate whose worst case
        // (block tests, then every block in reach, each pair clipped) could
        // outrun the loop budget. Dispatches for the worst case of all the
        // work: the first's initialisation, scanning every candidate, and
        // min(N, max_out) kept ones at their worst; the ones after the work is
        // done return at once.
        let worst_kept = 4 + blocks.div_ceil(NMS_LANES) + blocks.div_ceil(NMS_LANES / NMS_BLOCK) * (LOOPS_PER_CLIP + 2);
        let limit = LOOP_BUDGET - worst_kept - 4;
        let work = n / NMS_LANES + 1 + 2 * n + n.min(self.max_out) * worst_kept;
        let dispatches = work.div_ceil(limit - 1) + 1;
        for d in 0..dispatches {
            let p = self.params(n, blocks, limit, d == 0, d + 1 == dispatches);
            let greedy = Dispatch::new("boxes", "nms_greedy")
                .uniforms(p)
                .read(order)
                .read(rects)
                .write(removed)
                .write(keep)
                .write(count);
            v.push(greedy.read(entries).read(boxes).write(state).groups([1, 1, 1]));
        }
        Ok(v)
    }
}

impl Graph {
    /// IoU [N, M] of rotated BEV boxes [N, 5] and [M, 5].
    pub fn bev_iou_rotated(&mut self, a: ValueId, b: ValueId) -> Result<ValueId> {
        self.apply1(Arc::new(IouRotated { dims: 5 }), &[a, b])
    }
    /// (keep [max_out], count [1]) of greedy rotated NMS.
    pub fn nms_rotated(
        &mut self,
        boxes: ValueId,
        scores: ValueId,
        iou_threshold: f32,
        max_out: usize,
    ) -> Result<(ValueId, ValueId)> {
        let v = self.apply(Arc::new(NmsRotated { iou_threshold, max_out }), &[boxes, scores])?;
        Ok((v[0], v[1]))
    }
}

pub fn specs() -> Vec<OpSpec> {
    vec![
        OpSpec {
            name: "bev_iou_rotated",
            summary: "IoU of rotated BEV boxes (x, y, l, w, yaw) by exact polygon clipping",
            inputs: &["boxes_a", "boxes_b"],
            outputs: &["iou"],
            attrs: &[],
            build: |_: &Attrs| -> Result<OpRef> { Ok(Arc::new(IouRotated { dims: 5 })) },
        },
        OpSpec {
            name: "iou3d_rotated",
            summary: "3D IoU of boxes (x, y, z, l, w, h, yaw), z the box centre",
            inputs: &["boxes_a", "boxes_b"],
            outputs: &["iou"],
            attrs: &[],
            build: |_: &Attrs| -> Result<OpRef> { Ok(Arc::new(IouRotated { dims: 7 })) },
        },
        OpSpec {
            name: "nms_rotated",
            summary: "greedy rotated NMS by score (ties to the lowest index)",
            inputs: &["boxes", "scores"],
            outputs: &["keep", "count"],
            attrs: &[
                AttrSpec { name: "iou_threshold", doc: "float = 0.5 (suppress when IoU > it)" },
                AttrSpec { name: "max_out", doc: "integer = 100" },
            ],
            build: |a: &Attrs| -> Result<OpRef> {
                Ok(Arc::new(NmsRotated {
                    iou_threshold: a.float("iou_threshold", 0.5)? as f32,
                    max_out: a.usize("max_out", 100)?,
                }))
            },
        },
    ]
}

/// Random boxes [n, dims] in a `span` x `span` area, some overlapping.
pub fn random_boxes(n: usize, dims: usize, span: f32, seed: u64) -> Tensor {
    let u = uniform([n, dims], 0.0, 1.0, seed);
    let u = u.as_f32().expect("f32");
    let mut v = Vec::with_capacity(n * dims);
    for i in 0..n {
        let r = &u[i * dims..][..dims];
        let (x, y, l, w, yaw) =
            (r[0] * span, r[1] * span, 1.0 + 4.0 * r[2], 0.5 + 2.0 * r[3], (r[dims - 1] - 0.5) * 7.0);
        if dims == 7 {
            v.extend([x, y, -1.0 + r[4], l, w, 1.0 + r[5], yaw]);
        } else {
            v.extend([x, y, l, w, yaw]);
        }
    }
    Tensor::from_f32([n, dims], v).expect("shape")
}

pub fn samples() -> Vec<Sample> {
    let mut v = Vec::new();
    // Coincident, contained, touching, rotated copies and degenerate boxes first.
    let special = Tensor::from_f32(
        [6, 5],
        vec![
            0.0, 0.0, 4.0, 2.0, 0.3, 0.0, 0.0, 4.0, 2.0, 0.3, 0.0, 0.0, 2.0, 1.0, 0.3, 4.0, 0.0, 4.0, 2.0, 0.0, 0.0,
            0.0, 4.0, 2.0, 1.5707964, 1.0, 1.0, 0.0, 2.0, 0.0,
        ],
    )
    .expect("special");
    v.push(Sample {
        name: "bev_iou_rotated special cases".into(),
        op: Arc::new(IouRotated { dims: 5 }),
        inputs: vec![special.clone(), special],
        tol: Tol::new(1e-5, 1e-5),
        edge_case: false,
    });
    for (n, m, seed) in [(1, 1, 1), (40, 30, 2), (200, 150, 3)] {
        v.push(Sample {
            name: format!("bev_iou_rotated {n}x{m}"),
            op: Arc::new(IouRotated { dims: 5 }),
            inputs: vec![random_boxes(n, 5, 12.0, 1900 + seed), random_boxes(m, 5, 12.0, 1950 + seed)],
            tol: Tol::new(1e-5, 1e-5),
            edge_case: false,
        });
        v.push(Sample {
            name: format!("iou3d_rotated {n}x{m}"),
            op: Arc::new(IouRotated { dims: 7 }),
            inputs: vec![random_boxes(n, 7, 12.0, 1910 + seed), random_boxes(m, 7, 12.0, 1960 + seed)],
            tol: Tol::new(1e-5, 1e-5),
            edge_case: false,
        });
    }
    for (n, thr, max_out, seed) in [(1, 0.5, 4, 1), (50, 0.3, 100, 2), (500, 0.5, 64, 3), (4096, 0.7, 500, 4)] {
        let boxes = random_boxes(n, 5, (n as f32).sqrt() * 3.0, 1980 + seed);
        // Quantised scores: many ties (the lowest index must win).
        let scores = Tensor::from_f32(
            [n],
            uniform([n], 0.0, 10.0, 1990 + seed).as_f32().expect("f32").iter().map(|x| x.floor()).collect(),
        )
        .expect("n");
        v.push(Sample {
            name: format!("nms_rotated N={n} thr={thr} max_out={max_out}"),
            op: Arc::new(NmsRotated { iou_threshold: thr, max_out }),
            inputs: vec![boxes, scores],
            tol: Tol::EXACT,
            edge_case: false,
        });
    }
    // Every box within reach of every other (all blocks tested, most pairs
    // clipped, few suppressed): the greedy pass stops and resumes over
    // several dispatches under the loop budget.
    let crowded = random_boxes(6000, 5, 10.0, 1985);
    v.push(Sample {
        name: "nms_rotated N=6000 crowded thr=0.9 max_out=300 (resumed over dispatches)".into(),
        op: Arc::new(NmsRotated { iou_threshold: 0.9, max_out: 300 }),
        inputs: vec![crowded, uniform([6000], 0.0, 1.0, 1986)],
        tol: Tol::EXACT,
        edge_case: false,
    });
    // Non-finite coordinates: their blocks are always tested, their pairs never meet.
    let mut odd = random_boxes(300, 5, 40.0, 1987).as_f32().expect("f32").to_vec();
    for (row, col, x) in [(3, 0, f32::NAN), (70, 1, f32::INFINITY), (150, 2, f32::NAN), (151, 4, f32::NEG_INFINITY)] {
        odd[row * 5 + col] = x;
    }
    v.push(Sample {
        name: "nms_rotated N=300 with non-finite boxes".into(),
        op: Arc::new(NmsRotated { iou_threshold: 0.2, max_out: 400 }),
        inputs: vec![Tensor::from_f32([300, 5], odd).expect("300"), uniform([300], 0.0, 1.0, 1988)],
        tol: Tol::EXACT,
        edge_case: false,
    });
    v
}
