//! Neighbour search in point clouds: `knn`, `ball_query`, `three_nn`.
//! Kernels: shaders/points.wgsl (brute force) and shaders/spatial_grid.wgsl
//! (a uniform grid per cloud, points sorted by cell, for large clouds); both
//! keep each query's list with the generated topk fragment (`//!include topk`,
//! written by src/shaders/gen_topk.rs for KMAX slots: straight-line code,
//! constant slot indices).
//!
//! Shapes: queries [B, M, 3], points [B, N, 3], optional count u32 [B] (the
//! valid points of each padded cloud). Distances are squared Euclidean,
//! ((dx dx + dy dy) + dz dz) in f32, bit-identical on CPU and GPU.
//!
//! Pinned:
//! - kNN: neighbours ascending by (d2, index), the query itself included when
//!   it is in the cloud; a NaN distance ranks as +inf; when k exceeds the
//!   valid count the slots repeat the last neighbour; an empty cloud gives
//!   index 0 and d2 = +inf in every slot. three_nn is kNN with k = 3.
//! - Ball query: inside means d2 < r2 (strict); the first k hits in index
//!   order; unfilled slots repeat the first hit; no hit -> all slots 0 and
//!   count 0; count = min(hits, k).
//! - The grid changes the cost, never the result: `algorithm=grid` and
//!   `algorithm=brute` agree exactly, also for dense cells, far outliers and
//!   piles of identical points (its searches resume over as many dispatches
//!   as a query's worst case needs).
//! - Work is bounded: a search visits at most `MAX_SEARCH_VISITS` points in
//!   all. Brute force (and the CPU reference) is refused before it runs when
//!   B M N exceeds it; the grid fails the run with an error, before any
//!   search, when the points in the queries' own cells (which every query
//!   scans) already exceed it. `algorithm=grid` takes clouds of at most
//!   `GRID_MAX_POINTS`; `auto` uses brute force beyond.

use super::kernel::{LOOP_BUDGET, u32_of};
use super::points::PointParams;
use super::sort::{radix_passes, radix_scratch, segments_scratch, sort_segments};
use super::testdata::{normal, uniform};
use super::uniforms::SpatialGridParams;
use super::{AttrSpec, Attrs, Dispatch, EncodeCtx, Op, OpRef, OpSpec, Sample, Slot, Tol, expect_inputs};
use crate::graph::{Graph, ValueId};
use crate::tensor::{DType, Tensor, TensorInfo};
use crate::{Error, Result, shape_err};
use std::sync::Arc;

/// The most neighbours per query the kernels keep (their private lists);
/// src/shaders/gen_topk.rs writes the list's code for this many slots.
pub const KMAX: usize = 64;

/// Clouds at least this large use the grid under `algorithm=auto` (kNN:
/// brute force costs N insertions per query; ball query: brute force stops
/// after k hits, so it wins for longer). Measured on llvmpipe, bench --points.
pub const GRID_MIN_POINTS_KNN: usize = 512;
pub const GRID_MIN_POINTS_BALL: usize = 2048;

/// kNN of at most `FEW_NEIGHBOURS` takes the grid from `GRID_MIN_POINTS_FEW`
/// points when queries x points reach `GRID_MIN_PAIRS_FEW`: its cells are
/// small then (`points_per_cell`), so the walks are short. Measured on
/// SyMFM6D's clouds (bench --filter symfm6d --profile, llvmpipe): 1-NN of
/// 14400 pixels in 192 points 76 -> 41 ms, of 3600 in 48 points 6.6 -> 5.2 ms.
pub const FEW_NEIGHBOURS: usize = 4;
pub const GRID_MIN_POINTS_FEW: usize = 32;
pub const GRID_MIN_PAIRS_FEW: usize = 1 << 16;

/// The most points (with repeats) all the queries of one search may visit:
/// 2^32, about a minute of brute-force kNN on llvmpipe (2 cores).
pub const MAX_SEARCH_VISITS: u64 = 1 << 32;

/// The largest cloud the grid takes: its bounds pass loops over n / 256
/// points twice per lane, under the loop budget.
pub const GRID_MAX_POINTS: usize = 1 << 22;

/// Loop iterations of one grid query per dispatch: the budget less the
/// list's restore and store loops (KMAX each).
const GRID_QUERY_BUDGET: usize = LOOP_BUDGET - 2 * KMAX - 8;

/// Fault codes of the grid searches (spatial_grid.wgsl).
const FAULT_WORK: u32 = 1;
const FAULT_UNFINISHED: u32 = 2;

/// How neighbours are searched; the results are identical.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Search {
    Auto,
    Brute,
    Grid,
}

impl Search {
    pub fn parse(s: &str) -> Result<Search> {
        match s {
            "auto" => Ok(Search::Auto),
            "brute" => Ok(Search::Brute),
            "grid" => Ok(Search::Grid),
            _ => Err(Error::Attr(format!("algorithm must be auto, brute or grid, got '{s}'"))),
        }
    }
    /// Whether a search of m queries per cloud of n points for k neighbours
    /// (None: a ball query) runs on the grid.
    pub(crate) fn grid(self, m: usize, n: usize, knn_k: Option<usize>) -> bool {
        match self {
            Search::Auto => {
                let min = match knn_k {
                    Some(k) if k <= FEW_NEIGHBOURS && m * n >= GRID_MIN_PAIRS_FEW => GRID_MIN_POINTS_FEW,
                    Some(_) => GRID_MIN_POINTS_KNN,
                    None => GRID_MIN_POINTS_BALL,
                };
                n >= min && n <= GRID_MAX_POINTS
            }
            Search::Brute => false,
            Search::Grid => n > 0,
        }
    }
}

/// The squared distance as every kernel computes it.
pub fn dist2(a: &[f32], b: &[f32]) -> f32 {
    let (dx, dy, dz) = (a[0] - b[0], a[1] - b[1], a[2] - b[2]);
    (dx * dx + dy * dy) + dz * dz
}

/// (B, N) of points [B, N, 3] f32.
pub fn cloud_dims(op: &str, what: &str, t: &TensorInfo) -> Result<(usize, usize)> {
    let d = t.shape.dims();
    if t.dtype != DType::F32 || d.len() != 3 || d[2] != 3 {
        return Err(shape_err!("{op}: {what} are {t}, expected f32 [B, N, 3]"));
    }
    Ok((d[0], d[1]))
}

/// Checks the optional count input (u32 [B]).
pub fn check_count(op: &str, count: Option<&TensorInfo>, b: usize) -> Result<()> {
    if let Some(c) = count
        && (c.dtype != DType::U32 || c.shape.dims() != [b])
    {
        return Err(shape_err!("{op}: count is {c}, expected u32 [{b}] (valid points per cloud)"));
    }
    Ok(())
}

/// Valid points of each cloud (all N without a count input).
pub fn valid_counts(count: Option<&Tensor>, b: usize, n: usize) -> Result<Vec<usize>> {
    Ok(match count {
        Some(c) => c.as_u32()?.iter().map(|&v| (v as usize).min(n)).collect(),
        None => vec![n; b],
    })
}

/// (B, M, N) after checking queries, points and the optional count.
fn query_dims(op: &str, inputs: &[TensorInfo]) -> Result<(usize, usize, usize)> {
    expect_inputs(op, inputs, 2, 3)?;
    let (b, m) = cloud_dims(op, "queries", &inputs[0])?;
    let (bp, n) = cloud_dims(op, "points", &inputs[1])?;
    if b != bp {
        return Err(shape_err!(
            "{op}: queries {} and points {} have different batch sizes",
            inputs[0].shape,
            inputs[1].shape
        ));
    }
    check_count(op, inputs.get(2), b)?;
    u32_of(b * n.max(m) * 4, "coordinates")?;
    Ok((b, m, n))
}

/// Refuses a grid over a cloud larger than the grid takes, and brute force
/// (the GPU's or the CPU reference's) over more pairs than the work limit.
pub(crate) fn check_work(
    op: &str,
    search: Search,
    knn_k: Option<usize>,
    (b, m, n): (usize, usize, usize),
    cpu: bool,
) -> Result<()> {
    if search == Search::Grid && n > GRID_MAX_POINTS {
        return Err(shape_err!("{op}: algorithm=grid takes clouds of at most {GRID_MAX_POINTS} points, got {n}"));
    }
    let pairs = (b as u64) * (m as u64) * (n as u64);
    if (cpu || !search.grid(m, n, knn_k)) && pairs > MAX_SEARCH_VISITS {
        let how = if cpu { "the CPU reference (brute force)" } else { "brute force" };
        return Err(Error::Attr(format!(
            "{op}: {how} would compare {b} x {m} x {n} = {pairs} query-point pairs, more than the limit of \
                {MAX_SEARCH_VISITS}; use fewer queries or points"
        )));
    }
    Ok(())
}

/// The error of a grid search that failed its run (spatial_grid.wgsl's codes).
pub(crate) fn grid_fault(op: &str, code: u32) -> String {
    match code {
        FAULT_WORK => format!(
            "{op}: the grid search would visit more than {MAX_SEARCH_VISITS} points: the queries' own grid cells alone \
                hold more (a pile of identical or densely clustered points); use fewer queries, or spread or \
                subsample the points"
        ),
        FAULT_UNFINISHED => format!(
            "{op}: a grid search did not finish within its dispatches (an engine bug: please report it); no result was \
                returned"
        ),
        _ => format!("{op}: the grid search failed with fault code {code}"),
    }
}

pub(crate) fn check_k(op: &str, k: usize) -> Result<()> {
    if k == 0 || k > KMAX {
        return Err(Error::Attr(format!("{op}: k must be 1..{KMAX}, got {k}")));
    }
    Ok(())
}

/// The CPU reference of kNN: (indices, d2), each [B, M, k].
fn knn_ref(inputs: &[&Tensor], k: usize) -> Result<(Vec<u32>, Vec<f32>)> {
    let (q, p) = (inputs[0].as_f32()?, inputs[1].as_f32()?);
    let d = inputs[0].dims();
    let (b, m, n) = (d[0], d[1], inputs[1].dims()[1]);
    check_work("knn", Search::Brute, Some(k), (b, m, n), true)?;
    let counts = valid_counts(inputs.get(2).copied(), b, n)?;
    let (mut idx, mut dist) = (Vec::with_capacity(b * m * k), Vec::with_capacity(b * m * k));
    for (bi, &nv) in counts.iter().enumerate() {
        for qi in 0..m {
            let qq = &q[(bi * m + qi) * 3..][..3];
            let all = (0..nv).map(|j| (dist2(&p[(bi * n + j) * 3..][..3], qq), j as u32)).collect();
            push_nearest(all, k, 0, &mut idx, &mut dist);
        }
    }
    Ok((idx, dist))
}

/// Appends the k nearest of `all` (d2, index) to `idx` and `dist`, ascending
/// by (d2, index) with NaN ranked as +inf; with fewer than k the slots repeat
/// the last one, with none they hold (`empty`, +inf). The kNN references' ranking.
pub(crate) fn push_nearest(mut all: Vec<(f32, u32)>, k: usize, empty: u32, idx: &mut Vec<u32>, dist: &mut Vec<f32>) {
    for c in &mut all {
        if c.0.is_nan() {
            c.0 = f32::INFINITY;
        }
    }
    // (d2, index) is a strict total order, so selecting the k smallest and
    // sorting them gives exactly the first k of the fully sorted list (5x
    // faster than sorting the cloud: the symmetry search runs kNN on the CPU).
    let rank = |a: &(f32, u32), b: &(f32, u32)| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1));
    if all.len() > k && k > 0 {
        all.select_nth_unstable_by(k - 1, rank);
        all.truncate(k);
    }
    all.sort_by(rank);
    for s in 0..k {
        let (i, d) = all.get(s.min(all.len().saturating_sub(1))).map_or((empty, f32::INFINITY), |&(d, i)| (i, d));
        idx.push(i);
        dist.push(d);
    }
}

/// Scratch of the grid path for B clouds of N points and M queries with
/// `cap` cells per cloud in the key space: the per-cloud grid followed by the
/// query cursors (8 words each), cell keys, the sort with its cell segments,
/// the points in cell order.
pub(crate) fn grid_scratch(b: usize, n: usize, m: usize, cap: usize) -> Vec<TensorInfo> {
    let mut v =
        vec![TensorInfo::new(DType::U32, [b.max(1) * 8 + b * m * 8]), TensorInfo::new(DType::U32, [(b * n).max(1)])];
    v.extend(segments_scratch(b * n, b * cap));
    v.push(TensorInfo::new(DType::F32, [(b * n).max(1) * 4]));
    // The queries' cell keys and their sort (slots 10..14).
    v.extend(radix_scratch(b * m));
    v
}

/// Cells per cloud in the key space: about two points per cell.
fn grid_cap(n: usize) -> usize {
    (n / 2).max(1)
}

/// How the grid path sizes its cells.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct GridCells {
    /// Cells per cloud in the key space (the grid has at most this many).
    pub cap: usize,
    /// Word 4 of each cloud's grid words (grid scratch 0), written by the op
    /// before the search, holds the cell size to use instead of the volume
    /// rule (`points_per_cell` per cell of the box, which puts far more in the
    /// cells a surface crosses); 0 or a non-finite word keeps the rule. The
    /// cells grow past it where `cap` or 1024 per axis demand.
    pub hinted: bool,
}

impl GridCells {
    /// knn's and ball_query's: the volume rule, `grid_cap(n)` cells.
    fn volume(n: usize) -> GridCells {
        GridCells { cap: grid_cap(n), hinted: false }
    }
}

/// The dispatches that build the grids; returns them and the scratch slots
/// (grid, sorted points, seg_start, seg_end) the query kernels read.
fn grid_build(
    cx: &EncodeCtx,
    io: &SearchSlots,
    b: usize,
    n: usize,
    params: &SpatialGridParams,
) -> Result<(Vec<Dispatch>, [Slot; 4])> {
    if b > cx.caps.max_workgroups_per_dim as usize {
        return Err(shape_err!(
            "batch {b} exceeds the adapter's {} workgroups per dimension",
            cx.caps.max_workgroups_per_dim
        ));
    }
    let cap = io.cells.cap;
    u32_of(b * cap, "grid cells")?;
    let s = |i| io.scratch_at(i);
    let points = io.points;
    let count = io.count.unwrap_or(points);
    let mut v = vec![
        Dispatch::new("spatial_grid", "grid_bounds")
            .uniforms(*params)
            .read(points)
            .read(count)
            .write(s(0))
            .groups([b as u32, 1, 1]),
        Dispatch::new("spatial_grid", "grid_keys")
            .uniforms(*params)
            .read(points)
            .read(count)
            .read(s(0))
            .write(s(1))
            .groups(cx.grid(b * n, 256)),
    ];
    let (sort, order) = sort_segments(cx, b * n, b * cap, s(1), io.scratch + 2)?;
    v.extend(sort);
    let sorted = s(9);
    v.push(
        Dispatch::new("spatial_grid", "grid_gather")
            .uniforms(*params)
            .read(points)
            .read(order)
            .write(sorted)
            .groups(cx.grid(b * n, 256)),
    );
    Ok((v, [s(0), sorted, s(7), s(8)]))
}

/// Points per cell of the box the volume rule aims at. A kNN walk stops
/// after the shell whose distance passes the k-th neighbour's, so its cost is
/// the cells of about 3 x 3 x 3 shells plus the points in them, and fewer
/// neighbours want smaller cells; surfaces put several times the box's
/// average into the cells they cross. Measured on SyMFM6D's scene clouds
/// (llvmpipe, bench --filter symfm6d --profile): 16-NN of 3072 points in
/// 3072 took 40-45 ms at 4 per cell against 57-87 ms at 8; 1-NN of 14400
/// pixels in 768 points 200 -> 106-118 ms at 2 (the cap: `grid_cap`).
/// Ball queries keep 8.
fn points_per_cell(knn: bool, k: usize) -> u32 {
    if knn { (k as u32 / 4).clamp(1, 8) } else { 8 }
}

#[allow(clippy::too_many_arguments)]
fn grid_params(b: usize, m: usize, n: usize, k: usize, radius: f32, knn: bool, io: &SearchSlots) -> SpatialGridParams {
    let work_limit = (MAX_SEARCH_VISITS / 16) as u32;
    SpatialGridParams {
        b: b as u32,
        n: n as u32,
        m: m as u32,
        k: k as u32,
        radius2: radius * radius,
        one: 1.0,
        has_count: io.count.is_some() as u32,
        cap: io.cells.cap as u32,
        radius,
        budget: GRID_QUERY_BUDGET as u32,
        work_limit,
        cell_hint: io.cells.hinted as u32,
        per_cell: points_per_cell(knn, k),
        ..Default::default()
    }
}

/// Dispatches of a grid search: a query's iterations (one point, or one
/// step to the next cell or row) are at most its cloud's n points plus the
/// cells and the rows of all shells (each at most `cap`, the walk's x axis
/// being the grid's longest) plus one shell step per axis cell.
fn grid_search_dispatches(n: usize, cap: usize) -> usize {
    (n + 2 * cap + 1024 + 8).div_ceil(GRID_QUERY_BUDGET)
}

/// Where a search's buffers are bound: the node's own inputs and outputs for
/// knn and ball_query; buffers of its own for an op that searches a cloud it
/// builds first (pixel_knn searches the valid pixels of its maps).
#[derive(Debug, Clone, Copy)]
pub(crate) struct SearchSlots {
    pub queries: Slot,
    pub points: Slot,
    /// The valid points per cloud (u32 [B]); None: all N.
    pub count: Option<Slot>,
    /// (indices, d2 or count).
    pub out: [Slot; 2],
    /// The first of the grid path's scratch buffers (`grid_scratch`).
    pub scratch: usize,
    /// The grid's cell rule (the grid path only).
    pub cells: GridCells,
}

impl SearchSlots {
    /// knn's and ball_query's own bindings: queries, points, count? in, their outputs out.
    fn of_node(inputs: &[TensorInfo]) -> SearchSlots {
        SearchSlots {
            queries: Slot::In(0),
            points: Slot::In(1),
            count: (inputs.len() == 3).then_some(Slot::In(2)),
            out: [Slot::Out(0), Slot::Out(1)],
            scratch: 0,
            cells: GridCells::volume(inputs[1].shape.dims()[1]),
        }
    }
    /// Scratch buffer i of the grid path.
    fn scratch_at(&self, i: usize) -> Slot {
        Slot::Scratch(self.scratch + i)
    }
}

/// The dispatches of a kNN (entry knn_*) or ball query (ball_query_*).
fn encode_search(cx: &EncodeCtx, search: Search, knn: bool, k: usize, radius: f32) -> Result<Vec<Dispatch>> {
    let dims = query_dims(if knn { "knn" } else { "ball_query" }, cx.inputs)?;
    search_dispatches(cx, &SearchSlots::of_node(cx.inputs), dims, search, knn, k, radius)
}

/// The dispatches of a search of B clouds of N points by M queries each,
/// bound as `io` says (the grid path needs `grid_scratch(b, n, m, io.cells.cap)` there).
pub(crate) fn search_dispatches(
    cx: &EncodeCtx,
    io: &SearchSlots,
    (b, m, n): (usize, usize, usize),
    search: Search,
    knn: bool,
    k: usize,
    radius: f32,
) -> Result<Vec<Dispatch>> {
    if b * m == 0 {
        return Ok(Vec::new());
    }
    let has_count = io.count.is_some();
    let [o0, o1] = io.out;
    if search.grid(m, n, knn.then_some(k)) {
        let p = grid_params(b, m, n, k, radius, knn, io);
        let (mut v, [grid, sorted, start, end]) = grid_build(cx, io, b, n, &p)?;
        // Queries in cell order (see grid_query_keys).
        let s = |i| io.scratch_at(i);
        let queries = cx.grid(b * m, 256);
        v.push(
            Dispatch::new("spatial_grid", "grid_query_keys")
                .uniforms(p)
                .read(io.queries)
                .read(grid)
                .write(s(10))
                .read(start)
                .read(end)
                .write(Slot::Fault)
                .groups(queries),
        );
        let bits = 32 - ((b * io.cells.cap) as u32).leading_zeros();
        let (passes, in_b) = radix_passes(cx, b * m, bits.max(1), [s(10), s(11), s(12), s(13), s(14)], true)?;
        v.extend(passes);
        let order = if in_b { s(13) } else { s(11) };
        v.push(
            Dispatch::new("spatial_grid", "grid_cursor_init").uniforms(p).read(Slot::Fault).write(grid).groups(queries),
        );
        // The search resumes from the cursors for a query's worst case.
        let entry = if knn { "knn_grid" } else { "ball_query_grid" };
        let mut search = Dispatch::new("spatial_grid", entry)
            .uniforms(p)
            .read(io.queries)
            .read(sorted)
            .write(grid)
            .read(start)
            .read(end)
            .write(o0)
            .write(o1)
            .read(order);
        if knn {
            // The valid counts, for the lists of non-finite queries (no walk).
            search = search.read(io.count.unwrap_or(io.points));
        }
        let search = search.groups(cx.grid(b * m, 64));
        v.extend(std::iter::repeat_n(search, grid_search_dispatches(n, io.cells.cap)));
        v.push(Dispatch::new("spatial_grid", "grid_check").uniforms(p).write(Slot::Fault).read(grid).groups(queries));
        return Ok(v);
    }
    let count = io.count.unwrap_or(io.points);
    let entry = if knn { "knn_brute" } else { "ball_query_brute" };
    // Chunks of points, one dispatch each (llvmpipe's loop budget); the lists
    // carry over in the outputs.
    let base = PointParams { b, n, m, k, radius, has_count, ..Default::default() };
    base.chunks(n, LOOP_BUDGET - 4 * KMAX)
        .into_iter()
        .map(|c| {
            Ok(Dispatch::new("points", entry)
                .uniforms(c.build()?)
                .read(io.points)
                .read(count)
                .read(io.queries)
                .write(o0)
                .write(o1)
                .groups(cx.grid(b * m, 64)))
        })
        .collect()
}

/// k nearest neighbours of each query.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Knn {
    pub k: usize,
    pub search: Search,
}

impl Op for Knn {
    fn name(&self) -> &'static str {
        "knn"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        let (b, m, n) = query_dims("knn", inputs)?;
        check_k("knn", self.k)?;
        check_work("knn", self.search, Some(self.k), (b, m, n), false)?;
        u32_of(b * m * self.k, "output elements")?;
        Ok(vec![TensorInfo::new(DType::U32, [b, m, self.k]), TensorInfo::new(DType::F32, [b, m, self.k])])
    }
    fn scratch(&self, inputs: &[TensorInfo], _outputs: &[TensorInfo]) -> Vec<TensorInfo> {
        let d = inputs[1].shape.dims();
        let (b, n, m) = (d[0], d[1], inputs[0].shape.dims()[1]);
        if self.search.grid(m, n, Some(self.k)) { grid_scratch(b, n, m, grid_cap(n)) } else { Vec::new() }
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let d = inputs[0].dims();
        let (idx, dist) = knn_ref(inputs, self.k)?;
        Ok(vec![Tensor::from_u32([d[0], d[1], self.k], idx)?, Tensor::from_f32([d[0], d[1], self.k], dist)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        encode_search(cx, self.search, true, self.k, 0.0)
    }
    fn fault_message(&self, words: &[u32]) -> String {
        grid_fault("knn", words[0])
    }
}

/// The 3 nearest neighbours (PointNet++'s feature propagation): kNN with k = 3.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ThreeNn {
    pub search: Search,
}

impl ThreeNn {
    fn knn(&self) -> Knn {
        Knn { k: 3, search: self.search }
    }
}

impl Op for ThreeNn {
    fn name(&self) -> &'static str {
        "three_nn"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        query_dims("three_nn", inputs)?;
        self.knn().infer(inputs)
    }
    fn scratch(&self, inputs: &[TensorInfo], outputs: &[TensorInfo]) -> Vec<TensorInfo> {
        self.knn().scratch(inputs, outputs)
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        self.knn().cpu(inputs)
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        self.knn().encode(cx)
    }
    fn fault_message(&self, words: &[u32]) -> String {
        grid_fault("three_nn", words[0])
    }
}

/// The first k points (in index order) strictly within `radius` of each query.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BallQuery {
    pub radius: f32,
    pub k: usize,
    pub search: Search,
}

impl Op for BallQuery {
    fn name(&self) -> &'static str {
        "ball_query"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        let (b, m, n) = query_dims("ball_query", inputs)?;
        check_k("ball_query", self.k)?;
        check_work("ball_query", self.search, None, (b, m, n), false)?;
        if !(self.radius > 0.0 && self.radius.is_finite()) {
            return Err(Error::Attr(format!("ball_query: radius must be positive and finite, got {}", self.radius)));
        }
        u32_of(b * m * self.k, "output elements")?;
        Ok(vec![TensorInfo::new(DType::U32, [b, m, self.k]), TensorInfo::new(DType::U32, [b, m])])
    }
    fn scratch(&self, inputs: &[TensorInfo], _outputs: &[TensorInfo]) -> Vec<TensorInfo> {
        let d = inputs[1].shape.dims();
        let (b, n, m) = (d[0], d[1], inputs[0].shape.dims()[1]);
        if self.search.grid(m, n, None) { grid_scratch(b, n, m, grid_cap(n)) } else { Vec::new() }
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let (q, p) = (inputs[0].as_f32()?, inputs[1].as_f32()?);
        let d = inputs[0].dims();
        let (b, m, n, k) = (d[0], d[1], inputs[1].dims()[1], self.k);
        check_work("ball_query", Search::Brute, None, (b, m, n), true)?;
        let counts = valid_counts(inputs.get(2).copied(), b, n)?;
        let r2 = self.radius * self.radius;
        let (mut idx, mut cnt) = (Vec::with_capacity(b * m * k), Vec::with_capacity(b * m));
        for (bi, &nv) in counts.iter().enumerate() {
            for qi in 0..m {
                let qq = &q[(bi * m + qi) * 3..][..3];
                let hits: Vec<u32> = (0..nv)
                    .filter(|&j| dist2(&p[(bi * n + j) * 3..][..3], qq) < r2)
                    .take(k)
                    .map(|j| j as u32)
                    .collect();
                let first = hits.first().copied().unwrap_or(0);
                idx.extend((0..k).map(|s| hits.get(s).copied().unwrap_or(first)));
                cnt.push(hits.len() as u32);
            }
        }
        Ok(vec![Tensor::from_u32([b, m, k], idx)?, Tensor::from_u32([b, m], cnt)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        encode_search(cx, self.search, false, self.k, self.radius)
    }
    fn fault_message(&self, words: &[u32]) -> String {
        grid_fault("ball_query", words[0])
    }
}

impl Graph {
    /// (indices [B, M, k], d2 [B, M, k]) of the k nearest points of each query.
    pub fn knn(
        &mut self,
        queries: ValueId,
        points: ValueId,
        count: Option<ValueId>,
        k: usize,
    ) -> Result<(ValueId, ValueId)> {
        let inputs: Vec<ValueId> = [queries, points].into_iter().chain(count).collect();
        let v = self.apply(Arc::new(Knn { k, search: Search::Auto }), &inputs)?;
        Ok((v[0], v[1]))
    }
    /// (indices [B, M, k], count [B, M]) of the first k points within `radius`.
    pub fn ball_query(
        &mut self,
        queries: ValueId,
        points: ValueId,
        count: Option<ValueId>,
        radius: f32,
        k: usize,
    ) -> Result<(ValueId, ValueId)> {
        let inputs: Vec<ValueId> = [queries, points].into_iter().chain(count).collect();
        let v = self.apply(Arc::new(BallQuery { radius, k, search: Search::Auto }), &inputs)?;
        Ok((v[0], v[1]))
    }
    /// (indices [B, M, 3], d2 [B, M, 3]) of the three nearest points.
    pub fn three_nn(
        &mut self,
        queries: ValueId,
        points: ValueId,
        count: Option<ValueId>,
    ) -> Result<(ValueId, ValueId)> {
        let inputs: Vec<ValueId> = [queries, points].into_iter().chain(count).collect();
        let v = self.apply(Arc::new(ThreeNn { search: Search::Auto }), &inputs)?;
        Ok((v[0], v[1]))
    }
}

const SEARCH_DOC: &str = "auto | brute | grid = auto (grid from 512 points for kNN, 2048 for ball query; same results)";

pub fn specs() -> Vec<OpSpec> {
    vec![
        OpSpec {
            name: "knn",
            summary: "k nearest points of each query, ascending (d2, index)",
            inputs: &["queries", "points", "count?"],
            outputs: &["indices", "dist2"],
            attrs: &[AttrSpec { name: "k", doc: "integer 1..64" }, AttrSpec { name: "algorithm", doc: SEARCH_DOC }],
            build: |a: &Attrs| -> Result<OpRef> {
                Ok(Arc::new(Knn { k: a.usize("k", 0)?, search: Search::parse(&a.string("algorithm", "auto")?)? }))
            },
        },
        OpSpec {
            name: "ball_query",
            summary: "first k points (index order) with d2 < radius^2 of each query",
            inputs: &["queries", "points", "count?"],
            outputs: &["indices", "count"],
            attrs: &[
                AttrSpec { name: "radius", doc: "float > 0" },
                AttrSpec { name: "k", doc: "integer 1..64" },
                AttrSpec { name: "algorithm", doc: SEARCH_DOC },
            ],
            build: |a: &Attrs| -> Result<OpRef> {
                Ok(Arc::new(BallQuery {
                    radius: a.float("radius", 0.0)? as f32,
                    k: a.usize("k", 0)?,
                    search: Search::parse(&a.string("algorithm", "auto")?)?,
                }))
            },
        },
        OpSpec {
            name: "three_nn",
            summary: "3 nearest points of each query (for three_interpolate)",
            inputs: &["queries", "points", "count?"],
            outputs: &["indices", "dist2"],
            attrs: &[AttrSpec { name: "algorithm", doc: SEARCH_DOC }],
            build: |a: &Attrs| -> Result<OpRef> {
                Ok(Arc::new(ThreeNn { search: Search::parse(&a.string("algorithm", "auto")?)? }))
            },
        },
    ]
}

/// Points on a coarse integer lattice: many equal distances (the tie rules).
pub fn lattice(shape: [usize; 3], seed: u64) -> Tensor {
    let v = uniform(shape, -3.0, 3.0, seed).as_f32().expect("f32").iter().map(|x| x.round()).collect();
    Tensor::from_f32(shape, v).expect("same shape")
}

/// A cloud whose z is 0 (LiDAR-like flat extents) or whose points lie on one line.
fn degenerate(shape: [usize; 3], seed: u64, collinear: bool) -> Tensor {
    let mut v = normal(shape, seed).as_f32().expect("f32").to_vec();
    for p in v.chunks_mut(3) {
        p[2] = 0.0;
        if collinear {
            p[1] = 2.0 * p[0];
        }
    }
    Tensor::from_f32(shape, v).expect("same shape")
}

pub fn samples() -> Vec<Sample> {
    let mut v = Vec::new();
    let counts = Tensor::from_u32([3], vec![40, 0, 2]).expect("3");
    // (name, queries, points, count)
    let mut clouds: Vec<(String, Tensor, Tensor, Option<Tensor>)> = vec![
        ("normal".into(), normal([2, 37, 3], 1500), normal([2, 300, 3], 1501), None),
        ("lattice ties".into(), lattice([1, 50, 3], 1502), lattice([1, 200, 3], 1503), None),
        ("padded, empty and tiny clouds".into(), normal([3, 9, 3], 1504), normal([3, 60, 3], 1505), Some(counts)),
        ("flat".into(), normal([1, 40, 3], 1506), degenerate([1, 500, 3], 1507, false), None),
        ("collinear".into(), normal([1, 40, 3], 1508), degenerate([1, 300, 3], 1509, true), None),
        ("one point".into(), normal([1, 5, 3], 1510), normal([1, 1, 3], 1511), None),
        (
            "identical points".into(),
            normal([1, 6, 3], 1512),
            Tensor::from_f32([1, 70, 3], vec![0.5; 210]).expect("70"),
            None,
        ),
        ("queries outside".into(), uniform([1, 30, 3], 5.0, 9.0, 1513), uniform([1, 400, 3], -1.0, 1.0, 1514), None),
    ];
    // Queries that are cloud points: the query itself is its first neighbour.
    let big = uniform([1, 5000, 3], -10.0, 10.0, 1515);
    let some = Tensor::from_f32([1, 300, 3], big.as_f32().expect("f32")[..900].to_vec()).expect("300");
    clouds.push(("self queries, 5000 points".into(), some, big, None));
    clouds.push((
        "lidar-like 4000 points".into(),
        normal([1, 200, 3], 1516),
        degenerate([1, 4000, 3], 1517, false),
        None,
    ));
    // Brute force over more points than one dispatch's loop budget (chunked).
    let wide = uniform([1, 60_000, 3], -10.0, 10.0, 1518);
    for k in [8, 64] {
        v.push(Sample {
            name: format!("knn k={k} Brute 60000 points (chunked)"),
            op: Arc::new(Knn { k, search: Search::Brute }),
            inputs: vec![normal([1, 40, 3], 1519), wide.clone()],
            tol: Tol::EXACT,
            edge_case: false,
        });
    }
    v.push(Sample {
        name: "ball_query r=0.8 k=64 Brute 60000 points (chunked)".into(),
        op: Arc::new(BallQuery { radius: 0.8, k: 64, search: Search::Brute }),
        inputs: vec![normal([1, 40, 3], 1520), wide],
        tol: Tol::EXACT,
        edge_case: false,
    });
    v.extend(crowded_samples());
    for (name, q, p, c) in clouds {
        let inputs: Vec<Tensor> = [q, p].into_iter().chain(c).collect();
        for search in [Search::Brute, Search::Grid] {
            for k in [1, 3, 16, 64] {
                v.push(Sample {
                    name: format!("knn k={k} {search:?} {name}"),
                    op: Arc::new(Knn { k, search }),
                    inputs: inputs.clone(),
                    tol: Tol::EXACT,
                    edge_case: false,
                });
            }
            for (radius, k) in [(0.5, 8), (1.5, 32), (1.0, 64)] {
                v.push(Sample {
                    name: format!("ball_query r={radius} k={k} {search:?} {name}"),
                    op: Arc::new(BallQuery { radius, k, search }),
                    inputs: inputs.clone(),
                    tol: Tol::EXACT,
                    edge_case: false,
                });
            }
            v.push(Sample {
                name: format!("three_nn {search:?} {name}"),
                op: Arc::new(ThreeNn { search }),
                inputs: inputs.clone(),
                tol: Tol::EXACT,
                edge_case: false,
            });
        }
    }
    v
}

/// A cloud of `spread` points uniform in [-10, 10]^3 followed by `dense`
/// points in a cube of side 0.02 at the origin: the cube is one grid cell.
fn dense_cell(spread: usize, dense: usize, seed: u64) -> Tensor {
    let mut v = uniform([1, spread, 3], -10.0, 10.0, seed).as_f32().expect("f32").to_vec();
    v.extend(uniform([1, dense, 3], 0.0, 0.02, seed + 1).as_f32().expect("f32").iter());
    Tensor::from_f32([1, spread + dense, 3], v).expect("same length")
}

/// The grid's hard cases (issue: silent wrong answers): one far outlier that
/// would stretch the grid, dense cells of 50k and 200k points whose scans
/// outrun one dispatch's loop budget, and a pile of identical points. Grid
/// and brute force must agree exactly; the CPU reference is the oracle.
fn crowded_samples() -> Vec<Sample> {
    let mut v = Vec::new();
    let mut push = |name: String, inputs: Vec<Tensor>, ks: &[usize], balls: &[(f32, usize)]| {
        for &k in ks {
            v.push(Sample {
                name: format!("knn k={k} Grid {name}"),
                op: Arc::new(Knn { k, search: Search::Grid }),
                inputs: inputs.clone(),
                tol: Tol::EXACT,
                edge_case: false,
            });
        }
        for &(radius, k) in balls {
            v.push(Sample {
                name: format!("ball_query r={radius} k={k} Grid {name}"),
                op: Arc::new(BallQuery { radius, k, search: Search::Grid }),
                inputs: inputs.clone(),
                tol: Tol::EXACT,
                edge_case: false,
            });
        }
    };
    // A LiDAR-like flat sweep of 134k points (40 m spread) and one point at (5000, 5000, 0).
    let mut sweep: Vec<f32> =
        degenerate([1, 134_000, 3], 1530, false).as_f32().expect("f32").iter().map(|x| x * 40.0).collect();
    sweep.extend([5000.0, 5000.0, 0.0]);
    let sweep = Tensor::from_f32([1, 134_001, 3], sweep).expect("134001");
    let sweep_q: Vec<f32> = normal([1, 64, 3], 1531).as_f32().expect("f32").iter().map(|x| x * 40.0).collect();
    let mut sweep_q = sweep_q;
    sweep_q.extend([4999.0, 5000.5, 0.0]);
    push(
        "134000-point sweep with one far outlier".into(),
        vec![Tensor::from_f32([1, 65, 3], sweep_q).expect("65"), sweep],
        &[1, 16],
        &[(2.0, 32)],
    );
    for dense in [50_000, 200_000] {
        // Queries in and next to the dense cube, and far away.
        let mut q = uniform([1, 12, 3], -0.01, 0.03, 1532).as_f32().expect("f32").to_vec();
        q.extend(uniform([1, 4, 3], -10.0, 10.0, 1533).as_f32().expect("f32").iter());
        let inputs = vec![Tensor::from_f32([1, 16, 3], q).expect("16"), dense_cell(10_000, dense, 1534)];
        push(format!("dense cell of {dense} points"), inputs, &[3, 64], &[(0.004, 5), (0.5, 64)]);
    }
    // 70000 identical points: one cell, every distance tied.
    let pile = Tensor::from_f32([1, 70_000, 3], vec![0.25; 210_000]).expect("70000");
    push("70000 identical points".into(), vec![uniform([1, 6, 3], 0.0, 0.5, 1535), pile], &[1, 16], &[(0.3, 64)]);
    v
}
