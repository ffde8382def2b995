//! Optimizer updates as in-place GPU kernels (shaders/optim.wgsl): SGD with
//! momentum/dampening/Nesterov, Adam (L2 or decoupled AdamW weight decay) and
//! AdaMax, each with weight decay, following torch.optim's formulas; and the
//! step counter. Inputs: (param, grad, state..., step u32[1], bias f32[2] =
//! Adam's bias corrections (1 - beta1^t, 1 - beta2^t), hyper f32[2] =
//! [learning rate, gradient scale]); outputs: the new param and states,
//! written into the input buffers (`Op::inplace`). `step_increment` advances
//! the counter and produces `bias` once per step. The host side that wires
//! these into a training step is src/train/optimizer.rs.

use super::kernel::{LOOP_BUDGET, u32_of};
use super::testdata::{normal, uniform};
use super::uniforms::OptimParams;
use super::{AttrSpec, Attrs, Dispatch, EncodeCtx, Op, OpRef, OpSpec, Sample, Slot, Tol, expect_inputs};
use crate::tensor::{DType, Tensor, TensorInfo};
use crate::{Error, Result, shape_err};
use std::sync::Arc;

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Rule {
    /// torch.optim.SGD.
    Sgd { momentum: f32, dampening: f32, nesterov: bool },
    /// torch.optim.Adam (decoupled = false) or AdamW (decoupled = true).
    Adam { beta1: f32, beta2: f32, eps: f32, decoupled: bool },
    /// torch.optim.Adamax.
    Adamax { beta1: f32, beta2: f32, eps: f32 },
}

impl Rule {
    /// Optimizer state tensors per parameter (their name suffixes).
    pub fn state_names(&self) -> &'static [&'static str] {
        match self {
            Rule::Sgd { momentum, .. } if *momentum == 0.0 => &[],
            Rule::Sgd { .. } => &["momentum_buffer"],
            Rule::Adam { .. } => &["exp_avg", "exp_avg_sq"],
            Rule::Adamax { .. } => &["exp_avg", "exp_inf"],
        }
    }
}

/// One update of `members` parameter tensors. Inputs: the params, their
/// grads, then each state kind's tensors (one per param), then step, bias
/// and hyper; outputs: the new params, then the new states, in the same
/// order. With more than one member the params, the grads and each state
/// kind are packed (`Op::packed_inputs`) and one dispatch updates them all.
#[derive(Clone, Debug)]
pub struct Update {
    pub rule: Rule,
    pub weight_decay: f32,
    pub members: usize,
}

impl Update {
    /// One parameter tensor.
    pub fn single(rule: Rule, weight_decay: f32) -> Update {
        Update { rule, weight_decay, members: 1 }
    }

    fn n_states(&self) -> usize {
        self.rule.state_names().len()
    }

    /// Input index of member `m`'s param (0), grad (1) or state s (2 + s).
    fn input(&self, role: usize, m: usize) -> usize {
        role * self.members + m
    }

    /// Index of step (then bias, hyper) among the inputs.
    fn tail(&self) -> usize {
        (2 + self.n_states()) * self.members
    }

    /// The reference update of every element: returns (param, states).
    #[allow(clippy::too_many_arguments)]
    fn reference(
        &self,
        w: &[f32],
        g: &[f32],
        states: &[&[f32]],
        t: u32,
        bias: &[f32],
        lr: f32,
        scale: f32,
    ) -> (Vec<f32>, Vec<Vec<f32>>) {
        let wd = self.weight_decay;
        let n = w.len();
        let mut p = w.to_vec();
        let mut s: Vec<Vec<f32>> = states.iter().map(|v| v.to_vec()).collect();
        for i in 0..n {
            match self.rule {
                Rule::Adam { beta1, beta2, eps, decoupled } => {
                    let (mut wi, mut gi) = (w[i], g[i] * scale);
                    if decoupled {
                        wi *= 1.0 - lr * wd;
                    } else {
                        gi += wd * wi;
                    }
                    let m = beta1 * s[0][i] + (1.0 - beta1) * gi;
                    let v = beta2 * s[1][i] + (1.0 - beta2) * gi * gi;
                    let (bc1, bc2) = (bias[0], bias[1]);
                    let denom = v.sqrt() / bc2.sqrt() + eps;
                    s[0][i] = m;
                    s[1][i] = v;
                    p[i] = wi - (lr / bc1) * (m / denom);
                }
                Rule::Adamax { beta1, beta2, eps } => {
                    let gi = g[i] * scale + wd * w[i];
                    let m = beta1 * s[0][i] + (1.0 - beta1) * gi;
                    let u = (beta2 * s[1][i]).max(gi.abs() + eps);
                    s[0][i] = m;
                    s[1][i] = u;
                    p[i] = w[i] - (lr / bias[0]) * (m / u);
                }
                Rule::Sgd { momentum, dampening, nesterov } => {
                    let mut gi = g[i] * scale + wd * w[i];
                    if momentum != 0.0 {
                        let buf = if t > 1 { momentum * s[0][i] + (1.0 - dampening) * gi } else { gi };
                        s[0][i] = buf;
                        gi = if nesterov { gi + momentum * buf } else { buf };
                    }
                    p[i] = w[i] - lr * gi;
                }
            }
        }
        (p, s)
    }
}

impl Op for Update {
    fn name(&self) -> &'static str {
        match self.rule {
            Rule::Sgd { .. } => "sgd_update",
            Rule::Adam { .. } => "adam_update",
            Rule::Adamax { .. } => "adamax_update",
        }
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        let (k, m) = (self.n_states(), self.members);
        if m == 0 {
            return Err(shape_err!("{}: needs at least one parameter", self.name()));
        }
        expect_inputs(self.name(), inputs, self.tail() + 3, self.tail() + 3)?;
        for j in 0..m {
            let p = &inputs[j];
            if p.dtype != DType::F32 {
                return Err(shape_err!("{}: param {j} is {p}, expected f32", self.name()));
            }
            for role in 1..2 + k {
                let x = &inputs[self.input(role, j)];
                if x != p {
                    return Err(shape_err!(
                        "{}: input {} is {x} but param {j} is {p}",
                        self.name(),
                        self.input(role, j)
                    ));
                }
            }
        }
        let t = self.tail();
        let (step, bias, hyper) = (&inputs[t], &inputs[t + 1], &inputs[t + 2]);
        let f32x2 = |t: &TensorInfo| t.dtype == DType::F32 && t.numel() == 2;
        if step.dtype != DType::U32 || step.numel() != 1 || !f32x2(bias) || !f32x2(hyper) {
            return Err(shape_err!(
                "{}: step must be u32[1], bias f32[2] and hyper f32[2] (lr, grad scale), got {step}, {bias} and \
                    {hyper}",
                self.name()
            ));
        }
        let mut out = inputs[..m].to_vec();
        for s in 0..k {
            out.extend(inputs[self.input(2 + s, 0)..self.input(2 + s, 0) + m].iter().cloned());
        }
        Ok(out)
    }
    fn inplace(&self) -> Vec<(usize, usize)> {
        // Each param (output j = input j) and each state (output (1 + s) m + j = input (2 + s) m + j).
        let m = self.members;
        let params = (0..m).map(|j| (j, j));
        let states = (0..self.n_states()).flat_map(move |s| (0..m).map(move |j| ((1 + s) * m + j, (2 + s) * m + j)));
        params.chain(states).collect()
    }
    fn packed_inputs(&self) -> Vec<std::ops::Range<usize>> {
        if self.members == 1 {
            return Vec::new();
        }
        (0..2 + self.n_states()).map(|role| self.input(role, 0)..self.input(role, 0) + self.members).collect()
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (k, m) = (self.n_states(), self.members);
        let t = self.tail();
        let step = inputs[t].as_u32()?[0];
        let bias = inputs[t + 1].as_f32()?;
        let h = inputs[t + 2].as_f32()?;
        let mut params = Vec::with_capacity(m);
        let mut states: Vec<Vec<Tensor>> = vec![Vec::with_capacity(m); k];
        for j in 0..m {
            let (w, g) = (inputs[self.input(0, j)].as_f32()?, inputs[self.input(1, j)].as_f32()?);
            let st: Vec<&[f32]> = (0..k).map(|s| inputs[self.input(2 + s, j)].as_f32()).collect::<Result<_>>()?;
            let (p, s) = self.reference(w, g, &st, step, bias, h[0], h[1]);
            let shape = inputs[j].shape().clone();
            params.push(Tensor::from_f32(shape.clone(), p)?);
            for (kind, v) in s.into_iter().enumerate() {
                states[kind].push(Tensor::from_f32(shape.clone(), v)?);
            }
        }
        Ok(params.into_iter().chain(states.into_iter().flatten()).collect())
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let (k, m) = (self.n_states(), self.members);
        // One member: its own buffers. Several: the packs, updated as one flat
        // array (the zero gaps between members stay zero under every rule).
        let (n, param, grad, state): (usize, Slot, Slot, Box<dyn Fn(usize) -> Slot>) = if m == 1 {
            (cx.inputs[0].numel(), Slot::Out(0), Slot::In(1), Box::new(|s| Slot::Out(1 + s)))
        } else {
            let (_, bytes) = super::kernel::pack_layout(&cx.inputs[..m]);
            ((bytes / 4) as usize, Slot::Pack(0), Slot::Pack(1), Box::new(|s| Slot::Pack(2 + s)))
        };
        let (entry, b1, b2, eps, nesterov, decoupled) = match self.rule {
            Rule::Sgd { momentum, dampening, nesterov } => {
                (if k == 0 { "sgd_plain_update" } else { "sgd_update" }, momentum, dampening, 0.0, nesterov, false)
            }
            Rule::Adam { beta1, beta2, eps, decoupled } => ("adam_update", beta1, beta2, eps, false, decoupled),
            Rule::Adamax { beta1, beta2, eps } => ("adamax_update", beta1, beta2, eps, false, false),
        };
        let params = OptimParams {
            n: u32_of(n, "elements")?,
            nesterov: nesterov as u32,
            decoupled: decoupled as u32,
            _pad: 0,
            beta1: b1,
            beta2: b2,
            eps,
            weight_decay: self.weight_decay,
        };
        let t = self.tail();
        let mut d = Dispatch::new("optim", entry)
            .uniforms(params)
            .read(grad)
            .read(Slot::In(t))
            .read(Slot::In(t + 1))
            .read(Slot::In(t + 2))
            .write(param);
        for s in 0..k {
            d = d.write(state(s));
        }
        Ok(vec![d.groups(cx.grid(n, 256))])
    }
    fn flops(&self, inputs: &[TensorInfo]) -> f64 {
        10.0 * inputs[..self.members].iter().map(|i| i.numel()).sum::<usize>() as f64
    }
}

/// The sum of squares of every element of `members` f32 tensors, as f32[1]:
/// the squared global gradient norm that clipping needs. Several members are
/// packed and reduced together: a fixed-order tree per workgroup of
/// `SUM_SQUARES_CHUNK` elements, then one workgroup over the partial sums
/// (deterministic; no atomics).
#[derive(Clone, Debug)]
pub struct SumSquares {
    pub members: usize,
}

/// Elements one workgroup of the first pass sums (256 lanes x 16).
pub const SUM_SQUARES_CHUNK: usize = 4096;

impl SumSquares {
    fn elements(&self, inputs: &[TensorInfo]) -> usize {
        if self.members == 1 { inputs[0].numel() } else { (super::kernel::pack_layout(inputs).1 / 4) as usize }
    }
}

impl Op for SumSquares {
    fn name(&self) -> &'static str {
        "sum_squares"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("sum_squares", inputs, self.members.max(1), self.members.max(1))?;
        if let Some(x) = inputs.iter().find(|x| x.dtype != DType::F32) {
            return Err(shape_err!("sum_squares: inputs must be f32, got {x}"));
        }
        Ok(vec![TensorInfo::new(DType::F32, [1])])
    }
    fn packed_inputs(&self) -> Vec<std::ops::Range<usize>> {
        if self.members > 1 { std::iter::once(0..self.members).collect() } else { Vec::new() }
    }
    /// The partial sums of the first pass.
    fn scratch(&self, inputs: &[TensorInfo], _outputs: &[TensorInfo]) -> Vec<TensorInfo> {
        vec![TensorInfo::new(DType::F32, [self.elements(inputs).div_ceil(SUM_SQUARES_CHUNK).max(1)])]
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let mut acc = 0f64;
        for x in inputs {
            acc += x.as_f32()?.iter().map(|&v| v as f64 * v as f64).sum::<f64>();
        }
        Ok(vec![Tensor::from_f32([1], vec![acc as f32])?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let n = self.elements(cx.inputs);
        let parts = n.div_ceil(SUM_SQUARES_CHUNK).max(1);
        if parts > LOOP_BUDGET {
            return Err(shape_err!("sum_squares: {n} elements exceed {} x {SUM_SQUARES_CHUNK}", LOOP_BUDGET));
        }
        let x = if self.members == 1 { Slot::In(0) } else { Slot::Pack(0) };
        let p = |count: usize| -> Result<OptimParams> {
            Ok(OptimParams { n: u32_of(count, "elements")?, ..Default::default() })
        };
        Ok(vec![
            Dispatch::new("optim", "sum_squares_partial")
                .uniforms(p(n)?)
                .read(x)
                .write(Slot::Scratch(0))
                .groups(super::kernel::grid_1d(parts, 1, cx.caps.max_workgroups_per_dim)),
            Dispatch::new("optim", "sum_squares_final")
                .uniforms(p(parts)?)
                .read(Slot::Scratch(0))
                .write(Slot::Out(0))
                .groups([1, 1, 1]),
        ])
    }
    fn flops(&self, inputs: &[TensorInfo]) -> f64 {
        2.0 * inputs.iter().map(|i| i.numel()).sum::<usize>() as f64
    }
}

/// step += 1, in place (u32[1] state), and the new step's bias corrections
/// (1 - beta1^t, 1 - beta2^t) as a second output.
#[derive(Clone, Debug)]
pub struct StepIncrement {
    pub beta1: f32,
    pub beta2: f32,
}

/// 1 - beta^t, computed in f64.
pub fn bias_correction(beta: f32, t: u32) -> f32 {
    (1.0 - (beta as f64).powf(t as f64)) as f32
}

impl Op for StepIncrement {
    fn name(&self) -> &'static str {
        "step_increment"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("step_increment", inputs, 1, 1)?;
        if inputs[0].dtype != DType::U32 || inputs[0].numel() != 1 {
            return Err(shape_err!("step_increment: counter is {}, expected u32[1]", inputs[0]));
        }
        Ok(vec![inputs[0].clone(), TensorInfo::new(DType::F32, [2])])
    }
    fn inplace(&self) -> Vec<(usize, usize)> {
        vec![(0, 0)]
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let t = inputs[0].as_u32()?[0].wrapping_add(1);
        let bias = vec![bias_correction(self.beta1, t), bias_correction(self.beta2, t)];
        Ok(vec![Tensor::from_u32(inputs[0].shape().clone(), vec![t])?, Tensor::from_f32([2], bias)?])
    }
    fn encode(&self, _cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let params = OptimParams { n: 1, beta1: self.beta1, beta2: self.beta2, ..Default::default() };
        Ok(vec![
            Dispatch::new("optim", "step_increment")
                .uniforms(params)
                .write(Slot::Out(0))
                .write(Slot::Out(1))
                .groups([1, 1, 1]),
        ])
    }
}

fn rule_attrs(a: &Attrs, kind: &str) -> Result<Rule> {
    let f = |n: &str, d: f64| a.float(n, d).map(|v| v as f32);
    Ok(match kind {
        "sgd" => Rule::Sgd {
            momentum: f("momentum", 0.0)?,
            dampening: f("dampening", 0.0)?,
            nesterov: a.bool("nesterov", false)?,
        },
        "adam" => Rule::Adam {
            beta1: f("beta1", 0.9)?,
            beta2: f("beta2", 0.999)?,
            eps: f("eps", 1e-8)?,
            decoupled: a.bool("decoupled", false)?,
        },
        _ => Rule::Adamax { beta1: f("beta1", 0.9)?, beta2: f("beta2", 0.999)?, eps: f("eps", 1e-8)? },
    })
}

pub fn specs() -> Vec<OpSpec> {
    const COMMON: &str = "inputs then step u32[1], hyper f32[2] = (lr, grad scale); updated in place";
    let _ = COMMON;
    vec![
        OpSpec {
            name: "sgd_update",
            summary: "SGD step (torch.optim.SGD), in place",
            inputs: &["param", "grad", "momentum_buffer", "step", "bias", "hyper"],
            outputs: &["param", "momentum_buffer"],
            attrs: &[
                AttrSpec {
                    name: "momentum",
                    doc: "number = 0 (must be > 0: with 0 there is no buffer, use the graph API)",
                },
                AttrSpec { name: "dampening", doc: "number = 0" },
                AttrSpec { name: "nesterov", doc: "bool = false" },
                AttrSpec { name: "weight_decay", doc: "number = 0" },
            ],
            build: |a: &Attrs| -> Result<OpRef> {
                let rule = rule_attrs(a, "sgd")?;
                if rule.state_names().is_empty() {
                    return Err(Error::Attr(
                        "sgd_update: the CLI form needs momentum > 0 (it takes a momentum buffer)".into(),
                    ));
                }
                Ok(Arc::new(Update::single(rule, a.float("weight_decay", 0.0)? as f32)))
            },
        },
        OpSpec {
            name: "adam_update",
            summary: "Adam / AdamW step (torch.optim.Adam, AdamW), in place",
            inputs: &["param", "grad", "exp_avg", "exp_avg_sq", "step", "bias", "hyper"],
            outputs: &["param", "exp_avg", "exp_avg_sq"],
            attrs: &[
                AttrSpec { name: "beta1", doc: "number = 0.9" },
                AttrSpec { name: "beta2", doc: "number = 0.999" },
                AttrSpec { name: "eps", doc: "number = 1e-8" },
                AttrSpec { name: "weight_decay", doc: "number = 0" },
                AttrSpec { name: "decoupled", doc: "bool = false (true: AdamW)" },
            ],
            build: |a: &Attrs| -> Result<OpRef> {
                Ok(Arc::new(Update::single(rule_attrs(a, "adam")?, a.float("weight_decay", 0.0)? as f32)))
            },
        },
        OpSpec {
            name: "adamax_update",
            summary: "AdaMax step (torch.optim.Adamax), in place",
            inputs: &["param", "grad", "exp_avg", "exp_inf", "step", "bias", "hyper"],
            outputs: &["param", "exp_avg", "exp_inf"],
            attrs: &[
                AttrSpec { name: "beta1", doc: "number = 0.9" },
                AttrSpec { name: "beta2", doc: "number = 0.999" },
                AttrSpec { name: "eps", doc: "number = 1e-8" },
                AttrSpec { name: "weight_decay", doc: "number = 0" },
            ],
            build: |a: &Attrs| -> Result<OpRef> {
                Ok(Arc::new(Update::single(rule_attrs(a, "adamax")?, a.float("weight_decay", 0.0)? as f32)))
            },
        },
        OpSpec {
            name: "step_increment",
            summary: "counter += 1 in place (u32[1]); also (1 - beta1^t, 1 - beta2^t)",
            inputs: &["counter"],
            outputs: &["counter", "bias"],
            attrs: &[
                AttrSpec { name: "beta1", doc: "number = 0.9" },
                AttrSpec { name: "beta2", doc: "number = 0.999" },
            ],
            build: |a: &Attrs| -> Result<OpRef> {
                Ok(Arc::new(StepIncrement {
                    beta1: a.float("beta1", 0.9)? as f32,
                    beta2: a.float("beta2", 0.999)? as f32,
                }))
            },
        },
    ]
}

pub fn samples() -> Vec<Sample> {
    let mut v = Vec::new();
    let rules = [
        (Rule::Sgd { momentum: 0.0, dampening: 0.0, nesterov: false }, 0.0),
        (Rule::Sgd { momentum: 0.9, dampening: 0.1, nesterov: false }, 1e-4),
        (Rule::Sgd { momentum: 0.9, dampening: 0.0, nesterov: true }, 0.0),
        (Rule::Adam { beta1: 0.9, beta2: 0.999, eps: 1e-8, decoupled: false }, 0.01),
        (Rule::Adam { beta1: 0.8, beta2: 0.99, eps: 1e-6, decoupled: true }, 0.05),
        (Rule::Adamax { beta1: 0.9, beta2: 0.999, eps: 1e-8 }, 1e-3),
    ];
    for (k, &(rule, wd)) in rules.iter().enumerate() {
        let op = Update::single(rule, wd);
        for (shape, step) in [(vec![7usize], 1u32), (vec![33, 65], 5), (vec![100_003], 1000)] {
            let mut inputs = vec![normal(shape.clone(), 700 + k as u64), normal(shape.clone(), 710 + k as u64)];
            for (s, name) in rule.state_names().iter().enumerate() {
                // Second moments and infinity norms are non-negative.
                let t = if *name == "momentum_buffer" || *name == "exp_avg" {
                    normal(shape.clone(), 720 + s as u64)
                } else {
                    uniform(shape.clone(), 0.0, 2.0, 730 + s as u64)
                };
                inputs.push(t);
            }
            inputs.push(Tensor::from_u32([1], vec![step]).expect("1"));
            let (b1, b2) = match rule {
                Rule::Adam { beta1, beta2, .. } | Rule::Adamax { beta1, beta2, .. } => (beta1, beta2),
                Rule::Sgd { .. } => (0.0, 0.0),
            };
            inputs.push(Tensor::from_f32([2], vec![bias_correction(b1, step), bias_correction(b2, step)]).expect("2"));
            inputs.push(Tensor::from_f32([2], vec![1e-2, 0.5]).expect("2"));
            // WGSL's sqrt and division may be a few ulp off; an Adam step divides by a small sqrt(v).
            v.push(Sample {
                name: format!("{} {rule:?} wd={wd} {shape:?} step={step}", op.name()),
                op: Arc::new(op.clone()),
                inputs,
                tol: Tol::new(2e-6, 1e-5),
                edge_case: false,
            });
        }
    }
    // Several parameters in one packed update (one dispatch over the packs).
    for (k, (rule, wd)) in rules.into_iter().enumerate() {
        let shapes: [&[usize]; 4] = [&[7], &[33, 65], &[1], &[0]];
        let op = Update { rule, weight_decay: wd, members: shapes.len() };
        let mut inputs: Vec<Tensor> = shapes.iter().enumerate().map(|(j, s)| normal(*s, 800 + j as u64)).collect();
        inputs.extend(shapes.iter().enumerate().map(|(j, s)| normal(*s, 810 + j as u64)));
        for name in rule.state_names() {
            for (j, s) in shapes.iter().enumerate() {
                inputs.push(if *name == "momentum_buffer" || *name == "exp_avg" {
                    normal(*s, 820 + j as u64)
                } else {
                    uniform(*s, 0.0, 2.0, 830 + j as u64)
                });
            }
        }
        let (b1, b2) = match rule {
            Rule::Adam { beta1, beta2, .. } | Rule::Adamax { beta1, beta2, .. } => (beta1, beta2),
            Rule::Sgd { .. } => (0.0, 0.0),
        };
        inputs.push(Tensor::from_u32([1], vec![3]).expect("1"));
        inputs.push(Tensor::from_f32([2], vec![bias_correction(b1, 3), bias_correction(b2, 3)]).expect("2"));
        inputs.push(Tensor::from_f32([2], vec![1e-2, 0.5]).expect("2"));
        v.push(Sample {
            name: format!("{} packed x{} #{k}", op.name(), shapes.len()),
            op: Arc::new(op),
            inputs,
            tol: Tol::new(2e-6, 1e-5),
            edge_case: false,
        });
    }
    // Sums of squares: one tensor, several packed (gaps and an empty member), many workgroups.
    let cases: [&[&[usize]]; 4] =
        [&[&[5]], &[&[100_003]], &[&[7], &[0], &[33, 65], &[1]], &[&[4096], &[4097], &[3, 3, 3]]];
    for (k, shapes) in cases.iter().enumerate() {
        let inputs: Vec<Tensor> =
            shapes.iter().enumerate().map(|(j, s)| normal(*s, 900 + 10 * k as u64 + j as u64)).collect();
        v.push(Sample {
            name: format!("sum_squares {shapes:?}"),
            op: Arc::new(SumSquares { members: shapes.len() }),
            inputs,
            tol: Tol::new(0.0, 2e-6),
            edge_case: false,
        });
    }
    for t in [0u32, 41, 999, 100_000] {
        v.push(Sample {
            name: format!("step_increment from {t}"),
            op: Arc::new(StepIncrement { beta1: 0.9, beta2: 0.999 }),
            inputs: vec![Tensor::from_u32([1], vec![t]).expect("1")],
            tol: Tol::new(0.0, 1e-6), // f32 expm1(t ln b) (GPU) vs f64 powf (CPU),
            edge_case: false,
        });
    }
    v
}
