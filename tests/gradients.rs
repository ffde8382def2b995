//! Gradient checks for every differentiable op, over its conformance samples:
//! the analytic gradient (the backward graph run by the CPU executor) against
//! central finite differences of the CPU reference, and the GPU's gradient
//! against the CPU's.

mod common;

use percept::ops::testdata::normal;
use percept::ops::{Op, OpRef, Sample};
use percept::{CpuExecutor, DType, Error, GpuExecutor, Graph, Plan, Tensor};
use std::collections::BTreeSet;

/// Float inputs an op deliberately gives no gradient: (op, input). The
/// mixture likelihood's data is discretised, so it is not differentiated;
/// box_decode's anchors are constants of the head; the symmetric keypoint
/// loss's targets are data.
const NOT_DIFFERENTIATED: &[(&str, usize)] =
    &[("logistic_mixture_nll", 1), ("box_decode", 0), ("symmetric_kp_loss", 1)];

fn suitable(s: &Sample) -> bool {
    let finite = s.inputs.iter().all(|t| t.to_f64_vec().iter().all(|v| v.is_finite()));
    let small = s.inputs.iter().all(|t| t.numel() <= 4000);
    let has_float = s.inputs.iter().any(|t| t.dtype() == DType::F32 && t.numel() > 0);
    !s.edge_case && finite && small && has_float && has_backward(s)
}

/// Whether the sample's op passes gradients back: the trait's default
/// `backward` refuses with `NotDifferentiable` and stop_gradient's returns no
/// gradient at all, so probing it on the sample's shapes tells, and no hand
/// list can fall behind the ops. The outputs stand in for their own upstream
/// gradients (only the shapes matter to the probe); a backward that fails the
/// probe for another reason counts as differentiable, so the check runs and
/// reports it.
fn has_backward(s: &Sample) -> bool {
    let mut g = Graph::new();
    let Ok(ins) = (s.inputs.iter().enumerate())
        .map(|(i, t)| g.input(&format!("in{i}"), t.dtype(), t.shape().clone()))
        .collect::<Result<Vec<_>, _>>()
    else {
        return false;
    };
    let Ok(outs) = g.apply(s.op.clone(), &ins) else { return false };
    let d: Vec<_> = outs.iter().map(|&o| Some(o)).collect();
    match s.op.backward(&mut g, &ins, &outs, &d) {
        Err(Error::NotDifferentiable(_)) => false,
        Ok(grads) => grads.iter().any(Option::is_some),
        Err(_) => true,
    }
}

/// Inputs an op updates in place (batch norm's running statistics): state
/// values, not differentiated.
fn state_inputs(op: &OpRef) -> Vec<usize> {
    op.inplace().into_iter().map(|(_, i)| i).collect()
}

/// The outputs the loss sees: every float output, or only the first for ops
/// with in-place outputs (their other outputs are statistics, not differentiable).
fn loss_outputs(op: &dyn Op, outs: usize) -> usize {
    if op.inplace().is_empty() { outs } else { 1 }
}

/// loss = sum_o sum(out_o * proj_o) over the float outputs; returns the graph
/// and the gradient value ids of the float inputs (None when the op has no backward).
fn build(op: &OpRef, inputs: &[Tensor], projections: &[Tensor]) -> Result<(Graph, Vec<usize>), Error> {
    let mut g = Graph::new();
    let states = state_inputs(op);
    let ins: Vec<_> = inputs
        .iter()
        .enumerate()
        .map(|(i, t)| {
            let name = format!("in{i}");
            if states.contains(&i) {
                g.state(&name, t.dtype(), t.shape().clone())
            } else {
                g.input(&name, t.dtype(), t.shape().clone())
            }
        })
        .collect::<Result<_, _>>()?;
    let outs = g.apply(op.clone(), &ins)?;
    let n_loss = loss_outputs(op.as_ref(), outs.len());
    let mut loss = g.scalar(0.0)?;
    let mut k = 0;
    for o in outs.into_iter().take(n_loss) {
        if g.dtype(o) != DType::F32 {
            continue;
        }
        let p = g.input(&format!("proj{k}"), DType::F32, projections[k].shape().clone())?;
        let t = g.mul(o, p)?;
        let n = g.shape(t).numel() as i64;
        let t = g.reshape(t, &[n])?;
        let t = g.sum(t, 0, false)?;
        loss = g.add(loss, t)?;
        k += 1;
    }
    let float_inputs: Vec<usize> = (0..inputs.len())
        .filter(|&i| {
            inputs[i].dtype() == DType::F32 && !states.contains(&i) && !NOT_DIFFERENTIATED.contains(&(op.name(), i))
        })
        .collect();
    let wrt: Vec<_> = float_inputs.iter().map(|&i| ins[i]).collect();
    let grads = g.grad(loss, &wrt)?;
    g.output("loss", loss)?;
    for (i, d) in float_inputs.iter().zip(grads) {
        g.output(&format!("d{i}"), d)?;
    }
    Ok((g, float_inputs))
}

fn projections(op: &dyn Op, inputs: &[Tensor], seed: u64) -> Vec<Tensor> {
    let infos: Vec<_> = inputs.iter().map(|t| t.info()).collect();
    let outs = op.infer(&infos).unwrap();
    let n = loss_outputs(op, outs.len());
    outs.iter()
        .take(n)
        .filter(|o| o.dtype == DType::F32)
        .enumerate()
        .map(|(k, o)| normal(o.shape.clone(), seed + k as u64))
        .collect()
}

/// The loss of the CPU reference at the given inputs, in f64.
fn loss_at(op: &dyn Op, inputs: &[Tensor], proj: &[Tensor]) -> f64 {
    let refs: Vec<&Tensor> = inputs.iter().collect();
    let outs = op.cpu(&refs).unwrap();
    let n = loss_outputs(op, outs.len());
    outs.iter()
        .take(n)
        .filter(|o| o.dtype() == DType::F32)
        .zip(proj)
        .map(|(o, p)| o.to_f64_vec().iter().zip(p.to_f64_vec()).map(|(a, b)| a * b).sum::<f64>())
        .sum()
}

fn feed<'a>(inputs: &'a [Tensor], proj: &'a [Tensor], names: &'a [String]) -> Vec<(&'a str, &'a Tensor)> {
    names.iter().map(|n| n.as_str()).zip(inputs.iter().chain(proj.iter())).collect()
}

#[test]
fn gradients_match_finite_differences_and_gpu_matches_cpu() {
    let dev = common::device();
    let mut checked = BTreeSet::new();
    let mut failures = Vec::new();
    for (si, s) in percept::ops::samples().into_iter().filter(suitable).enumerate() {
        let proj = projections(s.op.as_ref(), &s.inputs, 9000 + si as u64);
        let (g, float_inputs) = build(&s.op, &s.inputs, &proj).unwrap_or_else(|e| panic!("{}: {e}", s.name));
        let plan = Plan::new(&g).unwrap();
        let names: Vec<String> =
            (0..s.inputs.len()).map(|i| format!("in{i}")).chain((0..proj.len()).map(|k| format!("proj{k}"))).collect();
        let states = state_inputs(&s.op);
        let mut cpu_exe = CpuExecutor::new(&plan);
        for &i in &states {
            cpu_exe.set_state(&names[i], &s.inputs[i]).unwrap();
        }
        let full = feed(&s.inputs, &proj, &names);
        let feed_now: Vec<(&str, &Tensor)> =
            full.iter().enumerate().filter(|(i, _)| !states.contains(i)).map(|(_, f)| *f).collect();
        let cpu = cpu_exe.run(&feed_now).unwrap();
        checked.insert(s.op.name());
        // Central differences at up to 10 elements of every float input.
        for &i in &float_inputs {
            let analytic = cpu.get(&format!("d{i}")).unwrap().as_f32().unwrap().to_vec();
            let n = s.inputs[i].numel();
            for e in (0..n).step_by((n / 10).max(1)) {
                let x = s.inputs[i].as_f32().unwrap()[e];
                let h = 1e-3 * x.abs().max(1.0);
                let at = |delta: f32| {
                    let mut ins = s.inputs.clone();
                    let mut v = ins[i].as_f32().unwrap().to_vec();
                    v[e] = x + delta;
                    ins[i] = Tensor::from_f32(ins[i].shape().clone(), v).unwrap();
                    loss_at(s.op.as_ref(), &ins, &proj)
                };
                let fd = (at(h) - at(-h)) / (2.0 * h as f64);
                let an = analytic[e] as f64;
                if (fd - an).abs() > 1e-2 + 2e-2 * an.abs() {
                    failures
                        .push(format!("{} input {i} element {e}: analytic {an:.6}, finite difference {fd:.6}", s.name));
                }
            }
        }
        // The GPU runs the same gradient graph.
        if let Some(dev) = &dev {
            let mut gpu_exe = GpuExecutor::new(dev.clone(), &plan).unwrap();
            for &i in &states {
                gpu_exe.set_state(&names[i], &s.inputs[i]).unwrap();
            }
            let gpu = gpu_exe.run(&feed_now).unwrap();
            for &i in &float_inputs {
                let (a, b) = (
                    gpu.get(&format!("d{i}")).unwrap().as_f32().unwrap(),
                    cpu.get(&format!("d{i}")).unwrap().as_f32().unwrap(),
                );
                let worst =
                    a.iter().zip(b).map(|(x, y)| ((x - y).abs() - 1e-4 - 1e-3 * y.abs()).max(0.0)).fold(0f32, f32::max);
                if worst > 0.0 {
                    failures.push(format!(
                        "{} input {i}: GPU gradient differs from CPU by {worst:e} beyond tolerance",
                        s.name
                    ));
                }
            }
        }
    }
    assert!(failures.is_empty(), "{} gradient failures:\n{}", failures.len(), failures.join("\n"));
    // Every op with a backward has a sample the check could use.
    let differentiable: BTreeSet<&str> =
        percept::ops::samples().iter().filter(|s| has_backward(s)).map(|s| s.op.name()).collect();
    let missing: Vec<&&str> = differentiable.iter().filter(|op| !checked.contains(**op)).collect();
    assert!(missing.is_empty(), "no gradient check ran for {missing:?}");
    assert!(differentiable.len() >= 50, "only {} differentiable ops found: the probe is broken", differentiable.len());
    eprintln!("gradient checks ran for {} ops: {checked:?}", checked.len());
}

#[test]
fn non_differentiable_paths_are_refused_clearly() {
    let mut g = Graph::new();
    let x = g.input("x", DType::F32, [3, 4]).unwrap();
    let i = g.argmax(x, 1, false).unwrap();
    let f = g.cast(i, DType::F32).unwrap();
    let l = g.sum(f, 0, false).unwrap();
    // argmax's output is an integer: the path from x to the loss carries no gradient, so x gets zeros.
    let d = g.grad(l, &[x]).unwrap();
    assert_eq!(g.shape(d[0]).dims(), &[3, 4]);
    // A loss that is not a scalar is refused.
    let y = g.exp(x).unwrap();
    assert!(g.grad(y, &[x]).unwrap_err().to_string().contains("single f32"));
}

#[test]
fn shared_values_accumulate_and_broadcasts_reduce() {
    // loss = sum(x * x + b) with x [2, 3], b [3]: dx = 2x, db = 2 (broadcast over 2 rows).
    let mut g = Graph::new();
    let x = g.input("x", DType::F32, [2, 3]).unwrap();
    let b = g.input("b", DType::F32, [3]).unwrap();
    let xx = g.mul(x, x).unwrap();
    let y = g.add(xx, b).unwrap();
    let y = g.reshape(y, &[6]).unwrap();
    let l = g.sum(y, 0, false).unwrap();
    let d = g.grad(l, &[x, b]).unwrap();
    g.output("dx", d[0]).unwrap();
    g.output("db", d[1]).unwrap();
    let plan = Plan::new(&g).unwrap();
    let xv = Tensor::from_f32([2, 3], vec![1.0, -2.0, 3.0, 0.5, 0.0, -1.0]).unwrap();
    let bv = Tensor::from_f32([3], vec![9.0, 9.0, 9.0]).unwrap();
    let out = CpuExecutor::new(&plan).run(&[("x", &xv), ("b", &bv)]).unwrap();
    assert_eq!(out.get("dx").unwrap().as_f32().unwrap(), &[2.0, -4.0, 6.0, 1.0, 0.0, -2.0]);
    assert_eq!(out.get("db").unwrap().as_f32().unwrap(), &[2.0, 2.0, 2.0]);
    if let Some(dev) = common::device() {
        let gpu = GpuExecutor::new(dev, &plan).unwrap().run(&[("x", &xv), ("b", &bv)]).unwrap();
        assert_eq!(gpu.get("dx").unwrap(), out.get("dx").unwrap());
        assert_eq!(gpu.get("db").unwrap(), out.get("db").unwrap());
    }
}
