//! Batched matrix product with optional transposes and NumPy batch
//! broadcasting: a [.., M, K] @ b [.., K, N] -> [.., M, N]. Kernels: the
//! generated matmul family (src/shaders/gen_matmul.rs writes one kernel per
//! entry of the tile tables below).
//!
//! Kernel choice: register-blocked tiles without workgroup memory (on
//! llvmpipe workgroup-memory tiling measured ~8x slower). When N % 4 == 0 each
//! invocation keeps RM x 4CV outputs in vec4 accumulators; otherwise scalar
//! tiles. transpose_a is free (A is read through strides); transpose_b is a
//! transpose into scratch first, then the same kernels (a B^T with K <= 16
//! is read in place). Where subgroups have 8+ lanes the tiles come from the
//! generated matmul_shared family: each A value is loaded by one lane and
//! broadcast (a uniform load costs like a gather on llvmpipe: 1.5x at
//! 512^3). K > 32768 is split into one dispatch per chunk (the loop limiter).

use super::kernel::{MAX_RANK, u32_of};
use super::kernel::{broadcast_shape, broadcast_strides, coalesce};
use super::testdata::normal;
use super::uniforms::{MatmulParams, SplitKSumParams, TransposeParams, vec4x2};
use super::{AttrSpec, Attrs, Dispatch, EncodeCtx, Op, OpRef, OpSpec, Sample, Slot, Tol, expect_inputs};
use crate::graph::{Graph, ValueId};
use crate::tensor::{DType, Shape, Tensor, TensorInfo};
use crate::{Result, shape_err};
use std::sync::Arc;

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Matmul {
    pub transpose_a: bool,
    pub transpose_b: bool,
    /// Every lane loads its own A values even where subgroups could share
    /// them (conformance samples test both kernel sets).
    pub plain: bool,
}

/// The shapes a matmul works on.
struct Dims {
    m: usize,
    k: usize,
    n: usize,
    batch: Shape,
    a_batch: Shape,
    b_batch: Shape,
}

impl Matmul {
    fn dims(&self, a: &Shape, b: &Shape) -> Result<Dims> {
        if a.rank() < 2 || b.rank() < 2 {
            return Err(shape_err!(
                "matmul: inputs need at least 2 dims (a is {a}, b is {b}); reshape vectors to [1, K] or [K, 1]"
            ));
        }
        let (ra, rb) = (a.rank(), b.rank());
        let (m, ka) =
            if self.transpose_a { (a.dims()[ra - 1], a.dims()[ra - 2]) } else { (a.dims()[ra - 2], a.dims()[ra - 1]) };
        let (kb, n) =
            if self.transpose_b { (b.dims()[rb - 1], b.dims()[rb - 2]) } else { (b.dims()[rb - 2], b.dims()[rb - 1]) };
        if ka != kb {
            return Err(shape_err!(
                "matmul: inner dims differ: a {a}{} has K = {ka}, b {b}{} has K = {kb}",
                if self.transpose_a { " (transposed)" } else { "" },
                if self.transpose_b { " (transposed)" } else { "" }
            ));
        }
        let a_batch = Shape::new(&a.dims()[..ra - 2]);
        let b_batch = Shape::new(&b.dims()[..rb - 2]);
        let batch = broadcast_shape(&a_batch, &b_batch)
            .ok_or_else(|| shape_err!("matmul: batch dims of a {a} and b {b} do not broadcast"))?;
        Ok(Dims { m, k: ka, n, batch, a_batch, b_batch })
    }
}

impl Op for Matmul {
    fn name(&self) -> &'static str {
        "matmul"
    }

    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("matmul", inputs, 2, 2)?;
        let (a, b) = (&inputs[0], &inputs[1]);
        if a.dtype != DType::F32 || b.dtype != DType::F32 {
            return Err(shape_err!("matmul: inputs must be f32, got a {a} and b {b}"));
        }
        let d = self.dims(&a.shape, &b.shape)?;
        let mut out = d.batch.dims().to_vec();
        out.extend([d.m, d.n]);
        Ok(vec![TensorInfo::new(DType::F32, out)])
    }

    fn scratch(&self, inputs: &[TensorInfo], outputs: &[TensorInfo]) -> Vec<TensorInfo> {
        let mut v = Vec::new();
        let Ok(d) = self.dims(&inputs[0].shape, &inputs[1].shape) else { return v };
        if self.transpose_b && !self.reads_bt_in_place(d.k) {
            v.push(TensorInfo::new(DType::F32, [inputs[1].numel()]));
        }
        if d.k > K_CHUNK {
            // The chunks' partial products, summed by matmul_sum_chunks.
            v.push(TensorInfo::new(DType::F32, [d.k.div_ceil(K_CHUNK) * outputs[0].numel().max(1)]));
        }
        v
    }

    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (a, b) = (inputs[0].as_f32()?, inputs[1].as_f32()?);
        let d = self.dims(inputs[0].shape(), inputs[1].shape())?;
        let (m, k, n) = (d.m, d.k, d.n);
        let sa = broadcast_strides(&d.a_batch, &d.batch);
        let sb = broadcast_strides(&d.b_batch, &d.batch);
        let nb = d.batch.numel();
        let mut out = vec![0f32; nb * m * n];
        for z in 0..nb {
            let (mut rem, mut oa, mut ob) = (z, 0, 0);
            for i in (0..d.batch.rank()).rev() {
                let c = rem % d.batch.dims()[i];
                rem /= d.batch.dims()[i];
                oa += c * sa[i] * m * k;
                ob += c * sb[i] * k * n;
            }
            for i in 0..m {
                for j in 0..n {
                    let mut acc = 0f64;
                    for p in 0..k {
                        let x = if self.transpose_a { a[oa + p * m + i] } else { a[oa + i * k + p] };
                        let y = if self.transpose_b { b[ob + j * k + p] } else { b[ob + p * n + j] };
                        acc += x as f64 * y as f64;
                    }
                    out[z * m * n + i * n + j] = acc as f32;
                }
            }
        }
        let mut shape = d.batch.dims().to_vec();
        shape.extend([m, n]);
        Ok(vec![Tensor::from_f32(shape, out)?])
    }

    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let d = self.dims(&cx.inputs[0].shape, &cx.inputs[1].shape)?;
        let (m, k, n) = (d.m, d.k, d.n);
        let nb = d.batch.numel();
        if m == 0 || n == 0 || nb == 0 {
            return Ok(Vec::new());
        }
        let mut dispatches = Vec::new();
        let mut b_slot = Slot::In(1);
        let bt_in_place = self.reads_bt_in_place(k);
        if self.transpose_b && !bt_in_place {
            // [.., N, K] -> [.., K, N] into scratch.
            let batches = d.b_batch.numel();
            let tp = TransposeParams {
                rows: u32_of(n, "N")?,
                cols: u32_of(k, "K")?,
                batches: u32_of(batches, "batches")?,
                _pad: 0,
            };
            dispatches.push(
                Dispatch::new("matmul", "transpose_batched")
                    .uniforms(tp)
                    .read(Slot::In(1))
                    .write(Slot::Scratch(0))
                    .groups([k.div_ceil(16) as u32, n.div_ceil(16) as u32, u32_of(batches, "batches")?]),
            );
            b_slot = Slot::Scratch(0);
        }
        let strides = vec![broadcast_strides(&d.a_batch, &d.batch), broadcast_strides(&d.b_batch, &d.batch)];
        let (mut bdims, mut bstrides) = coalesce(d.batch.dims(), &strides);
        let (mut m, mut nb) = (m, nb);
        // Tall products (a linear layer over 131072 points) need more row
        // workgroups than an adapter allows along y: split the rows into
        // `split` equal blocks that become an innermost batch dim (A and C are
        // contiguous row-major, B is shared by the blocks).
        let (_, rows, _) = choose_tile(m, n, nb, k, n % 4 == 0);
        let max_dim = cx.caps.max_workgroups_per_dim as usize;
        if m.div_ceil(rows) > max_dim {
            // Blocks of at most max_dim rows fit whichever tile is chosen below.
            let split = (2..=m).find(|s| m % s == 0 && m / s <= max_dim).filter(|_| !self.transpose_a);
            let Some(split) = split else {
                return Err(shape_err!(
                    "matmul: M = {m} rows need more than {max_dim} workgroups and cannot be split evenly (use a \
                        multiple of a power of two)"
                ));
            };
            for s in bstrides.iter_mut().flat_map(|v| v.iter_mut()) {
                *s *= split;
            }
            bdims.push(split);
            bstrides[0].push(1);
            bstrides[1].push(0);
            m /= split;
            nb *= split;
        }
        if bdims.len() > MAX_RANK {
            return Err(shape_err!("matmul: {} batch dims after merging exceed {MAX_RANK}", bdims.len()));
        }
        let scale =
            |v: &[usize], by: usize| v.iter().map(|&s| u32_of(s * by, "batch stride")).collect::<Result<Vec<u32>>>();
        let (a_rs, a_ks) = if self.transpose_a { (1, m) } else { (k, 1) };
        let (a_bs, b_bs) = (scale(&bstrides[0], m * k)?, scale(&bstrides[1], k * n)?);
        // Split-K: a long K becomes `chunks` products of at most K_CHUNK steps,
        // one dispatch each (A and B offset to the chunk's first k), written
        // to scratch and summed in chunk order. Separate dispatches, not a
        // batch dim: llvmpipe's loop limiter also cut chunks that were
        // workgroups of one dispatch (a [1, 70000] @ [70000, 4] product of
        // ones in three z workgroups summed to 65533).
        let chunks = k.div_ceil(K_CHUNK).max(1);
        if chunks > MAX_K_CHUNKS {
            return Err(shape_err!(
                "matmul: K = {k} exceeds {} (the longest inner dim a product sums)",
                K_CHUNK * MAX_K_CHUNKS
            ));
        }
        let k_step = k.div_ceil(chunks);
        // B^T read in place: rows of B (k) one element apart, columns K apart; scalar kernels.
        let (b_rs, b_cs) = if bt_in_place { (1, k) } else { (n, 1) };
        let vec4 = n % 4 == 0 && !bt_in_place;
        let total = nb * m * n;
        u32_of(total * chunks, "output elements")?;
        let (entry, rows, cols) = choose_tile(m, n, nb, k, vec4);
        let groups = [n.div_ceil(cols * WGX) as u32, m.div_ceil(rows) as u32, u32_of(nb, "batch")?];
        let product =
            if chunks > 1 { Slot::Scratch((self.transpose_b && !bt_in_place) as usize) } else { Slot::Out(0) };
        // A loaded once per 8 lanes and broadcast where subgroups have 8+ lanes (the workgroup is one).
        let family = if cx.caps.broadcast_lanes() == WGX && !self.plain { "matmul_shared" } else { "matmul" };
        for c in 0..chunks {
            let (k0, k1) = (c * k_step, ((c + 1) * k_step).min(k));
            let params = MatmulParams {
                m: u32_of(m, "M")?,
                n: u32_of(n, "N")?,
                k: u32_of(k1 - k0, "K")?,
                batch_rank: bdims.len() as u32,
                a_row_stride: u32_of(a_rs, "stride")?,
                a_k_stride: u32_of(a_ks, "stride")?,
                b_row_stride: u32_of(b_rs, "stride")?,
                n4: u32_of(n / 4, "N/4")?,
                a_base: u32_of(k0 * a_ks, "A offset")?,
                b_base: u32_of(k0 * b_rs, "B offset")?,
                c_base: u32_of(c * total, "C offset")?,
                b_col_stride: u32_of(b_cs, "stride")?,
                batch_dims: vec4x2(&bdims.iter().map(|&x| x as u32).collect::<Vec<_>>()),
                a_batch_strides: vec4x2(&a_bs),
                b_batch_strides: vec4x2(&b_bs),
            };
            dispatches.push(
                Dispatch::new(family, entry)
                    .constant("WGX", WGX as f64)
                    .uniforms(params)
                    .read(Slot::In(0))
                    .read(b_slot)
                    .write(product)
                    .groups(groups),
            );
        }
        if chunks > 1 {
            let sp =
                SplitKSumParams { total: u32_of(total, "output elements")?, chunks: chunks as u32, _pad0: 0, _pad1: 0 };
            dispatches.push(
                Dispatch::new("matmul", "matmul_sum_chunks")
                    .uniforms(sp)
                    .read(product)
                    .write(Slot::Out(0))
                    .groups(cx.grid(total, 256)),
            );
        }
        Ok(dispatches)
    }

    fn flops(&self, inputs: &[TensorInfo]) -> f64 {
        self.dims(&inputs[0].shape, &inputs[1].shape).map_or(0.0, |d| 2.0 * (d.m * d.n * d.k * d.batch.numel()) as f64)
    }
    /// With C = op(A) op(B): d op(A) = dC op(B)^T and d op(B) = op(A)^T dC,
    /// transposed back where A or B was stored transposed, then summed over
    /// broadcast batch dims.
    fn backward(
        &self,
        g: &mut Graph,
        inputs: &[ValueId],
        _outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        let Some(dc) = d[0] else { return Ok(vec![None, None]) };
        let (a, b) = (inputs[0], inputs[1]);
        let (ta, tb) = (self.transpose_a, self.transpose_b);
        let da = if ta { g.matmul_t(b, dc, tb, true)? } else { g.matmul_t(dc, b, false, !tb)? };
        let db = if tb { g.matmul_t(dc, a, true, ta)? } else { g.matmul_t(a, dc, !ta, false)? };
        let (sa, sb) = (g.shape(a).clone(), g.shape(b).clone());
        Ok(vec![Some(g.sum_to_shape(da, &sa)?), Some(g.sum_to_shape(db, &sb)?)])
    }
}

/// Lanes per workgroup along N.
const WGX: usize = 8;

/// K up to which a B^T is read in place (each column's K values are one
/// short contiguous run) instead of transposed into scratch first: the
/// pillar encoder's [16, 9] @ [N, 9]^T spent as long transposing as multiplying.
const SHORT_K: usize = 16;

impl Matmul {
    fn reads_bt_in_place(&self, k: usize) -> bool {
        self.transpose_b && k <= SHORT_K
    }
}

/// K steps one invocation sums at most: a longer K is split into chunks
/// (llvmpipe ends an invocation's loops after 65535 iterations in all and
/// silently returns what it has: a [16, 81920] @ [81920, 9] product of ones
/// gave 65534 everywhere before the split).
pub const K_CHUNK: usize = 32768;
/// Chunks of one product at most (K <= 2^25, ~33.5M).
const MAX_K_CHUNKS: usize = 1024;

/// (rows, vec4 columns, entry) per invocation, biggest first. These tables are
/// the single source of the matmul kernels: src/shaders/gen_matmul.rs writes
/// one entry point per row (in both families), named by its entry.
pub const VEC4_TILES: [(usize, usize, &str); 12] = [
    (32, 8, "matmul_v4_r32c8"),
    (16, 8, "matmul_v4_r16c8"),
    (16, 4, "matmul_v4_r16c4"),
    (8, 4, "matmul_v4_r8c4"),
    (8, 2, "matmul_v4_r8c2"),
    (4, 4, "matmul_v4_r4c4"),
    (4, 2, "matmul_v4_r4c2"),
    (4, 1, "matmul_v4_r4c1"),
    (1, 8, "matmul_v4_r1c8"),
    (1, 4, "matmul_v4_r1c4"),
    (1, 2, "matmul_v4_r1c2"),
    (1, 1, "matmul_v4_r1c1"),
];
/// (rows, columns, entry) of the scalar kernels (N % 4 != 0).
pub const SCALAR_TILES: [(usize, usize, &str); 6] = [
    (16, 4, "matmul_s_r16c4"),
    (8, 4, "matmul_s_r8c4"),
    (4, 4, "matmul_s_r4c4"),
    (4, 1, "matmul_s_r4c1"),
    (1, 4, "matmul_s_r1c4"),
    (1, 1, "matmul_s_r1c1"),
];

/// K from which a product that no tile covers well (too few outputs: a
/// linear layer's weight gradient over 81920 points, [16, 9]) takes the tile
/// of fewest workgroups. Every workgroup streams its rows of A and columns of
/// B over all of K, so 32 small tiles read the operands 32 times: PillarFlowNet's
/// two pillar-encoder weight gradients took 1 s of a 5.9 s training step
/// that way on llvmpipe (one thread). Every tile sums each output over k in
/// the same order, so the choice never changes a bit of the result.
const LONG_K: usize = 4096;

/// The biggest tile that still gives the adapter enough workgroups to share
/// out (at least 16) and wastes at most 30% of its work on padding; failing
/// that, for a long K the tile of fewest workgroups (then least padding),
/// else the smallest tile. Returns (entry, rows, columns) per invocation.
fn choose_tile(m: usize, n: usize, batches: usize, k: usize, vec4: bool) -> (&'static str, usize, usize) {
    let tiles: Vec<(usize, usize, &'static str)> =
        if vec4 { VEC4_TILES.iter().map(|&(r, cv, e)| (r, 4 * cv, e)).collect() } else { SCALAR_TILES.to_vec() };
    let fit = |rows: usize, cols: usize| {
        let (gx, gy) = (n.div_ceil(cols * WGX), m.div_ceil(rows));
        (gx * gy * batches, (gx * cols * WGX * gy * rows) as f64 / (m * n).max(1) as f64)
    };
    for &(rows, cols, entry) in &tiles {
        let (groups, waste) = fit(rows, cols);
        if groups >= 16 && waste <= 1.3 {
            return (entry, rows, cols);
        }
    }
    let fallback = if k >= LONG_K {
        tiles.iter().min_by(|a, b| {
            let (fa, fb) = (fit(a.0, a.1), fit(b.0, b.1));
            fa.0.cmp(&fb.0).then(fa.1.total_cmp(&fb.1))
        })
    } else {
        tiles.last()
    };
    let &(rows, cols, entry) = fallback.expect("tiles");
    (entry, rows, cols)
}

impl Graph {
    /// a @ b, batched over leading dims.
    pub fn matmul(&mut self, a: ValueId, b: ValueId) -> Result<ValueId> {
        self.apply1(Arc::new(Matmul::default()), &[a, b])
    }
    /// op(a) @ op(b) where op transposes the last two dims when asked.
    pub fn matmul_t(&mut self, a: ValueId, b: ValueId, transpose_a: bool, transpose_b: bool) -> Result<ValueId> {
        self.apply1(Arc::new(Matmul { transpose_a, transpose_b, plain: false }), &[a, b])
    }
}

pub fn specs() -> Vec<OpSpec> {
    vec![OpSpec {
        name: "matmul",
        summary: "batched a @ b over leading (broadcast) dims",
        inputs: &["a", "b"],
        outputs: &["out"],
        attrs: &[
            AttrSpec { name: "transpose_a", doc: "bool = false: use a^T (last two dims)" },
            AttrSpec { name: "transpose_b", doc: "bool = false: use b^T (last two dims)" },
        ],
        build: |a: &Attrs| -> Result<OpRef> {
            Ok(Arc::new(Matmul {
                transpose_a: a.bool("transpose_a", false)?,
                transpose_b: a.bool("transpose_b", false)?,
                plain: false,
            }))
        },
    }]
}

pub fn samples() -> Vec<Sample> {
    let mut v = Vec::new();
    // (a shape, b shape) for a @ b before transposes; covers every tile kernel.
    let cases: [(&[usize], &[usize]); 12] = [
        (&[1, 1], &[1, 1]),
        (&[3, 5], &[5, 7]),
        (&[4, 8], &[8, 16]),
        (&[33, 17], &[17, 260]),
        (&[64, 64], &[64, 64]),
        (&[40, 9], &[9, 128]),
        (&[7, 13], &[13, 96]),
        (&[2, 3, 4, 6], &[6, 5]),
        (&[2, 1, 5, 3], &[4, 3, 8]),
        (&[129, 31], &[31, 1]),
        (&[0, 4], &[4, 3]),
        (&[5, 0], &[0, 4]),
    ];
    // (M, N) that reach each tile kernel (see choose_tile), at K = 9, no transposes.
    let tiles: [(usize, usize); 16] = [
        (4, 99),
        (7, 57),
        (31, 51),
        (27, 117),
        (64, 99),
        (4, 200),
        (8, 200),
        (17, 200),
        (16, 100),
        (16, 200),
        (24, 300),
        (25, 256),
        (64, 200),
        (25, 1024),
        (256, 200),
        (128, 1024),
    ];
    for (i, &(m, n)) in tiles.iter().enumerate() {
        // Each tile with A shared by subgroup broadcasts (where the adapter has them) and without.
        for plain in [false, true] {
            v.push(Sample {
                name: format!("matmul tile [{m}, 9] @ [9, {n}]{}", if plain { " plain" } else { "" }),
                op: Arc::new(Matmul { plain, ..Matmul::default() }),
                inputs: vec![normal([m, 9], 150 + i as u64), normal([9, n], 250 + i as u64)],
                tol: Tol::new(3e-5, 1e-5),
                edge_case: true,
            });
        }
    }
    // More row workgroups than an adapter allows along y: the rows are split into a batch dim.
    v.push(Sample {
        name: "matmul tall [131072, 9] @ [9, 16] (row split)".into(),
        op: Arc::new(Matmul::default()),
        inputs: vec![normal([131072, 9], 177), normal([9, 16], 277)],
        tol: Tol::new(3e-5, 1e-5),
        edge_case: false,
    });
    // K longer than one dispatch may loop (split-K: one dispatch per chunk,
    // summed in order). An f32 running sum of 70001 unit-variance products
    // (partial sums ~ 265) drifts ~ sqrt(K) eps 265 ~ 4e-3 from the f64 reference.
    for (i, (ta, tb)) in [(false, false), (true, true)].into_iter().enumerate() {
        let k = 70001;
        let (sa, sb) = (if ta { [k, 3] } else { [3, k] }, if tb { [5, k] } else { [k, 5] });
        v.push(Sample {
            name: format!("matmul split-K {sa:?} @ {sb:?} ta={ta} tb={tb}"),
            op: Arc::new(Matmul { transpose_a: ta, transpose_b: tb, plain: false }),
            inputs: vec![normal(sa, 180 + i as u64), normal(sb, 280 + i as u64)],
            tol: Tol::new(8e-3, 1e-5),
            edge_case: false,
        });
    }
    for (i, (sa, sb)) in cases.iter().enumerate() {
        for (ta, tb) in [(false, false), (true, false), (false, true), (true, true)] {
            let tr = |s: &[usize], t: bool| {
                let mut s = s.to_vec();
                let r = s.len();
                if t {
                    s.swap(r - 1, r - 2);
                }
                s
            };
            let k = sa[sa.len() - 1] as f64;
            v.push(Sample {
                name: format!("matmul {sa:?} @ {sb:?} ta={ta} tb={tb}"),
                op: Arc::new(Matmul { transpose_a: ta, transpose_b: tb, plain: false }),
                inputs: vec![normal(tr(sa, ta), 100 + i as u64), normal(tr(sb, tb), 200 + i as u64)],
                tol: Tol::new(1e-5 * k.sqrt().max(1.0), 1e-5),
                edge_case: false,
            });
        }
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A long K with few outputs reads its operands once (one workgroup), a short one spreads out.
    #[test]
    fn a_long_k_with_few_outputs_takes_the_tile_of_fewest_workgroups() {
        assert_eq!(choose_tile(16, 9, 1, 81920, false).0, "matmul_s_r16c4");
        assert_eq!(choose_tile(3, 5, 1, 70001, false).0, "matmul_s_r4c1");
        assert_eq!(choose_tile(16, 9, 1, 9, false).0, "matmul_s_r1c1");
        // Enough outputs: the usual rule, whatever K.
        assert_eq!(choose_tile(512, 512, 1, 81920, true), choose_tile(512, 512, 1, 9, true));
    }

    /// Every generated kernel must be reached by some conformance sample.
    #[test]
    fn samples_reach_every_tile_kernel() {
        let mut used = std::collections::BTreeSet::new();
        for s in samples() {
            let caps = crate::ops::Caps::default();
            let ins: Vec<TensorInfo> = s.inputs.iter().map(|t| t.info()).collect();
            let outs = s.op.infer(&ins).unwrap();
            for d in s.op.encode(&EncodeCtx { inputs: &ins, outputs: &outs, caps }).unwrap() {
                used.insert(d.entry);
            }
        }
        let all: Vec<&str> = VEC4_TILES.iter().map(|t| t.2).chain(SCALAR_TILES.iter().map(|t| t.2)).collect();
        let missing: Vec<&&str> = all.iter().filter(|e| !used.contains(**e)).collect();
        assert!(missing.is_empty(), "no sample reaches {missing:?}");
        assert!(used.contains("transpose_batched"));
    }
}
