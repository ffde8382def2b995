//! PillarFlowNet as bench cases: a training step of the tiny config and
//! forward passes of both configs on a simulated frame pair (run `percept
//! bench --filter pillarflownet --profile` for every dispatch's time).

use super::{Case, model_case, single};
use crate::Result;
use crate::models::pillarflownet::frames::{FramePair, network_inputs, training_inputs};
use crate::models::pillarflownet::graph::{self, Purpose};
use crate::models::pillarflownet::{Config, Mode};
use crate::tensor::Tensor;

/// The simulated pair every case runs on (cropped).
pub fn bench_pair() -> FramePair {
    let mut pair = FramePair::simulated(7, 0, 0);
    pair.crop();
    pair
}

/// The anchor ops at PillarFlowNet's sizes, and the sorted scatter-add of its flow gather's backward.
fn op_cases() -> Result<Vec<Case>> {
    use crate::ops::anchors::scene_sample;
    use crate::ops::testdata::{normal, uints};
    use crate::tensor::DType;
    let mut v = Vec::new();
    let (anchors, gt) = scene_sample(88, 100, 40, 24, 7);
    let a = anchors.dims()[0];
    let (an, gtc) = (anchors.clone(), gt.clone());
    v.push(single(
        &format!("anchor_targets {a} anchors x 64 boxes"),
        move |g| {
            let x = g.input("a", DType::F32, [a, 7])?;
            let y = g.input("g", DType::F32, [64, 7])?;
            Ok((vec![("a".into(), an), ("g".into(), gtc)], g.anchor_targets(x, y, 0.6, 0.45)?.2))
        },
        false,
    )?);
    let (an, boxes) = (anchors.clone(), gt.clone());
    v.push(single(
        &format!("box_encode {a}"),
        move |g| {
            let x = g.input("a", DType::F32, [a, 7])?;
            let b = g.input("b", DType::F32, [a, 7])?;
            // Every anchor against the first box (any box row works for the cost).
            let rows: Vec<f32> = (0..a).flat_map(|_| boxes.as_f32().expect("f32")[..7].to_vec()).collect();
            Ok((vec![("a".into(), an), ("b".into(), Tensor::from_f32([a, 7], rows)?)], g.box_encode(x, b)?))
        },
        false,
    )?);
    let an = anchors.clone();
    v.push(single(
        &format!("box_decode {a}"),
        move |g| {
            let x = g.input("a", DType::F32, [a, 7])?;
            let r = g.input("r", DType::F32, [a, 7])?;
            Ok((vec![("a".into(), an), ("r".into(), normal([a, 7], 8))], g.box_decode(x, r)?))
        },
        false,
    )?);
    v.push(single(
        &format!("box_residual_delta {a}"),
        move |g| {
            let p = g.input("p", DType::F32, [a, 7])?;
            let t = g.input("t", DType::F32, [a, 7])?;
            Ok((vec![("p".into(), normal([a, 7], 9)), ("t".into(), normal([a, 7], 10))], g.box_residual_delta(p, t)?))
        },
        false,
    )?);
    v.push(single(
        "scatter-add sorted [35200, 3] <- 131072 rows (flow gather backward)",
        |g| {
            let d = g.input("d", DType::F32, [35_200, 3])?;
            let i = g.input("i", DType::U32, [131_072])?;
            let u = g.input("u", DType::F32, [131_072, 3])?;
            let feed = vec![
                ("d".into(), normal([35_200, 3], 11)),
                ("i".into(), uints([131_072], 35_200, 12)),
                ("u".into(), normal([131_072, 3], 13)),
            ];
            Ok((feed, g.scatter(d, i, u, 0, true)?))
        },
        false,
    )?);
    Ok(v)
}

pub fn cases() -> Result<Vec<Case>> {
    let pair = bench_pair();
    let mut v = op_cases()?;
    let tiny = Config::new("tiny", Mode::MultiTask)?;
    let mut train = graph::build(&tiny, Purpose::Train)?;
    let mut feed = training_inputs(&tiny, &pair)?;
    feed.push((crate::train::optimizer::LR_INPUT.to_string(), Tensor::from_f32([1], vec![0.0])?));
    let params = std::mem::take(&mut train.init);
    v.push(model_case("pillarflownet tiny: training step (MT)", train.graph, feed, params)?);
    for size in ["tiny", "paper"] {
        let cfg = Config::new(size, Mode::MultiTask)?;
        let mut infer = graph::build(&cfg, Purpose::Infer)?;
        let feed = network_inputs(&cfg, &pair)?;
        let params = std::mem::take(&mut infer.init);
        v.push(model_case(&format!("pillarflownet {size}: forward + decoding + NMS"), infer.graph, feed, params)?);
    }
    Ok(v)
}

/// One config's forward pass split by stage (GPU time of its dispatches,
/// from timestamp queries), its wall-clock time per run (inputs written,
/// one submit, outputs read back) and the memory plan's intermediate bytes.
pub struct StageReport {
    pub config: &'static str,
    pub grid: (usize, usize),
    pub stages: Vec<(&'static str, f64)>,
    pub wall_seconds: f64,
    pub planned_bytes: u64,
    pub unshared_bytes: u64,
    pub dispatches: usize,
    pub parameters: usize,
}

pub fn stage_reports(device: &std::sync::Arc<crate::Device>) -> Result<Vec<StageReport>> {
    use crate::graph::{GpuExecutor, Plan};
    let pair = bench_pair();
    let mut out = Vec::new();
    for size in ["tiny", "paper"] {
        let cfg = Config::new(size, Mode::MultiTask)?;
        let built = graph::build(&cfg, Purpose::Infer)?;
        let plan = Plan::new(&built.graph)?;
        let mut exe = GpuExecutor::new(device.clone(), &plan)?;
        crate::train::trainer::set_values(&mut exe, &built.init)?;
        let inputs = network_inputs(&cfg, &pair)?;
        let feed: Vec<(&str, &Tensor)> = inputs.iter().map(|(n, t)| (n.as_str(), t)).collect();
        exe.run(&feed)?;
        let runs = if size == "tiny" { 5 } else { 2 };
        let t0 = std::time::Instant::now();
        for _ in 0..runs {
            exe.run(&feed)?;
        }
        let wall_seconds = t0.elapsed().as_secs_f64() / runs as f64;
        let times = exe.profile()?;
        let mut stages: Vec<(&'static str, f64)> = graph::STAGES.iter().map(|s| (*s, 0.0)).collect();
        for t in &times {
            let node = plan.origin(plan.gpu_schedule()[t.step]).0;
            let stage = graph::stage_of(&built.stages, node, t.op);
            if let Some(e) = stages.iter_mut().find(|(s, _)| *s == stage) {
                e.1 += t.seconds;
            }
        }
        let (planned_bytes, unshared_bytes) = plan.memory_report();
        out.push(StageReport {
            config: cfg.size,
            grid: cfg.dims(),
            stages,
            wall_seconds,
            planned_bytes,
            unshared_bytes,
            dispatches: times.len(),
            parameters: built.parameters,
        });
    }
    Ok(out)
}
