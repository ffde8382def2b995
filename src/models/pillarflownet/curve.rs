//! The learning curve of a PillarFlowNet run: every N epochs the weights
//! being trained are copied into an inference executor and evaluated on the
//! first pairs of a held-out split (the metrics of `percept eval
//! pillarflownet`), and the numbers go to the metrics log, where `percept
//! curves` draws them against the samples seen. The ICP and zero-flow
//! baselines of the same pairs are computed once and logged beside them, so
//! that a curve can be read against them.

use super::Config;
use super::detect::Detector;
use super::eval::{Report, aps, evaluate_detectors};
use super::frames::PairSet;
use crate::graph::Executor;
use crate::train::trainer::{checkpoint_of, load_for_inference};
use crate::{Device, Error, Result};
use std::path::PathBuf;
use std::sync::Arc;

/// What the held-out evaluation during training does.
#[derive(Clone)]
pub struct HeldOut {
    /// Evaluate after every this many epochs and after the last.
    pub every_epochs: usize,
    /// A KITTI tracking directory (the simulated test split).
    pub data: PathBuf,
    /// Its first this many pairs.
    pub pairs: usize,
    /// The adapter of the inference graph (None: the CPU reference).
    pub device: Option<Arc<Device>>,
}

pub struct CurveEvaluator {
    set: PairSet,
    held: HeldOut,
    epochs: usize,
    detector: Vec<(String, Detector)>,
    /// Zero flow's and ICP's numbers on the same pairs (fixed: logged with every evaluation).
    baselines: Vec<(String, f64)>,
}

impl CurveEvaluator {
    /// Opens the held-out pairs and runs the baselines on them once.
    pub fn new(cfg: &Config, held: &HeldOut, epochs: usize) -> Result<CurveEvaluator> {
        if held.every_epochs == 0 || held.pairs == 0 {
            return Err(Error::Invalid("--eval-every and --eval-pairs must be positive".into()));
        }
        let set = PairSet::open(&held.data)?;
        if set.pairs.is_empty() {
            return Err(Error::file(&held.data, "holds no frame pairs to evaluate on (--eval-data)"));
        }
        let device = held.device.as_ref();
        let base = evaluate_detectors(&mut [], &set, Some(held.pairs), true, device, |_, _| {})?;
        let mut baselines = Vec::new();
        for (m, key) in base.methods.iter().zip(["zero", "icp"]) {
            let f = m.flow.as_ref().expect("the baselines estimate flow");
            baselines.push((format!("eval_{key}_aee"), f.all.aee()));
            baselines.push((format!("eval_{key}_aee_static"), f.stat.aee()));
            baselines.push((format!("eval_{key}_aee_dynamic"), f.dynamic.aee()));
            baselines.push((format!("eval_{key}_aee_static_ground"), f.static_ground.aee()));
            baselines.push((format!("eval_{key}_aee_static_above"), f.static_above.aee()));
            let r = m.readout.as_ref().expect("the baselines estimate flow");
            baselines.push((format!("eval_{key}_ego_error"), r.ego_error()));
            baselines.push((format!("eval_{key}_ego_gain"), r.gain()));
        }
        let detector = vec![(cfg.label(), Detector::new(cfg, device)?)];
        Ok(CurveEvaluator { set, held: held.clone(), epochs, detector, baselines })
    }

    /// Is epoch `epoch` (counted from 0) one to evaluate after?
    pub fn due(&self, epoch: usize) -> bool {
        (epoch + 1).is_multiple_of(self.held.every_epochs) || epoch + 1 == self.epochs
    }

    /// Evaluates the training executor's current weights: metrics-log entries.
    pub fn evaluate<E: Executor>(&mut self, train: &E) -> Result<Vec<(String, f64)>> {
        let ck = checkpoint_of(train, &Default::default())?;
        load_for_inference(&mut self.detector[0].1.exe, &ck, true)?;
        let device = self.held.device.clone();
        let report = evaluate_detectors(
            &mut self.detector,
            &self.set,
            Some(self.held.pairs),
            false,
            device.as_ref(),
            |_, _| {},
        )?;
        let mut out = report_metrics(&report);
        out.extend(self.baselines.iter().cloned());
        Ok(out)
    }
}

/// The network's row of a report as metrics-log entries (NaN where a mode has no such number).
fn report_metrics(report: &Report) -> Vec<(String, f64)> {
    let m = &report.methods[0];
    let mut out = Vec::new();
    if let Some(f) = &m.flow {
        let groups = [
            ("", &f.all),
            ("_static", &f.stat),
            ("_dynamic", &f.dynamic),
            ("_static_ground", &f.static_ground),
            ("_static_above", &f.static_above),
        ];
        for (name, g) in groups {
            out.push((format!("eval_aee{name}"), g.aee()));
            out.push((format!("eval_inliers{name}"), g.inlier_rate()));
        }
    }
    if let Some(r) = &m.readout {
        out.push(("eval_ego_error".into(), r.ego_error()));
        out.push(("eval_ego_gain".into(), r.gain()));
    }
    if let Some(frames) = &m.detection {
        let a = aps(frames);
        for (name, v) in ["eval_ap3d_0.7", "eval_ap3d_0.5", "eval_ap_bev_0.7", "eval_ap_bev_0.5"].iter().zip(a) {
            out.push((name.to_string(), v.unwrap_or(f64::NAN)));
        }
    }
    out
}
