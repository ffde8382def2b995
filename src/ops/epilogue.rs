//! A node with an elementwise epilogue: an op whose kernel applies a fused
//! chain to its output as it writes it (conv2d -> batch-norm apply -> ReLU
//! at inference in one dispatch). The GPU plan builds these
//! (src/graph/epilogue.rs); graphs never contain them as built.
//!
//! - Inputs: the main op's inputs, then the chain's inputs other than the
//!   main op's output. Output: the chain's output.
//! - The CPU reference runs the main op's reference, then the chain's: the
//!   same values as the two nodes it replaces.
//! - On the GPU the main kernel calls `epilogue(value, channel, index)`
//!   before each store; the epilogue calls the chain's elementwise
//!   functions in the chain's order on the f32 the main kernel would have
//!   stored, so the bits equal the two separate kernels (tests/fusion.rs).

use super::fused::{Epilogue, EpilogueRead, Fused};
use super::{Dispatch, EncodeCtx, Op, OpRef, Slot};
use crate::tensor::{Tensor, TensorInfo};
use crate::{Result, shape_err};

#[derive(Debug, Clone)]
pub struct WithEpilogue {
    pub main: OpRef,
    /// Inputs of the node that are the main op's (the rest are the chain's).
    pub main_inputs: usize,
    pub chain: Fused,
    /// Which input of the chain is the main op's output.
    pub value_input: usize,
}

impl WithEpilogue {
    /// The chain's inputs: the node's own, with the main op's output at `value_input`.
    fn chain_inputs<T: Clone>(&self, node_inputs: &[T], value: T) -> Vec<T> {
        let mut v: Vec<T> = node_inputs[self.main_inputs..].to_vec();
        v.insert(self.value_input, value);
        v
    }

    /// The main op's output shape, from its own inputs.
    fn main_output(&self, inputs: &[TensorInfo]) -> Result<TensorInfo> {
        let outs = self.main.infer(&inputs[..self.main_inputs])?;
        outs.into_iter().next().ok_or_else(|| shape_err!("{}: no output", self.main.name()))
    }

    /// How the epilogue reads each chain input, or None if one cannot be read.
    pub fn reads(&self, inputs: &[TensorInfo]) -> Result<Option<Vec<EpilogueRead>>> {
        let y = self.main_output(inputs)?;
        let chain_in = self.chain_inputs(inputs, y.clone());
        Ok(chain_in
            .iter()
            .enumerate()
            .map(
                |(k, info)| {
                    if k == self.value_input { Some(EpilogueRead::Value) } else { EpilogueRead::of(info, &y.shape) }
                },
            )
            .collect())
    }
}

impl Op for WithEpilogue {
    fn name(&self) -> &'static str {
        "epilogue"
    }
    fn label(&self) -> String {
        format!("{} + {}", self.main.label(), self.chain.label())
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        if inputs.len() < self.main_inputs {
            return Err(shape_err!("epilogue: {} inputs, the main op alone takes {}", inputs.len(), self.main_inputs));
        }
        let y = self.main_output(inputs)?;
        let out = self.chain.infer(&self.chain_inputs(inputs, y.clone()))?;
        if out.len() != 1 || out[0] != y {
            return Err(shape_err!("epilogue: the chain gives {out:?}, not one value of the main output's {y}"));
        }
        Ok(out)
    }
    fn scratch(&self, inputs: &[TensorInfo], outputs: &[TensorInfo]) -> Vec<TensorInfo> {
        self.main.scratch(&inputs[..self.main_inputs], outputs)
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let y = self.main.cpu(&inputs[..self.main_inputs])?.remove(0);
        self.chain.cpu(&self.chain_inputs(inputs, &y))
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let main_in = &cx.inputs[..self.main_inputs];
        let Some(reads) = self.reads(cx.inputs)? else {
            return Err(shape_err!("epilogue: {} reads an input no epilogue can index", self.chain.describe()));
        };
        if !self.main.takes_epilogue(main_in) {
            return Err(shape_err!("epilogue: {} takes no epilogue for these inputs", self.main.name()));
        }
        let slots: Vec<Slot> = (self.main_inputs..cx.inputs.len()).map(Slot::In).collect();
        let inner = EncodeCtx { inputs: main_in, outputs: cx.outputs, caps: cx.caps };
        self.main.encode_with_epilogue(&inner, &Epilogue { chain: &self.chain, reads: &reads, slots: &slots })
    }
    fn flops(&self, inputs: &[TensorInfo]) -> f64 {
        let chain = self.main_output(inputs).map_or(0.0, |y| self.chain.flops(&self.chain_inputs(inputs, y)));
        self.main.flops(&inputs[..self.main_inputs]) + chain
    }
}

// ---------------------------------------------------------------- samples --

/// Conformance: conv2d with a batch-norm-apply + ReLU epilogue (channel
/// operands), and with a constant scale + residual epilogue (a full-shape
/// operand), against the CPU run of the two nodes they replace.
pub fn samples() -> Vec<super::Sample> {
    use super::conv::{Conv2d, ConvGeom};
    use super::elementwise::{BinaryOp, UnaryOp};
    use super::fused::{Operand::*, binary, chain, unary};
    use super::testdata::normal;
    use crate::tensor::Shape;
    use std::sync::Arc;
    // One chain step: (op, kind) and its operands.
    let step = |(op, e): (super::OpRef, super::fused::Elementwise), args: Vec<super::fused::Operand>| (op, e, args);
    let mut v = Vec::new();
    for (k, &(n, c, h, w, o)) in
        [(2usize, 8usize, 12usize, 10usize, 16usize), (1, 3, 5, 7, 4), (3, 16, 9, 9, 8)].iter().enumerate()
    {
        let conv = Conv2d { geom: ConvGeom { padding: [1, 1], ..ConvGeom::default() }, force: None };
        let y = TensorInfo::new(crate::tensor::DType::F32, [n, o, h, w]);
        let ch = [1, o, 1, 1];
        // relu((y - mean) * invstd * gamma + beta): the lowered inference batch norm.
        let infos = [
            y.clone(),
            TensorInfo::new(y.dtype, ch),
            TensorInfo::new(y.dtype, ch),
            TensorInfo::new(y.dtype, ch),
            TensorInfo::new(y.dtype, ch),
        ];
        let bn = chain(
            &infos,
            &[],
            vec![
                step(binary(BinaryOp::Sub), vec![Input(0), Input(1)]),
                step(binary(BinaryOp::Mul), vec![Step(0), Input(2)]),
                step(binary(BinaryOp::Mul), vec![Input(3), Step(1)]),
                step(binary(BinaryOp::Add), vec![Step(2), Input(4)]),
                step(unary(UnaryOp::Relu), vec![Step(3)]),
            ],
        );
        let seed = 40 + 10 * k as u64;
        let inputs = vec![
            normal([n, c, h, w], seed),
            normal([o, c, 3, 3], seed + 1),
            normal(ch, seed + 2),
            normal(ch, seed + 3),
            normal(ch, seed + 4),
            normal(ch, seed + 5),
        ];
        let op = WithEpilogue { main: Arc::new(conv), main_inputs: 2, chain: bn, value_input: 0 };
        v.push(super::Sample {
            name: format!("epilogue conv2d 3x3 [{n}, {c}, {h}, {w}] -> {o} + batch norm + relu"),
            op: Arc::new(op),
            inputs,
            tol: super::Tol::new(1e-4, 1e-5),
            edge_case: false,
        });
        // r + 0.5 * (y + bias): a scaled residual on a biased conv.
        let infos = [TensorInfo::new(y.dtype, [n, o, h, w]), y.clone()];
        let res = chain(
            &infos,
            &[(0.5, Shape::scalar())],
            vec![
                step(binary(BinaryOp::Mul), vec![Input(1), Const(0)]),
                step(binary(BinaryOp::Add), vec![Input(0), Step(0)]),
            ],
        );
        let inputs = vec![
            normal([n, c, h, w], seed + 6),
            normal([o, c, 3, 3], seed + 7),
            normal([o], seed + 8),
            normal([n, o, h, w], seed + 9),
        ];
        let op = WithEpilogue { main: Arc::new(conv), main_inputs: 3, chain: res, value_input: 1 };
        v.push(super::Sample {
            name: format!("epilogue conv2d 3x3 [{n}, {c}, {h}, {w}] -> {o} with bias + scaled residual"),
            op: Arc::new(op),
            inputs,
            tol: super::Tol::new(1e-4, 1e-5),
            edge_case: false,
        });
    }
    // conv_transpose2d: the upsampling kernel (kernel = stride 2) and the direct
    // kernel over a dilated input (3x3 stride 2), each with a channel affine + ReLU.
    for (k, (geom, ks, out_pad)) in [
        (ConvGeom { stride: [2, 2], ..ConvGeom::default() }, 2usize, [0usize, 0usize]),
        (ConvGeom { stride: [2, 2], padding: [1, 1], ..ConvGeom::default() }, 3, [1, 1]),
    ]
    .into_iter()
    .enumerate()
    {
        let (n, c, h, w, o) = (2usize, 8usize, 5usize, 6usize, 4usize);
        let conv = super::conv::ConvTranspose2d { geom, output_padding: out_pad };
        let y = conv
            .infer(&[
                TensorInfo::new(crate::tensor::DType::F32, [n, c, h, w]),
                TensorInfo::new(crate::tensor::DType::F32, [c, o, ks, ks]),
            ])
            .expect("valid case")
            .remove(0);
        let ch = [1, o, 1, 1];
        let infos = [y.clone(), TensorInfo::new(y.dtype, ch), TensorInfo::new(y.dtype, ch)];
        let affine = chain(
            &infos,
            &[],
            vec![
                step(binary(BinaryOp::Mul), vec![Input(0), Input(1)]),
                step(binary(BinaryOp::Add), vec![Step(0), Input(2)]),
                step(unary(UnaryOp::Relu), vec![Step(1)]),
            ],
        );
        let seed = 90 + 10 * k as u64;
        let inputs = vec![
            normal([n, c, h, w], seed),
            normal([c, o, ks, ks], seed + 1),
            normal([o], seed + 2),
            normal(ch, seed + 3),
            normal(ch, seed + 4),
        ];
        let op = WithEpilogue { main: Arc::new(conv), main_inputs: 3, chain: affine, value_input: 0 };
        v.push(super::Sample {
            name: format!("epilogue conv_transpose2d {ks}x{ks} stride 2 [{n}, {c}, {h}, {w}] -> {o} + affine + relu"),
            op: Arc::new(op),
            inputs,
            tol: super::Tol::new(1e-4, 1e-5),
            edge_case: false,
        });
    }
    v
}
