//! SyMFM6D's fused ops against the graph ops they replace, on the CPU and
//! the GPU: attentive_pool against softmax(scores, 3) * features summed over
//! axis 3, and symmetric_kp_loss with the identity slot only against the
//! plain per-instance L1 of sub, abs, sums and a one-hot mask; the
//! gradients of both through autodiff (the fused backward kernels against
//! the backward passes of the composed ops).

mod common;

use percept::ops::testdata::{normal, uints};
use percept::{CpuExecutor, DType, GpuExecutor, Graph, Plan, Tensor, ValueId};

/// Runs `g` on the CPU and (if present) the GPU; each executor's outputs by name.
fn run_both(g: &Graph, feed: &[(&str, &Tensor)]) -> Vec<percept::Outputs> {
    let plan = Plan::new(g).unwrap();
    let mut out = vec![CpuExecutor::new(&plan).run(feed).unwrap()];
    if let Some(dev) = common::device() {
        out.push(GpuExecutor::new(dev, &plan).unwrap().run(feed).unwrap());
    }
    out
}

/// |a - b| <= abs + rel |b| everywhere.
fn assert_close(what: &str, a: &Tensor, b: &Tensor, abs: f32, rel: f32) {
    let (a, b) = (a.as_f32().unwrap(), b.as_f32().unwrap());
    assert_eq!(a.len(), b.len(), "{what}");
    for (i, (&x, &y)) in a.iter().zip(b).enumerate() {
        assert!((x - y).abs() <= abs + rel * y.abs(), "{what} element {i}: fused {x}, composed {y}");
    }
}

/// sum(y * proj) and its gradients with respect to `wrt`, named `prefix0`, `prefix1`, ...
fn loss_and_grads(g: &mut Graph, y: ValueId, proj: ValueId, wrt: &[ValueId], prefix: &str) {
    let t = g.mul(y, proj).unwrap();
    let n = g.shape(t).numel() as i64;
    let t = g.reshape(t, &[n]).unwrap();
    let loss = g.sum(t, 0, false).unwrap();
    let d = g.grad(loss, wrt).unwrap();
    for (k, v) in d.into_iter().enumerate() {
        g.output(&format!("{prefix}{k}"), v).unwrap();
    }
}

#[test]
fn attentive_pool_equals_softmax_times_features_summed() {
    // K = 16 (the vec4 kernels) and K = 5 (the scalar ones); rows not a multiple of the workgroup.
    for (k, shape) in [[2usize, 8, 50, 16], [1, 3, 7, 5]].into_iter().enumerate() {
        let seed = 5000 + 10 * k as u64;
        let (fv, sv) = (normal(shape, seed), normal(shape, seed + 1));
        let pv = normal([shape[0], shape[1], shape[2], 1], seed + 2);
        let mut g = Graph::new();
        let f = g.input("f", DType::F32, shape).unwrap();
        let s = g.input("s", DType::F32, shape).unwrap();
        let p = g.input("p", DType::F32, [shape[0], shape[1], shape[2], 1]).unwrap();
        let fused = g.attentive_pool(f, s).unwrap();
        let w = g.softmax(s, 3).unwrap();
        let wf = g.mul(w, f).unwrap();
        let composed = g.sum(wf, 3, true).unwrap();
        g.output("fused", fused).unwrap();
        g.output("composed", composed).unwrap();
        loss_and_grads(&mut g, fused, p, &[f, s], "d_fused");
        loss_and_grads(&mut g, composed, p, &[f, s], "d_composed");
        let runs = run_both(&g, &[("f", &fv), ("s", &sv), ("p", &pv)]);
        for (e, out) in runs.iter().enumerate() {
            let at = format!("{shape:?} executor {e}");
            assert_close(&at, out.get("fused").unwrap(), out.get("composed").unwrap(), 2e-6, 1e-5);
            // The kernel against the CPU run of the nodes it replaces, too.
            assert_close(&at, out.get("fused").unwrap(), runs[0].get("composed").unwrap(), 2e-6, 1e-5);
            for d in 0..2 {
                let (a, b) = (out.get(&format!("d_fused{d}")).unwrap(), out.get(&format!("d_composed{d}")).unwrap());
                assert_close(&format!("{at} gradient {d}"), a, b, 2e-6, 1e-5);
            }
        }
    }
}

/// With one slot (the identity) the symmetric loss is MV6D's per-instance L1:
/// sum over the instance's points of |pred - target| over (N_I M), 0 for an
/// instance without points; some targets equal their prediction, so both
/// backward passes meet sign(0) (abs's backward takes it as 0).
#[test]
fn symmetric_kp_loss_with_the_identity_only_is_the_per_instance_l1() {
    let (n, m, instances) = (300usize, 9usize, 6usize);
    let pv = normal([n, m, 3], 5100);
    let mut tv = normal([n, 1, m, 3], 5101).as_f32().unwrap().to_vec();
    for e in (0..n * m * 3).step_by(7) {
        tv[e] = pv.as_f32().unwrap()[e];
    }
    let tv = Tensor::from_f32([n, 1, m, 3], tv).unwrap();
    // Instances 0..5 and 6 = background; instance 4 gets no points.
    let iv: Vec<u32> = uints([n], 7, 5102).as_u32().unwrap().iter().map(|&k| if k == 4 { 6 } else { k }).collect();
    let mut mask = vec![0f32; n * instances];
    let mut count = vec![0usize; instances];
    for (i, &k) in iv.iter().enumerate() {
        if (k as usize) < instances {
            mask[i * instances + k as usize] = 1.0;
            count[k as usize] += 1;
        }
    }
    assert_eq!(count[4], 0);
    let denom: Vec<f32> = count.iter().map(|&c| (c.max(1) * m) as f32).collect();
    let feeds = [
        ("pred", pv),
        ("targets", tv),
        ("instance", Tensor::from_u32([n], iv).unwrap()),
        ("symmetries", Tensor::from_u32([instances], vec![1; instances]).unwrap()),
        ("mask", Tensor::from_f32([n, instances], mask).unwrap()),
        ("denom", Tensor::from_f32([instances], denom).unwrap()),
        ("proj", normal([instances], 5103)),
    ];
    let mut g = Graph::new();
    let pred = g.input("pred", DType::F32, [n, m, 3]).unwrap();
    let targets = g.input("targets", DType::F32, [n, 1, m, 3]).unwrap();
    let inst = g.input("instance", DType::U32, [n]).unwrap();
    let sym = g.input("symmetries", DType::U32, [instances]).unwrap();
    let mask = g.input("mask", DType::F32, [n, instances]).unwrap();
    let denom = g.input("denom", DType::F32, [instances]).unwrap();
    let proj = g.input("proj", DType::F32, [instances]).unwrap();
    let (fused, choice) = g.symmetric_kp_loss(pred, targets, inst, sym).unwrap();
    let t = g.reshape(targets, &[n as i64, m as i64, 3]).unwrap();
    let d = g.sub(pred, t).unwrap();
    let d = g.abs(d).unwrap();
    let d = g.reshape(d, &[n as i64, (m * 3) as i64]).unwrap();
    let per_point = g.sum(d, 1, true).unwrap();
    let masked = g.mul(per_point, mask).unwrap();
    let per_instance = g.sum(masked, 0, false).unwrap();
    let composed = g.div(per_instance, denom).unwrap();
    g.output("fused", fused).unwrap();
    g.output("choice", choice).unwrap();
    g.output("composed", composed).unwrap();
    loss_and_grads(&mut g, fused, proj, &[pred], "d_fused");
    loss_and_grads(&mut g, composed, proj, &[pred], "d_composed");
    let feed: Vec<(&str, &Tensor)> = feeds.iter().map(|(k, t)| (*k, t)).collect();
    let runs = run_both(&g, &feed);
    for (e, out) in runs.iter().enumerate() {
        let at = format!("executor {e}");
        let (fused, composed) = (out.get("fused").unwrap(), out.get("composed").unwrap());
        assert_close(&at, fused, composed, 1e-6, 1e-5);
        assert_close(&at, fused, runs[0].get("composed").unwrap(), 1e-6, 1e-5);
        assert!(fused.as_f32().unwrap().iter().enumerate().all(|(k, &v)| (v > 0.5) == (k != 4)), "{at}: {fused:?}");
        assert_eq!(out.get("choice").unwrap().as_u32().unwrap(), &[0; 6], "{at}");
        let (a, b) = (out.get("d_fused0").unwrap(), out.get("d_composed0").unwrap());
        assert_close(&format!("{at} gradient"), a, b, 1e-7, 1e-5);
        let zeros = a.as_f32().unwrap().iter().filter(|&&v| v == 0.0).count();
        assert!(zeros >= n * m * 3 / 7, "{at}: sign(0) = 0 where the target equals the prediction ({zeros} zeros)");
    }
}

/// Shapes and dtypes that do not fit are refused while the graph is built, in one line that names the op.
#[test]
fn bad_inputs_are_refused_in_one_line() {
    let mut g = Graph::new();
    let f = g.input("f", DType::F32, [1, 2, 3, 4]).unwrap();
    let s5 = g.input("s5", DType::F32, [1, 2, 3, 5]).unwrap();
    let f0 = g.input("f0", DType::F32, [1, 2, 3, 0]).unwrap();
    let f3 = g.input("f3", DType::F32, [2, 3, 4]).unwrap();
    let pred = g.input("pred", DType::F32, [5, 8, 3]).unwrap();
    let targets = g.input("targets", DType::F32, [5, 2, 8, 3]).unwrap();
    let inst = g.input("instance", DType::U32, [5]).unwrap();
    let sym = g.input("symmetries", DType::U32, [2]).unwrap();
    let sym_i32 = g.input("sym_i32", DType::I32, [2]).unwrap();
    let no_sym = g.input("no_sym", DType::U32, [0]).unwrap();
    let inst4 = g.input("inst4", DType::U32, [4]).unwrap();
    let no_slots = g.input("no_slots", DType::F32, [5, 0, 8, 3]).unwrap();
    let pred2 = g.input("pred2", DType::F32, [5, 8, 2]).unwrap();
    let cases: Vec<(Result<ValueId, percept::Error>, &str)> = vec![
        (g.attentive_pool(f, s5), "scores"),
        (g.attentive_pool(f0, f0), "K = 0"),
        (g.attentive_pool(f3, f3), "[B, C, N, K]"),
        (g.symmetric_kp_loss(pred, targets, inst, sym_i32).map(|r| r.0), "symmetries"),
        (g.symmetric_kp_loss(pred, targets, inst, no_sym).map(|r| r.0), "at least one instance"),
        (g.symmetric_kp_loss(pred, targets, inst4, sym).map(|r| r.0), "instance"),
        (g.symmetric_kp_loss(pred, no_slots, inst, sym).map(|r| r.0), "S = 0"),
        (g.symmetric_kp_loss(pred2, targets, inst, sym).map(|r| r.0), "[N, M, 3]"),
        (g.symmetric_kp_loss(pred, pred, inst, sym).map(|r| r.0), "targets"),
    ];
    for (k, (r, want)) in cases.into_iter().enumerate() {
        let e = r.err().unwrap_or_else(|| panic!("case {k} was accepted")).to_string();
        assert!(e.contains(want) && !e.contains('\n'), "case {k}: {e}");
        assert!(e.contains("attentive_pool") || e.contains("symmetric_kp_loss"), "case {k}: {e}");
    }
}

/// The same inputs give the same bits run after run on the GPU: both ops and
/// their backward passes sum in fixed orders (the loss's points sorted by
/// instance, stable) and use no float atomics.
#[test]
fn both_ops_repeat_their_bits_on_the_gpu() {
    use percept::ops::symmetric_kp_loss::clear_problem;
    let Some(dev) = common::device() else { return };
    let mut g = Graph::new();
    let f = g.input("f", DType::F32, [1, 16, 300, 16]).unwrap();
    let s = g.input("s", DType::F32, [1, 16, 300, 16]).unwrap();
    let pooled = g.attentive_pool(f, s).unwrap();
    let (n, m, slots, sym) = (3000usize, 8usize, 16usize, [16u32, 1, 16, 4, 2, 16, 8, 1]);
    let pred = g.input("pred", DType::F32, [n, m, 3]).unwrap();
    let targets = g.input("targets", DType::F32, [n, slots, m, 3]).unwrap();
    let inst = g.input("instance", DType::U32, [n]).unwrap();
    let symmetries = g.input("symmetries", DType::U32, [sym.len()]).unwrap();
    let (loss, choice) = g.symmetric_kp_loss(pred, targets, inst, symmetries).unwrap();
    let a = g.reshape(pooled, &[-1]).unwrap();
    let a = g.sum(a, 0, false).unwrap();
    let b = g.sum(loss, 0, false).unwrap();
    let total = g.add(a, b).unwrap();
    let d = g.grad(total, &[f, s, pred]).unwrap();
    for (name, v) in [("pooled", pooled), ("loss", loss), ("choice", choice), ("df", d[0]), ("ds", d[1]), ("dp", d[2])]
    {
        g.output(name, v).unwrap();
    }
    let problem = clear_problem(n, m, slots, &sym, 5200);
    let (fv, sv) = (normal([1, 16, 300, 16], 5201), normal([1, 16, 300, 16], 5202));
    let names = ["pred", "targets", "instance", "symmetries"];
    let mut feed: Vec<(&str, &Tensor)> = names.iter().copied().zip(problem.iter()).collect();
    feed.extend([("f", &fv), ("s", &sv)]);
    let mut exe = GpuExecutor::new(dev, &Plan::new(&g).unwrap()).unwrap();
    let first = exe.run(&feed).unwrap();
    for _ in 0..3 {
        let again = exe.run(&feed).unwrap();
        for (name, t) in &first.0 {
            let u = again.get(name).unwrap();
            assert!(t.info() == u.info() && (0..t.numel()).all(|i| t.bits(i) == u.bits(i)), "{name} changed bits");
        }
    }
}
