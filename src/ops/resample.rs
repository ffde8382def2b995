//! Upsampling, NCHW: upsample_nearest2d and upsample_bilinear2d
//! (align_corners true or false), with backward passes. Kernels:
//! shaders/resample.wgsl.
//!
//! Sizes: `size` (Ho, Wo), or `scale` (factors: Ho = floor(H * factor)).
//! Pinned: nearest reads row floor(o * H / Ho) (exact integers; PyTorch's
//! 'nearest' for sizes and integral factors). Bilinear follows PyTorch:
//! align_corners maps o to o (H - 1) / (Ho - 1); otherwise to
//! max((o + 0.5) r - 0.5, 0) with r = 1 / factor when a scale is given and
//! H / Ho when a size is.

use super::kernel::u32_of;
use super::testdata::normal;
use super::uniforms::ResampleParams;
use super::{AttrSpec, Attrs, Dispatch, EncodeCtx, Op, OpRef, OpSpec, Sample, Slot, Tol, expect_inputs};
use crate::graph::{Graph, ValueId};
use crate::tensor::{DType, Tensor, TensorInfo};
use crate::{Error, Result, shape_err};
use std::sync::Arc;

/// How the output size is given.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Target {
    Size([usize; 2]),
    Scale([f32; 2]),
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Upsample2d {
    pub target: Target,
    pub bilinear: bool,
    pub align_corners: bool,
}

/// (N, C, H, W, Ho, Wo) and the source-per-output scales.
struct Geometry {
    d: [usize; 6],
    scale: [f32; 2],
}

impl Upsample2d {
    fn name_str(&self) -> &'static str {
        if self.bilinear { "upsample_bilinear2d" } else { "upsample_nearest2d" }
    }

    fn geometry(&self, x: &TensorInfo) -> Result<Geometry> {
        let op = self.name_str();
        if x.dtype != DType::F32 || x.shape.rank() != 4 {
            return Err(shape_err!("{op}: x is {x}, expected f32 [N, C, H, W]"));
        }
        let s = x.shape.dims();
        let (h, w) = (s[2], s[3]);
        let (out, mut scale) = match self.target {
            Target::Size([ho, wo]) => ([ho, wo], [h as f32 / ho.max(1) as f32, w as f32 / wo.max(1) as f32]),
            Target::Scale([fy, fx]) => {
                if !(fy > 0.0 && fx > 0.0) {
                    return Err(shape_err!("{op}: scale factors must be positive, got {fy}, {fx}"));
                }
                ([(h as f32 * fy).floor() as usize, (w as f32 * fx).floor() as usize], [1.0 / fy, 1.0 / fx])
            }
        };
        if out.contains(&0) || h == 0 || w == 0 {
            return Err(shape_err!("{op}: input {} and output {out:?} must both be non-empty", x.shape));
        }
        if self.bilinear && self.align_corners {
            let r = |i: usize, o: usize| if o > 1 { (i - 1) as f32 / (o - 1) as f32 } else { 0.0 };
            scale = [r(h, out[0]), r(w, out[1])];
        }
        Ok(Geometry { d: [s[0], s[1], h, w, out[0], out[1]], scale })
    }

    fn params(&self, g: &Geometry) -> Result<ResampleParams> {
        u32_of(g.d[0] * g.d[1] * g.d[4] * g.d[5], "output elements")?;
        Ok(ResampleParams {
            h: g.d[2] as u32,
            w: g.d[3] as u32,
            h_out: g.d[4] as u32,
            w_out: g.d[5] as u32,
            align_corners: self.align_corners as u32,
            _p0: 0,
            scale_y: g.scale[0],
            scale_x: g.scale[1],
        })
    }

    /// (lower index, upper index, weight of the upper) of output o, as the shader computes it.
    fn linear_src(&self, o: usize, n_in: usize, scale: f32) -> (usize, usize, f32) {
        let s = if self.align_corners { o as f32 * scale } else { ((o as f32 + 0.5) * scale - 0.5).max(0.0) };
        let i0 = (s as usize).min(n_in - 1);
        (i0, (i0 + 1).min(n_in - 1), s - i0 as f32)
    }

    /// For every output pixel: its (input index, weight) taps.
    fn taps(&self, g: &Geometry, oy: usize, ox: usize) -> Vec<(usize, f32)> {
        let [_, _, h, w, ho, wo] = g.d;
        if !self.bilinear {
            return vec![(((oy * h / ho).min(h - 1)) * w + (ox * w / wo).min(w - 1), 1.0)];
        }
        let (y0, y1, ly) = self.linear_src(oy, h, g.scale[0]);
        let (x0, x1, lx) = self.linear_src(ox, w, g.scale[1]);
        vec![
            (y0 * w + x0, (1.0 - ly) * (1.0 - lx)),
            (y0 * w + x1, (1.0 - ly) * lx),
            (y1 * w + x0, ly * (1.0 - lx)),
            (y1 * w + x1, ly * lx),
        ]
    }

    fn grid(cx: &EncodeCtx, planes: usize, h: usize, w: usize) -> Result<[u32; 3]> {
        if planes > cx.caps.max_workgroups_per_dim as usize {
            return Err(shape_err!("upsample: {planes} planes exceed the dispatch grid"));
        }
        Ok([w.div_ceil(8) as u32, h.div_ceil(8) as u32, planes as u32])
    }
}

impl Op for Upsample2d {
    fn name(&self) -> &'static str {
        self.name_str()
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs(self.name_str(), inputs, 1, 1)?;
        let g = self.geometry(&inputs[0])?;
        Ok(vec![TensorInfo::new(DType::F32, [g.d[0], g.d[1], g.d[4], g.d[5]])])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let g = self.geometry(&inputs[0].info())?;
        let [n, c, h, w, ho, wo] = g.d;
        let x = inputs[0].as_f32()?;
        let mut y = Vec::with_capacity(n * c * ho * wo);
        for plane in 0..n * c {
            for oy in 0..ho {
                for ox in 0..wo {
                    let t = self.taps(&g, oy, ox);
                    let v = |k: usize| x[plane * h * w + t[k].0];
                    y.push(if self.bilinear {
                        // The shader's order: two horizontal lerps, then a vertical one.
                        let (y0, _, ly) = self.linear_src(oy, h, g.scale[0]);
                        let (_, _, lx) = self.linear_src(ox, w, g.scale[1]);
                        let _ = y0;
                        let top = (1.0 - lx) * v(0) + lx * v(1);
                        let bottom = (1.0 - lx) * v(2) + lx * v(3);
                        (1.0 - ly) * top + ly * bottom
                    } else {
                        v(0)
                    });
                }
            }
        }
        Ok(vec![Tensor::from_f32([n, c, ho, wo], y)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let g = self.geometry(&cx.inputs[0])?;
        let entry = if self.bilinear { "upsample_bilinear" } else { "upsample_nearest" };
        Ok(vec![
            Dispatch::new("resample", entry)
                .uniforms(self.params(&g)?)
                .read(Slot::In(0))
                .write(Slot::Out(0))
                .groups(Self::grid(cx, g.d[0] * g.d[1], g.d[4], g.d[5])?),
        ])
    }
    fn backward(
        &self,
        gr: &mut Graph,
        inputs: &[ValueId],
        _outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        let Some(dy) = d[0] else { return Ok(vec![None]) };
        Ok(vec![Some(gr.apply1(Arc::new(UpsampleBackward { up: *self }), &[inputs[0], dy])?)])
    }
}

/// The backward of an upsample: inputs (x (for its shape), dy).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UpsampleBackward {
    pub up: Upsample2d,
}

impl Op for UpsampleBackward {
    fn name(&self) -> &'static str {
        if self.up.bilinear { "upsample_bilinear2d_backward" } else { "upsample_nearest2d_backward" }
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs(self.name(), inputs, 2, 2)?;
        let g = self.up.geometry(&inputs[0])?;
        if inputs[1].dtype != DType::F32 || inputs[1].shape.dims() != [g.d[0], g.d[1], g.d[4], g.d[5]] {
            return Err(shape_err!(
                "{}: dy is {}, expected f32[{}, {}, {}, {}]",
                self.name(),
                inputs[1],
                g.d[0],
                g.d[1],
                g.d[4],
                g.d[5]
            ));
        }
        Ok(vec![inputs[0].clone()])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let g = self.up.geometry(&inputs[0].info())?;
        let [n, c, h, w, ho, wo] = g.d;
        let dy = inputs[1].as_f32()?;
        let mut dx = vec![0f64; n * c * h * w];
        for plane in 0..n * c {
            for oy in 0..ho {
                for ox in 0..wo {
                    let gv = dy[(plane * ho + oy) * wo + ox] as f64;
                    if self.up.bilinear {
                        // Per axis weights, as the kernel multiplies them.
                        let (y0, y1, ly) = self.up.linear_src(oy, h, g.scale[0]);
                        let (x0, x1, lx) = self.up.linear_src(ox, w, g.scale[1]);
                        for (iy, wy) in [(y0, 1.0 - ly), (y1, ly)] {
                            for (ix, wx) in [(x0, 1.0 - lx), (x1, lx)] {
                                dx[plane * h * w + iy * w + ix] += (wy * wx) as f64 * gv;
                            }
                        }
                    } else {
                        for (at, _) in self.up.taps(&g, oy, ox) {
                            dx[plane * h * w + at] += gv;
                        }
                    }
                }
            }
        }
        Ok(vec![Tensor::from_f32(inputs[0].shape().clone(), dx.into_iter().map(|v| v as f32).collect())?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let g = self.up.geometry(&cx.inputs[0])?;
        let entry = if self.up.bilinear { "upsample_bilinear_backward" } else { "upsample_nearest_backward" };
        Ok(vec![
            Dispatch::new("resample", entry)
                .uniforms(self.up.params(&g)?)
                .read(Slot::In(1))
                .write(Slot::Out(0))
                .groups(Upsample2d::grid(cx, g.d[0] * g.d[1], g.d[2], g.d[3])?),
        ])
    }
}

impl Graph {
    pub fn upsample_nearest2d(&mut self, x: ValueId, target: Target) -> Result<ValueId> {
        self.apply1(Arc::new(Upsample2d { target, bilinear: false, align_corners: false }), &[x])
    }
    pub fn upsample_bilinear2d(&mut self, x: ValueId, target: Target, align_corners: bool) -> Result<ValueId> {
        self.apply1(Arc::new(Upsample2d { target, bilinear: true, align_corners }), &[x])
    }
}

fn target_attrs(a: &Attrs, op: &str) -> Result<Target> {
    let size = a.ints("size", &[])?;
    let scale = a.floats("scale", &[])?;
    match (size.as_slice(), scale.as_slice()) {
        ([h, w], []) if *h > 0 && *w > 0 => Ok(Target::Size([*h as usize, *w as usize])),
        ([s], []) if *s > 0 => Ok(Target::Size([*s as usize, *s as usize])),
        ([], [f]) => Ok(Target::Scale([*f as f32, *f as f32])),
        ([], [fy, fx]) => Ok(Target::Scale([*fy as f32, *fx as f32])),
        _ => Err(Error::Attr(format!("{op}: give either size=H,W or scale=F[,F]"))),
    }
}

pub fn specs() -> Vec<OpSpec> {
    vec![
        OpSpec {
            name: "upsample_nearest2d",
            summary: "nearest-neighbour upsampling, NCHW",
            inputs: &["x"],
            outputs: &["y"],
            attrs: &[
                AttrSpec { name: "size", doc: "pair: output H,W" },
                AttrSpec { name: "scale", doc: "one or two factors (instead of size)" },
            ],
            build: |a: &Attrs| -> Result<OpRef> {
                Ok(Arc::new(Upsample2d {
                    target: target_attrs(a, "upsample_nearest2d")?,
                    bilinear: false,
                    align_corners: false,
                }))
            },
        },
        OpSpec {
            name: "upsample_bilinear2d",
            summary: "bilinear upsampling, NCHW (PyTorch's coordinate rules)",
            inputs: &["x"],
            outputs: &["y"],
            attrs: &[
                AttrSpec { name: "size", doc: "pair: output H,W" },
                AttrSpec { name: "scale", doc: "one or two factors (instead of size)" },
                AttrSpec { name: "align_corners", doc: "bool = false" },
            ],
            build: |a: &Attrs| -> Result<OpRef> {
                Ok(Arc::new(Upsample2d {
                    target: target_attrs(a, "upsample_bilinear2d")?,
                    bilinear: true,
                    align_corners: a.bool("align_corners", false)?,
                }))
            },
        },
    ]
}

pub fn samples() -> Vec<Sample> {
    let mut v = Vec::new();
    let cases: [([usize; 4], Target); 6] = [
        ([1, 1, 2, 2], Target::Scale([2.0, 2.0])),
        ([2, 3, 5, 4], Target::Size([11, 7])),
        ([1, 2, 7, 9], Target::Scale([1.5, 2.5])),
        ([1, 4, 8, 8], Target::Size([8, 8])),
        ([1, 2, 6, 5], Target::Size([3, 4])),
        ([1, 1, 1, 3], Target::Size([4, 1])),
    ];
    for (k, (s, target)) in cases.into_iter().enumerate() {
        let x = normal(s, 1100 + k as u64);
        for (bilinear, align_corners) in [(false, false), (true, false), (true, true)] {
            let up = Upsample2d { target, bilinear, align_corners };
            let name = format!("{} {s:?} {target:?} align_corners={align_corners}", up.name_str());
            v.push(Sample {
                name: name.clone(),
                op: Arc::new(up),
                inputs: vec![x.clone()],
                tol: Tol::new(1e-6, 1e-5),
                edge_case: false,
            });
            let y = up.cpu(&[&x]).expect("forward").remove(0);
            v.push(Sample {
                name: format!("{name} backward"),
                op: Arc::new(UpsampleBackward { up }),
                inputs: vec![x.clone(), normal(y.shape().clone(), 1150 + k as u64)],
                tol: Tol::new(2e-6, 1e-5),
                edge_case: false,
            });
        }
    }
    v
}
