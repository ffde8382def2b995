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
    let feed = vec![
        ("x", normal([4, 8, 6], 1)),
        ("s", normal([1, 8, 1], 2)),
        ("b", normal([1, 8, 1], 3)),
        ("w", normal([6, 6], 4)),
    ];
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
        for (a, b) in lowered.get(name).unwrap().as_f32().unwrap().iter().zip(cpu.get(name).unwrap().as_f32().unwrap())
        {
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

/// conv -> batch norm (inference) -> ReLU, and conv (+ bias) -> residual add
/// -> ReLU: each conv takes its chain as an epilogue (one dispatch), with
/// the same bits as the unlowered plan and the CPU's values within 1e-5.
#[test]
fn conv_epilogues_give_the_bits_of_the_separate_kernels() {
    use percept::ops::conv::ConvGeom;
    use percept::ops::norm::BatchNorm2d;
    let mut g = Graph::new();
    let x = g.input("x", DType::F32, [2, 8, 12, 10]).unwrap();
    let w = g.input("w", DType::F32, [16, 8, 3, 3]).unwrap();
    let gamma = g.input("gamma", DType::F32, [16]).unwrap();
    let beta = g.input("beta", DType::F32, [16]).unwrap();
    let mean = g.input("mean", DType::F32, [16]).unwrap();
    let var = g.input("var", DType::F32, [16]).unwrap();
    let w2 = g.input("w2", DType::F32, [16, 16, 3, 3]).unwrap();
    let b2 = g.input("b2", DType::F32, [16]).unwrap();
    let same = ConvGeom { padding: [1, 1], ..ConvGeom::default() };
    let c = g.conv2d(x, w, None, same).unwrap();
    let bn = BatchNorm2d { training: false, ..BatchNorm2d::default() };
    let t = g.batch_norm2d(c, gamma, beta, mean, var, bn).unwrap();
    let t = g.relu(t).unwrap();
    let c2 = g.conv2d(t, w2, Some(b2), same).unwrap();
    let r = g.add(c2, t).unwrap();
    let y = g.relu(r).unwrap();
    g.output("y", y).unwrap();
    let var_t =
        Tensor::from_f32([16], normal([16], 15).as_f32().unwrap().iter().map(|v| v.abs() + 0.1).collect()).unwrap();
    let feed_t = [
        ("x", normal([2, 8, 12, 10], 10)),
        ("w", normal([16, 8, 3, 3], 11)),
        ("gamma", normal([16], 12)),
        ("beta", normal([16], 13)),
        ("mean", normal([16], 14)),
        ("var", var_t),
        ("w2", normal([16, 16, 3, 3], 16)),
        ("b2", normal([16], 17)),
    ];
    let feed: Vec<(&str, &Tensor)> = feed_t.iter().map(|(n, t)| (*n, t)).collect();
    let plan = Plan::new(&g).unwrap();
    assert_eq!(plan.lowering().epilogues, 2, "{:?}", plan.lowering());
    let cpu = CpuExecutor::new(&plan).run(&feed).unwrap();
    let Some(dev) = common::device() else { return };
    let mut exe = GpuExecutor::new(dev.clone(), &plan).unwrap();
    let lowered = exe.run(&feed).unwrap();
    let plain = GpuExecutor::new(dev, &Plan::with_options(&g, PlanOptions::NONE).unwrap()).unwrap().run(&feed).unwrap();
    assert_eq!(bits(lowered.get("y").unwrap()), bits(plain.get("y").unwrap()));
    for (a, b) in lowered.get("y").unwrap().as_f32().unwrap().iter().zip(cpu.get("y").unwrap().as_f32().unwrap()) {
        assert!((a - b).abs() <= 1e-4 + 1e-5 * b.abs(), "{a} vs {b}");
    }
    let (_, reports) = exe.run_debug(&feed, &DebugOptions { dump_dir: None, check_cpu: true }).unwrap();
    let epilogues: Vec<_> = reports.iter().filter(|r| r.op == "epilogue").collect();
    assert_eq!(epilogues.len(), 2, "{reports:?}");
    assert!(epilogues.iter().all(|r| r.max_abs_err.unwrap() < 1e-4), "{reports:?}");
}

/// A concat of intermediates along its outermost non-1 axis costs nothing:
/// each producer writes straight into its place in the output. Inputs that
/// must live elsewhere (a graph output) or an outer dim > 1 keep the copy.
#[test]
fn concat_inputs_are_written_in_place() {
    let mut g = Graph::new();
    let x = g.input("x", DType::F32, [1, 4, 8, 8]).unwrap();
    let a = g.relu(x).unwrap();
    let b = g.sigmoid(x).unwrap();
    let c = g.concat(&[a, b], 1).unwrap(); // [1, 8, 8, 8]: two runs of 1 KiB
    let y = g.tanh(c).unwrap();
    g.output("y", y).unwrap();
    // Batch 2: the inputs interleave in the output, so this one copies.
    let x2 = g.input("x2", DType::F32, [2, 4, 8, 8]).unwrap();
    let a2 = g.neg(x2).unwrap();
    let b2 = g.exp(x2).unwrap();
    let c2 = g.concat(&[a2, b2], 1).unwrap();
    g.output("c2", c2).unwrap();
    // An input that is also a graph output needs its own buffer: a copy.
    let d = g.neg(x).unwrap();
    let e = g.exp(x).unwrap();
    let c3 = g.concat(&[d, e], 1).unwrap();
    let z = g.tanh(c3).unwrap();
    g.output("z", z).unwrap();
    g.output("d", d).unwrap();
    let plan = Plan::new(&g).unwrap();
    assert_eq!(plan.lowering().placed, 1, "{:?}", plan.lowering());
    let (pa, pc) = (plan.placement(a).unwrap(), plan.placement(c).unwrap());
    let pb = plan.placement(b).unwrap();
    assert_eq!((pa.buffer, pa.offset), (pc.buffer, pc.offset));
    assert_eq!((pb.buffer, pb.offset), (pc.buffer, pc.offset + 4 * 4 * 8 * 8));
    let feed_t = [("x", normal([1, 4, 8, 8], 20)), ("x2", normal([2, 4, 8, 8], 21))];
    let feed: Vec<(&str, &Tensor)> = feed_t.iter().map(|(n, t)| (*n, t)).collect();
    let cpu = CpuExecutor::new(&plan).run(&feed).unwrap();
    let Some(dev) = common::device() else { return };
    let lowered = GpuExecutor::new(dev.clone(), &plan).unwrap().run(&feed).unwrap();
    let plain = GpuExecutor::new(dev, &Plan::with_options(&g, PlanOptions::NONE).unwrap()).unwrap().run(&feed).unwrap();
    for name in ["y", "c2", "z", "d"] {
        assert_eq!(bits(lowered.get(name).unwrap()), bits(plain.get(name).unwrap()), "{name}");
        for (p, q) in lowered.get(name).unwrap().as_f32().unwrap().iter().zip(cpu.get(name).unwrap().as_f32().unwrap())
        {
            assert!((p - q).abs() <= 1e-6 + 1e-6 * q.abs(), "{name}: {p} vs {q}");
        }
    }
}

/// A conv whose only reader comes after an in-place update of the conv's
/// weight keeps its own kernel: as an epilogue host it would move to the
/// reader's place and read the updated weight (the CPU reads the old one).
#[test]
fn a_conv_is_no_epilogue_host_across_an_update_of_its_weight() {
    use percept::ops::conv::ConvGeom;
    let mut g = Graph::new();
    let x = g.input("x", DType::F32, [1, 4, 6, 6]).unwrap();
    let w = g.parameter("w", DType::F32, [4, 4, 3, 3]).unwrap();
    let same = ConvGeom { padding: [1, 1], ..ConvGeom::default() };
    let early = g.conv2d(x, w, None, same).unwrap(); // reads the old w
    let y = g.conv2d(x, w, None, same).unwrap();
    let sq = g.mul(y, y).unwrap();
    let flat = g.reshape(sq, &[144]).unwrap();
    let loss = g.sum(flat, 0, false).unwrap();
    g.output("loss", loss).unwrap();
    Optimizer::sgd(0.0).minimize(&mut g, loss, &[w]).unwrap();
    let late = g.relu(early).unwrap(); // added after the update of w
    g.output("late", late).unwrap();
    let Some((want, got)) = one_step_on_both(&g, "w", &normal([4, 4, 3, 3], 31), normal([1, 4, 6, 6], 30)) else {
        return;
    };
    for (a, b) in got.get("late").unwrap().as_f32().unwrap().iter().zip(want.get("late").unwrap().as_f32().unwrap()) {
        assert!((a - b).abs() <= 1e-5 + 1e-5 * b.abs(), "late: {a} vs {b} (the conv read the updated weight)");
    }
}

/// The same for elementwise chains: a node reading a parameter does not
/// join a chain whose root comes after an in-place update of it.
#[test]
fn a_chain_does_not_move_a_read_of_a_parameter_past_its_update() {
    let mut g = Graph::new();
    let x = g.input("x", DType::F32, [3, 4]).unwrap();
    let p = g.parameter("p", DType::F32, [3, 4]).unwrap();
    let early = g.mul(x, p).unwrap(); // reads the old p
    let t = g.mul(x, p).unwrap();
    let flat = g.reshape(t, &[12]).unwrap();
    let loss = g.sum(flat, 0, false).unwrap();
    g.output("loss", loss).unwrap();
    Optimizer::sgd(0.0).minimize(&mut g, loss, &[p]).unwrap();
    let late = g.relu(early).unwrap(); // added after the update of p
    g.output("late", late).unwrap();
    let Some((want, got)) = one_step_on_both(&g, "p", &normal([3, 4], 41), normal([3, 4], 40)) else { return };
    assert_eq!(bits(got.get("late").unwrap()), bits(want.get("late").unwrap()), "the chain read the updated parameter");
}

/// One run of a graph with an SGD update of `param` (lr 0.5) from `value`,
/// input "x" fed: the CPU's outputs and, with an adapter, the GPU's (after
/// checking that the update changed the parameter there).
fn one_step_on_both(
    g: &Graph,
    param: &str,
    value: &Tensor,
    x: Tensor,
) -> Option<(percept::graph::Outputs, percept::graph::Outputs)> {
    let plan = Plan::new(g).unwrap();
    let lr = Tensor::from_f32([1], vec![0.5]).unwrap();
    let feed = [("x", &x), (LR_INPUT, &lr)];
    let mut cpu = CpuExecutor::new(&plan);
    cpu.set_parameter(param, value).unwrap();
    let want = cpu.run(&feed).unwrap();
    let mut gpu = GpuExecutor::new(common::device()?, &plan).unwrap();
    gpu.set_parameter(param, value).unwrap();
    let got = gpu.run(&feed).unwrap();
    assert_ne!(&gpu.read_value(param).unwrap(), value, "the update ran");
    Some((want, got))
}
