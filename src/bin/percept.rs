//! The `percept` command line: info, op, conformance, bench, the models' commands, symmetries.

use clap::{Parser, Subcommand};
use percept::conformance::{self, SampleResult};
use percept::data::symmetry_search::{self, SearchOptions};
use percept::device::{Device, DeviceOptions};
use percept::graph::{AnyExecutor, Executor, Graph, Plan};
use percept::models::cli_support::backend_device;
use percept::models::{digits_mlp, fusionvae, mv6d, pillarflownet, symfm6d};
use percept::ops::{self, Attrs};
use percept::{Error, Result, Tensor, bench, npy, progress};
use serde_json::json;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

#[derive(Parser)]
#[command(
    name = "percept",
    version,
    about = "A GPU compute engine of hand-written WGSL kernels for sensor-fusion perception models"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// `percept train fusionvae` options.
#[derive(clap::Args)]
struct FusionTrainArgs {
    /// fusionvae: fusion-mnist (bundled), fusion-fashion or fusion-occlusion (need `make fashion-mnist`).
    #[arg(long, default_value = "fusion-mnist")]
    dataset: String,
    /// fusionvae: fusionvae, cvae, cvae-s, fcn or fcn-s.
    #[arg(long, default_value = "fusionvae")]
    arch: String,
    /// fusionvae: max-add, mean-add, bayes-add, max-all, mean-all or bayes-all (Table 5.6).
    #[arg(long, default_value = "max-add")]
    agg: String,
    /// fusionvae: y (q(z|y)) or xy (q(z|x,y)) (Table 5.5), or residual (q(z|y) as NVAE's residual normal on the prior).
    #[arg(long, default_value = "y")]
    posterior: String,
    /// fusionvae: bernoulli, or logistic[M] (discretised logistic mixture).
    #[arg(long, default_value = "bernoulli")]
    likelihood: String,
    /// tiny or paper (fusionvae: Table 5.1's latent groups, default paper; pillarflownet: default tiny).
    #[arg(long)]
    config: Option<String>,
    /// fusionvae: optimizer steps.
    #[arg(long, default_value_t = 2000)]
    steps: usize,
}

/// `percept train pillarflownet` options.
#[derive(clap::Args)]
struct PillarTrainArgs {
    /// pillarflownet: a KITTI tracking directory (velodyne/, label_02/, calib/, oxts/), e.g. from `percept
    /// synth-lidar`.
    #[arg(long)]
    data: Option<PathBuf>,
    /// pillarflownet: mt (multi-task), det or flow (single task).
    #[arg(long, default_value = "mt")]
    mode: String,
    /// pillarflownet: train without mirroring, rotation and object pasting.
    #[arg(long)]
    no_augment: bool,
    /// pillarflownet: also shift the second sweep's sensor by a random planar motion, up to this many metres
    /// along the driving direction (a quarter across, 0.01 rad of yaw per metre), so the static flow must be read
    /// from the sweeps, not from the few speeds a training set drives at; 0: off (not in the dissertation).
    #[arg(long, default_value_t = 0.0)]
    ego_augment: f32,
    /// pillarflownet: use only this many (shuffled) pairs per epoch.
    #[arg(long)]
    max_pairs: Option<usize>,
    /// pillarflownet: add the global-context branch to the flow head (the sweep's mean feature, so that every
    /// pillar can read the ego-motion from the whole sweep; not in the dissertation's Fig. 3.5).
    #[arg(long)]
    global_context: bool,
}

/// Held-out evaluation during training: the learning curve, into the --metrics log.
#[derive(clap::Args)]
struct CurveArgs {
    /// Evaluate on held-out data every N steps (fusionvae; a multiple of 50) or epochs (pillarflownet), and after
    /// the last; the numbers go to the --metrics log (`percept curves` draws them).
    #[arg(long, value_name = "N")]
    eval_every: Option<usize>,
    /// fusionvae: test targets of the held-out evaluation.
    #[arg(long, default_value_t = 100)]
    eval_images: usize,
    /// fusionvae: samples per task of the held-out evaluation.
    #[arg(long, default_value_t = 10)]
    eval_samples: usize,
    /// pillarflownet: the held-out KITTI tracking directory (default data/lidar/test).
    #[arg(long)]
    eval_data: Option<PathBuf>,
    /// pillarflownet: frame pairs of the held-out evaluation (the first ones).
    #[arg(long, default_value_t = 10)]
    eval_pairs: usize,
}

#[derive(clap::Args)]
struct PoseTrainArgs {
    /// mv6d: views per sample (the camera lists of sec. 4.6.3); several, e.g. 1,2,3,4, take turns step by step.
    #[arg(long, value_delimiter = ',')]
    views: Vec<usize>,
    /// mv6d: use only the first this many scenes of the split.
    #[arg(long)]
    max_scenes: Option<usize>,
    /// mv6d: start from this checkpoint's weights with a fresh optimizer (fine-tuning; --resume continues a run
    /// instead).
    #[arg(long, conflicts_with = "resume")]
    init: Option<PathBuf>,
    /// symfm6d: train with the plain keypoint loss (the identity alone in eq. 4.5) instead of the symmetry-aware one.
    #[arg(long)]
    no_symmetry_loss: bool,
}

// Parsed once per process: the size difference of its variants does not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Subcommand)]
enum Command {
    /// The adapter: name, driver, backend, device type, limits, features.
    Info {
        #[arg(long)]
        json: bool,
    },
    /// Runs one op on .npy inputs and writes DIR/out0.npy, DIR/out1.npy, ...
    Op {
        /// The op (see --list).
        name: Option<String>,
        /// Input files in the op's documented order.
        #[arg(long = "in", value_name = "FILE.npy")]
        inputs: Vec<PathBuf>,
        /// Attribute NAME=VALUE (integers, floats, true/false, comma-separated lists).
        #[arg(long = "attr", value_name = "NAME=VALUE")]
        attrs: Vec<String>,
        /// Output directory.
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// gpu (default) or cpu (the reference).
        #[arg(long, default_value = "gpu")]
        backend: String,
        /// Print every op with its inputs, outputs and attributes.
        #[arg(long)]
        list: bool,
    },
    /// Runs every op's samples on this adapter against the CPU reference.
    Conformance {
        /// Only samples whose op or name contains this.
        #[arg(long)]
        filter: Option<String>,
        #[arg(long)]
        json: bool,
        /// Also list the slowest samples (warm GPU run, submit included).
        #[arg(long)]
        timings: bool,
    },
    /// Trains a model and checkpoints it after every epoch (fusionvae: every 50 steps).
    Train {
        /// The model: digits-mlp, fusionvae, pillarflownet, mv6d or symfm6d.
        model: String,
        /// digits-mlp: epochs over the training split.
        #[arg(long)]
        epochs: Option<usize>,
        #[arg(long)]
        batch: Option<usize>,
        /// digits-mlp: Adam's learning rate.
        #[arg(long)]
        lr: Option<f32>,
        /// digits-mlp: hidden units.
        #[arg(long)]
        hidden: Option<usize>,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Checkpoint written after every epoch (default runs/MODEL.safetensors; fusionvae:
        /// runs/ARCH-DATASET.safetensors); the shipped weights/ change only when named here.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Metrics as JSON lines (appended).
        #[arg(long)]
        metrics: Option<PathBuf>,
        /// Continue from a checkpoint of the same run.
        #[arg(long)]
        resume: Option<PathBuf>,
        #[arg(long, default_value = "gpu")]
        backend: String,
        #[command(flatten)]
        fusion: FusionTrainArgs,
        #[command(flatten)]
        pillar: PillarTrainArgs,
        #[command(flatten)]
        pose: PoseTrainArgs,
        #[command(flatten)]
        curve: CurveArgs,
    },
    /// Evaluates a trained model on its test split.
    Eval {
        /// The model: digits-mlp, fusionvae, pillarflownet, mv6d or symfm6d.
        model: String,
        /// Checkpoint to read (default weights/MODEL.safetensors); fusionvae takes several for one table.
        #[arg(long)]
        weights: Vec<PathBuf>,
        #[arg(long, default_value = "gpu")]
        backend: String,
        /// fusionvae: fusion-mnist, fusion-fashion or fusion-occlusion (default: the checkpoint's).
        #[arg(long)]
        dataset: Option<String>,
        /// fusionvae: samples per task for the NLL and MSE_min.
        #[arg(long, default_value_t = 10)]
        samples: usize,
        /// fusionvae: test targets (spread evenly over the test split).
        #[arg(long, default_value_t = 100)]
        images: usize,
        /// fusionvae: print the table as JSON.
        #[arg(long)]
        json: bool,
        /// fusionvae: also write a Fig. 5.3-style PNG (one per checkpoint); pillarflownet: a BEV of the first pair.
        #[arg(long)]
        picture: Option<PathBuf>,
        /// pillarflownet: a KITTI tracking directory (the test split).
        #[arg(long)]
        data: Option<PathBuf>,
        /// pillarflownet: evaluate only the first this many pairs.
        #[arg(long)]
        max_pairs: Option<usize>,
        /// pillarflownet: leave out the zero-flow and ICP baselines; mv6d: the single-view and late-fusion ones.
        #[arg(long)]
        no_baselines: bool,
        /// mv6d: view counts to evaluate, e.g. 1,2,3 (default: every view of the scenes).
        #[arg(long, value_delimiter = ',')]
        views: Vec<usize>,
        /// mv6d: evaluate only the first this many test scenes.
        #[arg(long)]
        max_scenes: Option<usize>,
        /// mv6d: run the single-view and late-fusion baselines with this separately trained single-view network (e.g.
        /// trained with --views 1) instead of the evaluated weights.
        #[arg(long, conflicts_with = "no_baselines")]
        baseline_weights: Option<PathBuf>,
        /// symfm6d: the same network trained without the symmetry loss (the FFB6D-like and "no sym. loss" columns).
        #[arg(long)]
        plain_weights: Option<PathBuf>,
        /// symfm6d: an MV6D checkpoint of the same objects for the MV6D column.
        #[arg(long)]
        mv6d_weights: Option<PathBuf>,
    },
    /// Runs a trained model on your own data: pillarflownet on two KITTI velodyne sweeps.
    Infer {
        /// The model: pillarflownet.
        model: String,
        #[arg(long)]
        weights: Option<PathBuf>,
        /// A KITTI velodyne .bin (float32 x, y, z, reflectance); twice: t0 then t1.
        #[arg(long = "frame", value_name = "FILE.bin")]
        frames: Vec<PathBuf>,
        /// Output directory: boxes.txt (KITTI labels with scores), flow.npy, bev.png.
        #[arg(long)]
        out: PathBuf,
        /// Ground-truth labels to draw beside the prediction (KITTI object or tracking format).
        #[arg(long)]
        gt: Option<PathBuf>,
        /// The frame of a tracking-format --gt file.
        #[arg(long, default_value_t = 0)]
        gt_frame: usize,
        /// KITTI calibration (Tr_velo_cam, R_rect) for the camera-frame labels; default KITTI's usual mount.
        #[arg(long)]
        calib: Option<PathBuf>,
        #[arg(long, default_value = "gpu")]
        backend: String,
    },
    /// Completes up to three corrupted images with a FusionVAE checkpoint.
    Fuse {
        #[arg(long)]
        weights: PathBuf,
        /// An input image (PNG or any common format, any size; converted to 32x32 grey). Up to three; none samples the
        /// prior.
        #[arg(long = "in", value_name = "IMAGE")]
        inputs: Vec<PathBuf>,
        #[arg(long, default_value_t = 4)]
        samples: usize,
        /// Scales the prior's standard deviations (NVAE's sampling temperature): below 1 gives cleaner, less varied
        /// samples; 1 samples the model's prior, as `eval` does.
        #[arg(long, default_value_t = 1.0)]
        temperature: f32,
        /// The output grid (PNG): the inputs, then the samples.
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value = "gpu")]
        backend: String,
    },
    /// Simulates LiDAR sequences (64-beam sensor, moving traffic, ego-motion) in the KITTI tracking layout.
    SynthLidar {
        /// Output directory (gets velodyne/, label_02/, calib/, oxts/).
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 4)]
        sequences: usize,
        /// Sweeps per sequence (10 Hz).
        #[arg(long, default_value_t = 10)]
        frames: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Index of the first sequence (its folder name): a test split can continue after the training one.
        #[arg(long, default_value_t = 0)]
        first: usize,
    },
    /// Estimates the 6D pose of every object of a BOP scene from several RGB-D views (MV6D).
    Pose {
        /// mv6d or symfm6d (default: the one the weights are of).
        #[arg(long)]
        model: Option<String>,
        /// An mv6d or symfm6d checkpoint (default weights/MODEL-tiny.safetensors, MODEL mv6d when --model is not
        /// given).
        #[arg(long)]
        weights: Option<PathBuf>,
        /// A scene directory of a BOP dataset (DATASET/SPLIT/000123) with known camera poses.
        #[arg(long)]
        scene: PathBuf,
        /// The views to fuse, the first is the reference camera, e.g. 0,1,2.
        #[arg(long, value_delimiter = ',', default_value = "0,1,2")]
        views: Vec<usize>,
        /// Output directory: results.csv (BOP results format) and overlay_IM.png per view.
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value = "gpu")]
        backend: String,
    },
    /// Renders multi-view RGB-D pose scenes (YCB-like objects settled by physics) as a BOP dataset.
    SynthRgbd {
        /// Output directory (gets models/, train/, test/, camera.json).
        #[arg(long)]
        out: PathBuf,
        /// fixcam (3 fixed cameras), wigglecam (fixcam with displaced cameras), movingcam (4 cameras, one per
        /// quadrant), symmovcam (movingcam with 8-16 of all 22 objects).
        #[arg(long, default_value = "fixcam")]
        preset: String,
        #[arg(long, default_value_t = 10)]
        scenes: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Image size WIDTHxHEIGHT (YCB-Video's intrinsics scaled).
        #[arg(long, default_value = "640x480")]
        size: String,
        /// Write only the train or the test scenes (the same ones a full run writes there).
        #[arg(long)]
        only: Option<String>,
        /// Also write a contact sheet of the first scene written (RGB, depth, masks of every view) as PNG.
        #[arg(long)]
        picture: Option<PathBuf>,
        /// The object ids scenes hold instead of the preset's (symmovcam draws 8-16 of them), e.g. 1,2,22: 1-21
        /// YCB-Video's, 22 the Stanford bunny.
        #[arg(long, value_delimiter = ',')]
        objects: Vec<u32>,
    },
    /// Adds SyMFM6D's SIFT-FPS keypoints to a BOP dataset: models/keypoints_sift.json from models/obj_*.ply.
    Keypoints {
        /// The dataset directory (models/obj_NNNNNN.ply in mm; vertex colours are the texture).
        #[arg(long, value_name = "DIR")]
        data: PathBuf,
        /// Also draw four views of some models with their SIFT detections and keypoints as PNG.
        #[arg(long)]
        picture: Option<PathBuf>,
        /// The object ids the picture shows (default: the first three), e.g. 1,10,22.
        #[arg(long, value_delimiter = ',')]
        show: Vec<u32>,
    },
    /// Estimates each model's symmetries by gradient descent on ADD-S (SyMFM6D, sec. 4.5.6) and writes them
    /// models_info.json-shaped.
    Symmetries {
        /// A BOP dataset directory (reads models/obj_*.ply, millimetres, with vertex colours).
        #[arg(long)]
        data: PathBuf,
        /// Output file (default DATA/models/models_info_estimated.json; the dataset's models_info.json is
        /// overwritten only when this names it).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Only these object ids, e.g. 1,13,16.
        #[arg(long, value_delimiter = ',')]
        objects: Vec<u32>,
        /// A rotation is a symmetry when its ADD-S exceeds the sampling floor by less than this, in diameters
        /// (the coarse stage keeps candidates below 5 times this, at least 0.02).
        #[arg(long, default_value_t = SearchOptions::default().threshold)]
        threshold: f64,
        /// The colour term's weight: diameters per unit of RGB distance (0 ignores texture).
        #[arg(long, default_value_t = SearchOptions::default().colour_weight)]
        colour_weight: f32,
        /// cpu (default: the same result on every machine) or gpu.
        #[arg(long, default_value = "cpu")]
        backend: String,
    },
    /// Writes a training checkpoint's inference weights (parameters and state, without the optimizer's moments):
    /// the file a run's final write gives, for a run stopped or snapshotted before its end.
    Export {
        /// A checkpoint written by `percept train` (it stays as it is).
        #[arg(long)]
        weights: PathBuf,
        #[arg(long)]
        out: PathBuf,
    },
    /// Draws learning curves (a metric of training metrics logs against the samples seen) as a PNG line chart.
    Curves {
        /// A run: LABEL=METRICS.jsonl (one line each; repeat).
        #[arg(long = "run", value_name = "LABEL=FILE")]
        runs: Vec<String>,
        /// The metric: a key of the logs' epoch lines, e.g. eval_mse_min, eval_aee_static or loss.
        #[arg(long)]
        y: String,
        /// Multiplies every value (100: metres to cm, or values in 10^-2).
        #[arg(long, default_value_t = 1.0)]
        scale: f64,
        /// LABEL=KEY: a dashed line at the key's last value in the first run's log (e.g. ICP=eval_icp_aee_static).
        #[arg(long = "reference", value_name = "LABEL=KEY")]
        references: Vec<String>,
        /// The chart's title (default: the metric's key; at most 58 characters fit).
        #[arg(long)]
        title: Option<String>,
        /// The y axis's label (default: the metric's key; at most 27 characters fit).
        #[arg(long)]
        y_label: Option<String>,
        /// The y range as LO,HI (default: the data's).
        #[arg(long, value_name = "LO,HI")]
        y_range: Option<String>,
        #[arg(long)]
        out: PathBuf,
    },
    /// Measures the FMA peak and copy bandwidth, then every kernel against them.
    Bench {
        #[arg(long)]
        filter: Option<String>,
        #[arg(long)]
        json: bool,
        /// Also print every dispatch's GPU time (timestamp queries).
        #[arg(long)]
        profile: bool,
        /// The point-cloud and geometry suite (N = 1k..128k, CPU reference and kiddo beside).
        #[arg(long)]
        points: bool,
        /// PillarFlowNet's forward pass by stage (tiny and paper configs) with the memory plan; MV6D's and
        /// SyMFM6D's per view count
        #[arg(long)]
        stages: bool,
    },
}

/// Mesa's Vulkan driver prints "XDG_RUNTIME_DIR is invalid or not set" at
/// every start when the variable is unset (headless machines, CI). It only
/// wants a private directory, so give it one before any thread exists.
fn quiet_runtime_dir() {
    if std::env::var_os("XDG_RUNTIME_DIR").is_some() {
        return;
    }
    let user = std::env::var("USER").unwrap_or_else(|_| "user".into());
    let dir = std::env::temp_dir().join(format!("percept-runtime-{user}"));
    if std::fs::create_dir_all(&dir).is_err() {
        return;
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let _ = std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700));
    }
    // SAFETY: called first thing in main, before any other thread is started.
    unsafe { std::env::set_var("XDG_RUNTIME_DIR", &dir) };
}

/// Whether a panic is `println!` meeting a closed stdout (`percept op --list
/// | head`): std's message for it, "failed printing to stdout: Broken pipe".
fn is_closed_stdout(payload: &(dyn std::any::Any + Send)) -> bool {
    let text = payload.downcast_ref::<String>().map(String::as_str).or_else(|| payload.downcast_ref::<&str>().copied());
    text.is_some_and(|t| t.starts_with("failed printing to stdout") && t.contains("Broken pipe"))
}

/// A reader that went away ends the program quietly, with the shell's code
/// for SIGPIPE (128 + 13), as it ends `cat`. It unwinds rather than dying
/// of the signal, so a half-written output set is still removed (the
/// `OutputSet`'s drop) and the last complete checkpoint stays.
fn main() -> ExitCode {
    let report = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        if !is_closed_stdout(info.payload()) {
            report(info)
        }
    }));
    match std::panic::catch_unwind(run) {
        Ok(code) => code,
        Err(payload) if is_closed_stdout(payload.as_ref()) => ExitCode::from(141),
        Err(payload) => std::panic::resume_unwind(payload),
    }
}

fn run() -> ExitCode {
    quiet_runtime_dir();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Info { json } => info(json),
        Command::Op { name, inputs, attrs, out, backend, list } => {
            if list {
                list_ops();
                Ok(())
            } else {
                run_op(name, &inputs, &attrs, out, &backend)
            }
        }
        Command::Conformance { filter, json, timings } => conformance_cmd(filter.as_deref(), json, timings),
        Command::SynthLidar { out, sequences, frames, seed, first } => {
            synth_lidar(&out, sequences, frames, seed, first)
        }
        Command::Pose { model, weights, scene, views, out, backend } => {
            pose_cmd(model, weights, scene, views, out, &backend)
        }
        Command::SynthRgbd { out, preset, scenes, seed, size, only, picture, objects } => {
            synth_rgbd(&out, &preset, scenes, seed, &size, only.as_deref(), picture.as_deref(), objects)
        }
        Command::Keypoints { data, picture, show } => keypoints_cmd(&data, picture.as_deref(), &show),
        Command::Symmetries { data, out, objects, threshold, colour_weight, backend } => {
            // The coarse screen stays five times as loose as the threshold (the default's ratio), at least 0.02.
            let screen = (5.0 * threshold).clamp(SearchOptions::default().screen, 0.99);
            let options = SearchOptions { threshold, screen, colour_weight, ..SearchOptions::default() };
            let args = symmetry_search::command::SymmetriesArgs { data, out, objects, options };
            backend_device(&backend).and_then(|d| symmetry_search::command::symmetries(&args, d))
        }
        Command::Export { weights, out } => percept::train::export::export(&weights, &out).map(|(ck, report)| {
            println!("{}", report.summary(&out, &ck));
        }),
        Command::Curves { runs, y, scale, references, title, y_label, y_range, out } => {
            curves_cmd(runs, y, scale, references, title, y_label, y_range, out)
        }
        Command::Bench { stages: true, json, .. } => bench_stages_cmd(json),
        Command::Bench { filter, json, profile, points: true, .. } => {
            bench_points_cmd(filter.as_deref(), json, profile)
        }
        Command::Bench { filter, json, profile, points: false, .. } => bench_cmd(filter.as_deref(), json, profile),
        Command::Train { model, fusion, batch, seed, out, metrics, resume, backend, curve, .. }
            if model == fusionvae::NAME =>
        {
            let args = fusionvae::commands::TrainArgs {
                dataset: fusion.dataset,
                arch: fusion.arch,
                agg: fusion.agg,
                posterior: fusion.posterior,
                likelihood: fusion.likelihood,
                config: fusion.config.unwrap_or_else(|| "paper".into()),
                steps: fusion.steps,
                batch: batch.unwrap_or(32),
                seed,
                out,
                metrics,
                resume,
                eval_every: curve.eval_every,
                eval_images: curve.eval_images,
                eval_samples: curve.eval_samples,
            };
            backend_device(&backend).and_then(|d| fusionvae::commands::train(&args, d))
        }
        Command::Train { model, fusion, pillar, epochs, lr, seed, out, metrics, resume, backend, curve, .. }
            if model == pillarflownet::NAME =>
        {
            let args = pillarflownet::commands::TrainArgs {
                data: pillar.data.unwrap_or_else(|| PathBuf::from("data/lidar/train")),
                config: fusion.config.unwrap_or_else(|| "tiny".into()),
                mode: pillar.mode,
                epochs: epochs.unwrap_or(10),
                lr: lr.unwrap_or(1e-3),
                seed,
                no_augment: pillar.no_augment,
                ego_augment: pillar.ego_augment,
                max_pairs: pillar.max_pairs,
                global_context: pillar.global_context,
                out,
                metrics,
                resume,
                eval_every: curve.eval_every,
                eval_data: curve.eval_data.unwrap_or_else(|| PathBuf::from("data/lidar/test")),
                eval_pairs: curve.eval_pairs,
            };
            backend_device(&backend).and_then(|d| pillarflownet::commands::train(&args, d))
        }
        Command::Train { model, fusion, pillar, pose, epochs, lr, seed, out, metrics, resume, backend, .. }
            if model == mv6d::NAME =>
        {
            let args = mv6d::commands::TrainArgs {
                data: pillar.data.unwrap_or_else(|| PathBuf::from("data/rgbd/fixcam")),
                config: fusion.config.unwrap_or_else(|| "tiny".into()),
                views: if pose.views.is_empty() { vec![3] } else { pose.views },
                epochs: epochs.unwrap_or(10),
                lr: lr.unwrap_or(1e-3),
                seed,
                max_scenes: pose.max_scenes,
                out,
                metrics,
                resume,
                init: pose.init,
            };
            backend_device(&backend).and_then(|d| mv6d::commands::train(&args, d))
        }
        Command::Train { model, fusion, pillar, pose, epochs, lr, seed, out, metrics, resume, backend, .. }
            if model == symfm6d::NAME =>
        {
            let args = symfm6d::commands::TrainArgs {
                data: pillar.data.unwrap_or_else(|| PathBuf::from("data/rgbd/symmovcam")),
                config: fusion.config.unwrap_or_else(|| "tiny".into()),
                views: if pose.views.is_empty() { vec![3] } else { pose.views },
                epochs: epochs.unwrap_or(10),
                lr: lr.unwrap_or(1e-3),
                seed,
                max_scenes: pose.max_scenes,
                symmetric_loss: !pose.no_symmetry_loss,
                out,
                metrics,
                resume,
            };
            if pose.init.is_some() {
                Err(Error::Invalid("symfm6d: --init is not supported; train from scratch or --resume".into()))
            } else {
                backend_device(&backend).and_then(|d| symfm6d::commands::train(&args, d))
            }
        }
        Command::Train { model, epochs, batch, lr, hidden, seed, out, metrics, resume, backend, .. } => {
            check_model(&model).and_then(|()| {
                let out = out.unwrap_or_else(|| default_run_output(&model));
                let args = digits_mlp::commands::TrainArgs { epochs, batch, lr, hidden, seed, out, metrics, resume };
                backend_device(&backend).and_then(|d| digits_mlp::commands::train(&args, d))
            })
        }
        Command::Eval {
            model,
            weights,
            backend,
            json,
            data,
            no_baselines,
            views,
            max_scenes,
            baseline_weights,
            ..
        } if model == mv6d::NAME => {
            let weights = weights.into_iter().next().unwrap_or_else(|| default_weights("mv6d-tiny"));
            let views = if views.is_empty() { vec![1, 2, 3] } else { views };
            let args = mv6d::commands::EvalArgs {
                weights,
                data: data.unwrap_or_else(|| PathBuf::from("data/rgbd/fixcam")),
                views,
                max_scenes,
                json,
                no_baselines,
                baseline_weights,
            };
            backend_device(&backend).and_then(|d| mv6d::commands::evaluate(&args, d))
        }
        Command::Eval {
            model,
            weights,
            backend,
            json,
            picture,
            data,
            views,
            max_scenes,
            plain_weights,
            mv6d_weights,
            ..
        } if model == symfm6d::NAME => {
            let args = symfm6d::commands::EvalArgs {
                weights: weights.into_iter().next().unwrap_or_else(|| default_weights("symfm6d-tiny")),
                data: data.unwrap_or_else(|| PathBuf::from("data/rgbd/symmovcam")),
                views: views.first().copied().unwrap_or(3),
                max_scenes,
                json,
                plain_weights,
                mv6d_weights,
                picture,
            };
            if views.len() > 1 {
                Err(Error::Invalid(
                    "symfm6d: --views takes one multi-view count (Table 4.6: 3); single views always run".into(),
                ))
            } else {
                backend_device(&backend).and_then(|d| symfm6d::commands::evaluate(&args, d))
            }
        }
        Command::Eval { model, weights, backend, json, picture, data, max_pairs, no_baselines, .. }
            if model == pillarflownet::NAME =>
        {
            let weights = if weights.is_empty() { vec![default_weights("pillarflownet-tiny")] } else { weights };
            let args = pillarflownet::commands::EvalArgs {
                weights,
                data: data.unwrap_or_else(|| PathBuf::from("data/lidar/test")),
                max_pairs,
                json,
                no_baselines,
                picture,
            };
            backend_device(&backend).and_then(|d| pillarflownet::commands::evaluate(&args, d))
        }
        Command::Infer { model, weights, frames, out, gt, gt_frame, calib, backend } => {
            if model != pillarflownet::NAME {
                Err(Error::Invalid(format!("infer knows {} only, not '{model}'", pillarflownet::NAME)))
            } else {
                let args = pillarflownet::commands::InferArgs {
                    weights: weights.unwrap_or_else(|| default_weights("pillarflownet-tiny")),
                    frames,
                    out,
                    gt,
                    gt_frame,
                    calib,
                };
                backend_device(&backend).and_then(|d| pillarflownet::commands::infer(&args, d))
            }
        }
        Command::Eval { model, weights, backend, dataset, samples, images, json, picture, .. }
            if model == fusionvae::NAME =>
        {
            let weights = if weights.is_empty() { vec![default_weights("fusionvae-fusion-mnist")] } else { weights };
            let args = fusionvae::commands::EvalArgs { weights, dataset, samples, images, json, picture };
            backend_device(&backend).and_then(|d| fusionvae::commands::evaluate(&args, d))
        }
        Command::Eval { model, weights, backend, .. } => {
            if weights.len() > 1 {
                Err(Error::Invalid(format!("{model} takes one --weights")))
            } else {
                check_model(&model).and_then(|()| {
                    let path = weights.into_iter().next().unwrap_or_else(|| default_weights(&model));
                    backend_device(&backend).and_then(|d| digits_mlp::commands::evaluate(&path, d))
                })
            }
        }
        Command::Fuse { weights, inputs, samples, temperature, out, backend } => backend_device(&backend)
            .and_then(|d| fusionvae::commands::fuse(&weights, &inputs, samples, temperature, &out, d)),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("percept: error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn device() -> Result<Arc<Device>> {
    Ok(Arc::new(Device::new()?))
}

fn info(as_json: bool) -> Result<()> {
    let opts = DeviceOptions::from_env();
    let all = Device::list_adapters(&opts)?;
    let d = Device::with_options(&opts)?;
    let i = &d.adapter_info;
    let l = &d.limits;
    let feature = |f: wgpu::Features| d.features.contains(f);
    if as_json {
        let v = json!({
            "adapter": i.name, "driver": i.driver, "driver_info": i.driver_info,
            "backend": format!("{:?}", i.backend), "device_type": format!("{:?}", i.device_type),
            "subgroup_size": [i.subgroup_min_size, i.subgroup_max_size],
            "features": {"shader_f16": feature(wgpu::Features::SHADER_F16),
                "subgroup": feature(wgpu::Features::SUBGROUP),
                         "timestamp_query": feature(wgpu::Features::TIMESTAMP_QUERY)},
            "limits": {"max_storage_buffer_binding_size": l.max_storage_buffer_binding_size,
                "max_buffer_size": l.max_buffer_size,
                       "max_storage_buffers_per_shader_stage": l.max_storage_buffers_per_shader_stage,
                       "max_compute_workgroups_per_dimension": l.max_compute_workgroups_per_dimension,
                       "max_compute_invocations_per_workgroup": l.max_compute_invocations_per_workgroup,
                       "max_compute_workgroup_storage_size": l.max_compute_workgroup_storage_size,
                       "max_uniform_buffer_binding_size": l.max_uniform_buffer_binding_size,
                       "min_uniform_buffer_offset_alignment": l.min_uniform_buffer_offset_alignment},
            "adapters": all.iter().map(|a| json!({"name": a.name,
                "device_type": format!("{:?}", a.device_type)})).collect::<Vec<_>>(),
        });
        println!("{v}");
        return Ok(());
    }
    println!("adapter      {}", i.name);
    println!("driver       {} ({})", i.driver, i.driver_info);
    println!("backend      {:?}", i.backend);
    println!("device type  {:?}", i.device_type);
    println!("subgroups    {}-{} lanes", i.subgroup_min_size, i.subgroup_max_size);
    println!(
        "features     shader_f16={} subgroup={} timestamp_query={}",
        feature(wgpu::Features::SHADER_F16),
        feature(wgpu::Features::SUBGROUP),
        feature(wgpu::Features::TIMESTAMP_QUERY)
    );
    println!("limits");
    let mib = |b: u64| format!("{} MiB", b >> 20);
    println!("  max_storage_buffer_binding_size      {}", mib(l.max_storage_buffer_binding_size));
    println!("  max_buffer_size                      {}", mib(l.max_buffer_size));
    println!("  max_storage_buffers_per_shader_stage {}", l.max_storage_buffers_per_shader_stage);
    println!("  max_compute_workgroups_per_dimension {}", l.max_compute_workgroups_per_dimension);
    println!("  max_compute_invocations_per_workgroup {}", l.max_compute_invocations_per_workgroup);
    println!("  max_compute_workgroup_storage_size   {} KiB", l.max_compute_workgroup_storage_size >> 10);
    println!("  min_uniform_buffer_offset_alignment  {}", l.min_uniform_buffer_offset_alignment);
    if all.len() > 1 {
        println!("other adapters (choose with PERCEPT_ADAPTER=substring)");
        for a in &all {
            println!("  {} ({:?})", a.name, a.device_type);
        }
    }
    Ok(())
}

fn list_ops() {
    for s in ops::registry() {
        println!("{:<16} {}", s.name, s.summary);
        println!(
            "{:<16}   inputs:  {}",
            "",
            if s.inputs.is_empty() { "(none)".to_string() } else { s.inputs.join(", ") }
        );
        println!("{:<16}   outputs: {}", "", s.outputs.join(", "));
        for a in s.attrs {
            println!("{:<16}   --attr {}: {}", "", a.name, a.doc);
        }
    }
}

/// Checks the number of input files against the op's documented inputs.
fn check_arity(spec: &ops::OpSpec, n: usize) -> Result<()> {
    let required = spec.inputs.iter().filter(|i| !i.ends_with('?') && !i.ends_with("...")).count();
    let variadic = spec.inputs.iter().any(|i| i.ends_with("..."));
    let max = if variadic { usize::MAX } else { spec.inputs.len() };
    let min = if variadic { required.max(1) } else { required };
    if n < min || n > max {
        return Err(Error::Invalid(format!(
            "{} takes inputs ({}), got {n} --in file(s)",
            spec.name,
            if spec.inputs.is_empty() { "none".to_string() } else { spec.inputs.join(", ") }
        )));
    }
    Ok(())
}

fn run_op(
    name: Option<String>,
    inputs: &[PathBuf],
    attrs: &[String],
    out: Option<PathBuf>,
    backend: &str,
) -> Result<()> {
    let name = name.ok_or_else(|| Error::Invalid("give an op name (percept op --list shows them)".into()))?;
    let out = out.ok_or_else(|| Error::Invalid("give an output directory with --out DIR".into()))?;
    let spec = ops::spec(&name)?;
    check_arity(&spec, inputs.len())?;
    let op = spec.instantiate(&Attrs::parse(&name, attrs)?)?;
    let tensors = inputs.iter().map(npy::read).collect::<Result<Vec<Tensor>>>()?;
    let mut g = Graph::new();
    let mut ids = Vec::new();
    // Inputs an op updates in place (batch_norm2d's running statistics in
    // training) are state values, set before the run; the rest are inputs.
    let in_place: Vec<usize> = op.inplace().iter().map(|&(_, i)| i).collect();
    for (i, t) in tensors.iter().enumerate() {
        let name = format!("in{i}");
        ids.push(if in_place.contains(&i) {
            g.state(&name, t.dtype(), t.shape().clone())?
        } else {
            g.input(&name, t.dtype(), t.shape().clone())?
        });
    }
    let outs = g.apply(op, &ids)?;
    for (i, v) in outs.iter().enumerate() {
        g.output(&format!("out{i}"), *v)?;
    }
    let plan = Plan::new(&g)?;
    let names: Vec<String> = (0..tensors.len()).map(|i| format!("in{i}")).collect();
    let feed: Vec<(&str, &Tensor)> = names
        .iter()
        .map(|s| s.as_str())
        .zip(tensors.iter())
        .enumerate()
        .filter(|(i, _)| !in_place.contains(i))
        .map(|(_, f)| f)
        .collect();
    let mut exe = AnyExecutor::new(backend_device(backend)?.as_ref(), &plan)?;
    for &i in &in_place {
        exe.set_state(&names[i], &tensors[i])?;
    }
    let results = exe.run(&feed)?;
    // All outputs or none: staged, then moved into --out together.
    let set = percept::fsutil::OutputSet::create(&out)?;
    let mut written = Vec::new();
    for (i, t) in results.into_tensors().iter().enumerate() {
        let name = format!("out{i}.npy");
        npy::write(&set.path(&name)?, t)?;
        written.push(format!("{} {}", set.final_path(&name).display(), t.info()));
    }
    set.commit()?;
    for line in written {
        println!("{line}");
    }
    Ok(())
}

fn conformance_cmd(filter: Option<&str>, as_json: bool, timings: bool) -> Result<()> {
    let dev = device()?;
    let total = ops::samples().len();
    let bar = progress::bar(total, "conformance");
    let t0 = std::time::Instant::now();
    let results = conformance::run_all(&dev, filter, |i, n, r: &SampleResult| {
        bar.set_length(n as u64);
        bar.set_position(i as u64);
        bar.set_message(r.name.clone());
    })?;
    bar.finish_and_clear();
    let rows = conformance::summarize(&results);
    let failed: Vec<&SampleResult> = results.iter().filter(|r| !r.passed()).collect();
    if as_json {
        for r in &results {
            println!(
                "{}",
                json!({"op": r.op, "sample": r.name, "elements": r.elements, "max_abs_err": r.max_abs,
                    "max_rel_err": r.max_rel,
                       "tol_abs": r.tol.abs, "tol_rel": r.tol.rel, "gpu_seconds": r.gpu_seconds, "pass": r.passed(),
                           "failure": r.failure})
            );
        }
    } else {
        println!("conformance on {}", dev.label());
        println!(
            "{:<16} {:>5} {:>12} {:>12} {:>18} result",
            "op", "cases", "worst abs", "worst rel", "tolerance abs/rel"
        );
        for row in &rows {
            let tol = if row.tol.abs == 0.0 && row.tol.rel == 0.0 {
                "exact bits".to_string()
            } else {
                format!("{:.0e}/{:.0e}", row.tol.abs, row.tol.rel)
            };
            let verdict =
                if row.failed == 0 { "pass".to_string() } else { format!("FAIL ({} of {})", row.failed, row.cases) };
            println!(
                "{:<16} {:>5} {:>12.3e} {:>12.3e} {:>18} {}",
                row.op, row.cases, row.worst_abs, row.worst_rel, tol, verdict
            );
        }
        for r in &failed {
            println!("FAILED {}: {}", r.name, r.failure.as_deref().unwrap_or(""));
        }
        if timings {
            let mut by_time: Vec<&SampleResult> = results.iter().collect();
            by_time.sort_by(|a, b| b.gpu_seconds.total_cmp(&a.gpu_seconds));
            println!("slowest samples (warm run, submit and read-back included):");
            for r in by_time.iter().take(15) {
                println!("  {:>9.3} ms  {:>9} elements  {}", r.gpu_seconds * 1e3, r.elements, r.name);
            }
        }
        println!("{} samples, {} failed, {:.1} s", results.len(), failed.len(), t0.elapsed().as_secs_f64());
    }
    if failed.is_empty() { Ok(()) } else { Err(Error::Invalid(format!("{} conformance samples failed", failed.len()))) }
}

fn bench_stages_cmd(as_json: bool) -> Result<()> {
    let dev = device()?;
    let reports = bench::pillarflownet::stage_reports(&dev)?;
    let mib = |b: u64| b as f64 / (1024.0 * 1024.0);
    if !as_json {
        println!("PillarFlowNet forward pass (MT) on {}, one simulated frame pair", dev.label());
    }
    for r in &reports {
        let gpu: f64 = r.stages.iter().map(|(_, s)| s).sum();
        if as_json {
            let stages: serde_json::Map<String, serde_json::Value> =
                r.stages.iter().map(|(n, s)| (n.to_string(), json!(s * 1e3))).collect();
            println!(
                "{}",
                json!({"adapter": dev.label(), "config": r.config, "grid": [r.grid.0, r.grid.1], "stages_ms": stages,
                    "gpu_ms": gpu * 1e3, "wall_ms": r.wall_seconds * 1e3, "planned_bytes": r.planned_bytes,
                        "unshared_bytes": r.unshared_bytes, "dispatches": r.dispatches, "parameters": r.parameters})
            );
            continue;
        }
        println!(
            "\n{} ({} x {} pillars, {} parameters), {} dispatches:",
            r.config, r.grid.0, r.grid.1, r.parameters, r.dispatches
        );
        for (name, s) in &r.stages {
            println!("  {:<16} {:>10.1} ms  {:>5.1}%", name, s * 1e3, 100.0 * s / gpu.max(1e-12));
        }
        println!("  {:<16} {:>10.1} ms  (sum of dispatch times)", "GPU total", gpu * 1e3);
        println!(
            "  {:<16} {:>10.1} ms  (inputs written, one submit, outputs read)",
            "wall clock",
            r.wall_seconds * 1e3
        );
        println!(
            "  memory plan: {:.1} MiB of intermediates and scratch ({:.1} MiB without sharing)",
            mib(r.planned_bytes),
            mib(r.unshared_bytes)
        );
    }
    let mv = bench::mv6d::stage_reports(&dev)?;
    if !as_json {
        println!(
            "\nMV6D tiny on {} (Table 4.7's shape), one fixcam scene at 160x120, wall clock per run:",
            dev.label()
        );
        println!(
            "  {:>5} {:>7} {:>14} {:>12} {:>9}   GPU time by stage",
            "views", "points", "network (ms)", "pose (ms)", "objects"
        );
    }
    for r in &mv {
        if as_json {
            let stages: serde_json::Map<String, serde_json::Value> =
                r.stages.iter().map(|(n, s)| (n.to_string(), json!(s * 1e3))).collect();
            println!(
                "{}",
                json!({"adapter": dev.label(), "model": "mv6d tiny", "views": r.views, "points": r.points,
                    "network_ms": r.network_seconds * 1e3, "pose_ms": r.pose_seconds * 1e3, "objects": r.objects,
                        "stages_ms": stages, "parameters": r.parameters})
            );
            continue;
        }
        let stages: Vec<String> = r.stages.iter().map(|(n, s)| format!("{n} {:.1}", s * 1e3)).collect();
        println!(
            "  {:>5} {:>7} {:>14.1} {:>12.1} {:>9}   {}",
            r.views,
            r.points,
            r.network_seconds * 1e3,
            r.pose_seconds * 1e3,
            r.objects,
            stages.join(", ")
        );
    }
    let sym = bench::symfm6d::view_times(&dev, 4)?;
    if !as_json {
        println!(
            "\nSyMFM6D tiny next to MV6D tiny on {} (Tables 4.7 / 4.8's shape), one symmovcam scene at 160x120, \
                network forward pass, wall clock per run:",
            dev.label()
        );
        println!(
            "  {:>5} {:>7} {:>12} {:>15} {:>9} {:>22}",
            "views", "points", "MV6D (ms)", "SyMFM6D (ms)", "ratio", "SyMFM6D's kNN share"
        );
    }
    for r in &sym {
        if as_json {
            println!(
                "{}",
                json!({"adapter": dev.label(), "model": "symfm6d tiny vs mv6d tiny", "views": r.views,
                    "points": r.points, "mv6d_ms": r.mv6d_seconds * 1e3, "symfm6d_ms": r.symfm6d_seconds * 1e3,
                        "symfm6d_search_share": r.symfm6d_search_share})
            );
            continue;
        }
        println!(
            "  {:>5} {:>7} {:>12.1} {:>15.1} {:>8.2}x {:>21.0}%",
            r.views,
            r.points,
            r.mv6d_seconds * 1e3,
            r.symfm6d_seconds * 1e3,
            r.symfm6d_seconds / r.mv6d_seconds,
            100.0 * r.symfm6d_search_share
        );
    }
    Ok(())
}

fn bench_cmd(filter: Option<&str>, as_json: bool, profile: bool) -> Result<()> {
    let dev = device()?;
    let roof = bench::roofline(&dev)?;
    let cases: Vec<bench::Case> =
        bench::cases()?.into_iter().filter(|c| filter.is_none_or(|f| c.name.contains(f))).collect();
    if as_json {
        println!("{}", json!({"adapter": dev.label(), "fma_peak_gflops": roof.fma_gflops, "copy_gbs": roof.copy_gbs}));
    } else {
        println!("bench on {}", dev.label());
        println!(
            "roofline: FMA peak {:.1} GFLOP/s, copy bandwidth {:.1} GB/s (measured now)",
            roof.fma_gflops, roof.copy_gbs
        );
        println!("{:<44} {:>10} {:>10} {:>9} {:>8}", "kernel", "time", "GFLOP/s", "GB/s", "of roof");
    }
    let mut results = Vec::new();
    for c in &cases {
        results.push(bench::run_case(&dev, c, &roof)?);
        if profile {
            for t in bench::profile_case(&dev, c)? {
                let label: String = t.label.chars().take(80).collect();
                let shapes: String = t.shapes.chars().take(120).collect();
                eprintln!(
                    "    {:>10.3} ms  {:<14} {:<28} {:?}  {shapes}  {label}",
                    t.seconds * 1e3,
                    t.op,
                    t.entry,
                    t.workgroups
                );
            }
        }
    }
    if filter.is_none_or(|f| "engine overhead".contains(f)) {
        results.push(bench::engine_overhead(&dev)?);
    }
    for r in &results {
        if as_json {
            let acc = r.accounting.as_ref().map(|a| {
                let fam: serde_json::Map<String, serde_json::Value> =
                    a.families.iter().map(|(f, t)| (f.clone(), json!(t))).collect();
                json!({"dispatches": a.dispatches, "nodes": a.lowering.nodes, "gpu_nodes": a.lowering.gpu_nodes,
                    "views": a.lowering.views,
                    "fused_kernels": a.lowering.fused_kernels, "fused_nodes": a.lowering.fused_nodes,
                        "epilogues": a.lowering.epilogues, "placed_concats": a.lowering.placed,
                            "bytes_moved": a.bytes_moved,
                    "flops": a.flops, "planned_bytes": a.planned_bytes, "family_seconds": fam})
            });
            println!(
                "{}",
                json!({"kernel": r.name, "seconds": r.seconds, "gflops": r.gflops, "gbs": r.gbytes,
                    "roof_fraction": r.roof_fraction, "accounting": acc})
            );
        } else {
            let f = |v: Option<f64>, p: usize| v.map_or("-".to_string(), |x| format!("{x:.p$}"));
            let time = if r.seconds < 1e-3 {
                format!("{:.1} us", r.seconds * 1e6)
            } else {
                format!("{:.3} ms", r.seconds * 1e3)
            };
            println!(
                "{:<44} {:>10} {:>10} {:>9} {:>8}",
                r.name,
                time,
                f(r.gflops, 2),
                f(r.gbytes, 2),
                r.roof_fraction.map_or("-".into(), |x| format!("{:.0}%", x * 100.0))
            );
            if let Some(a) = &r.accounting {
                print_accounting(a);
            }
        }
    }
    Ok(())
}

/// A whole model's run: dispatches, lowering, traffic and where the GPU time goes.
fn print_accounting(a: &bench::Accounting) {
    let l = &a.lowering;
    println!(
        "    {} dispatches; {} nodes -> {} on the GPU ({} views, {} concats written in place, {} nodes fused into {} \
            kernels, {} of them conv epilogues); {:.1} MiB moved, {:.2} GFLOP, memory plan {:.1} MiB",
        a.dispatches,
        l.nodes,
        l.gpu_nodes,
        l.views,
        l.placed,
        l.fused_nodes,
        l.fused_kernels,
        l.epilogues,
        a.bytes_moved as f64 / (1 << 20) as f64,
        a.flops / 1e9,
        a.planned_bytes as f64 / (1 << 20) as f64
    );
    let total: f64 = a.families.iter().map(|f| f.1).sum();
    if total > 0.0 {
        let parts: Vec<String> =
            a.families.iter().take(8).map(|(f, t)| format!("{f} {:.0}%", 100.0 * t / total)).collect();
        println!("    GPU time by op ({:.1} ms in all): {}", total * 1e3, parts.join(", "));
    }
}

fn bench_points_cmd(filter: Option<&str>, as_json: bool, profile: bool) -> Result<()> {
    use bench::points;
    let dev = device()?;
    let cases = points::cases(filter)?;
    if as_json {
        println!("{}", json!({"adapter": dev.label(), "cpu_threads": 1}));
    } else {
        println!("point bench on {} (CPU reference and kiddo: one thread of this machine)", dev.label());
        println!("{:<58} {:>11} {:>11} {:>8} {:>22}", "kernel", "GPU", "CPU ref", "CPU/GPU", "kiddo build + queries");
    }
    let ms = |s: f64| if s < 1e-3 { format!("{:.1} us", s * 1e6) } else { format!("{:.2} ms", s * 1e3) };
    let bar = progress::bar_unless(as_json, cases.len(), "points");
    for c in &cases {
        bar.set_message(c.name.clone());
        let r = points::run_point_case(&dev, c)?;
        if profile {
            for t in bench::profile_dispatches(&dev, &c.graph, &c.inputs)? {
                bar.suspend(|| {
                    eprintln!("    {:>10.3} ms  {:<22} {:<28} {:?}", t.seconds * 1e3, t.op, t.entry, t.workgroups)
                });
            }
        }
        if as_json {
            let kiddo = r.kiddo_seconds.map(|(b, q)| json!({"build": b, "queries": q}));
            bar.suspend(|| {
                println!(
                    "{}",
                    json!({"kernel": r.name, "n": r.n, "gpu_seconds": r.gpu_seconds,
                "cpu_seconds": r.cpu_seconds, "kiddo_seconds": kiddo})
                )
            });
        } else {
            let cpu = r.cpu_seconds.map_or("-".into(), ms);
            let ratio = r.cpu_seconds.map_or("-".into(), |c| format!("{:.1}x", c / r.gpu_seconds));
            let kiddo = r.kiddo_seconds.map_or("-".into(), |(b, q)| format!("{} + {}", ms(b), ms(q)));
            bar.suspend(|| println!("{:<58} {:>11} {:>11} {:>8} {:>22}", r.name, ms(r.gpu_seconds), cpu, ratio, kiddo));
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(())
}

/// `percept pose`: MV6D or SyMFM6D, as --model or the weights say.
fn pose_cmd(
    model: Option<String>,
    weights: Option<PathBuf>,
    scene: PathBuf,
    views: Vec<usize>,
    out: PathBuf,
    backend: &str,
) -> Result<()> {
    if let Some(m) = &model
        && m != mv6d::NAME
        && m != symfm6d::NAME
    {
        return Err(Error::Invalid(format!("pose: --model must be {} or {}, not '{m}'", mv6d::NAME, symfm6d::NAME)));
    }
    let weights = weights.unwrap_or_else(|| default_weights(&format!("{}-tiny", model.as_deref().unwrap_or("mv6d"))));
    let of = percept::train::Checkpoint::load(&weights)?.metadata.get("model").cloned().unwrap_or_default();
    if let Some(m) = &model
        && *m != of
    {
        return Err(Error::file(&weights, format!("is a '{of}' checkpoint, not {m}")));
    }
    let args = mv6d::commands::PoseArgs { weights, scene, views, out };
    let device = backend_device(backend)?;
    if of == symfm6d::NAME { symfm6d::commands::pose(&args, device) } else { mv6d::commands::pose(&args, device) }
}

fn check_model(model: &str) -> Result<()> {
    if model != digits_mlp::NAME {
        return Err(Error::Invalid(format!(
            "unknown model '{model}' (models: {}, {}, {}, {}, {})",
            digits_mlp::NAME,
            fusionvae::NAME,
            pillarflownet::NAME,
            mv6d::NAME,
            symfm6d::NAME
        )));
    }
    Ok(())
}

fn default_weights(model: &str) -> PathBuf {
    PathBuf::from("weights").join(format!("{model}.safetensors"))
}

/// Where training writes without --out: under runs/, never over the shipped
/// weights (those change only when --out names them).
fn default_run_output(model: &str) -> PathBuf {
    PathBuf::from("runs").join(format!("{model}.safetensors"))
}

fn synth_lidar(out: &std::path::Path, sequences: usize, frames: usize, seed: u64, first: usize) -> Result<()> {
    use percept::data::lidar_sim::{SynthOptions, write_dataset};
    let bar = progress::bar(sequences * frames, "sweeps");
    let t0 = std::time::Instant::now();
    let points =
        write_dataset(out, SynthOptions { sequences, frames, seed, first }, |done, _| bar.set_position(done as u64))?;
    bar.finish_and_clear();
    println!(
        "wrote {sequences} sequences x {frames} sweeps ({:.0} returns per sweep on average) to {} in {:.1} s (seed \
            {seed})",
        points as f64 / (sequences * frames) as f64,
        out.display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

fn parse_size(s: &str) -> Result<(usize, usize)> {
    let bad = || Error::Invalid(format!("--size '{s}': expected WIDTHxHEIGHT, e.g. 640x480"));
    let (w, h) = s.split_once('x').ok_or_else(bad)?;
    Ok((w.trim().parse().map_err(|_| bad())?, h.trim().parse().map_err(|_| bad())?))
}

#[allow(clippy::too_many_arguments)]
fn synth_rgbd(
    out: &std::path::Path,
    preset: &str,
    scenes: usize,
    seed: u64,
    size: &str,
    only: Option<&str>,
    picture: Option<&std::path::Path>,
    objects: Vec<u32>,
) -> Result<()> {
    use percept::data::rgbd_scene::Preset;
    use percept::data::rgbd_sim::{SynthOptions, test_scenes, write_dataset};
    let preset = Preset::parse(preset)?;
    let (width, height) = parse_size(size)?;
    let only = match only {
        None => None,
        Some("train") => Some("train"),
        Some("test") => Some("test"),
        Some(other) => return Err(Error::Invalid(format!("--only '{other}': expected train or test"))),
    };
    let bar = progress::bar(scenes, "scenes");
    let t0 = std::time::Instant::now();
    let objects = if objects.is_empty() { None } else { Some(objects) };
    write_dataset(out, SynthOptions { preset, scenes, seed, width, height, only, objects }, |done, _| {
        bar.set_position(done as u64)
    })?;
    bar.finish_and_clear();
    let n_test = test_scenes(scenes);
    let (n_train, n_test) = match only {
        Some("train") => (scenes - n_test, 0),
        Some(_) => (0, n_test),
        None => (scenes - n_test, n_test),
    };
    println!(
        "wrote {} {} scenes ({n_train} train, {n_test} test) x {} views at {width}x{height} to {} in {:.1} s (seed \
            {seed})",
        n_train + n_test,
        preset.name(),
        preset.views(),
        out.display(),
        t0.elapsed().as_secs_f64()
    );
    if let Some(p) = picture {
        let split = if n_train > 0 { "train" } else { "test" };
        let first = percept::data::bop::scene_dirs(&out.join(split))?.remove(0);
        let sheet = mv6d::picture::scene_sheet(&mv6d::sample::load_scene(&first)?)?;
        percept::data::bop::write_rgb(p, &sheet)?;
        println!("wrote {} (scene {}: RGB, depth and visible masks of every view)", p.display(), first.display());
    }
    Ok(())
}

fn keypoints_cmd(data: &std::path::Path, picture: Option<&std::path::Path>, show: &[u32]) -> Result<()> {
    use percept::data::sift_fps::write_dataset_keypoints;
    if let Some(p) = picture.filter(|p| p.is_dir()) {
        return Err(Error::file(p, "is a directory; --picture is a PNG file to write"));
    }
    if picture.is_none() && !show.is_empty() {
        return Err(Error::Invalid("--show picks the models of the picture: give --picture FILE too".into()));
    }
    let t0 = std::time::Instant::now();
    let results = write_dataset_keypoints(data)?;
    let detections: usize = results.iter().map(|(_, _, s)| s.detections).sum();
    println!(
        "wrote {} (SIFT-FPS keypoints of {} models from {detections} detections) in {:.1} s",
        data.join("models/keypoints_sift.json").display(),
        results.len(),
        t0.elapsed().as_secs_f64()
    );
    if let Some(p) = picture {
        let chosen: Vec<&percept::data::sift_fps::SiftFps> = if show.is_empty() {
            results.iter().take(3).map(|(_, _, s)| s).collect()
        } else {
            show.iter()
                .map(|id| {
                    results.iter().find(|(i, _, _)| i == id).map(|(_, _, s)| s).ok_or_else(|| {
                        Error::Invalid(format!("--show: object {id} is not among the models of {}", data.display()))
                    })
                })
                .collect::<Result<_>>()?
        };
        percept::viz::save_png(&percept::viz::keypoints::sift_fps_picture(&chosen, 4), p)?;
        println!("wrote {} ({} models, four views each)", p.display(), chosen.len());
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn curves_cmd(
    runs: Vec<String>,
    y: String,
    scale: f64,
    references: Vec<String>,
    title: Option<String>,
    y_label: Option<String>,
    y_range: Option<String>,
    out: PathBuf,
) -> Result<()> {
    use percept::train::curves::{CurvesArgs, curves, labelled};
    let runs =
        runs.iter().map(|r| labelled(r, "--run").map(|(l, p)| (l, PathBuf::from(p)))).collect::<Result<Vec<_>>>()?;
    let references = references.iter().map(|r| labelled(r, "--reference")).collect::<Result<Vec<_>>>()?;
    let y_range = match y_range {
        None => None,
        Some(r) => {
            let bad = || Error::Invalid(format!("--y-range must be LO,HI with LO < HI, got '{r}'"));
            let (lo, hi) = r.split_once(',').ok_or_else(bad)?;
            let (lo, hi): (f64, f64) = (lo.trim().parse().map_err(|_| bad())?, hi.trim().parse().map_err(|_| bad())?);
            if lo >= hi || !lo.is_finite() || !hi.is_finite() {
                return Err(bad());
            }
            Some((lo, hi))
        }
    };
    curves(&CurvesArgs { runs, y, scale, references, title, y_label, y_range, out })
}
