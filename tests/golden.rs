//! Golden tests of the pinned reference behaviours (DESIGN.md): each case has
//! its expected values written out, and both the CPU reference and the GPU
//! kernel (when an adapter is present) must produce exactly them.

mod common;

use half::f16;
use percept::conformance::sample_graph;
use percept::ops::elementwise::{Binary, BinaryOp, Cast, Unary, UnaryOp};
use percept::ops::gather::{Gather, Scatter};
use percept::ops::layout::Slice;
use percept::ops::reduce::{Reduce, ReduceOp};
use percept::ops::softmax::Softmax;
use percept::ops::{OpRef, Sample, Tol};
use percept::{CpuExecutor, DType, GpuExecutor, Plan, Tensor};
use std::sync::Arc;

/// Runs `op` on the CPU and (if present) the GPU; returns every result.
fn run(op: OpRef, inputs: Vec<Tensor>) -> Vec<Tensor> {
    run_outputs(op, inputs).into_iter().map(|mut o| o.remove(0)).collect()
}

/// `run` keeping every output: per executor (CPU, then GPU if present), the op's outputs.
fn run_outputs(op: OpRef, inputs: Vec<Tensor>) -> Vec<Vec<Tensor>> {
    let s = Sample { name: "golden".into(), op, inputs, tol: Tol::EXACT, edge_case: false };
    let plan = Plan::new(&sample_graph(&s).unwrap()).unwrap();
    let names: Vec<String> = (0..s.inputs.len()).map(|i| format!("in{i}")).collect();
    let feed: Vec<(&str, &Tensor)> = names.iter().map(|n| n.as_str()).zip(s.inputs.iter()).collect();
    let mut out = vec![CpuExecutor::new(&plan).run(&feed).unwrap().into_tensors()];
    if let Some(dev) = common::device() {
        out.push(GpuExecutor::new(dev, &plan).unwrap().run(&feed).unwrap().into_tensors());
    }
    out
}

fn f32s(v: &[f32]) -> Tensor {
    Tensor::from_f32([v.len()], v.to_vec()).unwrap()
}

fn assert_f32(op: OpRef, inputs: Vec<Tensor>, want: &[f32]) {
    let name = op.name();
    for (k, t) in run(op, inputs).iter().enumerate() {
        let got = t.as_f32().unwrap();
        for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
            let same = (g.is_nan() && w.is_nan()) || g.to_bits() == w.to_bits();
            assert!(same, "{name} ({}) element {i}: got {g:?}, want {w:?}", ["cpu", "gpu"][k]);
        }
    }
}

#[test]
fn max_min_propagate_nan_and_keep_a_on_ties() {
    let a = f32s(&[f32::NAN, 1.0, -0.0, 0.0, 2.0]);
    let b = f32s(&[1.0, f32::NAN, 0.0, -0.0, 3.0]);
    assert_f32(
        Arc::new(Binary { op: BinaryOp::Max }),
        vec![a.clone(), b.clone()],
        &[f32::NAN, f32::NAN, -0.0, 0.0, 3.0],
    );
    assert_f32(Arc::new(Binary { op: BinaryOp::Min }), vec![a, b], &[f32::NAN, f32::NAN, -0.0, 0.0, 2.0]);
}

#[test]
fn unary_edge_values() {
    let x = f32s(&[f32::NAN, -1.0, 0.0, -0.0, 1000.0, -1000.0]);
    assert_f32(Arc::new(Unary { op: UnaryOp::Relu }), vec![x.clone()], &[f32::NAN, 0.0, 0.0, -0.0, 1000.0, 0.0]);
    // tanh saturates exactly and keeps the sign of zero (other values are within tolerance, not pinned).
    assert_f32(
        Arc::new(Unary { op: UnaryOp::Tanh }),
        vec![f32s(&[f32::NAN, 0.0, -0.0, 1000.0, -1000.0])],
        &[f32::NAN, 0.0, -0.0, 1.0, -1.0],
    );
    assert_f32(Arc::new(Unary { op: UnaryOp::Sigmoid }), vec![f32s(&[1000.0, -1000.0, 0.0])], &[1.0, 0.0, 0.5]);
    assert_f32(
        Arc::new(Unary { op: UnaryOp::Softplus }),
        vec![f32s(&[1000.0, -1000.0, f32::NAN])],
        &[1000.0, 0.0, f32::NAN],
    );
}

#[test]
fn integer_arithmetic_wraps_and_division_by_zero_returns_the_dividend() {
    let a = Tensor::from_i32([4], vec![7, i32::MIN, i32::MAX, -9]).unwrap();
    let b = Tensor::from_i32([4], vec![0, -1, 1, 2]).unwrap();
    for t in run(Arc::new(Binary { op: BinaryOp::Div }), vec![a.clone(), b.clone()]) {
        assert_eq!(t.as_i32().unwrap(), &[7, i32::MIN, i32::MAX, -4]);
    }
    for t in run(Arc::new(Binary { op: BinaryOp::Add }), vec![a, b]) {
        assert_eq!(t.as_i32().unwrap(), &[7, i32::MAX, i32::MIN, -7]);
    }
    let u = Tensor::from_u32([2], vec![5, 0]).unwrap();
    let z = Tensor::from_u32([2], vec![0, 1]).unwrap();
    for t in run(Arc::new(Binary { op: BinaryOp::Sub }), vec![z.clone(), u.clone()]) {
        assert_eq!(t.as_u32().unwrap(), &[u32::MAX - 4, 1]);
    }
    for t in run(Arc::new(Binary { op: BinaryOp::Div }), vec![u, z]) {
        assert_eq!(t.as_u32().unwrap(), &[5, 0]);
    }
}

#[test]
fn casts_truncate_saturate_and_round_to_nearest_even() {
    let x = f32s(&[2.9, -2.9, 1e10, -1e10, f32::NAN, f32::INFINITY, -0.5]);
    for t in run(Arc::new(Cast { to: DType::I32 }), vec![x.clone()]) {
        assert_eq!(t.as_i32().unwrap(), &[2, -2, i32::MAX, i32::MIN, 0, i32::MAX, 0]);
    }
    for t in run(Arc::new(Cast { to: DType::U32 }), vec![x]) {
        assert_eq!(t.as_u32().unwrap(), &[2, 0, u32::MAX, 0, 0, u32::MAX, 0]);
    }
    for t in run(Arc::new(Cast { to: DType::U32 }), vec![Tensor::from_i32([2], vec![-1, 5]).unwrap()]) {
        assert_eq!(t.as_u32().unwrap(), &[u32::MAX, 5], "i32 -> u32 keeps the bits");
    }
    // f32 -> f16: ties to even (2049 -> 2048, 2051 -> 2052), overflow -> inf, subnormals kept.
    let x = f32s(&[2049.0, 2051.0, 65520.0, 1e-7, -6e-8, 1.0 / 3.0]);
    let want: Vec<u16> = [2048.0f32, 2052.0, f32::INFINITY, 1e-7, -6e-8, 1.0 / 3.0]
        .iter()
        .map(|&v| f16::from_f32(v).to_bits())
        .collect();
    for t in run(Arc::new(Cast { to: DType::F16 }), vec![x]) {
        let got: Vec<u16> = t.as_f16().unwrap().iter().map(|h| h.to_bits()).collect();
        assert_eq!(got, want);
    }
}

#[test]
fn f16_conversion_matches_the_half_crate_everywhere() {
    // Every f16 value round-trips, and a sweep of f32 values rounds as `half` does.
    let all: Vec<f16> = (0..=u16::MAX).map(f16::from_bits).filter(|h| !h.is_nan()).collect();
    let n = all.len();
    let as_f32 = run(Arc::new(Cast { to: DType::F32 }), vec![Tensor::from_f16([n], all.clone()).unwrap()]);
    for t in &as_f32 {
        assert!(t.as_f32().unwrap().iter().zip(&all).all(|(a, h)| a.to_bits() == h.to_f32().to_bits()));
    }
    let sweep: Vec<f32> =
        (0..100_000u32).map(|i| f32::from_bits(0x3380_0000u32.wrapping_add(i.wrapping_mul(40_503)))).collect();
    for t in run(Arc::new(Cast { to: DType::F16 }), vec![f32s(&sweep)]) {
        for (h, x) in t.as_f16().unwrap().iter().zip(&sweep) {
            assert_eq!(h.to_bits(), f16::from_f32(*x).to_bits(), "{x:e}");
        }
    }
}

#[test]
fn argmax_takes_the_first_extreme_and_nan_wins() {
    let x = Tensor::from_f32([3, 4], vec![1.0, 3.0, 3.0, 0.0, 2.0, f32::NAN, 5.0, f32::NAN, -1.0, -1.0, -1.0, -1.0])
        .unwrap();
    for t in run(Arc::new(Reduce { op: ReduceOp::ArgMax, axis: 1, keepdims: false }), vec![x.clone()]) {
        assert_eq!(t.as_u32().unwrap(), &[1, 1, 0]);
    }
    for t in run(Arc::new(Reduce { op: ReduceOp::ArgMin, axis: 1, keepdims: false }), vec![x.clone()]) {
        assert_eq!(t.as_u32().unwrap(), &[3, 1, 0]);
    }
    for t in run(Arc::new(Reduce { op: ReduceOp::Max, axis: 1, keepdims: true }), vec![x]) {
        assert_eq!(t.dims(), &[3, 1]);
        let v = t.as_f32().unwrap();
        assert!(v[0] == 3.0 && v[1].is_nan() && v[2] == -1.0);
    }
    // Mean of an empty axis is NaN, sum is 0.
    let e = Tensor::zeros(DType::F32, [2, 0]);
    for t in run(Arc::new(Reduce { op: ReduceOp::Sum, axis: 1, keepdims: false }), vec![e.clone()]) {
        assert_eq!(t.as_f32().unwrap(), &[0.0, 0.0]);
    }
    for t in run(Arc::new(Reduce { op: ReduceOp::Mean, axis: 1, keepdims: false }), vec![e]) {
        assert!(t.as_f32().unwrap().iter().all(|v| v.is_nan()));
    }
}

#[test]
fn softmax_of_an_all_minus_infinity_row_is_nan() {
    let x = Tensor::from_f32([2, 2], vec![f32::NEG_INFINITY, f32::NEG_INFINITY, 0.0, f32::NEG_INFINITY]).unwrap();
    for t in run(Arc::new(Softmax { axis: 1, log: false }), vec![x.clone()]) {
        let v = t.as_f32().unwrap();
        assert!(v[0].is_nan() && v[1].is_nan() && v[2] == 1.0 && v[3] == 0.0, "{v:?}");
    }
    for t in run(Arc::new(Softmax { axis: 1, log: true }), vec![x]) {
        let v = t.as_f32().unwrap();
        assert!(v[2] == 0.0 && v[3] == f32::NEG_INFINITY, "{v:?}");
    }
}

#[test]
fn slices_follow_python_rules() {
    let x = Tensor::from_i32([6], (0..6).collect()).unwrap();
    let cases: [(i64, i64, i64, &[i32]); 5] = [
        (1, 4, 1, &[1, 2, 3]),
        (-2, 100, 1, &[4, 5]),
        (5, -100, -2, &[5, 3, 1]),
        (4, 4, 1, &[]),
        (-100, 2, 1, &[0, 1]),
    ];
    for (start, end, step, want) in cases {
        let op = Slice { starts: vec![start], ends: vec![end], axes: vec![0], steps: vec![step] };
        for t in run(Arc::new(op), vec![x.clone()]) {
            assert_eq!(t.as_i32().unwrap(), want, "[{start}:{end}:{step}]");
        }
    }
}

#[test]
fn gather_reads_zero_out_of_range_and_scatter_lets_the_last_index_win() {
    let data = f32s(&[10.0, 20.0, 30.0]);
    let idx = Tensor::from_i32([5], vec![2, -1, 3, -4, 0]).unwrap();
    assert_f32(Arc::new(Gather { axis: 0 }), vec![data.clone(), idx], &[30.0, 30.0, 0.0, 0.0, 10.0]);
    let idx = Tensor::from_u32([4], vec![1, 1, 7, 0]).unwrap();
    let upd = f32s(&[1.0, 2.0, 3.0, 4.0]);
    assert_f32(
        Arc::new(Scatter { axis: 0, add: false }),
        vec![data.clone(), idx.clone(), upd.clone()],
        &[4.0, 2.0, 30.0],
    );
    assert_f32(Arc::new(Scatter { axis: 0, add: true }), vec![data, idx, upd], &[14.0, 23.0, 30.0]);
}

#[test]
fn upsampling_matches_pytorch_values() {
    use percept::ops::resample::{Target, Upsample2d};
    let x = Tensor::from_f32([1, 1, 2, 2], vec![0.0, 1.0, 2.0, 3.0]).unwrap();
    // torch.nn.functional.interpolate(torch.arange(4.).view(1, 1, 2, 2), scale_factor=2, mode=...)
    let bilinear = [0.0, 0.25, 0.75, 1.0, 0.5, 0.75, 1.25, 1.5, 1.5, 1.75, 2.25, 2.5, 2.0, 2.25, 2.75, 3.0];
    let aligned = [
        0.0,
        1.0 / 3.0,
        2.0 / 3.0,
        1.0,
        2.0 / 3.0,
        1.0,
        4.0 / 3.0,
        5.0 / 3.0,
        4.0 / 3.0,
        5.0 / 3.0,
        2.0,
        7.0 / 3.0,
        2.0,
        7.0 / 3.0,
        8.0 / 3.0,
        3.0,
    ];
    let nearest = [0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0, 1.0, 2.0, 2.0, 3.0, 3.0, 2.0, 2.0, 3.0, 3.0];
    for (up, want) in [
        (Upsample2d { target: Target::Scale([2.0, 2.0]), bilinear: true, align_corners: false }, &bilinear),
        (Upsample2d { target: Target::Size([4, 4]), bilinear: true, align_corners: true }, &aligned),
        (Upsample2d { target: Target::Scale([2.0, 2.0]), bilinear: false, align_corners: false }, &nearest),
    ] {
        for t in run(Arc::new(up), vec![x.clone()]) {
            for (a, b) in t.as_f32().unwrap().iter().zip(want.iter()) {
                assert!((a - b).abs() < 1e-6, "{up:?}: {:?}", t.as_f32().unwrap());
            }
        }
    }
}

#[test]
fn max_pool_takes_the_first_maximum_and_its_index() {
    use percept::ops::pool::{MaxPool2d, PoolGeom};
    let x = Tensor::from_f32([1, 1, 2, 4], vec![5.0, 5.0, 1.0, f32::NAN, 2.0, 5.0, f32::NAN, 3.0]).unwrap();
    let op: OpRef = Arc::new(MaxPool2d { geom: PoolGeom::square(2) });
    let s = Sample { name: "golden".into(), op, inputs: vec![x], tol: Tol::EXACT, edge_case: false };
    let plan = Plan::new(&sample_graph(&s).unwrap()).unwrap();
    let feed = [("in0", &s.inputs[0])];
    let mut results = vec![CpuExecutor::new(&plan).run(&feed).unwrap()];
    if let Some(dev) = common::device() {
        results.push(GpuExecutor::new(dev, &plan).unwrap().run(&feed).unwrap());
    }
    for out in results {
        let y = out.get("out0").unwrap().as_f32().unwrap().to_vec();
        assert!(y[0] == 5.0 && y[1].is_nan(), "{y:?}");
        // The first 5 (index 0), and the first NaN (index 3) of the second window.
        assert_eq!(out.get("out1").unwrap().as_u32().unwrap(), &[0, 3]);
    }
}

/// A product whose K is longer than one invocation may loop on llvmpipe
/// (65535 iterations in all) sums every step: split-K dispatches. Before the
/// split a [2, 81920] @ [81920, 3] product of ones gave 65534 on the GPU.
#[test]
fn matmul_with_a_long_inner_dim_sums_every_step() {
    use percept::ops::matmul::Matmul;
    for (k, tb) in [(81920usize, false), (131072, true), (70001, false)] {
        let a = Tensor::from_f32([2, k], vec![1.0; 2 * k]).unwrap();
        let b = Tensor::from_f32(if tb { [3, k] } else { [k, 3] }, vec![1.0; 3 * k]).unwrap();
        assert_f32(Arc::new(Matmul { transpose_a: false, transpose_b: tb, plain: false }), vec![a, b], &[k as f32; 6]);
    }
}

/// The ops that run a matmul inside (linear, 1x1 conv2d, 1x1
/// conv_transpose2d) size its split-K scratch too: a K over 32768 sums
/// every step there as well.
#[test]
fn long_inner_dims_inside_linear_and_pointwise_convs_sum_every_step() {
    use percept::ops::conv::{Conv2d, ConvGeom, ConvTranspose2d};
    use percept::ops::linear::Linear;
    let k = 33_000usize;
    let ones = |shape: &[usize]| Tensor::from_f32(shape.to_vec(), vec![1.0; shape.iter().product()]).unwrap();
    assert_f32(Arc::new(Linear), vec![ones(&[2, k]), ones(&[3, k])], &[k as f32; 6]);
    let conv = Conv2d { geom: ConvGeom::default(), force: None };
    assert_f32(Arc::new(conv), vec![ones(&[1, k, 1, 2]), ones(&[2, k, 1, 1])], &[k as f32; 4]);
    let bias = Tensor::from_f32([2], vec![0.5, 0.5]).unwrap();
    let up = ConvTranspose2d { geom: ConvGeom::default(), output_padding: [0, 0] };
    assert_f32(Arc::new(up), vec![ones(&[1, k, 1, 2]), ones(&[k, 2, 1, 1]), bias], &[k as f32 + 0.5; 4]);
}

/// A pointwise conv2d's weight gradient runs as a matmul on the GPU (then a
/// sum over images): with small integers every partial sum is exact, so it
/// must give the CPU reference's bits, for one image and for several, with
/// and without the bias output.
#[test]
fn pointwise_weight_gradient_by_matmul_matches_the_reference() {
    use percept::ops::conv::{Conv2dWeightGrad, ConvGeom};
    let ints = |shape: &[usize], salt: usize| {
        let n: usize = shape.iter().product();
        Tensor::from_f32(shape.to_vec(), (0..n).map(|i| ((i * 7 + salt * 3) % 5) as f32 - 2.0).collect()).unwrap()
    };
    for (n, c, o, h, w, bias) in
        [(1usize, 5usize, 3usize, 70usize, 1usize, false), (2, 4, 6, 3, 5, true), (3, 1, 2, 9, 9, true)]
    {
        let x = ints(&[n, c, h, w], 1);
        let dy = ints(&[n, o, h, w], 2);
        let (xs, ds) = (x.as_f32().unwrap(), dy.as_f32().unwrap());
        let mut want = vec![0.0f32; o * c];
        for oi in 0..o {
            for ci in 0..c {
                for b in 0..n {
                    for p in 0..h * w {
                        want[oi * c + ci] += ds[(b * o + oi) * h * w + p] * xs[(b * c + ci) * h * w + p];
                    }
                }
            }
        }
        let op = Conv2dWeightGrad { geom: ConvGeom::default(), kernel: [1, 1], bias, force: None };
        assert_f32(Arc::new(op), vec![x, dy], &want);
    }
}

/// depth_normals' pinned cases on both executors: a plane's normal, zero
/// where there is no depth, the ray where a pixel has no neighbour.
#[test]
fn depth_normals_of_a_plane_a_hole_and_a_lone_pixel() {
    use percept::ops::normals::DepthNormals;
    let (w, h) = (8usize, 6usize);
    let k = [10.0f32, 0.0, 3.5, 0.0, 10.0, 2.5, 0.0, 0.0, 1.0];
    // The plane z = 2 (facing the camera): the normal is (0, 0, -1) everywhere but at the holes.
    let mut depth = vec![2.0f32; w * h];
    depth[9] = 0.0; // a hole: normal 0
    for i in [w * 4 + 5, w * 4 + 7, w * 3 + 6, w * 5 + 6] {
        depth[i] = f32::NAN; // around (6, 4): a lone pixel
    }
    let inputs = vec![Tensor::from_f32([1, h, w], depth).unwrap(), Tensor::from_f32([1, 3, 3], k.to_vec()).unwrap()];
    for (which, t) in run(Arc::new(DepthNormals), inputs).iter().enumerate() {
        let n = t.as_f32().unwrap();
        let at = |x: usize, y: usize| [n[(y * w + x) * 3], n[(y * w + x) * 3 + 1], n[(y * w + x) * 3 + 2]];
        assert_eq!(at(0, 0), [0.0, 0.0, -1.0], "executor {which}");
        assert_eq!(at(3, 3), [0.0, 0.0, -1.0], "executor {which}");
        assert_eq!(at(1, 1), [0.0; 3], "executor {which}: no depth");
        let p = [(6.0 - 3.5) / 10.0 * 2.0, (4.0 - 2.5) / 10.0 * 2.0, 2.0f32];
        let l = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        let lone = at(6, 4);
        assert!((0..3).all(|a| (lone[a] + p[a] / l).abs() < 1e-6), "executor {which}: {lone:?}");
    }
}

/// adaptive_avg_pool2d follows torch's windows: 1 x 7 into 3 averages columns
/// 0..3, 2..5 and 4..7 (overlapping); 1 x 2 into 5 repeats and blends; the
/// backward sums each pixel's share of every window holding it; a window
/// past the loop budget is refused, not cut short.
#[test]
fn adaptive_avg_pool_overlaps_windows_as_torch_and_refuses_huge_ones() {
    use percept::ops::adaptive_pool::{AdaptiveAvgPool2d, AdaptiveAvgPoolBackward};
    let x = Tensor::from_f32([1, 1, 1, 7], vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0]).unwrap();
    assert_f32(Arc::new(AdaptiveAvgPool2d { out: [1, 3] }), vec![x.clone()], &[1.0, 3.0, 5.0]);
    let two = Tensor::from_f32([1, 1, 1, 2], vec![2.0, 4.0]).unwrap();
    assert_f32(Arc::new(AdaptiveAvgPool2d { out: [1, 5] }), vec![two], &[2.0, 2.0, 3.0, 4.0, 4.0]);
    // Columns 2 and 4 lie in two windows of 3: 1/3 + 1/3 of dy = 3 each.
    let dy = Tensor::from_f32([1, 1, 1, 3], vec![3.0, 3.0, 3.0]).unwrap();
    assert_f32(
        Arc::new(AdaptiveAvgPoolBackward { pool: AdaptiveAvgPool2d { out: [1, 3] } }),
        vec![x, dy],
        &[1.0, 1.0, 2.0, 1.0, 2.0, 1.0, 1.0],
    );
    if let Some(dev) = common::device() {
        let mut g = percept::Graph::new();
        let big = g.input("x", percept::DType::F32, [1, 1, 480, 640]).unwrap();
        let y = g.adaptive_avg_pool2d(big, 1, 1).unwrap();
        g.output("y", y).unwrap();
        let e = GpuExecutor::new(dev, &Plan::new(&g).unwrap())
            .err()
            .expect("a 480 x 640 window exceeds the loop budget")
            .to_string();
        assert!(e.contains("loop budget") && e.contains("two steps"), "{e}");
    }
}

/// Equal bits (any NaN for a NaN) of an f32 output, on every executor.
fn assert_bits(what: &str, got: &Tensor, want: &[f32]) {
    let got = got.as_f32().unwrap();
    assert_eq!(got.len(), want.len(), "{what}");
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        assert!((g.is_nan() && w.is_nan()) || g.to_bits() == w.to_bits(), "{what} element {i}: got {g:?}, want {w:?}");
    }
}

/// attentive_pool: equal scores average (also at 1000, so the max is
/// subtracted), a -inf score takes no weight, a -inf row or a NaN score is
/// NaN, a zero-weight infinite feature is NaN (0 x inf), K = 1 passes the
/// feature through; the vec4 kernel (K = 4) likewise. The backward's hand
/// values: w = 1/2 each, y = 2, g = 2 -> df = 1, ds = w g (f - y) = -1, 1.
#[test]
fn attentive_pool_weights_by_softmax_and_pins_nan_rows() {
    use percept::ops::attentive_pool::{AttentivePool, AttentivePoolBackward};
    let (inf, nan) = (f32::INFINITY, f32::NAN);
    let t = |shape: [usize; 4], v: &[f32]| Tensor::from_f32(shape, v.to_vec()).unwrap();
    let f = t([1, 1, 6, 2], &[1.0, 3.0, 1.0, 3.0, 5.0, 7.0, 1.0, 2.0, 1.0, 2.0, 4.0, inf]);
    let s = t([1, 1, 6, 2], &[5.0, 5.0, 1000.0, 1000.0, 0.0, -inf, -inf, -inf, nan, 0.0, 0.0, -inf]);
    for (k, out) in run_outputs(Arc::new(AttentivePool), vec![f, s]).iter().enumerate() {
        assert_bits(&format!("attentive_pool K=2 executor {k}"), &out[0], &[2.0, 2.0, 5.0, nan, nan, nan]);
    }
    let f4 = t([1, 1, 2, 4], &[1.0, 2.0, 100.0, 6.0, -3.0, 0.5, 0.5, 0.5]);
    let s4 = t([1, 1, 2, 4], &[100.0, 100.0, -inf, 100.0, 0.0, -inf, -inf, -inf]);
    for (k, out) in run_outputs(Arc::new(AttentivePool), vec![f4, s4]).iter().enumerate() {
        assert_bits(&format!("attentive_pool K=4 executor {k}"), &out[0], &[3.0, -3.0]);
    }
    let f1 = t([1, 2, 1, 1], &[-7.5, 0.25]);
    let s1 = t([1, 2, 1, 1], &[123.0, -4.0]);
    for (k, out) in run_outputs(Arc::new(AttentivePool), vec![f1, s1]).iter().enumerate() {
        assert_bits(&format!("attentive_pool K=1 executor {k}"), &out[0], &[-7.5, 0.25]);
    }
    let f = t([1, 1, 2, 2], &[1.0, 3.0, 5.0, 7.0]);
    let s = t([1, 1, 2, 2], &[0.0, 0.0, 0.0, -inf]);
    let dy = t([1, 1, 2, 1], &[2.0, 1.0]);
    for (k, out) in run_outputs(Arc::new(AttentivePoolBackward), vec![f, s, dy]).iter().enumerate() {
        assert_bits(&format!("d features executor {k}"), &out[0], &[1.0, 1.0, 1.0, 0.0]);
        assert_bits(&format!("d scores executor {k}"), &out[1], &[-1.0, 1.0, 0.0, 0.0]);
    }
    if let Some(dev) = common::device() {
        let mut g = percept::Graph::new();
        let f = g.input("f", DType::F32, [1, 1, 2, 20_000]).unwrap();
        let s = g.input("s", DType::F32, [1, 1, 2, 20_000]).unwrap();
        let y = g.attentive_pool(f, s).unwrap();
        g.output("y", y).unwrap();
        let e = GpuExecutor::new(dev, &Plan::new(&g).unwrap()).err().expect("K = 20000 is refused").to_string();
        assert!(e.contains("attentive_pool") && e.contains("loop budget"), "{e}");
    }
}

/// symmetric_kp_loss on 7 points, M = 1, S = 3, I = 5 (symmetries 3, 2, 0, 5, 1):
/// instance 0 (points 0, 1) sums 2, 1, 2 over its slots: slot 1 wins, not
/// the identity, loss 1 / 2; instance 1 ties slots 0 and 1 at 1 (slot 2
/// would be 0 but is not valid): slot 0, loss 1; instance 2 has no valid
/// slot and instance 4 no points: loss 0, choice 0; instance 3's count 5 is
/// clamped to 3, so slot 2 (0.125) wins; points 5 and 6 (instances 5 and
/// u32::MAX) are background. Backward with dloss = 2, 3, 5, 7, 11: g / (N_I M)
/// times sign(pred - target of the chosen slot), sign(0) = 0, zero elsewhere.
#[test]
fn symmetric_kp_loss_picks_the_closest_valid_slot_and_ignores_the_rest() {
    use percept::ops::symmetric_kp_loss::{SymmetricKpLoss, SymmetricKpLossBackward};
    #[rustfmt::skip]
    let pred = [
        1.0f32, 0.0, 0.0,   0.0, 1.0, 0.0,   0.0, 0.0, 0.0,   9.0, 9.0, 9.0,   2.0, 2.0, 2.0,
        100.0, 100.0, 100.0,   -50.0, 0.0, 50.0,
    ];
    #[rustfmt::skip]
    let targets = [
        0.0f32, 0.0, 0.0,   1.0, 0.0, 0.5,   1.0, 2.0, 0.0, // point 0: errors 1, 0.5, 2
        0.0, 1.0, 1.0,   0.0, 1.5, 0.0,   0.0, 1.0, 0.0,    // point 1: 1, 0.5, 0
        1.0, 0.0, 0.0,   0.0, -1.0, 0.0,   0.0, 0.0, 0.0,   // point 2: 1, 1, (0)
        0.0, 0.0, 0.0,   0.0, 0.0, 0.0,   0.0, 0.0, 0.0,    // point 3: no valid slot
        2.0, 2.0, 3.0,   2.0, 2.0, 2.25,   2.0, 2.0, 2.125, // point 4: 1, 0.25, 0.125
        0.0, 0.0, 0.0,   0.0, 0.0, 0.0,   0.0, 0.0, 0.0,    // background
        0.0, 0.0, 0.0,   0.0, 0.0, 0.0,   0.0, 0.0, 0.0,    // background
    ];
    let inputs = vec![
        Tensor::from_f32([7, 1, 3], pred.to_vec()).unwrap(),
        Tensor::from_f32([7, 3, 1, 3], targets.to_vec()).unwrap(),
        Tensor::from_u32([7], vec![0, 0, 1, 2, 3, 5, u32::MAX]).unwrap(),
        Tensor::from_u32([5], vec![3, 2, 0, 5, 1]).unwrap(),
    ];
    for (k, out) in run_outputs(Arc::new(SymmetricKpLoss), inputs.clone()).iter().enumerate() {
        assert_bits(&format!("loss executor {k}"), &out[0], &[0.5, 1.0, 0.0, 0.125, 0.0]);
        assert_eq!(out[1].as_u32().unwrap(), &[1, 0, 0, 2, 0], "choice executor {k}");
    }
    let mut back = inputs;
    back.push(Tensor::from_u32([5], vec![1, 0, 0, 2, 0]).unwrap());
    back.push(Tensor::from_f32([5], vec![2.0, 3.0, 5.0, 7.0, 11.0]).unwrap());
    #[rustfmt::skip]
    let want = [
        0.0f32, 0.0, -1.0,   0.0, -1.0, 0.0,   -3.0, 0.0, 0.0,   0.0, 0.0, 0.0,   0.0, 0.0, -7.0,
        0.0, 0.0, 0.0,   0.0, 0.0, 0.0,
    ];
    for (k, out) in run_outputs(Arc::new(SymmetricKpLossBackward), back).iter().enumerate() {
        assert_bits(&format!("d pred executor {k}"), &out[0], &want);
    }
    // 100k points x 32 slots exceed the reduction's loop budget: refused before anything runs.
    if let Some(dev) = common::device() {
        let mut g = percept::Graph::new();
        let pred = g.input("pred", DType::F32, [100_000, 1, 3]).unwrap();
        let targets = g.input("targets", DType::F32, [100_000, 32, 1, 3]).unwrap();
        let inst = g.input("instance", DType::U32, [100_000]).unwrap();
        let sym = g.input("symmetries", DType::U32, [4]).unwrap();
        let (loss, _) = g.symmetric_kp_loss(pred, targets, inst, sym).unwrap();
        g.output("loss", loss).unwrap();
        let e = GpuExecutor::new(dev, &Plan::new(&g).unwrap()).err().expect("refused").to_string();
        assert!(e.contains("symmetric_kp_loss") && e.contains("loop budget"), "{e}");
    }
}

/// One [S = 3, 5, 5] stack of zeros with `cells` set: ((s, y, x), value).
fn dog_stack(cells: &[((usize, usize, usize), f32)]) -> Vec<f32> {
    let mut v = vec![0.0f32; 3 * 5 * 5];
    for &((s, y, x), d) in cells {
        v[(s * 5 + y) * 5 + x] = d;
    }
    v
}

/// The keypoints dog_extrema finds in each stack, as (b, s, y, x), on every executor.
fn dog_keypoints(stacks: &[Vec<f32>], contrast: f32, edge: f32) -> Vec<Vec<(usize, usize, usize, usize)>> {
    use percept::ops::dog::DogExtrema;
    let x = Tensor::from_f32([stacks.len(), 3, 5, 5], stacks.concat()).unwrap();
    run(Arc::new(DogExtrema::new(contrast, edge).unwrap()), vec![x])
        .iter()
        .map(|t| {
            let u = t.as_u32().unwrap();
            assert!(u.iter().all(|&k| k <= 1), "outputs are 0 or 1");
            (0..u.len()).filter(|&i| u[i] == 1).map(|i| (i / 75, i / 25 % 3, i / 5 % 5, i % 5)).collect()
        })
        .collect()
}

/// dog_extrema's pinned rules on hand-made stacks (module notes of ops::dog):
/// a lone bump (Dxx = Dyy = -2, Dxy = 0: tr^2 / det = 4) is a keypoint, and
/// so is a lone dip; equal neighbours (a plateau of two) are no extremum; a
/// ridge (neighbours 0.95 along y: tr^2 / det ~ 22) fails edge = 10
/// ((r + 1)^2 / r = 12.1) and passes edge = 30 (32.03); a bump whose corners
/// twist it (Dxy = 5.45, det < 0) fails; |D| must exceed the contrast
/// strictly; borders in scale and space, and NaN in the cube, give 0.
#[test]
fn dog_extrema_keeps_bumps_and_rejects_plateaus_ridges_saddles_borders_and_nan() {
    let bump = dog_stack(&[((1, 2, 2), 1.0)]);
    let dip = dog_stack(&[((1, 1, 3), -0.5)]);
    let plateau = dog_stack(&[((1, 2, 2), 1.0), ((1, 2, 3), 1.0)]);
    let ridge = dog_stack(&[((1, 2, 2), 1.0), ((1, 1, 2), 0.95), ((1, 3, 2), 0.95)]);
    // (The -10 corners have -10 beside them on the border, so they are no strict minima themselves.)
    let twisted = dog_stack(&[
        ((1, 2, 2), 1.0),
        ((1, 3, 3), 0.9),
        ((1, 1, 1), 0.9),
        ((1, 3, 1), -10.0),
        ((1, 1, 3), -10.0),
        ((1, 3, 0), -10.0),
        ((1, 0, 3), -10.0),
    ]);
    let faint = dog_stack(&[((1, 2, 2), 0.004)]);
    let borders = dog_stack(&[((0, 2, 2), 1.0), ((2, 2, 2), -1.0), ((1, 0, 2), 1.0), ((1, 2, 4), 1.0)]);
    let nan_above = dog_stack(&[((1, 2, 2), 1.0), ((2, 3, 1), f32::NAN)]);
    let nan_centre = dog_stack(&[((1, 2, 2), f32::NAN)]);
    let all = [bump, dip, plateau, ridge.clone(), twisted, faint.clone(), borders, nan_above, nan_centre];
    for found in dog_keypoints(&all, 0.0, 10.0) {
        assert_eq!(found, vec![(0, 1, 2, 2), (1, 1, 1, 3), (5, 1, 2, 2)], "bump, dip and the faint bump only");
    }
    // OpenCV's default contrast for S = 3 on [0, 1] images: 0.5 * 0.04 / 3 = 0.00667 removes the faint bump.
    for found in dog_keypoints(std::slice::from_ref(&faint), 0.5 * 0.04 / 3.0, 10.0) {
        assert!(found.is_empty(), "{found:?}");
    }
    // Strict: |D| = contrast is not enough.
    for found in dog_keypoints(&[dog_stack(&[((1, 2, 2), 0.25)])], 0.25, 10.0) {
        assert!(found.is_empty(), "{found:?}");
    }
    // A looser edge ratio lets the ridge through.
    for found in dog_keypoints(&[ridge], 0.0, 30.0) {
        assert_eq!(found, vec![(0, 1, 2, 2)]);
    }
}
/// xyz_resize takes pixel (s i, s j) (the receptive-field centre of s = 2^k
/// stride-2 3x3 convolutions, FFB6D's xyz[:, ::s, ::s]) and copies its bits:
/// a NaN payload, -0 and inf survive; stride 1 is the identity; a stride
/// past the map keeps pixel (0, 0); stride 0 and non-4-D maps are refused.
#[test]
fn xyz_resize_keeps_pixel_s_i_s_j_bit_for_bit() {
    use percept::ops::xyz_maps::XyzResize;
    let payload = f32::from_bits(0x7fc0_0123);
    let mut x: Vec<f32> = (0..50).map(|v| v as f32).collect();
    x[2] = -0.0;
    x[12] = payload;
    x[24] = f32::INFINITY;
    let x = Tensor::from_f32([1, 2, 5, 5], x).unwrap();
    let bits = |v: &[f32]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
    let cases: [(usize, [usize; 2], Vec<f32>); 4] = [
        (2, [3, 3], vec![0.0, -0.0, 4.0, 10.0, payload, 14.0, 20.0, 22.0, f32::INFINITY]),
        (4, [2, 2], vec![0.0, 4.0, 20.0, f32::INFINITY]),
        (8, [1, 1], vec![0.0]),
        (usize::MAX, [1, 1], vec![0.0]),
    ];
    for (stride, [ho, wo], c0) in cases {
        // Channel 1 holds 25 + 5 y + x, untouched.
        let s = stride.min(5);
        let c1: Vec<f32> = (0..ho * wo).map(|k| (25 + (k / wo) * s * 5 + (k % wo) * s) as f32).collect();
        let want = [c0, c1].concat();
        for (which, t) in run(Arc::new(XyzResize { stride }), vec![x.clone()]).iter().enumerate() {
            assert_eq!(t.dims(), [1, 2, ho, wo], "stride {stride}, executor {which}");
            assert_eq!(bits(t.as_f32().unwrap()), bits(&want), "stride {stride}, executor {which}");
        }
    }
    for t in run(Arc::new(XyzResize { stride: 1 }), vec![x.clone()]) {
        assert_eq!(bits(t.as_f32().unwrap()), bits(x.as_f32().unwrap()), "stride 1 is the identity");
    }
    let mut g = percept::Graph::new();
    let m = g.input("m", DType::F32, [1, 3, 4, 4]).unwrap();
    let e = g.xyz_resize(m, 0).unwrap_err();
    assert!(matches!(e, percept::Error::Attr(_)) && e.to_string().contains("stride"), "{e}");
    let flat = g.input("flat", DType::F32, [3, 4, 4]).unwrap();
    let e = g.xyz_resize(flat, 2).unwrap_err();
    assert!(matches!(e, percept::Error::Shape(_)) && e.to_string().contains("[B, C, H, W]"), "{e}");
}

/// Three scenes of two 1 x 3 views (6 pixels each), points along x:
/// scene 0 has 4 valid pixels (x = 0, 1 | 5, 2; a NaN and an infinite y
/// are never neighbours), scene 1 none, scene 2 one (global index 16).
fn pixel_knn_scenes() -> (Tensor, Tensor) {
    let (nan, inf) = (f32::NAN, f32::INFINITY);
    // [B V = 6, 3, 1, 3]: per view the x, y and z rows of its three pixels.
    #[rustfmt::skip]
    let maps = vec![
        0.0, 1.0, nan,   0.0, 0.0, 0.0,   0.0, 0.0, 0.0, // scene 0, view 0: pixels 0, 1, 2
        5.0, 2.0, 0.0,   0.0, 0.0, inf,   0.0, 0.0, 0.0, // scene 0, view 1: pixels 3, 4, 5
        nan, nan, nan,   nan, nan, nan,   nan, nan, nan, // scene 1: no depth
        nan, 1.0, nan,   0.0, nan, 0.0,   0.0, 0.0, 0.0, // scene 1, view 1: pixel 10 = (1, NaN, 0)
        nan, nan, nan,   nan, nan, nan,   nan, nan, nan, // scene 2, view 0
        nan, 0.0, -inf,  nan, 0.0, 0.0,   nan, 1.0, 0.0, // scene 2, view 1: pixel 16 = (0, 0, 1)
    ];
    #[rustfmt::skip]
    let points = vec![
        1.0, 0.0, 0.0,   nan, 0.0, 0.0,   3.5, 0.0, 0.0,
        0.0, 0.0, 0.0,   1.0, 1.0, 1.0,   nan, nan, nan,
        0.0, 0.0, 0.0,   0.0, 0.0, 3.0,   inf, 0.0, 0.0,
    ];
    (Tensor::from_f32([3, 3, 3], points).unwrap(), Tensor::from_f32([6, 3, 1, 3], maps).unwrap())
}

/// pixel_knn: global indices ascending by (d2, index) across views; invalid
/// pixels never appear; a NaN or infinite point gets the lowest-index valid
/// pixels at d2 = +inf; fewer than k valid pixels repeat the last; a scene
/// without valid pixels gives its first pixel, b V h w, at +inf. Brute force
/// and the grid alike, CPU and GPU.
#[test]
fn pixel_knn_ranks_valid_pixels_of_all_views_by_distance_then_global_index() {
    use percept::ops::neighbors::Search;
    use percept::ops::xyz_maps::PixelKnn;
    let inf = f32::INFINITY;
    let (points, maps) = pixel_knn_scenes();
    #[rustfmt::skip]
    let want_idx: Vec<u32> = vec![
        1, 0, 4, 3, 3,   0, 1, 3, 4, 4,   3, 4, 1, 0, 0,
        6, 6, 6, 6, 6,   6, 6, 6, 6, 6,   6, 6, 6, 6, 6,
        16, 16, 16, 16, 16,   16, 16, 16, 16, 16,   16, 16, 16, 16, 16,
    ];
    #[rustfmt::skip]
    let want_d2: Vec<f32> = vec![
        0.0, 1.0, 1.0, 16.0, 16.0,   inf, inf, inf, inf, inf,   2.25, 2.25, 6.25, 12.25, 12.25,
        inf, inf, inf, inf, inf,   inf, inf, inf, inf, inf,   inf, inf, inf, inf, inf,
        1.0, 1.0, 1.0, 1.0, 1.0,   4.0, 4.0, 4.0, 4.0, 4.0,   inf, inf, inf, inf, inf,
    ];
    for search in [Search::Brute, Search::Grid] {
        let op = Arc::new(PixelKnn { views: 2, k: 5, search });
        for (which, out) in run_outputs(op, vec![points.clone(), maps.clone()]).iter().enumerate() {
            assert_eq!(out[0].dims(), [3, 3, 5]);
            assert_eq!(out[0].as_u32().unwrap(), want_idx, "{search:?}, executor {which}");
            // A neighbour's view is (index / (h w)) % V: point 2's nearest two lie in view 1.
            let views: Vec<u32> = out[0].as_u32().unwrap()[10..15].iter().map(|i| (i / 3) % 2).collect();
            assert_eq!(views, [1, 1, 0, 0, 0]);
            let d2: Vec<u32> = out[1].as_f32().unwrap().iter().map(|v| v.to_bits()).collect();
            assert_eq!(d2, want_d2.iter().map(|v| v.to_bits()).collect::<Vec<_>>(), "{search:?}, executor {which}");
        }
    }
}

/// pixel_knn's d2 is neighbors::dist2(pixel, point) to the bit (random data),
/// every neighbour is a valid pixel of the point's own scene, and bad input
/// is refused with one clear line: maps not [B V, 3, h, w], k out of 1..64,
/// no views, and brute force beyond knn's work limit.
#[test]
fn pixel_knn_distances_are_dist2_and_bad_input_is_refused() {
    use percept::ops::neighbors::{Search, dist2};
    use percept::ops::testdata::uniform;
    use percept::ops::xyz_maps::{PixelKnn, maps_with_holes};
    let points = uniform([2, 30, 3], -0.7, 0.7, 2100);
    let maps = maps_with_holes([4, 3, 6, 9], -0.7, 0.7, 20, 2101);
    let m = maps.as_f32().unwrap();
    let pixel = |e: usize| {
        let at = (e / 54) * 162 + e % 54;
        [m[at], m[at + 54], m[at + 108]]
    };
    for out in
        run_outputs(Arc::new(PixelKnn { views: 2, k: 16, search: Search::Auto }), vec![points.clone(), maps.clone()])
    {
        let (idx, d2) = (out[0].as_u32().unwrap(), out[1].as_f32().unwrap());
        for (slot, (&i, &d)) in idx.iter().zip(d2).enumerate() {
            let q = &points.as_f32().unwrap()[(slot / 16) * 3..][..3];
            let c = pixel(i as usize);
            assert!(c.iter().all(|v| v.is_finite()) && i as usize / 108 == slot / (30 * 16), "slot {slot}: pixel {i}");
            assert_eq!(d.to_bits(), dist2(&c, q).to_bits(), "slot {slot}");
        }
    }
    let mut g = percept::Graph::new();
    let p = g.input("p", DType::F32, [2, 10, 3]).unwrap();
    let five = g.input("five", DType::F32, [5, 3, 4, 4]).unwrap();
    let e = g.pixel_knn(p, five, 3, 16).unwrap_err();
    assert!(matches!(e, percept::Error::Shape(_)) && e.to_string().contains("B x V = 2 x 3 = 6"), "{e}");
    let six = g.input("six", DType::F32, [6, 3, 4, 4]).unwrap();
    for (k, views) in [(0, 3), (65, 3), (16, 0)] {
        let e = g.pixel_knn(p, six, views, k).unwrap_err();
        assert!(matches!(e, percept::Error::Attr(_)), "k {k}, views {views}: {e}");
    }
    let rgb = g.input("rgb", DType::F32, [6, 4, 4, 4]).unwrap();
    assert!(g.pixel_knn(p, rgb, 3, 16).unwrap_err().to_string().contains("[B*V, 3, h, w]"));
    // 2 x 12288 points against 3 views of 480 x 640: 2.3e10 pairs, beyond 2^32 for brute force and the CPU.
    let many = g.input("many", DType::F32, [2, 12288, 3]).unwrap();
    let full = g.input("full", DType::F32, [6, 3, 480, 640]).unwrap();
    let brute = Arc::new(PixelKnn { views: 3, k: 16, search: Search::Brute });
    let e = g.apply(brute, &[many, full]).unwrap_err().to_string();
    assert!(e.contains("pixel_knn") && e.contains("pairs") && e.contains("limit"), "{e}");
}
