//! What `percept train fusionvae`, `percept eval fusionvae` and `percept
//! fuse` do, behind the command line's argument parsing.

use super::curve::HeldOut;
use super::eval::{self, EvalOptions, Row};
use super::graph::{self, Mode};
use super::job::{TrainJob, load_for_inference};
use super::{Aggregation, Arch, Config, Likelihood, Posterior, Size, picture};
use crate::data::fusion::{FusionKind, FusionSource};
use crate::data::mnist::Split;
use crate::graph::{AnyExecutor, Plan};
use crate::models::cli_support::adapter_label;
use crate::train::Checkpoint;
use crate::{Device, Error, Result};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Options of `percept train fusionvae`.
pub struct TrainArgs {
    pub dataset: String,
    pub arch: String,
    pub agg: String,
    pub posterior: String,
    pub likelihood: String,
    pub config: String,
    pub steps: usize,
    pub batch: usize,
    pub seed: u64,
    /// Default: runs/ARCH-DATASET.safetensors (the shipped weights/ files change only when named).
    pub out: Option<PathBuf>,
    pub metrics: Option<PathBuf>,
    pub resume: Option<PathBuf>,
    /// Held-out evaluation every this many steps (the learning curve in the metrics log).
    pub eval_every: Option<usize>,
    pub eval_images: usize,
    pub eval_samples: usize,
}

impl TrainArgs {
    pub fn config(&self) -> Result<Config> {
        if self.steps == 0 || self.batch == 0 {
            return Err(Error::Invalid("--steps and --batch must be positive".into()));
        }
        let mut cfg = Config::new(
            FusionKind::parse(&self.dataset)?,
            Arch::parse(&self.arch)?,
            Size::parse(&self.config)?,
            self.steps,
        )?;
        cfg.agg = Aggregation::parse(&self.agg)?;
        cfg.posterior = Posterior::parse(&self.posterior)?;
        cfg.likelihood = Likelihood::parse(&self.likelihood)?;
        cfg.batch = self.batch;
        cfg.seed = self.seed;
        if cfg.arch != Arch::FusionVae && (cfg.agg != Aggregation::MAX_ADD || cfg.posterior != Posterior::Target) {
            return Err(Error::Invalid(
                "--agg and --posterior are FusionVAE ablations; the baselines use max aggregation".into(),
            ));
        }
        Ok(cfg)
    }
}

pub fn train(args: &TrainArgs, device: Option<Arc<Device>>) -> Result<()> {
    let cfg = args.config()?;
    let out = args.out.clone().unwrap_or_else(|| {
        PathBuf::from("runs").join(format!("{}-{}.safetensors", cfg.arch.name(), cfg.dataset.name()))
    });
    crate::fsutil::check_writable_file(&out, "the checkpoint (--out)")?;
    let built = graph::build(&cfg, Mode::Train, cfg.batch)?;
    println!(
        "training {} ({}, {} parameters, width {}) on {} with {}: {} steps of batch {}, AdaMax {} -> {} (cosine), KL \
            warm-up {} steps, seed {}",
        eval::label(&cfg),
        cfg.size.name,
        built.parameters,
        cfg.width,
        cfg.dataset.name(),
        adapter_label(device.as_ref()),
        cfg.steps,
        cfg.batch,
        cfg.lr_max,
        cfg.lr_min,
        cfg.warmup,
        cfg.seed
    );
    let plan = Plan::new(&built.graph)?;
    let mut exe = AnyExecutor::new(device.as_ref(), &plan)?;
    if args.eval_every.is_some() && args.metrics.is_none() {
        return Err(Error::Invalid("--eval-every writes the learning curve to the --metrics log: give one".into()));
    }
    let held_out = args.eval_every.map(|every_steps| HeldOut {
        every_steps,
        images: args.eval_images,
        samples: args.eval_samples,
        device: device.clone(),
    });
    let job = TrainJob {
        cfg,
        out: out.clone(),
        metrics: args.metrics.clone(),
        resume: args.resume.clone(),
        progress: true,
        held_out,
    };
    let outcome = job.run(&mut exe, |s| println!("{s}"))?;
    println!("{} steps in {:.1} s; weights {}", outcome.losses.len(), outcome.seconds, out.display());
    Ok(())
}

/// Options of `percept eval fusionvae`.
pub struct EvalArgs {
    pub weights: Vec<PathBuf>,
    pub dataset: Option<String>,
    pub samples: usize,
    pub images: usize,
    pub json: bool,
    pub picture: Option<PathBuf>,
}

/// A checkpoint's config, with errors naming the file.
pub fn load(path: &Path) -> Result<(Checkpoint, Config)> {
    let ck = Checkpoint::load(path)?;
    let cfg = Config::from_metadata(&ck.metadata).map_err(|e| Error::file(path, e.to_string()))?;
    Ok((ck, cfg))
}

/// Executors of one graph mode with a checkpoint's weights.
fn loaded(
    cfg: &Config,
    ck: &Checkpoint,
    path: &Path,
    mode: Mode,
    batch: usize,
    device: Option<&Arc<Device>>,
) -> Result<AnyExecutor> {
    let plan = Plan::new(&graph::build(cfg, mode, batch)?.graph)?;
    let mut exe = AnyExecutor::new(device, &plan)?;
    load_for_inference(&mut exe, ck, mode == Mode::Generate).map_err(|e| Error::file(path, e.to_string()))?;
    Ok(exe)
}

pub const EVAL_BATCH: usize = 50;

/// Most samples per task of `eval fusionvae` (importance samples for the
/// NLL; the dissertation used 1000) and of `fuse` (each one is a tile of
/// its picture): bounded work, as every size a user can give.
pub const MAX_EVAL_SAMPLES: usize = 10_000;
pub const MAX_FUSE_SAMPLES: usize = 256;

pub fn evaluate(args: &EvalArgs, device: Option<Arc<Device>>) -> Result<()> {
    if args.weights.is_empty() {
        return Err(Error::Invalid("give at least one --weights checkpoint".into()));
    }
    if args.samples == 0 || args.images == 0 {
        return Err(Error::Invalid("--samples and --images must be positive".into()));
    }
    if args.samples > MAX_EVAL_SAMPLES {
        return Err(Error::Invalid(format!(
            "--samples is at most {MAX_EVAL_SAMPLES} per task (the dissertation's FusionMNIST used 1000), got {}",
            args.samples
        )));
    }
    let mut rows: Vec<Row> = Vec::new();
    let mut pictures = Vec::new();
    let mut tags: Vec<(&str, &PathBuf)> = Vec::new();
    let mut dataset = None;
    for path in &args.weights {
        let (ck, cfg) = load(path)?;
        let kind = match &args.dataset {
            Some(d) => FusionKind::parse(d)?,
            None => cfg.dataset,
        };
        if *dataset.get_or_insert(kind) != kind {
            return Err(Error::Invalid("all --weights of one table must be evaluated on one dataset".into()));
        }
        let source = FusionSource::load(kind, Split::Test)?;
        let tasks = eval::eval_tasks(&source, args.images);
        let batch = EVAL_BATCH.min(tasks.len());
        let opts = EvalOptions { images: tasks.len(), samples: args.samples, batch };
        let mut score = loaded(&cfg, &ck, path, Mode::Score, batch, device.as_ref())?;
        let mut generate = loaded(&cfg, &ck, path, Mode::Generate, batch, device.as_ref())?;
        let runs = eval::graph_runs(&cfg, opts, tasks.len());
        let bar = crate::progress::bar_unless(args.json, runs, "evaluating");
        bar.set_message(eval::label(&cfg));
        let row = eval::evaluate(&cfg, &mut score, &mut generate, &tasks, opts, || bar.inc(1))?;
        bar.finish_and_clear();
        if args.picture.is_some() {
            pictures.push(picture::figure(&mut generate, batch, &tasks, 2)?);
        }
        tags.push((cfg.arch.name(), path));
        rows.push(row);
    }
    // Two checkpoints of one architecture (two steps of a run, say) would
    // share a row label and a picture file: such rows carry their file's name.
    let tags = distinct_tags(&tags);
    for (row, (tag, shared)) in rows.iter_mut().zip(&tags) {
        if *shared {
            row.label = format!("{} ({tag})", row.label);
        }
    }
    let pictures: Vec<(PathBuf, _)> = match &args.picture {
        Some(pic) if args.weights.len() == 1 => pictures.into_iter().map(|img| (pic.clone(), img)).collect(),
        Some(pic) => pictures.into_iter().zip(&tags).map(|(img, (tag, _))| (suffixed(pic, tag), img)).collect(),
        None => Vec::new(),
    };
    // Pictures only once every model is evaluated: a failed run writes none.
    for (file, img) in &pictures {
        picture::save_png(img, file)?;
        if !args.json {
            println!("picture: {}", file.display());
        }
    }
    let kind = dataset.expect("one checkpoint at least");
    let images = args.images.min(FusionSource::load(kind, Split::Test)?.target_count());
    if args.json {
        let v = json!({"dataset": kind.name(), "images": images, "samples": args.samples,
            "adapter": adapter_label(device.as_ref()), "rows": rows.iter().map(Row::to_json).collect::<Vec<_>>()});
        println!("{v}");
    } else {
        print!("{}", eval::table(&rows, args.samples, images, kind.name()));
        println!("(on {})", adapter_label(device.as_ref()));
    }
    Ok(())
}

/// Per checkpoint, the tag that names its picture and whether its
/// architecture is shared with another checkpoint: the architecture's name
/// where it is unique, else the checkpoint's file stem (with its position
/// where stems repeat too).
fn distinct_tags(items: &[(&str, &PathBuf)]) -> Vec<(String, bool)> {
    let count = |f: &dyn Fn(&(&str, &PathBuf)) -> String, x: &String| items.iter().filter(|i| &f(i) == x).count();
    let stem = |i: &(&str, &PathBuf)| i.1.file_stem().map(|s| s.to_string_lossy().to_string()).unwrap_or_default();
    let arch = |i: &(&str, &PathBuf)| i.0.to_string();
    items
        .iter()
        .enumerate()
        .map(|(n, item)| {
            if count(&arch, &arch(item)) == 1 {
                (arch(item), false)
            } else if count(&stem, &stem(item)) == 1 {
                (stem(item), true)
            } else {
                (format!("{}-{}", stem(item), n + 1), true)
            }
        })
        .collect()
}

/// grid.png + "cvae" -> grid-cvae.png
fn suffixed(path: &Path, tag: &str) -> PathBuf {
    let stem = path.file_stem().map(|s| s.to_string_lossy().to_string()).unwrap_or_default();
    let ext = path.extension().map(|e| format!(".{}", e.to_string_lossy())).unwrap_or_default();
    path.with_file_name(format!("{stem}-{tag}{ext}"))
}

/// Sampling temperatures `percept fuse` accepts: (0, MAX_TEMPERATURE].
pub const MAX_TEMPERATURE: f32 = 2.0;

/// `percept fuse`: completions of up to three user images, sampled at
/// `temperature` (below 1 with the generator's batch norm readjusted).
pub fn fuse(
    weights: &Path,
    inputs: &[PathBuf],
    samples: usize,
    temperature: f32,
    out: &Path,
    device: Option<Arc<Device>>,
) -> Result<()> {
    if !(temperature > 0.0 && temperature <= MAX_TEMPERATURE) {
        return Err(Error::Invalid(format!(
            "--temperature must be in (0, {MAX_TEMPERATURE}] (1 samples the model's prior), got {temperature}"
        )));
    }
    if samples == 0 || samples > MAX_FUSE_SAMPLES {
        return Err(Error::Invalid(format!(
            "--samples must be 1..{MAX_FUSE_SAMPLES} (the picture shows each one), got {samples}"
        )));
    }
    if inputs.len() > crate::data::fusion::MAX_VIEWS {
        return Err(Error::Invalid(format!(
            "at most {} --in images, got {}",
            crate::data::fusion::MAX_VIEWS,
            inputs.len()
        )));
    }
    let views: Vec<_> = inputs.iter().map(|p| picture::load_view(p)).collect::<Result<_>>()?;
    let (ck, mut cfg) = load(weights)?;
    if temperature != 1.0 && cfg.groups().is_empty() {
        return Err(Error::file(
            weights,
            format!("is a {} with no latent groups to sample: --temperature does not apply", eval::label(&cfg)),
        ));
    }
    cfg.temperature = temperature;
    let ck = if temperature == 1.0 {
        ck
    } else {
        super::temperature::readjust_batch_norm(&cfg, &ck, super::temperature::READJUST_RUNS, device.as_ref())
            .map_err(|e| Error::file(weights, e.to_string()))?
    };
    let mut generate = loaded(&cfg, &ck, weights, Mode::Generate, 1, device.as_ref())?;
    let (img, _) = picture::fuse(&mut generate, &views, samples)?;
    picture::save_png(&img, out)?;
    let at = if temperature == 1.0 {
        String::new()
    } else {
        let n = super::temperature::READJUST_RUNS * super::temperature::READJUST_BATCH;
        format!(" at temperature {temperature} (batch norm readjusted on {n} prior samples)")
    };
    println!(
        "{} samples{at} from {} view(s) with {} ({}): {}",
        samples,
        views.len(),
        eval::label(&cfg),
        weights.display(),
        out.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checkpoints_of_one_architecture_are_told_apart_by_their_files() {
        let (a, b, c, d) = (
            PathBuf::from("runs/fusionvae-3000.safetensors"),
            PathBuf::from("runs/fusionvae-4000.safetensors"),
            PathBuf::from("runs/cvae.safetensors"),
            PathBuf::from("other/fusionvae-4000.safetensors"),
        );
        let tags = distinct_tags(&[("fusionvae", &a), ("fusionvae", &b), ("cvae", &c)]);
        assert_eq!(
            tags,
            [("fusionvae-3000".to_string(), true), ("fusionvae-4000".to_string(), true), ("cvae".to_string(), false)]
        );
        let tags = distinct_tags(&[("fusionvae", &b), ("fusionvae", &d)]);
        assert_eq!(tags, [("fusionvae-4000-1".to_string(), true), ("fusionvae-4000-2".to_string(), true)]);
    }
}
