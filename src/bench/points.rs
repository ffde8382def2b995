//! `percept bench points`: the point-cloud and geometry kernels over growing
//! clouds (N = 1k .. 128k), each beside this project's CPU reference (where
//! it finishes in reasonable time) and, for kNN and radius search, beside the
//! `kiddo` k-d tree (build + queries, one thread) on the same CPU, all in one
//! run on one adapter.

use super::{calibrate, time_per_run};
use crate::Result;
use crate::device::Device;
use crate::graph::{GpuExecutor, Graph, Plan};
use crate::ops::OpRef;
use crate::ops::boxes::{NmsRotated, random_boxes};
use crate::ops::geometry::{Kabsch, MeanShift, vote_clusters};
use crate::ops::neighbors::{BallQuery, Knn, Search, ThreeNn};
use crate::ops::pillars::{PillarGrid, PillarScatterMax, Pillarize};
use crate::ops::points::Fps;
use crate::ops::testdata::{normal, uniform};
use crate::tensor::{DType, Tensor};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use std::num::NonZero;
use std::sync::Arc;
use std::time::Instant;

/// Cloud sizes of the growth series.
pub const SIZES: [usize; 5] = [1 << 10, 1 << 12, 1 << 14, 1 << 16, 1 << 17];
/// The CPU reference is timed up to this many points (it is brute force).
pub const CPU_MAX_POINTS: usize = 1 << 14;

/// One row of the point bench.
#[derive(Clone, Debug)]
pub struct PointResult {
    pub name: String,
    pub n: usize,
    pub gpu_seconds: f64,
    pub cpu_seconds: Option<f64>,
    /// kiddo: (build, queries) seconds.
    pub kiddo_seconds: Option<(f64, f64)>,
}

/// A point bench case: one graph (possibly several ops), its inputs, the ops
/// whose CPU references are timed on the same inputs, and the kiddo peer.
pub struct PointCase {
    pub name: String,
    pub n: usize,
    pub graph: Graph,
    pub inputs: Vec<(String, Tensor)>,
    /// (op, indices into `inputs`) run one after another by the CPU timing.
    pub cpu_ops: Vec<(OpRef, Vec<usize>)>,
    pub kiddo: Option<Kiddo>,
    /// Time the CPU reference at any size (it is not brute force).
    pub cpu_any_size: bool,
}

/// The k-d tree peer: kNN with k, or radius search within r (then the k lowest indices).
#[derive(Clone, Copy, Debug)]
pub enum Kiddo {
    Knn(usize),
    Radius(f32),
}

/// A uniform cloud of density 1 point per cubic metre: [1, n, 3].
pub fn cube_cloud(n: usize, seed: u64) -> Tensor {
    let side = (n as f32).cbrt();
    uniform([1, n, 3], 0.0, side, seed)
}

fn one_op(name: String, n: usize, op: OpRef, inputs: Vec<(String, Tensor)>, kiddo: Option<Kiddo>) -> Result<PointCase> {
    let mut g = Graph::new();
    let ids = inputs.iter().map(|(nm, t)| g.input(nm, t.dtype(), t.shape().clone())).collect::<Result<Vec<_>>>()?;
    let outs = g.apply(op.clone(), &ids)?;
    for (i, o) in outs.into_iter().enumerate() {
        g.output(&format!("out{i}"), o)?;
    }
    let all = (0..inputs.len()).collect();
    Ok(PointCase { name, n, graph: g, inputs, cpu_ops: vec![(op, all)], kiddo, cpu_any_size: false })
}

/// The cases of the point bench (`filter` on names keeps the setup small).
pub fn cases(filter: Option<&str>) -> Result<Vec<PointCase>> {
    let keep = |name: &str| filter.is_none_or(|f| name.contains(f));
    let mut v = Vec::new();
    for &n in &SIZES {
        let cloud = cube_cloud(n, 4000 + n as u64);
        let name = format!("fps m=N/4, N={n}");
        if keep(&name) {
            v.push(one_op(name, n, Arc::new(Fps { m: n / 4 }), vec![("points".into(), cloud.clone())], None)?);
        }
        let name = format!("knn k=16 M=N, N={n}");
        if keep(&name) {
            let op = Arc::new(Knn { k: 16, search: Search::Auto });
            v.push(one_op(
                name,
                n,
                op,
                vec![("queries".into(), cloud.clone()), ("points".into(), cloud.clone())],
                Some(Kiddo::Knn(16)),
            )?);
        }
        let name = format!("ball_query r=2 (~33 hits) k=32 M=N, N={n}");
        if keep(&name) {
            let op = Arc::new(BallQuery { radius: 2.0, k: 32, search: Search::Auto });
            v.push(one_op(
                name,
                n,
                op,
                vec![("queries".into(), cloud.clone()), ("points".into(), cloud.clone())],
                Some(Kiddo::Radius(2.0)),
            )?);
        }
        let name = format!("three_nn M=N from N/4, N={n}");
        if keep(&name) {
            let sparse = Tensor::from_f32([1, n / 4, 3], cloud.as_f32()?[..n / 4 * 3].to_vec())?;
            v.push(one_op(
                name,
                n,
                Arc::new(ThreeNn { search: Search::Auto }),
                vec![("queries".into(), cloud.clone()), ("points".into(), sparse)],
                Some(Kiddo::Knn(3)),
            )?);
        }
    }
    let name = "pillarize + pillar_scatter_max (C=9) on a 120k-point sweep".to_string();
    if keep(&name) {
        v.push(sweep_case(name)?);
    }
    let name = "mean_shift on 2k votes (bw 0.05)".to_string();
    if keep(&name) {
        let votes = vote_clusters(1, 2048, &[[0.1, 0.2, 0.5], [-0.2, 0.1, 0.6], [0.3, -0.3, 0.7]], 0.01, 4100);
        v.push(one_op(
            name,
            2048,
            Arc::new(MeanShift { bandwidth: 0.05, max_iter: 300, blurring: false }),
            vec![("votes".into(), votes)],
            None,
        )?);
    }
    let name = "kabsch 64 objects x 8 keypoints".to_string();
    if keep(&name) {
        let src = normal([64, 8, 3], 4200);
        let dst = Tensor::from_f32(
            [64, 8, 3],
            src.as_f32()?.iter().zip(normal([64, 8, 3], 4201).as_f32()?).map(|(a, b)| a + 0.01 * b).collect(),
        )?;
        v.push(one_op(name, 64 * 8, Arc::new(Kabsch), vec![("src".into(), src), ("dst".into(), dst)], None)?);
    }
    // Same density of boxes (one per ~10 m^2) at both sizes.
    for (n, span) in [(4096, 200.0), (16384, 400.0)] {
        let name = format!("nms_rotated {n} boxes (iou 0.5, max 500)");
        if keep(&name) {
            let boxes = random_boxes(n, 5, span, 4300);
            let scores = uniform([n], 0.0, 1.0, 4301);
            v.push(one_op(
                name,
                n,
                Arc::new(NmsRotated { iou_threshold: 0.5, max_out: 500 }),
                vec![("boxes".into(), boxes), ("scores".into(), scores)],
                None,
            )?);
        }
    }
    Ok(v)
}

/// The KITTI-like crop of PillarFlowNet: [0, 70.4) x [-40, 40) x [-3, 1), 0.2 m pillars, T = 100.
pub fn kitti_grid() -> PillarGrid {
    PillarGrid { range: [0.0, -40.0, -3.0, 70.4, 40.0, 1.0], size: [0.2, 0.2] }
}

/// A synthetic 120k-point sweep over the KITTI crop: ground, walls, car-sized clusters.
pub fn sweep(n: usize, seed: u64) -> Tensor {
    let u = uniform([n, 4], 0.0, 1.0, seed);
    let z = normal([n, 3], seed + 1);
    let (u, z) = (u.as_f32().expect("f32"), z.as_f32().expect("f32"));
    let mut v = Vec::with_capacity(n * 4);
    for e in 0..n {
        let r = &u[e * 4..][..4];
        let (x, y, h) = match e % 4 {
            // Ground, denser near the sensor (range falls off like a spinning LiDAR's).
            0 | 1 => (75.0 * r[0] * r[0], -45.0 + 90.0 * r[1], -1.7 + 0.03 * z[e * 3]),
            // Walls along y = +-12 m.
            2 => (70.0 * r[0], if r[1] < 0.5 { -12.0 } else { 12.0 } + 0.05 * z[e * 3], -1.7 + 4.0 * r[2]),
            // 40 car-sized clusters (crowded pillars).
            _ => {
                let car = (e / 4) % 40;
                let (cx, cy) = (5.0 + 1.6 * car as f32, -8.0 + 0.4 * car as f32);
                (cx + 2.0 * z[e * 3], cy + 0.8 * z[e * 3 + 1], -1.0 + 0.4 * z[e * 3 + 2])
            }
        };
        v.extend([x, y, h, r[3]]);
    }
    Tensor::from_f32([n, 4], v).expect("shape")
}

fn sweep_case(name: String) -> Result<PointCase> {
    let grid = kitti_grid();
    let (nx, ny) = grid.dims()?;
    let n = 120_000;
    let mut g = Graph::new();
    let p = g.input("points", DType::F32, [n, 4])?;
    let pillarize = Arc::new(Pillarize { grid, max_points: 100, seed: 1 });
    let scatter = Arc::new(PillarScatterMax { nx, ny, channels_first: false });
    let v = g.apply(pillarize.clone(), &[p])?;
    let bev = g.apply1(scatter.clone(), &[v[0], v[1]])?;
    g.output("bev", bev)?;
    // The CPU timing runs the same two references, the second on the first's outputs.
    Ok(PointCase {
        name,
        n,
        graph: g,
        inputs: vec![("points".into(), sweep(n, 4400))],
        cpu_ops: vec![(pillarize, vec![0]), (scatter, vec![1, 2])],
        kiddo: None,
        cpu_any_size: true,
    })
}

/// The CPU references of a case, once (inputs of later ops may be earlier outputs).
fn time_cpu(case: &PointCase) -> Result<f64> {
    let mut values: Vec<Tensor> = case.inputs.iter().map(|(_, t)| t.clone()).collect();
    let t0 = Instant::now();
    for (op, idx) in &case.cpu_ops {
        let ins: Vec<&Tensor> = idx.iter().map(|&i| &values[i]).collect();
        let outs = op.cpu(&ins)?;
        values.extend(outs);
    }
    Ok(t0.elapsed().as_secs_f64())
}

/// kiddo on the same cloud: (build, all queries) seconds, one thread.
fn time_kiddo(case: &PointCase, peer: Kiddo) -> Result<(f64, f64)> {
    let (q, p) = (case.inputs[0].1.as_f32()?, case.inputs[1].1.as_f32()?);
    let entries: Vec<[f32; 3]> = p.chunks(3).map(|c| [c[0], c[1], c[2]]).collect();
    let t0 = Instant::now();
    let tree: ImmutableKdTree<f32, 3> =
        ImmutableKdTree::new_from_slice(&entries).map_err(|e| crate::Error::Invalid(format!("kiddo: {e:?}")))?;
    let build = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let mut checksum = 0u64;
    for c in q.chunks(3) {
        let pt = [c[0], c[1], c[2]];
        match peer {
            Kiddo::Knn(k) => {
                let r = tree.query(&pt).nearest_n::<SquaredEuclidean<f32>>(NonZero::new(k).expect("k > 0")).execute();
                checksum += r.len() as u64;
            }
            Kiddo::Radius(radius) => {
                // Ball query semantics: all hits, then the 32 lowest indices.
                let mut hits: Vec<u32> = tree
                    .query(&pt)
                    .within::<SquaredEuclidean<f32>>(radius * radius)
                    .exclusive_boundaries()
                    .unsorted()
                    .execute()
                    .iter()
                    .map(|r| r.item)
                    .collect();
                hits.sort_unstable();
                hits.truncate(32);
                checksum += hits.len() as u64;
            }
        }
    }
    std::hint::black_box(checksum);
    Ok((build, t1.elapsed().as_secs_f64()))
}

/// Times one case on the GPU (and its peers where they are meaningful).
pub fn run_point_case(device: &Arc<Device>, case: &PointCase) -> Result<PointResult> {
    let plan = Plan::new(&case.graph)?;
    let mut exe = GpuExecutor::new(device.clone(), &plan)?;
    let feed: Vec<(&str, &Tensor)> = case.inputs.iter().map(|(n, t)| (n.as_str(), t)).collect();
    exe.run(&feed)?;
    let reps = calibrate(0.25, |r| exe.run_repeated(r))?;
    let gpu_seconds = time_per_run(reps, 3, |r| exe.run_repeated(r))?;
    let cpu_seconds = if case.n <= CPU_MAX_POINTS || case.cpu_any_size { Some(time_cpu(case)?) } else { None };
    let kiddo_seconds = case.kiddo.map(|k| time_kiddo(case, k)).transpose()?;
    Ok(PointResult { name: case.name.clone(), n: case.n, gpu_seconds, cpu_seconds, kiddo_seconds })
}
