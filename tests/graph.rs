//! The static graph: shape errors at build time, scheduling, the memory plan,
//! limit checks, the pipeline cache, debug runs, and CPU/GPU agreement.

mod common;

use percept::graph::gpu::DebugOptions;
use percept::graph::memory::{Lifetime, MemoryPlan};
use percept::ops::testdata::normal;
use percept::{CpuExecutor, DType, Error, GpuExecutor, Graph, Plan, PlanOptions, Tensor};

#[test]
fn bad_shapes_are_refused_when_the_node_is_added() {
    let mut g = Graph::new();
    let a = g.input("a", DType::F32, [2, 3]).unwrap();
    let b = g.input("b", DType::F32, [4, 5]).unwrap();
    let e = g.matmul(a, b).unwrap_err().to_string();
    assert!(
        e.contains("node 0 (matmul)") && e.contains("[2, 3]") && e.contains("[4, 5]") && e.contains("K = 3"),
        "{e}"
    );
    let e = g.add(a, b).unwrap_err().to_string();
    assert!(e.contains("do not broadcast"), "{e}");
    let i = g.input("i", DType::I32, [3]).unwrap();
    assert!(g.add(a, i).unwrap_err().to_string().contains("different dtypes"));
    assert!(g.softmax(a, 2).unwrap_err().to_string().contains("axis 2 is out of range"));
    assert!(g.input("a", DType::F32, [1]).is_err(), "duplicate names are refused");
    assert!(g.reshape(a, &[4, -1]).is_err());
    assert!(g.concat(&[a, b], 0).is_err());
    assert!(Plan::new(&g).is_err(), "a graph without outputs");
}

#[test]
fn memory_plan_shares_buffers_between_disjoint_lifetimes() {
    // A chain a -> b -> c -> d: a and c can share, b and d can share.
    let items = [
        Lifetime { bytes: 100, first: 0, last: 1 },
        Lifetime { bytes: 100, first: 1, last: 2 },
        Lifetime { bytes: 100, first: 2, last: 3 },
        Lifetime { bytes: 50, first: 3, last: 4 },
    ];
    let p = MemoryPlan::new(&items);
    assert_eq!(p.unshared_bytes, 350);
    assert_eq!(p.planned_bytes(), 200);
    assert_eq!(p.slot_of[0], p.slot_of[2]);
    assert_ne!(p.slot_of[0], p.slot_of[1]);
    // Overlapping lifetimes never share.
    for i in 0..items.len() {
        for j in 0..i {
            let overlap = items[i].first <= items[j].last && items[j].first <= items[i].last;
            assert!(!(overlap && p.slot_of[i] == p.slot_of[j]), "{i} and {j} overlap but share");
        }
    }
    assert_eq!(MemoryPlan::new(&items), p, "deterministic");
}

fn chain(n: usize) -> (Graph, Tensor) {
    let mut g = Graph::new();
    let x = g.input("x", DType::F32, [64, 33]).unwrap();
    let mut h = x;
    for i in 0..n {
        h = match i % 3 {
            0 => g.tanh(h).unwrap(),
            1 => g.add(h, x).unwrap(),
            _ => g.mul(h, h).unwrap(),
        };
    }
    g.output("y", h).unwrap();
    (g, normal([64, 33], 5))
}

#[test]
fn a_long_chain_runs_in_a_few_buffers_and_stays_correct() {
    let (g, x) = chain(12);
    // Unfused, so that every node has its own output to place (tests/fusion.rs covers the fused plan).
    let plan = Plan::with_options(&g, PlanOptions::NONE).unwrap();
    let (planned, unshared) = plan.memory_report();
    // 11 intermediates (the last is an output): two buffers suffice.
    assert_eq!(unshared, 11 * 64 * 33 * 4);
    assert_eq!(planned, 2 * 64 * 33 * 4);
    let cpu = CpuExecutor::new(&plan).run(&[("x", &x)]).unwrap();
    let Some(dev) = common::device() else { return };
    let mut exe = GpuExecutor::new(dev, &plan).unwrap();
    let gpu = exe.run(&[("x", &x)]).unwrap();
    let (a, b) = (gpu.get("y").unwrap().as_f32().unwrap().to_vec(), cpu.get("y").unwrap().as_f32().unwrap().to_vec());
    let worst = a.iter().zip(&b).map(|(p, q)| (p - q).abs() / q.abs().max(1.0)).fold(0f32, f32::max);
    assert!(worst < 1e-4, "worst {worst}");
    // Same inputs, same bits, every run.
    let again = exe.run(&[("x", &x)]).unwrap();
    assert!(again.get("y").unwrap().as_f32().unwrap().iter().zip(&a).all(|(p, q)| p.to_bits() == q.to_bits()));
}

#[test]
fn only_nodes_the_outputs_need_are_scheduled() {
    let mut g = Graph::new();
    let x = g.input("x", DType::F32, [4]).unwrap();
    let used = g.exp(x).unwrap();
    let _unused = g.log(x).unwrap();
    let also_used = g.neg(used).unwrap();
    g.output("y", also_used).unwrap();
    g.output("e", used).unwrap(); // an intermediate that is both output and consumed
    let plan = Plan::new(&g).unwrap();
    assert_eq!(plan.schedule().len(), 2);
    let x_t = Tensor::from_f32([4], vec![0.0, 1.0, -1.0, 2.0]).unwrap();
    let cpu = CpuExecutor::new(&plan).run(&[("x", &x_t)]).unwrap();
    assert_eq!(cpu.get("e").unwrap().as_f32().unwrap()[1], 1f32.exp());
    let Some(dev) = common::device() else { return };
    let gpu = GpuExecutor::new(dev, &plan).unwrap().run(&[("x", &x_t)]).unwrap();
    assert_eq!(gpu.get("y").unwrap().as_f32().unwrap()[0], -1.0);
    assert!((gpu.get("e").unwrap().as_f32().unwrap()[3] - 2f32.exp()).abs() < 1e-5);
}

#[test]
fn bindings_beyond_the_adapter_limit_are_refused_before_allocating() {
    let Some(dev) = common::device() else { return };
    let limit = dev.limits.max_storage_buffer_binding_size as usize;
    let mut g = Graph::new();
    let x = g.input("x", DType::F32, [limit / 4 + 1]).unwrap();
    let y = g.relu(x).unwrap();
    g.output("y", y).unwrap();
    let plan = Plan::new(&g).unwrap();
    match GpuExecutor::new(dev.clone(), &plan) {
        Err(Error::Limit(msg)) => {
            assert!(msg.contains("max_storage_buffer_binding_size") && msg.contains("node 0 (fused relu(x0)"), "{msg}")
        }
        Err(e) if limit >= 1 << 33 => assert!(e.to_string().contains("32-bit"), "{e}"),
        other => panic!("expected a limit error, got {:?}", other.map(|_| ())),
    }
}

#[test]
fn pipelines_are_shared_across_shapes() {
    let Some(dev) = common::device() else { return };
    let run = |n: usize| {
        let mut g = Graph::new();
        let a = g.input("a", DType::F32, [n]).unwrap();
        let b = g.input("b", DType::F32, [n]).unwrap();
        let c = g.sub(a, b).unwrap();
        g.output("c", c).unwrap();
        let plan = Plan::new(&g).unwrap();
        let t = normal([n], 1);
        GpuExecutor::new(dev.clone(), &plan).unwrap().run(&[("a", &t), ("b", &t)]).unwrap();
    };
    // Sizes of one class (multiples of 4: the fused kernel moves four elements per lane).
    run(12);
    let before = dev.pipeline_count();
    run(1000);
    run(76);
    assert_eq!(dev.pipeline_count(), before, "a new shape compiled a new pipeline");
}

#[test]
fn inputs_and_parameters_are_checked_at_run_time() {
    let mut g = Graph::new();
    let x = g.input("x", DType::F32, [2, 3]).unwrap();
    let w = g.parameter("fc.weight", DType::F32, [3, 4]).unwrap();
    let y = g.matmul(x, w).unwrap();
    g.output("y", y).unwrap();
    let plan = Plan::new(&g).unwrap();
    let xt = normal([2, 3], 1);
    let mut cpu = CpuExecutor::new(&plan);
    assert!(cpu.run(&[("x", &xt)]).unwrap_err().to_string().contains("fc.weight"), "unset parameter");
    assert!(cpu.set_parameter("fc.weight", &normal([4, 3], 1)).unwrap_err().to_string().contains("[3, 4]"));
    cpu.set_parameter("fc.weight", &normal([3, 4], 2)).unwrap();
    assert!(cpu.run(&[]).unwrap_err().to_string().contains("input 'x'"));
    assert!(cpu.run(&[("x", &normal([3, 2], 1))]).is_err());
    assert!(cpu.run(&[("nope", &xt)]).is_err());
    let want = cpu.run(&[("x", &xt)]).unwrap();
    let Some(dev) = common::device() else { return };
    let mut gpu = GpuExecutor::new(dev, &plan).unwrap();
    assert!(gpu.run(&[("x", &xt)]).unwrap_err().to_string().contains("never set"));
    gpu.set_parameter("fc.weight", &normal([3, 4], 2)).unwrap();
    let got = gpu.run(&[("x", &xt)]).unwrap();
    for (a, b) in got.get("y").unwrap().as_f32().unwrap().iter().zip(want.get("y").unwrap().as_f32().unwrap()) {
        assert!((a - b).abs() < 1e-5);
    }
    assert_eq!(gpu.read_value("fc.weight").unwrap(), normal([3, 4], 2));
}

#[test]
fn debug_mode_runs_node_by_node_checks_and_dumps() {
    let Some(dev) = common::device() else { return };
    let (g, x) = chain(6);
    let plan = Plan::with_options(&g, PlanOptions::NONE).unwrap();
    let mut exe = GpuExecutor::new(dev, &plan).unwrap();
    let dir = std::env::temp_dir().join(format!("percept-dump-{}", std::process::id()));
    let opts = DebugOptions { dump_dir: Some(dir.clone()), check_cpu: true };
    let (outs, reports) = exe.run_debug(&[("x", &x)], &opts).unwrap();
    assert_eq!(reports.len(), 6);
    assert!(reports.iter().all(|r| r.max_abs_err.unwrap() < 1e-4), "{reports:?}");
    let normal_run = exe.run(&[("x", &x)]).unwrap();
    assert_eq!(outs.get("y").unwrap(), normal_run.get("y").unwrap(), "debug and normal runs agree");
    let files: Vec<String> =
        std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    assert_eq!(files.len(), 6);
    assert!(files.contains(&"000_tanh_out0.npy".to_string()), "{files:?}");
    let dumped = percept::npy::read(dir.join("005_mul_out0.npy")).unwrap();
    assert_eq!(&dumped, normal_run.get("y").unwrap());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// An executor names the node an op's error came from and keeps the error's
/// kind: a refused work size stays an attribute error on the CPU, a loop
/// budget stays an adapter limit on the GPU, a bad shape stays a shape error.
#[test]
fn errors_keep_their_kind_and_gain_the_node() {
    let mut g = Graph::new();
    // 70,000 x 70,000 query-point pairs: more than the brute-force work limit of 2^32.
    let q = g.input("q", DType::F32, [1, 70_000, 3]).unwrap();
    let (idx, _) = g.knn(q, q, None, 4).unwrap();
    g.output("idx", idx).unwrap();
    let plan = Plan::new(&g).unwrap();
    let e = CpuExecutor::new(&plan).run(&[("q", &Tensor::zeros(DType::F32, [1, 70_000, 3]))]).unwrap_err();
    assert!(matches!(e, Error::Attr(_)), "{e:?}");
    assert!(e.to_string().starts_with("node 0 (knn): knn: the CPU reference"), "{e}");

    let mut g = Graph::new();
    let a = g.input("a", DType::F32, [2, 3]).unwrap();
    let e = g.matmul(a, a).unwrap_err();
    assert!(matches!(e, Error::Shape(_)) && e.to_string().starts_with("node 0 (matmul)"), "{e:?}");

    let Some(dev) = common::device() else { return };
    let mut g = Graph::new();
    let x = g.input("x", DType::F32, [1, 1, 480, 640]).unwrap();
    let y = g.adaptive_avg_pool2d(x, 1, 1).unwrap();
    g.output("y", y).unwrap();
    let e = GpuExecutor::new(dev, &Plan::new(&g).unwrap()).err().expect("a 480 x 640 window exceeds the loop budget");
    assert!(matches!(e, Error::Limit(_)), "{e:?}");
    assert!(e.to_string().contains("node 0 (adaptive_avg_pool2d") && e.to_string().contains("loop budget"), "{e}");
}

/// A graph constant travels with the graph: both executors load it when they
/// are made, a run neither needs nor takes it, and it is not a persistent
/// value (no checkpoint holds it).
#[test]
fn constants_are_loaded_once_and_never_fed() {
    use percept::graph::Executor;
    let mut g = Graph::new();
    let x = g.input("x", DType::F32, [3]).unwrap();
    let c = g.constant("c", Tensor::from_f32([3], vec![1.0, 2.0, 3.0]).unwrap()).unwrap();
    let idx = g.constant("idx", Tensor::from_u32([2], vec![2, 0]).unwrap()).unwrap();
    let y = g.add(x, c).unwrap();
    let y = g.gather(y, idx, 0).unwrap();
    g.output("y", y).unwrap();
    let plan = Plan::new(&g).unwrap();
    let xt = Tensor::from_f32([3], vec![10.0, 20.0, 30.0]).unwrap();
    let mut cpu = CpuExecutor::new(&plan);
    for _ in 0..2 {
        assert_eq!(cpu.run(&[("x", &xt)]).unwrap().get("y").unwrap().as_f32().unwrap(), &[33.0, 11.0]);
    }
    let fed = cpu.run(&[("x", &xt), ("c", &xt)]).unwrap_err().to_string();
    assert!(fed.contains("no Input named 'c'"), "{fed}");
    assert!(cpu.persistent_values().is_empty());
    let Some(dev) = common::device() else { return };
    let mut gpu = GpuExecutor::new(dev, &plan).unwrap();
    for _ in 0..2 {
        assert_eq!(gpu.run(&[("x", &xt)]).unwrap().get("y").unwrap().as_f32().unwrap(), &[33.0, 11.0]);
    }
    assert!(gpu.run(&[("x", &xt), ("c", &xt)]).is_err());
    assert!(gpu.persistent_values().is_empty());
}

/// A concat whose inputs are written in place into its output must not place
/// an input whose producer reads a sibling: that producer would bind the one
/// buffer for reading and writing in one dispatch, which the API refuses
/// (RandLA-Net's position encoding concatenates p_i, p_i - p_k and p_k).
#[test]
fn a_concat_of_a_value_and_a_function_of_it_runs_on_the_gpu() {
    let Some(dev) = common::device() else { return };
    let mut g = Graph::new();
    // Each part a multiple of the binding alignment (3 x 16 x 4 floats), so that the concat is placed.
    let x = g.input("x", DType::F32, [1, 3, 16, 1]).unwrap();
    let idx = g.input("idx", DType::U32, [1, 16, 4]).unwrap();
    let xt = g.reshape(x, &[1, 3, 16]).unwrap();
    let nbr = g.group_points(xt, idx).unwrap();
    let centre = g.expand(x, &percept::Shape::new(vec![1, 3, 16, 4])).unwrap();
    let rel = g.sub(centre, nbr).unwrap();
    let y = g.concat(&[rel, centre, nbr], 1).unwrap();
    g.output("y", y).unwrap();
    let plan = Plan::new(&g).unwrap();
    let xv = normal([1, 3, 16, 1], 3);
    let iv = Tensor::from_u32([1, 16, 4], (0..64).map(|i| (i * 5 % 16) as u32).collect()).unwrap();
    let feed = [("x", &xv), ("idx", &iv)];
    let want = CpuExecutor::new(&plan).run(&feed).unwrap().get("y").unwrap().clone();
    let got = GpuExecutor::new(dev, &plan).unwrap().run(&feed).unwrap().get("y").unwrap().clone();
    assert_eq!(got.as_f32().unwrap(), want.as_f32().unwrap());
}
