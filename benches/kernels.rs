//! Criterion benches: matmul, elementwise and convolution throughput (the
//! conv cases of the dense-ops issue, forward and backward), the point-cloud
//! kernels at N = 16k (and the 120k-point pillar sweep) beside kiddo's k-d
//! tree on this CPU, and the engine's own overhead per inference (a
//! compiled 20-node graph on small tensors: inputs written, one submit,
//! outputs read back). `percept bench` prints the same kernels as fractions
//! of the measured roofs; `percept bench --points` the whole growth series.
//!
//! Run: cargo bench --bench kernels (or make bench)

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use percept::bench::{cases, overhead_graph};
use percept::{Device, GpuExecutor, Plan, Tensor};
use std::sync::Arc;
use std::time::{Duration, Instant};

fn device() -> Arc<Device> {
    Arc::new(Device::new().unwrap_or_else(|e| panic!("benches need a GPU adapter: {e}")))
}

fn kernels(c: &mut Criterion) {
    let dev = device();
    let mut group = c.benchmark_group(format!("kernels on {}", dev.adapter_info.name));
    group.sample_size(10).measurement_time(Duration::from_secs(3));
    for case in cases().expect("bench cases build") {
        if !["matmul", "add", "exp", "conv"].iter().any(|p| case.name.starts_with(p)) {
            continue;
        }
        let plan = Plan::new(&case.graph).expect("plan");
        let mut exe = GpuExecutor::new(dev.clone(), &plan).expect("compile");
        let feed: Vec<(&str, &Tensor)> = case.inputs.iter().map(|(n, t)| (n.as_str(), t)).collect();
        exe.run(&feed).expect("run");
        let flops: f64 = case
            .graph
            .nodes()
            .iter()
            .map(|n| n.op.flops(&n.inputs.iter().map(|&v| case.graph.info(v).clone()).collect::<Vec<_>>()))
            .sum();
        group.throughput(Throughput::Elements(flops as u64));
        // Time per run inside one submit of many runs (the submit cost is the overhead bench's business).
        group.bench_function(&case.name, |b| {
            b.iter_custom(|iters| {
                let t0 = Instant::now();
                exe.run_repeated(iters as usize).expect("run");
                t0.elapsed()
            })
        });
    }
    group.finish();
}

fn points(c: &mut Criterion) {
    use kiddo::{ImmutableKdTree, SquaredEuclidean};
    let dev = device();
    let mut group = c.benchmark_group(format!("points on {}", dev.adapter_info.name));
    group.sample_size(10).measurement_time(Duration::from_secs(3));
    let keep = |name: &str| {
        name.ends_with("N=16384")
            || name.starts_with("pillarize")
            || name.starts_with("kabsch")
            || name.starts_with("mean_shift")
    };
    for case in percept::bench::points::cases(None).expect("point cases").into_iter().filter(|c| keep(&c.name)) {
        let plan = Plan::new(&case.graph).expect("plan");
        let mut exe = GpuExecutor::new(dev.clone(), &plan).expect("compile");
        let feed: Vec<(&str, &Tensor)> = case.inputs.iter().map(|(n, t)| (n.as_str(), t)).collect();
        exe.run(&feed).expect("run");
        group.bench_function(&case.name, |b| {
            b.iter_custom(|iters| {
                let t0 = Instant::now();
                exe.run_repeated(iters as usize).expect("run");
                t0.elapsed()
            })
        });
    }
    // The CPU peer: kiddo (build + 16k queries) on the same cloud.
    let cloud = percept::bench::points::cube_cloud(16384, 4000 + 16384);
    let entries: Vec<[f32; 3]> = cloud.as_f32().unwrap().chunks(3).map(|c| [c[0], c[1], c[2]]).collect();
    group.bench_function("kiddo knn k=16 M=N, N=16384 (build + queries, one thread)", |b| {
        b.iter(|| {
            let tree: ImmutableKdTree<f32, 3> = ImmutableKdTree::new_from_slice(&entries).unwrap();
            entries
                .iter()
                .map(|q| {
                    tree.query(q)
                        .nearest_n::<SquaredEuclidean<f32>>(std::num::NonZero::new(16).unwrap())
                        .execute()
                        .len()
                })
                .sum::<usize>()
        })
    });
    group.bench_function("kiddo radius r=2, N=16384 (build + queries, one thread)", |b| {
        b.iter(|| {
            let tree: ImmutableKdTree<f32, 3> = ImmutableKdTree::new_from_slice(&entries).unwrap();
            entries
                .iter()
                .map(|q| {
                    tree.query(q).within::<SquaredEuclidean<f32>>(4.0).exclusive_boundaries().unsorted().execute().len()
                })
                .sum::<usize>()
        })
    });
    group.finish();
}

fn overhead(c: &mut Criterion) {
    let dev = device();
    let (g, x) = overhead_graph().expect("graph");
    let plan = Plan::new(&g).expect("plan");
    let mut exe = GpuExecutor::new(dev.clone(), &plan).expect("compile");
    c.bench_function(&format!("engine overhead: 20-node graph, one run, {}", dev.adapter_info.name), |b| {
        b.iter(|| exe.run(&[("x", &x)]).expect("run"))
    });
}

criterion_group!(benches, kernels, points, overhead);
criterion_main!(benches);
