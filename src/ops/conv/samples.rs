//! The conv family's conformance samples.

use super::*;

/// (x shape, weight shape, geometry, bias) cases shared by the conv samples.
pub fn conv_cases() -> Vec<([usize; 4], [usize; 4], ConvGeom, bool)> {
    let g = |s: usize, p: usize, d: usize, groups: usize| ConvGeom {
        stride: [s, s],
        padding: [p, p],
        dilation: [d, d],
        groups,
    };
    vec![
        ([1, 1, 5, 5], [1, 1, 3, 3], g(1, 0, 1, 1), false),
        ([1, 3, 7, 9], [4, 3, 3, 3], g(1, 1, 1, 1), true),
        ([2, 4, 11, 6], [8, 4, 3, 3], g(2, 1, 1, 1), true),
        ([1, 6, 9, 9], [6, 2, 3, 3], g(1, 2, 2, 3), true),
        ([2, 8, 8, 7], [8, 1, 5, 5], g(1, 2, 1, 8), false),
        ([1, 16, 13, 17], [32, 16, 1, 1], g(1, 0, 1, 1), true),
        ([1, 5, 10, 10], [7, 5, 2, 3], ConvGeom { stride: [2, 1], padding: [1, 0], dilation: [1, 2], groups: 1 }, true),
        ([3, 2, 4, 4], [2, 2, 4, 4], g(1, 0, 1, 1), true),
        ([1, 64, 20, 18], [64, 64, 3, 3], g(1, 1, 1, 1), true),
        ([1, 32, 9, 9], [16, 32, 3, 3], g(1, 1, 1, 1), false),
    ]
}

pub fn samples() -> Vec<Sample> {
    let mut v = Vec::new();
    for (k, (xs, ws, geom, bias)) in conv_cases().into_iter().enumerate() {
        let mut inputs = vec![normal(xs, 800 + k as u64), normal(ws, 810 + k as u64)];
        if bias {
            inputs.push(normal([ws[0]], 820 + k as u64));
        }
        let taps = (ws[1] * ws[2] * ws[3]) as f64;
        // Each case on the automatic choice and on both general kernels.
        for force in [None, Some("conv2d_r1c4"), Some("conv2d_v4_r1c4")] {
            v.push(Sample {
                name: format!("conv2d x{xs:?} w{ws:?} {geom:?} bias={bias} kernel={}", force.unwrap_or("auto")),
                op: Arc::new(Conv2d { geom, force }),
                inputs: inputs.clone(),
                tol: Tol::new(2e-6 * taps.sqrt().max(1.0), 1e-5),
                edge_case: false,
            });
        }
    }
    for (k, (xs, ws, geom, _)) in conv_cases().into_iter().enumerate() {
        // The weight gradient of each conv case (x, dy of the conv's output shape).
        let d = Conv2d { geom, force: None }
            .infer(&[TensorInfo::new(DType::F32, xs), TensorInfo::new(DType::F32, ws)])
            .expect("valid case")
            .remove(0);
        let pixels = (d.shape.dims()[0] * d.shape.dims()[2] * d.shape.dims()[3]) as f64;
        for force in [None, Some("conv2d_wgrad_s_r1c1")] {
            let op = Conv2dWeightGrad { geom, kernel: [ws[2], ws[3]], bias: k % 2 == 1, force };
            v.push(Sample {
                name: format!("conv2d_weight_grad x{xs:?} w{ws:?} {geom:?} kernel={}", force.unwrap_or("auto")),
                op: Arc::new(op),
                inputs: vec![normal(xs, 830 + k as u64), normal(d.shape.clone(), 840 + k as u64)],
                tol: Tol::new(3e-6 * pixels.sqrt().max(1.0), 1e-5),
                edge_case: false,
            });
        }
    }
    let transposes: [([usize; 4], [usize; 4], ConvGeom, [usize; 2], bool); 9] = [
        // Kernel = stride: the direct upsampling kernel (PillarFlowNet's 4x4 stride 4, FusionVAE's 2x2).
        ([2, 8, 5, 7], [8, 16, 4, 4], ConvGeom { stride: [4, 4], ..ConvGeom::default() }, [0, 0], true),
        ([1, 32, 3, 9], [32, 12, 2, 2], ConvGeom { stride: [2, 2], ..ConvGeom::default() }, [0, 0], true),
        ([1, 2, 4, 4], [2, 3, 2, 2], ConvGeom { stride: [2, 2], ..ConvGeom::default() }, [0, 0], false),
        ([2, 4, 5, 3], [4, 6, 3, 3], ConvGeom { stride: [2, 2], padding: [1, 1], ..ConvGeom::default() }, [1, 0], true),
        (
            [1, 6, 4, 7],
            [6, 2, 3, 3],
            ConvGeom { stride: [1, 2], padding: [1, 2], dilation: [2, 1], groups: 3 },
            [0, 1],
            false,
        ),
        ([1, 3, 6, 6], [3, 5, 1, 1], ConvGeom::default(), [0, 0], true),
        (
            [1, 4, 3, 5],
            [4, 4, 5, 5],
            ConvGeom { stride: [3, 3], padding: [4, 4], ..ConvGeom::default() },
            [2, 2],
            false,
        ),
        ([1, 8, 10, 9], [8, 1, 3, 3], ConvGeom { padding: [1, 1], groups: 8, ..ConvGeom::default() }, [0, 0], true),
        ([1, 16, 7, 6], [16, 16, 2, 2], ConvGeom { stride: [2, 2], ..ConvGeom::default() }, [0, 0], true),
    ];
    for (k, (xs, ws, geom, op, bias)) in transposes.into_iter().enumerate() {
        let mut inputs = vec![normal(xs, 870 + k as u64), normal(ws, 880 + k as u64)];
        if bias {
            inputs.push(normal([ws[1] * geom.groups], 890 + k as u64));
        }
        v.push(Sample {
            name: format!("conv_transpose2d x{xs:?} w{ws:?} {geom:?} output_padding={op:?} bias={bias}"),
            op: Arc::new(ConvTranspose2d { geom, output_padding: op }),
            inputs,
            tol: Tol::new(2e-6 * ((ws[0] * ws[2] * ws[3]) as f64).sqrt(), 1e-5),
            edge_case: false,
        });
    }
    // The direct kernels on the shapes they were made for (FusionVAE's cells,
    // depthwise 5x5, strided, 7x7 narrower than a pixel group, grouped, 64
    // channels), with loads shared through subgroups and without.
    let g = |s: usize, p: usize, groups: usize| ConvGeom { stride: [s, s], padding: [p, p], dilation: [1, 1], groups };
    let direct_cases: [([usize; 4], [usize; 4], ConvGeom, bool); 8] = [
        ([3, 8, 32, 32], [8, 8, 3, 3], g(1, 1, 1), true),
        ([5, 16, 4, 4], [20, 16, 3, 3], g(1, 1, 1), true),
        ([4, 32, 8, 8], [32, 1, 5, 5], g(1, 2, 32), true),
        ([2, 8, 9, 7], [16, 8, 3, 3], g(2, 1, 1), false),
        ([1, 3, 5, 3], [4, 3, 7, 7], g(1, 3, 1), true),
        ([2, 12, 6, 5], [12, 4, 3, 3], g(1, 1, 3), false),
        ([1, 64, 11, 13], [64, 64, 3, 3], g(1, 1, 1), true),
        ([6, 8, 40, 36], [8, 8, 3, 3], g(1, 1, 1), false),
    ];
    for (k, (xs, ws, geom, bias)) in direct_cases.into_iter().enumerate() {
        let mut inputs = vec![normal(xs, 1400 + k as u64), normal(ws, 1410 + k as u64)];
        if bias {
            inputs.push(normal([ws[0]], 1420 + k as u64));
        }
        let d = Conv2d { geom, force: None }
            .infer(&[TensorInfo::new(DType::F32, xs), TensorInfo::new(DType::F32, ws)])
            .expect("valid case")
            .remove(0);
        let pixels = (d.shape.dims()[0] * d.shape.dims()[2] * d.shape.dims()[3]) as f64;
        for force in ["direct", "direct-plain"] {
            v.push(Sample {
                name: format!("conv2d {force} x{xs:?} w{ws:?} {geom:?} bias={bias}"),
                op: Arc::new(Conv2d { geom, force: Some(force) }),
                inputs: inputs.clone(),
                tol: Tol::new(2e-6 * ((ws[1] * ws[2] * ws[3]) as f64).sqrt(), 1e-5),
                edge_case: false,
            });
            v.push(Sample {
                name: format!("conv2d_weight_grad {force} x{xs:?} w{ws:?} {geom:?}"),
                op: Arc::new(Conv2dWeightGrad { geom, kernel: [ws[2], ws[3]], bias: k % 2 == 0, force: Some(force) }),
                inputs: vec![normal(xs, 1430 + k as u64), normal(d.shape.clone(), 1440 + k as u64)],
                tol: Tol::new(3e-6 * pixels.sqrt().max(1.0), 1e-5),
                edge_case: false,
            });
        }
    }
    // Stride-1 transposed convolutions (the input gradients of those convs) take the direct kernel with a flipped
    // weight.
    for (k, (xs, ws, pad, groups)) in [
        ([2usize, 6, 7, 5], [6usize, 4, 3, 3], 1usize, 1usize),
        ([1, 8, 10, 9], [8, 1, 5, 5], 2, 8),
        ([1, 4, 5, 5], [4, 2, 3, 3], 0, 1),
        ([3, 20, 4, 4], [20, 16, 3, 3], 1, 1),
    ]
    .into_iter()
    .enumerate()
    {
        let geom = ConvGeom { padding: [pad, pad], groups, ..ConvGeom::default() };
        let inputs =
            vec![normal(xs, 1450 + k as u64), normal(ws, 1460 + k as u64), normal([ws[1] * groups], 1470 + k as u64)];
        v.push(Sample {
            name: format!("conv_transpose2d direct x{xs:?} w{ws:?} {geom:?}"),
            op: Arc::new(ConvTranspose2d { geom, output_padding: [0, 0] }),
            inputs,
            tol: Tol::new(2e-6 * ((ws[0] * ws[2] * ws[3]) as f64).sqrt(), 1e-5),
            edge_case: false,
        });
    }
    // Strided transposed convolutions (the input gradients of strided convs)
    // take the direct kernel over the input dilated in place (no zero-inserted copy).
    for (k, (xs, ws, stride, pad, out_pad, groups)) in [
        ([3usize, 16, 8, 8], [16usize, 8, 3, 3], [2usize, 2], 1usize, [1usize, 1], 1usize),
        ([2, 6, 5, 7], [6, 4, 3, 3], [2, 3], 1, [0, 2], 2),
        ([1, 4, 4, 3], [4, 3, 5, 5], [3, 2], 2, [2, 1], 1),
        ([2, 8, 9, 9], [8, 1, 3, 3], [2, 2], 1, [1, 0], 8),
    ]
    .into_iter()
    .enumerate()
    {
        let geom = ConvGeom { stride, padding: [pad, pad], groups, ..ConvGeom::default() };
        let inputs =
            vec![normal(xs, 1480 + k as u64), normal(ws, 1490 + k as u64), normal([ws[1] * groups], 1500 + k as u64)];
        v.push(Sample {
            name: format!("conv_transpose2d direct dilated x{xs:?} w{ws:?} {geom:?} output_padding={out_pad:?}"),
            op: Arc::new(ConvTranspose2d { geom, output_padding: out_pad }),
            inputs,
            tol: Tol::new(2e-6 * ((ws[0] * ws[2] * ws[3]) as f64).sqrt(), 1e-5),
            edge_case: false,
        });
    }
    // f16 storage (inference).
    for (k, (xs, ws, geom, bias)) in conv_cases().into_iter().enumerate().filter(|(k, _)| k % 3 == 1) {
        let half = |t: Tensor| {
            crate::ops::half::cpu(&crate::ops::elementwise::Cast { to: DType::F16 }, &[&t]).expect("cast").remove(0)
        };
        let mut inputs = vec![half(normal(xs, 1300 + k as u64)), half(normal(ws, 1310 + k as u64))];
        if bias {
            inputs.push(half(normal([ws[0]], 1320 + k as u64)));
        }
        let taps = (ws[1] * ws[2] * ws[3]) as f64;
        v.push(Sample {
            name: format!("conv2d f16 x{xs:?} w{ws:?} {geom:?}"),
            op: Arc::new(Conv2d { geom, force: None }),
            inputs,
            tol: Tol::new(1e-3 * taps.sqrt(), 2e-3),
            edge_case: false,
        });
    }
    // Every weight-gradient kernel once.
    for (k, &(rows, _, entry)) in WGRAD_TILES.iter().chain(&WGRAD_S_TILES).enumerate() {
        let o = rows.max(8) * 2;
        let geom = ConvGeom { stride: [1 + k % 2, 1], padding: [1, 1], dilation: [1, 1 + (k / 2) % 2], groups: 1 };
        let (xs, ws) = ([2usize, 5, 9, 10], [o, 5, 3, 3]);
        let d = Conv2d { geom, force: None }
            .infer(&[TensorInfo::new(DType::F32, xs), TensorInfo::new(DType::F32, ws)])
            .expect("valid case")
            .remove(0);
        v.push(Sample {
            name: format!("conv2d_weight_grad kernel {entry} {geom:?}"),
            op: Arc::new(Conv2dWeightGrad { geom, kernel: [3, 3], bias: false, force: Some(entry) }),
            inputs: vec![normal(xs, 900 + k as u64), normal(d.shape.clone(), 920 + k as u64)],
            tol: Tol::new(3e-6 * ((d.shape.numel() / o) as f64).sqrt(), 1e-5),
            edge_case: false,
        });
    }
    // Every tile kernel once, on a case its rows divide.
    let tables: [(&[(usize, usize, &'static str)], (usize, usize)); 4] =
        [(&CONV_TILES, (3, 3)), (&CONV_V4_TILES, (2, 3)), (&CONV_V4_K3_TILES, (3, 3)), (&CONV_V4_K5_TILES, (5, 5))];
    for (t, (tiles, (kh, kw))) in tables.into_iter().enumerate() {
        for (k, &(rows, _, entry)) in tiles.iter().enumerate() {
            let o = rows.max(16) * 2;
            let geom = ConvGeom { stride: [1 + k % 2, 1 + (k / 2) % 2], padding: [1, 2], dilation: [1, 1], groups: 1 };
            let seed = 850 + 20 * t as u64 + k as u64;
            v.push(Sample {
                name: format!("conv2d kernel {entry} w[{o}, 6, {kh}, {kw}] {geom:?}"),
                op: Arc::new(Conv2d { geom, force: Some(entry) }),
                inputs: vec![normal([2, 6, 9, 11], seed), normal([o, 6, kh, kw], seed + 1), normal([o], seed + 2)],
                tol: Tol::new(2e-6 * ((6 * kh * kw) as f64).sqrt(), 1e-5),
                edge_case: false,
            });
        }
    }
    v
}
