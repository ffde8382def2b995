//! What an op hands the GPU executor: dispatches of WGSL entry points with
//! their uniforms and buffer bindings; and the shape helpers the encoders of
//! several families share (NumPy broadcasting, dim coalescing, grids).

use super::uniforms::UniformBlock;
use crate::Result;
use crate::shader_codes::ShaderCode;
use crate::shape_err;
use crate::tensor::{Shape, TensorInfo};
use std::sync::Arc;

/// Bytes reserved for one dispatch's uniforms (64 words). Every shader's
/// uniform struct must fit (tests/uniforms.rs checks the structs); the
/// executor checks the words it is given.
pub const PARAMS_BYTES: usize = 256;
/// Most dims a kernel's uniforms carry (two vec4<u32>).
pub const MAX_RANK: usize = 8;

/// Loop iterations one invocation may run per dispatch. llvmpipe (Mesa's
/// gallivm) ends every loop of an invocation once 65535 iterations have run
/// in total, shared by all its loops, and says nothing: results are silently
/// cut short. Kernels whose loops grow with the data split the work into
/// dispatch chunks of at most this many iterations, or refuse sizes beyond it.
pub const LOOP_BUDGET: usize = 50_000;

/// Which buffer a binding refers to, relative to the node.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Slot {
    In(usize),
    Out(usize),
    Scratch(usize),
    /// The node's k-th packed input range (`Op::packed_inputs`): every
    /// member at once, laid out by `pack_layout`.
    Pack(usize),
    /// The node's fault words (`FAULT_WORDS` u32, zeroed before every run):
    /// word 0 is a fault code the executor turns into an error after the run
    /// (`Op::fault_message`), so a kernel that cannot finish fails loudly
    /// instead of returning a partial answer; the other words are the op's
    /// own run-time counters (e.g. a work estimate).
    Fault,
}

/// u32 words of one node's fault region (`Slot::Fault`); 256 bytes, so every
/// region starts on the storage offset alignment.
pub const FAULT_WORDS: usize = 64;

/// Members of a packed input range start on this byte boundary (WebGPU's
/// largest storage offset alignment, so a member can also be bound alone).
pub const PACK_ALIGN: u64 = 256;

/// Byte offsets of the members of a packed range and the pack's whole size.
/// The gaps between members are zero (the plan gives packs buffers of their
/// own that nothing else writes), so a kernel may run over the whole pack.
pub fn pack_layout(members: &[TensorInfo]) -> (Vec<u64>, u64) {
    let mut at = 0u64;
    let offsets = members
        .iter()
        .map(|m| {
            let o = at;
            at += m.gpu_bytes().next_multiple_of(PACK_ALIGN);
            o
        })
        .collect();
    (offsets, at.max(PACK_ALIGN))
}

/// A storage binding: `@binding(1 + position)` in the shader. Binding 0 is
/// always the uniform block.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Binding {
    pub slot: Slot,
    pub write: bool,
}

impl Binding {
    pub fn read(slot: Slot) -> Binding {
        Binding { slot, write: false }
    }
    pub fn write(slot: Slot) -> Binding {
        Binding { slot, write: true }
    }
}

/// One `dispatch_workgroups` of one entry point.
#[derive(Clone, Debug, PartialEq)]
pub struct Dispatch {
    /// The shader family: shaders/<shader>.wgsl, or the family of a generated kernel.
    pub shader: &'static str,
    /// WGSL generated at run time (fused kernels), cached by its text; None for files.
    pub generated: Option<Arc<str>>,
    pub entry: &'static str,
    /// Pipeline-overridable constants; part of the pipeline key.
    pub constants: Vec<(&'static str, f64)>,
    /// The uniform words (bound at `@binding(0)`).
    pub params: Vec<u32>,
    /// The Rust struct `params` came from (`uniforms`); None for word-by-word
    /// uniforms and for entry points that read none. tests/uniforms.rs checks
    /// it is the block each entry point reads.
    pub uniform_block: Option<&'static str>,
    pub bindings: Vec<Binding>,
    pub workgroups: [u32; 3],
}

impl Dispatch {
    pub fn new(shader: &'static str, entry: &'static str) -> Dispatch {
        Dispatch {
            shader,
            generated: None,
            entry,
            constants: Vec::new(),
            params: Vec::new(),
            uniform_block: None,
            bindings: Vec::new(),
            workgroups: [1, 1, 1],
        }
    }
    /// A dispatch of a kernel generated at run time: `source` is its whole WGSL.
    pub fn generated(family: &'static str, source: Arc<str>, entry: &'static str) -> Dispatch {
        Dispatch { generated: Some(source), ..Dispatch::new(family, entry) }
    }
    /// Switches to another entry point of the same shader.
    pub fn entry_point(mut self, entry: &'static str) -> Dispatch {
        self.entry = entry;
        self
    }
    pub fn constant(mut self, name: &'static str, v: f64) -> Dispatch {
        self.constants.push((name, v));
        self
    }
    /// Sets the override constant `name` to an op code (a `shader_codes!`
    /// enum, whose values the shader knows by name).
    pub fn code<C: ShaderCode>(self, name: &'static str, c: C) -> Dispatch {
        self.constant(name, c.code() as f64)
    }
    /// The dispatch's uniforms: the shader's uniform block as its Rust struct.
    /// Panics when the block is not one of this dispatch's shader (a slip
    /// that would otherwise feed one struct's words to another's fields).
    pub fn uniforms<T: UniformBlock>(mut self, p: T) -> Dispatch {
        assert!(
            T::LAYOUT.shaders.contains(&self.shader),
            "{} is a uniform block of {:?}, not of {}",
            T::LAYOUT.rust_name,
            T::LAYOUT.shaders,
            self.shader
        );
        self.params = bytemuck::cast_slice(std::slice::from_ref(&p)).to_vec();
        self.uniform_block = Some(T::LAYOUT.rust_name);
        self
    }
    /// Uniforms of a kernel whose block is an `array<vec4<u32>, N>` that
    /// varies with the kernel (generated at run time), word by word.
    pub fn uniform_words(mut self, w: UniformWords) -> Dispatch {
        self.params = w.0;
        self
    }
    pub fn read(mut self, slot: Slot) -> Dispatch {
        self.bindings.push(Binding::read(slot));
        self
    }
    pub fn write(mut self, slot: Slot) -> Dispatch {
        self.bindings.push(Binding::write(slot));
        self
    }
    pub fn groups(mut self, g: [u32; 3]) -> Dispatch {
        self.workgroups = g;
        self
    }
    /// True when the dispatch has no work (an empty tensor): the executor skips it.
    pub fn is_empty(&self) -> bool {
        self.workgroups.contains(&0)
    }
}

/// What the adapter offers that kernels may choose by.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Caps {
    pub max_workgroups_per_dim: u32,
    pub shader_f16: bool,
    pub subgroups: bool,
    /// The smallest subgroup the adapter may run (0 without subgroups).
    pub subgroup_min: u32,
}

impl Caps {
    /// Lanes that share loads through `subgroupBroadcast` in generated
    /// kernels: 8 where every subgroup has at least 8 lanes, else 0 (then
    /// each lane loads for itself).
    pub fn broadcast_lanes(&self) -> usize {
        if self.subgroups && self.subgroup_min >= 8 { 8 } else { 0 }
    }
}

impl Default for Caps {
    /// The WebGPU defaults: what every adapter has.
    fn default() -> Caps {
        Caps { max_workgroups_per_dim: 65535, shader_f16: false, subgroups: false, subgroup_min: 0 }
    }
}

/// The shapes an op's dispatches are built for.
pub struct EncodeCtx<'a> {
    pub inputs: &'a [TensorInfo],
    pub outputs: &'a [TensorInfo],
    pub caps: Caps,
}

impl EncodeCtx<'_> {
    /// Workgroups for `threads` invocations of a 1-D kernel with `wg` lanes per
    /// group, folded into y when x would exceed the adapter's limit. Kernels
    /// rebuild the linear index as `gid.x + gid.y * num_workgroups.x * wg`.
    pub fn grid(&self, threads: usize, wg: u32) -> [u32; 3] {
        grid_1d(threads, wg, self.caps.max_workgroups_per_dim)
    }
}

/// NumPy broadcasting of two shapes.
pub fn broadcast_shape(a: &Shape, b: &Shape) -> Option<Shape> {
    let r = a.rank().max(b.rank());
    let mut out = vec![0; r];
    for i in 0..r {
        let da = if i + a.rank() >= r { a.dims()[i + a.rank() - r] } else { 1 };
        let db = if i + b.rank() >= r { b.dims()[i + b.rank() - r] } else { 1 };
        out[i] = match (da, db) {
            (x, y) if x == y => x,
            (1, y) => y,
            (x, 1) => x,
            _ => return None,
        };
    }
    Some(Shape::new(out))
}

/// Element strides of `input` read under broadcasting to `out` (0 on broadcast dims).
pub fn broadcast_strides(input: &Shape, out: &Shape) -> Vec<usize> {
    let r = out.rank();
    let s = input.strides();
    (0..r)
        .map(|i| {
            if i + input.rank() < r {
                return 0;
            }
            let k = i + input.rank() - r;
            if input.dims()[k] == 1 { 0 } else { s[k] }
        })
        .collect()
}

/// Drops size-1 dims and merges neighbours that are contiguous in every
/// operand, so that most broadcasts index with one or two dims.
pub fn coalesce(dims: &[usize], strides: &[Vec<usize>]) -> (Vec<usize>, Vec<Vec<usize>>) {
    let mut d: Vec<usize> = Vec::new();
    let mut s: Vec<Vec<usize>> = vec![Vec::new(); strides.len()];
    for i in 0..dims.len() {
        if dims[i] == 1 {
            continue;
        }
        let mergeable =
            !d.is_empty() && strides.iter().zip(&s).all(|(st, acc)| *acc.last().expect("non-empty") == st[i] * dims[i]);
        if mergeable {
            let last = d.len() - 1;
            d[last] *= dims[i];
            for (k, st) in strides.iter().enumerate() {
                s[k][last] = st[i];
            }
        } else {
            d.push(dims[i]);
            for (k, st) in strides.iter().enumerate() {
                s[k].push(st[i]);
            }
        }
    }
    (d, s)
}

/// Workgroups for a row kernel with 256-lane workgroups: x spans a row of
/// `inner` elements, y and z hold the `rows` rows (row = y + z * groups_y).
pub fn row_grid_3d(rows: usize, inner: usize, max_dim: u32) -> Result<[u32; 3]> {
    if rows == 0 || inner == 0 {
        return Ok([0, 1, 1]);
    }
    let max = max_dim as usize;
    let x = inner.div_ceil(256);
    let y = rows.min(max);
    let z = rows.div_ceil(y);
    if x > max || z > max {
        return Err(shape_err!("{rows} rows of {inner} exceed the dispatch grid"));
    }
    Ok([x as u32, y as u32, z as u32])
}

pub fn grid_1d(threads: usize, wg: u32, max_dim: u32) -> [u32; 3] {
    let groups = threads.div_ceil(wg as usize) as u64;
    if groups == 0 {
        return [0, 1, 1];
    }
    let x = groups.min(max_dim as u64);
    let y = groups.div_ceil(x);
    [x as u32, y.min(u32::MAX as u64) as u32, 1]
}

/// The uniform words of a generated kernel whose block is an
/// `array<vec4<u32>, N>` with N depending on the kernel (fused chains, the
/// strided copies and slice gradients of layout.rs): its layout is the
/// generator's, word by word, so there is no struct to name it. Every other
/// kernel takes its typed block (`ops::uniforms`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct UniformWords(pub Vec<u32>);

impl UniformWords {
    pub fn new() -> UniformWords {
        UniformWords(Vec::new())
    }
    pub fn u32(mut self, v: u32) -> UniformWords {
        self.0.push(v);
        self
    }
    pub fn i32(self, v: i32) -> UniformWords {
        self.u32(v as u32)
    }
    pub fn f32(self, v: f32) -> UniformWords {
        self.u32(v.to_bits())
    }
    /// Pads to a 16-byte boundary (the next vec4).
    pub fn align4(mut self) -> UniformWords {
        while !self.0.len().is_multiple_of(4) {
            self.0.push(0);
        }
        self
    }
}

/// A size as a u32 uniform, or an error naming what overflowed.
pub fn u32_of(v: usize, what: &str) -> Result<u32> {
    u32::try_from(v).map_err(|_| shape_err!("{what} = {v} exceeds the 32-bit index range of the kernels"))
}
