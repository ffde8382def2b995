//! Operators. A family lives in `src/ops/<family>.rs` and `shaders/<family>.wgsl`;
//! it is registered by one line in `registry()` and `samples()` below.
//!
//! Every op provides `infer` (shapes), `cpu` (the reference, the oracle),
//! `encode` (its dispatches) and conformance samples; see DESIGN.md.

pub mod anchors;
pub mod attrs;
pub mod boxes;
pub mod codes;
pub mod conv;
pub mod conv_direct;
pub mod kernel;
pub mod testdata;
pub mod uniforms;

pub mod adaptive_pool;
pub mod attentive_pool;
pub mod dog;
pub mod elementwise;
pub mod epilogue;
pub mod fill;
pub mod fused;
pub mod gather;
pub mod geometry;
pub mod half;
pub mod layout;
pub mod linear;
pub mod matmul;
pub mod neighbors;
pub mod norm;
pub mod normals;
pub mod optim;
pub mod pillars;
pub mod points;
pub mod pool;
pub mod random;
pub mod reduce;
pub mod resample;
pub mod se;
pub mod softmax;
pub mod sort;
pub mod symmetric_kp_loss;
pub mod vae;
pub mod xyz_maps;

pub use attrs::{AttrValue, Attrs};
pub use kernel::{Binding, Caps, Dispatch, EncodeCtx, Slot};

use crate::graph::{Graph, ValueId};
use crate::tensor::{Tensor, TensorInfo};
use crate::{Error, Result};
use std::fmt;
use std::sync::Arc;

/// One operator instance: its attributes are fixed, its input shapes are not.
pub trait Op: Send + Sync + fmt::Debug {
    /// The registry name (`percept op NAME`).
    fn name(&self) -> &'static str;

    /// What profiles and errors call this node: its name, or for a node
    /// the plan made (a fused kernel) what it stands for.
    fn label(&self) -> String {
        self.name().to_string()
    }

    /// Output dtypes and shapes, or an error naming the input and the shapes.
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>>;

    /// Scratch buffers the GPU kernels need (planned like intermediates).
    fn scratch(&self, _inputs: &[TensorInfo], _outputs: &[TensorInfo]) -> Vec<TensorInfo> {
        Vec::new()
    }

    /// The CPU reference: plain loops, the oracle for the kernels.
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>>;

    /// The dispatches that compute the outputs on the GPU, in order.
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>>;

    /// The error of a run whose kernels wrote a fault code (non-zero) into
    /// word 0 of the node's `Slot::Fault` region; `words` is the whole region
    /// (the other words hold what the kernels recorded, e.g. an index). Only
    /// ops that bind `Slot::Fault` need to say more than this.
    fn fault_message(&self, words: &[u32]) -> String {
        format!("{}: a kernel reported fault code {}", self.label(), words[0])
    }

    /// Floating-point operations of one run (for `percept bench`); 0 if not meaningful.
    fn flops(&self, _inputs: &[TensorInfo]) -> f64 {
        0.0
    }

    /// Appends the nodes that compute the gradient of each input from the
    /// gradients of the outputs (None: that output gets no gradient).
    /// Returns one entry per input: None where the input gets no gradient
    /// (integer inputs, indices). Ops without a backward keep this default.
    fn backward(
        &self,
        _g: &mut Graph,
        _inputs: &[ValueId],
        _outputs: &[ValueId],
        _d_outputs: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        Err(Error::NotDifferentiable(self.name()))
    }

    /// An equivalent of this node for the GPU, made of other nodes (the
    /// plan's first lowering pass, before fusion): appends them to `g` and
    /// returns the values that stand for this node's outputs, in order; None
    /// keeps the node. batch_norm2d becomes its statistics pass plus an
    /// elementwise normalisation that fuses with the activation after it.
    /// The CPU executor always runs the node itself, so the replacement must
    /// compute the same values (within the node's tolerance).
    fn lower(&self, _g: &mut Graph, _inputs: &[ValueId]) -> Result<Option<Vec<ValueId>>> {
        Ok(None)
    }

    /// Some(byte offset) when output 0 is nothing but the bytes of input 0
    /// from that offset on (reshape, a contiguous slice): the GPU plan then
    /// lets the output alias the input's buffer instead of running a copy
    /// (`Plan`'s views). The CPU executor runs `cpu` as always.
    fn view(&self, _inputs: &[TensorInfo], _outputs: &[TensorInfo]) -> Option<u64> {
        None
    }

    /// Some(byte offset of each input) when output 0 is nothing but the
    /// inputs' bytes laid side by side at those offsets (a concat whose
    /// outer dims are all 1): the GPU plan may then have each input's
    /// producer write straight into its place in the output and drop this
    /// node (`Plan`'s placed inputs). The CPU executor runs `cpu` as always.
    fn placed_inputs(&self, _inputs: &[TensorInfo], _outputs: &[TensorInfo]) -> Option<Vec<u64>> {
        None
    }

    /// What the op computes per element, when it is an f32 elementwise map
    /// the GPU plan may fuse with its neighbours (src/graph/fusion.rs). The
    /// plan only fuses nodes whose inputs and output are all f32.
    fn elementwise(&self) -> Option<fused::Elementwise> {
        None
    }

    /// Ranges of inputs the GPU plan lays out back to back in one buffer of
    /// their own (`kernel::pack_layout`), so that one binding,
    /// `Slot::Pack(k)` for the k-th range, covers every member: a
    /// multi-tensor kernel (the optimizer's update over all parameters) then
    /// runs as one dispatch. The CPU executor passes the members one by one.
    fn packed_inputs(&self) -> Vec<std::ops::Range<usize>> {
        Vec::new()
    }

    /// Outputs written in place into an input's buffer, as (output, input)
    /// pairs. The input must be a parameter or state value (or an earlier
    /// in-place version of one); the node then runs for its side effect even
    /// though no graph output needs it. Optimizer updates use this.
    fn inplace(&self) -> Vec<(usize, usize)> {
        Vec::new()
    }

    /// Whether the kernel that writes output 0 can apply an elementwise
    /// epilogue as it writes (`encode_with_epilogue`): then the GPU plan
    /// folds the fused chain that alone reads output 0 into this node
    /// (src/graph/epilogue.rs), saving that chain's dispatch and a round
    /// trip of the output through memory.
    fn takes_epilogue(&self, _inputs: &[TensorInfo]) -> bool {
        false
    }

    /// `encode` with `epilogue` applied to every element of output 0 before
    /// it is stored; its inputs bind after this op's own bindings. Only
    /// called where `takes_epilogue` said yes.
    fn encode_with_epilogue(&self, _cx: &EncodeCtx, _epilogue: &fused::Epilogue) -> Result<Vec<Dispatch>> {
        Err(Error::Invalid(format!("{} takes no epilogue", self.name())))
    }
}

pub type OpRef = Arc<dyn Op>;

/// How an op appears in the registry: what `percept op --list` prints and how
/// `percept op NAME --attr ...` builds it.
pub struct OpSpec {
    pub name: &'static str,
    pub summary: &'static str,
    /// Input names in order; a trailing `?` marks an optional input, `...` a variadic one.
    pub inputs: &'static [&'static str],
    pub outputs: &'static [&'static str],
    pub attrs: &'static [AttrSpec],
    pub build: fn(&Attrs) -> Result<OpRef>,
}

pub struct AttrSpec {
    pub name: &'static str,
    /// Type and default as shown to users, e.g. "bool = false".
    pub doc: &'static str,
}

impl OpSpec {
    /// Builds the op after checking that every attribute given is one it knows.
    pub fn instantiate(&self, attrs: &Attrs) -> Result<OpRef> {
        for name in attrs.names() {
            if !self.attrs.iter().any(|a| a.name == name) {
                let known: Vec<&str> = self.attrs.iter().map(|a| a.name).collect();
                return Err(Error::Attr(format!(
                    "{}: unknown attribute '{name}' (known: {})",
                    self.name,
                    if known.is_empty() { "none".to_string() } else { known.join(", ") }
                )));
            }
        }
        (self.build)(attrs)
    }
}

/// Every op the engine has.
pub fn registry() -> Vec<OpSpec> {
    let mut v = Vec::new();
    v.extend(elementwise::specs());
    v.extend(fill::specs());
    v.extend(matmul::specs());
    v.extend(reduce::specs());
    v.extend(softmax::specs());
    v.extend(layout::specs());
    v.extend(gather::specs());
    v.extend(random::specs());
    v.extend(optim::specs());
    v.extend(conv::specs());
    v.extend(norm::specs());
    v.extend(pool::specs());
    v.extend(adaptive_pool::specs());
    v.extend(attentive_pool::specs());
    v.extend(symmetric_kp_loss::specs());
    v.extend(dog::specs());
    v.extend(resample::specs());
    v.extend(linear::specs());
    v.extend(sort::specs());
    v.extend(points::specs());
    v.extend(neighbors::specs());
    v.extend(pillars::specs());
    v.extend(geometry::specs());
    v.extend(normals::specs());
    v.extend(boxes::specs());
    v.extend(anchors::specs());
    v.extend(vae::specs());
    v.extend(se::specs());
    v.extend(xyz_maps::specs());
    v
}

/// Looks an op up by name.
pub fn spec(name: &str) -> Result<OpSpec> {
    registry()
        .into_iter()
        .find(|s| s.name == name)
        .ok_or_else(|| Error::Invalid(format!("unknown op '{name}' (percept op --list shows them all)")))
}

/// A conformance case: one op applied to fixed inputs, GPU checked against CPU.
pub struct Sample {
    pub name: String,
    pub op: OpRef,
    pub inputs: Vec<Tensor>,
    pub tol: Tol,
    /// The sample probes a pinned edge behaviour (extremes, ties, infinities,
    /// huge logits, a forced kernel tile) rather than a typical input: the
    /// conformance suite runs it; the gradient check, which needs a smooth
    /// point away from kinks and ties, skips it. Only samples of
    /// differentiable ops need to say so.
    pub edge_case: bool,
}

/// |gpu - cpu| <= abs + rel * |cpu| per element; NaN matches NaN, inf matches inf.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tol {
    pub abs: f64,
    pub rel: f64,
}

impl Tol {
    pub const EXACT: Tol = Tol { abs: 0.0, rel: 0.0 };
    pub fn new(abs: f64, rel: f64) -> Tol {
        Tol { abs, rel }
    }
}

/// Every op's conformance samples.
pub fn samples() -> Vec<Sample> {
    let mut v = Vec::new();
    v.extend(elementwise::samples());
    v.extend(fill::samples());
    v.extend(matmul::samples());
    v.extend(reduce::samples());
    v.extend(softmax::samples());
    v.extend(layout::samples());
    v.extend(gather::samples());
    v.extend(random::samples());
    v.extend(optim::samples());
    v.extend(conv::samples());
    v.extend(norm::samples());
    v.extend(pool::samples());
    v.extend(adaptive_pool::samples());
    v.extend(attentive_pool::samples());
    v.extend(symmetric_kp_loss::samples());
    v.extend(dog::samples());
    v.extend(resample::samples());
    v.extend(linear::samples());
    v.extend(sort::samples());
    v.extend(points::samples());
    v.extend(neighbors::samples());
    v.extend(pillars::samples());
    v.extend(geometry::samples());
    v.extend(normals::samples());
    v.extend(boxes::samples());
    v.extend(anchors::samples());
    v.extend(vae::samples());
    v.extend(se::samples());
    v.extend(xyz_maps::samples());
    v.extend(fused::samples());
    v.extend(epilogue::samples());
    v
}

/// Checks the number of inputs an op received.
pub fn expect_inputs(op: &str, inputs: &[TensorInfo], min: usize, max: usize) -> Result<()> {
    let n = inputs.len();
    if n < min || n > max {
        let want = if min == max { format!("{min}") } else { format!("{min} to {max}") };
        return Err(Error::Shape(format!("{op}: takes {want} inputs, got {n}")));
    }
    Ok(())
}
