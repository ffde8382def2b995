//! Pinned behaviours of the VAE ops (src/ops/vae.rs) and stop_gradient, on
//! the CPU reference and the GPU: values written out from the formulas.

mod common;

use percept::conformance::sample_graph;
use percept::ops::random::{Distribution, RandomFill};
use percept::ops::vae::{BernoulliNll, GaussianKl, GaussianSample, LogisticMixtureNll};
use percept::ops::{OpRef, Sample, Tol};
use percept::{CpuExecutor, DType, GpuExecutor, Graph, Plan, Shape, Tensor};
use std::sync::Arc;

fn run(op: OpRef, inputs: Vec<Tensor>) -> Vec<Tensor> {
    let s = Sample { name: "golden".into(), op, inputs, tol: Tol::EXACT, edge_case: false };
    let plan = Plan::new(&sample_graph(&s).unwrap()).unwrap();
    let names: Vec<String> = (0..s.inputs.len()).map(|i| format!("in{i}")).collect();
    let feed: Vec<(&str, &Tensor)> = names.iter().map(|n| n.as_str()).zip(s.inputs.iter()).collect();
    let mut out = vec![CpuExecutor::new(&plan).run(&feed).unwrap().into_tensors().remove(0)];
    if let Some(dev) = common::device() {
        out.push(GpuExecutor::new(dev, &plan).unwrap().run(&feed).unwrap().into_tensors().remove(0));
    }
    out
}

fn f32s(v: &[f32]) -> Tensor {
    Tensor::from_f32([v.len()], v.to_vec()).unwrap()
}

fn assert_close(op: OpRef, inputs: Vec<Tensor>, want: &[f64], tol: f64) {
    let name = op.name();
    for (k, t) in run(op, inputs).iter().enumerate() {
        let got = t.as_f32().unwrap();
        assert_eq!(got.len(), want.len());
        for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
            assert!(
                (g as f64 - w).abs() <= tol * (1.0 + w.abs()),
                "{name} ({}) element {i}: got {g}, want {w}",
                ["cpu", "gpu"][k]
            );
        }
    }
}

#[test]
fn gaussian_kl_is_zero_for_equal_gaussians_and_matches_the_formula() {
    // KL(N(1, e^0.5^2) || N(-1, e^-0.3^2)) = lp - lq + (sq^2 + d^2) / (2 sp^2) - 1/2
    let (mq, lq, mp, lp) = (1.0f64, 0.5f64, -1.0f64, -0.3f64);
    let kl = lp - lq + ((2.0 * lq).exp() + (mq - mp).powi(2)) / (2.0 * (2.0 * lp).exp()) - 0.5;
    assert_close(
        Arc::new(GaussianKl),
        vec![f32s(&[0.3, 1.0, 0.0]), f32s(&[-2.0, 0.5, 0.0]), f32s(&[0.3, -1.0, 0.0]), f32s(&[-2.0, -0.3, 0.0])],
        &[0.0, kl, 0.0],
        1e-6,
    );
}

#[test]
fn bernoulli_nll_is_stable_at_saturated_logits() {
    // softplus(l) - x l: ln 2 at l = 0; -l x at very negative l is 100 x; 0 when the label agrees.
    assert_close(
        Arc::new(BernoulliNll),
        vec![f32s(&[0.0, 0.0, -100.0, 100.0, 100.0, -100.0]), f32s(&[0.0, 1.0, 1.0, 1.0, 0.0, 0.0])],
        &[std::f64::consts::LN_2, std::f64::consts::LN_2, 100.0, 0.0, 100.0, 0.0],
        1e-6,
    );
}

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

#[test]
fn logistic_mixture_of_one_component_is_the_bin_mass() {
    // One logistic (mean 0.1, log scale -1) on [-1, 1] data with 256 bins: the
    // bin mass sigmoid((x + 1/255) / s) - sigmoid((x - 1/255) / s), and the
    // open-ended edge bins at 0 and 255.
    let (mu, ls) = (0.1f64, -1.0f64);
    let s = ls.exp();
    let xs = [0.0f64, 0.5, 128.0 / 255.0, 1.0];
    let want: Vec<f64> = xs
        .iter()
        .map(|&x| {
            let c = 2.0 * x - 1.0 - mu;
            let (hi, lo) = (sigmoid((c + 1.0 / 255.0) / s), sigmoid((c - 1.0 / 255.0) / s));
            -(if x == 0.0 {
                hi
            } else if x == 1.0 {
                1.0 - lo
            } else {
                hi - lo
            })
            .ln()
        })
        .collect();
    let n = xs.len();
    // params [1, 3, 1, n]: logit, mean, log scale
    let mut par = vec![0.0f32; n];
    par.extend(std::iter::repeat_n(mu as f32, n));
    par.extend(std::iter::repeat_n(ls as f32, n));
    let params = Tensor::from_f32([1, 3, 1, n], par).unwrap();
    let x = Tensor::from_f32([1, 1, 1, n], xs.iter().map(|&v| v as f32).collect()).unwrap();
    assert_close(Arc::new(LogisticMixtureNll { mixtures: 1, bins: 256 }), vec![params, x], &want, 2e-5);
}

#[test]
fn logistic_mixture_weights_components_by_softmax() {
    // Two identical components with different logits give the same likelihood as one.
    let n = 3;
    let one: Vec<f32> = [vec![0.0; n], vec![0.2; n], vec![-2.0; n]].concat();
    let two: Vec<f32> =
        [vec![1.5; n], vec![-0.7; n], vec![0.2; n], vec![0.2; n], vec![-2.0; n], vec![-2.0; n]].concat();
    let x = Tensor::from_f32([1, 1, 1, n], vec![0.2, 0.6, 0.61]).unwrap();
    let a = run(
        Arc::new(LogisticMixtureNll { mixtures: 1, bins: 256 }),
        vec![Tensor::from_f32([1, 3, 1, n], one).unwrap(), x.clone()],
    );
    let b = run(
        Arc::new(LogisticMixtureNll { mixtures: 2, bins: 256 }),
        vec![Tensor::from_f32([1, 6, 1, n], two).unwrap(), x],
    );
    for (ta, tb) in a.iter().zip(&b) {
        for (p, q) in ta.as_f32().unwrap().iter().zip(tb.as_f32().unwrap()) {
            assert!((p - q).abs() < 1e-5, "{p} vs {q}");
        }
    }
}

#[test]
fn gaussian_sample_noise_is_random_normal_bit_for_bit() {
    // With mu = 0 and log sigma = 0, z is the Philox normal stream itself.
    let n = 37;
    let (seed, stream, offset) = (77u64, 3u32, 5u64);
    let z = run(
        Arc::new(GaussianSample { seed, stream }),
        vec![
            Tensor::from_f32([n], vec![0.0; n]).unwrap(),
            Tensor::from_f32([n], vec![0.0; n]).unwrap(),
            Tensor::from_u32([2], vec![offset as u32, 0]).unwrap(),
        ],
    );
    let eps =
        RandomFill { dist: Distribution::Normal { mean: 0.0, std: 1.0 }, shape: Shape::new([n]), seed, stream, offset };
    let want = percept::ops::Op::cpu(&eps, &[]).unwrap().remove(0);
    for t in &z {
        let got: Vec<u32> = t.as_f32().unwrap().iter().map(|v| v.to_bits()).collect();
        let exp: Vec<u32> = want.as_f32().unwrap().iter().map(|v| v.to_bits()).collect();
        assert_eq!(got, exp);
    }
}

#[test]
fn stop_gradient_passes_values_and_blocks_gradients() {
    let mut g = Graph::new();
    let x = g.input("x", DType::F32, [3]).unwrap();
    let s = g.stop_gradient(x).unwrap();
    let y = g.mul(s, x).unwrap(); // d/dx (stop(x) * x) = stop(x) = x
    let l = g.sum_all(y).unwrap();
    let d = g.grad(l, &[x]).unwrap()[0];
    g.output("s", s).unwrap();
    g.output("d", d).unwrap();
    let plan = Plan::new(&g).unwrap();
    let xv = f32s(&[1.0, -2.0, 3.5]);
    let mut outs = vec![CpuExecutor::new(&plan).run(&[("x", &xv)]).unwrap()];
    if let Some(dev) = common::device() {
        outs.push(GpuExecutor::new(dev, &plan).unwrap().run(&[("x", &xv)]).unwrap());
    }
    for o in outs {
        assert_eq!(o.get("s").unwrap().as_f32().unwrap(), xv.as_f32().unwrap());
        assert_eq!(o.get("d").unwrap().as_f32().unwrap(), xv.as_f32().unwrap());
    }
}
