// Test helpers return (graph, inputs, parameters) tuples.
#![allow(clippy::type_complexity)]
//! The nn layers: PyTorch names, shapes and initialisation; SE against a
//! hand computation; and a small convolutional network with batch norm
//! trained on the digits, on the CPU reference and the GPU.

mod common;

use percept::graph::Executor;
use percept::nn::{BatchNorm2d, Conv2d, ConvTranspose2d, Linear, SqueezeExcitation};
use percept::ops::conv::ConvGeom;
use percept::ops::testdata::normal;
use percept::train::Optimizer;
use percept::{CpuExecutor, DType, GpuExecutor, Graph, Plan, Tensor};

#[test]
fn layers_use_pytorch_names_shapes_and_init_bounds() {
    let mut g = Graph::new();
    let c = Conv2d::new(&mut g, "enc.0", 6, 8, [3, 3], ConvGeom { groups: 2, ..ConvGeom::default() }, true).unwrap();
    let t = ConvTranspose2d::new(
        &mut g,
        "up",
        8,
        4,
        [2, 2],
        ConvGeom { stride: [2, 2], ..ConvGeom::default() },
        [0, 0],
        false,
    )
    .unwrap();
    let bn = BatchNorm2d::new(&mut g, "bn1", 8, true).unwrap();
    let se = SqueezeExcitation::new(&mut g, "se", 8, 2).unwrap();
    let fc = Linear::new(&mut g, "head", 8, 3, true).unwrap();
    let named = |n: &str| g.find(n).map(|v| g.info(v).to_string()).unwrap_or_else(|| format!("missing {n}"));
    assert_eq!(named("enc.0.weight"), "f32[8, 3, 3, 3]");
    assert_eq!(named("enc.0.bias"), "f32[8]");
    assert_eq!(named("up.weight"), "f32[8, 4, 2, 2]");
    assert!(g.find("up.bias").is_none());
    assert_eq!(named("bn1.running_var"), "f32[8]");
    assert_eq!(named("se.fc1.weight"), "f32[2, 8, 1, 1]");
    assert_eq!(named("se.fc2.bias"), "f32[8]");
    assert_eq!(named("head.weight"), "f32[3, 8]");
    // Uniform in +-1/sqrt(fan_in), fan_in = in / groups * kh * kw (ConvTranspose2d: out / groups * kh * kw).
    for (tensors, fan_in) in
        [(c.init(&g, 1, 0).unwrap(), 27.0f32), (t.init(&g, 1, 1).unwrap(), 16.0), (fc.init(1, 2).unwrap(), 8.0)]
    {
        let bound = 1.0 / fan_in.sqrt();
        for (name, t) in tensors {
            let v = t.as_f32().unwrap();
            assert!(v.iter().all(|x| x.abs() <= bound), "{name} exceeds {bound}");
            assert!(v.iter().any(|x| x.abs() > 0.5 * bound), "{name} looks too small for {bound}");
        }
    }
    let init = bn.init().unwrap();
    assert_eq!(init[0].1.as_f32().unwrap(), &[1.0; 8]);
    assert_eq!(bn.init_state().unwrap()[1].1.as_f32().unwrap(), &[1.0; 8]);
    assert_eq!(se.init(&g, 3, 0).unwrap().len(), 4);
}

#[test]
fn squeeze_excitation_scales_channels() {
    let mut g = Graph::new();
    let x = g.input("x", DType::F32, [2, 3, 4, 5]).unwrap();
    let se = SqueezeExcitation::new(&mut g, "se", 3, 2).unwrap();
    let y = se.forward(&mut g, x).unwrap();
    g.output("y", y).unwrap();
    let plan = Plan::new(&g).unwrap();
    let xv = normal([2, 3, 4, 5], 1);
    let params = se.init(&g, 7, 0).unwrap();
    // By hand: squeeze, fc1, relu, fc2, sigmoid, scale.
    let p = |n: &str| params.iter().find(|(k, _)| k == n).unwrap().1.as_f32().unwrap().to_vec();
    let (w1, b1, w2, b2) = (p("se.fc1.weight"), p("se.fc1.bias"), p("se.fc2.weight"), p("se.fc2.bias"));
    let xs = xv.as_f32().unwrap();
    let mut want = vec![0f32; xs.len()];
    for n in 0..2 {
        let mean: Vec<f32> =
            (0..3).map(|c| xs[(n * 3 + c) * 20..(n * 3 + c + 1) * 20].iter().sum::<f32>() / 20.0).collect();
        let h: Vec<f32> =
            (0..2).map(|j| (b1[j] + (0..3).map(|c| w1[j * 3 + c] * mean[c]).sum::<f32>()).max(0.0)).collect();
        for c in 0..3 {
            let s = 1.0 / (1.0 + (-(b2[c] + (0..2).map(|j| w2[c * 2 + j] * h[j]).sum::<f32>())).exp());
            for k in 0..20 {
                want[(n * 3 + c) * 20 + k] = xs[(n * 3 + c) * 20 + k] * s;
            }
        }
    }
    let mut exes: Vec<Box<dyn Executor>> = vec![Box::new(CpuExecutor::new(&plan))];
    if let Some(dev) = common::device() {
        exes.push(Box::new(GpuExecutor::new(dev, &plan).unwrap()));
    }
    for exe in exes.iter_mut() {
        for (n, t) in &params {
            exe.set_parameter(n, t).unwrap();
        }
        let got = exe.run(&[("x", &xv)]).unwrap();
        for (a, b) in got.get("y").unwrap().as_f32().unwrap().iter().zip(&want) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
    }
}

/// conv 3x3 (1 -> 8) + BN + ReLU, conv 3x3 stride 2 (8 -> 16) + BN + ReLU, global pool, linear -> 10.
fn cnn(batch: usize, training: bool) -> (Graph, Vec<(String, Tensor)>, Vec<(String, Tensor)>) {
    let mut g = Graph::new();
    let x = g.input("x", DType::F32, [batch, 1, 8, 8]).unwrap();
    let pad = ConvGeom { padding: [1, 1], ..ConvGeom::default() };
    let c1 = Conv2d::new(&mut g, "c1", 1, 8, [3, 3], pad, false).unwrap();
    let b1 = BatchNorm2d::new(&mut g, "b1", 8, training).unwrap();
    let c2 = Conv2d::new(&mut g, "c2", 8, 16, [3, 3], ConvGeom { stride: [2, 2], ..pad }, false).unwrap();
    let b2 = BatchNorm2d::new(&mut g, "b2", 16, training).unwrap();
    let fc = Linear::new(&mut g, "fc", 16, 10, true).unwrap();
    let h = c1.forward(&mut g, x).unwrap();
    let h = b1.forward(&mut g, h).unwrap();
    let h = g.relu(h).unwrap();
    let h = c2.forward(&mut g, h).unwrap();
    let h = b2.forward(&mut g, h).unwrap();
    let h = g.relu(h).unwrap();
    let h = g.global_avg_pool2d(h).unwrap();
    let h = g.reshape(h, &[batch as i64, 16]).unwrap();
    let logits = fc.forward(&mut g, h).unwrap();
    let mut params = c1.init(&g, 3, 0).unwrap();
    params.extend(c2.init(&g, 3, 1).unwrap());
    params.extend(fc.init(3, 2).unwrap());
    params.extend(b1.init().unwrap());
    params.extend(b2.init().unwrap());
    let mut state = b1.init_state().unwrap();
    state.extend(b2.init_state().unwrap());
    if training {
        let y = g.input("y", DType::U32, [batch]).unwrap();
        let loss = g.softmax_cross_entropy(logits, y).unwrap();
        g.output("loss", loss).unwrap();
        let ps: Vec<_> = [c1.parameters(), b1.parameters(), c2.parameters(), b2.parameters(), fc.parameters()].concat();
        Optimizer::adam().minimize(&mut g, loss, &ps).unwrap();
    } else {
        let class = g.argmax(logits, -1, false).unwrap();
        g.output("class", class).unwrap();
    }
    (g, params, state)
}

#[test]
fn a_small_cnn_with_batch_norm_learns_the_digits() {
    let data = percept::data::digits::load().unwrap();
    let (train, test) = percept::data::digits::split();
    let batch = 32;
    let (tg, params, state) = cnn(batch, true);
    let (eg, _, _) = cnn(test.len(), false);
    let (tp, ep) = (Plan::new(&tg).unwrap(), Plan::new(&eg).unwrap());
    let run = |exe: &mut dyn Executor, eval: &mut dyn Executor| -> (Vec<f32>, f64) {
        for (n, t) in params.iter() {
            exe.set_parameter(n, t).unwrap();
        }
        for (n, t) in state.iter() {
            exe.set_state(n, t).unwrap();
        }
        let lr = Tensor::from_f32([1], vec![1e-2]).unwrap();
        let mut losses = Vec::new();
        for epoch in 0..3 {
            let order = percept::data::digits::permutation(train.len(), 0, 1 + epoch);
            for b in 0..train.len() / batch {
                let idx: Vec<usize> = order[b * batch..(b + 1) * batch].iter().map(|&k| train[k]).collect();
                let (x, y) = data.rows(&idx).unwrap();
                let x = x.reshape([batch, 1, 8, 8]).unwrap();
                let out = exe.run(&[("x", &x), ("y", &y), ("optimizer.lr", &lr)]).unwrap();
                losses.push(out.get("loss").unwrap().as_f32().unwrap()[0]);
            }
        }
        // Evaluation with the learned running statistics.
        for (n, _, _) in eval.persistent_values() {
            let v = exe.read_value(&n).unwrap();
            if n.ends_with("running_mean") || n.ends_with("running_var") {
                eval.set_state(&n, &v).unwrap()
            } else {
                eval.set_parameter(&n, &v).unwrap()
            }
        }
        let (x, y) = data.rows(&test).unwrap();
        let out = eval.run(&[("x", &x.reshape([test.len(), 1, 8, 8]).unwrap())]).unwrap();
        let right =
            out.get("class").unwrap().as_u32().unwrap().iter().zip(y.as_u32().unwrap()).filter(|(a, b)| a == b).count();
        (losses, right as f64 / test.len() as f64)
    };
    let (cpu_losses, cpu_acc) = run(&mut CpuExecutor::new(&tp), &mut CpuExecutor::new(&ep));
    assert!(cpu_acc > 0.85, "CPU test accuracy {cpu_acc}");
    assert!(cpu_losses.last().unwrap() < &(cpu_losses[0] * 0.5), "{:?}", &cpu_losses[..5]);
    if let Some(dev) = common::device() {
        let (gpu_losses, gpu_acc) =
            run(&mut GpuExecutor::new(dev.clone(), &tp).unwrap(), &mut GpuExecutor::new(dev, &ep).unwrap());
        assert!(gpu_acc > 0.85, "GPU test accuracy {gpu_acc}");
        // The first steps agree closely (later ones drift apart by float rounding).
        for (a, b) in cpu_losses.iter().zip(&gpu_losses).take(5) {
            assert!((a - b).abs() < 1e-3 * a.abs().max(1.0), "CPU {a} GPU {b}");
        }
    }
}

#[test]
fn se_gate_equals_the_layer_chain_keeps_nan_and_refuses_sizes_beyond_its_kernels() {
    use percept::ops::se::SeGate;
    use std::sync::Arc;
    // The fused gate against pool -> 1x1 conv -> relu -> 1x1 conv -> sigmoid
    // (the unfused SE block), both outputs, on the CPU reference and the GPU.
    let (n, c, s) = (5, 12, 3);
    let mut g = Graph::new();
    let x = g.input("x", DType::F32, [n, c, 6, 7]).unwrap();
    let w1 = g.input("w1", DType::F32, [s, c, 1, 1]).unwrap();
    let b1 = g.input("b1", DType::F32, [s]).unwrap();
    let w2 = g.input("w2", DType::F32, [c, s, 1, 1]).unwrap();
    let b2 = g.input("b2", DType::F32, [c]).unwrap();
    let (gate, pooled) = g.se_gate(x, w1, b1, w2, b2).unwrap();
    let p = g.global_avg_pool2d(x).unwrap();
    let h = g.conv2d(p, w1, Some(b1), ConvGeom::default()).unwrap();
    let h = g.relu(h).unwrap();
    let z = g.conv2d(h, w2, Some(b2), ConvGeom::default()).unwrap();
    let chain = g.sigmoid(z).unwrap();
    for (name, v) in [("gate", gate), ("pooled", pooled), ("chain", chain), ("chain_pooled", p)] {
        g.output(name, v).unwrap();
    }
    let plan = Plan::new(&g).unwrap();
    let mut xv = normal([n, c, 6, 7], 1).as_f32().unwrap().to_vec();
    xv[3 * 42 + 5] = f32::NAN; // sample 0, channel 3: its pooled value and every gate of sample 0 are NaN
    let feed_t = [
        Tensor::from_f32([n, c, 6, 7], xv).unwrap(),
        normal([s, c, 1, 1], 2),
        normal([s], 3),
        normal([c, s, 1, 1], 4),
        normal([c], 5),
    ];
    let feed: Vec<(&str, &Tensor)> = ["x", "w1", "b1", "w2", "b2"].into_iter().zip(feed_t.iter()).collect();
    let mut runs = vec![CpuExecutor::new(&plan).run(&feed).unwrap()];
    if let Some(dev) = common::device() {
        runs.push(GpuExecutor::new(dev, &plan).unwrap().run(&feed).unwrap());
    }
    for out in &runs {
        for (fused, unfused) in [("gate", "chain"), ("pooled", "chain_pooled")] {
            let (a, b) = (
                out.get(fused).unwrap().as_f32().unwrap().to_vec(),
                out.get(unfused).unwrap().as_f32().unwrap().to_vec(),
            );
            for (k, (x, y)) in a.iter().zip(&b).enumerate() {
                assert!((x.is_nan() && y.is_nan()) || (x - y).abs() < 1e-5, "{fused} {k}: {x} vs {y}");
            }
        }
        let gate = out.get("gate").unwrap().as_f32().unwrap();
        assert!(
            gate[..c].iter().all(|v| v.is_nan()) && gate[c..].iter().all(|v| v.is_finite()),
            "relu keeps NaN, other samples are untouched"
        );
    }
    // Beyond the fused kernels: refused when the graph is built, naming the limit.
    let mut g = Graph::new();
    let big = SeGate::MAX_WEIGHTS + 1;
    let ins = [
        g.input("x", DType::F32, [1, big, 1, 1]).unwrap(),
        g.input("w1", DType::F32, [1, big, 1, 1]).unwrap(),
        g.input("b1", DType::F32, [1]).unwrap(),
        g.input("w2", DType::F32, [big, 1, 1, 1]).unwrap(),
        g.input("b2", DType::F32, [big]).unwrap(),
    ];
    let err = g.apply(Arc::new(SeGate), &ins).expect_err("refused").to_string();
    assert!(err.contains("beyond the fused kernels") && err.contains("use the unfused layers"), "{err}");
    assert!(!SeGate::fits(1, big, 1, 1) && SeGate::fits(48, 16, 4, 1024));
}

/// The collector's name scopes nest like PyTorch's module paths and close
/// again; every layer kind (here a conv, a batch norm, a linear layer and a
/// filled parameter) gives its parameters and initial values through one
/// trait, and the values depend on the name, not on the layer order.
#[test]
fn collector_scopes_nest_names_and_init_follows_names() {
    let build = |swap: bool| {
        let mut g = Graph::new();
        let x = g.input("x", DType::F32, [2, 3, 8, 8]).unwrap();
        let f = g.input("f", DType::F32, [2, 12]).unwrap();
        let mut net = percept::nn::Net::new(&mut g, true);
        let conv = |net: &mut percept::nn::Net| {
            net.scoped("enc", |n| n.scoped("cell", |n| n.conv_bn_relu("0", x, 4, 3, 1))).unwrap();
        };
        if !swap {
            conv(&mut net);
        }
        net.linear("head", f, 5, true).unwrap();
        net.scoped("gen", |n| n.filled_parameter("h", &[1, 2], 0.5)).unwrap();
        if swap {
            conv(&mut net);
        }
        let params = net.parameters().len();
        let mut init = net.init(7).unwrap();
        init.sort_by(|a, b| a.0.cmp(&b.0));
        (params, init)
    };
    let (params, init) = build(false);
    let names: Vec<&str> = init.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(
        names,
        [
            "enc.cell.0.bn.bias",
            "enc.cell.0.bn.running_mean",
            "enc.cell.0.bn.running_var",
            "enc.cell.0.bn.weight",
            "enc.cell.0.conv.weight",
            "gen.h",
            "head.bias",
            "head.weight"
        ]
    );
    assert_eq!(params, 6, "running statistics are state, not parameters");
    assert_eq!(init[5].1.as_f32().unwrap(), &[0.5, 0.5]);
    let bound = 1.0 / 12f32.sqrt();
    assert!(init[7].1.as_f32().unwrap().iter().all(|v| v.abs() <= bound) && init[7].1.dims() == [5, 12]);
    assert_eq!(build(true).1, init, "the same names draw the same values in any order");
}
