//! f16 storage for ops that compute in f32 (inference-mode conv2d and
//! linear): the f16 inputs are converted into f32 scratch, the op's own f32
//! kernels run on that, and its outputs are converted back to f16 (round to
//! nearest even). The CPU reference does the same conversions around the f32
//! reference, so only the f32 arithmetic can differ.

use super::elementwise::Cast;
use super::kernel::Slot;
use super::{Dispatch, EncodeCtx, Op};
use crate::tensor::{DType, Tensor, TensorInfo};
use crate::{Error, Result};

/// The same infos with f16 replaced by f32.
pub fn as_f32(infos: &[TensorInfo]) -> Vec<TensorInfo> {
    infos
        .iter()
        .map(|i| if i.dtype == DType::F16 { TensorInfo::new(DType::F32, i.shape.clone()) } else { i.clone() })
        .collect()
}

/// True when the op runs on f16 storage; every float input must then be f16.
pub fn is_f16(op: &str, inputs: &[TensorInfo]) -> Result<bool> {
    let halves = inputs.iter().filter(|i| i.dtype == DType::F16).count();
    let floats = inputs.iter().filter(|i| i.dtype.is_float()).count();
    if halves > 0 && halves != floats {
        return Err(Error::Shape(format!("{op}: mix of f16 and f32 inputs; give all float inputs in one dtype")));
    }
    Ok(halves > 0)
}

/// Outputs as f16 where the op computes f32.
pub fn outputs_f16(outputs: Vec<TensorInfo>) -> Vec<TensorInfo> {
    outputs.into_iter().map(|o| if o.dtype == DType::F32 { TensorInfo::new(DType::F16, o.shape) } else { o }).collect()
}

/// Scratch for `inner` on f16 storage: f32 copies of the f16 inputs, the f32
/// outputs, then the inner op's own scratch.
pub fn scratch(inner: &dyn Op, inputs: &[TensorInfo], outputs: &[TensorInfo]) -> Vec<TensorInfo> {
    let (ins, outs) = (as_f32(inputs), as_f32(outputs));
    let mut v: Vec<TensorInfo> =
        inputs.iter().zip(&ins).filter(|(i, _)| i.dtype == DType::F16).map(|(_, f)| f.clone()).collect();
    v.extend(outs.iter().cloned());
    v.extend(inner.scratch(&ins, &outs));
    v
}

fn remap(mut d: Dispatch, f: impl Fn(Slot) -> Slot) -> Dispatch {
    for b in &mut d.bindings {
        b.slot = f(b.slot);
    }
    d
}

/// The dispatches of `inner` on f16 storage (see `scratch` for the layout).
pub fn encode(inner: &dyn Op, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
    let (ins, outs) = (as_f32(cx.inputs), as_f32(cx.outputs));
    let halves: Vec<usize> = (0..cx.inputs.len()).filter(|&i| cx.inputs[i].dtype == DType::F16).collect();
    let input_slot = |i: usize| -> Slot {
        match halves.iter().position(|&h| h == i) {
            Some(k) => Slot::Scratch(k),
            None => Slot::In(i),
        }
    };
    let first_out = halves.len();
    let first_inner = first_out + outs.len();
    let mut v = Vec::new();
    let to32 = Cast { to: DType::F32 };
    for (k, &i) in halves.iter().enumerate() {
        let c = EncodeCtx {
            inputs: std::slice::from_ref(&cx.inputs[i]),
            outputs: std::slice::from_ref(&ins[i]),
            caps: cx.caps,
        };
        for d in to32.encode(&c)? {
            v.push(remap(d, |s| match s {
                Slot::In(0) => Slot::In(i),
                Slot::Out(0) => Slot::Scratch(k),
                other => other,
            }));
        }
    }
    let c = EncodeCtx { inputs: &ins, outputs: &outs, caps: cx.caps };
    for d in inner.encode(&c)? {
        v.push(remap(d, |s| match s {
            Slot::In(i) => input_slot(i),
            Slot::Out(j) => Slot::Scratch(first_out + j),
            Slot::Scratch(k) => Slot::Scratch(first_inner + k),
            // f16 storage wraps single-tensor ops only.
            own @ (Slot::Pack(_) | Slot::Fault) => own,
        }));
    }
    let to16 = Cast { to: DType::F16 };
    for (j, o) in outs.iter().enumerate() {
        let c =
            EncodeCtx { inputs: std::slice::from_ref(o), outputs: std::slice::from_ref(&cx.outputs[j]), caps: cx.caps };
        for d in to16.encode(&c)? {
            v.push(remap(d, |s| match s {
                Slot::In(0) => Slot::Scratch(first_out + j),
                other => other,
            }));
        }
    }
    Ok(v)
}

/// The CPU reference on f16 storage: widen, run the f32 reference, round.
pub fn cpu(inner: &dyn Op, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
    let widened: Vec<Tensor> = inputs
        .iter()
        .map(|t| {
            if t.dtype() == DType::F16 {
                Cast { to: DType::F32 }.cpu(&[t]).map(|mut v| v.remove(0))
            } else {
                Ok((*t).clone())
            }
        })
        .collect::<Result<_>>()?;
    let refs: Vec<&Tensor> = widened.iter().collect();
    inner
        .cpu(&refs)?
        .iter()
        .map(|o| {
            if o.dtype() == DType::F32 {
                Cast { to: DType::F16 }.cpu(&[o]).map(|mut v| v.remove(0))
            } else {
                Ok(o.clone())
            }
        })
        .collect()
}
