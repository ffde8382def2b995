//! Embedding percept as an inference core: build a graph once, compile it
//! once, set its weights, then run it many times with new inputs.
//!
//! Run: cargo run --release --example embed

use percept::ops::testdata::normal;
use percept::{DType, Device, GpuExecutor, Graph, Plan, Result, Tensor};
use std::sync::Arc;
use std::time::Instant;

fn main() -> Result<()> {
    // A two-layer perceptron: y = softmax(relu(x W1 + b1) W2 + b2).
    let mut g = Graph::new();
    let x = g.input("x", DType::F32, [8, 64])?;
    let w1 = g.parameter("fc1.weight", DType::F32, [64, 128])?;
    let b1 = g.parameter("fc1.bias", DType::F32, [128])?;
    let w2 = g.parameter("fc2.weight", DType::F32, [128, 10])?;
    let b2 = g.parameter("fc2.bias", DType::F32, [10])?;
    let h = g.matmul(x, w1)?;
    let h = g.add(h, b1)?;
    let h = g.relu(h)?;
    let logits = g.matmul(h, w2)?;
    let logits = g.add(logits, b2)?;
    let probs = g.softmax(logits, -1)?;
    g.output("probs", probs)?;

    // Compile once: schedule, memory plan, pipelines, bind groups.
    let plan = Plan::new(&g)?;
    let (planned, unshared) = plan.memory_report();
    let device = Arc::new(Device::new()?);
    let mut model = GpuExecutor::new(device.clone(), &plan)?;
    println!(
        "{}: {} dispatches, intermediates {planned} bytes planned ({unshared} unshared)",
        device.label(),
        model.dispatch_count()
    );

    // Weights (here random; normally read from a checkpoint).
    for (name, shape, seed) in [
        ("fc1.weight", vec![64, 128], 1),
        ("fc1.bias", vec![128], 2),
        ("fc2.weight", vec![128, 10], 3),
        ("fc2.bias", vec![10], 4),
    ] {
        model.set_parameter(name, &normal(shape, seed))?;
    }

    // Run many times with new inputs: each run is one submit. (The first run
    // also lets the driver finish compiling; it is not timed.)
    model.run(&[("x", &normal([8, 64], 99))])?;
    let t0 = Instant::now();
    let runs = 20;
    let mut last = Tensor::scalar_f32(0.0);
    for i in 0..runs {
        let out = model.run(&[("x", &normal([8, 64], 100 + i))])?;
        last = out.get("probs")?.clone();
    }
    let per_run = t0.elapsed().as_secs_f64() / runs as f64;
    let row: f32 = last.as_f32()?[..10].iter().sum();
    println!("{runs} runs, {:.3} ms per run; first row of probabilities sums to {row:.6}", per_run * 1e3);
    Ok(())
}
