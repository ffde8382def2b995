//! gather and scatter along an axis (ONNX Gather / torch.index_select and
//! their inverse, torch.index_copy / index_add). Kernels: shaders/gather.wgsl.
//!
//! gather(data, indices; axis): out = data.shape[:axis] + indices.shape +
//! data.shape[axis+1:], out[o, k.., i] = data[o, indices[k..], i].
//! scatter(data, indices, updates; axis, reduction): out = data with
//! out[o, indices[k], i] = updates[o, k, i] (assign: the last k wins) or
//! += updates[o, k, i] (add: summed in index order, deterministic).
//!
//! Pinned: indices are u32 or i32; negative i32 indices count from the end;
//! out-of-range indices read 0 in gather and are skipped in scatter.
//! Scatter is deterministic without float atomics: small problems visit
//! every index for every output element (cost outputs x indices); large
//! u32-indexed scatter-adds (a gather's backward over 131072 LiDAR points)
//! sort the indices first (stable radix sort, `sort_segments`) and sum each
//! target's segment, in the same index order: the bits are the same.

use super::codes::DTypeCode;
use super::kernel::{LOOP_BUDGET, u32_of};
use super::reduce::split_axis;
use super::sort::{segments_scratch, sort_segments};
use super::testdata::{ints, normal, uints};
use super::uniforms::GatherParams;
use super::{AttrSpec, Attrs, Dispatch, EncodeCtx, Op, OpRef, OpSpec, Sample, Slot, Tol, expect_inputs};
use crate::graph::{Graph, ValueId};
use crate::tensor::{DType, Data, Shape, Tensor, TensorInfo};
use crate::{Error, Result, shape_err};
use std::sync::Arc;

/// The index ranges of the dispatch chunks of a kernel that loops over all
/// `k` indices (at least one, possibly empty, range).
fn index_chunks(k: usize) -> impl Iterator<Item = (usize, usize)> {
    (0..k.div_ceil(LOOP_BUDGET).max(1)).map(move |c| (c * LOOP_BUDGET, ((c + 1) * LOOP_BUDGET).min(k)))
}

fn check_indices(op: &str, idx: &TensorInfo) -> Result<()> {
    if !matches!(idx.dtype, DType::U32 | DType::I32) {
        return Err(shape_err!("{op}: indices are {idx}, expected u32 or i32"));
    }
    Ok(())
}

fn check_data(op: &str, data: &TensorInfo) -> Result<()> {
    if data.dtype == DType::F16 {
        return Err(shape_err!("{op}: f16 data is not supported; cast to f32"));
    }
    Ok(())
}

/// Index values resolved against `len`: None when out of range.
fn resolve_all(t: &Tensor, len: usize) -> Result<Vec<Option<usize>>> {
    let n = len as i64;
    Ok(match t.data() {
        Data::U32(v) => v.iter().map(|&i| ((i as usize) < len).then_some(i as usize)).collect(),
        Data::I32(v) => v
            .iter()
            .map(|&i| {
                let r = if i < 0 { i as i64 + n } else { i as i64 };
                (0..n).contains(&r).then_some(r as usize)
            })
            .collect(),
        _ => return Err(shape_err!("indices must be u32 or i32")),
    })
}

/// The indexed shape: data.shape[:axis] + indices.shape + data.shape[axis+1:].
fn indexed_shape(data: &Shape, axis: usize, idx: &Shape) -> Shape {
    let mut d = data.dims()[..axis].to_vec();
    d.extend_from_slice(idx.dims());
    d.extend_from_slice(&data.dims()[axis + 1..]);
    Shape::new(d)
}

#[derive(Debug, Clone)]
pub struct Gather {
    pub axis: i64,
}

impl Op for Gather {
    fn name(&self) -> &'static str {
        "gather"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("gather", inputs, 2, 2)?;
        check_data("gather", &inputs[0])?;
        check_indices("gather", &inputs[1])?;
        let axis = inputs[0].shape.axis(self.axis, "gather")?;
        Ok(vec![TensorInfo::new(inputs[0].dtype, indexed_shape(&inputs[0].shape, axis, &inputs[1].shape))])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (data, idx) = (inputs[0], inputs[1]);
        let axis = data.shape().axis(self.axis, "gather")?;
        let (outer, len, inner) = split_axis(data.shape(), axis);
        let ks = resolve_all(idx, len)?;
        // Out-of-range indices read 0: gather from data with a zero appended.
        let zero = Data::zeros(data.dtype(), 1);
        let padded = Data::concat(&[data.data(), &zero]).ok_or_else(|| shape_err!("gather: dtype"))?;
        let mut pick = Vec::with_capacity(outer * ks.len() * inner);
        for o in 0..outer {
            for k in &ks {
                for i in 0..inner {
                    pick.push(k.map_or(data.numel(), |j| (o * len + j) * inner + i));
                }
            }
        }
        Ok(vec![Tensor::new(indexed_shape(data.shape(), axis, idx.shape()), padded.gather(&pick))?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let axis = cx.inputs[0].shape.axis(self.axis, "gather")?;
        let (outer, len, inner) = split_axis(&cx.inputs[0].shape, axis);
        let k = cx.inputs[1].numel();
        let n = cx.outputs[0].numel();
        u32_of(cx.inputs[0].numel(), "data elements")?;
        let params = GatherParams {
            outer: u32_of(outer, "outer")?,
            len: u32_of(len, "axis length")?,
            inner: u32_of(inner.max(1), "inner")?,
            k_count: u32_of(k.max(1), "indices")?,
            n: u32_of(n, "elements")?,
            signed_idx: (cx.inputs[1].dtype == DType::I32) as u32,
            k0: 0,
            k1: 0,
        };
        Ok(vec![
            Dispatch::new("gather", "gather_main")
                .uniforms(params)
                .read(Slot::In(0))
                .read(Slot::In(1))
                .write(Slot::Out(0))
                .groups(cx.grid(n, 256)),
        ])
    }
    /// d data = dy scattered (added) back to the rows it was read from,
    /// deterministically; indices get no gradient.
    fn backward(
        &self,
        g: &mut Graph,
        inputs: &[ValueId],
        _outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        let Some(dy) = d[0] else { return Ok(vec![None, None]) };
        let (data, idx) = (inputs[0], inputs[1]);
        if g.dtype(data) != DType::F32 {
            return Ok(vec![None, None]);
        }
        let zeros = g.fill(0.0, DType::F32, g.shape(data).clone())?;
        Ok(vec![Some(g.scatter(zeros, idx, dy, self.axis, true)?), None])
    }
}

#[derive(Debug, Clone)]
pub struct Scatter {
    pub axis: i64,
    pub add: bool,
}

/// Above this many (output element, index) visits a u32 scatter-add sorts its indices.
pub const SORTED_SCATTER_MIN_WORK: usize = 1 << 24;

impl Scatter {
    fn sorted(&self, inputs: &[TensorInfo]) -> bool {
        self.add
            && inputs[1].dtype == DType::U32
            && inputs[0].numel().saturating_mul(inputs[1].numel()) > SORTED_SCATTER_MIN_WORK
    }
}

impl Op for Scatter {
    fn name(&self) -> &'static str {
        "scatter"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("scatter", inputs, 3, 3)?;
        let (data, idx, upd) = (&inputs[0], &inputs[1], &inputs[2]);
        check_data("scatter", data)?;
        check_indices("scatter", idx)?;
        let axis = data.shape.axis(self.axis, "scatter")?;
        let want = indexed_shape(&data.shape, axis, &idx.shape);
        if upd.dtype != data.dtype || upd.shape != want {
            return Err(shape_err!(
                "scatter: updates are {upd}, expected {}{want} (data.shape[:axis] + indices.shape + \
                    data.shape[axis+1:])",
                data.dtype
            ));
        }
        Ok(vec![data.clone()])
    }
    fn scratch(&self, inputs: &[TensorInfo], _outputs: &[TensorInfo]) -> Vec<TensorInfo> {
        if !self.sorted(inputs) {
            return Vec::new();
        }
        let axis = inputs[0].shape.axis(self.axis, "scatter").unwrap_or(0);
        let (_, len, _) = split_axis(&inputs[0].shape, axis);
        segments_scratch(inputs[1].numel(), len)
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (data, idx, upd) = (inputs[0], inputs[1], inputs[2]);
        let axis = data.shape().axis(self.axis, "scatter")?;
        let (outer, len, inner) = split_axis(data.shape(), axis);
        let ks = resolve_all(idx, len)?;
        let kc = ks.len();
        let mut out = data.data().clone();
        for o in 0..outer {
            for (k, j) in ks.iter().enumerate() {
                let Some(j) = j else { continue };
                for i in 0..inner {
                    let (d, u) = ((o * len + j) * inner + i, (o * kc + k) * inner + i);
                    match (&mut out, upd.data()) {
                        (Data::F32(a), Data::F32(b)) => a[d] = if self.add { a[d] + b[u] } else { b[u] },
                        (Data::I32(a), Data::I32(b)) => a[d] = if self.add { a[d].wrapping_add(b[u]) } else { b[u] },
                        (Data::U32(a), Data::U32(b)) => a[d] = if self.add { a[d].wrapping_add(b[u]) } else { b[u] },
                        _ => return Err(shape_err!("scatter: data and updates dtypes differ")),
                    }
                }
            }
        }
        Ok(vec![Tensor::new(data.shape().clone(), out)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let axis = cx.inputs[0].shape.axis(self.axis, "scatter")?;
        let (outer, len, inner) = split_axis(&cx.inputs[0].shape, axis);
        let k = cx.inputs[1].numel();
        let n = cx.outputs[0].numel();
        u32_of(cx.inputs[2].numel(), "update elements")?;
        let dt = DTypeCode::from(cx.inputs[0].dtype);
        let params = GatherParams {
            outer: u32_of(outer, "outer")?,
            len: u32_of(len, "axis length")?,
            inner: u32_of(inner.max(1), "inner")?,
            k_count: u32_of(k, "indices")?,
            n: u32_of(n, "elements")?,
            signed_idx: (cx.inputs[1].dtype == DType::I32) as u32,
            k0: 0,
            k1: 0,
        };
        if self.sorted(cx.inputs) {
            // Sort the indices, then each output element sums its target's segment
            // (chunks of LOOP_BUDGET segment positions per dispatch).
            let (mut v, order) = sort_segments(cx, k, len, Slot::In(1), 0)?;
            for (k0, k1) in index_chunks(k) {
                v.push(
                    Dispatch::new("gather", "scatter_add_sorted")
                        .code("DT", dt)
                        .uniforms(GatherParams { k0: k0 as u32, k1: k1 as u32, ..params })
                        .read(Slot::In(0))
                        .read(order)
                        .read(Slot::In(2))
                        .read(Slot::Scratch(5))
                        .read(Slot::Scratch(6))
                        .write(Slot::Out(0))
                        .groups(cx.grid(n, 256)),
                );
            }
            return Ok(v);
        }
        // Chunks of indices, one dispatch each (llvmpipe's loop budget); later chunks add to the output.
        index_chunks(k)
            .map(|(k0, k1)| {
                Dispatch::new("gather", "scatter_main")
                    .constant("ADD", if self.add { 1.0 } else { 0.0 })
                    .code("DT", dt)
                    .uniforms(GatherParams { k0: k0 as u32, k1: k1 as u32, ..params })
                    .read(Slot::In(0))
                    .read(Slot::In(1))
                    .read(Slot::In(2))
                    .write(Slot::Out(0))
                    .groups(cx.grid(n, 256))
            })
            .map(Ok)
            .collect()
    }
    fn backward(
        &self,
        g: &mut Graph,
        inputs: &[ValueId],
        _outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        let Some(dy) = d[0] else { return Ok(vec![None, None, None]) };
        let (data, idx, upd) = (inputs[0], inputs[1], inputs[2]);
        if g.dtype(data) != DType::F32 {
            return Ok(vec![None, None, None]);
        }
        if self.add {
            // out = data + scattered updates: d data = dy, d updates = dy read back at the indices.
            return Ok(vec![Some(dy), None, Some(g.gather(dy, idx, self.axis)?)]);
        }
        let v = g.apply(Arc::new(ScatterBackward { axis: self.axis }), &[idx, dy, upd])?;
        Ok(vec![Some(v[0]), None, Some(v[1])])
    }
}

/// The backward of `scatter` with reduction none: d data is dy where no
/// valid index wrote, 0 where one did; d updates is dy at the target for the
/// index that won (the last one hitting that target), 0 for overwritten ones.
/// Inputs (indices, dy, updates); updates gives the shape only. Three
/// dispatches: the winning index per target into scratch, then each gradient.
#[derive(Debug, Clone)]
pub struct ScatterBackward {
    pub axis: i64,
}

impl ScatterBackward {
    /// The last index position writing each target along the axis (None: no writer).
    fn winners(idx: &Tensor, len: usize) -> Result<Vec<Option<usize>>> {
        let mut last = vec![None; len];
        for (k, j) in resolve_all(idx, len)?.into_iter().enumerate() {
            if let Some(j) = j {
                last[j] = Some(k);
            }
        }
        Ok(last)
    }
}

impl Op for ScatterBackward {
    fn name(&self) -> &'static str {
        "scatter_backward"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("scatter_backward", inputs, 3, 3)?;
        let (idx, dy, upd) = (&inputs[0], &inputs[1], &inputs[2]);
        check_indices("scatter_backward", idx)?;
        let axis = dy.shape.axis(self.axis, "scatter_backward")?;
        let want = indexed_shape(&dy.shape, axis, &idx.shape);
        if dy.dtype != DType::F32 || upd.dtype != DType::F32 || upd.shape != want {
            return Err(shape_err!("scatter_backward: needs f32 dy and updates of shape {want}, got {dy} and {upd}"));
        }
        Ok(vec![dy.clone(), upd.clone()])
    }
    fn scratch(&self, inputs: &[TensorInfo], _outputs: &[TensorInfo]) -> Vec<TensorInfo> {
        let len = inputs[1].shape.axis(self.axis, "scatter_backward").map_or(1, |a| inputs[1].shape.dims()[a]);
        vec![TensorInfo::new(DType::U32, [len.max(1)])]
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (idx, dy) = (inputs[0], inputs[1].as_f32()?);
        let axis = inputs[1].shape().axis(self.axis, "scatter_backward")?;
        let (outer, len, inner) = split_axis(inputs[1].shape(), axis);
        let kc = idx.numel();
        let last = Self::winners(idx, len)?;
        let ks = resolve_all(idx, len)?;
        let mut d_data = dy.to_vec();
        let mut d_upd = vec![0f32; outer * kc * inner];
        for o in 0..outer {
            for j in 0..len {
                if last[j].is_some() {
                    for i in 0..inner {
                        d_data[(o * len + j) * inner + i] = 0.0;
                    }
                }
            }
            for (k, j) in ks.iter().enumerate() {
                if let Some(j) = *j
                    && last[j] == Some(k)
                {
                    for i in 0..inner {
                        d_upd[(o * kc + k) * inner + i] = dy[(o * len + j) * inner + i];
                    }
                }
            }
        }
        Ok(vec![
            Tensor::from_f32(inputs[1].shape().clone(), d_data)?,
            Tensor::from_f32(inputs[2].shape().clone(), d_upd)?,
        ])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let axis = cx.inputs[1].shape.axis(self.axis, "scatter_backward")?;
        let (outer, len, inner) = split_axis(&cx.inputs[1].shape, axis);
        let k = cx.inputs[0].numel();
        let base = |n: usize| -> Result<GatherParams> {
            Ok(GatherParams {
                outer: u32_of(outer, "outer")?,
                len: u32_of(len, "axis length")?,
                inner: u32_of(inner.max(1), "inner")?,
                k_count: u32_of(k, "indices")?,
                n: u32_of(n, "elements")?,
                signed_idx: (cx.inputs[0].dtype == DType::I32) as u32,
                k0: 0,
                k1: 0,
            })
        };
        let (nd, nu) = (cx.outputs[0].numel(), cx.outputs[1].numel());
        let mut v = Vec::new();
        for (k0, k1) in index_chunks(k) {
            let p = GatherParams { k0: k0 as u32, k1: k1 as u32, ..base(len)? };
            v.push(
                Dispatch::new("gather", "scatter_winners")
                    .uniforms(p)
                    .read(Slot::In(0))
                    .write(Slot::Scratch(0))
                    .groups(cx.grid(len, 256)),
            );
        }
        v.extend([
            Dispatch::new("gather", "scatter_backward_data")
                .uniforms(base(nd)?)
                .read(Slot::Scratch(0))
                .read(Slot::In(1))
                .write(Slot::Out(0))
                .groups(cx.grid(nd, 256)),
            Dispatch::new("gather", "scatter_backward_updates")
                .uniforms(base(nu)?)
                .read(Slot::In(0))
                .read(Slot::Scratch(0))
                .read(Slot::In(1))
                .write(Slot::Out(1))
                .groups(cx.grid(nu, 256)),
        ]);
        Ok(v)
    }
}

// -------------------------------------------------------------- one_hot --

/// f32 one-hot rows: out[.., c] = 1 where indices[..] == c, else 0; an
/// out-of-range (or negative) index gives a row of zeros.
#[derive(Debug, Clone)]
pub struct OneHot {
    pub classes: usize,
}

impl Op for OneHot {
    fn name(&self) -> &'static str {
        "one_hot"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("one_hot", inputs, 1, 1)?;
        check_indices("one_hot", &inputs[0])?;
        let mut d = inputs[0].shape.dims().to_vec();
        d.push(self.classes);
        Ok(vec![TensorInfo::new(DType::F32, d)])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let n = inputs[0].numel();
        let c = self.classes;
        let mut out = vec![0f32; n * c];
        let raw: Vec<i64> = match inputs[0].data() {
            Data::U32(v) => v.iter().map(|&x| x as i64).collect(),
            Data::I32(v) => v.iter().map(|&x| x as i64).collect(),
            _ => return Err(shape_err!("one_hot: indices must be u32 or i32")),
        };
        for (i, &j) in raw.iter().enumerate() {
            if (0..c as i64).contains(&j) {
                out[i * c + j as usize] = 1.0;
            }
        }
        let mut d = inputs[0].dims().to_vec();
        d.push(c);
        Ok(vec![Tensor::from_f32(d, out)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let n = cx.outputs[0].numel();
        let params = GatherParams {
            outer: 1,
            len: u32_of(self.classes.max(1), "classes")?,
            inner: 1,
            k_count: u32_of(cx.inputs[0].numel(), "indices")?,
            n: u32_of(n, "elements")?,
            signed_idx: (cx.inputs[0].dtype == DType::I32) as u32,
            k0: 0,
            k1: 0,
        };
        Ok(vec![
            Dispatch::new("gather", "one_hot")
                .uniforms(params)
                .read(Slot::In(0))
                .write(Slot::Out(0))
                .groups(cx.grid(n, 256)),
        ])
    }
}

impl Graph {
    pub fn gather(&mut self, data: ValueId, indices: ValueId, axis: i64) -> Result<ValueId> {
        self.apply1(Arc::new(Gather { axis }), &[data, indices])
    }
    /// f32 one-hot rows of `classes` columns.
    pub fn one_hot(&mut self, indices: ValueId, classes: usize) -> Result<ValueId> {
        self.apply1(Arc::new(OneHot { classes }), &[indices])
    }
    /// data with updates written (add = false) or added (add = true) at indices along axis.
    pub fn scatter(
        &mut self,
        data: ValueId,
        indices: ValueId,
        updates: ValueId,
        axis: i64,
        add: bool,
    ) -> Result<ValueId> {
        self.apply1(Arc::new(Scatter { axis, add }), &[data, indices, updates])
    }
}

pub fn specs() -> Vec<OpSpec> {
    vec![
        OpSpec {
            name: "one_hot",
            summary: "f32 one-hot rows (out-of-range index: a zero row)",
            inputs: &["indices"],
            outputs: &["out"],
            attrs: &[AttrSpec { name: "classes", doc: "integer (required)" }],
            build: |a: &Attrs| -> Result<OpRef> {
                let c = a.usize("classes", 0)?;
                if c == 0 {
                    return Err(Error::Attr("one_hot: attribute 'classes' (> 0) is required".into()));
                }
                Ok(Arc::new(OneHot { classes: c }))
            },
        },
        OpSpec {
            name: "scatter_backward",
            summary: "backward of scatter (reduction none): (d data, d updates) from indices, dy, updates",
            inputs: &["indices", "dy", "updates"],
            outputs: &["d_data", "d_updates"],
            attrs: &[AttrSpec { name: "axis", doc: "integer = 0" }],
            build: |a: &Attrs| -> Result<OpRef> { Ok(Arc::new(ScatterBackward { axis: a.int("axis", 0)? })) },
        },
        OpSpec {
            name: "gather",
            summary: "data[.., indices, ..] along an axis (out-of-range -> 0)",
            inputs: &["data", "indices"],
            outputs: &["out"],
            attrs: &[AttrSpec { name: "axis", doc: "integer = 0" }],
            build: |a: &Attrs| -> Result<OpRef> { Ok(Arc::new(Gather { axis: a.int("axis", 0)? })) },
        },
        OpSpec {
            name: "scatter",
            summary: "data with updates written or added at indices along an axis",
            inputs: &["data", "indices", "updates"],
            outputs: &["out"],
            attrs: &[
                AttrSpec { name: "axis", doc: "integer = 0" },
                AttrSpec { name: "reduction", doc: "none | add = none (none: the last index wins)" },
            ],
            build: |a: &Attrs| -> Result<OpRef> {
                let add = match a.string("reduction", "none")?.as_str() {
                    "none" => false,
                    "add" => true,
                    other => return Err(Error::Attr(format!("scatter: reduction={other} (expected none or add)"))),
                };
                Ok(Arc::new(Scatter { axis: a.int("axis", 0)?, add }))
            },
        },
    ]
}

pub fn samples() -> Vec<Sample> {
    let mut v = Vec::new();
    // More indices than one dispatch's loop budget: the scatter runs in chunks.
    let many = uints([120_000], 50, 690);
    for add in [false, true] {
        v.push(Sample {
            name: format!("scatter add={add} 120000 indices (chunked)"),
            op: Arc::new(Scatter { axis: 0, add }),
            inputs: vec![normal([50, 2], 691), many.clone(), normal([120_000, 2], 692)],
            tol: Tol::new(1e-4, 1e-5),
            edge_case: false,
        });
    }
    // Large u32 scatter-adds take the sorted path; its sums keep index order, so they match the CPU exactly.
    v.push(Sample {
        name: "scatter add=true sorted: [35200, 3] <- 131072 indices (some out of range)".into(),
        op: Arc::new(Scatter { axis: 0, add: true }),
        inputs: vec![normal([35_200, 3], 695), uints([131_072], 36_000, 696), normal([131_072, 3], 697)],
        tol: Tol::EXACT,
        edge_case: false,
    });
    // Indices far past the axis (above every bit the sort's passes look at): they must neither land among the
    // segments nor split them. Before keys were clamped to the axis length, these sums came out wrong.
    let mut far = uints([131_072], 35_200, 699).as_u32().expect("u32").to_vec();
    for (i, v) in far.iter_mut().enumerate().filter(|(i, _)| i % 7 == 3) {
        *v = [u32::MAX, 1 << 31, 65_536 + (i as u32 % 1000), 35_200][i % 4];
    }
    v.push(Sample {
        name: "scatter add=true sorted: [35200, 3] <- 131072 indices, every 7th far out of range".into(),
        op: Arc::new(Scatter { axis: 0, add: true }),
        inputs: vec![
            normal([35_200, 3], 700),
            Tensor::from_u32([131_072], far).expect("idx"),
            normal([131_072, 3], 701),
        ],
        tol: Tol::EXACT,
        edge_case: true,
    });
    v.push(Sample {
        name: "scatter add=true sorted: one target of 120000 indices (chunked segment)".into(),
        op: Arc::new(Scatter { axis: 0, add: true }),
        inputs: vec![
            normal([200, 1], 698),
            Tensor::from_u32([120_000], vec![3; 120_000]).expect("idx"),
            normal([120_000, 1], 699),
        ],
        tol: Tol::EXACT,
        edge_case: false,
    });
    v.push(Sample {
        name: "scatter_backward 120000 indices (chunked)".into(),
        op: Arc::new(ScatterBackward { axis: 0 }),
        inputs: vec![many, normal([50, 2], 693), normal([120_000, 2], 694)],
        tol: Tol::EXACT,
        edge_case: false,
    });
    let gathers: [(&[usize], i64, &[usize]); 6] = [
        (&[10], 0, &[4]),
        (&[5, 7], 1, &[3, 2]),
        (&[5, 7], 0, &[9]),
        (&[3, 4, 5], 1, &[1]),
        (&[6, 3], 0, &[0]),
        (&[2, 300], -1, &[1000]),
    ];
    for (k, (shape, axis, ishape)) in gathers.iter().enumerate() {
        let len = shape[(*axis).rem_euclid(shape.len() as i64) as usize] as i32;
        let seed = 600 + k as u64;
        // i32 indices include negatives and out-of-range values on purpose.
        for idx in [uints(*ishape, len as u32, seed), ints(*ishape, -len - 2, len + 2, seed)] {
            v.push(Sample {
                name: format!("gather {shape:?} axis={axis} idx {}{ishape:?}", idx.dtype()),
                op: Arc::new(Gather { axis: *axis }),
                inputs: vec![normal(*shape, seed), idx.clone()],
                tol: Tol::EXACT,
                edge_case: false,
            });
            v.push(Sample {
                name: format!("gather i32 data {shape:?} axis={axis}"),
                op: Arc::new(Gather { axis: *axis }),
                inputs: vec![ints(*shape, -100, 100, seed), idx],
                tol: Tol::EXACT,
                edge_case: false,
            });
        }
    }
    for (k, (ishape, classes)) in [(vec![7usize], 5usize), (vec![3, 4], 10), (vec![0], 3)].into_iter().enumerate() {
        let c = classes as i32;
        v.push(Sample {
            name: format!("one_hot {ishape:?} classes={classes}"),
            op: Arc::new(OneHot { classes }),
            inputs: vec![ints(ishape.clone(), -2, c + 2, 670 + k as u64)],
            tol: Tol::EXACT,
            edge_case: false,
        });
        v.push(Sample {
            name: format!("one_hot u32 {ishape:?}"),
            op: Arc::new(OneHot { classes }),
            inputs: vec![uints(ishape, classes as u32, 675 + k as u64)],
            tol: Tol::EXACT,
            edge_case: false,
        });
    }
    for (k, (shape, axis, ishape)) in
        [(vec![10usize], 0i64, vec![6usize]), (vec![4, 6], 1, vec![9]), (vec![5, 3], 0, vec![12])]
            .into_iter()
            .enumerate()
    {
        let ax = axis.rem_euclid(shape.len() as i64) as usize;
        let len = shape[ax] as i32;
        let idx = ints(ishape.clone(), -len - 1, len + 1, 680 + k as u64);
        let ushape = indexed_shape(&Shape::new(shape.clone()), ax, &Shape::new(ishape));
        v.push(Sample {
            name: format!("scatter_backward {shape:?} axis={axis}"),
            op: Arc::new(ScatterBackward { axis }),
            inputs: vec![idx, normal(shape, 690 + k as u64), normal(ushape, 695 + k as u64)],
            tol: Tol::EXACT,
            edge_case: false,
        });
    }
    let scatters: [(&[usize], i64, &[usize]); 4] =
        [(&[10], 0, &[6]), (&[4, 6], 1, &[9]), (&[5, 3], 0, &[12]), (&[2, 3, 4], 2, &[0])];
    for (k, (shape, axis, ishape)) in scatters.iter().enumerate() {
        let ax = (*axis).rem_euclid(shape.len() as i64) as usize;
        let len = shape[ax] as i32;
        let seed = 650 + k as u64;
        let idx = ints(*ishape, -len - 1, len + 1, seed); // duplicates, negatives, out of range
        let ushape = indexed_shape(&Shape::new(*shape), ax, &Shape::new(*ishape));
        for add in [false, true] {
            v.push(Sample {
                name: format!("scatter {shape:?} axis={axis} add={add}"),
                op: Arc::new(Scatter { axis: *axis, add }),
                inputs: vec![normal(*shape, seed), idx.clone(), normal(ushape.clone(), seed + 1)],
                tol: Tol::new(1e-6, 1e-6),
                edge_case: false,
            });
            v.push(Sample {
                name: format!("scatter u32 {shape:?} axis={axis} add={add}"),
                op: Arc::new(Scatter { axis: *axis, add }),
                inputs: vec![
                    uints(*shape, 1000, seed),
                    uints(*ishape, len as u32, seed + 2),
                    uints(ushape.clone(), 1000, seed + 3),
                ],
                tol: Tol::EXACT,
                edge_case: false,
            });
        }
    }
    v
}
