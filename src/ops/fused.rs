//! Fused elementwise kernels: a chain of f32 elementwise nodes (unary maps,
//! broadcasting binary maps, unary backward, constants) computed in one
//! generated WGSL kernel, one invocation per output element. The GPU plan
//! builds these (src/graph/fusion.rs); graphs never contain them as built.
//!
//! - The CPU reference runs every fused node's own reference in order, so a
//!   fused node computes exactly what the unfused chain computes on the CPU.
//! - The kernel calls, per fused node, the same function of
//!   shaders/elementwise_math.wgsl that the unfused kernel calls, in the same
//!   order, and keeps every intermediate an f32: it rounds like the unfused
//!   chain on the GPU (tests/fusion.rs compares the two bit for bit).
//! - Kernels are cached by structure (which function on which operand, how
//!   each input is indexed, the rank after coalescing); sizes, strides,
//!   division magic numbers and constants travel in the uniforms.
//! - Inputs are read under NumPy broadcasting to the output's shape: the
//!   output's linear index is split into coordinates over the dims that stay
//!   after coalescing (with exact multiply-high divisions, see fused.wgsl),
//!   and each input that is neither full-shape nor a single value gets its
//!   own strides.

use super::elementwise::{BinaryOp, UnaryFn, UnaryOp};
use super::kernel::{PARAMS_BYTES, UniformWords, u32_of};
use super::kernel::{broadcast_strides, coalesce};
use super::testdata::{extremes, normal, uniform};
use super::{Dispatch, EncodeCtx, Op, OpRef, Sample, Slot, Tol};
use crate::tensor::{DType, Shape, Tensor, TensorInfo};
use crate::{Result, shape_err};
use std::fmt::Write;
use std::sync::Arc;

/// What an elementwise op computes, as fusion sees it (`Op::elementwise`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Elementwise {
    Unary(UnaryOp),
    /// x^e (the `pow` op).
    Pow(f32),
    Binary(BinaryOp),
    /// dx = f'(x) g from (x, y = f(x), g): `unary_backward`.
    UnaryGrad(UnaryFn),
    /// A constant of the op's output shape: `fill`.
    Constant(f64),
    /// The input itself, broadcast to the op's output shape: `expand`.
    Broadcast,
}

/// Storage bindings (inputs and outputs) of a fused kernel at most, by
/// default: every native adapter we know offers 16 (lavapipe 32); the GPU
/// executor plans again with fewer where an adapter allows fewer.
pub const MAX_BINDINGS: usize = 16;
/// Dims after coalescing at most (three exact divisions per element).
pub const MAX_RANK: usize = 4;
/// Fused nodes per kernel at most (keeps generated shaders small).
pub const MAX_STEPS: usize = 48;

/// An argument of a fused node.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Operand {
    /// The kernel's input k.
    Input(usize),
    /// Constant k.
    Const(usize),
    /// The result of fused node k (an earlier one).
    Step(usize),
}

/// One node of the chain.
#[derive(Clone, Debug)]
pub struct FusedStep {
    /// The node's own op: its CPU reference computes this step.
    pub op: OpRef,
    pub kind: Elementwise,
    pub args: Vec<Operand>,
    /// The node's output (it broadcasts to the kernel's output shape).
    pub out: TensorInfo,
}

/// A fill folded into the kernel: its op (for the CPU) and its value.
#[derive(Clone, Debug)]
pub struct FusedConst {
    pub op: OpRef,
    pub value: f64,
}

/// A chain of elementwise nodes as one op. Its outputs are the last step's
/// result, then the `extra` steps' (values the chain computes that other
/// nodes also read; each has the last step's shape).
#[derive(Clone, Debug)]
pub struct Fused {
    pub steps: Vec<FusedStep>,
    pub consts: Vec<FusedConst>,
    pub extra: Vec<usize>,
}

/// How the kernel indexes one input.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
enum Access {
    /// The output's shape: the output's own index.
    Full,
    /// One element, read by every invocation.
    Single,
    /// Broadcast: its strides over the coalesced dims.
    Strided,
}

/// The index layout of one kernel: the coalesced dims and each input's access.
struct Layout {
    dims: Vec<usize>,
    access: Vec<Access>,
    /// Per input: strides over `dims` (meaningful for `Strided`).
    strides: Vec<Vec<usize>>,
    /// Four consecutive elements per lane (the innermost dim is a multiple
    /// of 4): full-size inputs and outputs move as vec4, and a per-channel
    /// input is read once for all four. On llvmpipe every load is a gather,
    /// so BN-apply + swish over 48x8x32x32 ran 2x faster this way.
    vec4: bool,
}

impl Layout {
    fn new(out: &Shape, inputs: &[TensorInfo]) -> Layout {
        let access: Vec<Access> = inputs
            .iter()
            .map(|i| {
                if i.shape == *out {
                    Access::Full
                } else if i.shape.numel() == 1 {
                    Access::Single
                } else {
                    Access::Strided
                }
            })
            .collect();
        let mut all = vec![out.strides()];
        all.extend(inputs.iter().map(|i| broadcast_strides(&i.shape, out)));
        let (dims, strides) = coalesce(out.dims(), &all);
        let vec4 = dims.last().is_some_and(|&d| d % 4 == 0);
        Layout { dims, access, strides: strides[1..].to_vec(), vec4 }
    }

    /// Elements per lane.
    fn width(&self) -> usize {
        if self.vec4 { 4 } else { 1 }
    }

    /// Whether input k changes along the innermost dim (then a vec4 load in vec4 mode).
    fn varies_inside(&self, k: usize) -> bool {
        match self.access[k] {
            Access::Full => true,
            Access::Single => false,
            Access::Strided => self.strides[k].last().is_some_and(|&s| s != 0),
        }
    }

    fn rank(&self) -> usize {
        self.dims.len()
    }

    fn strided(&self) -> usize {
        self.access.iter().filter(|&&a| a == Access::Strided).count()
    }

    /// Uniform words: n and padding, one vec4 per division, one vec4 of
    /// strides per strided input, then the constants.
    fn words(&self, consts: usize) -> usize {
        4 * self.first_stride_vec() + 4 * self.strided() + consts
    }

    /// The uniform vec4 that holds the first input's strides: after n and the divisions.
    fn first_stride_vec(&self) -> usize {
        self.rank().max(1)
    }
}

/// Whether a chain with this output shape, these inputs and `outputs`
/// outputs fits one kernel of at most `max_bindings` storage bindings.
pub fn fits(
    out: &Shape,
    inputs: &[TensorInfo],
    outputs: usize,
    consts: usize,
    steps: usize,
    max_bindings: usize,
) -> bool {
    let layout = Layout::new(out, inputs);
    inputs.len() + outputs <= max_bindings
        && steps <= MAX_STEPS
        && layout.rank() <= MAX_RANK
        && layout.words(consts) * 4 <= PARAMS_BYTES
}

/// Granlund-Montgomery magic numbers for exact u32 division by `d` (see `udiv` in fused.wgsl).
pub fn division_magic(d: u32) -> [u32; 4] {
    let d = d.max(1);
    let l = 32 - (d - 1).leading_zeros(); // ceil(log2 d), 0 for d = 1
    let m = (((1u64 << 32) * ((1u64 << l) - d as u64)) / d as u64 + 1) as u32;
    let s1 = l.min(1);
    [d, m, s1, l - s1]
}

/// The host twin of `udiv` in fused.wgsl (tested against `/`).
pub fn udiv_magic(n: u32, q: [u32; 4]) -> u32 {
    let t = ((q[1] as u64 * n as u64) >> 32) as u32;
    (t + ((n - t) >> q[2])) >> q[3]
}

impl Elementwise {
    /// The WGSL expression of this node applied to `args`.
    fn wgsl(&self, args: &[String]) -> String {
        let a = |k: usize| args[k].as_str();
        match *self {
            Elementwise::Unary(op) => {
                let f = match op {
                    UnaryOp::Sigmoid => "sigmoid".to_string(),
                    UnaryOp::Tanh => "tanh_stable".to_string(),
                    other => format!("ew_{}", other.name()),
                };
                format!("{f}({})", a(0))
            }
            Elementwise::Pow(e) => format!("pow_signed({}, {})", a(0), f32_literal(e)),
            Elementwise::Binary(op) => format!("ew_{}({}, {})", op.name(), a(0), a(1)),
            Elementwise::UnaryGrad(UnaryFn::Op(op)) => format!("ew_grad_{}({}, {}, {})", op.name(), a(0), a(1), a(2)),
            Elementwise::UnaryGrad(UnaryFn::Pow(e)) => {
                format!("ew_grad_pow({}, {}, {}, {})", a(0), a(1), a(2), f32_literal(e))
            }
            Elementwise::Constant(_) => unreachable!("constants are operands, not steps"),
            // The kernel reads every operand under broadcasting already.
            Elementwise::Broadcast => a(0).to_string(),
        }
    }

    fn arity(&self) -> usize {
        match self {
            Elementwise::Unary(_) | Elementwise::Pow(_) | Elementwise::Broadcast => 1,
            Elementwise::Binary(_) => 2,
            Elementwise::UnaryGrad(_) => 3,
            Elementwise::Constant(_) => 0,
        }
    }
}

/// An exact WGSL f32 literal (through the bits, so no decimal rounding).
fn f32_literal(v: f32) -> String {
    format!("bitcast<f32>({}u)", v.to_bits())
}

impl Fused {
    fn out_info(&self) -> Result<&TensorInfo> {
        self.steps.last().map(|s| &s.out).ok_or_else(|| shape_err!("fused: no steps"))
    }

    /// The steps whose results are the outputs, in output order.
    fn output_steps(&self) -> Vec<usize> {
        std::iter::once(self.steps.len().saturating_sub(1)).chain(self.extra.iter().copied()).collect()
    }

    /// "silu(add(x0, 0.1))": the chain as an expression (for profiles and errors).
    pub fn describe(&self) -> String {
        fn expr(f: &Fused, o: Operand) -> String {
            match o {
                Operand::Input(k) => format!("x{k}"),
                Operand::Const(k) => format!("{}", f.consts[k].value),
                Operand::Step(k) => {
                    let s = &f.steps[k];
                    let args: Vec<String> = s.args.iter().map(|&a| expr(f, a)).collect();
                    format!("{}({})", s.op.name(), args.join(", "))
                }
            }
        }
        expr(self, Operand::Step(self.steps.len() - 1))
    }

    /// The kernel's WGSL for this chain and input layout. In vec4 mode each
    /// lane computes four consecutive elements with the same scalar
    /// functions, component by component (so the bits do not change).
    fn source(&self, layout: &Layout) -> Result<String> {
        let n_in = layout.access.len();
        let w = layout.width();
        let mut s = crate::shaders::source("fused")?;
        let words = layout.words(self.consts.len()).div_ceil(4).max(1);
        writeln!(s, "@group(0) @binding(0) var<uniform> p: array<vec4<u32>, {words}>;").ok();
        let ty = |wide: bool| if wide { "vec4<f32>" } else { "f32" };
        for k in 0..n_in {
            writeln!(
                s,
                "@group(0) @binding({}) var<storage, read> x{k}: array<{}>;",
                1 + k,
                ty(layout.vec4 && layout.varies_inside(k))
            )
            .ok();
        }
        for k in 0..self.output_steps().len() {
            writeln!(
                s,
                "@group(0) @binding({}) var<storage, read_write> y{k}: array<{}>;",
                1 + n_in + k,
                ty(layout.vec4)
            )
            .ok();
        }
        s.push_str(
            "\n@compute @workgroup_size(256)\nfn main(@builtin(global_invocation_id) gid: vec3<u32>, \
            @builtin(num_workgroups) nwg: vec3<u32>) {\n",
        );
        // j: the lane's index (of a vec4 in vec4 mode), i: its first element.
        writeln!(
            s,
            "    let j = linear_index(gid, nwg, 256u);\n    if (j >= p[0].x) {{ return; }}\n    let i = j * {w}u;"
        )
        .ok();
        // Coordinates over the coalesced dims, innermost first. In vec4 mode
        // the first division is of j by d / 4 (the host's magic numbers).
        let r = layout.rank();
        if layout.strided() > 0 {
            let mut q = "j".to_string();
            for k in (1..r).rev() {
                let slot = r - k; // division slot: 1 for the innermost dim
                let scale = if slot == 1 { w } else { 1 };
                writeln!(
                    s,
                    "    let q{k} = udiv({q}, p[{slot}]);\n    let c{k} = ({q} - q{k} * p[{slot}].x) * {scale}u;"
                )
                .ok();
                q = format!("q{k}");
            }
            let scale = if r == 1 { w } else { 1 };
            writeln!(s, "    let c0 = {q} * {scale}u;").ok();
        }
        let mut next_stride_vec = layout.first_stride_vec();
        for (k, a) in layout.access.iter().enumerate() {
            let wide = layout.vec4 && layout.varies_inside(k);
            let index = match a {
                Access::Full => "j".to_string(),
                Access::Single => "0u".to_string(),
                Access::Strided => {
                    let v = next_stride_vec;
                    next_stride_vec += 1;
                    let terms: Vec<String> = (0..r).map(|d| format!("c{d} * p[{v}][{d}]")).collect();
                    // A vec4 load indexes vec4s: the offset is a multiple of 4.
                    if wide && !matches!(a, Access::Full) {
                        format!("({}) / 4u", terms.join(" + "))
                    } else {
                        terms.join(" + ")
                    }
                }
            };
            writeln!(s, "    let a{k} = x{k}[{index}];").ok();
        }
        let const_word0 = 4 * next_stride_vec;
        let lanes = if layout.vec4 { vec![".x", ".y", ".z", ".w"] } else { vec![""] };
        for (c, comp) in lanes.iter().enumerate() {
            for (st_i, st) in self.steps.iter().enumerate() {
                let args: Vec<String> = st
                    .args
                    .iter()
                    .map(|&o| match o {
                        Operand::Input(k) if layout.vec4 && layout.varies_inside(k) => format!("a{k}{comp}"),
                        Operand::Input(k) => format!("a{k}"),
                        Operand::Step(k) => format!("t{k}_{c}"),
                        Operand::Const(k) => {
                            let w = const_word0 + k;
                            format!("bitcast<f32>(p[{}][{}])", w / 4, w % 4)
                        }
                    })
                    .collect();
                writeln!(s, "    let t{st_i}_{c} = {};", st.kind.wgsl(&args)).ok();
            }
        }
        for (k, step) in self.output_steps().into_iter().enumerate() {
            if layout.vec4 {
                writeln!(s, "    y{k}[j] = vec4<f32>(t{step}_0, t{step}_1, t{step}_2, t{step}_3);").ok();
            } else {
                writeln!(s, "    y{k}[j] = t{step}_0;").ok();
            }
        }
        s.push_str("}\n");
        Ok(s)
    }
}

/// How an epilogue reads one of its chain's inputs (`Fused::epilogue`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EpilogueRead {
    /// The value the kernel is about to write (the main op's output).
    Value,
    /// One element, the same for every output element.
    Single,
    /// One element per channel (shape [1, C, 1, 1] against [N, C, H, W]).
    Channel,
    /// The output's own shape: the element at the output's index (a residual).
    Full,
}

/// A fused chain applied by another kernel to each value before it stores
/// it (src/ops/epilogue.rs): the chain, how it reads each input, and the
/// slots of the inputs it binds (every input but the value, in order).
pub struct Epilogue<'a> {
    pub chain: &'a Fused,
    pub reads: &'a [EpilogueRead],
    pub slots: &'a [Slot],
}

impl Epilogue<'_> {
    /// WGSL for the epilogue's storage bindings, numbered from
    /// `first_binding` in the order of `slots`, and for
    /// `fn epilogue(v, <one f32 per Single or Channel input>, idx) -> f32`.
    pub fn source(&self, first_binding: usize) -> Result<String> {
        self.chain.epilogue_source(self.reads, first_binding)
    }

    /// Loads of the operands that are the same for a whole output channel
    /// `ch` (an expression) into `{prefix}{k}`: once per channel a lane
    /// stores, not once per value (every load is a gather on llvmpipe).
    pub fn channel_loads(&self, ch: &str, prefix: &str) -> String {
        let mut s = String::new();
        for (k, r) in self.reads.iter().enumerate() {
            let at = match r {
                EpilogueRead::Single => "0u".to_string(),
                EpilogueRead::Channel => ch.to_string(),
                EpilogueRead::Value | EpilogueRead::Full => continue,
            };
            writeln!(s, "        let {prefix}{k} = ep{k}[{at}];").ok();
        }
        s
    }

    /// The call that maps `value`, stored at output index `idx`, with the
    /// channel's operands loaded by `channel_loads` under `prefix`.
    pub fn call(&self, value: &str, prefix: &str, idx: &str) -> String {
        let mut args = vec![value.to_string()];
        for (k, r) in self.reads.iter().enumerate() {
            if r.is_parameter() {
                args.push(format!("{prefix}{k}"));
            }
        }
        args.push(idx.to_string());
        format!("epilogue({})", args.join(", "))
    }
}

impl EpilogueRead {
    /// Passed to `fn epilogue` as a parameter (loaded once per channel by
    /// `Epilogue::channel_loads`) rather than read inside it.
    fn is_parameter(&self) -> bool {
        matches!(self, EpilogueRead::Single | EpilogueRead::Channel)
    }

    /// How input `info` of a chain over `out` is read, if an epilogue can read it.
    pub fn of(info: &TensorInfo, out: &Shape) -> Option<EpilogueRead> {
        if info.dtype != DType::F32 {
            return None;
        }
        if info.shape == *out {
            return Some(EpilogueRead::Full);
        }
        if info.shape.numel() == 1 {
            return Some(EpilogueRead::Single);
        }
        let channel_only = out.rank() == 4
            && broadcast_strides(&info.shape, out) == [0, 1, 0, 0]
            && info.shape.numel() == out.dims()[1];
        channel_only.then_some(EpilogueRead::Channel)
    }
}

impl Fused {
    /// The chain as an epilogue whose input `value` is the kernel's own
    /// result, each other input read as `reads` says. It calls the same
    /// elementwise_math functions in the same order as the fused kernel, so
    /// the bits equal the main kernel followed by that kernel. Needs the
    /// `fused` preamble (elementwise_math) in the shader.
    fn epilogue_source(&self, reads: &[EpilogueRead], first_binding: usize) -> Result<String> {
        if !self.extra.is_empty() || reads.iter().filter(|r| **r == EpilogueRead::Value).count() != 1 {
            return Err(shape_err!("fused: {} cannot be an epilogue (one value input, one output)", self.describe()));
        }
        let mut s = String::new();
        let mut binding = first_binding;
        for (k, r) in reads.iter().enumerate() {
            if *r != EpilogueRead::Value {
                writeln!(s, "@group(0) @binding({binding}) var<storage, read> ep{k}: array<f32>;").ok();
                binding += 1;
            }
        }
        let params: Vec<String> =
            reads.iter().enumerate().filter(|(_, r)| r.is_parameter()).map(|(k, _)| format!("c{k}: f32, ")).collect();
        writeln!(s, "\nfn epilogue(v: f32, {}idx: u32) -> f32 {{", params.concat()).ok();
        for (k, r) in reads.iter().enumerate() {
            let read = match r {
                EpilogueRead::Value => "v".to_string(),
                EpilogueRead::Single | EpilogueRead::Channel => format!("c{k}"),
                EpilogueRead::Full => format!("ep{k}[idx]"),
            };
            writeln!(s, "    let a{k} = {read};").ok();
        }
        for (st_i, st) in self.steps.iter().enumerate() {
            let args: Vec<String> = st
                .args
                .iter()
                .map(|&o| match o {
                    Operand::Input(k) => format!("a{k}"),
                    Operand::Step(k) => format!("t{k}"),
                    // The fused kernel reads f32(value) from its uniforms: the same bits.
                    Operand::Const(k) => f32_literal(self.consts[k].value as f32),
                })
                .collect();
            writeln!(s, "    let t{st_i} = {};", st.kind.wgsl(&args)).ok();
        }
        writeln!(
            s,
            "    return t{};
}}
",
            self.steps.len() - 1
        )
        .ok();
        Ok(s)
    }
}

impl Op for Fused {
    fn name(&self) -> &'static str {
        "fused"
    }
    fn label(&self) -> String {
        format!("fused {}", self.describe())
    }
    /// Checks every step's op on the shapes it sees, and that the chain is well formed.
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        let out = self.out_info()?.clone();
        for (j, st) in self.steps.iter().enumerate() {
            if st.args.len() != st.kind.arity() {
                return Err(shape_err!(
                    "fused: step {j} ({}) has {} operands, needs {}",
                    st.op.name(),
                    st.args.len(),
                    st.kind.arity()
                ));
            }
            let mut infos = Vec::new();
            for &a in &st.args {
                infos.push(match a {
                    Operand::Input(k) => inputs
                        .get(k)
                        .cloned()
                        .ok_or_else(|| shape_err!("fused: step {j} reads input {k} of {}", inputs.len()))?,
                    Operand::Const(k) => self
                        .consts
                        .get(k)
                        .ok_or_else(|| shape_err!("fused: step {j} reads constant {k}"))?
                        .op
                        .infer(&[])?
                        .remove(0),
                    Operand::Step(k) if k < j => self.steps[k].out.clone(),
                    Operand::Step(k) => return Err(shape_err!("fused: step {j} reads step {k}, which is not earlier")),
                });
            }
            let got = st.op.infer(&infos)?;
            if got.first() != Some(&st.out) || st.out.dtype != DType::F32 {
                return Err(shape_err!("fused: step {j} ({}) gives {:?}, recorded as {}", st.op.name(), got, st.out));
            }
        }
        if inputs.iter().any(|i| i.dtype != DType::F32) {
            return Err(shape_err!("fused: inputs must be f32"));
        }
        let mut outs = vec![out.clone()];
        for &k in &self.extra {
            let st = self.steps.get(k).ok_or_else(|| shape_err!("fused: extra output {k} is not a step"))?;
            if st.out != out {
                return Err(shape_err!("fused: extra output {k} is {} but the chain's output is {out}", st.out));
            }
            outs.push(st.out.clone());
        }
        Ok(outs)
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let consts: Vec<Tensor> =
            self.consts.iter().map(|c| c.op.cpu(&[]).map(|mut v| v.remove(0))).collect::<Result<_>>()?;
        let mut done: Vec<Tensor> = Vec::with_capacity(self.steps.len());
        for st in &self.steps {
            let args: Vec<&Tensor> = st
                .args
                .iter()
                .map(|&a| match a {
                    Operand::Input(k) => inputs[k],
                    Operand::Const(k) => &consts[k],
                    Operand::Step(k) => &done[k],
                })
                .collect();
            let out = st.op.cpu(&args)?.remove(0);
            done.push(out);
        }
        Ok(self.output_steps().into_iter().map(|k| done[k].clone()).collect())
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let out = self.out_info()?;
        let n = out.numel();
        let layout = Layout::new(&out.shape, cx.inputs);
        if layout.rank() > MAX_RANK || layout.words(self.consts.len()) * 4 > PARAMS_BYTES {
            return Err(shape_err!(
                "fused: {} does not fit one kernel ({} dims after coalescing)",
                self.describe(),
                layout.rank()
            ));
        }
        let lanes = n / layout.width();
        // The block is this kernel's own (`Layout::words`), so it goes word by word.
        let mut p = UniformWords::new().u32(u32_of(lanes, "elements")?).align4();
        let r = layout.rank();
        // Divisors innermost first (slot 1 divides by the innermost dim, in vec4s in vec4 mode).
        for k in (1..r).rev() {
            let d = if k == r - 1 { layout.dims[k] / layout.width() } else { layout.dims[k] };
            for w in division_magic(u32_of(d, "dimension")?) {
                p = p.u32(w);
            }
        }
        for (k, a) in layout.access.iter().enumerate() {
            if *a == Access::Strided {
                for d in 0..4 {
                    p = p.u32(u32_of(layout.strides[k].get(d).copied().unwrap_or(0), "stride")?);
                }
            }
        }
        for c in &self.consts {
            p = p.f32(c.value as f32);
        }
        let source: Arc<str> = Arc::from(self.source(&layout)?);
        let mut d = Dispatch::generated("fused", source, "main").uniform_words(p).groups(cx.grid(lanes, 256));
        for k in 0..cx.inputs.len() {
            d = d.read(Slot::In(k));
        }
        for k in 0..self.output_steps().len() {
            d = d.write(Slot::Out(k));
        }
        Ok(vec![d])
    }
    fn flops(&self, _inputs: &[TensorInfo]) -> f64 {
        self.out_info().map_or(0.0, |o| (o.numel() * self.steps.len()) as f64)
    }
}

// ---------------------------------------------------------------- samples --

/// Builds a chain for the samples: `steps` as (op, args) with shapes inferred.
pub(super) fn chain(
    inputs: &[TensorInfo],
    consts: &[(f64, Shape)],
    steps: Vec<(OpRef, Elementwise, Vec<Operand>)>,
) -> Fused {
    let consts: Vec<FusedConst> = consts
        .iter()
        .map(|(v, s)| FusedConst {
            op: Arc::new(super::fill::Fill { value: *v, dtype: DType::F32, shape: s.clone() }),
            value: *v,
        })
        .collect();
    let mut f = Fused { steps: Vec::new(), consts, extra: Vec::new() };
    for (op, kind, args) in steps {
        let infos: Vec<TensorInfo> = args
            .iter()
            .map(|&a| match a {
                Operand::Input(k) => inputs[k].clone(),
                Operand::Const(k) => f.consts[k].op.infer(&[]).expect("fill infers").remove(0),
                Operand::Step(k) => f.steps[k].out.clone(),
            })
            .collect();
        let out = op.infer(&infos).expect("sample chain is well formed").remove(0);
        f.steps.push(FusedStep { op, kind, args, out });
    }
    f
}

pub(super) fn unary(op: UnaryOp) -> (OpRef, Elementwise) {
    (Arc::new(super::elementwise::Unary { op }), Elementwise::Unary(op))
}
pub(super) fn binary(op: BinaryOp) -> (OpRef, Elementwise) {
    (Arc::new(super::elementwise::Binary { op }), Elementwise::Binary(op))
}

/// Conformance: fused chains against the CPU run of the nodes they replace.
pub fn samples() -> Vec<Sample> {
    use Operand::{Const, Input, Step};
    let mut v = Vec::new();
    let mut push = |name: &str,
                    inputs: Vec<Tensor>,
                    consts: &[(f64, Shape)],
                    steps: Vec<((OpRef, Elementwise), Vec<Operand>)>,
                    tol: Tol| {
        let infos: Vec<TensorInfo> = inputs.iter().map(|t| t.info()).collect();
        let f = chain(&infos, consts, steps.into_iter().map(|((op, k), a)| (op, k, a)).collect());
        v.push(Sample {
            name: format!("fused {name}: {}", f.describe()),
            op: Arc::new(f),
            inputs,
            tol,
            edge_case: false,
        });
    };
    // BN-apply + swish + residual, the NVAE cell's tail: x * s + b, silu, * 0.1, + r.
    for (k, s) in [[16usize, 8, 32, 32], [3, 5, 7, 11], [1, 1, 1, 1]].iter().enumerate() {
        let c = [1, s[1], 1, 1];
        let ins = vec![normal(*s, 1 + k as u64), normal(c, 2), normal(c, 3), normal(*s, 4)];
        push(
            &format!("{s:?}"),
            ins,
            &[(0.1, Shape::scalar())],
            vec![
                (binary(BinaryOp::Mul), vec![Input(0), Input(1)]),
                (binary(BinaryOp::Add), vec![Step(0), Input(2)]),
                (unary(UnaryOp::Silu), vec![Step(1)]),
                (binary(BinaryOp::Mul), vec![Step(2), Const(0)]),
                (binary(BinaryOp::Add), vec![Input(3), Step(3)]),
            ],
            Tol::new(1e-6, 2e-5),
        );
    }
    // Exact arithmetic only: bits must match the CPU.
    push(
        "exact [2,3,5,7] with [3,1,7] and [5,1]",
        vec![normal([2, 3, 5, 7], 5), normal([3, 1, 7], 6), normal([5, 1], 7)],
        &[(-2.5, Shape::new([1]))],
        vec![
            (binary(BinaryOp::Sub), vec![Input(0), Input(1)]),
            (binary(BinaryOp::Max), vec![Step(0), Input(2)]),
            (binary(BinaryOp::Mul), vec![Step(1), Const(0)]),
            (binary(BinaryOp::Min), vec![Step(2), Input(0)]),
            (unary(UnaryOp::Relu), vec![Step(3)]),
            (unary(UnaryOp::Neg), vec![Step(4)]),
        ],
        Tol::EXACT,
    );
    // A value used twice (e * e), a scalar input, a prime-length vector.
    push(
        "reuse [100003] with a single element",
        vec![normal([100_003], 8), normal([1], 9)],
        &[],
        vec![
            (binary(BinaryOp::Sub), vec![Input(0), Input(1)]),
            (binary(BinaryOp::Mul), vec![Step(0), Step(0)]),
            (unary(UnaryOp::Exp), vec![Step(1)]),
        ],
        Tol::new(1e-6, 2e-5),
    );
    // Extremes (NaN, infinities, signed zeros) through max/min and tanh.
    push(
        "extremes",
        vec![extremes(), extremes()],
        &[(0.0, Shape::scalar())],
        vec![
            (binary(BinaryOp::Max), vec![Input(0), Const(0)]),
            (binary(BinaryOp::Min), vec![Step(0), Input(1)]),
            (unary(UnaryOp::Tanh), vec![Step(1)]),
        ],
        Tol::new(1e-6, 2e-5),
    );
    // Rank 4 after coalescing (every input broadcasts differently), seven inputs.
    let shapes: [&[usize]; 7] =
        [&[2, 3, 4, 5], &[2, 1, 4, 1], &[1, 3, 1, 5], &[2, 3, 1, 1], &[1, 1, 4, 5], &[5], &[2, 3, 4, 5]];
    push(
        "rank 4, seven inputs",
        shapes.iter().enumerate().map(|(k, s)| normal(*s, 20 + k as u64)).collect(),
        &[],
        vec![
            (binary(BinaryOp::Add), vec![Input(0), Input(1)]),
            (binary(BinaryOp::Mul), vec![Step(0), Input(2)]),
            (binary(BinaryOp::Sub), vec![Step(1), Input(3)]),
            (binary(BinaryOp::Add), vec![Step(2), Input(4)]),
            (binary(BinaryOp::Div), vec![Step(3), Input(5)]),
            (binary(BinaryOp::Max), vec![Step(4), Input(6)]),
        ],
        Tol::new(0.0, 4e-7),
    );
    // Backward chains: silu's gradient times a broadcast scale, tanh's from its output.
    push(
        "unary backward",
        vec![normal([4, 6, 9], 30), normal([4, 6, 9], 31), normal([6, 1], 32)],
        &[],
        vec![
            (unary(UnaryOp::Silu), vec![Input(0)]),
            (
                (
                    Arc::new(super::elementwise::UnaryBackward { f: UnaryFn::Op(UnaryOp::Silu) }),
                    Elementwise::UnaryGrad(UnaryFn::Op(UnaryOp::Silu)),
                ),
                vec![Input(0), Step(0), Input(1)],
            ),
            (binary(BinaryOp::Mul), vec![Step(1), Input(2)]),
            (unary(UnaryOp::Tanh), vec![Step(2)]),
            (
                (
                    Arc::new(super::elementwise::UnaryBackward { f: UnaryFn::Op(UnaryOp::Tanh) }),
                    Elementwise::UnaryGrad(UnaryFn::Op(UnaryOp::Tanh)),
                ),
                vec![Step(2), Step(3), Input(1)],
            ),
        ],
        Tol::new(1e-6, 2e-5),
    );
    push(
        "pow and its gradient",
        vec![uniform([257], 0.1, 3.0, 40), normal([257], 41)],
        &[],
        vec![
            ((Arc::new(super::elementwise::Pow { exponent: 2.5 }), Elementwise::Pow(2.5)), vec![Input(0)]),
            (
                (
                    Arc::new(super::elementwise::UnaryBackward { f: UnaryFn::Pow(2.5) }),
                    Elementwise::UnaryGrad(UnaryFn::Pow(2.5)),
                ),
                vec![Input(0), Step(0), Input(1)],
            ),
        ],
        Tol::new(1e-5, 1e-5),
    );
    // Empty output: no dispatch, an empty tensor.
    push(
        "empty",
        vec![normal([0, 3], 50), normal([3], 51)],
        &[],
        vec![(binary(BinaryOp::Add), vec![Input(0), Input(1)]), (unary(UnaryOp::Exp), vec![Step(0)])],
        Tol::EXACT,
    );
    // Two outputs: BN-apply and its swish (both read later, as in training).
    {
        let ins = vec![normal([3, 8, 5, 5], 60), normal([1, 8, 1, 1], 61), normal([1, 8, 1, 1], 62)];
        let infos: Vec<TensorInfo> = ins.iter().map(|t| t.info()).collect();
        let mut f = chain(
            &infos,
            &[],
            vec![
                {
                    let (op, k) = binary(BinaryOp::Mul);
                    (op, k, vec![Input(0), Input(1)])
                },
                {
                    let (op, k) = binary(BinaryOp::Add);
                    (op, k, vec![Step(0), Input(2)])
                },
                {
                    let (op, k) = unary(UnaryOp::Silu);
                    (op, k, vec![Step(1)])
                },
            ],
        );
        f.extra = vec![1];
        v.push(Sample {
            name: format!("fused two outputs: {}", f.describe()),
            op: Arc::new(f),
            inputs: ins,
            tol: Tol::new(1e-6, 2e-5),
            edge_case: false,
        });
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn magic_division_is_exact() {
        let rng = crate::rng::RngStream::new(7, 0);
        let mut at = 0u64;
        let mut next = || {
            at += 1;
            rng.word(at)
        };
        let mut divisors: Vec<u32> = (1..=4100).collect();
        divisors.extend([u32::MAX, u32::MAX - 1, 1 << 31, (1 << 31) + 1, 641, 65535, 65536, 65537]);
        for _ in 0..2000 {
            divisors.push(next().max(1));
        }
        for &d in &divisors {
            let q = division_magic(d);
            let mut ns = vec![
                0u32,
                1,
                d - 1,
                d,
                d.wrapping_add(1),
                u32::MAX,
                u32::MAX - 1,
                u32::MAX / d * d,
                (u32::MAX / d * d).wrapping_sub(1),
            ];
            for _ in 0..64 {
                ns.push(next());
            }
            for n in ns {
                assert_eq!(udiv_magic(n, q), n / d, "{n} / {d}");
            }
        }
    }
}
