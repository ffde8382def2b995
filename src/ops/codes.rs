//! Op codes of the kernels that are not an op's own enum (those are
//! `BinaryOp`, `ReduceOp` and `KeyKind`, declared where their ops live):
//! declared with `shader_codes!`, emitted into the shaders as named constants.

use super::elementwise::UnaryOp;
use crate::shader_codes;
use crate::tensor::DType;

shader_codes! {
    /// The `OP` override of elementwise.wgsl's unary kernels, forward and
    /// backward: a `UnaryOp`, or pow (its exponent travels in the uniforms).
    #[derive(Clone, Copy, Debug, PartialEq, Eq)]
    pub enum UnaryCode in "elementwise" {
        Neg = 0 => "UNARY_NEG",
        Exp = 1 => "UNARY_EXP",
        Log = 2 => "UNARY_LOG",
        Sqrt = 3 => "UNARY_SQRT",
        Abs = 4 => "UNARY_ABS",
        Relu = 5 => "UNARY_RELU",
        Sigmoid = 6 => "UNARY_SIGMOID",
        Tanh = 7 => "UNARY_TANH",
        Silu = 8 => "UNARY_SILU",
        Softplus = 9 => "UNARY_SOFTPLUS",
        Pow = 10 => "UNARY_POW",
    }
}

impl From<UnaryOp> for UnaryCode {
    fn from(op: UnaryOp) -> UnaryCode {
        match op {
            UnaryOp::Neg => UnaryCode::Neg,
            UnaryOp::Exp => UnaryCode::Exp,
            UnaryOp::Log => UnaryCode::Log,
            UnaryOp::Sqrt => UnaryCode::Sqrt,
            UnaryOp::Abs => UnaryCode::Abs,
            UnaryOp::Relu => UnaryCode::Relu,
            UnaryOp::Sigmoid => UnaryCode::Sigmoid,
            UnaryOp::Tanh => UnaryCode::Tanh,
            UnaryOp::Silu => UnaryCode::Silu,
            UnaryOp::Softplus => UnaryCode::Softplus,
        }
    }
}

shader_codes! {
    /// A dtype as the cast (`SRC`, `DST`), arange (`DST`) and scatter-add
    /// (`DT`) kernels take it.
    #[derive(Clone, Copy, Debug, PartialEq, Eq)]
    pub enum DTypeCode in "elementwise", "fill", "gather" {
        F32 = 0 => "DTYPE_F32",
        F16 = 1 => "DTYPE_F16",
        U32 = 2 => "DTYPE_U32",
        I32 = 3 => "DTYPE_I32",
    }
}

impl From<DType> for DTypeCode {
    fn from(d: DType) -> DTypeCode {
        match d {
            DType::F32 => DTypeCode::F32,
            DType::F16 => DTypeCode::F16,
            DType::U32 => DTypeCode::U32,
            DType::I32 => DTypeCode::I32,
        }
    }
}
