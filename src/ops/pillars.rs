//! Pillars (PointPillars; dissertation ch. 3.3.1): `pillarize` bins a LiDAR
//! sweep into BEV columns and computes each point's 9 features;
//! `pillar_scatter_max` writes per-point features into the BEV pseudo-image
//! as a per-cell maximum. Kernels: shaders/pillars.wgsl.
//!
//! Pinned:
//! - range is half-open [min, max) on x, y and z (NaN is out of range); the
//!   grid is nx = round((xmax - xmin) / dx) by ny; cell = iy * nx + ix with
//!   ix = floor((x - xmin) * (1 / dx)) (the reciprocal rounded to f32 once,
//!   the same on CPU and GPU), clamped to nx - 1.
//! - at most T points per pillar: the T with the smallest Philox keys (key of
//!   point e = word e of stream PILLAR_STREAM under `seed`; ties by index).
//! - features: x, y, z, r, offsets to the mean of the pillar's kept points,
//!   x/y offsets to the pillar centre; out-of-range and dropped points get
//!   pillar 0xFFFFFFFF and all-zero features.
//! - scatter max: points without a pillar are masked out of the max; empty
//!   cells are exactly 0; NaN propagates; the gradient of a cell goes to the
//!   lowest-index point holding its maximum (deterministic).
//! - no limit on the number of pillars: the work grows with the points.

use super::kernel::u32_of;
use super::sort::{radix_passes, radix_scratch};
use super::testdata::{normal, uniform};
use super::uniforms::{PillarParams, PillarScatterParams, SegmentParams};
use super::{AttrSpec, Attrs, Dispatch, EncodeCtx, Op, OpRef, OpSpec, Sample, Slot, Tol, expect_inputs};
use crate::graph::{Graph, ValueId};
use crate::rng::RngStream;
use crate::tensor::{DType, Tensor, TensorInfo};
use crate::{Error, Result, shape_err};
use std::sync::Arc;

/// The Philox stream of the pillar subsets' keys.
pub const PILLAR_STREAM: u32 = 0x9111;
/// A point without a pillar.
pub const NO_PILLAR: u32 = u32::MAX;
/// Points per pillar at most (each point's feature kernel loops over its pillar).
pub const MAX_POINTS_PER_PILLAR: usize = 10_000;

/// The BEV grid of a point-cloud range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PillarGrid {
    /// xmin, ymin, zmin, xmax, ymax, zmax.
    pub range: [f32; 6],
    /// dx, dy.
    pub size: [f32; 2],
}

impl PillarGrid {
    /// (nx, ny), checked.
    pub fn dims(&self) -> Result<(usize, usize)> {
        let r = self.range;
        let ok = r.iter().chain(&self.size).all(|v| v.is_finite())
            && self.size[0] > 0.0
            && self.size[1] > 0.0
            && r[0] < r[3]
            && r[1] < r[4]
            && r[2] < r[5];
        if !ok {
            return Err(Error::Attr(format!(
                "pillarize: range {r:?} must have min < max and pillar_size {:?} must be positive",
                self.size
            )));
        }
        let nx = ((r[3] - r[0]) as f64 / self.size[0] as f64).round().max(1.0) as usize;
        let ny = ((r[4] - r[1]) as f64 / self.size[1] as f64).round().max(1.0) as usize;
        u32_of(nx * ny + 1, "pillar grid cells")?;
        Ok((nx, ny))
    }
    fn inv(&self) -> [f32; 2] {
        [1.0 / self.size[0], 1.0 / self.size[1]]
    }
    /// The cell of a point, or None when out of range.
    pub fn cell(&self, q: &[f32]) -> Option<u32> {
        let (nx, ny) = self.dims().ok()?;
        let r = self.range;
        let inside = (0..3).all(|a| q[a] >= r[a] && q[a] < r[a + 3]);
        if !inside {
            return None;
        }
        let inv = self.inv();
        let ix = (((q[0] - r[0]) * inv[0]).floor().max(0.0) as usize).min(nx - 1);
        let iy = (((q[1] - r[1]) * inv[1]).floor().max(0.0) as usize).min(ny - 1);
        Some((iy * nx + ix) as u32)
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pillarize {
    pub grid: PillarGrid,
    pub max_points: usize,
    pub seed: u64,
}

impl Pillarize {
    fn params(&self, n: usize) -> Result<PillarParams> {
        let (nx, ny) = self.grid.dims()?;
        let [a, b, c, d, e, f] = self.grid.range;
        let inv = self.grid.inv();
        Ok(PillarParams {
            n: u32_of(n, "points")?,
            nx: nx as u32,
            ny: ny as u32,
            t_max: self.max_points as u32,
            lo: [a, b, c, 0.0],
            hi: [d, e, f, 0.0],
            size: [self.grid.size[0], self.grid.size[1], inv[0], inv[1]],
            seed_lo: self.seed as u32,
            seed_hi: (self.seed >> 32) as u32,
            stream: PILLAR_STREAM,
            one: 1.0,
        })
    }
}

impl Op for Pillarize {
    fn name(&self) -> &'static str {
        "pillarize"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("pillarize", inputs, 1, 1)?;
        let x = &inputs[0];
        if x.dtype != DType::F32 || x.shape.rank() != 2 || x.shape.dims()[1] != 4 {
            return Err(shape_err!("pillarize: points are {x}, expected f32 [N, 4] (x, y, z, reflectance)"));
        }
        self.grid.dims()?;
        if self.max_points == 0 || self.max_points > MAX_POINTS_PER_PILLAR {
            return Err(Error::Attr(format!(
                "pillarize: max_points must be 1..{MAX_POINTS_PER_PILLAR}, got {}",
                self.max_points
            )));
        }
        let n = x.shape.dims()[0];
        u32_of(n * 9, "feature elements")?;
        Ok(vec![TensorInfo::new(DType::F32, [n, 9]), TensorInfo::new(DType::U32, [n])])
    }
    fn scratch(&self, inputs: &[TensorInfo], _outputs: &[TensorInfo]) -> Vec<TensorInfo> {
        let n = inputs[0].shape.dims()[0];
        let cells = self.grid.dims().map_or(1, |(nx, ny)| nx * ny);
        let mut v = vec![TensorInfo::new(DType::U32, [n.max(1)])];
        v.extend(radix_scratch(n));
        v.push(TensorInfo::new(DType::U32, [cells]));
        v.push(TensorInfo::new(DType::U32, [cells]));
        // Each pillar's mean, at its first sorted position.
        v.push(TensorInfo::new(DType::F32, [n.max(1), 3]));
        v
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let x = inputs[0].as_f32()?;
        let n = inputs[0].dims()[0];
        let (nx, _) = self.grid.dims()?;
        let rng = RngStream::new(self.seed, PILLAR_STREAM);
        let cells: Vec<Option<u32>> = (0..n).map(|e| self.grid.cell(&x[e * 4..][..4])).collect();
        // Points in (cell, key, index) order: each pillar's first T are kept.
        let mut order: Vec<usize> = (0..n).filter(|&e| cells[e].is_some()).collect();
        order.sort_by_key(|&e| (cells[e], rng.word(e as u64), e));
        let mut pillar = vec![NO_PILLAR; n];
        let mut kept: std::collections::HashMap<u32, Vec<usize>> = Default::default();
        for &e in &order {
            let c = cells[e].expect("in range");
            let list = kept.entry(c).or_default();
            if list.len() < self.max_points {
                list.push(e);
                pillar[e] = c;
            }
        }
        let mut feat = vec![0.0f32; n * 9];
        for e in 0..n {
            if pillar[e] == NO_PILLAR {
                continue;
            }
            let list = &kept[&pillar[e]];
            let mut sum = [0.0f32; 3];
            for &i in list {
                for a in 0..3 {
                    sum[a] += x[i * 4 + a];
                }
            }
            let cnt = list.len() as f32;
            let q = &x[e * 4..][..4];
            let cell = pillar[e] as usize;
            let cx = self.grid.range[0] + ((cell % nx) as f32 + 0.5) * self.grid.size[0];
            let cy = self.grid.range[1] + ((cell / nx) as f32 + 0.5) * self.grid.size[1];
            let f = &mut feat[e * 9..][..9];
            f[..4].copy_from_slice(q);
            for a in 0..3 {
                f[4 + a] = q[a] - sum[a] / cnt;
            }
            f[7] = q[0] - cx;
            f[8] = q[1] - cy;
        }
        Ok(vec![Tensor::from_f32([n, 9], feat)?, Tensor::from_u32([n], pillar)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let n = cx.inputs[0].shape.dims()[0];
        if n == 0 {
            return Ok(Vec::new());
        }
        let (nx, ny) = self.grid.dims()?;
        let cells = nx * ny;
        let p = self.params(n)?;
        let s = Slot::Scratch;
        let g = cx.grid(n, 256);
        let mut v = vec![
            Dispatch::new("pillars", "pillar_cells").uniforms(p).read(Slot::In(0)).write(s(0)).write(s(1)).groups(g),
        ];
        // Sort by random key, then stably by cell: (cell, key, index) order.
        let (passes, in_b) = radix_passes(cx, n, 32, [s(1), s(2), s(3), s(4), s(5)], true)?;
        v.extend(passes);
        let (keys, vals, free_keys, free_vals) = if in_b { (s(3), s(4), s(1), s(2)) } else { (s(1), s(2), s(3), s(4)) };
        v.push(Dispatch::new("pillars", "pillar_rekey").uniforms(p).read(s(0)).read(vals).write(free_keys).groups(g));
        let cell_bits = 32 - (cells as u32).leading_zeros();
        let slots = [free_keys, vals, keys, free_vals, s(5)];
        let (passes, in_b) = radix_passes(cx, n, cell_bits, slots, false)?;
        v.extend(passes);
        let (keys, vals) = if in_b { (slots[2], slots[3]) } else { (slots[0], slots[1]) };
        let (start, end) = (s(6), s(7));
        // segments_clear reads no uniforms.
        v.push(Dispatch::new("sort", "segments_clear").write(start).groups(cx.grid(cells, 256)));
        v.push(Dispatch::new("sort", "segments_clear").write(end).groups(cx.grid(cells, 256)));
        let sp = SegmentParams { n: n as u32, n_keys: cells as u32, _p0: 0, _p1: 0 };
        v.push(Dispatch::new("sort", "segments_mark").uniforms(sp).read(keys).write(start).write(end).groups(g));
        v.push(
            Dispatch::new("pillars", "pillar_assign")
                .uniforms(p)
                .read(keys)
                .read(vals)
                .read(start)
                .write(Slot::Out(1))
                .groups(g),
        );
        let mean = s(8);
        v.push(
            Dispatch::new("pillars", "pillar_means")
                .uniforms(p)
                .read(Slot::In(0))
                .read(keys)
                .read(vals)
                .read(end)
                .write(mean)
                .groups(g),
        );
        v.push(
            Dispatch::new("pillars", "pillar_features")
                .uniforms(p)
                .read(Slot::In(0))
                .read(Slot::Out(1))
                .read(mean)
                .read(start)
                .write(Slot::Out(0))
                .groups(g),
        );
        Ok(v)
    }
}

fn scatter_params(n: usize, c: usize, cells: usize, channels_first: bool) -> Result<PillarScatterParams> {
    u32_of(c * cells, "BEV elements")?;
    u32_of(n * c, "feature elements")?;
    Ok(PillarScatterParams { n: n as u32, c: c as u32, cells: cells as u32, cf: channels_first as u32 })
}

/// The 2-D grid of the per-(point, channel) kernels: points along x, channels along y.
fn point_grid(cx: &EncodeCtx, n: usize, c: usize) -> Result<[u32; 3]> {
    let max = cx.caps.max_workgroups_per_dim as usize;
    if n.div_ceil(256) > max || c > max {
        return Err(shape_err!("pillar_scatter_max: {n} points x {c} channels exceed the dispatch grid"));
    }
    Ok(if n * c == 0 { [0, 1, 1] } else { [n.div_ceil(256) as u32, c as u32, 1] })
}

/// (N, C) after checking features [N, C] (or [C, N] channels first) f32 and pillar u32 [N].
fn scatter_dims(op: &str, f: &TensorInfo, pillar: &TensorInfo, channels_first: bool) -> Result<(usize, usize)> {
    let d = f.shape.dims();
    if f.dtype != DType::F32 || d.len() != 2 {
        return Err(shape_err!(
            "{op}: features are {f}, expected f32 {}",
            if channels_first { "[C, N]" } else { "[N, C]" }
        ));
    }
    let (n, c) = if channels_first { (d[1], d[0]) } else { (d[0], d[1]) };
    if pillar.dtype != DType::U32 || pillar.shape.dims() != [n] {
        return Err(shape_err!("{op}: pillar is {pillar}, expected u32 [{n}]"));
    }
    Ok((n, c))
}

/// Same value for the max's gradient: equal, or both NaN.
fn same_value(a: f32, b: f32) -> bool {
    a.to_bits() == b.to_bits() || a == b || (a.is_nan() && b.is_nan())
}

/// bev [C, ny, nx] = per-cell maximum of features [N, C] over the points of each pillar.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PillarScatterMax {
    pub nx: usize,
    pub ny: usize,
    /// Features are [C, N] (as a batch norm over points leaves them), not [N, C].
    pub channels_first: bool,
}

impl PillarScatterMax {
    fn cells(&self) -> Result<usize> {
        if self.nx == 0 || self.ny == 0 {
            return Err(Error::Attr(format!(
                "pillar_scatter_max: grid must be positive, got ({}, {})",
                self.nx, self.ny
            )));
        }
        u32_of(self.nx * self.ny, "cells").map(|c| c as usize)
    }
    /// The CPU maximum (None for empty cells), [C * cells].
    fn max_ref(&self, f: &[f32], pillar: &[u32], n: usize, c: usize) -> Vec<Option<f32>> {
        let at = |e: usize, ch: usize| if self.channels_first { ch * n + e } else { e * c + ch };
        let cells = self.nx * self.ny;
        let mut best: Vec<Option<f32>> = vec![None; c * cells];
        for e in 0..n {
            let cell = pillar[e] as usize;
            if cell >= cells {
                continue;
            }
            for ch in 0..c {
                let v = f[at(e, ch)];
                let b = &mut best[ch * cells + cell];
                *b = Some(match *b {
                    None => v,
                    Some(o) if o.is_nan() || v.is_nan() => f32::NAN,
                    // +0 beats -0, as the order keys of the kernel.
                    Some(o) => {
                        if v > o || (v == o && v.is_sign_positive()) {
                            v
                        } else {
                            o
                        }
                    }
                });
            }
        }
        best
    }
}

impl Op for PillarScatterMax {
    fn name(&self) -> &'static str {
        "pillar_scatter_max"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("pillar_scatter_max", inputs, 2, 2)?;
        let (n, c) = scatter_dims("pillar_scatter_max", &inputs[0], &inputs[1], self.channels_first)?;
        let cells = self.cells()?;
        scatter_params(n, c, cells, self.channels_first)?;
        Ok(vec![TensorInfo::new(DType::F32, [c, self.ny, self.nx])])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (f, pillar) = (inputs[0].as_f32()?, inputs[1].as_u32()?);
        let (n, c) = scatter_dims("pillar_scatter_max", &inputs[0].info(), &inputs[1].info(), self.channels_first)?;
        let out = self
            .max_ref(f, pillar, n, c)
            .into_iter()
            .map(|v| v.map_or(0.0, |v| if v.is_nan() { f32::NAN } else { v }))
            .collect();
        Ok(vec![Tensor::from_f32([c, self.ny, self.nx], out)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let (n, c) = scatter_dims("pillar_scatter_max", &cx.inputs[0], &cx.inputs[1], self.channels_first)?;
        let cells = self.cells()?;
        let p = scatter_params(n, c, cells, self.channels_first)?;
        let out = Slot::Out(0);
        Ok(vec![
            Dispatch::new("pillars", "scatter_max_clear").uniforms(p).write(out).groups(cx.grid(c * cells, 256)),
            Dispatch::new("pillars", "scatter_max_points")
                .uniforms(p)
                .read(Slot::In(0))
                .read(Slot::In(1))
                .write(out)
                .groups(point_grid(cx, n, c)?),
            Dispatch::new("pillars", "scatter_max_finish").uniforms(p).write(out).groups(cx.grid(c * cells, 256)),
        ])
    }
    fn backward(
        &self,
        g: &mut Graph,
        inputs: &[ValueId],
        outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        let Some(dy) = d[0] else { return Ok(vec![None, None]) };
        let dx = g.apply1(
            Arc::new(PillarScatterMaxBackward { nx: self.nx, ny: self.ny, channels_first: self.channels_first }),
            &[inputs[0], inputs[1], outputs[0], dy],
        )?;
        Ok(vec![Some(dx), None])
    }
}

/// d features [N, C] from (features, pillar, bev, d bev): each cell's
/// gradient to the lowest-index point holding its maximum.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PillarScatterMaxBackward {
    pub nx: usize,
    pub ny: usize,
    /// The features' layout (see `PillarScatterMax`); d features has it too.
    pub channels_first: bool,
}

impl Op for PillarScatterMaxBackward {
    fn name(&self) -> &'static str {
        "pillar_scatter_max_backward"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("pillar_scatter_max_backward", inputs, 4, 4)?;
        let (_, c) = scatter_dims("pillar_scatter_max_backward", &inputs[0], &inputs[1], self.channels_first)?;
        let want = TensorInfo::new(DType::F32, [c, self.ny, self.nx]);
        for (what, t) in [("bev", &inputs[2]), ("dy", &inputs[3])] {
            if *t != want {
                return Err(shape_err!("pillar_scatter_max_backward: {what} is {t}, expected {want}"));
            }
        }
        Ok(vec![inputs[0].clone()])
    }
    fn scratch(&self, inputs: &[TensorInfo], _outputs: &[TensorInfo]) -> Vec<TensorInfo> {
        vec![TensorInfo::new(DType::U32, [inputs[2].numel()])]
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (f, pillar, bev, dy) = (inputs[0].as_f32()?, inputs[1].as_u32()?, inputs[2].as_f32()?, inputs[3].as_f32()?);
        let (n, c) =
            scatter_dims("pillar_scatter_max_backward", &inputs[0].info(), &inputs[1].info(), self.channels_first)?;
        let fi = |e: usize, ch: usize| if self.channels_first { ch * n + e } else { e * c + ch };
        let cells = self.nx * self.ny;
        let mut winner = vec![u32::MAX; c * cells];
        for e in 0..n {
            let cell = pillar[e] as usize;
            if cell >= cells {
                continue;
            }
            for ch in 0..c {
                let at = ch * cells + cell;
                if same_value(f[fi(e, ch)], bev[at]) && winner[at] == u32::MAX {
                    winner[at] = e as u32;
                }
            }
        }
        let mut dx = vec![0.0f32; n * c];
        for e in 0..n {
            let cell = pillar[e] as usize;
            if cell >= cells {
                continue;
            }
            for ch in 0..c {
                let at = ch * cells + cell;
                if winner[at] == e as u32 {
                    dx[fi(e, ch)] = dy[at];
                }
            }
        }
        Ok(vec![Tensor::from_f32(inputs[0].shape().clone(), dx)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let (n, c) = scatter_dims("pillar_scatter_max_backward", &cx.inputs[0], &cx.inputs[1], self.channels_first)?;
        let cells = self.nx * self.ny;
        let p = scatter_params(n, c, cells, self.channels_first)?;
        let arg = Slot::Scratch(0);
        Ok(vec![
            Dispatch::new("pillars", "scatter_max_arg_clear").uniforms(p).write(arg).groups(cx.grid(c * cells, 256)),
            Dispatch::new("pillars", "scatter_max_argmin")
                .uniforms(p)
                .read(Slot::In(0))
                .read(Slot::In(1))
                .read(Slot::In(2))
                .write(arg)
                .groups(point_grid(cx, n, c)?),
            Dispatch::new("pillars", "scatter_max_grad")
                .uniforms(p)
                .read(Slot::In(1))
                .read(arg)
                .read(Slot::In(3))
                .write(Slot::Out(0))
                .groups(point_grid(cx, n, c)?),
        ])
    }
}

impl Graph {
    /// (features [N, 9], pillar [N]) of a sweep [N, 4].
    pub fn pillarize(
        &mut self,
        points: ValueId,
        grid: PillarGrid,
        max_points: usize,
        seed: u64,
    ) -> Result<(ValueId, ValueId)> {
        let v = self.apply(Arc::new(Pillarize { grid, max_points, seed }), &[points])?;
        Ok((v[0], v[1]))
    }
    /// The BEV pseudo-image [C, ny, nx] of per-point features [N, C].
    pub fn pillar_scatter_max(&mut self, features: ValueId, pillar: ValueId, nx: usize, ny: usize) -> Result<ValueId> {
        self.apply1(Arc::new(PillarScatterMax { nx, ny, channels_first: false }), &[features, pillar])
    }
    /// The same from channels-first features [C, N].
    pub fn pillar_scatter_max_cf(
        &mut self,
        features: ValueId,
        pillar: ValueId,
        nx: usize,
        ny: usize,
    ) -> Result<ValueId> {
        self.apply1(Arc::new(PillarScatterMax { nx, ny, channels_first: true }), &[features, pillar])
    }
}

fn floats<const K: usize>(a: &Attrs, name: &str) -> Result<[f32; K]> {
    let v = a.floats(name, &[])?;
    if v.len() != K {
        return Err(Error::Attr(format!("{}: {name} needs {K} numbers, got {}", a.op(), v.len())));
    }
    Ok(std::array::from_fn(|i| v[i] as f32))
}

pub fn specs() -> Vec<OpSpec> {
    vec![
        OpSpec {
            name: "pillarize",
            summary: "bin a sweep [N,4] into BEV pillars: 9 features per point, pillar index (T cap, Philox subset)",
            inputs: &["points"],
            outputs: &["features", "pillar"],
            attrs: &[
                AttrSpec { name: "range", doc: "xmin,ymin,zmin,xmax,ymax,zmax (half-open)" },
                AttrSpec { name: "pillar_size", doc: "dx,dy" },
                AttrSpec { name: "max_points", doc: "integer T = 100 (points per pillar)" },
                AttrSpec { name: "seed", doc: "integer = 0 (the subset of crowded pillars)" },
            ],
            build: |a: &Attrs| -> Result<OpRef> {
                let grid = PillarGrid { range: floats::<6>(a, "range")?, size: floats::<2>(a, "pillar_size")? };
                Ok(Arc::new(Pillarize { grid, max_points: a.usize("max_points", 100)?, seed: a.u64("seed", 0)? }))
            },
        },
        OpSpec {
            name: "pillar_scatter_max",
            summary: "per-cell max of point features [N,C] into the BEV image [C,ny,nx]; empty cells 0",
            inputs: &["features", "pillar"],
            outputs: &["bev"],
            attrs: &[
                AttrSpec { name: "grid", doc: "nx,ny" },
                AttrSpec { name: "channels_first", doc: "bool = false (features [C,N])" },
            ],
            build: |a: &Attrs| -> Result<OpRef> {
                let g = a.ints("grid", &[])?;
                let channels_first = a.bool("channels_first", false)?;
                match g[..] {
                    [nx, ny] if nx > 0 && ny > 0 => {
                        Ok(Arc::new(PillarScatterMax { nx: nx as usize, ny: ny as usize, channels_first }))
                    }
                    _ => Err(Error::Attr(format!(
                        "pillar_scatter_max: grid needs two positive integers nx,ny, got {g:?}"
                    ))),
                }
            },
        },
    ]
}

/// A synthetic sweep [n, 4]: points over and around a range, some crowded
/// into a few pillars (to exercise the T cap), some out of range.
pub fn synthetic_sweep(n: usize, seed: u64) -> Tensor {
    let mut v = uniform([n, 4], 0.0, 1.0, seed).as_f32().expect("f32").to_vec();
    let jitter = normal([n, 3], seed + 1);
    let j = jitter.as_f32().expect("f32");
    for (e, p) in v.chunks_mut(4).enumerate() {
        if e % 5 == 0 {
            // Crowded: a few cells near (2, 1).
            p[0] = 2.0 + 0.05 * j[e * 3];
            p[1] = 1.0 + 0.05 * j[e * 3 + 1];
            p[2] = -1.0 + 0.3 * j[e * 3 + 2];
        } else {
            p[0] = -2.0 + 14.0 * p[0]; // some beyond [0, 10)
            p[1] = -5.0 + 10.0 * p[1];
            p[2] = -3.5 + 5.0 * p[2]; // some beyond [-3, 1)
        }
    }
    Tensor::from_f32([n, 4], v).expect("same shape")
}

pub fn samples() -> Vec<Sample> {
    let mut v = Vec::new();
    let grid = PillarGrid { range: [0.0, -4.0, -3.0, 10.0, 4.0, 1.0], size: [0.5, 0.5] };
    for (n, t, seed) in [(1, 4, 1), (300, 4, 2), (5000, 16, 3), (20_000, 100, 4), (5000, 1, 5)] {
        v.push(Sample {
            name: format!("pillarize N={n} T={t} seed={seed}"),
            op: Arc::new(Pillarize { grid, max_points: t, seed }),
            inputs: vec![synthetic_sweep(n, 1700 + n as u64)],
            tol: Tol::new(1e-6, 1e-6),
            edge_case: false,
        });
    }
    // Boundary values: exactly min (in) and exactly max (out).
    let edges = Tensor::from_f32(
        [4, 4],
        vec![0.0, -4.0, -3.0, 1.0, 10.0, 0.0, 0.0, 1.0, 9.999_999, 3.999_999, 0.999_999, 0.5, f32::NAN, 0.0, 0.0, 0.0],
    )
    .expect("4");
    v.push(Sample {
        name: "pillarize range edges and NaN".into(),
        op: Arc::new(Pillarize { grid, max_points: 4, seed: 0 }),
        inputs: vec![edges],
        tol: Tol::EXACT,
        edge_case: true,
    });
    for (n, c, nx, ny) in [(1, 1, 1, 1), (500, 8, 20, 16), (3000, 64, 40, 30)] {
        let cells = (nx * ny) as u32;
        // Some points share cells, some have none (NO_PILLAR and out-of-grid values).
        let pillar: Vec<u32> = super::testdata::uints([n], cells + 3, 1710 + n as u64)
            .as_u32()
            .expect("u32")
            .iter()
            .map(|&p| if p == cells + 2 { NO_PILLAR } else { p })
            .collect();
        let pillar = Tensor::from_u32([n], pillar).expect("n");
        // Quantised features: ties inside cells (the lowest index gets the gradient).
        let f = Tensor::from_f32(
            [n, c],
            uniform([n, c], -3.0, 3.0, 1711 + n as u64).as_f32().expect("f32").iter().map(|x| x.round()).collect(),
        )
        .expect("same");
        for channels_first in [false, true] {
            // The same values in the other layout: [C, N].
            let layout = |t: &Tensor| {
                if channels_first {
                    super::layout::Permute { perm: vec![1, 0] }.cpu(&[t]).expect("transpose").remove(0)
                } else {
                    t.clone()
                }
            };
            let tag = if channels_first { " channels first" } else { "" };
            let op = PillarScatterMax { nx, ny, channels_first };
            let fl = layout(&f);
            v.push(Sample {
                name: format!("pillar_scatter_max N={n} C={c} grid {nx}x{ny} ties{tag}"),
                op: Arc::new(op),
                inputs: vec![fl.clone(), pillar.clone()],
                tol: Tol::EXACT,
                edge_case: true,
            });
            v.push(Sample {
                name: format!("pillar_scatter_max N={n} C={c} grid {nx}x{ny}{tag}"),
                op: Arc::new(op),
                inputs: vec![layout(&normal([n, c], 1713 + n as u64)), pillar.clone()],
                tol: Tol::EXACT,
                edge_case: false,
            });
            let bev = op.cpu(&[&fl, &pillar]).expect("forward").remove(0);
            v.push(Sample {
                name: format!("pillar_scatter_max_backward N={n} C={c} grid {nx}x{ny} ties{tag}"),
                op: Arc::new(PillarScatterMaxBackward { nx, ny, channels_first }),
                inputs: vec![fl, pillar.clone(), bev.clone(), normal(bev.shape().clone(), 1712 + n as u64)],
                tol: Tol::EXACT,
                edge_case: true,
            });
        }
    }
    let special = Tensor::from_f32([4, 1], vec![-0.0, 0.0, f32::NAN, -5.0]).expect("4");
    let pil = Tensor::from_u32([4], vec![0, 0, 1, 1]).expect("4");
    v.push(Sample {
        name: "pillar_scatter_max signed zeros and NaN".into(),
        op: Arc::new(PillarScatterMax { nx: 3, ny: 1, channels_first: false }),
        inputs: vec![special, pil],
        tol: Tol::EXACT,
        edge_case: false,
    });
    v
}
