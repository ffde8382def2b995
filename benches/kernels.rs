//! Criterion benches: matmul, elementwise and convolution throughput (the
//! conv cases of the dense-ops issue, forward and backward),
//! and the engine's own overhead per inference (a compiled 20-node graph on
//! small tensors: inputs written, one submit, outputs read back).
//! `percept bench` prints the same kernels as fractions of the measured roofs.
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
        let flops: f64 = case.graph.nodes().iter().map(|n| n.op.flops(&n.inputs.iter().map(|&v| case.graph.info(v).clone()).collect::<Vec<_>>())).sum();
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

fn overhead(c: &mut Criterion) {
    let dev = device();
    let (g, x) = overhead_graph().expect("graph");
    let plan = Plan::new(&g).expect("plan");
    let mut exe = GpuExecutor::new(dev.clone(), &plan).expect("compile");
    c.bench_function(&format!("engine overhead: 20-node graph, one run, {}", dev.adapter_info.name), |b| {
        b.iter(|| exe.run(&[("x", &x)]).expect("run"))
    });
}

criterion_group!(benches, kernels, overhead);
criterion_main!(benches);
