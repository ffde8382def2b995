//! The GPU plan's lowering: views alias their input's buffer, elementwise
//! chains fuse into generated kernels, and neither changes a single bit of
//! what the GPU computes (the unlowered plan is the comparison).

mod common;

use percept::data::fusion::{FusionKind, FusionSource};
use percept::data::mnist::Split;
use percept::graph::gpu::DebugOptions;
use percept::models::fusionvae::graph::{self, BALANCE, BETA, Mode};
use percept::models::fusionvae::job::task_inputs;
use percept::models::fusionvae::{Arch, Config, Size};
use percept::ops::testdata::normal;
use percept::train::Optimizer;
use percept::train::optimizer::LR_INPUT;
use percept::{CpuExecutor, DType, GpuExecutor, Graph, Plan, PlanOptions, Shape, Tensor};

fn bits(t: &Tensor) -> Vec<u32> {
    t.as_f32().unwrap().iter().map(|v| v.to_bits()).collect()
}

/// An NVAE-like cell: BN-apply, swish, a matmul, a residual, reshapes and slices.
fn cell_graph() -> (Graph, Vec<(&'static str, Tensor)>) {
    let mut g = Graph::new();
    let x = g.input("x", DType::F32, [4, 8, 6]).unwrap();
    let s = g.input("s", DType::F32, [1, 8, 1]).unwrap();
    let b = g.input("b", DType::F32, [1, 8, 1]).unwrap();
    let w = g.input("w", DType::F32, [6, 6]).unwrap();
    let t = g.mul(x, s).unwrap();
    let t = g.add(t, b).unwrap();
    let t = g.silu(t).unwrap();
    let flat = g.reshape(t, &[32, 6]).unwrap();
    let m = g.matmul(flat, w).unwrap();
    let m = g.reshape(m, &[4, 8, 6]).unwrap();
    let k = g.scalar(0.1).unwrap();
    let r = g.mul(m, k).unwrap();
    let y = g.add(x, r).unwrap();
    let head = g.slice(y, 0, 0, 2, 1).unwrap(); // rows 0..2 of [4, 8, 6]: 384 bytes, aligned
    let odd = g.slice(y, 0, 1, 3, 1).unwrap(); // starts at 192 bytes: stays a copy
    let both = g.sub(head, odd).unwrap();
    g.output("y", y).unwrap();
    g.output("both", both).unwrap();
    g.output("flat", flat).unwrap(); // a graph output that is a view of an intermediate
    let feed = vec![("x", normal([4, 8, 6], 1)), ("s", normal([1, 8, 1], 2)), ("b", normal([1, 8, 1], 3)), ("w", normal([6, 6], 4))];
    (g, feed)
}

#[test]
fn the_plan_reports_views_and_fused_chains() {
    let (g, _) = cell_graph();
    let plan = Plan::new(&g).unwrap();
    let r = plan.lowering();
    assert_eq!(r.nodes, 12, "{r:?}");
    // reshape x2 and the aligned slice are views; the slice at 192 bytes is not.
    assert_eq!(r.views, 3, "{r:?}");
    // mul-add-silu (3 nodes), mul-add with the 0.1 fill (2 + the constant), and sub alone (a one-step kernel).
    assert_eq!((r.fused_kernels, r.fused_nodes), (3, 6), "{r:?}");
    let none = Plan::with_options(&g, PlanOptions::NONE).unwrap().lowering();
    assert_eq!((none.views, none.fused_kernels, none.gpu_nodes), (0, 0, 12), "{none:?}");
    assert_eq!(r.gpu_nodes, 5, "{r:?}"); // fused x2, matmul, slice copy, sub; the fill is folded away
}

#[test]
fn lowered_and_unlowered_plans_give_the_same_bits_and_match_the_cpu() {
    let (g, feed) = cell_graph();
    let feed: Vec<(&str, &Tensor)> = feed.iter().map(|(n, t)| (*n, t)).collect();
    let cpu = CpuExecutor::new(&Plan::new(&g).unwrap()).run(&feed).unwrap();
    let Some(dev) = common::device() else { return };
    let lowered = GpuExecutor::new(dev.clone(), &Plan::new(&g).unwrap()).unwrap().run(&feed).unwrap();
    let plain = GpuExecutor::new(dev, &Plan::with_options(&g, PlanOptions::NONE).unwrap()).unwrap().run(&feed).unwrap();
    for name in ["y", "both", "flat"] {
        assert_eq!(bits(lowered.get(name).unwrap()), bits(plain.get(name).unwrap()), "{name}");
        for (a, b) in lowered.get(name).unwrap().as_f32().unwrap().iter().zip(cpu.get(name).unwrap().as_f32().unwrap()) {
            assert!((a - b).abs() <= 1e-5 + 1e-5 * b.abs(), "{name}: {a} vs {b}");
        }
    }
}

#[test]
fn debug_runs_check_fused_kernels_against_the_cpu() {
    let Some(dev) = common::device() else { return };
    let (g, feed) = cell_graph();
    let feed: Vec<(&str, &Tensor)> = feed.iter().map(|(n, t)| (*n, t)).collect();
    let mut exe = GpuExecutor::new(dev, &Plan::new(&g).unwrap()).unwrap();
    let (_, reports) = exe.run_debug(&feed, &DebugOptions { dump_dir: None, check_cpu: true }).unwrap();
    assert_eq!(reports.iter().filter(|r| r.op == "fused").count(), 3, "{reports:?}");
    assert!(reports.iter().all(|r| r.max_abs_err.unwrap() < 1e-5), "{reports:?}");
}

#[test]
fn a_view_of_a_parameter_read_after_its_update_stays_a_copy() {
    let mut g = Graph::new();
    let x = g.input("x", DType::F32, [3, 4]).unwrap();
    let p = g.parameter("p", DType::F32, [3, 4]).unwrap();
    let before = g.reshape(p, &[12]).unwrap();
    let t = g.mul(x, p).unwrap();
    let flat = g.reshape(t, &[12]).unwrap();
    let loss = g.sum(flat, 0, false).unwrap();
    g.output("loss", loss).unwrap();
    Optimizer::sgd(0.0).minimize(&mut g, loss, &[p]).unwrap();
    // Read after the update: the old value (as on the CPU), not the new one.
    let two = g.scalar(2.0).unwrap();
    let old = g.mul(before, two).unwrap();
    g.output("old", old).unwrap();
    let plan = Plan::new(&g).unwrap();
    let buffer = |v| plan.placement(v).unwrap().buffer;
    assert_ne!(buffer(before), buffer(p), "the early view of p must be a copy");
    assert_eq!(buffer(flat), buffer(t), "a view nothing overwrites aliases");
    let xt = normal([3, 4], 1);
    let pt = normal([3, 4], 2);
    let lr = Tensor::from_f32([1], vec![0.5]).unwrap();
    let feed = [("x", &xt), (LR_INPUT, &lr)];
    let mut cpu = CpuExecutor::new(&plan);
    cpu.set_parameter("p", &pt).unwrap();
    let want = cpu.run(&feed).unwrap();
    let Some(dev) = common::device() else { return };
    let mut gpu = GpuExecutor::new(dev, &plan).unwrap();
    gpu.set_parameter("p", &pt).unwrap();
    let got = gpu.run(&feed).unwrap();
    let doubled: Vec<u32> = pt.as_f32().unwrap().iter().map(|v| (2.0 * v).to_bits()).collect();
    assert_eq!(bits(got.get("old").unwrap()), doubled);
    assert_eq!(bits(want.get("old").unwrap()), doubled);
    assert_ne!(gpu.read_value("p").unwrap(), pt, "the update ran");
}

#[test]
fn fusionvae_training_steps_are_bit_identical_with_and_without_lowering() {
    let Some(dev) = common::device() else { return };
    let mut cfg = Config::new(FusionKind::Mnist, Arch::FusionVae, Size::TINY, 10).unwrap();
    cfg.batch = 4;
    let built = graph::build(&cfg, Mode::Train, 4).unwrap();
    let lowered = Plan::new(&built.graph).unwrap();
    let r = lowered.lowering();
    assert!(r.views > 20 && r.fused_kernels > 20 && r.gpu_nodes * 100 < r.nodes * 85, "{r:?}");
    // The packed optimizer step needed no copies; batch norms came apart into their statistics and fused kernels.
    let ops: Vec<&str> = lowered.gpu_schedule().iter().map(|&n| lowered.gpu_graph().node(n).op.name()).collect();
    assert!(!ops.contains(&"copy") && !ops.contains(&"batch_norm2d") && ops.contains(&"batch_norm2d_stats"), "{ops:?}");
    let src = FusionSource::load(FusionKind::Mnist, Split::Test).unwrap();
    let tasks: Vec<_> = (0..4).map(|i| src.task(3, i, None)).collect();
    let mut feed = task_inputs(&tasks, 2, 0, true).unwrap();
    feed.push((BETA.into(), Tensor::from_f32(Shape::scalar(), vec![0.5]).unwrap()));
    feed.push((BALANCE.into(), Tensor::from_f32(Shape::scalar(), vec![0.5]).unwrap()));
    feed.push((LR_INPUT.into(), Tensor::from_f32([1], vec![1e-2]).unwrap()));
    let feed: Vec<(&str, &Tensor)> = feed.iter().map(|(n, t)| (n.as_str(), t)).collect();
    let mut runs = Vec::new();
    for options in [PlanOptions::default(), PlanOptions::NONE] {
        let plan = Plan::with_options(&built.graph, options).unwrap();
        let mut exe = GpuExecutor::new(dev.clone(), &plan).unwrap();
        percept::train::trainer::set_values(&mut exe, &built.init).unwrap();
        let mut losses = Vec::new();
        for _ in 0..3 {
            losses.push(bits(exe.run(&feed).unwrap().get("loss").unwrap()));
        }
        let weights: Vec<Vec<u32>> = built.init.iter().map(|(n, _)| bits(&exe.read_value(n).unwrap())).collect();
        runs.push((losses, weights));
    }
    assert_eq!(runs[0].0, runs[1].0, "losses");
    assert!(runs[0].1 == runs[1].1, "weights after three steps differ");
}
