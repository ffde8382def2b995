//! adaptive_avg_pool2d, NCHW: the mean over PyTorch's adaptive windows, so
//! that any H x W becomes out_h x out_w (PSPNet's pyramid pooling module
//! pools to 1, 2, 3 and 6 bins, which seldom divide the feature map). Output
//! row o covers input rows floor(o H / Ho) .. ceil((o + 1) H / Ho) (end
//! exclusive; neighbouring windows overlap when Ho does not divide H), and
//! likewise for columns. Backward: each input pixel gathers dy / window size
//! from the windows that contain it (a fixed order, no atomics).
//! Kernels: shaders/adaptive_pool.wgsl.
//!
//! Pinned: windows are never empty (Ho > H repeats rows, as torch); a window
//! larger than the kernels' loop budget is refused (llvmpipe would cut it
//! short silently), so pool such maps in two steps.

use super::kernel::{LOOP_BUDGET, u32_of};
use super::pool::plane_grid;
use super::testdata::normal;
use super::uniforms::AdaptivePoolParams;
use super::{AttrSpec, Attrs, Dispatch, EncodeCtx, Op, OpRef, OpSpec, Sample, Slot, Tol, expect_inputs};
use crate::graph::{Graph, ValueId};
use crate::tensor::{DType, Tensor, TensorInfo};
use crate::{Error, Result, shape_err};
use std::sync::Arc;

/// Rows (or columns) start..end of window `o` of `n_out` over `n` (torch's adaptive rule).
pub fn adaptive_window(o: usize, n: usize, n_out: usize) -> (usize, usize) {
    ((o * n) / n_out, ((o + 1) * n).div_ceil(n_out))
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AdaptiveAvgPool2d {
    pub out: [usize; 2],
}

impl AdaptiveAvgPool2d {
    /// (N, C, H, W, Ho, Wo).
    fn dims(&self, op: &str, x: &TensorInfo) -> Result<[usize; 6]> {
        if x.dtype != DType::F32 || x.shape.rank() != 4 {
            return Err(shape_err!("{op}: x is {x}, expected f32 [N, C, H, W]"));
        }
        let d = x.shape.dims();
        if self.out.contains(&0) {
            return Err(shape_err!("{op}: the output size must be positive, got {:?}", self.out));
        }
        if d[2] == 0 || d[3] == 0 {
            return Err(shape_err!("{op}: x {} has no pixels to pool", x.shape));
        }
        Ok([d[0], d[1], d[2], d[3], self.out[0], self.out[1]])
    }

    /// The largest window's taps plus its rows (the loops' iterations), against the budget.
    fn check_budget(&self, op: &str, d: &[usize; 6]) -> Result<()> {
        let (rows, cols) = (d[2].div_ceil(d[4]) + 1, d[3].div_ceil(d[5]) + 1);
        if rows * (cols + 1) > LOOP_BUDGET {
            return Err(Error::Limit(format!(
                "{op}: windows of up to {rows} x {cols} pixels ({}x{} -> {}x{}) exceed the kernels' loop budget of \
                    {LOOP_BUDGET} iterations; pool in two steps",
                d[2], d[3], d[4], d[5]
            )));
        }
        Ok(())
    }

    fn params(d: &[usize; 6]) -> Result<AdaptivePoolParams> {
        u32_of(d[0] * d[1] * d[2] * d[3], "elements")?;
        Ok(AdaptivePoolParams { h: d[2] as u32, w: d[3] as u32, h_out: d[4] as u32, w_out: d[5] as u32 })
    }
}

impl Op for AdaptiveAvgPool2d {
    fn name(&self) -> &'static str {
        "adaptive_avg_pool2d"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("adaptive_avg_pool2d", inputs, 1, 1)?;
        let d = self.dims("adaptive_avg_pool2d", &inputs[0])?;
        Ok(vec![TensorInfo::new(DType::F32, [d[0], d[1], d[4], d[5]])])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let d = self.dims("adaptive_avg_pool2d", &inputs[0].info())?;
        let x = inputs[0].as_f32()?;
        let mut y = Vec::with_capacity(d[0] * d[1] * d[4] * d[5]);
        for plane in 0..d[0] * d[1] {
            let base = plane * d[2] * d[3];
            for oy in 0..d[4] {
                let (y0, y1) = adaptive_window(oy, d[2], d[4]);
                for ox in 0..d[5] {
                    let (x0, x1) = adaptive_window(ox, d[3], d[5]);
                    let mut s = 0.0f32;
                    for iy in y0..y1 {
                        for ix in x0..x1 {
                            s += x[base + iy * d[3] + ix];
                        }
                    }
                    y.push(s / ((y1 - y0) * (x1 - x0)) as f32);
                }
            }
        }
        Ok(vec![Tensor::from_f32([d[0], d[1], d[4], d[5]], y)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let d = self.dims("adaptive_avg_pool2d", &cx.inputs[0])?;
        self.check_budget("adaptive_avg_pool2d", &d)?;
        Ok(vec![
            Dispatch::new("adaptive_pool", "adaptive_avg_pool2d")
                .uniforms(Self::params(&d)?)
                .read(Slot::In(0))
                .write(Slot::Out(0))
                .groups(plane_grid(cx, d[0] * d[1], d[4], d[5])?),
        ])
    }
    fn flops(&self, inputs: &[TensorInfo]) -> f64 {
        inputs[0].shape.numel() as f64
    }
    fn backward(
        &self,
        g: &mut Graph,
        inputs: &[ValueId],
        _outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        let Some(dy) = d[0] else { return Ok(vec![None]) };
        Ok(vec![Some(g.apply1(Arc::new(AdaptiveAvgPoolBackward { pool: *self }), &[inputs[0], dy])?)])
    }
}

/// The backward of adaptive_avg_pool2d: inputs (x (for its shape), dy).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AdaptiveAvgPoolBackward {
    pub pool: AdaptiveAvgPool2d,
}

impl Op for AdaptiveAvgPoolBackward {
    fn name(&self) -> &'static str {
        "adaptive_avg_pool2d_backward"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("adaptive_avg_pool2d_backward", inputs, 2, 2)?;
        let d = self.pool.dims("adaptive_avg_pool2d_backward", &inputs[0])?;
        if inputs[1].dtype != DType::F32 || inputs[1].shape.dims() != [d[0], d[1], d[4], d[5]] {
            return Err(shape_err!(
                "adaptive_avg_pool2d_backward: dy is {}, expected f32[{}, {}, {}, {}]",
                inputs[1],
                d[0],
                d[1],
                d[4],
                d[5]
            ));
        }
        Ok(vec![inputs[0].clone()])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let d = self.pool.dims("adaptive_avg_pool2d_backward", &inputs[0].info())?;
        let dy = inputs[1].as_f32()?;
        let mut dx = vec![0f32; d[0] * d[1] * d[2] * d[3]];
        // Gathered per input pixel in ascending window order, as the kernel does, so both round alike.
        for plane in 0..d[0] * d[1] {
            for iy in 0..d[2] {
                for ix in 0..d[3] {
                    let mut s = 0.0f32;
                    for oy in (iy * d[4]) / d[2]..d[4] {
                        let (y0, y1) = adaptive_window(oy, d[2], d[4]);
                        if y0 > iy {
                            break;
                        }
                        if iy >= y1 {
                            continue;
                        }
                        for ox in (ix * d[5]) / d[3]..d[5] {
                            let (x0, x1) = adaptive_window(ox, d[3], d[5]);
                            if x0 > ix {
                                break;
                            }
                            if ix < x1 {
                                s += dy[(plane * d[4] + oy) * d[5] + ox] / ((y1 - y0) * (x1 - x0)) as f32;
                            }
                        }
                    }
                    dx[(plane * d[2] + iy) * d[3] + ix] = s;
                }
            }
        }
        Ok(vec![Tensor::from_f32(inputs[0].shape().clone(), dx)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let d = self.pool.dims("adaptive_avg_pool2d_backward", &cx.inputs[0])?;
        // A pixel lies in at most ceil(Ho / H) + 1 windows per axis.
        let (rows, cols) = (d[4].div_ceil(d[2]) + 1, d[5].div_ceil(d[3]) + 1);
        if rows * (cols + 1) > LOOP_BUDGET {
            return Err(Error::Limit(format!(
                "adaptive_avg_pool2d_backward: {}x{} -> {}x{} overlaps windows beyond the kernels' loop budget",
                d[2], d[3], d[4], d[5]
            )));
        }
        Ok(vec![
            Dispatch::new("adaptive_pool", "adaptive_avg_pool2d_backward")
                .uniforms(AdaptiveAvgPool2d::params(&d)?)
                .read(Slot::In(1))
                .write(Slot::Out(0))
                .groups(plane_grid(cx, d[0] * d[1], d[2], d[3])?),
        ])
    }
}

impl Graph {
    /// PyTorch's adaptive_avg_pool2d: [N, C, H, W] -> [N, C, out_h, out_w].
    pub fn adaptive_avg_pool2d(&mut self, x: ValueId, out_h: usize, out_w: usize) -> Result<ValueId> {
        self.apply1(Arc::new(AdaptiveAvgPool2d { out: [out_h, out_w] }), &[x])
    }
}

fn out_attr(a: &Attrs) -> Result<[usize; 2]> {
    let v = a.ints("out", &[])?;
    let v: Vec<usize> = v
        .into_iter()
        .map(|x| usize::try_from(x).map_err(|_| Error::Attr("out must be positive".into())))
        .collect::<Result<_>>()?;
    match v.as_slice() {
        [s] => Ok([*s, *s]),
        [h, w] => Ok([*h, *w]),
        _ => Err(Error::Attr("attribute 'out' (one or two sizes) is required".into())),
    }
}

pub fn specs() -> Vec<OpSpec> {
    vec![
        OpSpec {
            name: "adaptive_avg_pool2d",
            summary: "mean over torch's adaptive windows, NCHW: any H x W -> out",
            inputs: &["x"],
            outputs: &["y"],
            attrs: &[AttrSpec { name: "out", doc: "pair (required): out_h, out_w" }],
            build: |a: &Attrs| -> Result<OpRef> { Ok(Arc::new(AdaptiveAvgPool2d { out: out_attr(a)? })) },
        },
        OpSpec {
            name: "adaptive_avg_pool2d_backward",
            summary: "backward of adaptive_avg_pool2d from x, dy",
            inputs: &["x", "dy"],
            outputs: &["dx"],
            attrs: &[AttrSpec { name: "out", doc: "pair (required): out_h, out_w" }],
            build: |a: &Attrs| -> Result<OpRef> {
                Ok(Arc::new(AdaptiveAvgPoolBackward { pool: AdaptiveAvgPool2d { out: out_attr(a)? } }))
            },
        },
    ]
}

pub fn samples() -> Vec<Sample> {
    let mut v = Vec::new();
    // Dividing, overlapping (7 -> 3, 10 -> 6), global, upsampling (2 -> 5) and PSPNet's bins on a 15 x 20 map.
    let cases: [([usize; 4], [usize; 2]); 7] = [
        ([1, 1, 4, 4], [2, 2]),
        ([2, 3, 7, 10], [3, 6]),
        ([1, 4, 9, 9], [1, 1]),
        ([1, 2, 2, 3], [5, 4]),
        ([1, 8, 15, 20], [6, 6]),
        ([1, 8, 15, 20], [3, 3]),
        ([3, 1, 1, 1], [2, 1]),
    ];
    for (k, (s, out)) in cases.into_iter().enumerate() {
        let seed = 1900 + 10 * k as u64;
        let x = normal(s, seed);
        let pool = AdaptiveAvgPool2d { out };
        v.push(Sample {
            name: format!("adaptive_avg_pool2d {s:?} -> {out:?}"),
            op: Arc::new(pool),
            inputs: vec![x.clone()],
            tol: Tol::new(1e-6, 1e-5),
            edge_case: false,
        });
        v.push(Sample {
            name: format!("adaptive_avg_pool2d_backward {s:?} -> {out:?}"),
            op: Arc::new(AdaptiveAvgPoolBackward { pool }),
            inputs: vec![x, normal([s[0], s[1], out[0], out[1]], seed + 1)],
            tol: Tol::new(1e-6, 1e-5),
            edge_case: false,
        });
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_follow_torch_and_cover_every_pixel() {
        // torch: adaptive_avg_pool2d over 7 rows into 3 -> rows 0..3, 2..5, 4..7.
        assert_eq!((0..3).map(|o| adaptive_window(o, 7, 3)).collect::<Vec<_>>(), vec![(0, 3), (2, 5), (4, 7)]);
        assert_eq!(
            (0..5).map(|o| adaptive_window(o, 2, 5)).collect::<Vec<_>>(),
            vec![(0, 1), (0, 1), (0, 2), (1, 2), (1, 2)]
        );
        for (n, m) in [(15, 6), (20, 3), (1, 4), (9, 9)] {
            let w: Vec<_> = (0..m).map(|o| adaptive_window(o, n, m)).collect();
            assert!(w.iter().all(|&(a, b)| a < b && b <= n) && w[0].0 == 0 && w[m - 1].1 == n);
            assert!(w.windows(2).all(|p| p[1].0 <= p[0].1), "no gaps: {w:?}");
        }
    }
}
