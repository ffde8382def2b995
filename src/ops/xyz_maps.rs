//! Ops on per-view XYZ maps, for SyMFM6D's multi-directional fusion
//! (dissertation sec. 4.5.3): each view's depth gives a map [3, H, W] of
//! every pixel's 3D point in the reference camera's frame (NaN where there
//! is no depth). Kernels: shaders/xyz_maps.wgsl; pixel_knn's search is the
//! kNN of neighbors.rs (spatial_grid.wgsl or points.wgsl).
//!
//! `xyz_resize` (FFB6D's `xyz[:, ::s, ::s]`): f32 [B, C, H, W] to
//! [B, C, ceil(H / s), ceil(W / s)], out[b, c, i, j] = x[b, c, s i, s j],
//! the map at each CNN level's size. Why pixel (s i, s j): a 3x3 convolution
//! with stride 2 and padding 1 computes output i from inputs 2i - 1 .. 2i + 1,
//! a window centred on 2i; a window symmetric about its centre keeps it, so
//! after k such layers output i is centred on input 2 (2 (... 2 i)) = 2^k i
//! = s i (padding included in the window; `centres_of_stacked_convs` below
//! checks it). Not differentiable: it resamples geometry given by the data.
//!
//! `pixel_knn` (pixel-to-point fusion): for each point of points f32
//! [B, N, 3], its k nearest pixels over all V views of its scene, maps f32
//! [B V, 3, h, w] (scene b's views in rows b V .. b V + V - 1). Outputs
//! indices u32 [B, N, k], GLOBAL pixel indices ((b V + v) h + y) w + x (a
//! feature map reshaped to [B V h w, C] gathers them directly; the view of a
//! neighbour is (index / (h w)) % V), and d2 f32 [B, N, k], computed as
//! `neighbors::dist2(pixel, point)` to the bit. The GPU plan: a stable sort
//! (radix, by (scene, invalid)) puts each scene's valid pixels first in index
//! order, one kernel copies them into a padded cloud with its count, the
//! existing kNN (grid or brute force) searches it, and a remap turns cloud
//! slots back into global indices; the order is kept, so ties stay by index.
//! The grid's cells are sized from the maps' pixel spacing (`pixel_spacing`,
//! `neighbors::GridCells`): depth maps are surfaces, and knn's volume rule
//! (about 8 points per cell of the box) put ~60 pixels in each cell a table
//! scene crosses, 1600 visits per query where these cells need ~200.
//! Not differentiable (indices; d2 has no backward either).
//!
//! Pinned (tests/golden.rs):
//! - xyz_resize copies bits: NaN (any payload), infinities and -0 as they are;
//!   stride 1 is the identity; a stride past H and W keeps pixel (0, 0).
//! - pixel_knn: neighbours ascending by (d2, global index); a pixel with any
//!   non-finite coordinate is never a neighbour; a point with a non-finite
//!   coordinate ranks every pixel at d2 = +inf (its distances are NaN or
//!   +inf), so it gets its scene's k lowest-index valid pixels with d2 = +inf
//!   (the rule above, not the empty-scene one: d2 = +inf tells the caller
//!   either way); with fewer than k valid pixels the slots repeat the last
//!   neighbour (as knn); a scene without valid pixels gives index b V h w
//!   (its first pixel) and d2 = +inf in every slot.
//! - Work is bounded as knn's: brute force (and the CPU reference) is refused
//!   when B N V h w exceeds `neighbors::MAX_SEARCH_VISITS`; the grid fails
//!   the run before any search when the queries' own cells hold more; the
//!   grid and brute force give the same bits (`algorithm=auto`: the grid
//!   from 512 pixels per scene, as knn).

use super::kernel::{LOOP_BUDGET, u32_of};
use super::neighbors::{
    GridCells, Search, SearchSlots, check_k, check_work, cloud_dims, dist2, grid_fault, grid_scratch, push_nearest,
    search_dispatches,
};
use super::sort::{radix_passes, radix_scratch};
use super::testdata::{uints, uniform};
use super::uniforms::XyzMapParams;
use super::{AttrSpec, Attrs, Dispatch, EncodeCtx, Op, OpRef, OpSpec, Sample, Slot, Tol, expect_inputs};
use crate::graph::{Graph, ValueId};
use crate::tensor::{DType, Tensor, TensorInfo};
use crate::{Error, Result, shape_err};
use std::sync::Arc;

/// Nearest resampling of XYZ maps by an integer stride (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct XyzResize {
    pub stride: usize,
}

impl XyzResize {
    /// (B, C, H, W, Ho, Wo).
    fn dims(&self, x: &TensorInfo) -> Result<[usize; 6]> {
        if self.stride == 0 {
            return Err(Error::Attr("xyz_resize: stride (required) must be at least 1, got 0".into()));
        }
        if x.dtype != DType::F32 || x.shape.rank() != 4 {
            return Err(shape_err!("xyz_resize: x is {x}, expected f32 [B, C, H, W]"));
        }
        let d = x.shape.dims();
        u32_of(x.numel(), "xyz_resize: elements")?;
        Ok([d[0], d[1], d[2], d[3], d[2].div_ceil(self.stride), d[3].div_ceil(self.stride)])
    }
}

impl Op for XyzResize {
    fn name(&self) -> &'static str {
        "xyz_resize"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("xyz_resize", inputs, 1, 1)?;
        let d = self.dims(&inputs[0])?;
        Ok(vec![TensorInfo::new(DType::F32, [d[0], d[1], d[4], d[5]])])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let d = self.dims(&inputs[0].info())?;
        let x = inputs[0].as_f32()?;
        let mut y = Vec::with_capacity(d[0] * d[1] * d[4] * d[5]);
        for plane in 0..d[0] * d[1] {
            for i in 0..d[4] {
                for j in 0..d[5] {
                    y.push(x[(plane * d[2] + i * self.stride) * d[3] + j * self.stride]);
                }
            }
        }
        Ok(vec![Tensor::from_f32([d[0], d[1], d[4], d[5]], y)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let d = self.dims(&cx.inputs[0])?;
        let planes = d[0] * d[1];
        if planes * d[4] * d[5] == 0 {
            return Ok(Vec::new());
        }
        if planes > cx.caps.max_workgroups_per_dim as usize {
            return Err(Error::Limit(format!(
                "xyz_resize: {planes} planes (B x C) exceed the adapter's {} workgroups per dimension",
                cx.caps.max_workgroups_per_dim
            )));
        }
        // A stride past both sizes reads pixel (0, 0) only, as any such stride does.
        let stride = self.stride.min(d[2].max(d[3])) as u32;
        let p = XyzMapParams {
            h: d[2] as u32,
            w: d[3] as u32,
            h_out: d[4] as u32,
            w_out: d[5] as u32,
            stride,
            ..XyzMapParams::default()
        };
        Ok(vec![Dispatch::new("xyz_maps", "xyz_resize").uniforms(p).read(Slot::In(0)).write(Slot::Out(0)).groups([
            d[5].div_ceil(8) as u32,
            d[4].div_ceil(8) as u32,
            planes as u32,
        ])])
    }
}

/// The k nearest pixels of each point over all views of its scene (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PixelKnn {
    pub views: usize,
    pub k: usize,
    pub search: Search,
}

/// Sizes of a pixel_knn: scenes, points per scene, views, map height and width.
#[derive(Debug, Clone, Copy)]
struct PixelDims {
    b: usize,
    n: usize,
    h: usize,
    w: usize,
    /// Pixels per scene: V h w.
    pixels: usize,
}

impl PixelKnn {
    fn dims(&self, inputs: &[TensorInfo]) -> Result<PixelDims> {
        expect_inputs("pixel_knn", inputs, 2, 2)?;
        let (b, n) = cloud_dims("pixel_knn", "points", &inputs[0])?;
        let m = &inputs[1];
        let d = m.shape.dims();
        if m.dtype != DType::F32 || d.len() != 4 || d[1] != 3 {
            return Err(shape_err!("pixel_knn: maps are {m}, expected f32 [B*V, 3, h, w]"));
        }
        if self.views == 0 {
            return Err(Error::Attr(
                "pixel_knn: views (required: the views per scene) must be at least 1, got 0".into(),
            ));
        }
        if d[0] != b * self.views {
            return Err(shape_err!(
                "pixel_knn: maps {} hold {} views, expected B x V = {b} x {} = {} (points are {})",
                m.shape,
                d[0],
                self.views,
                b * self.views,
                inputs[0].shape
            ));
        }
        if d[2] * d[3] == 0 {
            return Err(shape_err!("pixel_knn: maps {} have no pixels", m.shape));
        }
        check_k("pixel_knn", self.k)?;
        let pixels = self.views * d[2] * d[3];
        u32_of(m.numel(), "pixel_knn: map coordinates")?;
        u32_of(b * n * 3, "pixel_knn: point coordinates")?;
        u32_of(b * n * self.k, "pixel_knn: output elements")?;
        Ok(PixelDims { b, n, h: d[2], w: d[3], pixels })
    }

    fn params(d: &PixelDims, k: usize) -> XyzMapParams {
        XyzMapParams {
            h: d.h as u32,
            w: d.w as u32,
            scenes: d.b as u32,
            pixels: d.pixels as u32,
            slots: (d.n * k) as u32,
            cell_scale: PixelKnn::cell_scale(k),
            ..XyzMapParams::default()
        }
    }

    /// The grid's cell size over the maps' pixel spacing: the fewest loop
    /// iterations per query (points plus cell steps) in a model of the search
    /// on SyMFM6D-like maps (3 overlapping views of a table scene) were at
    /// about 1 (k <= 4), 2 (k = 16) and 4 (k = 64) spacings.
    fn cell_scale(k: usize) -> f32 {
        ((k as f32).sqrt() / 2.0).max(1.0)
    }

    /// The grid's cells: sized from the pixel spacing (pixel_spacing writes
    /// it before the search) where its loop fits the budget, with room for 16
    /// cells per pixel (a surface crosses few of a box's cells), at most 4M.
    fn cells(d: &PixelDims) -> GridCells {
        GridCells { cap: (16 * d.pixels).clamp(1, 1 << 22), hinted: d.pixels.div_ceil(256) <= LOOP_BUDGET }
    }
}

/// Pixel `e` (global index) of maps [B V, 3, h, w].
fn map_pixel(maps: &[f32], hw: usize, e: usize) -> [f32; 3] {
    let at = (e / hw) * 3 * hw + e % hw;
    [maps[at], maps[at + hw], maps[at + 2 * hw]]
}

impl Op for PixelKnn {
    fn name(&self) -> &'static str {
        "pixel_knn"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        let d = self.dims(inputs)?;
        check_work("pixel_knn", self.search, Some(self.k), (d.b, d.n, d.pixels), false)?;
        let out = [d.b, d.n, self.k];
        Ok(vec![TensorInfo::new(DType::U32, out), TensorInfo::new(DType::F32, out)])
    }
    /// The sort of the pixels (radix buffers), the cloud of valid pixels and
    /// its count, then the grid path's buffers.
    fn scratch(&self, inputs: &[TensorInfo], _outputs: &[TensorInfo]) -> Vec<TensorInfo> {
        let Ok(d) = self.dims(inputs) else { return Vec::new() };
        let total = d.b * d.pixels;
        let mut v = radix_scratch(total);
        v.push(TensorInfo::new(DType::F32, [total.max(1) * 3]));
        v.push(TensorInfo::new(DType::U32, [d.b.max(1)]));
        if self.search.grid(d.n, d.pixels, Some(self.k)) {
            v.extend(grid_scratch(d.b, d.pixels, d.n, PixelKnn::cells(&d).cap));
        }
        v
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let d = self.dims(&[inputs[0].info(), inputs[1].info()])?;
        check_work("pixel_knn", Search::Brute, Some(self.k), (d.b, d.n, d.pixels), true)?;
        let (q, maps) = (inputs[0].as_f32()?, inputs[1].as_f32()?);
        let hw = d.h * d.w;
        let (mut idx, mut dist) = (Vec::with_capacity(d.b * d.n * self.k), Vec::with_capacity(d.b * d.n * self.k));
        for b in 0..d.b {
            let first = b * d.pixels;
            let valid: Vec<(u32, [f32; 3])> = (first..first + d.pixels)
                .map(|e| (e as u32, map_pixel(maps, hw, e)))
                .filter(|(_, c)| c.iter().all(|v| v.is_finite()))
                .collect();
            for qi in 0..d.n {
                let qq = &q[(b * d.n + qi) * 3..][..3];
                let all = valid.iter().map(|(e, c)| (dist2(c, qq), *e)).collect();
                push_nearest(all, self.k, first as u32, &mut idx, &mut dist);
            }
        }
        let out = [d.b, d.n, self.k];
        Ok(vec![Tensor::from_u32(out, idx)?, Tensor::from_f32(out, dist)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let d = self.dims(cx.inputs)?;
        if d.b * d.n == 0 {
            return Ok(Vec::new());
        }
        let total = d.b * d.pixels;
        let p = PixelKnn::params(&d, self.k);
        let s = Slot::Scratch;
        let mut v = vec![
            Dispatch::new("xyz_maps", "pixel_keys")
                .uniforms(p)
                .read(Slot::In(1))
                .write(s(0))
                .groups(cx.grid(total, 256)),
        ];
        // Keys below 2 B: one radix pass up to 128 scenes.
        let bits = 32 - ((2 * d.b - 1) as u32).leading_zeros();
        let (passes, in_b) = radix_passes(cx, total, bits.max(1), [s(0), s(1), s(2), s(3), s(4)], true)?;
        v.extend(passes);
        let (keys, order) = if in_b { (s(2), s(3)) } else { (s(0), s(1)) };
        let (cloud, count) = (s(5), s(6));
        v.push(
            Dispatch::new("xyz_maps", "pixel_cloud")
                .uniforms(p)
                .read(Slot::In(1))
                .read(keys)
                .read(order)
                .write(cloud)
                .write(count)
                .groups(cx.grid(total, 256)),
        );
        let io = SearchSlots {
            queries: Slot::In(0),
            points: cloud,
            count: Some(count),
            out: [Slot::Out(0), Slot::Out(1)],
            scratch: 7,
            cells: PixelKnn::cells(&d),
        };
        if self.search.grid(d.n, d.pixels, Some(self.k)) && io.cells.hinted {
            // Into word 4 of each scene's grid words (grid scratch 0), read by grid_bounds.
            v.push(
                Dispatch::new("xyz_maps", "pixel_spacing")
                    .uniforms(p)
                    .read(Slot::In(1))
                    .write(s(7))
                    .groups([d.b as u32, 1, 1]),
            );
        }
        v.extend(search_dispatches(cx, &io, (d.b, d.n, d.pixels), self.search, true, self.k, 0.0)?);
        v.push(
            Dispatch::new("xyz_maps", "pixel_remap")
                .uniforms(p)
                .read(order)
                .write(Slot::Out(0))
                .groups(cx.grid(d.b * d.n * self.k, 256)),
        );
        Ok(v)
    }
    fn fault_message(&self, words: &[u32]) -> String {
        grid_fault("pixel_knn", words[0])
    }
}

impl Graph {
    /// FFB6D's `xyz[:, :, ::s, ::s]`: XYZ maps [B, C, H, W] at a CNN level of stride s.
    pub fn xyz_resize(&mut self, x: ValueId, stride: usize) -> Result<ValueId> {
        self.apply1(Arc::new(XyzResize { stride }), &[x])
    }
    /// (indices [B, N, k] (global pixel indices), d2 [B, N, k]) of the k nearest
    /// valid pixels of each point over the `views` XYZ maps [B V, 3, h, w] of its scene.
    pub fn pixel_knn(&mut self, points: ValueId, maps: ValueId, views: usize, k: usize) -> Result<(ValueId, ValueId)> {
        let v = self.apply(Arc::new(PixelKnn { views, k, search: Search::Auto }), &[points, maps])?;
        Ok((v[0], v[1]))
    }
}

pub fn specs() -> Vec<OpSpec> {
    vec![
        OpSpec {
            name: "xyz_resize",
            summary: "XYZ maps at stride s: y[.., i, j] = x[.., s i, s j] (NaN kept; not differentiable)",
            inputs: &["x"],
            outputs: &["y"],
            attrs: &[AttrSpec { name: "stride", doc: "integer >= 1 (required)" }],
            build: |a: &Attrs| -> Result<OpRef> { Ok(Arc::new(XyzResize { stride: a.usize("stride", 0)? })) },
        },
        OpSpec {
            name: "pixel_knn",
            summary: "k nearest valid pixels over all views of each point's scene, global indices (not differentiable)",
            inputs: &["points", "maps"],
            outputs: &["indices", "dist2"],
            attrs: &[
                AttrSpec { name: "views", doc: "integer >= 1 (required): maps hold B x views rows" },
                AttrSpec { name: "k", doc: "integer 1..64" },
                AttrSpec {
                    name: "algorithm",
                    doc: "auto | brute | grid = auto (grid from 512 pixels per scene; same results)",
                },
            ],
            build: |a: &Attrs| -> Result<OpRef> {
                Ok(Arc::new(PixelKnn {
                    views: a.usize("views", 0)?,
                    k: a.usize("k", 0)?,
                    search: Search::parse(&a.string("algorithm", "auto")?)?,
                }))
            },
        },
    ]
}

/// XYZ maps [rows, 3, h, w] of points uniform in [lo, hi]^3 where about
/// `holes` percent of the pixels have no depth (NaN in all three channels)
/// and one in fifty has a single infinite coordinate.
pub fn maps_with_holes(shape: [usize; 4], lo: f32, hi: f32, holes: u32, seed: u64) -> Tensor {
    let mut v = uniform(shape, lo, hi, seed).as_f32().expect("f32").to_vec();
    let hw = shape[2] * shape[3];
    let dice = uints([shape[0] * hw], 100, seed + 1);
    for (e, &r) in dice.as_u32().expect("u32").iter().enumerate() {
        let at = (e / hw) * 3 * hw + e % hw;
        if r < holes {
            for c in 0..3 {
                v[at + c * hw] = f32::NAN;
            }
        } else if r >= 98 {
            v[at + (r as usize - 98) * hw] = f32::INFINITY;
        }
    }
    Tensor::from_f32(shape, v).expect("same shape")
}

pub fn samples() -> Vec<Sample> {
    let mut v = Vec::new();
    for (s, strides) in [
        ([3, 3, 120, 160], &[2, 4, 8][..]),
        ([2, 5, 7, 9], &[1, 2, 3][..]),
        ([1, 1, 1, 1], &[4][..]),
        ([1, 3, 0, 5], &[2][..]),
    ] {
        // Maps with holes where C = 3, else any values.
        let x = if s[1] == 3 { maps_with_holes(s, -2.0, 2.0, 20, 2000) } else { uniform(s, -1.0, 1.0, 2001) };
        for &stride in strides {
            v.push(Sample {
                name: format!("xyz_resize {s:?} stride {stride}"),
                op: Arc::new(XyzResize { stride }),
                inputs: vec![x.clone()],
                tol: Tol::EXACT,
                edge_case: false,
            });
        }
    }
    v.extend(pixel_knn_samples());
    v
}

/// A tensor of 3-vectors with some rows replaced (NaN and infinite queries).
fn with_rows(t: Tensor, rows: &[(usize, [f32; 3])]) -> Tensor {
    let mut v = t.as_f32().expect("f32").to_vec();
    for &(r, x) in rows {
        v[r * 3..r * 3 + 3].copy_from_slice(&x);
    }
    Tensor::from_f32(t.shape().clone(), v).expect("same shape")
}

fn pixel_knn_samples() -> Vec<Sample> {
    let nan = f32::NAN;
    // Scene 1 of two has no valid pixel; a scene with 5 valid pixels of 48 (k > valid count).
    let mut empty = maps_with_holes([6, 3, 4, 5], -1.0, 1.0, 20, 2010).as_f32().expect("f32").to_vec();
    empty[3 * 60..].fill(nan);
    let mut few = vec![nan; 3 * 3 * 16];
    for (i, e) in [0usize, 7, 16, 30, 47].into_iter().enumerate() {
        let at = (e / 16) * 48 + e % 16;
        for c in 0..3 {
            few[at + c * 16] = i as f32 * 0.25 - c as f32;
        }
    }
    let lattice = |shape: [usize; 4], seed| {
        let m = maps_with_holes(shape, -3.0, 3.0, 15, seed);
        let v = m.as_f32().expect("f32").iter().map(|x| x.round()).collect();
        Tensor::from_f32(shape, v).expect("same shape")
    };
    let lattice_q: Vec<f32> =
        uniform([2, 40, 3], -3.0, 3.0, 2013).as_f32().expect("f32").iter().map(|x| x.round()).collect();
    // (name, points, maps, views, ks)
    let cases: Vec<(&str, Tensor, Tensor, usize, &[usize])> = vec![
        (
            "B=2 V=3 8x10, holes and infinite coordinates",
            uniform([2, 40, 3], -1.2, 1.2, 2011),
            maps_with_holes([6, 3, 8, 10], -1.0, 1.0, 25, 2012),
            3,
            &[1, 16, 64],
        ),
        (
            "B=2 V=3, scene 1 all NaN",
            uniform([2, 9, 3], -1.0, 1.0, 2014),
            Tensor::from_f32([6, 3, 4, 5], empty).expect("6x3x4x5"),
            3,
            &[1, 4, 16],
        ),
        (
            "B=1 V=3, 5 valid pixels (k > valid count)",
            uniform([1, 7, 3], -1.0, 1.0, 2015),
            Tensor::from_f32([3, 3, 4, 4], few).expect("3x3x4x4"),
            3,
            &[3, 16],
        ),
        (
            "B=2 V=2 lattice ties",
            Tensor::from_f32([2, 40, 3], lattice_q).expect("2x40x3"),
            lattice([4, 3, 6, 7], 2016),
            2,
            &[1, 8, 64],
        ),
        (
            "NaN and infinite points",
            with_rows(
                uniform([2, 8, 3], -1.0, 1.0, 2017),
                &[(0, [nan, 0.0, 0.0]), (3, [0.0, f32::INFINITY, 0.0]), (9, [f32::NEG_INFINITY, nan, 1.0])],
            ),
            maps_with_holes([6, 3, 5, 6], -1.0, 1.0, 30, 2018),
            3,
            &[2, 16],
        ),
        (
            "B=2 V=3 15x20 (SyMFM6D's coarsest level), 512 points",
            uniform([2, 512, 3], -1.0, 1.0, 2019),
            maps_with_holes([6, 3, 15, 20], -1.0, 1.0, 10, 2020),
            3,
            &[16],
        ),
        (
            "B=1 V=1 224x224: 50176 pixels, more than one brute-force dispatch (chunked)",
            uniform([1, 8, 3], -1.0, 1.0, 2021),
            maps_with_holes([1, 3, 224, 224], -1.0, 1.0, 5, 2022),
            1,
            &[16],
        ),
    ];
    let mut v = Vec::new();
    for (name, points, maps, views, ks) in cases {
        for &k in ks {
            for search in [Search::Brute, Search::Grid] {
                v.push(Sample {
                    name: format!("pixel_knn k={k} {search:?} {name}"),
                    op: Arc::new(PixelKnn { views, k, search }),
                    inputs: vec![points.clone(), maps.clone()],
                    tol: Tol::EXACT,
                    edge_case: false,
                });
            }
        }
    }
    v
}

#[cfg(test)]
mod tests {
    /// The receptive field of output i of k stacked 3x3 / stride 2 / padding 1
    /// convolutions, in input pixels (padding included): its centre is 2^k i.
    #[test]
    fn centres_of_stacked_convs() {
        fn field(i: i64, layers: u32) -> (i64, i64) {
            if layers == 0 {
                return (i, i);
            }
            // Output i of one layer reads its input's 2i - 1 .. 2i + 1.
            let (lo, _) = field(2 * i - 1, layers - 1);
            let (_, hi) = field(2 * i + 1, layers - 1);
            (lo, hi)
        }
        for layers in 1..=4 {
            let s = 1i64 << layers;
            for i in 0..20 {
                let (lo, hi) = field(i, layers);
                assert_eq!((lo + hi) / 2, s * i, "layers {layers}, output {i}: field {lo}..={hi}");
                assert_eq!(hi - lo, 2 * (s - 1), "layers {layers}: the field spans 2s - 1 pixels");
            }
        }
    }
}
