//! `dog_extrema`: Lowe's (SIFT) keypoint test on one octave of a
//! difference-of-Gaussian stack. Input f32 [B, S, H, W] (S >= 3 DoG images
//! of one octave, finest first); output u32 [B, S, H, W], 1 where a keypoint
//! is detected and 0 elsewhere. SyMFM6D's SIFT-FPS keypoints
//! (`data::sift_fps`) run it on rendered views of each object. Kernel:
//! shaders/dog.wgsl, one invocation per output element, straight-line code
//! (no loop, so llvmpipe's loop limiter never applies).
//!
//! Pinned (D is the input, c = D[b, s, y, x]):
//! - Only interior elements can be 1: 1 <= s <= S-2, 1 <= y <= H-2,
//!   1 <= x <= W-2. Borders are 0 (so H or W below 3 give all zeros).
//! - c is a strict maximum (c > n) or a strict minimum (c < n) of all 26
//!   neighbours n of its 3x3x3 cube (scales s-1..s+1). Ties are not
//!   extrema: a plateau gives 0 everywhere.
//! - Contrast: |c| > `contrast` (strict).
//! - Edges: with the 2x2 spatial Hessian by central differences in scale s,
//!   Dxx = (D[x+1] + D[x-1]) - (c + c), Dyy likewise along y,
//!   Dxy = ((D[y+1, x+1] - D[y+1, x-1]) - (D[y-1, x+1] - D[y-1, x-1])) * 0.25,
//!   tr = Dxx + Dyy, det = Dxx Dyy - Dxy^2, keep iff det > 0 and
//!   (tr tr) r < L det with L = (r + 1)^2 rounded to f32 (r = `edge`), i.e.
//!   tr^2 / det < (r + 1)^2 / r without a division, all in f32 in this
//!   order (the GPU multiplies its products by a runtime 1.0 so that no
//!   contraction into FMAs changes a bit). Lowe's and OpenCV's test.
//! - NaN anywhere in the cube gives 0 (every comparison with NaN is false).
//!   Infinities follow the arithmetic: an infinite c has an infinite or NaN
//!   Hessian and is rejected.
//! - Attributes: `contrast` finite and >= 0; `edge` finite and > 0;
//!   otherwise an Attr error. Inputs: f32, rank 4, S >= 3, no dimension 0,
//!   B * S within the dispatch grid (65535 planes), else a Shape error.

use super::kernel::u32_of;
use super::testdata::{normal, uniform};
use super::uniforms::DogParams;
use super::{AttrSpec, Attrs, Dispatch, EncodeCtx, Op, OpRef, OpSpec, Sample, Slot, Tol, expect_inputs};
use crate::graph::{Graph, ValueId};
use crate::tensor::{DType, Tensor, TensorInfo};
use crate::{Error, Result, shape_err};
use std::sync::Arc;

/// Lowe's default edge ratio r.
pub const DEFAULT_EDGE: f32 = 10.0;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DogExtrema {
    /// Threshold on |D| (strict).
    pub contrast: f32,
    /// Lowe's edge ratio r: principal curvatures whose ratio reaches r are rejected.
    pub edge: f32,
}

impl DogExtrema {
    /// Checks the attributes (Attr errors) so that builders and `infer` refuse alike.
    pub fn new(contrast: f32, edge: f32) -> Result<DogExtrema> {
        if !(contrast.is_finite() && contrast >= 0.0) {
            return Err(Error::Attr(format!("dog_extrema: contrast must be finite and >= 0, got {contrast}")));
        }
        if !(edge.is_finite() && edge > 0.0) {
            return Err(Error::Attr(format!("dog_extrema: edge (Lowe's ratio r) must be finite and > 0, got {edge}")));
        }
        Ok(DogExtrema { contrast, edge })
    }

    /// (B, S, H, W).
    fn dims(&self, x: &TensorInfo) -> Result<[usize; 4]> {
        DogExtrema::new(self.contrast, self.edge)?;
        if x.dtype != DType::F32 || x.shape.rank() != 4 {
            return Err(shape_err!("dog_extrema: x is {x}, expected f32 [B, S, H, W] (S DoG images of one octave)"));
        }
        let d = x.shape.dims();
        let d = [d[0], d[1], d[2], d[3]];
        if d[1] < 3 {
            return Err(shape_err!(
                "dog_extrema: x {} has S = {} DoG images; the 3x3x3 test needs S >= 3",
                x.shape,
                d[1]
            ));
        }
        if d.contains(&0) {
            return Err(shape_err!("dog_extrema: x {} is empty", x.shape));
        }
        Ok(d)
    }

    /// (r + 1)^2 in f32, the same on CPU and GPU.
    fn edge_limit(&self) -> f32 {
        (self.edge + 1.0) * (self.edge + 1.0)
    }

    /// Whether interior element (s, y, x) of one [S, H, W] stack passes (see the module notes).
    fn detect(&self, d: &[f32], hw: [usize; 2], s: usize, y: usize, x: usize) -> bool {
        self.is_extremum(d, hw, s, y, x) && self.passes_edge(d, hw, s, y, x)
    }

    /// The contrast test and the strict 3x3x3 extremum test.
    fn is_extremum(&self, d: &[f32], [h, w]: [usize; 2], s: usize, y: usize, x: usize) -> bool {
        let at = |ss: usize, yy: usize, xx: usize| d[(ss * h + yy) * w + xx];
        let c = at(s, y, x);
        // (NaN fails every test below too; saying so keeps the CPU's reason next to the kernel's.)
        if c.is_nan() || c.abs() <= self.contrast {
            return false;
        }
        let (mut max, mut min) = (true, true);
        for ss in s - 1..=s + 1 {
            for yy in y - 1..=y + 1 {
                for xx in x - 1..=x + 1 {
                    if (ss, yy, xx) != (s, y, x) {
                        let n = at(ss, yy, xx);
                        max &= c > n;
                        min &= c < n;
                    }
                }
            }
        }
        max || min
    }

    /// Lowe's edge test on the spatial Hessian of scale s.
    fn passes_edge(&self, d: &[f32], [h, w]: [usize; 2], s: usize, y: usize, x: usize) -> bool {
        let at = |yy: usize, xx: usize| d[(s * h + yy) * w + xx];
        let c = at(y, x);
        let dxx = (at(y, x + 1) + at(y, x - 1)) - (c + c);
        let dyy = (at(y + 1, x) + at(y - 1, x)) - (c + c);
        let dxy = ((at(y + 1, x + 1) - at(y + 1, x - 1)) - (at(y - 1, x + 1) - at(y - 1, x - 1))) * 0.25;
        let tr = dxx + dyy;
        let det = dxx * dyy - dxy * dxy;
        det > 0.0 && (tr * tr) * self.edge < self.edge_limit() * det
    }

    fn params(&self, d: &[usize; 4], caps_planes: u32) -> Result<DogParams> {
        u32_of(d.iter().product(), "dog_extrema elements")?;
        if d[0] * d[1] > caps_planes as usize {
            return Err(shape_err!(
                "dog_extrema: B x S = {} planes exceed the dispatch grid's {caps_planes}",
                d[0] * d[1]
            ));
        }
        Ok(DogParams {
            s: d[1] as u32,
            h: d[2] as u32,
            w: d[3] as u32,
            planes: (d[0] * d[1]) as u32,
            contrast: self.contrast,
            edge: self.edge,
            edge_limit: self.edge_limit(),
            one: 1.0,
        })
    }
}

impl Op for DogExtrema {
    fn name(&self) -> &'static str {
        "dog_extrema"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("dog_extrema", inputs, 1, 1)?;
        let d = self.dims(&inputs[0])?;
        Ok(vec![TensorInfo::new(DType::U32, d)])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let [b, s, h, w] = self.dims(&inputs[0].info())?;
        let x = inputs[0].as_f32()?;
        let mut out = vec![0u32; b * s * h * w];
        let stack = s * h * w;
        for bi in 0..b {
            let d = &x[bi * stack..(bi + 1) * stack];
            for si in 1..s - 1 {
                for y in 1..h.saturating_sub(1) {
                    for xi in 1..w.saturating_sub(1) {
                        if self.detect(d, [h, w], si, y, xi) {
                            out[bi * stack + (si * h + y) * w + xi] = 1;
                        }
                    }
                }
            }
        }
        Ok(vec![Tensor::from_u32([b, s, h, w], out)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let d = self.dims(&cx.inputs[0])?;
        let p = self.params(&d, cx.caps.max_workgroups_per_dim)?;
        Ok(vec![Dispatch::new("dog", "dog_extrema").uniforms(p).read(Slot::In(0)).write(Slot::Out(0)).groups([
            d[3].div_ceil(8) as u32,
            d[2].div_ceil(8) as u32,
            p.planes,
        ])])
    }
    fn flops(&self, inputs: &[TensorInfo]) -> f64 {
        // 26 comparisons and the Hessian (about 16 operations) per element.
        42.0 * inputs[0].shape.numel() as f64
    }
}

impl Graph {
    /// SIFT's keypoint test on a DoG octave [B, S, H, W] -> u32 [B, S, H, W] (1 = keypoint); see `ops::dog`.
    pub fn dog_extrema(&mut self, dog: ValueId, contrast: f32, edge: f32) -> Result<ValueId> {
        self.apply1(Arc::new(DogExtrema::new(contrast, edge)?), &[dog])
    }
}

pub fn specs() -> Vec<OpSpec> {
    vec![OpSpec {
        name: "dog_extrema",
        summary: "SIFT keypoints of a DoG octave [B, S, H, W]: strict 3x3x3 extrema past contrast and edge tests",
        inputs: &["dog"],
        outputs: &["keypoint (u32 0/1)"],
        attrs: &[
            AttrSpec { name: "contrast", doc: "float = 0 (threshold on |D|, strict)" },
            AttrSpec { name: "edge", doc: "float = 10 (Lowe's edge ratio r > 0)" },
        ],
        build: |a: &Attrs| -> Result<OpRef> {
            Ok(Arc::new(DogExtrema::new(
                a.float("contrast", 0.0)? as f32,
                a.float("edge", DEFAULT_EDGE as f64)? as f32,
            )?))
        },
    }]
}

/// A smooth stack: a sum of Gaussian blobs of random sign, centre and widths over (s, y, x), elongated up to
/// 6:1 in x or y, so that some extrema pass the edge test and some fail it (random noise has ridges everywhere).
fn blobs(shape: [usize; 4], count: usize, seed: u64) -> Tensor {
    let [b, s, h, w] = shape;
    let r = uniform([b * count * 6], 0.0, 1.0, seed);
    let r = r.as_f32().expect("f32");
    let mut v = vec![0f32; b * s * h * w];
    for bi in 0..b {
        for k in 0..count {
            let q = &r[(bi * count + k) * 6..][..6];
            // Peaks in the scales that can hold keypoints (1..S-2).
            let cs = 1.0 + q[1] * (s - 2) as f32;
            let (amp, cy, cx) = (q[0] * 2.0 - 1.0, q[2] * h as f32, q[3] * w as f32);
            let sy = 1.0 + 2.0 * q[4];
            let sx = sy * (1.0 / 6.0 + q[5] * (6.0 - 1.0 / 6.0));
            for si in 0..s {
                for y in 0..h {
                    for x in 0..w {
                        let d2 = ((si as f32 - cs) * 2.0).powi(2)
                            + ((y as f32 - cy) / sy).powi(2)
                            + ((x as f32 - cx) / sx).powi(2);
                        v[((bi * s + si) * h + y) * w + x] += amp * (-d2 / 2.0).exp();
                    }
                }
            }
        }
    }
    Tensor::from_f32(shape, v).expect("numel matches")
}

/// The smooth samples' shapes: odd sizes, not multiples of the 8 x 8 workgroup, several batches and scales.
const BLOB_SHAPES: [[usize; 4]; 4] = [[1, 3, 9, 11], [2, 5, 17, 23], [1, 4, 33, 8], [3, 3, 64, 64]];

/// About one blob per 30 pixels of an image.
fn blob_count(shape: [usize; 4]) -> usize {
    (shape[2] * shape[3]).div_ceil(30)
}

pub fn samples() -> Vec<Sample> {
    let mut v = Vec::new();
    let mut push = |name: String, op: DogExtrema, x: Tensor| {
        v.push(Sample { name, op: Arc::new(op), inputs: vec![x], tol: Tol::EXACT, edge_case: false });
    };
    let lowe = DogExtrema { contrast: 0.0, edge: DEFAULT_EDGE };
    // Smooth stacks: extrema that pass and fail the edge test; odd sizes, not multiples of the 8 x 8 workgroup.
    for (k, shape) in BLOB_SHAPES.into_iter().enumerate() {
        let x = blobs(shape, blob_count(shape), 2040 + k as u64);
        push(format!("dog_extrema blobs {shape:?}"), lowe, x.clone());
        push(format!("dog_extrema blobs {shape:?} contrast 0.3"), DogExtrema { contrast: 0.3, edge: 10.0 }, x);
    }
    // Noise: most extrema sit on ridges; tiny and huge edge ratios.
    let noise = normal([2, 5, 13, 29], 2010);
    push("dog_extrema noise [2, 5, 13, 29]".into(), lowe, noise.clone());
    // r = 1 is the strictest ratio: tr^2 / det >= 4 always, so only rounding could let an extremum through.
    push("dog_extrema noise edge 1".into(), DogExtrema { contrast: 0.0, edge: 1.0 }, noise.clone());
    push("dog_extrema noise contrast 2, edge 1e6".into(), DogExtrema { contrast: 2.0, edge: 1e6 }, noise);
    // Ties: integers 0..9 give equal neighbours everywhere and a few strict extrema among them.
    let ties = uniform([1, 4, 23, 23], 0.0, 10.0, 2020);
    let ties = Tensor::from_f32([1, 4, 23, 23], ties.as_f32().expect("f32").iter().map(|x| x.floor()).collect())
        .expect("numel matches");
    push("dog_extrema integer plateaus".into(), lowe, ties);
    // Extreme values: NaN, infinities, signed zeros, f32::MAX scattered through a smooth stack.
    let mut x = blobs([1, 3, 24, 24], 5, 2030).as_f32().expect("f32").to_vec();
    let ext = crate::ops::testdata::extremes();
    let n = x.len();
    for (i, &e) in ext.as_f32().expect("f32").iter().enumerate() {
        x[(i * 37 + 11) % n] = e;
    }
    push("dog_extrema extremes".into(), lowe, Tensor::from_f32([1, 3, 24, 24], x).expect("numel matches"));
    // All borders: nothing can be 1.
    push("dog_extrema 1 x 3 x 2 x 2 (borders only)".into(), lowe, normal([1, 3, 2, 2], 2040));
    push("dog_extrema 1 x 3 x 1 x 1".into(), lowe, normal([1, 3, 1, 1], 2041));
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_attributes_and_shapes_are_refused_with_their_kind() {
        assert!(matches!(DogExtrema::new(-1.0, 10.0), Err(Error::Attr(_))));
        assert!(matches!(DogExtrema::new(f32::NAN, 10.0), Err(Error::Attr(_))));
        assert!(matches!(DogExtrema::new(0.0, 0.0), Err(Error::Attr(_))));
        assert!(matches!(DogExtrema::new(0.0, f32::INFINITY), Err(Error::Attr(_))));
        let op = DogExtrema::new(0.0, 10.0).unwrap();
        for bad in [
            TensorInfo::new(DType::F32, [1, 2, 5, 5]),
            TensorInfo::new(DType::F32, [3, 5, 5]),
            TensorInfo::new(DType::U32, [1, 3, 5, 5]),
            TensorInfo::new(DType::F32, [0, 3, 5, 5]),
        ] {
            assert!(matches!(op.infer(&[bad]), Err(Error::Shape(_))));
        }
    }

    #[test]
    fn smooth_samples_have_extrema_that_pass_and_fail_the_edge_test() {
        // The conformance samples must exercise both outcomes of the edge test, or they prove little.
        let lowe = DogExtrema { contrast: 0.0, edge: DEFAULT_EDGE };
        let (mut kept, mut rejected) = (0, 0);
        for (k, shape) in BLOB_SHAPES.into_iter().enumerate() {
            let x = blobs(shape, blob_count(shape), 2040 + k as u64);
            let x = x.as_f32().unwrap();
            let [b, s, h, w] = shape;
            for bi in 0..b {
                let d = &x[bi * s * h * w..(bi + 1) * s * h * w];
                for si in 1..s - 1 {
                    for y in 1..h - 1 {
                        for xi in 1..w - 1 {
                            if lowe.is_extremum(d, [h, w], si, y, xi) {
                                if lowe.passes_edge(d, [h, w], si, y, xi) { kept += 1 } else { rejected += 1 }
                            }
                        }
                    }
                }
            }
        }
        assert!(kept >= 5 && rejected >= 5, "kept {kept}, rejected by the edge test {rejected}");
    }

    #[test]
    fn the_samples_find_keypoints_where_they_should_and_none_on_borders() {
        // An all-zero output would match any kernel that writes zeros: each sample's count is pinned loosely.
        let mut wrong = Vec::new();
        for smp in samples() {
            let ones: u32 =
                smp.op.cpu(&smp.inputs.iter().collect::<Vec<_>>()).unwrap()[0].as_u32().unwrap().iter().sum();
            let none = smp.name.contains("borders") || smp.name.contains("1 x 1") || smp.name.ends_with("edge 1");
            if (ones == 0) != none {
                wrong.push(format!("{}: {ones}", smp.name));
            }
        }
        assert!(wrong.is_empty(), "keypoint counts: {wrong:?}");
    }
}
