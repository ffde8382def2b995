//! The training core: losses, optimizers, schedules, checkpoints,
//! reproducibility and resumption, and digits-mlp on real data.

mod common;

use percept::graph::Executor;
use percept::models::digits_mlp::{self, Config, TrainJob};
use percept::ops::testdata::{normal, uniform};
use percept::train::trainer::{checkpoint_of, load_for_inference};
use percept::train::{Checkpoint, LrSchedule, Optimizer};
use percept::{CpuExecutor, DType, GpuExecutor, Graph, Plan, Tensor};
use std::path::PathBuf;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("percept-train-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs a graph with one scalar output on the CPU and, if present, the GPU.
fn scalar_both(g: &Graph, feed: &[(&str, &Tensor)]) -> Vec<f32> {
    let plan = Plan::new(g).unwrap();
    let mut v = vec![CpuExecutor::new(&plan).run(feed).unwrap().into_tensors()[0].as_f32().unwrap()[0]];
    if let Some(dev) = common::device() {
        v.push(GpuExecutor::new(dev, &plan).unwrap().run(feed).unwrap().into_tensors()[0].as_f32().unwrap()[0]);
    }
    v
}

#[test]
fn losses_match_hand_computed_values() {
    let p = Tensor::from_f32([2, 2], vec![0.5, -1.0, 2.0, 0.0]).unwrap();
    let t = Tensor::from_f32([2, 2], vec![0.0, 1.0, 1.0, 0.0]).unwrap();
    // d = [0.5, -2, 1, 0]
    let cases: Vec<(&str, f64)> = vec![
        ("mse", (0.25 + 4.0 + 1.0) / 4.0),
        ("l1", (0.5 + 2.0 + 1.0) / 4.0),
        // smooth L1 with beta 1: 0.5*0.25, 2-0.5, 1-0.5, 0
        ("smooth_l1", (0.125 + 1.5 + 0.5) / 4.0),
        // BCE with logits p, targets t: softplus(x) - x z
        ("bce", {
            let sp = |x: f64| (1.0 + x.exp()).ln();
            (sp(0.5) + (sp(-1.0) + 1.0) + (sp(2.0) - 2.0) + sp(0.0)) / 4.0
        }),
    ];
    for (name, want) in cases {
        let mut g = Graph::new();
        let a = g.input("p", DType::F32, [2, 2]).unwrap();
        let b = g.input("t", DType::F32, [2, 2]).unwrap();
        let l = match name {
            "mse" => g.mse_loss(a, b),
            "l1" => g.l1_loss(a, b),
            "smooth_l1" => g.smooth_l1_loss(a, b, 1.0),
            _ => g.bce_with_logits_loss(a, b),
        }
        .unwrap();
        g.output("l", l).unwrap();
        for got in scalar_both(&g, &[("p", &p), ("t", &t)]) {
            assert!((got as f64 - want).abs() < 1e-6, "{name}: {got} vs {want}");
        }
    }
    // Softmax cross-entropy: logits [[0, ln 3], [2, 2]], labels [1, 0] -> (-ln(3/4) - ln(1/2)) / 2.
    let mut g = Graph::new();
    let x = g.input("x", DType::F32, [2, 2]).unwrap();
    let y = g.input("y", DType::U32, [2]).unwrap();
    let l = g.softmax_cross_entropy(x, y).unwrap();
    g.output("l", l).unwrap();
    let xv = Tensor::from_f32([2, 2], vec![0.0, 3f32.ln(), 2.0, 2.0]).unwrap();
    let yv = Tensor::from_u32([2], vec![1, 0]).unwrap();
    let want = (-(0.75f64).ln() - (0.5f64).ln()) / 2.0;
    for got in scalar_both(&g, &[("x", &xv), ("y", &yv)]) {
        assert!((got as f64 - want).abs() < 1e-6, "cross-entropy {got} vs {want}");
    }
}

#[test]
fn focal_loss_follows_eq_3_4() {
    let logits = Tensor::from_f32([4], vec![2.0, -1.0, 0.5, -3.0]).unwrap();
    let targets = Tensor::from_f32([4], vec![1.0, 1.0, 0.0, 0.0]).unwrap();
    let weights = Tensor::from_f32([4], vec![1.0, 1.0, 1.0, 0.0]).unwrap(); // the last anchor is ignored
    let (alpha, gamma) = (0.25f64, 2.0f64);
    let sig = |x: f64| 1.0 / (1.0 + (-x).exp());
    let pos: f64 = [2.0, -1.0].iter().map(|&x| (1.0 - sig(x)).powf(gamma) * sig(x).ln()).sum();
    let neg = sig(0.5).powf(gamma) * (1.0 - sig(0.5)).ln();
    let want = -alpha / 2.0 * pos - (1.0 - alpha) / 1.0 * neg;
    let mut g = Graph::new();
    let x = g.input("x", DType::F32, [4]).unwrap();
    let t = g.input("t", DType::F32, [4]).unwrap();
    let w = g.input("w", DType::F32, [4]).unwrap();
    let l = g.focal_loss(x, t, w, alpha as f32, gamma as f32).unwrap();
    // RetinaNet's normaliser: the negatives' sum over N_pos (2) too.
    let l2 =
        g.focal_loss_with(x, t, w, alpha as f32, gamma as f32, percept::train::losses::FocalNorm::Positives).unwrap();
    g.output("l", l).unwrap();
    g.output("l2", l2).unwrap();
    for got in scalar_both(&g, &[("x", &logits), ("t", &targets), ("w", &weights)]) {
        assert!((got as f64 - want).abs() < 1e-6, "focal {got} vs {want}");
    }
    let want2 = -alpha / 2.0 * pos - (1.0 - alpha) / 2.0 * neg;
    let feed = [("x", &logits), ("t", &targets), ("w", &weights)];
    let plan = percept::Plan::new(&g).unwrap();
    let got2 = percept::CpuExecutor::new(&plan).run(&feed).unwrap().get("l2").unwrap().as_f32().unwrap()[0];
    assert!((got2 as f64 - want2).abs() < 1e-6, "focal (positives) {got2} vs {want2}");
}

#[test]
fn loss_gradients_match_finite_differences() {
    // Each loss as a function of its prediction, checked at a few elements.
    type Build = fn(&mut Graph, percept::ValueId, percept::ValueId) -> percept::ValueId;
    let builds: Vec<(&str, Build)> = vec![
        ("mse", |g, a, b| g.mse_loss(a, b).unwrap()),
        ("l1", |g, a, b| g.l1_loss(a, b).unwrap()),
        ("smooth_l1", |g, a, b| g.smooth_l1_loss(a, b, 0.5).unwrap()),
        ("bce", |g, a, b| g.bce_with_logits_loss(a, b).unwrap()),
        ("focal", |g, a, b| {
            let w = g.fill(1.0, DType::F32, [3, 5]).unwrap();
            g.focal_loss(a, b, w, 0.25, 2.0).unwrap()
        }),
        ("focal (N_pos)", |g, a, b| {
            let w = g.fill(1.0, DType::F32, [3, 5]).unwrap();
            g.focal_loss_with(a, b, w, 0.25, 2.0, percept::train::losses::FocalNorm::Positives).unwrap()
        }),
    ];
    let x = normal([3, 5], 1);
    let t =
        Tensor::from_f32([3, 5], uniform([3, 5], 0.0, 1.0, 2).as_f32().unwrap().iter().map(|v| v.round()).collect())
            .unwrap();
    for (name, build) in builds {
        let make = |with_grad: bool| {
            let mut g = Graph::new();
            let a = g.input("x", DType::F32, [3, 5]).unwrap();
            let b = g.input("t", DType::F32, [3, 5]).unwrap();
            let l = build(&mut g, a, b);
            g.output("l", l).unwrap();
            if with_grad {
                let d = g.grad(l, &[a]).unwrap();
                g.output("d", d[0]).unwrap();
            }
            CpuExecutor::new(&Plan::new(&g).unwrap())
        };
        let d = make(true).run(&[("x", &x), ("t", &t)]).unwrap().get("d").unwrap().as_f32().unwrap().to_vec();
        let mut f = make(false);
        for e in [0usize, 4, 7, 14] {
            let h = 1e-3f32;
            let mut at = |delta: f32| {
                let mut v = x.as_f32().unwrap().to_vec();
                v[e] += delta;
                let xv = Tensor::from_f32([3, 5], v).unwrap();
                f.run(&[("x", &xv), ("t", &t)]).unwrap().get("l").unwrap().as_f32().unwrap()[0] as f64
            };
            let fd = (at(h) - at(-h)) / (2.0 * h as f64);
            assert!((fd - d[e] as f64).abs() < 2e-3 + 2e-2 * fd.abs(), "{name} element {e}: analytic {} fd {fd}", d[e]);
        }
    }
}

#[test]
fn schedules_decay_as_the_papers_train() {
    let pfn = LrSchedule::ExpDecay { lr: 1e-3, factor: 0.85, every_epochs: 10 };
    assert_eq!(pfn.at(0, 0), 1e-3);
    assert_eq!(pfn.at(9, 123), 1e-3);
    assert!((pfn.at(10, 0) - 0.85e-3).abs() < 1e-9 && (pfn.at(25, 0) - 1e-3 * 0.85f32.powi(2)).abs() < 1e-9);
    let vae = LrSchedule::Cosine { from: 1e-2, to: 1e-4, total_steps: 1000 };
    assert!(
        (vae.at(0, 0) - 1e-2).abs() < 1e-9
            && (vae.at(0, 1000) - 1e-4).abs() < 1e-9
            && (vae.at(0, 5000) - 1e-4).abs() < 1e-9
    );
    assert!((vae.at(0, 500) - (1e-2 + 1e-4) / 2.0).abs() < 1e-7);
}

/// y = w . x, loss = (y - 1)^2 on one fixed x, with an optimizer.
fn toy(opt: &Optimizer) -> Graph {
    let mut g = Graph::new();
    let x = g.input("x", DType::F32, [1, 3]).unwrap();
    let w = g.parameter("w", DType::F32, [3, 1]).unwrap();
    let y = g.matmul(x, w).unwrap();
    let one = g.fill(1.0, DType::F32, [1, 1]).unwrap();
    let l = g.mse_loss(y, one).unwrap();
    g.output("loss", l).unwrap();
    opt.minimize(&mut g, l, &[w]).unwrap();
    g
}

#[test]
fn sgd_with_clipping_takes_the_expected_step() {
    // loss = (x.w - 1)^2 with x = [3, 0, 4], w = 0: grad = 2 (0 - 1) x = [-6, 0, -8], norm 10.
    for clip in [None, Some(1.0f32)] {
        let mut opt = Optimizer::sgd(0.0);
        opt.clip_grad_norm = clip;
        let plan = Plan::new(&toy(&opt)).unwrap();
        let x = Tensor::from_f32([1, 3], vec![3.0, 0.0, 4.0]).unwrap();
        let lr = Tensor::from_f32([1], vec![0.1]).unwrap();
        let mut exes: Vec<Box<dyn Executor>> = vec![Box::new(CpuExecutor::new(&plan))];
        if let Some(dev) = common::device() {
            exes.push(Box::new(GpuExecutor::new(dev, &plan).unwrap()));
        }
        for exe in exes.iter_mut() {
            exe.set_parameter("w", &Tensor::zeros(DType::F32, [3, 1])).unwrap();
            let out = exe.run(&[("x", &x), ("optimizer.lr", &lr)]).unwrap();
            assert_eq!(out.get("grad_norm").unwrap().as_f32().unwrap()[0], 10.0);
            let w = exe.read_value("w").unwrap();
            let want: Vec<f32> = match clip {
                None => vec![0.6, 0.0, 0.8],
                Some(_) => vec![0.06, 0.0, 0.08], // the gradient scaled to norm 1
            };
            for (a, b) in w.as_f32().unwrap().iter().zip(&want) {
                assert!((a - b).abs() < 1e-6, "clip {clip:?}: w = {:?}", w.as_f32().unwrap());
            }
            assert_eq!(exe.read_value("optimizer.step").unwrap().as_u32().unwrap(), &[1]);
        }
    }
}

#[test]
fn every_optimizer_decreases_a_loss_on_cpu_and_gpu_alike() {
    for opt in [Optimizer::sgd(0.9), Optimizer::adam(), Optimizer::adamax(), Optimizer::adam().with_weight_decay(0.01)]
    {
        let plan = Plan::new(&toy(&opt)).unwrap();
        let x = Tensor::from_f32([1, 3], vec![0.5, -1.0, 2.0]).unwrap();
        let lr = Tensor::from_f32([1], vec![0.05]).unwrap();
        let curve = |exe: &mut dyn Executor| -> Vec<f32> {
            exe.set_parameter("w", &Tensor::zeros(DType::F32, [3, 1])).unwrap();
            (0..20)
                .map(|_| {
                    exe.run(&[("x", &x), ("optimizer.lr", &lr)]).unwrap().get("loss").unwrap().as_f32().unwrap()[0]
                })
                .collect()
        };
        let cpu = curve(&mut CpuExecutor::new(&plan));
        assert!(cpu[19] < 0.5 * cpu[0], "{opt:?}: {cpu:?}");
        if let Some(dev) = common::device() {
            let gpu = curve(&mut GpuExecutor::new(dev, &plan).unwrap());
            for (a, b) in cpu.iter().zip(&gpu) {
                assert!((a - b).abs() < 1e-4 * a.abs().max(1.0), "{opt:?}: CPU {cpu:?} GPU {gpu:?}");
            }
        }
    }
}

#[test]
fn learnable_loss_weights_get_gradients() {
    // Eq. 3.2 with two fixed task losses: the minimum of L/(2 s^2) + log s^2 is at s^2 = L / 2.
    let mut g = Graph::new();
    let s1 = g.parameter("sigma_od", DType::F32, [1]).unwrap();
    let s2 = g.parameter("sigma_sf", DType::F32, [1]).unwrap();
    let l1 = g.fill(4.0, DType::F32, [1]).unwrap();
    let l2 = g.fill(0.25, DType::F32, [1]).unwrap();
    let total = g.uncertainty_weighted(&[l1, l2], &[s1, s2]).unwrap();
    g.output("loss", total).unwrap();
    Optimizer::adam().minimize(&mut g, total, &[s1, s2]).unwrap();
    let plan = Plan::new(&g).unwrap();
    let mut exe = CpuExecutor::new(&plan);
    exe.set_parameter("sigma_od", &Tensor::from_f32([1], vec![1.0]).unwrap()).unwrap();
    exe.set_parameter("sigma_sf", &Tensor::from_f32([1], vec![1.0]).unwrap()).unwrap();
    let lr = Tensor::from_f32([1], vec![0.02]).unwrap();
    for _ in 0..2000 {
        exe.run(&[("optimizer.lr", &lr)]).unwrap();
    }
    let (a, b) = (
        exe.read_value("sigma_od").unwrap().as_f32().unwrap()[0],
        exe.read_value("sigma_sf").unwrap().as_f32().unwrap()[0],
    );
    // d/ds (L/(2 s^2) + 2 log s) = 0 at s^2 = L / 2.
    assert!((a * a - 2.0).abs() < 0.05 && (b * b - 0.125).abs() < 0.01, "sigmas {a} {b}");
}

#[test]
fn reading_a_parameter_after_its_update_is_refused() {
    let mut g = toy(&Optimizer::sgd(0.0));
    let w = g.find("w").unwrap();
    let late = g.neg(w).unwrap(); // reads the old w after the update node
    g.output("late", late).unwrap();
    let e = Plan::new(&g).unwrap_err().to_string();
    assert!(e.contains("reads 'w' after") && e.contains("updated it in place"), "{e}");
    // Updating an input (not a parameter) in place is refused when the node is added.
    let mut g = Graph::new();
    let x = g.input("x", DType::U32, [1]).unwrap();
    let err =
        g.apply(std::sync::Arc::new(percept::ops::optim::StepIncrement { beta1: 0.9, beta2: 0.9 }), &[x]).unwrap_err();
    assert!(err.to_string().contains("must be a parameter or state"), "{err}");
}

#[test]
fn checkpoints_round_trip_and_bad_ones_are_explained() {
    let dir = tmp("ck");
    let mut ck = Checkpoint::new();
    ck.tensors.insert("fc1.weight".into(), normal([3, 2], 1));
    ck.tensors.insert("fc1.bias".into(), normal([3], 2));
    ck.tensors.insert("optimizer.step".into(), Tensor::from_u32([1], vec![7]).unwrap());
    ck.tensors.insert("idx".into(), Tensor::from_i32([2], vec![-1, 5]).unwrap());
    ck.tensors.insert("half".into(), Tensor::from_f16([1], vec![half::f16::from_f32(0.5)]).unwrap());
    ck.metadata.insert("model".into(), "test".into());
    ck.metadata.insert("epoch".into(), "3".into());
    let path = dir.join("a.safetensors");
    ck.save(&path).unwrap();
    assert_eq!(Checkpoint::load(&path).unwrap(), ck);
    assert_eq!(ck.to_bytes(), ck.clone().to_bytes(), "deterministic bytes");
    // Truncated and garbage files.
    let bytes = std::fs::read(&path).unwrap();
    for bad in [&bytes[..bytes.len() - 3], &bytes[..5], &b"hello world, not a checkpoint"[..]] {
        std::fs::write(dir.join("bad.safetensors"), bad).unwrap();
        let e = Checkpoint::load(dir.join("bad.safetensors")).unwrap_err().to_string();
        assert!(e.contains("bad.safetensors") && e.contains("not a valid safetensors file"), "{e}");
    }
    // Mismatches are all listed at once.
    let expected = vec![
        ("fc1.weight".to_string(), percept::TensorInfo::new(DType::F32, [2, 3])),
        ("fc1.bias".to_string(), percept::TensorInfo::new(DType::U32, [3])),
        ("fc2.weight".to_string(), percept::TensorInfo::new(DType::F32, [1])),
    ];
    let e = ck.check(&expected).unwrap_err().to_string();
    for want in [
        "fc1.weight is f32[3, 2] but the model needs f32[2, 3]",
        "fc1.bias is f32[3] but the model needs u32[3]",
        "missing fc2.weight",
        "unexpected idx",
        "unexpected half",
    ] {
        assert!(e.contains(want), "'{want}' not in: {e}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

fn quick(epochs: usize) -> Config {
    Config { epochs, hidden: 32, ..Config::default() }
}

#[test]
fn training_is_reproducible_and_resumes_exactly() {
    let dir = tmp("resume");
    let run = |epochs: usize, out: &str, resume: Option<&str>, gpu: bool| -> Vec<f32> {
        let cfg = quick(epochs);
        let job = TrainJob {
            cfg: cfg.clone(),
            out: dir.join(out),
            metrics: None,
            resume: resume.map(|r| dir.join(r)),
            progress: false,
        };
        let plan = Plan::new(&digits_mlp::train_graph(&cfg).unwrap()).unwrap();
        let eval = Plan::new(&digits_mlp::eval_graph(cfg.hidden, 360).unwrap()).unwrap();
        let outcome = match common::device().filter(|_| gpu) {
            Some(dev) => job.run(
                &mut GpuExecutor::new(dev.clone(), &plan).unwrap(),
                &mut GpuExecutor::new(dev, &eval).unwrap(),
                |_| {},
            ),
            None => job.run(&mut CpuExecutor::new(&plan), &mut CpuExecutor::new(&eval), |_| {}),
        };
        outcome.unwrap().losses
    };
    for gpu in [false, true] {
        if gpu && common::device().is_none() {
            continue;
        }
        let full = run(3, "full.st", None, gpu);
        let again = run(3, "again.st", None, gpu);
        assert_eq!(full, again, "same seed, same loss curve (gpu={gpu})");
        assert_eq!(
            std::fs::read(dir.join("full.st")).unwrap(),
            std::fs::read(dir.join("again.st")).unwrap(),
            "identical checkpoints"
        );
        let first = run(1, "part.st", None, gpu);
        let rest = run(3, "resumed.st", Some("part.st"), gpu);
        let stitched: Vec<f32> = first.iter().chain(&rest).copied().collect();
        assert!(
            stitched.iter().zip(&full).all(|(a, b)| a.to_bits() == b.to_bits()) && stitched.len() == full.len(),
            "resumed curve differs (gpu={gpu})"
        );
        assert_eq!(std::fs::read(dir.join("full.st")).unwrap(), std::fs::read(dir.join("resumed.st")).unwrap());
    }
    // Resuming a different run is refused.
    let cfg = Config { seed: 5, ..quick(3) };
    let job = TrainJob {
        cfg: cfg.clone(),
        out: dir.join("x.st"),
        metrics: None,
        resume: Some(dir.join("part.st")),
        progress: false,
    };
    let plan = Plan::new(&digits_mlp::train_graph(&cfg).unwrap()).unwrap();
    let eval = Plan::new(&digits_mlp::eval_graph(cfg.hidden, 360).unwrap()).unwrap();
    let e = job.run(&mut CpuExecutor::new(&plan), &mut CpuExecutor::new(&eval), |_| {}).err().unwrap().to_string();
    assert!(e.contains("cannot resume a different run") && e.contains("seed"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_resumed_run_purges_the_log_lines_its_checkpoint_does_not_hold() {
    let dir = tmp("purge");
    let run = |epochs: usize, out: &str, log: &str, resume: Option<&str>| {
        let cfg = quick(epochs);
        let job = TrainJob {
            cfg: cfg.clone(),
            out: dir.join(out),
            metrics: Some(dir.join(log)),
            resume: resume.map(|r| dir.join(r)),
            progress: false,
        };
        let plan = Plan::new(&digits_mlp::train_graph(&cfg).unwrap()).unwrap();
        let eval = Plan::new(&digits_mlp::eval_graph(cfg.hidden, 360).unwrap()).unwrap();
        job.run(&mut CpuExecutor::new(&plan), &mut CpuExecutor::new(&eval), |_| {}).unwrap();
    };
    let steps = |log: &str| -> Vec<String> {
        let text = std::fs::read_to_string(dir.join(log)).unwrap();
        // Step lines carry no wall time: an uninterrupted run and a resumed one log the same text.
        text.lines().filter(|l| l.contains(r#""kind":"step""#)).map(str::to_string).collect()
    };
    run(3, "full.st", "full.jsonl", None);
    // A run that logged two epochs but whose last checkpoint (copied aside) holds one: an interruption.
    run(1, "part.st", "cut.jsonl", None);
    std::fs::copy(dir.join("part.st"), dir.join("after1.st")).unwrap();
    run(2, "part.st", "cut.jsonl", Some("part.st"));
    assert!(steps("cut.jsonl").len() > steps("full.jsonl").len() / 2);
    // The interruption also cut the last write short: half a line, no newline.
    let mut f = std::fs::OpenOptions::new().append(true).open(dir.join("cut.jsonl")).unwrap();
    std::io::Write::write_all(&mut f, br#"{"kind":"step","loss":0.1,"st"#).unwrap();
    drop(f);
    run(3, "resumed.st", "cut.jsonl", Some("after1.st"));
    assert_eq!(steps("cut.jsonl"), steps("full.jsonl"), "every step logged once, in order");
    let text = std::fs::read_to_string(dir.join("cut.jsonl")).unwrap();
    assert!(text.lines().all(|l| serde_json::from_str::<serde_json::Value>(l).is_ok()), "no torn line is left");
    let epochs = |log: &str| std::fs::read_to_string(dir.join(log)).unwrap().matches(r#""kind":"epoch""#).count();
    assert_eq!(epochs("cut.jsonl"), 3);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn digits_mlp_reaches_95_percent_on_the_test_split() {
    let dir = tmp("digits");
    let cfg = Config::default();
    let job = TrainJob {
        cfg: cfg.clone(),
        out: dir.join("d.st"),
        metrics: Some(dir.join("m.jsonl")),
        resume: None,
        progress: false,
    };
    let plan = Plan::new(&digits_mlp::train_graph(&cfg).unwrap()).unwrap();
    let eval_plan = Plan::new(&digits_mlp::eval_graph(cfg.hidden, 360).unwrap()).unwrap();
    let outcome = match common::device() {
        Some(dev) => job.run(
            &mut GpuExecutor::new(dev.clone(), &plan).unwrap(),
            &mut GpuExecutor::new(dev, &eval_plan).unwrap(),
            |_| {},
        ),
        None => job.run(&mut CpuExecutor::new(&plan), &mut CpuExecutor::new(&eval_plan), |_| {}),
    }
    .unwrap();
    assert!(outcome.test_accuracy >= 0.95, "test accuracy {}", outcome.test_accuracy);
    // The checkpoint reloads into an inference plan and gives the same accuracy.
    let ck = Checkpoint::load(dir.join("d.st")).unwrap();
    let mut exe = CpuExecutor::new(&eval_plan);
    load_for_inference(&mut exe, &ck, false).unwrap();
    let data = percept::data::digits::load().unwrap();
    let (_, test) = percept::data::digits::split();
    let (acc, _) = digits_mlp::accuracy(&mut exe, &data, &test).unwrap();
    assert_eq!(acc, outcome.test_accuracy);
    // The metrics file has one line per step and per epoch.
    let lines = std::fs::read_to_string(dir.join("m.jsonl")).unwrap().lines().count();
    assert_eq!(lines, outcome.losses.len() + cfg.epochs);
    let _ = checkpoint_of(&exe, &Default::default()).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
}
