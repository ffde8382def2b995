//! `percept bench`: the adapter's FMA peak and copy bandwidth, then each
//! kernel's time with its GFLOP/s or GB/s as a fraction of those roofs, all
//! measured in one run on one adapter (named in the report).
//!
//! Timing: a case is compiled once; then `reps` copies of its dispatches go
//! into one submit and the wall time is divided by `reps` (this hides the
//! ~0.3 ms submit-and-wait cost of llvmpipe); the median of several such
//! batches is reported.

pub mod mv6d;
pub mod pillarflownet;
pub mod points;
pub mod sift;
pub mod symfm6d;
pub mod symfm6d_ops;
pub mod symmetry;
pub mod xyz_maps;

use crate::device::Device;
use crate::graph::{GpuExecutor, Graph, Plan};
use crate::ops::kernel::{PARAMS_BYTES, grid_1d};
use crate::ops::testdata::{normal, uints};
use crate::ops::uniforms::BenchParams;
use crate::tensor::{DType, Tensor};
use crate::{Error, Result};
use std::sync::Arc;
use std::time::Instant;

#[derive(Clone, Debug)]
pub struct BenchResult {
    pub name: String,
    pub seconds: f64,
    pub gflops: Option<f64>,
    pub gbytes: Option<f64>,
    /// Fraction of the FMA peak (compute-bound cases) or of copy bandwidth.
    pub roof_fraction: Option<f64>,
    /// Whole-model cases: what one run does.
    pub accounting: Option<Accounting>,
}

/// What one run of a whole model does on the GPU, and where its time goes.
#[derive(Clone, Debug)]
pub struct Accounting {
    pub dispatches: usize,
    pub lowering: crate::graph::LoweringReport,
    /// Bytes the GPU nodes read and write (their inputs' and outputs' sizes).
    pub bytes_moved: u64,
    pub flops: f64,
    /// Intermediates and scratch after the memory plan's sharing.
    pub planned_bytes: u64,
    /// GPU time per op family (timestamp queries), largest first.
    pub families: Vec<(String, f64)>,
}

/// The accounting of one case (one profiled run).
fn account(device: &Arc<Device>, case: &Case, plan: &Plan, exe: &GpuExecutor) -> Result<Accounting> {
    let g = plan.gpu_graph();
    let bytes_moved = plan
        .gpu_schedule()
        .iter()
        .map(|&n| {
            let node = g.node(n);
            node.inputs.iter().chain(&node.outputs).map(|&v| g.info(v).gpu_bytes()).sum::<u64>()
        })
        .sum();
    let mut families: Vec<(String, f64)> = Vec::new();
    if device.has_timestamps() {
        for t in exe.profile()? {
            match families.iter_mut().find(|(f, _)| f == t.op) {
                Some(e) => e.1 += t.seconds,
                None => families.push((t.op.to_string(), t.seconds)),
            }
        }
        families.sort_by(|a, b| b.1.total_cmp(&a.1));
    }
    Ok(Accounting {
        dispatches: exe.dispatch_count(),
        lowering: plan.lowering(),
        bytes_moved,
        flops: flops(&case.graph),
        planned_bytes: plan.memory_report().0,
        families,
    })
}

#[derive(Clone, Debug)]
pub struct Roofline {
    pub fma_gflops: f64,
    pub copy_gbs: f64,
}

/// Median of `batches` timings of `reps` runs each, after one warm-up batch.
pub fn time_per_run(reps: usize, batches: usize, mut run: impl FnMut(usize) -> Result<()>) -> Result<f64> {
    run(1)?;
    let mut t = Vec::with_capacity(batches);
    for _ in 0..batches {
        let t0 = Instant::now();
        run(reps)?;
        t.push(t0.elapsed().as_secs_f64() / reps as f64);
    }
    t.sort_by(|a, b| a.total_cmp(b));
    Ok(t[t.len() / 2])
}

/// Picks a repetition count so that one batch takes about `target` seconds.
pub(crate) fn calibrate(target: f64, mut run: impl FnMut(usize) -> Result<()>) -> Result<usize> {
    let t0 = Instant::now();
    run(1)?;
    let one = t0.elapsed().as_secs_f64().max(1e-6);
    Ok(((target / one).ceil() as usize).clamp(1, 10_000))
}

/// Runs a raw probe kernel of shaders/bench.wgsl.
struct Probe<'a> {
    device: &'a Device,
    pipeline: Arc<wgpu::ComputePipeline>,
    bind_group: wgpu::BindGroup,
    groups: [u32; 3],
}

impl<'a> Probe<'a> {
    fn new(
        device: &'a Device,
        entry: &'static str,
        params: BenchParams,
        buffers: &[(u64, bool)],
        groups: [u32; 3],
    ) -> Result<Probe<'a>> {
        let writes: Vec<bool> = buffers.iter().map(|b| b.1).collect();
        let (pipeline, bgl) = device.pipeline("bench", None, entry, &[], &writes)?;
        let mut words = [0u8; PARAMS_BYTES];
        words[..size_of::<BenchParams>()].copy_from_slice(bytemuck::bytes_of(&params));
        let uniform = device.device.create_buffer(&wgpu::BufferDescriptor {
            label: None,
            size: PARAMS_BYTES as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        device.queue.write_buffer(&uniform, 0, &words);
        let bufs: Vec<wgpu::Buffer> = buffers
            .iter()
            .map(|(bytes, _)| {
                device.device.create_buffer(&wgpu::BufferDescriptor {
                    label: None,
                    size: *bytes,
                    usage: wgpu::BufferUsages::STORAGE,
                    mapped_at_creation: false,
                })
            })
            .collect();
        let mut entries = vec![wgpu::BindGroupEntry {
            binding: 0,
            resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding { buffer: &uniform, offset: 0, size: None }),
        }];
        for (i, b) in bufs.iter().enumerate() {
            entries.push(wgpu::BindGroupEntry { binding: 1 + i as u32, resource: b.as_entire_binding() });
        }
        let bind_group = device.scoped("probe bind group", || {
            device.device.create_bind_group(&wgpu::BindGroupDescriptor { label: None, layout: &bgl, entries: &entries })
        })?;
        Ok(Probe { device, pipeline, bind_group, groups })
    }

    fn run(&self, reps: usize) -> Result<()> {
        let mut enc = self.device.device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            pass.set_pipeline(&self.pipeline);
            pass.set_bind_group(0, &self.bind_group, &[0]);
            for _ in 0..reps {
                pass.dispatch_workgroups(self.groups[0], self.groups[1], self.groups[2]);
            }
        }
        self.device.queue.submit([enc.finish()]);
        self.device.wait()
    }
}

/// Measures the FMA peak and the copy bandwidth of `device`.
pub fn roofline(device: &Device) -> Result<Roofline> {
    let (threads, iters) = (64 * 1024u32, 256u32);
    let fma = Probe::new(
        device,
        "fma_peak",
        BenchParams { iters, ..Default::default() },
        &[(threads as u64 * 16, true)],
        [threads / 64, 1, 1],
    )?;
    let t = time_per_run(4, 5, |r| fma.run(r))?;
    let flops = threads as f64 * iters as f64 * 16.0 * 4.0 * 2.0;
    let n4 = 4 << 20; // 64 MiB per side
    let copy = Probe::new(
        device,
        "copy_bandwidth",
        BenchParams { n4, ..Default::default() },
        &[(n4 as u64 * 16, false), (n4 as u64 * 16, true)],
        grid_1d(n4 as usize, 256, device.limits.max_compute_workgroups_per_dimension),
    )?;
    let tc = time_per_run(2, 5, |r| copy.run(r))?;
    Ok(Roofline { fma_gflops: flops / t / 1e9, copy_gbs: 2.0 * n4 as f64 * 16.0 / tc / 1e9 })
}

/// A bench case: a graph, its inputs, and what it moves or computes.
pub struct Case {
    pub name: String,
    pub graph: Graph,
    pub inputs: Vec<(String, Tensor)>,
    /// Compute-bound (compare with the FMA roof) or memory-bound (copy roof).
    pub compute_bound: bool,
    /// A whole model: the bench also reports its accounting (`Accounting`).
    pub model: bool,
}

pub(crate) fn single(
    name: &str,
    build: impl FnOnce(&mut Graph) -> Result<(Vec<(String, Tensor)>, crate::ValueId)>,
    compute_bound: bool,
) -> Result<Case> {
    let mut g = Graph::new();
    let (inputs, out) = build(&mut g)?;
    g.output("out", out)?;
    Ok(Case { name: name.to_string(), graph: g, inputs, compute_bound, model: false })
}

/// The engine-core cases.
pub fn cases() -> Result<Vec<Case>> {
    let mut v = Vec::new();
    v.push(single(
        "matmul 512x512x512",
        |g| {
            let a = g.input("a", DType::F32, [512, 512])?;
            let b = g.input("b", DType::F32, [512, 512])?;
            Ok((vec![("a".into(), normal([512, 512], 1)), ("b".into(), normal([512, 512], 2))], g.matmul(a, b)?))
        },
        true,
    )?);
    v.push(single(
        "matmul 512x512x512 b^T",
        |g| {
            let a = g.input("a", DType::F32, [512, 512])?;
            let b = g.input("b", DType::F32, [512, 512])?;
            Ok((
                vec![("a".into(), normal([512, 512], 1)), ("b".into(), normal([512, 512], 2))],
                g.matmul_t(a, b, false, true)?,
            ))
        },
        true,
    )?);
    v.push(single(
        "matmul 64x576 @ 576x35200 (conv as GEMM)",
        |g| {
            let a = g.input("a", DType::F32, [64, 576])?;
            let b = g.input("b", DType::F32, [576, 35200])?;
            Ok((vec![("a".into(), normal([64, 576], 1)), ("b".into(), normal([576, 35200], 2))], g.matmul(a, b)?))
        },
        true,
    )?);
    v.push(single(
        "matmul batched 16x(64x64x64)",
        |g| {
            let a = g.input("a", DType::F32, [16, 64, 64])?;
            let b = g.input("b", DType::F32, [16, 64, 64])?;
            Ok((vec![("a".into(), normal([16, 64, 64], 1)), ("b".into(), normal([16, 64, 64], 2))], g.matmul(a, b)?))
        },
        true,
    )?);
    v.push(single(
        "matmul 1x1024 @ 1024x1000 (gemv)",
        |g| {
            let a = g.input("a", DType::F32, [1, 1024])?;
            let b = g.input("b", DType::F32, [1024, 1000])?;
            Ok((vec![("a".into(), normal([1, 1024], 1)), ("b".into(), normal([1024, 1000], 2))], g.matmul(a, b)?))
        },
        false,
    )?);
    let conv = |name: &str, x: [usize; 4], w: [usize; 4], geom: crate::ops::conv::ConvGeom| {
        single(
            name,
            move |g| {
                let xi = g.input("x", DType::F32, x)?;
                let wi = g.input("w", DType::F32, w)?;
                let bi = g.input("b", DType::F32, [w[0]])?;
                Ok((
                    vec![("x".into(), normal(x, 1)), ("w".into(), normal(w, 2)), ("b".into(), normal([w[0]], 3))],
                    g.conv2d(xi, wi, Some(bi), geom)?,
                ))
            },
            true,
        )
    };
    use crate::ops::conv::ConvGeom;
    let pad1 = ConvGeom { padding: [1, 1], ..ConvGeom::default() };
    v.push(conv("conv2d 3x3 64->64 on 1x64x200x176", [1, 64, 200, 176], [64, 64, 3, 3], pad1)?);
    v.push(conv("conv2d 1x1 256->64 on 1x256x100x88", [1, 256, 100, 88], [64, 256, 1, 1], ConvGeom::default())?);
    v.push(conv(
        "conv2d depthwise 5x5 on 1x128x32x32",
        [1, 128, 32, 32],
        [128, 1, 5, 5],
        ConvGeom { padding: [2, 2], groups: 128, ..ConvGeom::default() },
    )?);
    v.push(single(
        "conv_transpose2d 2x2 s2 128->128 on 1x128x50x44",
        |g| {
            let x = g.input("x", DType::F32, [1, 128, 50, 44])?;
            let w = g.input("w", DType::F32, [128, 128, 2, 2])?;
            let b = g.input("b", DType::F32, [128])?;
            let feed = vec![
                ("x".into(), normal([1, 128, 50, 44], 1)),
                ("w".into(), normal([128, 128, 2, 2], 2)),
                ("b".into(), normal([128], 3)),
            ];
            Ok((feed, g.conv_transpose2d(x, w, Some(b), ConvGeom { stride: [2, 2], ..ConvGeom::default() }, [0, 0])?))
        },
        true,
    )?);
    v.push(single(
        "se_gate (pool + excitation) 48x16x32x32, S=4",
        |g| {
            let x = g.input("x", DType::F32, [48, 16, 32, 32])?;
            let w1 = g.input("w1", DType::F32, [4, 16, 1, 1])?;
            let b1 = g.input("b1", DType::F32, [4])?;
            let w2 = g.input("w2", DType::F32, [16, 4, 1, 1])?;
            let b2 = g.input("b2", DType::F32, [16])?;
            let feed = vec![
                ("x".into(), normal([48, 16, 32, 32], 1)),
                ("w1".into(), normal([4, 16, 1, 1], 2)),
                ("b1".into(), normal([4], 3)),
                ("w2".into(), normal([16, 4, 1, 1], 4)),
                ("b2".into(), normal([16], 5)),
            ];
            Ok((feed, g.se_gate(x, w1, b1, w2, b2)?.0))
        },
        false,
    )?);
    v.push(single(
        "se_gate_backward (every gradient of the gate) N=48 C=16 S=4",
        |g| {
            let shapes: [(&str, Vec<usize>); 6] = [
                ("p", vec![48, 16, 1, 1]),
                ("w1", vec![4, 16, 1, 1]),
                ("b1", vec![4]),
                ("w2", vec![16, 4, 1, 1]),
                ("b2", vec![16]),
                ("dg", vec![48, 16, 1, 1]),
            ];
            let mut ins = Vec::new();
            let mut feed = Vec::new();
            for (k, (name, shape)) in shapes.into_iter().enumerate() {
                ins.push(g.input(name, DType::F32, shape.clone())?);
                feed.push((name.to_string(), normal(shape, 10 + k as u64)));
            }
            let grads = g.apply(std::sync::Arc::new(crate::ops::se::SeGateBackward), &ins)?;
            Ok((feed, grads[1]))
        },
        false,
    )?);
    // The backward passes: dx and dW of each case from a given dy.
    let backward = |name: &str, x: [usize; 4], w: [usize; 4], geom: ConvGeom| -> Result<Case> {
        let mut g = Graph::new();
        let xi = g.input("x", DType::F32, x)?;
        let wi = g.input("w", DType::F32, w)?;
        let y = g.conv2d(xi, wi, None, geom)?;
        let ys = g.shape(y).clone();
        let dy = g.input("dy", DType::F32, ys.clone())?;
        let op = g.apply(
            std::sync::Arc::new(crate::ops::conv::Conv2dWeightGrad {
                geom,
                kernel: [w[2], w[3]],
                bias: false,
                force: None,
            }),
            &[xi, dy],
        )?;
        let out_pad =
            |a: usize| (x[2 + a] + 2 * geom.padding[a] - geom.dilation[a] * (w[2 + a] - 1) - 1) % geom.stride[a];
        let dx = g.conv_transpose2d(dy, wi, None, geom, [out_pad(0), out_pad(1)])?;
        g.output("dw", op[0])?;
        g.output("dx", dx)?;
        let inputs = vec![("x".into(), normal(x, 1)), ("w".into(), normal(w, 2)), ("dy".into(), normal(ys, 3))];
        Ok(Case { name: name.to_string(), graph: g, inputs, compute_bound: true, model: false })
    };
    v.push(backward("conv2d 3x3 64->64 backward (dx + dW)", [1, 64, 200, 176], [64, 64, 3, 3], pad1)?);
    v.push(backward("conv2d 1x1 256->64 backward (dx + dW)", [1, 256, 100, 88], [64, 256, 1, 1], ConvGeom::default())?);
    v.push(backward(
        "conv2d depthwise 5x5 backward (dx + dW)",
        [1, 128, 32, 32],
        [128, 1, 5, 5],
        ConvGeom { padding: [2, 2], groups: 128, ..ConvGeom::default() },
    )?);
    let n = 1 << 22;
    v.push(single(
        "add 4M f32",
        |g| {
            let a = g.input("a", DType::F32, [n])?;
            let b = g.input("b", DType::F32, [n])?;
            Ok((vec![("a".into(), normal([n], 1)), ("b".into(), normal([n], 2))], g.add(a, b)?))
        },
        false,
    )?);
    v.push(single(
        "add broadcast [2048,2048]+[2048]",
        |g| {
            let a = g.input("a", DType::F32, [2048, 2048])?;
            let b = g.input("b", DType::F32, [2048])?;
            Ok((vec![("a".into(), normal([2048, 2048], 1)), ("b".into(), normal([2048], 2))], g.add(a, b)?))
        },
        false,
    )?);
    v.push(single(
        "exp 4M f32",
        |g| {
            let a = g.input("a", DType::F32, [n])?;
            Ok((vec![("a".into(), normal([n], 1))], g.exp(a)?))
        },
        false,
    )?);
    v.push(single(
        "sum rows [4096,1024] axis=1",
        |g| {
            let a = g.input("a", DType::F32, [4096, 1024])?;
            Ok((vec![("a".into(), normal([4096, 1024], 1))], g.sum(a, 1, false)?))
        },
        false,
    )?);
    // 3M: one reduction pass takes at most the loop budget's 3.2M elements.
    let m = 3_000_000;
    v.push(single(
        "sum all [3M] (tree)",
        |g| {
            let a = g.input("a", DType::F32, [m])?;
            Ok((vec![("a".into(), normal([m], 1))], g.sum(a, 0, false)?))
        },
        false,
    )?);
    v.push(single(
        "softmax [4096,1000]",
        |g| {
            let a = g.input("a", DType::F32, [4096, 1000])?;
            Ok((vec![("a".into(), normal([4096, 1000], 1))], g.softmax(a, -1)?))
        },
        false,
    )?);
    v.push(single(
        "latency: softmax [8,10]",
        |g| {
            let a = g.input("a", DType::F32, [8, 10])?;
            Ok((vec![("a".into(), normal([8, 10], 1))], g.softmax(a, -1)?))
        },
        false,
    )?);
    v.push(single(
        "latency: softmax [8,10] wide logits",
        |g| {
            let a = g.input("a", DType::F32, [8, 10])?;
            Ok((vec![("a".into(), crate::ops::testdata::uniform([8, 10], -100.0, 100.0, 1))], g.softmax(a, -1)?))
        },
        false,
    )?);
    v.push(single(
        "latency: sum [8,10]",
        |g| {
            let a = g.input("a", DType::F32, [8, 10])?;
            Ok((vec![("a".into(), normal([8, 10], 1))], g.sum(a, -1, false)?))
        },
        false,
    )?);
    v.push(single(
        "permute [64,256,256] (2,0,1)",
        |g| {
            let a = g.input("a", DType::F32, [64, 256, 256])?;
            Ok((vec![("a".into(), normal([64, 256, 256], 1))], g.permute(a, &[2, 0, 1])?))
        },
        false,
    )?);
    v.push(single(
        "gather [100000,64] rows by 50000 idx",
        |g| {
            let a = g.input("a", DType::F32, [100_000, 64])?;
            let i = g.input("i", DType::U32, [50_000])?;
            Ok((
                vec![("a".into(), normal([100_000, 64], 1)), ("i".into(), uints([50_000], 100_000, 3))],
                g.gather(a, i, 0)?,
            ))
        },
        false,
    )?);
    v.push(single(
        "random_normal 4M",
        |g| Ok((vec![], g.random(crate::ops::random::Distribution::Normal { mean: 0.0, std: 1.0 }, [n], 1, 0)?)),
        false,
    )?);
    v.extend(fused_cases()?);
    v.extend(vae_cases()?);
    v.extend(pillarflownet::cases()?);
    v.extend(mv6d::cases()?);
    v.extend(symfm6d::cases()?);
    v.extend(symfm6d_ops::cases()?);
    v.extend(sift::cases()?);
    v.extend(xyz_maps::cases()?);
    v.extend(symmetry::cases()?);
    Ok(v)
}

/// Bytes a case's run reads and writes at least (inputs + outputs).
fn min_bytes(g: &Graph) -> f64 {
    let ins: u64 =
        g.values().iter().filter(|v| v.kind != crate::graph::ValueKind::Intermediate).map(|v| v.info.gpu_bytes()).sum();
    let outs: u64 = g.outputs().iter().map(|(_, v)| g.info(*v).gpu_bytes()).sum();
    (ins + outs) as f64
}

fn flops(g: &Graph) -> f64 {
    g.nodes()
        .iter()
        .map(|n| {
            let ins: Vec<_> = n.inputs.iter().map(|&v| g.info(v).clone()).collect();
            n.op.flops(&ins)
        })
        .sum()
}

/// GPU time per dispatch of one run of a case (entry, workgroups, seconds).
pub fn profile_case(device: &Arc<Device>, case: &Case) -> Result<Vec<crate::graph::gpu::DispatchTime>> {
    profile_dispatches(device, &case.graph, &case.inputs)
}

/// GPU time per dispatch of one run of `graph` on `inputs`.
pub fn profile_dispatches(
    device: &Arc<Device>,
    graph: &Graph,
    inputs: &[(String, Tensor)],
) -> Result<Vec<crate::graph::gpu::DispatchTime>> {
    let plan = Plan::new(graph)?;
    let mut exe = GpuExecutor::new(device.clone(), &plan)?;
    let feed = set_persistent(&mut exe, graph, inputs)?;
    exe.run(&feed)?;
    exe.profile()?; // warm-up
    exe.profile()
}

/// Sets the entries of `inputs` that name parameters or state values (model
/// cases carry their weights that way); returns the rest as the run's feed.
fn set_persistent<'a>(
    exe: &mut GpuExecutor,
    graph: &Graph,
    inputs: &'a [(String, Tensor)],
) -> Result<Vec<(&'a str, &'a Tensor)>> {
    let mut feed = Vec::new();
    for (name, t) in inputs {
        match graph.find(name).map(|v| graph.value(v).kind) {
            Some(crate::graph::ValueKind::Parameter) => exe.set_parameter(name, t)?,
            Some(crate::graph::ValueKind::State) => exe.set_state(name, t)?,
            _ => feed.push((name.as_str(), t)),
        }
    }
    Ok(feed)
}

/// Times one case.
pub fn run_case(device: &Arc<Device>, case: &Case, roof: &Roofline) -> Result<BenchResult> {
    let plan = Plan::new(&case.graph)?;
    let mut exe = GpuExecutor::new(device.clone(), &plan)?;
    let feed = set_persistent(&mut exe, &case.graph, &case.inputs)?;
    exe.run(&feed)?;
    let reps = calibrate(0.25, |r| exe.run_repeated(r))?;
    let seconds = time_per_run(reps, 5, |r| exe.run_repeated(r))?;
    let fl = flops(&case.graph);
    let gflops = (fl > 0.0).then(|| fl / seconds / 1e9);
    let gbytes = Some(min_bytes(&case.graph) / seconds / 1e9);
    let roof_fraction =
        if case.compute_bound { gflops.map(|g| g / roof.fma_gflops) } else { gbytes.map(|b| b / roof.copy_gbs) };
    let accounting = if case.model { Some(account(device, case, &plan, &exe)?) } else { None };
    Ok(BenchResult { name: case.name.clone(), seconds, gflops, gbytes, roof_fraction, accounting })
}

/// The engine's own cost per inference: a compiled 20-node graph on tiny
/// tensors, inputs written, one submit, outputs read back.
pub fn engine_overhead(device: &Arc<Device>) -> Result<BenchResult> {
    let (g, x) = overhead_graph()?;
    let plan = Plan::new(&g)?;
    let mut exe = GpuExecutor::new(device.clone(), &plan)?;
    let seconds = time_per_run(50, 5, |r| {
        for _ in 0..r {
            exe.run(&[("x", &x)])?;
        }
        Ok(())
    })?;
    Ok(BenchResult {
        name: "engine overhead: 20-node graph, one run".into(),
        seconds,
        gflops: None,
        gbytes: None,
        roof_fraction: None,
        accounting: None,
    })
}

/// A chain of 20 small nodes (fill, matmul, add, tanh, five times) over [16, 16] tensors.
pub fn overhead_graph() -> Result<(Graph, Tensor)> {
    let mut g = Graph::new();
    let x = g.input("x", DType::F32, [16, 16])?;
    let mut h = x;
    for i in 0..5 {
        let w = g.fill(0.01 * (i + 1) as f64, DType::F32, [16, 16])?;
        h = g.matmul(h, w)?;
        h = g.add(h, x)?;
        h = g.tanh(h)?;
    }
    g.output("y", h)?;
    if g.nodes().len() != 20 {
        return Err(Error::Invalid(format!("overhead graph has {} nodes", g.nodes().len())));
    }
    Ok((g, normal([16, 16], 7)))
}

/// Fused elementwise kernels: BN-apply + swish as FusionVAE runs it (per-channel
/// operands broadcast over NCHW), and the same chain on full-size operands.
pub fn fused_cases() -> Result<Vec<Case>> {
    let mut v = Vec::new();
    for per_channel in [true, false] {
        let name = if per_channel {
            "fused BN-apply + swish 48x8x32x32 (per-channel operands)"
        } else {
            "fused BN-apply + swish 48x8x32x32 (full-size operands)"
        };
        v.push(single(
            name,
            |g| {
                let x = g.input("x", DType::F32, [48, 8, 32, 32])?;
                let ps: [usize; 4] = if per_channel { [1, 8, 1, 1] } else { [48, 8, 32, 32] };
                let names = ["mean", "invstd", "gamma", "beta"];
                let vals: Vec<crate::ValueId> =
                    names.iter().map(|n| g.input(n, DType::F32, ps)).collect::<Result<_>>()?;
                let t = g.sub(x, vals[0])?;
                let t = g.mul(t, vals[1])?;
                let t = g.mul(vals[2], t)?;
                let t = g.add(t, vals[3])?;
                let y = g.silu(t)?;
                let mut feed = vec![("x".to_string(), normal([48, 8, 32, 32], 1))];
                feed.extend(names.iter().enumerate().map(|(k, n)| (n.to_string(), normal(ps, 2 + k as u64))));
                Ok((feed, y))
            },
            false,
        )?);
    }
    Ok(v)
}

/// The VAE ops (FusionVAE's latent layer and likelihoods) and whole FusionVAE
/// graphs: a training step and a generation pass of the shipped config.
pub fn vae_cases() -> Result<Vec<Case>> {
    use crate::models::fusionvae::{Arch, Config, Size, graph, job};
    let mut v = Vec::new();
    let n = 1 << 20;
    v.push(single(
        "gaussian_sample 1M (Philox + reparameterisation)",
        |g| {
            let mu = g.input("mu", DType::F32, [n])?;
            let ls = g.input("ls", DType::F32, [n])?;
            let off = g.input("off", DType::U32, [2])?;
            let feed = vec![
                ("mu".into(), normal([n], 1)),
                ("ls".into(), normal([n], 2)),
                ("off".into(), Tensor::from_u32([2], vec![7, 0])?),
            ];
            Ok((feed, g.gaussian_sample(mu, ls, off, 1, 0)?))
        },
        false,
    )?);
    v.push(single(
        "gaussian_kl 1M",
        |g| {
            let x: Vec<_> = (0..4).map(|i| g.input(&format!("x{i}"), DType::F32, [n])).collect::<Result<_>>()?;
            let feed = (0..4).map(|i| (format!("x{i}"), normal([n], 10 + i as u64))).collect();
            Ok((feed, g.gaussian_kl(x[0], x[1], x[2], x[3])?))
        },
        false,
    )?);
    v.push(single(
        "bernoulli_nll 1M",
        |g| {
            let l = g.input("l", DType::F32, [n])?;
            let x = g.input("x", DType::F32, [n])?;
            Ok((
                vec![("l".into(), normal([n], 1)), ("x".into(), crate::ops::testdata::uniform([n], 0.0, 1.0, 2))],
                g.bernoulli_nll(l, x)?,
            ))
        },
        false,
    )?);
    v.push(single(
        "logistic_mixture_nll M=10 C=3 on 16x3x32x32",
        |g| {
            let p = g.input("p", DType::F32, [16, 100, 32, 32])?;
            let x = g.input("x", DType::F32, [16, 3, 32, 32])?;
            let feed = vec![
                ("p".into(), normal([16, 100, 32, 32], 1)),
                ("x".into(), crate::ops::testdata::uniform([16, 3, 32, 32], 0.0, 1.0, 2)),
            ];
            Ok((feed, g.logistic_mixture_nll(p, x, 10, 256)?))
        },
        false,
    )?);
    let cfg = Config::new(crate::data::fusion::FusionKind::Mnist, Arch::FusionVae, Size::PAPER, 800)?;
    let tasks: Vec<_> = {
        let src = crate::data::fusion::FusionSource::load(cfg.dataset, crate::data::mnist::Split::Test)?;
        (0..50).map(|i| src.task(1, i, None)).collect()
    };
    let mut train = graph::build(&cfg, graph::Mode::Train, 16)?;
    let mut feed = job::task_inputs(&tasks[..16], 2, 0, true)?;
    for (name, value) in [(graph::BETA, 1.0f32), (graph::BALANCE, 0.0), (crate::train::optimizer::LR_INPUT, 0.0)] {
        let shape =
            if name == crate::train::optimizer::LR_INPUT { crate::Shape::new([1]) } else { crate::Shape::scalar() };
        feed.push((name.to_string(), Tensor::from_f32(shape, vec![value])?));
    }
    let params = std::mem::take(&mut train.init);
    v.push(model_case("fusionvae paper: training step, batch 16, K=2", train.graph, feed, params)?);
    let mut generate = graph::build(&cfg, graph::Mode::Generate, 50)?;
    let params = std::mem::take(&mut generate.init);
    let feed = job::task_inputs(&tasks, 2, 0, false)?;
    v.push(model_case("fusionvae paper: generation, batch 50, K=2", generate.graph, feed, params)?);
    Ok(v)
}

/// A whole model graph as a case: parameters and state become inputs' peers
/// through `Case::inputs` (the bench sets them before timing).
pub(crate) fn model_case(
    name: &str,
    graph: Graph,
    inputs: Vec<(String, Tensor)>,
    params: Vec<(String, Tensor)>,
) -> Result<Case> {
    let mut all = inputs;
    all.extend(params);
    Ok(Case { name: name.to_string(), graph, inputs: all, compute_bound: true, model: true })
}
