//! What `percept train pillarflownet`, `percept eval pillarflownet` and
//! `percept infer pillarflownet` do, behind the command line's parsing.

use super::curve::HeldOut;
use super::detect::Detector;
use super::frames::{FramePair, Object};
use super::graph::{self, Purpose};
use super::job::TrainJob;
use super::{Config, Mode, eval, picture};
use crate::data::kitti::{self, Box7, Label};
use crate::fsutil::write_atomic;
use crate::graph::{AnyExecutor, Plan};
use crate::models::cli_support::{adapter_label, bar};
use crate::tensor::Tensor;
use crate::{Device, Error, Result};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The largest `--ego-augment`: a shift beyond the crop's margin would move
/// much of the second sweep out of the pillar grid.
pub const MAX_EGO_AUGMENT: f32 = 5.0;

pub struct TrainArgs {
    pub data: PathBuf,
    pub config: String,
    pub mode: String,
    pub epochs: usize,
    pub lr: f32,
    pub seed: u64,
    pub no_augment: bool,
    /// The ego-motion shift's range in metres (0: off).
    pub ego_augment: f32,
    pub max_pairs: Option<usize>,
    pub global_context: bool,
    pub out: Option<PathBuf>,
    pub metrics: Option<PathBuf>,
    pub resume: Option<PathBuf>,
    /// Held-out evaluation every this many epochs on the first `eval_pairs` pairs of `eval_data`.
    pub eval_every: Option<usize>,
    pub eval_data: PathBuf,
    pub eval_pairs: usize,
}

pub fn train(args: &TrainArgs, device: Option<Arc<Device>>) -> Result<()> {
    if args.epochs == 0 {
        return Err(Error::Invalid("--epochs must be positive".into()));
    }
    if !(0.0..=MAX_EGO_AUGMENT).contains(&args.ego_augment) {
        return Err(Error::Invalid(format!(
            "--ego-augment is a range in metres, 0 to {MAX_EGO_AUGMENT}, got {}",
            args.ego_augment
        )));
    }
    if args.ego_augment > 0.0 && args.no_augment {
        return Err(Error::Invalid("--ego-augment is an augmentation: it cannot go with --no-augment".into()));
    }
    if args.max_pairs == Some(0) {
        return Err(Error::Invalid("--max-pairs must be positive (it limits the training pairs)".into()));
    }
    let mut cfg = Config::new(&args.config, Mode::parse(&args.mode)?)?;
    cfg.seed = args.seed;
    cfg.global_context = args.global_context;
    if args.eval_every.is_some() && args.metrics.is_none() {
        return Err(Error::Invalid("--eval-every writes the learning curve to the --metrics log: give one".into()));
    }
    let out = args.out.clone().unwrap_or_else(|| {
        PathBuf::from("runs").join(format!("pillarflownet-{}-{}.safetensors", cfg.size, cfg.mode.name()))
    });
    crate::fsutil::check_writable_file(&out, "the checkpoint (--out)")?;
    let built = graph::build(&cfg, Purpose::Train)?;
    let (nx, ny) = cfg.dims();
    println!(
        "training PillarFlowNet {} ({}, {} parameters; {nx} x {ny} pillars of {} m, {} anchors) on {} with {}: {} \
            epochs, Adam {} x0.85 every 10 epochs, seed {}{}",
        cfg.label(),
        cfg.mode.label(),
        built.parameters,
        cfg.pillar,
        cfg.anchors(),
        args.data.display(),
        adapter_label(device.as_ref()),
        args.epochs,
        args.lr,
        cfg.seed,
        if args.ego_augment > 0.0 { format!(", ego-motion shift up to {} m", args.ego_augment) } else { String::new() }
    );
    let plan = Plan::new(&built.graph)?;
    let mut exe = AnyExecutor::new(device.as_ref(), &plan)?;
    let job = TrainJob {
        cfg,
        data: args.data.clone(),
        epochs: args.epochs,
        lr: args.lr,
        augment: !args.no_augment,
        ego_shift: args.ego_augment,
        limit: args.max_pairs,
        out: out.clone(),
        metrics: args.metrics.clone(),
        resume: args.resume.clone(),
        progress: true,
        held_out: args.eval_every.map(|every_epochs| HeldOut {
            every_epochs,
            data: args.eval_data.clone(),
            pairs: args.eval_pairs,
            device: device.clone(),
        }),
    };
    let outcome = job.run(&mut exe, |s| println!("{s}"))?;
    let first = outcome.losses.iter().take(20).sum::<f32>() / outcome.losses.len().clamp(1, 20) as f32;
    let last = outcome.losses.iter().rev().take(20).sum::<f32>() / outcome.losses.len().clamp(1, 20) as f32;
    println!(
        "trained {} steps in {:.0} s ({:.2} s per pair); loss over the first and last 20 steps {first:.4} -> \
            {last:.4}; wrote {}",
        outcome.losses.len(),
        outcome.seconds,
        outcome.seconds / outcome.losses.len().max(1) as f64,
        out.display()
    );
    Ok(())
}

pub struct EvalArgs {
    pub weights: Vec<PathBuf>,
    pub data: PathBuf,
    pub max_pairs: Option<usize>,
    pub json: bool,
    pub no_baselines: bool,
    pub picture: Option<PathBuf>,
}

pub fn evaluate(args: &EvalArgs, device: Option<Arc<Device>>) -> Result<()> {
    if args.max_pairs == Some(0) {
        return Err(Error::Invalid("--max-pairs must be positive (it limits the pairs evaluated)".into()));
    }
    let set = super::frames::PairSet::open(&args.data)?;
    if set.pairs.is_empty() {
        return Err(Error::file(&args.data, "holds no frame pairs to evaluate"));
    }
    let n = args.max_pairs.unwrap_or(set.pairs.len()).min(set.pairs.len());
    let b = bar(n, "pairs");
    let report = eval::evaluate(&args.weights, &set, args.max_pairs, !args.no_baselines, device.as_ref(), |d, _| {
        b.set_position(d as u64)
    })?;
    b.finish_and_clear();
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report.json()).map_err(|e| Error::Invalid(e.to_string()))?);
    } else {
        print!("{}", report.tables());
        println!(
            "\ntime per pair on {} (network: submit to read-back, host crop and post-processing excluded):",
            adapter_label(device.as_ref())
        );
        for m in &report.methods {
            if m.ms_per_pair > 0.0 {
                println!("  {:<40} {:.0} ms", m.method, m.ms_per_pair);
            }
        }
    }
    if let Some(path) = &args.picture {
        let (pair, p) = report.first.as_ref().ok_or_else(|| Error::Invalid("--picture needs a --weights".into()))?;
        let boxes: Vec<Box7> = p.detections.iter().map(|d| d.bbox).collect();
        let (truth, _) = pair.vehicles();
        picture::write(path, &pair.points0, &p.flow, &boxes, Some((&pair.flow, &truth)))?;
        if !args.json {
            println!("wrote {} (pair {}: ground truth left, prediction right)", path.display(), pair.name);
        }
    }
    Ok(())
}

/// Ground-truth boxes from a label file: KITTI object format (15 fields, 16
/// with a score) or tracking format (17/18; the lines of `frame`).
pub fn read_gt(path: &Path, frame: usize, calib: &kitti::Calib) -> Result<Vec<Box7>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let object_format =
        text.lines().find(|l| !l.trim().is_empty()).is_some_and(|l| matches!(l.split_whitespace().count(), 15 | 16));
    let text = if object_format {
        text.lines()
            .map(|l| if l.trim().is_empty() { String::new() } else { format!("{frame} -1 {l}") })
            .collect::<Vec<_>>()
            .join("\n")
    } else {
        text
    };
    let labels = kitti::parse_labels(&text, &path.display().to_string())?;
    Ok(labels.iter().filter(|l| l.frame == frame && l.is_vehicle()).map(|l| calib.label_to_box(l)).collect())
}

pub struct InferArgs {
    pub weights: PathBuf,
    pub frames: Vec<PathBuf>,
    pub out: PathBuf,
    pub gt: Option<PathBuf>,
    pub gt_frame: usize,
    pub calib: Option<PathBuf>,
}

pub fn infer(args: &InferArgs, device: Option<Arc<Device>>) -> Result<()> {
    if args.frames.len() != 2 {
        return Err(Error::Invalid(format!(
            "infer takes two sweeps (--frame t0.bin --frame t1.bin), got {}",
            args.frames.len()
        )));
    }
    let sweep0 = kitti::read_velodyne(&args.frames[0])?;
    let sweep1 = kitti::read_velodyne(&args.frames[1])?;
    let calib = match &args.calib {
        Some(p) => kitti::read_calib(p)?,
        None => kitti::default_calib(),
    };
    let gt = args.gt.as_ref().map(|p| read_gt(p, args.gt_frame, &calib)).transpose()?;
    let mut det = Detector::load(&args.weights, device.as_ref())?;
    // Remember which file rows survive the crop, to write the flow back in file order.
    let inside: Vec<usize> = (0..sweep0.len())
        .filter(|&i| (0..3).all(|a| sweep0[i][a] >= super::RANGE[a] && sweep0[i][a] < super::RANGE[a + 3]))
        .collect();
    let mut pair = FramePair {
        name: args.frames[0].display().to_string(),
        points0: sweep0.clone(),
        points1: sweep1,
        flow: vec![[0.0; 3]; sweep0.len()],
        dynamic: vec![false; sweep0.len()],
        objects: Vec::<Object>::new(),
    };
    pair.crop();
    if pair.points0.is_empty() || pair.points1.is_empty() {
        return Err(Error::Invalid(format!(
            "no points of {} lie in the crop [0, 70.4] x [-40, 40] x [-3, 1] m (LiDAR frame: x forward, z up, sensor \
                at the origin)",
            if pair.points0.is_empty() { args.frames[0].display() } else { args.frames[1].display() }
        )));
    }
    let subsampled = pair.points0.len() > det.cfg.max_points;
    pair.limit(det.cfg.max_points);
    let t0 = std::time::Instant::now();
    let pred = det.predict(&pair)?;
    let ms = t0.elapsed().as_secs_f64() * 1e3;
    // boxes.txt, flow.npy and bev.png as one set: all of this run's, or the previous ones.
    let set = crate::fsutil::OutputSet::create(&args.out)?;
    // Boxes in KITTI object label format (camera coordinates via the calibration), with scores.
    let mut text = String::new();
    for d in &pred.detections {
        let l: Label = calib.box_to_label(&d.bbox, 0, -1, "Car", Some(d.score));
        text.push_str(&kitti::format_label(&l, false));
        text.push('\n');
    }
    write_atomic(&set.path("boxes.txt")?, text.as_bytes())?;
    // Flow per row of t0.bin; NaN outside the crop (and for rows the subsampling dropped).
    let mut flow = vec![f32::NAN; sweep0.len() * 3];
    if det.cfg.mode.flows() && !subsampled {
        for (k, &row) in inside.iter().enumerate() {
            flow[3 * row..3 * row + 3].copy_from_slice(&pred.flow[k]);
        }
    }
    crate::npy::write(&set.path("flow.npy")?, &Tensor::from_f32([sweep0.len(), 3], flow)?)?;
    let boxes: Vec<Box7> = pred.detections.iter().map(|d| d.bbox).collect();
    let gt_flow = vec![[0.0f32; 3]; 0];
    let truth = gt.as_ref().map(|g| (gt_flow.as_slice(), g.as_slice()));
    picture::write(&set.path("bev.png")?, &pair.points0, &pred.flow, &boxes, truth)?;
    let (boxes_path, flow_path, bev_path) =
        (set.final_path("boxes.txt"), set.final_path("flow.npy"), set.final_path("bev.png"));
    set.commit()?;
    println!(
        "{} detections and the flow of the {} of {} points in the crop, in {ms:.0} ms on {}; wrote {}, {} and {}",
        pred.detections.len(),
        pred.flow.len(),
        sweep0.len(),
        adapter_label(device.as_ref()),
        boxes_path.display(),
        flow_path.display(),
        bev_path.display()
    );
    if subsampled {
        println!(
            "note: more than {} points in the crop; the network saw a subset and flow.npy is NaN for every row",
            det.cfg.max_points
        );
    }
    Ok(())
}
