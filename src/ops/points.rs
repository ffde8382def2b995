//! Point sampling and grouping (PointNet++): `fps`, `random_sample`,
//! `group_points`, `three_interpolate` and the backward passes of the last
//! two. Kernels: shaders/points.wgsl. Neighbour search is in neighbors.rs.
//!
//! Pinned:
//! - FPS starts at index 0, uses squared Euclidean distance, breaks ties to
//!   the lowest index and skips no point; when m exceeds the valid count the
//!   remaining slots repeat index 0. A valid point with a non-finite
//!   coordinate is refused (CPU: an error; GPU: the run fails), naming it.
//! - random_sample draws without replacement: the valid points of each cloud
//!   ordered by Philox keys (stable, so equal keys keep index order), the
//!   first m kept; slots beyond the valid count repeat the first sample; an
//!   empty cloud gives 0. Same seed, same indices, on every adapter.
//! - group_points / three_interpolate read 0 for indices >= N (and give them
//!   no gradient); three_interpolate sums its 3 terms in slot order.
//! - Backward passes sum each point's contributions in slot order through a
//!   sorted index (CSR): deterministic, no float atomics.
//! - three_interpolate_weights: 1 / (sqrt(d2) + 1e-8), normalised (PointNet++).

use super::kernel::{LOOP_BUDGET, u32_of};
use super::neighbors::{check_count, cloud_dims, dist2, lattice, valid_counts};
use super::sort::{KeyKind, radix_scratch, segments_scratch, sort_rows, sort_segments};
use super::testdata::{normal, uints, uniform};
use super::uniforms::PointKernelParams;
use super::{AttrSpec, Attrs, Dispatch, EncodeCtx, Op, OpRef, OpSpec, Sample, Slot, Tol, expect_inputs};
use crate::graph::{Graph, ValueId};
use crate::rng::RngStream;
use crate::tensor::{DType, Tensor, TensorInfo};
use crate::{Error, Result, shape_err};
use std::sync::Arc;

/// The Philox stream of random_sample's keys (separate from the fills').
pub const RANDOM_SAMPLE_STREAM: u32 = 0x5A11;

/// Lanes of the FPS workgroup (FPS_WG in shaders/points.wgsl).
const FPS_LANES: usize = 64;

/// points.wgsl's uniforms.
#[derive(Default, Clone)]
pub(crate) struct PointParams {
    pub b: usize,
    pub n: usize,
    pub m: usize,
    pub k: usize,
    pub radius: f32,
    pub has_count: bool,
    pub c: usize,
    pub seed: u64,
    /// This dispatch's chunk (points or steps) and whether it is the first.
    pub j0: usize,
    pub j1: usize,
    pub first: bool,
}

impl PointParams {
    pub fn build(&self) -> Result<PointKernelParams> {
        Ok(PointKernelParams {
            b: u32_of(self.b, "batch")?,
            n: u32_of(self.n, "points")?,
            m: u32_of(self.m, "queries")?,
            k: u32_of(self.k, "slots")?,
            radius2: self.radius * self.radius,
            one: 1.0,
            has_count: self.has_count as u32,
            c: u32_of(self.c, "channels")?,
            seed_lo: self.seed as u32,
            seed_hi: (self.seed >> 32) as u32,
            stream: RANDOM_SAMPLE_STREAM,
            j0: u32_of(self.j0, "chunk start")?,
            j1: u32_of(self.j1, "chunk end")?,
            first: self.first as u32,
            _p0: 0,
            _p1: 0,
        })
    }
    /// One copy per chunk of `0..total` in pieces of `size` (at least one chunk).
    pub fn chunks(&self, total: usize, size: usize) -> Vec<PointParams> {
        let size = size.max(1);
        let n = total.div_ceil(size).max(1);
        (0..n)
            .map(|c| PointParams { j0: c * size, j1: ((c + 1) * size).min(total), first: c == 0, ..self.clone() })
            .collect()
    }
}

/// Farthest point sampling of m indices per cloud.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Fps {
    pub m: usize,
}

impl Fps {
    /// The most samples per cloud: the steps are serial and encoded up front
    /// (thousands of dispatches at this size).
    pub const MAX_SAMPLES: usize = 1 << 20;
}

impl Op for Fps {
    fn name(&self) -> &'static str {
        "fps"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("fps", inputs, 1, 2)?;
        let (b, n) = cloud_dims("fps", "points", &inputs[0])?;
        check_count("fps", inputs.get(1), b)?;
        if self.m == 0 || self.m > Fps::MAX_SAMPLES {
            return Err(Error::Attr(format!("fps: m must be 1..{}, got {}", Fps::MAX_SAMPLES, self.m)));
        }
        u32_of(b * n * 3, "coordinates")?;
        u32_of(b * self.m, "output elements")?;
        Ok(vec![TensorInfo::new(DType::U32, [b, self.m])])
    }
    fn scratch(&self, inputs: &[TensorInfo], _outputs: &[TensorInfo]) -> Vec<TensorInfo> {
        let (b, n) = (inputs[0].shape.dims()[0], inputs[0].shape.dims()[1]);
        if !Fps::bucketed(n) {
            // Structure of arrays per cloud: x, y, z, distance, each ceil(n / 4) vec4s.
            return vec![TensorInfo::new(DType::F32, [(b * 16 * n.div_ceil(4)).max(4)])];
        }
        // [x | y | z | d] in bucket order, the original indices, per bucket and
        // per group its box (two vec4s) and farthest point, the sort's keys,
        // scratch and order, and the clouds' bounds.
        let nb = Fps::buckets(n);
        let ng = nb / FPS_GROUP;
        let mut v = vec![
            TensorInfo::new(DType::F32, [b * 4 * nb * FPS_BUCKET]),
            TensorInfo::new(DType::U32, [b * nb * FPS_BUCKET]),
            TensorInfo::new(DType::F32, [b * nb * 8]),
            TensorInfo::new(DType::U32, [b * nb * 2]),
            TensorInfo::new(DType::U32, [b * n]),
        ];
        v.extend(radix_scratch(b * n));
        v.push(TensorInfo::new(DType::U32, [b * n]));
        v.push(TensorInfo::new(DType::F32, [b * 8]));
        v.push(TensorInfo::new(DType::F32, [b * ng * 8]));
        v.push(TensorInfo::new(DType::U32, [b * ng * 2]));
        v
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let p = inputs[0].as_f32()?;
        let (b, n) = (inputs[0].dims()[0], inputs[0].dims()[1]);
        let counts = valid_counts(inputs.get(1).copied(), b, n)?;
        check_finite("fps", p, &counts, n)?;
        let mut out = vec![0u32; b * self.m];
        for (bi, &nv) in counts.iter().enumerate() {
            let pt = |j: usize| &p[(bi * n + j) * 3..][..3];
            let mut dist = vec![f32::INFINITY; nv];
            let mut sel = 0;
            for s in 1..self.m.min(nv) {
                let (mut best, mut best_i) = (-1.0f32, 0);
                for (j, dj) in dist.iter_mut().enumerate() {
                    *dj = dj.min(dist2(pt(j), pt(sel)));
                    if *dj > best {
                        (best, best_i) = (*dj, j);
                    }
                }
                sel = best_i;
                out[bi * self.m + s] = sel as u32;
            }
        }
        Ok(vec![Tensor::from_u32([b, self.m], out)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let (b, n) = cloud_dims("fps", "points", &cx.inputs[0])?;
        if b > cx.caps.max_workgroups_per_dim as usize {
            return Err(shape_err!(
                "fps: batch {b} exceeds the adapter's {} workgroups per dimension",
                cx.caps.max_workgroups_per_dim
            ));
        }
        let has_count = cx.inputs.len() == 2;
        let count = if has_count { Slot::In(1) } else { Slot::In(0) };
        // Non-finite coordinates fail the run (fault_message names the first).
        let check = finite_check(cx, b, n, has_count, count)?;
        let mut v = if Fps::bucketed(n) {
            self.encode_bucketed(cx, b, n, has_count, count)?
        } else {
            self.encode_brute(b, n, has_count, count)?
        };
        v.insert(0, check);
        Ok(v)
    }
    fn fault_message(&self, words: &[u32]) -> String {
        non_finite_message("fps", words)
    }
}

/// The dispatch that fails a run whose valid points [B, N, 3] (input 0)
/// have a non-finite coordinate: `Slot::Fault` words as points_finite writes them.
pub(crate) fn finite_check(cx: &EncodeCtx, b: usize, n: usize, has_count: bool, count: Slot) -> Result<Dispatch> {
    let p = PointParams { b, n, has_count, ..Default::default() }.build()?;
    Ok(Dispatch::new("points", "points_finite")
        .uniforms(p)
        .read(Slot::In(0))
        .read(count)
        .write(Slot::Fault)
        .groups(cx.grid(b * n, 256)))
}

/// The CPU side of `finite_check`: the same refusal, the same message.
pub(crate) fn check_finite(op: &str, points: &[f32], counts: &[usize], n: usize) -> Result<()> {
    for (b, &nv) in counts.iter().enumerate() {
        if let Some(i) = (0..nv).find(|&i| points[(b * n + i) * 3..][..3].iter().any(|v| !v.is_finite())) {
            return Err(Error::Invalid(non_finite_text(op, b, i)));
        }
    }
    Ok(())
}

fn non_finite_text(op: &str, b: usize, i: usize) -> String {
    format!(
        "{op}: point {i} of cloud {b} has a non-finite coordinate (NaN or infinity); remove it, or leave it out with \
            the count input"
    )
}

/// The message of points_finite's fault words.
pub(crate) fn non_finite_message(op: &str, words: &[u32]) -> String {
    let (e, n) = ((!words[1]) as usize, (words[2] as usize).max(1));
    non_finite_text(op, e / n, e % n)
}

impl Fps {
    fn encode_brute(&self, b: usize, n: usize, has_count: bool, count: Slot) -> Result<Vec<Dispatch>> {
        // Each step loops over the cloud, four points per lane and iteration,
        // merges 4 components and reduces in 6 rounds.
        let steps_per_dispatch = LOOP_BUDGET / (n.div_ceil(4 * FPS_LANES) + 12);
        let base = PointParams { b, n, m: self.m, has_count, ..Default::default() };
        base.chunks(self.m, steps_per_dispatch)
            .into_iter()
            .map(|c| {
                Ok(Dispatch::new("points", "fps")
                    .uniforms(c.build()?)
                    .read(Slot::In(0))
                    .read(count)
                    .write(Slot::Scratch(0))
                    .write(Slot::Out(0))
                    .groups([b as u32, 1, 1]))
            })
            .collect()
    }
}

/// Lanes of the bucketed FPS workgroup (FB_WG in shaders/points.wgsl).
const FPS_BUCKET_LANES: usize = 8;

/// Points per FPS bucket and buckets per group (FB_POINTS, FB_GROUP in shaders/points.wgsl).
const FPS_BUCKET: usize = 32;
const FPS_GROUP: usize = 8;

impl Fps {
    /// Clouds from this size on are sampled through buckets: below it the
    /// sort costs more than the scans it saves. Above 256 x LOOP_BUDGET
    /// points the bounds pass would outrun the loop limiter.
    fn bucketed(n: usize) -> bool {
        (2048..=256 * LOOP_BUDGET).contains(&n)
    }

    /// Bucket slots per cloud: whole groups.
    fn buckets(n: usize) -> usize {
        n.div_ceil(FPS_BUCKET * FPS_GROUP) * FPS_GROUP
    }

    /// Bounds, Morton keys, a per-cloud sort, the bucket layout, then the steps.
    fn encode_bucketed(
        &self,
        cx: &EncodeCtx,
        b: usize,
        n: usize,
        has_count: bool,
        count: Slot,
    ) -> Result<Vec<Dispatch>> {
        let s = Slot::Scratch;
        let (soa, idx, boxes, stat, keys, order, bounds, gboxes, gstat) =
            (s(0), s(1), s(2), s(3), s(4), s(10), s(11), s(12), s(13));
        let nb = Fps::buckets(n);
        let ng = nb / FPS_GROUP;
        let base = PointParams { b, n, m: self.m, k: nb, has_count, ..Default::default() };
        let p = base.build()?;
        let mut v = vec![
            Dispatch::new("points", "fps_bounds")
                .uniforms(p)
                .read(Slot::In(0))
                .read(count)
                .write(bounds)
                .groups([b as u32, 1, 1]),
            Dispatch::new("points", "fps_keys")
                .uniforms(p)
                .read(Slot::In(0))
                .read(count)
                .read(bounds)
                .write(keys)
                .groups(cx.grid(b * n, 256)),
        ];
        v.extend(sort_rows(cx, b * n, n, KeyKind::U32, false, 32, keys, 5, order)?);
        let prepare = Dispatch::new("points", "fps_prepare").uniforms(p).read(Slot::In(0)).read(count).read(order);
        v.push(
            prepare
                .write(soa)
                .write(idx)
                .write(boxes)
                .write(stat)
                .write(gboxes)
                .write(gstat)
                .groups(cx.grid(b * ng, 64)),
        );
        // Per step and lane, worst case: its groups, each with 8 bucket tests,
        // 8 vec4 scans and a 4-way merge per bucket; then 3 reduction rounds.
        let per_group = 1 + FPS_GROUP * (1 + FPS_BUCKET / 4 + 3);
        let steps_per_dispatch = LOOP_BUDGET / (ng.div_ceil(FPS_BUCKET_LANES) * per_group + 4);
        for c in base.chunks(self.m, steps_per_dispatch) {
            let step = Dispatch::new("points", "fps_buckets")
                .uniforms(c.build()?)
                .read(Slot::In(0))
                .read(count)
                .write(soa)
                .write(Slot::Out(0));
            v.push(step.read(idx).read(boxes).write(stat).read(gboxes).write(gstat).groups([b as u32, 1, 1]));
        }
        Ok(v)
    }
}

/// m distinct random indices per cloud (count [B] optional: B = 1 without it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RandomSample {
    pub n: usize,
    pub m: usize,
    pub seed: u64,
}

impl RandomSample {
    fn batch(inputs: &[TensorInfo]) -> usize {
        inputs.first().map_or(1, |c| c.shape.dims()[0])
    }
}

impl Op for RandomSample {
    fn name(&self) -> &'static str {
        "random_sample"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("random_sample", inputs, 0, 1)?;
        if let Some(c) = inputs.first()
            && (c.dtype != DType::U32 || c.shape.rank() != 1)
        {
            return Err(shape_err!("random_sample: count is {c}, expected u32 [B]"));
        }
        if self.n == 0 || self.m == 0 || self.n > Fps::MAX_SAMPLES * 64 || self.m > Fps::MAX_SAMPLES * 64 {
            return Err(Error::Attr(format!(
                "random_sample: n and m must be 1..{}, got n={} m={}",
                Fps::MAX_SAMPLES * 64,
                self.n,
                self.m
            )));
        }
        let b = Self::batch(inputs);
        u32_of(b * self.n, "keys")?;
        Ok(vec![TensorInfo::new(DType::U32, [b, self.m])])
    }
    fn scratch(&self, inputs: &[TensorInfo], _outputs: &[TensorInfo]) -> Vec<TensorInfo> {
        let total = Self::batch(inputs) * self.n;
        let mut v = vec![TensorInfo::new(DType::U32, [total])];
        v.extend(radix_scratch(total));
        v.push(TensorInfo::new(DType::U32, [total]));
        v
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let b = inputs.first().map_or(1, |c| c.dims()[0]);
        let counts = valid_counts(inputs.first().copied(), b, self.n)?;
        let rng = RngStream::new(self.seed, RANDOM_SAMPLE_STREAM);
        let mut out = Vec::with_capacity(b * self.m);
        for (bi, &nv) in counts.iter().enumerate() {
            let key = |i: usize| if i < nv { rng.word((bi * self.n + i) as u64) } else { u32::MAX };
            let mut order: Vec<usize> = (0..self.n).collect();
            order.sort_by_key(|&i| key(i)); // stable
            let first = if nv == 0 { 0 } else { order[0] as u32 };
            out.extend((0..self.m).map(|s| if s < nv { order[s] as u32 } else { first }));
        }
        Ok(vec![Tensor::from_u32([b, self.m], out)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let b = Self::batch(cx.inputs);
        let total = b * self.n;
        let has_count = !cx.inputs.is_empty();
        let p = PointParams { b, n: self.n, m: self.m, has_count, seed: self.seed, ..Default::default() }.build()?;
        let (keys, sorted) = (Slot::Scratch(0), Slot::Scratch(6));
        // Without a count input the count binding gets a buffer it never reads.
        let count = if has_count { Slot::In(0) } else { sorted };
        let mut v = vec![
            Dispatch::new("points", "random_keys").uniforms(p).read(count).write(keys).groups(cx.grid(total, 256)),
        ];
        v.extend(sort_rows(cx, total, self.n, KeyKind::U32, false, 32, keys, 1, sorted)?);
        let count = if has_count { Slot::In(0) } else { keys };
        v.push(
            Dispatch::new("points", "random_finish")
                .uniforms(p)
                .read(count)
                .read(sorted)
                .write(Slot::Out(0))
                .groups(cx.grid(b * self.m, 256)),
        );
        Ok(v)
    }
}

/// (B, C, N) of features [B, C, N] f32.
fn feature_dims(op: &str, t: &TensorInfo) -> Result<(usize, usize, usize)> {
    let d = t.shape.dims();
    if t.dtype != DType::F32 || d.len() != 3 {
        return Err(shape_err!("{op}: features are {t}, expected f32 [B, C, N]"));
    }
    Ok((d[0], d[1], d[2]))
}

/// (M, K) of indices u32 [b, M, K] (K = `k` when given).
fn index_dims(op: &str, t: &TensorInfo, b: usize, k: Option<usize>) -> Result<(usize, usize)> {
    let d = t.shape.dims();
    let ok = t.dtype == DType::U32 && d.len() == 3 && d[0] == b && k.is_none_or(|k| d[2] == k);
    if !ok {
        let kk = k.map_or("K".to_string(), |k| k.to_string());
        return Err(shape_err!("{op}: indices are {t}, expected u32 [{b}, M, {kk}]"));
    }
    Ok((d[1], d[2]))
}

/// features [b, c, i] or 0 when the index is out of range.
fn feature_at(f: &[f32], bc: usize, n: usize, i: u32) -> f32 {
    if (i as usize) < n { f[bc * n + i as usize] } else { 0.0 }
}

/// grouped [B, C, M, K] = features [B, C, N] at indices [B, M, K].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GroupPoints;

impl Op for GroupPoints {
    fn name(&self) -> &'static str {
        "group_points"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("group_points", inputs, 2, 2)?;
        let (b, c, n) = feature_dims("group_points", &inputs[0])?;
        let (m, k) = index_dims("group_points", &inputs[1], b, None)?;
        u32_of(b * c * n.max(m * k), "elements")?;
        Ok(vec![TensorInfo::new(DType::F32, [b, c, m, k])])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (f, idx) = (inputs[0].as_f32()?, inputs[1].as_u32()?);
        let [b, c, n] = [inputs[0].dims()[0], inputs[0].dims()[1], inputs[0].dims()[2]];
        let (m, k) = (inputs[1].dims()[1], inputs[1].dims()[2]);
        let mut out = Vec::with_capacity(b * c * m * k);
        for bi in 0..b {
            for ci in 0..c {
                out.extend(idx[bi * m * k..][..m * k].iter().map(|&i| feature_at(f, bi * c + ci, n, i)));
            }
        }
        Ok(vec![Tensor::from_f32([b, c, m, k], out)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let (b, c, n) = feature_dims("group_points", &cx.inputs[0])?;
        let (m, k) = index_dims("group_points", &cx.inputs[1], b, None)?;
        let p = PointParams { b, n, m, k, c, ..Default::default() }.build()?;
        Ok(vec![
            Dispatch::new("points", "group_points")
                .uniforms(p)
                .read(Slot::In(0))
                .read(Slot::In(1))
                .write(Slot::Out(0))
                .groups(cx.grid(b * c * m * k, 256)),
        ])
    }
    fn backward(
        &self,
        g: &mut Graph,
        inputs: &[ValueId],
        _outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        let Some(dy) = d[0] else { return Ok(vec![None, None]) };
        let n = g.shape(inputs[0]).dims()[2];
        Ok(vec![Some(g.apply1(Arc::new(GatherBackward { n, weighted: false }), &[dy, inputs[1]])?), None])
    }
}

/// out [B, C, M] = sum_j weights [B, M, j] features [B, C, indices [B, M, j]], j < 3.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ThreeInterpolate;

impl Op for ThreeInterpolate {
    fn name(&self) -> &'static str {
        "three_interpolate"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("three_interpolate", inputs, 3, 3)?;
        let (b, c, n) = feature_dims("three_interpolate", &inputs[0])?;
        let (m, _) = index_dims("three_interpolate", &inputs[1], b, Some(3))?;
        let w = &inputs[2];
        if w.dtype != DType::F32 || w.shape != inputs[1].shape {
            return Err(shape_err!("three_interpolate: weights are {w}, expected f32 {}", inputs[1].shape));
        }
        u32_of(b * c * n.max(m), "elements")?;
        Ok(vec![TensorInfo::new(DType::F32, [b, c, m])])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (f, idx, w) = (inputs[0].as_f32()?, inputs[1].as_u32()?, inputs[2].as_f32()?);
        let [b, c, n] = [inputs[0].dims()[0], inputs[0].dims()[1], inputs[0].dims()[2]];
        let m = inputs[1].dims()[1];
        let mut out = Vec::with_capacity(b * c * m);
        for bi in 0..b {
            for ci in 0..c {
                for mi in 0..m {
                    let mut acc = 0.0f32;
                    for j in 0..3 {
                        let s = (bi * m + mi) * 3 + j;
                        acc += w[s] * feature_at(f, bi * c + ci, n, idx[s]);
                    }
                    out.push(acc);
                }
            }
        }
        Ok(vec![Tensor::from_f32([b, c, m], out)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let (b, c, n) = feature_dims("three_interpolate", &cx.inputs[0])?;
        let m = cx.inputs[1].shape.dims()[1];
        let p = PointParams { b, n, m, k: 3, c, ..Default::default() }.build()?;
        Ok(vec![
            Dispatch::new("points", "three_interpolate")
                .uniforms(p)
                .read(Slot::In(0))
                .read(Slot::In(1))
                .read(Slot::In(2))
                .write(Slot::Out(0))
                .groups(cx.grid(b * c * m, 256)),
        ])
    }
    /// Differentiable in the features and the weights; indices get none.
    fn backward(
        &self,
        g: &mut Graph,
        inputs: &[ValueId],
        _outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        let Some(dy) = d[0] else { return Ok(vec![None, None, None]) };
        let n = g.shape(inputs[0]).dims()[2];
        let df = g.apply1(Arc::new(GatherBackward { n, weighted: true }), &[dy, inputs[1], inputs[2]])?;
        let dw = g.apply1(Arc::new(ThreeInterpolateWeightGrad), &[dy, inputs[0], inputs[1]])?;
        Ok(vec![Some(df), None, Some(dw)])
    }
}

/// d weights [B, M, 3] of three_interpolate from (dy [B, C, M], features, indices):
/// sum over channels (in order) of dy times the neighbour's feature.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ThreeInterpolateWeightGrad;

impl Op for ThreeInterpolateWeightGrad {
    fn name(&self) -> &'static str {
        "three_interpolate_weight_grad"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        let op = "three_interpolate_weight_grad";
        expect_inputs(op, inputs, 3, 3)?;
        let (b, c, n) = feature_dims(op, &inputs[1])?;
        let (m, _) = index_dims(op, &inputs[2], b, Some(3))?;
        if inputs[0].dtype != DType::F32 || inputs[0].shape.dims() != [b, c, m] {
            return Err(shape_err!("{op}: dy is {}, expected f32 [{b}, {c}, {m}]", inputs[0]));
        }
        if c > LOOP_BUDGET {
            return Err(shape_err!("{op}: {c} channels exceed the loop budget {LOOP_BUDGET}"));
        }
        u32_of(b * c * n.max(m), "elements")?;
        Ok(vec![TensorInfo::new(DType::F32, [b, m, 3])])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (dy, f, idx) = (inputs[0].as_f32()?, inputs[1].as_f32()?, inputs[2].as_u32()?);
        let [b, c, n] = [inputs[1].dims()[0], inputs[1].dims()[1], inputs[1].dims()[2]];
        let m = inputs[2].dims()[1];
        let mut out = Vec::with_capacity(b * m * 3);
        for s in 0..b * m * 3 {
            let (bi, mi) = (s / (m * 3), (s / 3) % m);
            let mut acc = 0.0f32;
            if (idx[s] as usize) < n {
                for ci in 0..c {
                    acc += dy[(bi * c + ci) * m + mi] * f[(bi * c + ci) * n + idx[s] as usize];
                }
            }
            out.push(acc);
        }
        Ok(vec![Tensor::from_f32([b, m, 3], out)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let (b, c, n) = feature_dims("three_interpolate_weight_grad", &cx.inputs[1])?;
        let m = cx.inputs[2].shape.dims()[1];
        let p = PointParams { b, n, m, k: 3, c, ..Default::default() }.build()?;
        Ok(vec![
            Dispatch::new("points", "three_interpolate_weight_grad")
                .uniforms(p)
                .read(Slot::In(0))
                .read(Slot::In(1))
                .read(Slot::In(2))
                .write(Slot::Out(0))
                .groups(cx.grid(b * m * 3, 256)),
        ])
    }
}

/// The backward of group_points (inputs dy [B, C, M, K], indices) and of
/// three_interpolate (`weighted`: dy [B, C, M], indices [B, M, 3], weights):
/// d features [B, C, n], each point's contributions summed in slot order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GatherBackward {
    pub n: usize,
    pub weighted: bool,
}

impl GatherBackward {
    fn op_name(&self) -> &'static str {
        if self.weighted { "three_interpolate_backward" } else { "group_points_backward" }
    }
    /// (B, C, M, K).
    fn dims(&self, inputs: &[TensorInfo]) -> Result<[usize; 4]> {
        let op = self.op_name();
        expect_inputs(op, inputs, 2 + self.weighted as usize, 2 + self.weighted as usize)?;
        let (dy, idx) = (&inputs[0], &inputs[1]);
        let d = dy.shape.dims();
        let rank = if self.weighted { 3 } else { 4 };
        if dy.dtype != DType::F32 || d.len() != rank {
            return Err(shape_err!("{op}: dy is {dy}, expected f32 of rank {rank}"));
        }
        let (m, k) = index_dims(op, idx, d[0], self.weighted.then_some(3))?;
        let want_dy = if self.weighted { vec![d[0], d[1], m] } else { vec![d[0], d[1], m, k] };
        if d != want_dy.as_slice() {
            return Err(shape_err!("{op}: dy is {dy}, expected {want_dy:?} for indices {}", idx.shape));
        }
        if self.weighted && (inputs[2].dtype != DType::F32 || inputs[2].shape != idx.shape) {
            return Err(shape_err!("{op}: weights are {}, expected f32 {}", inputs[2], idx.shape));
        }
        u32_of(d[0] * d[1] * self.n.max(m * k), "elements")?;
        u32_of(d[0] * self.n + 1, "keys")?;
        Ok([d[0], d[1], m, k])
    }
}

impl Op for GatherBackward {
    fn name(&self) -> &'static str {
        self.op_name()
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        let [b, c, _, _] = self.dims(inputs)?;
        Ok(vec![TensorInfo::new(DType::F32, [b, c, self.n])])
    }
    fn scratch(&self, inputs: &[TensorInfo], _outputs: &[TensorInfo]) -> Vec<TensorInfo> {
        let d = inputs[1].shape.dims();
        let slots = d[0] * d[1] * d[2];
        let mut v = vec![TensorInfo::new(DType::U32, [slots.max(1)])];
        v.extend(segments_scratch(slots, d[0] * self.n));
        v
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (dy, idx) = (inputs[0].as_f32()?, inputs[1].as_u32()?);
        let (b, c, m, k) = (inputs[0].dims()[0], inputs[0].dims()[1], inputs[1].dims()[1], inputs[1].dims()[2]);
        let n = self.n;
        let mut out = vec![0.0f32; b * c * n];
        for bi in 0..b {
            for ci in 0..c {
                for s in 0..m * k {
                    let flat = bi * m * k + s;
                    let i = idx[flat] as usize;
                    if i >= n {
                        continue;
                    }
                    let at = (bi * c + ci) * n + i;
                    out[at] += if self.weighted {
                        inputs[2].as_f32()?[flat] * dy[(bi * c + ci) * m + s / 3]
                    } else {
                        dy[(bi * c + ci) * m * k + s]
                    };
                }
            }
        }
        Ok(vec![Tensor::from_f32([b, c, n], out)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let [b, c, m, k] = self.dims(cx.inputs)?;
        let slots = b * m * k;
        let p = PointParams { b, n: self.n, m, k, c, ..Default::default() }.build()?;
        let s = Slot::Scratch;
        let mut v = vec![
            Dispatch::new("points", "slot_keys").uniforms(p).read(Slot::In(1)).write(s(0)).groups(cx.grid(slots, 256)),
        ];
        let (sort, order) = sort_segments(cx, slots, b * self.n, s(0), 1)?;
        v.extend(sort);
        let (start, end) = (s(6), s(7));
        // A point may be read by every slot: chunks of segment positions bound the loop.
        let base = PointParams { b, n: self.n, m, k, c, ..Default::default() };
        for chunk in base.chunks(slots, LOOP_BUDGET) {
            let d = Dispatch::new("points", self.op_name())
                .uniforms(chunk.build()?)
                .read(Slot::In(0))
                .read(order)
                .read(start)
                .read(end);
            let d = if self.weighted { d.read(Slot::In(2)) } else { d };
            v.push(d.write(Slot::Out(0)).groups(cx.grid(b * c * self.n, 256)));
        }
        Ok(v)
    }
}

impl Graph {
    /// Farthest point sampling: m indices per cloud.
    pub fn fps(&mut self, points: ValueId, count: Option<ValueId>, m: usize) -> Result<ValueId> {
        let inputs: Vec<ValueId> = [points].into_iter().chain(count).collect();
        self.apply1(Arc::new(Fps { m }), &inputs)
    }
    /// features [B, C, N] gathered at indices [B, M, K] -> [B, C, M, K].
    pub fn group_points(&mut self, features: ValueId, indices: ValueId) -> Result<ValueId> {
        self.apply1(Arc::new(GroupPoints), &[features, indices])
    }
    /// Inverse-distance interpolation from three neighbours -> [B, C, M].
    pub fn three_interpolate(&mut self, features: ValueId, indices: ValueId, weights: ValueId) -> Result<ValueId> {
        self.apply1(Arc::new(ThreeInterpolate), &[features, indices, weights])
    }
    /// PointNet++'s interpolation weights from three_nn's d2 [B, M, 3]:
    /// 1 / (sqrt(d2) + 1e-8), normalised over the three.
    pub fn three_interpolate_weights(&mut self, dist2: ValueId) -> Result<ValueId> {
        let d = self.sqrt(dist2)?;
        let eps = self.scalar(1e-8)?;
        let d = self.add(d, eps)?;
        let one = self.scalar(1.0)?;
        let r = self.div(one, d)?;
        let norm = self.sum(r, -1, true)?;
        self.div(r, norm)
    }
}

pub fn specs() -> Vec<OpSpec> {
    vec![
        OpSpec {
            name: "fps",
            summary: "farthest point sampling from index 0, ties to the lowest index",
            inputs: &["points", "count?"],
            outputs: &["indices"],
            attrs: &[AttrSpec { name: "m", doc: "integer 1..1048576 (samples per cloud)" }],
            build: |a: &Attrs| -> Result<OpRef> { Ok(Arc::new(Fps { m: a.usize("m", 0)? })) },
        },
        OpSpec {
            name: "random_sample",
            summary: "m distinct random indices below n (or count[b]) per cloud, Philox-seeded",
            inputs: &["count?"],
            outputs: &["indices"],
            attrs: &[
                AttrSpec { name: "n", doc: "integer 1..67108864 (points per cloud)" },
                AttrSpec { name: "m", doc: "integer 1..67108864 (samples)" },
                AttrSpec { name: "seed", doc: "integer = 0" },
            ],
            build: |a: &Attrs| -> Result<OpRef> {
                Ok(Arc::new(RandomSample { n: a.usize("n", 0)?, m: a.usize("m", 0)?, seed: a.u64("seed", 0)? }))
            },
        },
        OpSpec {
            name: "group_points",
            summary: "features [B,C,N] at indices [B,M,K] -> [B,C,M,K]",
            inputs: &["features", "indices"],
            outputs: &["grouped"],
            attrs: &[],
            build: |_: &Attrs| -> Result<OpRef> { Ok(Arc::new(GroupPoints)) },
        },
        OpSpec {
            name: "three_interpolate",
            summary: "weighted sum of the features of three neighbours -> [B,C,M]",
            inputs: &["features", "indices", "weights"],
            outputs: &["out"],
            attrs: &[],
            build: |_: &Attrs| -> Result<OpRef> { Ok(Arc::new(ThreeInterpolate)) },
        },
    ]
}

pub fn samples() -> Vec<Sample> {
    let mut v = Vec::new();
    let counts = Tensor::from_u32([3], vec![50, 0, 3]).expect("3");
    let fps_cases: Vec<(&str, Tensor, Option<Tensor>, usize)> = vec![
        ("normal", normal([2, 100, 3], 1600), None, 20),
        ("lattice ties", lattice([1, 300, 3], 1601), None, 60),
        ("padded, empty and m > count", normal([3, 64, 3], 1602), Some(counts.clone()), 10),
        ("one point", normal([1, 1, 3], 1603), None, 4),
        ("identical points", Tensor::from_f32([1, 20, 3], vec![1.0; 60]).expect("20"), None, 5),
        ("large", uniform([1, 3000, 3], -5.0, 5.0, 1604), None, 700),
        // Steps over several dispatches (the loop budget).
        ("chunked steps", uniform([1, 20_000, 3], -5.0, 5.0, 1605), None, 2500),
        ("m > n, two dispatches", normal([1, 1500, 3], 1606), None, 4000),
        // Clouds of 2048 points and more take the bucketed kernels.
        ("buckets: lattice ties, batch 2", lattice([2, 2500, 3], 1607), None, 300),
        (
            "buckets: padded, empty-ish and m > count",
            normal([3, 2100, 3], 1608),
            Some(Tensor::from_u32([3], vec![2100, 1, 2047]).expect("3")),
            2090,
        ),
        ("buckets: identical points", Tensor::from_f32([1, 2048, 3], vec![0.5; 2048 * 3]).expect("2048"), None, 10),
    ];
    for (name, pts, count, m) in fps_cases {
        v.push(Sample {
            name: format!("fps m={m} {name}"),
            op: Arc::new(Fps { m }),
            inputs: [pts].into_iter().chain(count).collect(),
            tol: Tol::EXACT,
            edge_case: false,
        });
    }
    for (n, m, count) in [
        (10, 10, None),
        (1000, 37, None),
        (64, 20, Some(counts.clone())),
        (1, 3, None),
        (300, 300, Some(Tensor::from_u32([2], vec![300, 299]).expect("2"))),
    ] {
        v.push(Sample {
            name: format!("random_sample n={n} m={m} count={}", count.is_some()),
            op: Arc::new(RandomSample { n, m, seed: 7 }),
            inputs: count.into_iter().collect(),
            tol: Tol::EXACT,
            edge_case: false,
        });
    }
    // Indices with repeats and out-of-range entries (n + 5); the last case
    // reads 3 points from 65536 slots, so its segments span several chunks.
    for (b, c, n, m, k, hi) in
        [(2, 3, 40, 16, 8, 45), (1, 1, 5, 3, 1, 10), (1, 70, 1000, 128, 32, 1005), (1, 2, 3, 2048, 32, 3)]
    {
        let f = normal([b, c, n], 1610 + n as u64);
        let idx = uints([b, m, k], hi, 1611 + n as u64);
        v.push(Sample {
            name: format!("group_points [{b},{c},{n}] [{b},{m},{k}]"),
            op: Arc::new(GroupPoints),
            inputs: vec![f, idx.clone()],
            tol: Tol::EXACT,
            edge_case: false,
        });
        let dy = normal([b, c, m, k], 1612 + n as u64);
        v.push(Sample {
            name: format!("group_points_backward [{b},{c},{n}] [{b},{m},{k}]"),
            op: Arc::new(GatherBackward { n, weighted: false }),
            inputs: vec![dy, idx],
            tol: Tol::EXACT,
            edge_case: false,
        });
    }
    for (b, c, n, m) in [(2, 3, 40, 16), (1, 1, 3, 10), (1, 64, 512, 2048)] {
        let f = normal([b, c, n], 1620 + n as u64);
        let idx = uints([b, m, 3], n as u32 + 2, 1621 + n as u64);
        let w = uniform([b, m, 3], 0.0, 1.0, 1622 + n as u64);
        v.push(Sample {
            name: format!("three_interpolate [{b},{c},{n}] m={m}"),
            op: Arc::new(ThreeInterpolate),
            inputs: vec![f.clone(), idx.clone(), w.clone()],
            tol: Tol::EXACT,
            edge_case: false,
        });
        let dy = normal([b, c, m], 1623 + n as u64);
        v.push(Sample {
            name: format!("three_interpolate_weight_grad [{b},{c},{n}] m={m}"),
            op: Arc::new(ThreeInterpolateWeightGrad),
            inputs: vec![dy.clone(), f, idx.clone()],
            tol: Tol::new(1e-6, 1e-6),
            edge_case: false,
        });
        v.push(Sample {
            name: format!("three_interpolate_backward [{b},{c},{n}] m={m}"),
            op: Arc::new(GatherBackward { n, weighted: true }),
            inputs: vec![dy, idx, w],
            tol: Tol::EXACT,
            edge_case: false,
        });
    }
    v
}
