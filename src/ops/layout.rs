//! Data movement: slice, permute/transpose, concat, reshape. Dtype-blind
//! kernels (shaders/layout.wgsl): 32-bit elements move as words, f16 as
//! half-words with one invocation per destination word.
//!
//! Pinned: slice follows Python/ONNX rules (negative indices count from the
//! end, out-of-range bounds clamp, negative steps walk backwards, empty
//! results are legal); reshape accepts one -1; concat needs equal dtypes and
//! equal dims off the axis.

use super::kernel::{MAX_RANK, UniformWords, u32_of};
use super::testdata::{ints, normal, uniform};
use super::uniforms::{FillParams, GridCopyParams, StridedCopyParams, vec4x2};
use super::{AttrSpec, Attrs, Dispatch, EncodeCtx, Op, OpRef, OpSpec, Sample, Slot, Tol, expect_inputs};
use crate::graph::{Graph, ValueId};
use crate::tensor::{DType, Data, Shape, Tensor, TensorInfo};
use crate::{Error, Result, shape_err};
use std::sync::Arc;

// ------------------------------------------------------- strided copies --

/// dst[dst_base + c . dst_strides] = src[src_base + c . src_strides] for every c in `dims`.
struct StridedCopy {
    dims: Vec<usize>,
    src_base: i64,
    src_strides: Vec<i64>,
    dst_base: usize,
    dst_strides: Vec<usize>,
}

impl StridedCopy {
    /// The source index of each destination element, destination in row-major
    /// order (the CPU reference of every op here; needs dst contiguous).
    fn source_indices(&self) -> Vec<usize> {
        let n: usize = self.dims.iter().product();
        let mut out = Vec::with_capacity(n);
        for i in 0..n {
            let (mut rem, mut s) = (i, self.src_base);
            for k in (0..self.dims.len()).rev() {
                let c = rem % self.dims[k];
                rem /= self.dims[k];
                s += c as i64 * self.src_strides[k];
            }
            out.push(s as usize);
        }
        out
    }

    fn check_rank(&self, op: &str) -> Result<()> {
        if self.dims.len() > MAX_RANK {
            return Err(shape_err!("{op}: rank {} exceeds the kernels' {MAX_RANK}", self.dims.len()));
        }
        Ok(())
    }

    fn src_strides_i32(&self) -> Result<Vec<i32>> {
        self.src_strides
            .iter()
            .map(|&s| i32::try_from(s).map_err(|_| shape_err!("stride {s} exceeds the 32-bit range")))
            .collect()
    }

    /// Merges neighbouring dims that are contiguous in both source and
    /// destination, and drops size-1 dims (fewer dims, cheaper kernels).
    fn coalesced(&self) -> StridedCopy {
        let mut dims: Vec<usize> = Vec::new();
        let (mut ss, mut ds): (Vec<i64>, Vec<usize>) = (Vec::new(), Vec::new());
        for k in 0..self.dims.len() {
            let (n, s, d) = (self.dims[k], self.src_strides[k], self.dst_strides[k]);
            if n == 1 {
                continue;
            }
            match (dims.last_mut(), ss.last_mut(), ds.last_mut()) {
                (Some(ln), Some(ls), Some(ld)) if *ls == s * n as i64 && *ld == d * n => {
                    *ln *= n;
                    *ls = s;
                    *ld = d;
                }
                _ => {
                    dims.push(n);
                    ss.push(s);
                    ds.push(d);
                }
            }
        }
        StridedCopy { dims, src_base: self.src_base, src_strides: ss, dst_base: self.dst_base, dst_strides: ds }
    }

    /// The copy as a grid dispatch when it has at most three dims that fit.
    fn x32_grid(&self, cx: &EncodeCtx, src: Slot, dst: Slot) -> Option<Dispatch> {
        let c = self.coalesced();
        let r = c.dims.len();
        if r > 3 {
            return None;
        }
        let dim = |k: usize| if k < r { c.dims[r - 1 - k] } else { 1 };
        let ss = |k: usize| if k < r { c.src_strides[r - 1 - k] } else { 0 };
        let dd = |k: usize| if k < r { c.dst_strides[r - 1 - k] } else { 0 };
        let (d2, d1, d0) = (dim(0), dim(1), dim(2));
        let max = cx.caps.max_workgroups_per_dim as usize;
        let fits32 = |v: i64| i32::try_from(v).is_ok();
        if d2.div_ceil(256) > max || d1 > max || d0 > max || !(0..3).all(|k| fits32(ss(k))) || !fits32(c.src_base) {
            return None;
        }
        if (0..3).any(|k| dd(k) > u32::MAX as usize) || c.dst_base > u32::MAX as usize {
            return None;
        }
        let p = GridCopyParams {
            d2: d2 as u32,
            d1: d1 as u32,
            d0: d0 as u32,
            src_base: c.src_base as i32,
            src_strides: [ss(0) as i32, ss(1) as i32, ss(2) as i32, 0],
            dst_strides: [dd(0) as u32, dd(1) as u32, dd(2) as u32, 0],
            dst_base: c.dst_base as u32,
            _p0: 0,
            _p1: 0,
            _p2: 0,
        };
        let groups = if d2 * d1 * d0 == 0 { [0, 1, 1] } else { [d2.div_ceil(256) as u32, d1 as u32, d0 as u32] };
        Some(Dispatch::new("layout", "copy_x32_grid").uniforms(p).read(src).write(dst).groups(groups))
    }

    /// The copy as one lane per element with the coordinates split by
    /// exact multiply-high divisions (a generated kernel per rank): for
    /// copies whose innermost dim is short, where the grid kernel's 256-lane
    /// rows would idle (the flow head's [3, 35200] transpose took 26 ms on
    /// it), and for ranks it does not take.
    fn x32_lanes(&self, cx: &EncodeCtx, src: Slot, dst: Slot) -> Option<Dispatch> {
        let c = self.coalesced();
        let r = c.dims.len();
        let n: usize = c.dims.iter().product();
        let fits32 = |v: i64| i32::try_from(v).is_ok();
        if r > 4
            || n == 0
            || n > u32::MAX as usize
            || !c.src_strides.iter().all(|&v| fits32(v))
            || !fits32(c.src_base)
            || c.dst_strides.iter().chain([&c.dst_base]).any(|&v| v > u32::MAX as usize)
        {
            return None;
        }
        // The generated kernel's block: n, src_base, dst_base; a division per dim; source and destination strides.
        let mut p = UniformWords::new().u32(n as u32).i32(c.src_base as i32).u32(c.dst_base as u32).u32(0);
        // Divisors innermost first; then source and destination strides (vec4 each).
        for k in (1..r).rev() {
            for w in super::fused::division_magic(c.dims[k] as u32) {
                p = p.u32(w);
            }
        }
        let stride = |v: &[i64]| -> [u32; 4] {
            let mut a = [0u32; 4];
            for (k, &x) in v.iter().enumerate() {
                a[k] = x as i32 as u32;
            }
            a
        };
        for w in stride(&c.src_strides)
            .into_iter()
            .chain(stride(&c.dst_strides.iter().map(|&v| v as i64).collect::<Vec<_>>()))
        {
            p = p.u32(w);
        }
        let src_code = lanes_copy_source(r).ok()?;
        Some(
            Dispatch::generated("layout", Arc::from(src_code), "main")
                .uniform_words(p)
                .read(src)
                .write(dst)
                .groups(cx.grid(n, 256)),
        )
    }

    /// The copy as a 32-bit dispatch over its own index space.
    fn x32(&self, cx: &EncodeCtx, src: Slot, dst: Slot) -> Result<Dispatch> {
        let inner = self.coalesced().dims.last().copied().unwrap_or(1);
        if inner >= 128
            && let Some(d) = self.x32_grid(cx, src, dst)
        {
            return Ok(d);
        }
        if let Some(d) = self.x32_lanes(cx, src, dst) {
            return Ok(d);
        }
        if let Some(d) = self.x32_grid(cx, src, dst) {
            return Ok(d);
        }
        let n: usize = self.dims.iter().product();
        let dims: Vec<u32> = self.dims.iter().map(|&d| u32_of(d, "dim")).collect::<Result<_>>()?;
        let dst_strides: Vec<u32> = self.dst_strides.iter().map(|&d| u32_of(d, "stride")).collect::<Result<_>>()?;
        let params = StridedCopyParams {
            n: u32_of(n, "elements")?,
            rank: dims.len() as u32,
            src_base: self.src_base as i32,
            dst_base: u32_of(self.dst_base, "offset")?,
            axis: 0,
            lo: 0,
            hi: 0,
            n_elems: 0,
            dims: vec4x2(&dims),
            src_strides: vec4x2(&self.src_strides_i32()?),
            dst_strides: vec4x2(&dst_strides),
        };
        Ok(Dispatch::new("layout", "copy_x32").uniforms(params).read(src).write(dst).groups(cx.grid(n, 256)))
    }

    /// The copy as a 16-bit dispatch over every word of a contiguous
    /// destination of shape `self.dims`, writing only elements with
    /// lo <= c[axis] < hi (source index taken with c[axis] - lo).
    fn x16(&self, cx: &EncodeCtx, src: Slot, dst: Slot, axis: usize, lo: usize, hi: usize) -> Result<Dispatch> {
        let n: usize = self.dims.iter().product();
        let words = n.div_ceil(2);
        let dims: Vec<u32> = self.dims.iter().map(|&d| u32_of(d, "dim")).collect::<Result<_>>()?;
        let params = StridedCopyParams {
            n: u32_of(words, "words")?,
            rank: dims.len() as u32,
            src_base: self.src_base as i32,
            dst_base: 0,
            axis: axis as u32,
            lo: u32_of(lo, "offset")?,
            hi: u32_of(hi, "offset")?,
            n_elems: u32_of(n, "elements")?,
            dims: vec4x2(&dims),
            src_strides: vec4x2(&self.src_strides_i32()?),
            dst_strides: [[0; 4]; 2],
        };
        Ok(Dispatch::new("layout", "copy_x16").uniforms(params).read(src).write(dst).groups(cx.grid(words, 256)))
    }

    /// The whole copy for a contiguous destination, in the dtype's kernel.
    fn encode(&self, cx: &EncodeCtx, dtype: DType, op: &str) -> Result<Vec<Dispatch>> {
        self.check_rank(op)?;
        let first = self.dims.first().copied().unwrap_or(1);
        Ok(vec![if dtype == DType::F16 {
            self.x16(cx, Slot::In(0), Slot::Out(0), 0, 0, first)?
        } else {
            self.x32(cx, Slot::In(0), Slot::Out(0))?
        }])
    }
}

/// WGSL that splits the flat index `i` into coordinates c0..c{rank-1}
/// (row-major), dividing by the magic numbers in uniform vec4s 1..rank-1.
fn write_coords(s: &mut String, rank: usize) {
    use std::fmt::Write;
    let mut q = "i".to_string();
    for k in (1..rank).rev() {
        let slot = rank - k;
        writeln!(s, "    let q{k} = udiv({q}, p[{slot}]);\n    let c{k} = {q} - q{k} * p[{slot}].x;").ok();
        q = format!("q{k}");
    }
    writeln!(s, "    let c0 = {q};").ok();
}

/// The WGSL of `StridedCopy::x32_lanes` for `rank` coalesced dims.
fn lanes_copy_source(rank: usize) -> Result<String> {
    use std::fmt::Write;
    let mut s = crate::shaders::source("common")?;
    let vecs = 1 + rank.saturating_sub(1) + 2;
    writeln!(s, "@group(0) @binding(0) var<uniform> p: array<vec4<u32>, {vecs}>;").ok();
    s.push_str(
        "@group(0) @binding(1) var<storage, read> src: array<u32>;\n@group(0) @binding(2) var<storage, \
        read_write> dst: array<u32>;\n",
    );
    s.push_str(
        "@compute @workgroup_size(256)\nfn main(@builtin(global_invocation_id) gid: vec3<u32>, \
        @builtin(num_workgroups) nwg: vec3<u32>) {\n",
    );
    s.push_str("    let i = linear_index(gid, nwg, 256u);\n    if (i >= p[0].x) { return; }\n");
    write_coords(&mut s, rank);
    let (sv, dv) = (rank.max(1), rank.max(1) + 1);
    let src_terms: Vec<String> = (0..rank).map(|k| format!("i32(c{k}) * bitcast<i32>(p[{sv}][{k}])")).collect();
    let dst_terms: Vec<String> = (0..rank).map(|k| format!("c{k} * p[{dv}][{k}]")).collect();
    writeln!(
        s,
        "    let si = bitcast<i32>(p[0].y) + {};",
        if src_terms.is_empty() { "0".into() } else { src_terms.join(" + ") }
    )
    .ok();
    writeln!(s, "    let di = p[0].z + {};", if dst_terms.is_empty() { "0u".into() } else { dst_terms.join(" + ") })
        .ok();
    s.push_str("    dst[di] = src[u32(si)];\n}\n");
    Ok(s)
}

fn contiguous(dims: &[usize]) -> Vec<i64> {
    Shape::new(dims).strides().into_iter().map(|s| s as i64).collect()
}

// ---------------------------------------------------------------- slice --

/// Python/ONNX slicing of one axis: (start, step, length) after normalisation.
pub fn normalize_slice(n: usize, start: i64, end: i64, step: i64) -> (i64, i64, usize) {
    let n = n as i64;
    let norm = |v: i64| if v < 0 { v + n } else { v };
    let (s, e) = (norm(start), norm(end));
    if step > 0 {
        let (s, e) = (s.clamp(0, n), e.clamp(0, n));
        (s, step, if e > s { ((e - s + step - 1) / step) as usize } else { 0 })
    } else {
        let (s, e) = (s.clamp(-1, n - 1), e.clamp(-1, n - 1));
        (s, step, if s > e { ((s - e + (-step) - 1) / (-step)) as usize } else { 0 })
    }
}

#[derive(Debug, Clone)]
pub struct Slice {
    pub starts: Vec<i64>,
    pub ends: Vec<i64>,
    /// Axes the starts/ends apply to (default: the first len(starts) axes).
    pub axes: Vec<i64>,
    pub steps: Vec<i64>,
}

impl Slice {
    fn plan(&self, shape: &Shape) -> Result<StridedCopy> {
        let r = shape.rank();
        if self.starts.len() != self.ends.len() {
            return Err(shape_err!("slice: {} starts but {} ends", self.starts.len(), self.ends.len()));
        }
        let axes: Vec<i64> =
            if self.axes.is_empty() { (0..self.starts.len() as i64).collect() } else { self.axes.clone() };
        if axes.len() != self.starts.len() || (!self.steps.is_empty() && self.steps.len() != self.starts.len()) {
            return Err(shape_err!("slice: starts, ends, axes and steps must have equal lengths"));
        }
        let in_strides = contiguous(shape.dims());
        let mut dims = shape.dims().to_vec();
        let mut src_strides = in_strides.clone();
        let mut base = 0i64;
        let mut seen = vec![false; r];
        for (i, &ax) in axes.iter().enumerate() {
            let a = shape.axis(ax, "slice")?;
            if std::mem::replace(&mut seen[a], true) {
                return Err(shape_err!("slice: axis {a} is given twice"));
            }
            let step = self.steps.get(i).copied().unwrap_or(1);
            if step == 0 {
                return Err(shape_err!("slice: step 0 on axis {a}"));
            }
            let (s, st, len) = normalize_slice(shape.dims()[a], self.starts[i], self.ends[i], step);
            dims[a] = len;
            if len > 0 {
                base += s * in_strides[a];
            }
            src_strides[a] = st * in_strides[a];
        }
        let dst_strides = Shape::new(dims.clone()).strides();
        Ok(StridedCopy { dims, src_base: base, src_strides, dst_base: 0, dst_strides })
    }
}

impl Op for Slice {
    fn name(&self) -> &'static str {
        "slice"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("slice", inputs, 1, 1)?;
        let c = self.plan(&inputs[0].shape)?;
        Ok(vec![TensorInfo::new(inputs[0].dtype, c.dims)])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let c = self.plan(inputs[0].shape())?;
        Ok(vec![Tensor::new(c.dims.clone(), inputs[0].data().gather(&c.source_indices()))?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        self.plan(&cx.inputs[0].shape)?.encode(cx, cx.inputs[0].dtype, "slice")
    }
    /// A slice that is one contiguous run of the input (every dim before the
    /// sliced ones has size 1 in the output, every later one is whole, steps
    /// are 1) is a view when its start falls on a binding-offset boundary.
    fn view(&self, inputs: &[TensorInfo], outputs: &[TensorInfo]) -> Option<u64> {
        let c = self.plan(&inputs[0].shape).ok()?;
        let out = &outputs[0];
        if out.numel() == 0 || c.src_base < 0 {
            return None;
        }
        let contiguous = Shape::new(c.dims.clone())
            .strides()
            .iter()
            .zip(&c.src_strides)
            .zip(&c.dims)
            .all(|((&d, &s), &n)| n == 1 || d as i64 == s);
        let offset = c.src_base as u64 * inputs[0].dtype.size() as u64;
        (contiguous && offset.is_multiple_of(crate::graph::VIEW_ALIGN)).then_some(offset)
    }
    fn backward(
        &self,
        g: &mut Graph,
        inputs: &[ValueId],
        _outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        let Some(dy) = d[0] else { return Ok(vec![None]) };
        let shape = g.shape(inputs[0]).clone();
        Ok(vec![Some(g.apply1(Arc::new(SliceBackward { slice: self.clone(), shape }), &[dy])?)])
    }
}

/// The backward of `slice`: a tensor of the sliced input's shape, zero
/// except where the slice read, which holds dy. Two dispatches: a fill, then
/// a strided copy (negative steps are walked forwards, so every stride the
/// copy writes with is positive). 32-bit dtypes.
#[derive(Debug, Clone)]
pub struct SliceBackward {
    pub slice: Slice,
    /// The shape of the forward's input (the output here).
    pub shape: Shape,
}

impl SliceBackward {
    /// dst[dst_base + c . dst_strides] = dy[src_base + c . src_strides] over the slice's dims.
    fn plan(&self) -> Result<StridedCopy> {
        let fwd = self.slice.plan(&self.shape)?;
        let dy_strides = contiguous(&fwd.dims);
        let (mut src_base, mut dst_base) = (0i64, fwd.src_base);
        let mut src_strides = dy_strides.clone();
        let mut dst_strides = Vec::with_capacity(fwd.dims.len());
        for k in 0..fwd.dims.len() {
            let (len, st) = (fwd.dims[k] as i64, fwd.src_strides[k]);
            if st < 0 && len > 0 {
                dst_base += (len - 1) * st;
                src_base += (len - 1) * dy_strides[k];
                src_strides[k] = -dy_strides[k];
            }
            dst_strides.push(st.unsigned_abs() as usize);
        }
        Ok(StridedCopy { dims: fwd.dims, src_base, src_strides, dst_base: dst_base as usize, dst_strides })
    }
}

impl SliceBackward {
    /// Steps of 1 on at most four dims: one pass over the output, each
    /// element dy's value inside the slice and 0 outside (a generated kernel;
    /// otherwise a fill, then a strided copy).
    fn one_pass(&self, cx: &EncodeCtx) -> Result<Option<Dispatch>> {
        let r = self.shape.rank();
        let n = self.shape.numel();
        let steps_one = self.slice.steps.iter().all(|&s| s == 1);
        if r == 0 || r > 4 || n == 0 || !steps_one || cx.inputs[0].dtype == DType::F16 {
            return Ok(None);
        }
        let fwd = self.slice.plan(&self.shape)?;
        if fwd.dims.iter().product::<usize>() == 0 {
            return Ok(None); // an empty dy: nothing to read, the fill alone is the answer
        }
        // Per dim: where the slice starts and how long it is (the whole dim when not sliced).
        let in_strides = contiguous(self.shape.dims());
        let mut start = vec![0u32; r];
        let mut rem = fwd.src_base;
        for k in 0..r {
            start[k] = (rem / in_strides[k]) as u32;
            rem %= in_strides[k];
        }
        let dy_strides = contiguous(&fwd.dims);
        // The generated kernel's block: n; a division per dim; the slice's starts, lengths and dy strides.
        let mut p = UniformWords::new().u32(u32_of(n, "elements")?).u32(0).u32(0).u32(0);
        for k in (1..r).rev() {
            for w in super::fused::division_magic(u32_of(self.shape.dims()[k], "dim")?) {
                p = p.u32(w);
            }
        }
        let quad = |v: &[u32]| -> [u32; 4] { std::array::from_fn(|k| v.get(k).copied().unwrap_or(0)) };
        let lens: Vec<u32> = fwd.dims.iter().map(|&d| d as u32).collect();
        let dys: Vec<u32> = dy_strides.iter().map(|&d| d as u32).collect();
        for w in quad(&start).into_iter().chain(quad(&lens)).chain(quad(&dys)) {
            p = p.u32(w);
        }
        let src: Arc<str> = Arc::from(slice_backward_source(r)?);
        Ok(Some(
            Dispatch::generated("layout", src, "main")
                .uniform_words(p)
                .read(Slot::In(0))
                .write(Slot::Out(0))
                .groups(cx.grid(n, 256)),
        ))
    }
}

/// The WGSL of `SliceBackward::one_pass` for `rank` dims.
fn slice_backward_source(rank: usize) -> Result<String> {
    use std::fmt::Write;
    let mut s = crate::shaders::source("common")?;
    let base = rank.max(1); // vec4 of the starts; lengths and dy strides follow
    writeln!(s, "@group(0) @binding(0) var<uniform> p: array<vec4<u32>, {}>;", base + 3).ok();
    s.push_str(
        "@group(0) @binding(1) var<storage, read> dy: array<u32>;\n@group(0) @binding(2) var<storage, \
        read_write> dx: array<u32>;\n",
    );
    s.push_str(
        "@compute @workgroup_size(256)\nfn main(@builtin(global_invocation_id) gid: vec3<u32>, \
        @builtin(num_workgroups) nwg: vec3<u32>) {\n",
    );
    s.push_str("    let i = linear_index(gid, nwg, 256u);\n    if (i >= p[0].x) { return; }\n");
    write_coords(&mut s, rank);
    // Inside iff start <= c < start + len on every dim (as u32: c - start wraps below start).
    let inside: Vec<String> = (0..rank).map(|k| format!("(c{k} - p[{base}][{k}] < p[{}][{k}])", base + 1)).collect();
    let at: Vec<String> = (0..rank).map(|k| format!("(c{k} - p[{base}][{k}]) * p[{}][{k}]", base + 2)).collect();
    writeln!(s, "    let inside = {};", inside.join(" & ")).ok();
    writeln!(s, "    let src = select(0u, {}, inside);", at.join(" + ")).ok();
    s.push_str("    dx[i] = select(0u, dy[src], inside);\n}\n");
    Ok(s)
}

impl Op for SliceBackward {
    fn name(&self) -> &'static str {
        "slice_backward"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("slice_backward", inputs, 1, 1)?;
        let fwd = self.slice.plan(&self.shape)?;
        let dy = &inputs[0];
        if dy.shape.dims() != fwd.dims.as_slice() || dy.dtype == DType::F16 {
            return Err(shape_err!(
                "slice_backward: dy is {dy}, expected a 32-bit tensor of shape {}",
                Shape::new(fwd.dims)
            ));
        }
        Ok(vec![TensorInfo::new(dy.dtype, self.shape.clone())])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let fwd = self.slice.plan(&self.shape)?;
        let dy = inputs[0].to_f64_vec();
        let mut out = vec![0f64; self.shape.numel()];
        for (i, &s) in fwd.source_indices().iter().enumerate() {
            out[s] = dy[i];
        }
        let data = match inputs[0].dtype() {
            DType::F32 => Data::F32(out.iter().map(|&v| v as f32).collect()),
            DType::I32 => Data::I32(out.iter().map(|&v| v as i32).collect()),
            _ => Data::U32(out.iter().map(|&v| v as u32).collect()),
        };
        Ok(vec![Tensor::new(self.shape.clone(), data)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        if let Some(d) = self.one_pass(cx)? {
            return Ok(vec![d]);
        }
        let n = self.shape.numel();
        let zero = Dispatch::new("fill", "fill_main")
            .uniforms(FillParams {
                n_words: u32_of(n, "elements")?,
                n: u32_of(n, "elements")?,
                word: 0,
                start_bits: 0,
                step_bits: 0,
            })
            .write(Slot::Out(0))
            .groups(cx.grid(n, 256));
        let c = self.plan()?;
        c.check_rank("slice_backward")?;
        Ok(vec![zero, c.x32(cx, Slot::In(0), Slot::Out(0))?])
    }
}

// -------------------------------------------------------------- permute --

#[derive(Debug, Clone)]
pub struct Permute {
    pub perm: Vec<usize>,
}

impl Permute {
    fn plan(&self, shape: &Shape) -> Result<StridedCopy> {
        let r = shape.rank();
        let mut sorted = self.perm.clone();
        sorted.sort_unstable();
        if sorted != (0..r).collect::<Vec<_>>() {
            return Err(shape_err!("permute: perm {:?} is not a permutation of 0..{r} for shape {shape}", self.perm));
        }
        let in_strides = contiguous(shape.dims());
        let dims: Vec<usize> = self.perm.iter().map(|&p| shape.dims()[p]).collect();
        let src_strides = self.perm.iter().map(|&p| in_strides[p]).collect();
        let dst_strides = Shape::new(dims.clone()).strides();
        Ok(StridedCopy { dims, src_base: 0, src_strides, dst_base: 0, dst_strides })
    }
}

impl Op for Permute {
    fn name(&self) -> &'static str {
        "permute"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("permute", inputs, 1, 1)?;
        Ok(vec![TensorInfo::new(inputs[0].dtype, self.plan(&inputs[0].shape)?.dims)])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let c = self.plan(inputs[0].shape())?;
        Ok(vec![Tensor::new(c.dims.clone(), inputs[0].data().gather(&c.source_indices()))?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        self.plan(&cx.inputs[0].shape)?.encode(cx, cx.inputs[0].dtype, "permute")
    }
    fn backward(
        &self,
        g: &mut Graph,
        _inputs: &[ValueId],
        _outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        let Some(dy) = d[0] else { return Ok(vec![None]) };
        let mut inverse = vec![0; self.perm.len()];
        for (i, &p) in self.perm.iter().enumerate() {
            inverse[p] = i;
        }
        Ok(vec![Some(g.permute(dy, &inverse)?)])
    }
}

// -------------------------------------------------------------- reshape --

#[derive(Debug, Clone)]
pub struct Reshape {
    /// Target dims; one may be -1 (inferred).
    pub shape: Vec<i64>,
}

impl Reshape {
    fn target(&self, from: &Shape) -> Result<Shape> {
        let n = from.numel();
        let known: i64 = self.shape.iter().filter(|&&d| d >= 0).product();
        let holes = self.shape.iter().filter(|&&d| d == -1).count();
        if holes > 1 || self.shape.iter().any(|&d| d < -1) {
            return Err(shape_err!("reshape: target {:?} may hold one -1 and no other negative dim", self.shape));
        }
        let fill = if holes == 1 {
            if known == 0 || n as i64 % known != 0 {
                return Err(shape_err!("reshape: cannot infer the -1 in {:?} from {n} elements", self.shape));
            }
            n as i64 / known
        } else {
            0
        };
        let dims: Vec<usize> = self.shape.iter().map(|&d| if d == -1 { fill as usize } else { d as usize }).collect();
        let to = Shape::new(dims);
        if to.numel() != n {
            return Err(shape_err!("reshape: {from} has {n} elements, target {to} has {}", to.numel()));
        }
        Ok(to)
    }
}

impl Op for Reshape {
    fn name(&self) -> &'static str {
        "reshape"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("reshape", inputs, 1, 1)?;
        Ok(vec![TensorInfo::new(inputs[0].dtype, self.target(&inputs[0].shape)?)])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        Ok(vec![inputs[0].clone().reshape(self.target(inputs[0].shape())?)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let n = cx.inputs[0].numel();
        let c = StridedCopy { dims: vec![n], src_base: 0, src_strides: vec![1], dst_base: 0, dst_strides: vec![1] };
        c.encode(cx, cx.inputs[0].dtype, "reshape")
    }
    fn view(&self, _inputs: &[TensorInfo], _outputs: &[TensorInfo]) -> Option<u64> {
        Some(0)
    }
    fn backward(
        &self,
        g: &mut Graph,
        inputs: &[ValueId],
        _outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        let Some(dy) = d[0] else { return Ok(vec![None]) };
        let back: Vec<i64> = g.shape(inputs[0]).dims().iter().map(|&x| x as i64).collect();
        Ok(vec![Some(g.reshape(dy, &back)?)])
    }
}

// --------------------------------------------------------------- expand --

/// Broadcasts x to `shape` (NumPy rules: size-1 and missing leading dims repeat).
#[derive(Debug, Clone)]
pub struct Expand {
    pub shape: Shape,
}

impl Expand {
    fn plan(&self, from: &Shape) -> Result<StridedCopy> {
        if super::kernel::broadcast_shape(from, &self.shape).as_ref() != Some(&self.shape) {
            return Err(shape_err!("expand: {from} does not broadcast to {}", self.shape));
        }
        let src_strides = super::kernel::broadcast_strides(from, &self.shape).into_iter().map(|s| s as i64).collect();
        let dims = self.shape.dims().to_vec();
        Ok(StridedCopy { dst_strides: Shape::new(dims.clone()).strides(), dims, src_base: 0, src_strides, dst_base: 0 })
    }
}

impl Op for Expand {
    fn name(&self) -> &'static str {
        "expand"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("expand", inputs, 1, 1)?;
        self.plan(&inputs[0].shape)?;
        Ok(vec![TensorInfo::new(inputs[0].dtype, self.shape.clone())])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let c = self.plan(inputs[0].shape())?;
        Ok(vec![Tensor::new(self.shape.clone(), inputs[0].data().gather(&c.source_indices()))?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        self.plan(&cx.inputs[0].shape)?.encode(cx, cx.inputs[0].dtype, "expand")
    }
    /// An expand that only adds or keeps size-1 dims repeats nothing.
    fn view(&self, inputs: &[TensorInfo], outputs: &[TensorInfo]) -> Option<u64> {
        (inputs[0].numel() == outputs[0].numel()).then_some(0)
    }
    /// Fused kernels read their operands under broadcasting: an expand
    /// feeding one costs nothing there.
    fn elementwise(&self) -> Option<super::fused::Elementwise> {
        Some(super::fused::Elementwise::Broadcast)
    }
    fn backward(
        &self,
        g: &mut Graph,
        inputs: &[ValueId],
        _outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        let Some(dy) = d[0] else { return Ok(vec![None]) };
        let s = g.shape(inputs[0]).clone();
        Ok(vec![Some(g.sum_to_shape(dy, &s)?)])
    }
}

// --------------------------------------------------------------- concat --

#[derive(Debug, Clone)]
pub struct Concat {
    pub axis: i64,
}

impl Concat {
    fn check(&self, inputs: &[TensorInfo]) -> Result<(usize, Shape)> {
        if inputs.is_empty() {
            return Err(shape_err!("concat: needs at least one input"));
        }
        let first = &inputs[0];
        let axis = first.shape.axis(self.axis, "concat")?;
        let mut total = 0;
        for (i, x) in inputs.iter().enumerate() {
            if x.dtype != first.dtype {
                return Err(shape_err!("concat: input {i} is {x} but input 0 is {first}"));
            }
            let same = x.shape.rank() == first.shape.rank()
                && (0..x.shape.rank()).all(|d| d == axis || x.shape.dims()[d] == first.shape.dims()[d]);
            if !same {
                return Err(shape_err!(
                    "concat: input {i} has shape {} but input 0 has {} (only axis {axis} may differ)",
                    x.shape,
                    first.shape
                ));
            }
            total += x.shape.dims()[axis];
        }
        let mut d = first.shape.dims().to_vec();
        d[axis] = total;
        Ok((axis, Shape::new(d)))
    }
}

impl Op for Concat {
    fn name(&self) -> &'static str {
        "concat"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        let (_, out) = self.check(inputs)?;
        Ok(vec![TensorInfo::new(inputs[0].dtype, out)])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let infos: Vec<TensorInfo> = inputs.iter().map(|t| t.info()).collect();
        let (axis, out) = self.check(&infos)?;
        let parts: Vec<&Data> = inputs.iter().map(|t| t.data()).collect();
        let flat = Data::concat(&parts).ok_or_else(|| shape_err!("concat: dtypes differ"))?;
        // Where each input starts in `flat`, and its length along the axis.
        let outer: usize = out.dims()[..axis].iter().product();
        let inner: usize = out.dims()[axis + 1..].iter().product();
        let mut idx = Vec::with_capacity(out.numel());
        for o in 0..outer {
            let mut start = 0;
            for t in inputs {
                let len = t.dims()[axis];
                for j in 0..len * inner {
                    idx.push(start + o * len * inner + j);
                }
                start += t.numel();
            }
        }
        Ok(vec![Tensor::new(out, flat.gather(&idx))?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let (axis, out) = self.check(cx.inputs)?;
        let out_strides = out.strides();
        let mut v = Vec::new();
        let mut offset = 0;
        for (i, x) in cx.inputs.iter().enumerate() {
            let len = x.shape.dims()[axis];
            let c = StridedCopy {
                dims: x.shape.dims().to_vec(),
                src_base: 0,
                src_strides: contiguous(x.shape.dims()),
                dst_base: offset * out_strides[axis],
                dst_strides: out_strides.clone(),
            };
            c.check_rank("concat")?;
            if len > 0 {
                if x.dtype == DType::F16 {
                    let whole = StridedCopy { dims: out.dims().to_vec(), ..c };
                    v.push(whole.x16(cx, Slot::In(i), Slot::Out(0), axis, offset, offset + len)?);
                } else {
                    v.push(c.x32(cx, Slot::In(i), Slot::Out(0))?);
                }
            }
            offset += len;
        }
        Ok(v)
    }
    /// With every dim before the axis 1, input i is one contiguous run of
    /// the output (32-bit dtypes: no rounding of sizes to whole words).
    fn placed_inputs(&self, inputs: &[TensorInfo], _outputs: &[TensorInfo]) -> Option<Vec<u64>> {
        let (axis, out) = self.check(inputs).ok()?;
        if out.dims()[..axis].iter().any(|&d| d != 1) || inputs[0].dtype.size() != 4 {
            return None;
        }
        let mut at = 0u64;
        let mut offsets = Vec::with_capacity(inputs.len());
        for x in inputs {
            offsets.push(at);
            at += x.gpu_bytes();
        }
        Some(offsets)
    }
    fn backward(
        &self,
        g: &mut Graph,
        inputs: &[ValueId],
        _outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        let Some(dy) = d[0] else { return Ok(vec![None; inputs.len()]) };
        let axis = g.shape(inputs[0]).axis(self.axis, "concat")? as i64;
        let mut start = 0i64;
        let mut out = Vec::with_capacity(inputs.len());
        for &x in inputs {
            let len = g.shape(x).dims()[axis as usize] as i64;
            out.push(Some(g.slice(dy, axis, start, start + len, 1)?));
            start += len;
        }
        Ok(out)
    }
}

// -------------------------------------------------------------- builder --

impl Graph {
    pub fn concat(&mut self, xs: &[ValueId], axis: i64) -> Result<ValueId> {
        self.apply1(Arc::new(Concat { axis }), xs)
    }
    /// x[start:end:step] along `axis`.
    pub fn slice(&mut self, x: ValueId, axis: i64, start: i64, end: i64, step: i64) -> Result<ValueId> {
        self.apply1(Arc::new(Slice { starts: vec![start], ends: vec![end], axes: vec![axis], steps: vec![step] }), &[x])
    }
    pub fn permute(&mut self, x: ValueId, perm: &[usize]) -> Result<ValueId> {
        self.apply1(Arc::new(Permute { perm: perm.to_vec() }), &[x])
    }
    /// Swaps two axes.
    pub fn transpose(&mut self, x: ValueId, a: i64, b: i64) -> Result<ValueId> {
        let s = self.shape(x).clone();
        let (a, b) = (s.axis(a, "transpose")?, s.axis(b, "transpose")?);
        let mut perm: Vec<usize> = (0..s.rank()).collect();
        perm.swap(a, b);
        self.permute(x, &perm)
    }
    /// x broadcast to `shape`.
    pub fn expand(&mut self, x: ValueId, shape: &Shape) -> Result<ValueId> {
        self.apply1(Arc::new(Expand { shape: shape.clone() }), &[x])
    }
    pub fn reshape(&mut self, x: ValueId, shape: &[i64]) -> Result<ValueId> {
        self.apply1(Arc::new(Reshape { shape: shape.to_vec() }), &[x])
    }
    /// `x` itself, through which no gradient flows (PyTorch's `detach`): for
    /// coefficients computed from values that the loss must not push on,
    /// such as the KL balancing weights of a VAE.
    pub fn stop_gradient(&mut self, x: ValueId) -> Result<ValueId> {
        self.apply1(Arc::new(StopGradient), &[x])
    }
}

/// The identity without a gradient (see `Graph::stop_gradient`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StopGradient;

impl Op for StopGradient {
    fn name(&self) -> &'static str {
        "stop_gradient"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("stop_gradient", inputs, 1, 1)?;
        Ok(vec![inputs[0].clone()])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        Ok(vec![inputs[0].clone()])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let n = cx.inputs[0].numel();
        let c = StridedCopy { dims: vec![n], src_base: 0, src_strides: vec![1], dst_base: 0, dst_strides: vec![1] };
        c.encode(cx, cx.inputs[0].dtype, "stop_gradient")
    }
    fn view(&self, _inputs: &[TensorInfo], _outputs: &[TensorInfo]) -> Option<u64> {
        Some(0)
    }
    /// Deliberately none: the input is treated as a constant.
    fn backward(
        &self,
        _g: &mut Graph,
        _inputs: &[ValueId],
        _outputs: &[ValueId],
        _d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        Ok(vec![None])
    }
}

/// The identity as a real copy into a buffer of its own (never a view): the
/// GPU plan inserts it where a value must live in two places, e.g. one
/// gradient shared by two parameters of one packed optimizer step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Copy;

impl Op for Copy {
    fn name(&self) -> &'static str {
        "copy"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("copy", inputs, 1, 1)?;
        Ok(vec![inputs[0].clone()])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        Ok(vec![inputs[0].clone()])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let n = cx.inputs[0].numel();
        let c = StridedCopy { dims: vec![n], src_base: 0, src_strides: vec![1], dst_base: 0, dst_strides: vec![1] };
        c.encode(cx, cx.inputs[0].dtype, "copy")
    }
    fn backward(
        &self,
        _g: &mut Graph,
        _inputs: &[ValueId],
        _outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        Ok(vec![d[0]])
    }
}

// ------------------------------------------------------------- registry --

fn usizes(a: &Attrs, name: &str, op: &str) -> Result<Vec<usize>> {
    a.ints(name, &[])?
        .into_iter()
        .map(|v| usize::try_from(v).map_err(|_| Error::Attr(format!("{op}: {name} must be non-negative"))))
        .collect()
}

pub fn specs() -> Vec<OpSpec> {
    vec![
        OpSpec {
            name: "stop_gradient",
            summary: "identity through which no gradient flows (detach)",
            inputs: &["x"],
            outputs: &["y"],
            attrs: &[],
            build: |_| Ok(Arc::new(StopGradient)),
        },
        OpSpec {
            name: "copy",
            summary: "identity as a copy into a buffer of its own (never a view)",
            inputs: &["x"],
            outputs: &["y"],
            attrs: &[],
            build: |_| Ok(Arc::new(Copy)),
        },
        OpSpec {
            name: "slice",
            summary: "x[start:end:step] on some axes (Python/ONNX rules)",
            inputs: &["x"],
            outputs: &["y"],
            attrs: &[
                AttrSpec { name: "starts", doc: "list (required)" },
                AttrSpec { name: "ends", doc: "list (required)" },
                AttrSpec { name: "axes", doc: "list = 0..len(starts)" },
                AttrSpec { name: "steps", doc: "list = all 1" },
            ],
            build: |a: &Attrs| -> Result<OpRef> {
                let starts = a.ints("starts", &[])?;
                if starts.is_empty() {
                    return Err(Error::Attr("slice: attributes 'starts' and 'ends' are required".into()));
                }
                Ok(Arc::new(Slice {
                    starts,
                    ends: a.ints("ends", &[])?,
                    axes: a.ints("axes", &[])?,
                    steps: a.ints("steps", &[])?,
                }))
            },
        },
        OpSpec {
            name: "permute",
            summary: "reorder axes: y.shape[i] = x.shape[perm[i]]",
            inputs: &["x"],
            outputs: &["y"],
            attrs: &[AttrSpec { name: "perm", doc: "list (required)" }],
            build: |a: &Attrs| -> Result<OpRef> { Ok(Arc::new(Permute { perm: usizes(a, "perm", "permute")? })) },
        },
        OpSpec {
            name: "transpose",
            summary: "swap two axes (permute)",
            inputs: &["x"],
            outputs: &["y"],
            attrs: &[AttrSpec { name: "dim0", doc: "integer = -2" }, AttrSpec { name: "dim1", doc: "integer = -1" }],
            build: |a: &Attrs| -> Result<OpRef> {
                Ok(Arc::new(Transpose { dim0: a.int("dim0", -2)?, dim1: a.int("dim1", -1)? }))
            },
        },
        OpSpec {
            name: "reshape",
            summary: "same elements, new shape (one dim may be -1)",
            inputs: &["x"],
            outputs: &["y"],
            attrs: &[AttrSpec { name: "shape", doc: "list (required)" }],
            build: |a: &Attrs| -> Result<OpRef> { Ok(Arc::new(Reshape { shape: a.ints("shape", &[])? })) },
        },
        OpSpec {
            name: "expand",
            summary: "broadcast x to a shape",
            inputs: &["x"],
            outputs: &["y"],
            attrs: &[AttrSpec { name: "shape", doc: "list (required)" }],
            build: |a: &Attrs| -> Result<OpRef> {
                Ok(Arc::new(Expand { shape: Shape::new(usizes(a, "shape", "expand")?) }))
            },
        },
        OpSpec {
            name: "slice_backward",
            summary: "backward of slice: dy placed into zeros of the input shape",
            inputs: &["dy"],
            outputs: &["dx"],
            attrs: &[
                AttrSpec { name: "shape", doc: "list: the forward input's shape (required)" },
                AttrSpec { name: "starts", doc: "list (required)" },
                AttrSpec { name: "ends", doc: "list (required)" },
                AttrSpec { name: "axes", doc: "list = 0..len(starts)" },
                AttrSpec { name: "steps", doc: "list = all 1" },
            ],
            build: |a: &Attrs| -> Result<OpRef> {
                let slice = Slice {
                    starts: a.ints("starts", &[])?,
                    ends: a.ints("ends", &[])?,
                    axes: a.ints("axes", &[])?,
                    steps: a.ints("steps", &[])?,
                };
                Ok(Arc::new(SliceBackward { slice, shape: Shape::new(usizes(a, "shape", "slice_backward")?) }))
            },
        },
        OpSpec {
            name: "concat",
            summary: "join inputs along an axis",
            inputs: &["x..."],
            outputs: &["y"],
            attrs: &[AttrSpec { name: "axis", doc: "integer = 0" }],
            build: |a: &Attrs| -> Result<OpRef> { Ok(Arc::new(Concat { axis: a.int("axis", 0)? })) },
        },
    ]
}

/// `transpose` as an op of its own (the CLI's form): a permute of two axes
/// resolved against the input's rank.
#[derive(Debug, Clone)]
pub struct Transpose {
    pub dim0: i64,
    pub dim1: i64,
}

impl Transpose {
    fn permute(&self, s: &Shape) -> Result<Permute> {
        let (a, b) = (s.axis(self.dim0, "transpose")?, s.axis(self.dim1, "transpose")?);
        let mut perm: Vec<usize> = (0..s.rank()).collect();
        perm.swap(a, b);
        Ok(Permute { perm })
    }
}

impl Op for Transpose {
    fn name(&self) -> &'static str {
        "transpose"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("transpose", inputs, 1, 1)?;
        self.permute(&inputs[0].shape)?.infer(inputs)
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        self.permute(inputs[0].shape())?.cpu(inputs)
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        self.permute(&cx.inputs[0].shape)?.encode(cx)
    }
    fn backward(
        &self,
        g: &mut Graph,
        _inputs: &[ValueId],
        _outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        let Some(dy) = d[0] else { return Ok(vec![None]) };
        Ok(vec![Some(g.transpose(dy, self.dim0, self.dim1)?)])
    }
}

// -------------------------------------------------------------- samples --

fn half_tensor(shape: &[usize], seed: u64) -> Tensor {
    let t = uniform(shape, -100.0, 100.0, seed);
    let h = t.as_f32().expect("f32").iter().map(|&x| half::f16::from_f32(x)).collect();
    Tensor::from_f16(shape, h).expect("same numel")
}

pub fn samples() -> Vec<Sample> {
    let mut v = Vec::new();
    for (shape, seed) in [(vec![5], 1u64), (vec![3, 4, 5], 2), (vec![0], 3)] {
        v.push(Sample {
            name: format!("stop_gradient {shape:?}"),
            op: Arc::new(StopGradient),
            inputs: vec![normal(shape.clone(), 40 + seed)],
            tol: Tol::EXACT,
            edge_case: false,
        });
        v.push(Sample {
            name: format!("copy {shape:?}"),
            op: Arc::new(Copy),
            inputs: vec![normal(shape.clone(), 50 + seed)],
            tol: Tol::EXACT,
            edge_case: false,
        });
    }
    // Each layout case is run for f32, i32 and f16 (odd sizes exercise the half-word path).
    let inputs = |shape: &[usize], seed: u64| -> Vec<(&'static str, Tensor)> {
        vec![("f32", normal(shape, seed)), ("i32", ints(shape, -1000, 1000, seed)), ("f16", half_tensor(shape, seed))]
    };
    let slices: Vec<(&[usize], Slice)> = vec![
        (&[10], Slice { starts: vec![2], ends: vec![7], axes: vec![], steps: vec![] }),
        (&[10], Slice { starts: vec![-3], ends: vec![100], axes: vec![], steps: vec![] }),
        (&[10], Slice { starts: vec![8], ends: vec![1], axes: vec![], steps: vec![-3] }),
        (&[10], Slice { starts: vec![-1], ends: vec![-100], axes: vec![], steps: vec![-1] }),
        (&[4, 7, 5], Slice { starts: vec![1, 0], ends: vec![3, 5], axes: vec![0, 2], steps: vec![1, 2] }),
        (&[4, 7, 5], Slice { starts: vec![3], ends: vec![3], axes: vec![1], steps: vec![] }),
        (&[3, 9], Slice { starts: vec![1], ends: vec![8], axes: vec![-1], steps: vec![3] }),
    ];
    for (k, (shape, s)) in slices.into_iter().enumerate() {
        for (d, x) in inputs(shape, 500 + k as u64) {
            v.push(Sample {
                name: format!("slice {shape:?} {s:?} {d}"),
                op: Arc::new(s.clone()),
                inputs: vec![x],
                tol: Tol::EXACT,
                edge_case: false,
            });
        }
    }
    let perms: [(&[usize], &[usize]); 6] = [
        (&[2, 3, 2, 3, 2], &[4, 2, 0, 3, 1]),
        (&[3, 5], &[1, 0]),
        (&[2, 3, 4], &[2, 0, 1]),
        (&[2, 3, 4, 5], &[3, 1, 0, 2]),
        (&[7], &[0]),
        (&[1, 33, 1], &[2, 1, 0]),
    ];
    for (k, (shape, perm)) in perms.iter().enumerate() {
        for (d, x) in inputs(shape, 520 + k as u64) {
            v.push(Sample {
                name: format!("permute {shape:?} {perm:?} {d}"),
                op: Arc::new(Permute { perm: perm.to_vec() }),
                inputs: vec![x],
                tol: Tol::EXACT,
                edge_case: false,
            });
        }
    }
    for (d, x) in inputs(&[2, 3, 5], 530) {
        v.push(Sample {
            name: format!("transpose [2, 3, 5] {d}"),
            op: Arc::new(Transpose { dim0: 0, dim1: -1 }),
            inputs: vec![x],
            tol: Tol::EXACT,
            edge_case: false,
        });
    }
    for (d, x) in inputs(&[3, 7], 531) {
        v.push(Sample {
            name: format!("reshape [3, 7] -> [7, -1] {d}"),
            op: Arc::new(Reshape { shape: vec![7, -1] }),
            inputs: vec![x],
            tol: Tol::EXACT,
            edge_case: false,
        });
    }
    let expands: [(&[usize], &[usize]); 4] =
        [(&[3, 1], &[3, 4]), (&[5], &[2, 3, 5]), (&[1], &[7]), (&[2, 1, 3], &[2, 4, 3])];
    for (k, (from, to)) in expands.iter().enumerate() {
        for (d, x) in inputs(from, 535 + k as u64) {
            v.push(Sample {
                name: format!("expand {from:?} -> {to:?} {d}"),
                op: Arc::new(Expand { shape: Shape::new(*to) }),
                inputs: vec![x],
                tol: Tol::EXACT,
                edge_case: false,
            });
        }
    }
    let backs: Vec<(&[usize], Slice)> = vec![
        (&[10], Slice { starts: vec![2], ends: vec![7], axes: vec![], steps: vec![] }),
        (&[10], Slice { starts: vec![8], ends: vec![1], axes: vec![], steps: vec![-3] }),
        (&[4, 7, 5], Slice { starts: vec![1, 4], ends: vec![3, 0], axes: vec![0, 2], steps: vec![1, -2] }),
        (&[4, 7, 5], Slice { starts: vec![3], ends: vec![3], axes: vec![1], steps: vec![] }),
        // Steps of 1 up to rank 4 take the one-pass generated kernel; rank 5 the fill + copy.
        (&[4, 7, 5], Slice { starts: vec![1, 2, 1], ends: vec![3, 6, 5], axes: vec![], steps: vec![] }),
        (&[2, 3, 4, 5], Slice { starts: vec![1, 3], ends: vec![3, 5], axes: vec![1, 3], steps: vec![] }),
        (&[2, 1, 3, 2, 4], Slice { starts: vec![1], ends: vec![3], axes: vec![4], steps: vec![] }),
    ];
    for (k, (shape, s)) in backs.into_iter().enumerate() {
        let fwd = s.plan(&Shape::new(shape)).expect("valid slice");
        let dy = normal(fwd.dims.clone(), 560 + k as u64);
        v.push(Sample {
            name: format!("slice_backward {shape:?} {s:?}"),
            op: Arc::new(SliceBackward { slice: s, shape: Shape::new(shape) }),
            inputs: vec![dy],
            tol: Tol::EXACT,
            edge_case: false,
        });
    }
    let concats: [(&[&[usize]], i64); 5] = [
        (&[&[3], &[4]], 0),
        (&[&[2, 3], &[2, 1], &[2, 5]], 1),
        (&[&[1, 3], &[3, 3]], 0),
        (&[&[2, 3, 3], &[2, 0, 3], &[2, 1, 3]], 1),
        (&[&[3, 2, 5], &[3, 2, 5]], -1),
    ];
    for (k, (shapes, axis)) in concats.iter().enumerate() {
        for (di, d) in ["f32", "i32", "f16"].iter().enumerate() {
            let xs: Vec<Tensor> = shapes
                .iter()
                .enumerate()
                .map(|(j, s)| inputs(s, 540 + 10 * k as u64 + j as u64).swap_remove(di).1)
                .collect();
            v.push(Sample {
                name: format!("concat {shapes:?} axis={axis} {d}"),
                op: Arc::new(Concat { axis: *axis }),
                inputs: xs,
                tol: Tol::EXACT,
                edge_case: false,
            });
        }
    }
    v
}
