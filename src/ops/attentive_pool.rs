//! attentive_pool: RandLA-Net's attentive pooling (Hu et al. 2020), the
//! neighbour aggregation of SyMFM6D's point encoder (dissertation sec. 4.5.2).
//! Features and scores are f32 [B, C, N, K] (K neighbours of N points; the
//! scores are a learned 1x1 convolution of the features, computed outside the
//! op); the output is [B, C, N, 1]:
//! out[b, c, n] = sum_k softmax_k(scores[b, c, n, :]) features[b, c, n, k],
//! the softmax over the K neighbours, per channel. One kernel instead of
//! softmax, mul and sum: one dispatch, not three, and no [B, C, N, K]
//! intermediates (1 x 64 x 3072 x 16 on llvmpipe: 12-16 ms against 128 ms
//! for the three ops). Rows are read as scalars, as vec4s when K is a
//! multiple of 4, and held in registers when K = 16 (RandLA-Net's
//! neighbours; 1.5x the vec4 loop). Backward (w the softmax weights, g = dy):
//! d features_k = w_k g and d scores_k = w_k g (f_k - out), one kernel for
//! both (`attentive_pool_backward`). Kernels: shaders/attentive_pool.wgsl.
//!
//! Pinned: the weights are the softmax op's, max-subtracted,
//! w_k = exp(s_k - max) / sum_j exp(s_j - max); the output divides once,
//! out = sum_k exp(s_k - max) f_k / sum_j exp(s_j - max). A score row with a
//! NaN or a +inf, or with every score -inf, gives NaN (as softmax gives NaN
//! weights there), and so do its gradients. Features are not filtered: a NaN
//! or infinite feature makes its output NaN or infinite, and one with weight 0
//! (score -inf) gives NaN (0 x inf), as softmax(scores, 3) * features summed
//! over axis 3 would. K = 0 is refused; K above a third of the loop budget
//! (16666) is refused on the GPU (each kernel walks a row up to three times).

use super::kernel::{LOOP_BUDGET, u32_of};
use super::testdata::{normal, uniform};
use super::uniforms::AttentivePoolParams;
use super::{Dispatch, EncodeCtx, Op, OpRef, OpSpec, Sample, Slot, Tol, expect_inputs};
use crate::graph::{Graph, ValueId};
use crate::tensor::{DType, Tensor, TensorInfo};
use crate::{Error, Result, shape_err};
use std::sync::Arc;

/// Lanes per workgroup of both kernels (shaders/attentive_pool.wgsl: WG).
const WG: u32 = 64;

/// Longest neighbour row the kernels take: each walks a row up to three times.
pub const MAX_NEIGHBOURS: usize = LOOP_BUDGET / 3;

/// (rows = B C N, K) of features and scores that agree, or an error naming both.
fn rows(op: &str, f: &TensorInfo, s: &TensorInfo) -> Result<(usize, usize)> {
    if f.dtype != DType::F32 || f.shape.rank() != 4 {
        return Err(shape_err!("{op}: features are {f}, expected f32 [B, C, N, K]"));
    }
    if s != f {
        return Err(shape_err!("{op}: scores are {s}, expected the features' {f}"));
    }
    let k = f.shape.dims()[3];
    if k == 0 {
        return Err(shape_err!("{op}: features {} have no neighbours (K = 0) to pool", f.shape));
    }
    Ok((f.shape.numel() / k, k))
}

/// The pooled shape [B, C, N, 1].
fn pooled(f: &TensorInfo) -> TensorInfo {
    let d = f.shape.dims();
    TensorInfo::new(DType::F32, [d[0], d[1], d[2], 1])
}

/// How a kernel reads its rows: K scalars, K / 4 vec4s, or (K = 16) four vec4s held in registers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Rows {
    Scalar,
    Vec4,
    Sixteen,
}

impl Rows {
    fn of(k: usize) -> Rows {
        match k {
            16 => Rows::Sixteen,
            k if k.is_multiple_of(4) => Rows::Vec4,
            _ => Rows::Scalar,
        }
    }
    /// The entry point of the forward (`backward` false) or backward kernel.
    fn entry(self, backward: bool) -> &'static str {
        match (self, backward) {
            (Rows::Scalar, false) => "attentive_pool",
            (Rows::Vec4, false) => "attentive_pool4",
            (Rows::Sixteen, false) => "attentive_pool16",
            (Rows::Scalar, true) => "attentive_pool_backward",
            (Rows::Vec4, true) => "attentive_pool_backward4",
            (Rows::Sixteen, true) => "attentive_pool_backward16",
        }
    }
}

/// The uniforms and the kernel's row variant, after the budget check.
fn params(op: &str, rows: usize, k: usize) -> Result<(AttentivePoolParams, Rows)> {
    if k > MAX_NEIGHBOURS {
        return Err(Error::Limit(format!(
            "{op}: rows of K = {k} neighbours exceed the kernels' {MAX_NEIGHBOURS} (a third of the loop budget); \
                pool fewer neighbours"
        )));
    }
    u32_of(rows * k, "elements")?;
    Ok((AttentivePoolParams { rows: u32_of(rows, "rows")?, k: k as u32, _p0: 0, _p1: 0 }, Rows::of(k)))
}

/// One row's max-subtracted exponentials' sum and the weighted feature sum, in f64.
fn row_sums(f: &[f32], s: &[f32]) -> (f64, f64, f64) {
    let m = s.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let nan = s.iter().any(|v| v.is_nan()) || m == f32::INFINITY || m == f32::NEG_INFINITY;
    let m = if nan { f64::NAN } else { m as f64 };
    let (mut sum, mut acc) = (0.0f64, 0.0f64);
    for (&fk, &sk) in f.iter().zip(s) {
        let e = (sk as f64 - m).exp();
        sum += e;
        acc += e * fk as f64;
    }
    (m, sum, acc)
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AttentivePool;

impl Op for AttentivePool {
    fn name(&self) -> &'static str {
        "attentive_pool"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("attentive_pool", inputs, 2, 2)?;
        rows("attentive_pool", &inputs[0], &inputs[1])?;
        Ok(vec![pooled(&inputs[0])])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (n_rows, k) = rows("attentive_pool", &inputs[0].info(), &inputs[1].info())?;
        let (f, s) = (inputs[0].as_f32()?, inputs[1].as_f32()?);
        let y = (0..n_rows)
            .map(|r| {
                let (_, sum, acc) = row_sums(&f[r * k..(r + 1) * k], &s[r * k..(r + 1) * k]);
                (acc / sum) as f32
            })
            .collect();
        Ok(vec![Tensor::from_f32(pooled(&inputs[0].info()).shape, y)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let (n_rows, k) = rows("attentive_pool", &cx.inputs[0], &cx.inputs[1])?;
        let (p, variant) = params("attentive_pool", n_rows, k)?;
        Ok(vec![
            Dispatch::new("attentive_pool", variant.entry(false))
                .uniforms(p)
                .read(Slot::In(0))
                .read(Slot::In(1))
                .write(Slot::Out(0))
                .groups(cx.grid(n_rows, WG)),
        ])
    }
    fn flops(&self, inputs: &[TensorInfo]) -> f64 {
        // Per element: max, subtract, exp (counted as one), sum, multiply-add.
        6.0 * inputs[0].shape.numel() as f64
    }
    fn backward(
        &self,
        g: &mut Graph,
        inputs: &[ValueId],
        _outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        let Some(dy) = d[0] else { return Ok(vec![None, None]) };
        let grads = g.apply(Arc::new(AttentivePoolBackward), &[inputs[0], inputs[1], dy])?;
        Ok(vec![Some(grads[0]), Some(grads[1])])
    }
}

/// The backward of attentive_pool: inputs (features, scores, dy [B, C, N, 1]);
/// outputs (d features, d scores). It recomputes the weights and the pooled
/// value from the inputs rather than keeping the forward's output alive.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AttentivePoolBackward;

impl Op for AttentivePoolBackward {
    fn name(&self) -> &'static str {
        "attentive_pool_backward"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("attentive_pool_backward", inputs, 3, 3)?;
        rows("attentive_pool_backward", &inputs[0], &inputs[1])?;
        let want = pooled(&inputs[0]);
        if inputs[2] != want {
            return Err(shape_err!("attentive_pool_backward: dy is {}, expected {want}", inputs[2]));
        }
        Ok(vec![inputs[0].clone(), inputs[0].clone()])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (n_rows, k) = rows("attentive_pool_backward", &inputs[0].info(), &inputs[1].info())?;
        let (f, s, dy) = (inputs[0].as_f32()?, inputs[1].as_f32()?, inputs[2].as_f32()?);
        let (mut df, mut ds) = (vec![0f32; f.len()], vec![0f32; f.len()]);
        for r in 0..n_rows {
            let at = r * k..(r + 1) * k;
            let (m, sum, acc) = row_sums(&f[at.clone()], &s[at.clone()]);
            let (y, g) = (acc / sum, dy[r] as f64);
            for i in at {
                let wg = (s[i] as f64 - m).exp() / sum * g;
                df[i] = wg as f32;
                ds[i] = (wg * (f[i] as f64 - y)) as f32;
            }
        }
        let shape = inputs[0].shape().clone();
        Ok(vec![Tensor::from_f32(shape.clone(), df)?, Tensor::from_f32(shape, ds)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let (n_rows, k) = rows("attentive_pool_backward", &cx.inputs[0], &cx.inputs[1])?;
        let (p, variant) = params("attentive_pool_backward", n_rows, k)?;
        Ok(vec![
            Dispatch::new("attentive_pool", variant.entry(true))
                .uniforms(p)
                .read(Slot::In(0))
                .read(Slot::In(1))
                .read(Slot::In(2))
                .write(Slot::Out(0))
                .write(Slot::Out(1))
                .groups(cx.grid(n_rows, WG)),
        ])
    }
    fn flops(&self, inputs: &[TensorInfo]) -> f64 {
        10.0 * inputs[0].shape.numel() as f64
    }
}

impl Graph {
    /// RandLA-Net's attentive pooling: features and scores [B, C, N, K] -> [B, C, N, 1], the
    /// features summed with the softmax of the scores over the K neighbours as weights.
    pub fn attentive_pool(&mut self, features: ValueId, scores: ValueId) -> Result<ValueId> {
        self.apply1(Arc::new(AttentivePool), &[features, scores])
    }
}

pub fn specs() -> Vec<OpSpec> {
    vec![
        OpSpec {
            name: "attentive_pool",
            summary: "sum over K of softmax_K(scores) * features, [B, C, N, K] -> [B, C, N, 1] (RandLA-Net)",
            inputs: &["features", "scores"],
            outputs: &["y"],
            attrs: &[],
            build: |_| -> Result<OpRef> { Ok(Arc::new(AttentivePool)) },
        },
        OpSpec {
            name: "attentive_pool_backward",
            summary: "backward of attentive_pool from features, scores, dy",
            inputs: &["features", "scores", "dy"],
            outputs: &["d_features", "d_scores"],
            attrs: &[],
            build: |_| -> Result<OpRef> { Ok(Arc::new(AttentivePoolBackward)) },
        },
    ]
}

/// A [2, 3] x K score block: rows with a NaN, a +inf, all -inf, one -inf among finite ones, and huge logits.
fn edge_scores(k: usize) -> Tensor {
    let mut s = uniform([1, 2, 3, k], -3.0, 3.0, 2150).as_f32().expect("f32").to_vec();
    s[0] = f32::NAN;
    s[k] = f32::INFINITY;
    s[2 * k..3 * k].fill(f32::NEG_INFINITY);
    s[3 * k + 1] = f32::NEG_INFINITY;
    for (i, v) in s[4 * k..5 * k].iter_mut().enumerate() {
        *v = if i % 2 == 0 { 1e4 } else { -1e4 };
    }
    Tensor::from_f32([1, 2, 3, k], s).expect("numel matches")
}

pub fn samples() -> Vec<Sample> {
    let mut v = Vec::new();
    // K = 16 (its own kernels), 32 and 4 (vec4 rows), odd and prime K, K = 1, rows not a multiple of the
    // workgroup, a long row, no points.
    let cases: [[usize; 4]; 8] = [
        [1, 4, 37, 16],
        [2, 3, 5, 32],
        [1, 5, 13, 7],
        [2, 2, 3, 1],
        [1, 1, 1, 4],
        [1, 64, 33, 16],
        [1, 2, 3, 1000],
        [1, 3, 0, 16],
    ];
    let tol = Tol::new(2e-6, 1e-5);
    for (i, s) in cases.into_iter().enumerate() {
        let seed = 2100 + 10 * i as u64;
        let (f, sc) = (normal(s, seed), normal(s, seed + 1));
        v.push(Sample {
            name: format!("attentive_pool {s:?}"),
            op: Arc::new(AttentivePool),
            inputs: vec![f.clone(), sc.clone()],
            tol,
            edge_case: false,
        });
        v.push(Sample {
            name: format!("attentive_pool_backward {s:?}"),
            op: Arc::new(AttentivePoolBackward),
            inputs: vec![f, sc, normal([s[0], s[1], s[2], 1], seed + 2)],
            tol,
            edge_case: false,
        });
    }
    // Scores far apart (one neighbour takes all the weight), and the NaN / infinity rows.
    for k in [16, 8, 5] {
        for (what, sc) in [("wide logits", uniform([1, 2, 3, k], -100.0, 100.0, 2190)), ("edge rows", edge_scores(k))] {
            let f = normal([1, 2, 3, k], 2191);
            v.push(Sample {
                name: format!("attentive_pool {what} K={k}"),
                op: Arc::new(AttentivePool),
                inputs: vec![f.clone(), sc.clone()],
                tol,
                edge_case: true,
            });
            v.push(Sample {
                name: format!("attentive_pool_backward {what} K={k}"),
                op: Arc::new(AttentivePoolBackward),
                inputs: vec![f, sc, normal([1, 2, 3, 1], 2192)],
                tol,
                edge_case: true,
            });
        }
    }
    v
}
