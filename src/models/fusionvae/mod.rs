//! FusionVAE (dissertation ch. 5): a deep hierarchical conditional VAE that
//! fuses 0-3 corrupted views of an image with a prior learned from data and
//! samples plausible completions; and the baselines it is compared with
//! (sec. 5.4.3): CVAE, CVAE+S, FCN, FCN+S.
//!
//! - `graph.rs`: the networks as graphs (training, scoring for the NLL,
//!   generation), one builder for every architecture.
//! - `job.rs`: training (live task stream, KL warm-up and balancing, AdaMax,
//!   cosine learning rate) and checkpoints.
//! - `eval.rs`: NLL in bits/dim by importance sampling and MSE_min, per K.
//! - `picture.rs`: the Fig. 5.3-style grid and `percept fuse`.
//! - `temperature.rs`: sampling below temperature 1 (NVAE's batch-norm readjustment).

pub mod commands;
pub mod curve;
pub mod eval;
pub mod graph;
pub mod job;
pub mod net;
pub mod picture;
pub mod temperature;

use crate::data::fusion::FusionKind;
use crate::{Error, Result};
use std::collections::BTreeMap;

pub const NAME: &str = "fusionvae";

/// The architecture (sec. 5.4.3).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Arch {
    FusionVae,
    Cvae,
    CvaeS,
    Fcn,
    FcnS,
}

impl Arch {
    pub const ALL: [Arch; 5] = [Arch::Fcn, Arch::FcnS, Arch::Cvae, Arch::CvaeS, Arch::FusionVae];
    pub fn name(self) -> &'static str {
        match self {
            Arch::FusionVae => "fusionvae",
            Arch::Cvae => "cvae",
            Arch::CvaeS => "cvae-s",
            Arch::Fcn => "fcn",
            Arch::FcnS => "fcn-s",
        }
    }
    /// How the dissertation's tables name it.
    pub fn label(self) -> &'static str {
        match self {
            Arch::FusionVae => "FusionVAE",
            Arch::Cvae => "CVAE",
            Arch::CvaeS => "CVAE+S",
            Arch::Fcn => "FCN",
            Arch::FcnS => "FCN+S",
        }
    }
    pub fn parse(s: &str) -> Result<Arch> {
        Arch::ALL
            .into_iter()
            .find(|a| a.name() == s)
            .ok_or_else(|| Error::Invalid(format!("unknown architecture '{s}' (fusionvae, cvae, cvae-s, fcn, fcn-s)")))
    }
    /// Has latent variables (and so an NLL estimate).
    pub fn latent(self) -> bool {
        !matches!(self, Arch::Fcn | Arch::FcnS)
    }
    /// Decoder features take max-aggregated context features at every scale.
    pub fn skips(self) -> bool {
        matches!(self, Arch::CvaeS | Arch::FcnS)
    }
}

/// How context features are fused (Table 5.6).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AggKind {
    Max,
    Mean,
    Bayes,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Aggregation {
    pub kind: AggKind,
    /// `All`: the generator's features are aggregated with the views';
    /// `Add` (false): they are added to the aggregate.
    pub all: bool,
}

impl Aggregation {
    pub const MAX_ADD: Aggregation = Aggregation { kind: AggKind::Max, all: false };
    pub fn name(self) -> &'static str {
        match (self.kind, self.all) {
            (AggKind::Max, false) => "max-add",
            (AggKind::Mean, false) => "mean-add",
            (AggKind::Bayes, false) => "bayes-add",
            (AggKind::Max, true) => "max-all",
            (AggKind::Mean, true) => "mean-all",
            (AggKind::Bayes, true) => "bayes-all",
        }
    }
    pub fn parse(s: &str) -> Result<Aggregation> {
        let all = [AggKind::Max, AggKind::Mean, AggKind::Bayes]
            .into_iter()
            .flat_map(|kind| [false, true].map(|all| Aggregation { kind, all }));
        all.into_iter().find(|a| a.name() == s).ok_or_else(|| {
            Error::Invalid(format!(
                "unknown aggregation '{s}' (max-add, mean-add, bayes-add, max-all, mean-all, bayes-all)"
            ))
        })
    }
}

/// What the approximate posterior sees (Table 5.5).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Posterior {
    /// q(z | y): the target only (FusionVAE).
    Target,
    /// q(z | x, y): the target and the aggregated views.
    TargetAndViews,
    /// q(z | y) as NVAE's residual normal on the prior p(z | x):
    /// mu_q = mu_p + dmu(y, z_<l), log sigma_q = log sigma_p + dlog sigma(y, z_<l).
    /// The target encoder still sees only y, but the sample z moves with the
    /// views through the prior, so the generator learns to use them. Not in
    /// the dissertation's text; NVAE (which FusionVAE builds on) uses it.
    Residual,
}

impl Posterior {
    pub fn name(self) -> &'static str {
        match self {
            Posterior::Target => "y",
            Posterior::TargetAndViews => "xy",
            Posterior::Residual => "residual",
        }
    }
    pub fn parse(s: &str) -> Result<Posterior> {
        match s {
            "y" => Ok(Posterior::Target),
            "xy" => Ok(Posterior::TargetAndViews),
            "residual" => Ok(Posterior::Residual),
            _ => Err(Error::Invalid(format!(
                "unknown posterior '{s}' (y: q(z|y), xy: q(z|x,y), residual: q(z|y) as a residual on the prior)"
            ))),
        }
    }
}

/// The decoder's output distribution (sec. 5.4.5).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Likelihood {
    Bernoulli,
    /// Discretised logistic mixture with this many components.
    Logistic(usize),
}

impl Likelihood {
    pub fn name(self) -> String {
        match self {
            Likelihood::Bernoulli => "bernoulli".into(),
            Likelihood::Logistic(m) => format!("logistic{m}"),
        }
    }
    pub fn parse(s: &str) -> Result<Likelihood> {
        if s == "bernoulli" {
            return Ok(Likelihood::Bernoulli);
        }
        s.strip_prefix("logistic")
            .and_then(|m| if m.is_empty() { Some(5) } else { m.parse().ok() })
            .filter(|&m| (1..=crate::ops::vae::MAX_MIXTURE).contains(&m))
            .map(Likelihood::Logistic)
            .ok_or_else(|| {
                Error::Invalid(format!("unknown likelihood '{s}' (bernoulli, logistic, logisticM with M components)"))
            })
    }
    /// Decoder output channels for one grey image.
    pub fn channels(self) -> usize {
        match self {
            Likelihood::Bernoulli => 1,
            Likelihood::Logistic(m) => crate::ops::vae::mixture_params(m, 1),
        }
    }
}

/// Network sizes: latent groups per scale (4x4, 8x8), latent channels, feature width.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Size {
    pub name: &'static str,
    pub groups: [usize; 2],
    pub latent: usize,
    pub width: usize,
}

impl Size {
    /// Table 5.1's FusionMNIST latent structure: 5 groups at 4x4 and 2 at 8x8, 10 channels.
    /// The dissertation gives no feature widths; 16 keeps training affordable on a CPU.
    pub const PAPER: Size = Size { name: "paper", groups: [5, 2], latent: 10, width: 16 };
    /// For tests: one group per scale.
    pub const TINY: Size = Size { name: "tiny", groups: [1, 1], latent: 4, width: 8 };
    pub fn parse(s: &str) -> Result<Size> {
        match s {
            "paper" => Ok(Size::PAPER),
            "tiny" => Ok(Size::TINY),
            _ => Err(Error::Invalid(format!("unknown config '{s}' (tiny, paper)"))),
        }
    }
}

/// Everything that fixes a FusionVAE run.
#[derive(Clone, Debug, PartialEq)]
pub struct Config {
    pub dataset: FusionKind,
    pub arch: Arch,
    pub agg: Aggregation,
    pub posterior: Posterior,
    pub likelihood: Likelihood,
    pub size: Size,
    /// Feature width actually used: the size's, or for baselines the width
    /// that gives about as many parameters as FusionVAE (sec. 5.4.3).
    pub width: usize,
    pub batch: usize,
    pub steps: usize,
    /// Steps over which beta rises from 0 to 1 (KL balancing runs meanwhile).
    pub warmup: usize,
    pub lr_max: f32,
    pub lr_min: f32,
    pub seed: u64,
    /// Generate graphs only: the prior's standard deviations are scaled by
    /// this (NVAE's sampling temperature; 1 samples the model's prior). A
    /// sampling choice, not part of the model: never recorded in metadata.
    pub temperature: f32,
    /// Generate graphs only: batch norm from each batch's statistics,
    /// updating the running ones in place (`temperature.rs`). Never recorded.
    pub bn_batch_stats: bool,
}

impl Config {
    pub fn new(dataset: FusionKind, arch: Arch, size: Size, steps: usize) -> Result<Config> {
        let mut cfg = Config {
            dataset,
            arch,
            agg: Aggregation::MAX_ADD,
            posterior: Posterior::Target,
            likelihood: Likelihood::Bernoulli,
            size,
            width: size.width,
            batch: 32,
            steps,
            warmup: (steps * 3 / 10).max(1),
            lr_max: 1e-2,
            lr_min: 1e-4,
            seed: 0,
            temperature: 1.0,
            bn_batch_stats: false,
        };
        cfg.width = graph::matched_width(&cfg)?;
        Ok(cfg)
    }

    /// What a checkpoint records (and `from_metadata` reads back).
    pub fn metadata(&self) -> BTreeMap<String, String> {
        [
            ("model", NAME.to_string()),
            ("dataset", self.dataset.name().to_string()),
            ("arch", self.arch.name().to_string()),
            ("agg", self.agg.name().to_string()),
            ("posterior", self.posterior.name().to_string()),
            ("likelihood", self.likelihood.name()),
            ("config", self.size.name.to_string()),
            ("width", self.width.to_string()),
            ("batch", self.batch.to_string()),
            ("steps", self.steps.to_string()),
            ("warmup", self.warmup.to_string()),
            ("lr_max", self.lr_max.to_string()),
            ("lr_min", self.lr_min.to_string()),
            ("seed", self.seed.to_string()),
            ("percept", env!("CARGO_PKG_VERSION").to_string()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect()
    }

    pub fn from_metadata(meta: &BTreeMap<String, String>) -> Result<Config> {
        if meta.get("model").map(String::as_str) != Some(NAME) {
            return Err(Error::Invalid(format!(
                "not a {NAME} checkpoint (its model is {})",
                meta.get("model").map_or("not recorded".to_string(), |m| format!("'{m}'"))
            )));
        }
        let get = |k: &str| meta.get(k).ok_or_else(|| Error::Invalid(format!("checkpoint metadata has no '{k}'")));
        let num = |k: &str| -> Result<usize> {
            get(k)?.parse().map_err(|_| Error::Invalid(format!("checkpoint metadata '{k}' is not a number")))
        };
        let flt = |k: &str| -> Result<f32> {
            get(k)?.parse().map_err(|_| Error::Invalid(format!("checkpoint metadata '{k}' is not a number")))
        };
        Ok(Config {
            dataset: FusionKind::parse(get("dataset")?)?,
            arch: Arch::parse(get("arch")?)?,
            agg: Aggregation::parse(get("agg")?)?,
            posterior: Posterior::parse(get("posterior")?)?,
            likelihood: Likelihood::parse(get("likelihood")?)?,
            size: Size::parse(get("config")?)?,
            width: num("width")?,
            batch: num("batch")?,
            steps: num("steps")?,
            warmup: num("warmup")?,
            lr_max: flt("lr_max")?,
            lr_min: flt("lr_min")?,
            seed: get("seed")?
                .parse()
                .map_err(|_| Error::Invalid("checkpoint metadata 'seed' is not a number".into()))?,
            temperature: 1.0,
            bn_batch_stats: false,
        })
    }

    /// Latent groups in generation order (4x4 first), with their spatial side.
    pub fn groups(&self) -> Vec<usize> {
        match self.arch {
            Arch::FusionVae => {
                std::iter::repeat_n(4, self.size.groups[0]).chain(std::iter::repeat_n(8, self.size.groups[1])).collect()
            }
            Arch::Cvae | Arch::CvaeS => vec![4],
            Arch::Fcn | Arch::FcnS => vec![],
        }
    }
}
