//! `argsort`: the stable ascending (or descending) order of keys along the
//! last axis, as u32 indices. A deterministic LSD radix sort
//! (shaders/sort.wgsl) and the building block of the spatial grids, the
//! scatter-adds and NMS of the point-cloud ops.
//!
//! Pinned: stable (equal keys keep index order, also when descending); f32
//! order is -inf < ... < -0 < +0 < ... < +inf < NaN (every NaN equal).

use super::kernel::u32_of;
use super::testdata::{ints, normal, uints};
use super::uniforms::{RadixParams, SegmentParams, SortPrepParams};
use super::{AttrSpec, Attrs, Dispatch, EncodeCtx, Op, OpRef, OpSpec, Sample, Slot, Tol, expect_inputs};
use crate::graph::{Graph, ValueId};
use crate::shader_codes::ShaderCode;
use crate::tensor::{DType, Data, Tensor, TensorInfo};
use crate::{Result, shader_codes, shape_err};
use std::sync::Arc;

/// Elements per radix block (shaders/sort.wgsl: BLOCK).
const BLOCK: usize = 1024;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Argsort {
    pub descending: bool,
    /// Only the low `key_bits` bits of u32 keys matter (fewer radix passes); 32 otherwise.
    pub key_bits: u32,
}

/// The u32 whose unsigned order is the keys' order (see the pinned rules).
pub fn sortable_key(bits: u32, dtype: DType, descending: bool) -> u32 {
    let k = match dtype {
        DType::I32 => bits ^ 0x8000_0000,
        DType::F32 => {
            let b = if bits & 0x7fff_ffff > 0x7f80_0000 { 0x7fc0_0000 } else { bits };
            if b & 0x8000_0000 != 0 { !b } else { b | 0x8000_0000 }
        }
        _ => bits,
    };
    if descending { !k } else { k }
}

impl Argsort {
    fn bits(&self, dtype: DType) -> u32 {
        if dtype == DType::U32 && !self.descending { self.key_bits.clamp(1, 32) } else { 32 }
    }
}

/// Radix passes over `bits` bits of keys in scratch (keys_a, vals_a), ping-ponging
/// with (keys_b, vals_b); returns the dispatches and whether the result ended in the b pair.
/// `first` marks whether the first pass should take payloads as element indices.
pub fn radix_passes(
    cx: &EncodeCtx,
    n: usize,
    bits: u32,
    slots: [Slot; 5],
    first: bool,
) -> Result<(Vec<Dispatch>, bool)> {
    let [ka, va, kb, vb, counts] = slots;
    let n_blocks = n.div_ceil(BLOCK);
    let groups = cx.grid(n_blocks, 1);
    let mut v = Vec::new();
    let mut in_b = false;
    for pass in 0..bits.div_ceil(8) {
        let p = RadixParams {
            n: u32_of(n, "elements")?,
            shift: 8 * pass,
            n_blocks: n_blocks as u32,
            first: (first && pass == 0) as u32,
        };
        let (sk, sv, dk, dv) = if in_b { (kb, vb, ka, va) } else { (ka, va, kb, vb) };
        v.push(Dispatch::new("sort", "radix_count").uniforms(p).read(sk).write(counts).groups(groups));
        v.push(Dispatch::new("sort", "radix_scan").uniforms(p).write(counts).groups([1, 1, 1]));
        v.push(
            Dispatch::new("sort", "radix_scatter")
                .uniforms(p)
                .read(sk)
                .read(sv)
                .read(counts)
                .write(dk)
                .write(dv)
                .groups(groups),
        );
        in_b = !in_b;
    }
    Ok((v, in_b))
}

/// Scratch of a radix sort of n elements: two key and two payload buffers, the counts.
pub fn radix_scratch(n: usize) -> Vec<TensorInfo> {
    let n1 = n.max(1);
    let mut v = vec![TensorInfo::new(DType::U32, [n1]); 4];
    v.push(TensorInfo::new(DType::U32, [256 * n1.div_ceil(BLOCK)]));
    v
}

/// Sorts `n` u32 keys in `keys_slot` (values below `n_keys`; larger ones have
/// no segment) and finds each key's segment of sorted positions. Scratch
/// from `base`: the radix buffers (`radix_scratch(n)`), then seg_start and
/// seg_end (`n_keys` each). Returns the dispatches and the slot of the sorted
/// payloads (original positions).
pub fn sort_segments(
    cx: &EncodeCtx,
    n: usize,
    n_keys: usize,
    keys_slot: Slot,
    base: usize,
) -> Result<(Vec<Dispatch>, Slot)> {
    let s = |i: usize| Slot::Scratch(base + i);
    let bits = (32 - (n_keys as u32).leading_zeros()).max(1);
    let mut v = Vec::new();
    // The radix passes read their keys from scratch 0: copy them there (payloads start as indices).
    v.push(
        Dispatch::new("sort", "sort_prepare")
            .uniforms(SortPrepParams {
                n: u32_of(n, "elements")?,
                kind: KeyKind::U32.code(),
                descending: 0,
                row_len: 1,
                // Keys past the segments all become n_keys, which the passes' bits still hold: a larger
                // key sorted by its low bits alone would land among (and split) the segments.
                key_limit: u32_of(n_keys, "keys")?,
                ..Default::default()
            })
            .read(keys_slot)
            .write(s(0))
            .groups(cx.grid(n, 256)),
    );
    let (passes, in_b) = radix_passes(cx, n, bits, [s(0), s(1), s(2), s(3), s(4)], true)?;
    v.extend(passes);
    let (keys, vals) = if in_b { (s(2), s(3)) } else { (s(0), s(1)) };
    let (start, end) = (s(5), s(6));
    // segments_clear reads no uniforms.
    v.push(Dispatch::new("sort", "segments_clear").write(start).groups(cx.grid(n_keys, 256)));
    v.push(Dispatch::new("sort", "segments_clear").write(end).groups(cx.grid(n_keys, 256)));
    let sp = SegmentParams { n: n as u32, n_keys: u32_of(n_keys, "keys")?, _p0: 0, _p1: 0 };
    v.push(
        Dispatch::new("sort", "segments_mark").uniforms(sp).read(keys).write(start).write(end).groups(cx.grid(n, 256)),
    );
    Ok((v, vals))
}

/// Scratch of `sort_segments`.
pub fn segments_scratch(n: usize, n_keys: usize) -> Vec<TensorInfo> {
    let mut v = radix_scratch(n);
    v.push(TensorInfo::new(DType::U32, [n_keys.max(1)]));
    v.push(TensorInfo::new(DType::U32, [n_keys.max(1)]));
    v
}

impl Op for Argsort {
    fn name(&self) -> &'static str {
        "argsort"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("argsort", inputs, 1, 1)?;
        let k = &inputs[0];
        if k.dtype == DType::F16 || k.shape.rank() == 0 {
            return Err(shape_err!("argsort: keys are {k}, expected u32, i32 or f32 with at least one dim"));
        }
        u32_of(k.numel(), "elements")?;
        Ok(vec![TensorInfo::new(DType::U32, k.shape.clone())])
    }
    fn scratch(&self, inputs: &[TensorInfo], _outputs: &[TensorInfo]) -> Vec<TensorInfo> {
        radix_scratch(inputs[0].numel())
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let t = inputs[0];
        let row = *t.dims().last().expect("rank >= 1");
        let n = t.numel();
        let mask = if self.bits(t.dtype()) >= 32 { u32::MAX } else { (1u32 << self.bits(t.dtype())) - 1 };
        let keys: Vec<u32> = (0..n).map(|i| sortable_key(t.bits(i), t.dtype(), self.descending) & mask).collect();
        let mut out = Vec::with_capacity(n);
        for r in 0..n / row.max(1) {
            let mut idx: Vec<u32> = (0..row as u32).collect();
            idx.sort_by_key(|&i| keys[r * row + i as usize]); // stable
            out.extend(idx);
        }
        Ok(vec![Tensor::new(t.shape().clone(), Data::U32(out))?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let k = &cx.inputs[0];
        let n = k.numel();
        if n == 0 {
            return Ok(Vec::new());
        }
        let row = *k.shape.dims().last().expect("rank >= 1");
        let kind = match k.dtype {
            DType::I32 => KeyKind::I32,
            DType::F32 => KeyKind::F32,
            _ => KeyKind::U32,
        };
        sort_rows(cx, n, row, kind, self.descending, self.bits(k.dtype), Slot::In(0), 0, Slot::Out(0))
    }
}

shader_codes! {
    /// How `sort_rows` reads its keys (sort.wgsl's `PrepParams.kind`).
    #[derive(Clone, Copy, Debug, PartialEq, Eq)]
    pub enum KeyKind in "sort" {
        U32 = 0 => "KEY_U32",
        I32 = 1 => "KEY_I32",
        F32 = 2 => "KEY_F32",
    }
}

/// The dispatches of a stable argsort of `n` keys (rows of `row`) from
/// `keys` into `out` (indices within each row), with `radix_scratch(n)` at
/// scratch `base`.
#[allow(clippy::too_many_arguments)]
pub fn sort_rows(
    cx: &EncodeCtx,
    n: usize,
    row: usize,
    kind: KeyKind,
    descending: bool,
    bits: u32,
    keys: Slot,
    base: usize,
    out: Slot,
) -> Result<Vec<Dispatch>> {
    let rows = n / row.max(1);
    let prep = SortPrepParams {
        n: u32_of(n, "elements")?,
        kind: kind.code(),
        descending: descending as u32,
        row_len: u32_of(row, "row")?,
        ..Default::default()
    };
    let s = |i| Slot::Scratch(base + i);
    let mut v =
        vec![Dispatch::new("sort", "sort_prepare").uniforms(prep).read(keys).write(s(0)).groups(cx.grid(n, 256))];
    let (passes, in_b) = radix_passes(cx, n, bits, [s(0), s(1), s(2), s(3), s(4)], true)?;
    v.extend(passes);
    // Where the sorted (keys, payloads) are now, and the free pair.
    let (sorted_keys, mut vals) = if in_b { (s(2), s(3)) } else { (s(0), s(1)) };
    let (free_keys, free_vals) = if in_b { (s(0), s(1)) } else { (s(2), s(3)) };
    if rows > 1 {
        // Then by row, stably, so each row's elements stay in key order:
        // the row of each payload becomes the key in the free key buffer.
        let p = SortPrepParams { n: n as u32, row_len: row as u32, ..Default::default() };
        v.push(Dispatch::new("sort", "sort_rekey").uniforms(p).read(vals).write(free_keys).groups(cx.grid(n, 256)));
        let row_bits = (32 - ((rows - 1) as u32).leading_zeros()).max(1);
        let slots = [free_keys, vals, sorted_keys, free_vals, s(4)];
        let (passes, ended_in_b) = radix_passes(cx, n, row_bits, slots, false)?;
        v.extend(passes);
        vals = if ended_in_b { slots[3] } else { slots[1] };
    }
    v.push(
        Dispatch::new("sort", "sort_finish")
            .uniforms(SortPrepParams { n: n as u32, row_len: row as u32, ..Default::default() })
            .read(vals)
            .write(out)
            .groups(cx.grid(n, 256)),
    );
    Ok(v)
}

impl Graph {
    /// The stable order of `keys` along the last axis (u32 indices).
    pub fn argsort(&mut self, keys: ValueId, descending: bool) -> Result<ValueId> {
        self.apply1(Arc::new(Argsort { descending, key_bits: 32 }), &[keys])
    }
}

pub fn specs() -> Vec<OpSpec> {
    vec![OpSpec {
        name: "argsort",
        summary: "stable order of keys along the last axis (radix sort; u32, i32, f32)",
        inputs: &["keys"],
        outputs: &["indices"],
        attrs: &[
            AttrSpec { name: "descending", doc: "bool = false" },
            AttrSpec { name: "key_bits", doc: "integer = 32 (u32 keys: only the low bits count)" },
        ],
        build: |a: &Attrs| -> Result<OpRef> {
            let bits = a.usize("key_bits", 32)?;
            if bits == 0 || bits > 32 {
                return Err(crate::Error::Attr("argsort: key_bits must be 1..32".into()));
            }
            Ok(Arc::new(Argsort { descending: a.bool("descending", false)?, key_bits: bits as u32 }))
        },
    }]
}

pub fn samples() -> Vec<Sample> {
    let mut v = Vec::new();
    let shapes: [&[usize]; 6] = [&[1], &[7], &[256], &[1000], &[3, 257], &[70_001]];
    for (k, s) in shapes.iter().enumerate() {
        for descending in [false, true] {
            let seed = 1400 + 10 * k as u64;
            // Few distinct values, so stability is exercised.
            let cases =
                [("u32", uints(*s, 50, seed)), ("i32", ints(*s, -20, 20, seed + 1)), ("f32", normal(*s, seed + 2))];
            for (what, keys) in cases {
                v.push(Sample {
                    name: format!("argsort {what} {s:?} descending={descending}"),
                    op: Arc::new(Argsort { descending, key_bits: 32 }),
                    inputs: vec![keys],
                    tol: Tol::EXACT,
                    edge_case: false,
                });
            }
        }
    }
    let special =
        Tensor::from_f32([8], vec![0.0, -0.0, f32::NAN, f32::INFINITY, f32::NEG_INFINITY, 1.0, -f32::NAN, -1.0])
            .expect("8");
    v.push(Sample {
        name: "argsort f32 specials".into(),
        op: Arc::new(Argsort { descending: false, key_bits: 32 }),
        inputs: vec![special],
        tol: Tol::EXACT,
        edge_case: false,
    });
    v.push(Sample {
        name: "argsort u32 12-bit keys".into(),
        op: Arc::new(Argsort { descending: false, key_bits: 12 }),
        inputs: vec![uints([5000], 4096, 1490)],
        tol: Tol::EXACT,
        edge_case: false,
    });
    v
}
