//! What `percept train digits-mlp` and `percept eval digits-mlp` do, behind
//! the command line's parsing.

use super::{Config, NAME, TrainJob, accuracy, eval_graph, train_graph};
use crate::graph::{AnyExecutor, Plan};
use crate::models::cli_support::adapter_label;
use crate::train::Checkpoint;
use crate::train::trainer::load_for_inference;
use crate::{Device, Error, Result};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// `percept train digits-mlp` options; None takes `Config::default()`'s value.
pub struct TrainArgs {
    pub epochs: Option<usize>,
    pub batch: Option<usize>,
    pub lr: Option<f32>,
    pub hidden: Option<usize>,
    pub seed: u64,
    pub out: PathBuf,
    pub metrics: Option<PathBuf>,
    pub resume: Option<PathBuf>,
}

pub fn train(args: &TrainArgs, device: Option<Arc<Device>>) -> Result<()> {
    let d = Config::default();
    let cfg = Config {
        epochs: args.epochs.unwrap_or(d.epochs),
        batch: args.batch.unwrap_or(d.batch),
        lr: args.lr.unwrap_or(d.lr),
        hidden: args.hidden.unwrap_or(d.hidden),
        seed: args.seed,
    };
    if cfg.batch == 0 || cfg.hidden == 0 || cfg.epochs == 0 || cfg.lr.is_nan() || cfg.lr <= 0.0 {
        return Err(Error::Invalid("--epochs, --batch and --hidden must be positive and --lr > 0".into()));
    }
    let train_digits = crate::data::digits::split().0.len();
    if cfg.batch > train_digits {
        return Err(Error::Invalid(format!("--batch {} is larger than the {train_digits} training digits", cfg.batch)));
    }
    crate::fsutil::check_writable_file(&args.out, "the checkpoint (--out)")?;
    let job = TrainJob {
        cfg: cfg.clone(),
        out: args.out.clone(),
        metrics: args.metrics.clone(),
        resume: args.resume.clone(),
        progress: true,
    };
    let mut exe = AnyExecutor::new(device.as_ref(), &Plan::new(&train_graph(&cfg)?)?)?;
    let mut eval =
        AnyExecutor::new(device.as_ref(), &Plan::new(&eval_graph(cfg.hidden, crate::data::digits::TEST_IMAGES)?)?)?;
    let label = adapter_label(device.as_ref());
    println!(
        "training {NAME} on {label}: {} epochs, batch {}, Adam lr {}, seed {}",
        cfg.epochs, cfg.batch, cfg.lr, cfg.seed
    );
    let t0 = std::time::Instant::now();
    let outcome = job.run(&mut exe, &mut eval, |s| println!("{s}"))?;
    println!(
        "test accuracy {:.2}% after {} steps in {:.1} s on {label}; checkpoint {}",
        outcome.test_accuracy * 100.0,
        outcome.losses.len(),
        t0.elapsed().as_secs_f64(),
        args.out.display()
    );
    Ok(())
}

/// Test accuracy and the confusion matrix of a checkpoint on the held-out digits.
pub fn evaluate(weights: &Path, device: Option<Arc<Device>>) -> Result<()> {
    let ck = Checkpoint::load(weights)?;
    let cfg = Config::from_metadata(&ck.metadata).map_err(|e| Error::file(weights, e.to_string()))?;
    let data = crate::data::digits::load()?;
    let (_, test) = crate::data::digits::split();
    let mut exe = AnyExecutor::new(device.as_ref(), &Plan::new(&eval_graph(cfg.hidden, test.len())?)?)?;
    load_for_inference(&mut exe, &ck, false).map_err(|e| Error::file(weights, e.to_string()))?;
    let (acc, confusion) = accuracy(&mut exe, &data, &test)?;
    println!("{NAME} ({}): test accuracy {:.2}% on {} held-out digits", weights.display(), acc * 100.0, test.len());
    println!("confusion matrix (rows: true digit, columns: predicted)");
    println!("     {}", (0..10).map(|c| format!("{c:>4}")).collect::<String>());
    for (t, row) in confusion.iter().enumerate() {
        println!("  {t}: {}", row.iter().map(|n| format!("{n:>4}")).collect::<String>());
    }
    Ok(())
}
