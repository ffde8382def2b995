//! `percept eval pillarflownet`: Tables 3.2 (AEE, ACD), 3.3 (inlier and
//! outlier rates) and 3.4 (AP) on a KITTI tracking directory, for one or
//! more checkpoints beside the zero-flow and ICP baselines.

use super::Config;
use super::detect::{Detector, Prediction};
use super::frames::{FramePair, PairSet};
use super::icp::Icp;
use crate::metrics::detection::{FrameBoxes, IouKind, average_precision};
use crate::metrics::ego_readout::EgoReadout;
use crate::metrics::scene_flow::FlowMetrics;
use crate::{Device, Result};
use serde_json::{Value, json};
use std::path::PathBuf;
use std::sync::Arc;

/// One method's results: flow metrics (None: it does not estimate flow) and detection frames.
pub struct MethodResult {
    pub method: String,
    pub mode: String,
    pub flow: Option<FlowMetrics>,
    /// How well the static flow reads the ego-motion (with `flow`).
    pub readout: Option<EgoReadout>,
    pub detection: Option<Vec<FrameBoxes>>,
    /// Mean network time per pair (ms), submit to read-back (printed, never in the JSON).
    pub ms_per_pair: f64,
}

pub struct Report {
    pub data: PathBuf,
    pub pairs: usize,
    pub points: u64,
    pub dynamic_points: u64,
    pub vehicles: usize,
    pub methods: Vec<MethodResult>,
    /// The first pair and the first checkpoint's prediction of it (for `--picture`).
    pub first: Option<(FramePair, Prediction)>,
}

/// Evaluates the checkpoints (and the baselines when `baselines`) on every
/// pair of `set` (the first `max_pairs` when given); `progress(done, total)`.
pub fn evaluate(
    weights: &[PathBuf],
    set: &PairSet,
    max_pairs: Option<usize>,
    baselines: bool,
    device: Option<&Arc<Device>>,
    progress: impl FnMut(usize, usize),
) -> Result<Report> {
    let mut detectors: Vec<(String, Detector)> = Vec::new();
    for w in weights {
        let d = Detector::load(w, device)?;
        let label = format!(
            "PillarFlowNet {} ({})",
            d.cfg.label(),
            w.file_name().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default()
        );
        detectors.push((label, d));
    }
    evaluate_detectors(&mut detectors, set, max_pairs, baselines, device, progress)
}

/// As `evaluate`, for detectors (named as the tables print them) that hold their weights already.
pub fn evaluate_detectors(
    detectors: &mut [(String, Detector)],
    set: &PairSet,
    max_pairs: Option<usize>,
    baselines: bool,
    device: Option<&Arc<Device>>,
    mut progress: impl FnMut(usize, usize),
) -> Result<Report> {
    let pairs = max_pairs.unwrap_or(usize::MAX).min(set.pairs.len());
    let capacity = detectors
        .iter()
        .map(|(_, d)| d.cfg.max_points)
        .max()
        .unwrap_or(Config::new("tiny", super::Mode::MultiTask)?.max_points);
    let mut icp = if baselines { Some(Icp::new(device)?) } else { None };
    let mut methods: Vec<MethodResult> = Vec::new();
    if baselines {
        for name in ["Zero flow", "ICP (rigid ego-motion)"] {
            methods.push(MethodResult {
                method: name.into(),
                mode: "-".into(),
                flow: Some(FlowMetrics::default()),
                readout: Some(EgoReadout::default()),
                detection: None,
                ms_per_pair: 0.0,
            });
        }
    }
    for (label, d) in detectors.iter() {
        methods.push(MethodResult {
            method: label.clone(),
            mode: d.cfg.mode.label().into(),
            flow: d.cfg.mode.flows().then(FlowMetrics::default),
            readout: d.cfg.mode.flows().then(EgoReadout::default),
            detection: d.cfg.mode.detects().then(Vec::new),
            ms_per_pair: 0.0,
        });
    }
    let (mut points, mut dynamic_points, mut vehicles) = (0u64, 0u64, 0usize);
    let mut first = None;
    for i in 0..pairs {
        let mut pair = set.load(i)?;
        pair.crop();
        pair.limit(capacity);
        points += pair.points0.len() as u64;
        dynamic_points += pair.dynamic.iter().filter(|d| **d).count() as u64;
        let (truth, ignored) = pair.vehicles();
        vehicles += truth.len();
        let z: Vec<f32> = pair.points0.iter().map(|p| p[2]).collect();
        let sequence = pair.name.rsplit_once('/').map_or(pair.name.as_str(), |(s, _)| s).to_string();
        let add = |r: &mut MethodResult, f: &[[f32; 3]]| {
            r.flow.as_mut().expect("a flow method").add_frame_at(f, &pair.flow, &pair.dynamic, &z);
            r.readout.as_mut().expect("a flow method").add(&sequence, f, &pair.flow, &pair.dynamic);
        };
        let mut m = 0;
        if let Some(icp) = icp.as_mut() {
            add(&mut methods[0], &vec![[0.0f32; 3]; pair.points0.len()]);
            let t0 = std::time::Instant::now();
            let f = icp.flow(&pair.points0, &pair.points1)?;
            methods[1].ms_per_pair += t0.elapsed().as_secs_f64() * 1e3;
            add(&mut methods[1], &f);
            m = 2;
        }
        for (_, d) in detectors.iter_mut() {
            let t0 = std::time::Instant::now();
            let p = d.predict(&pair)?;
            let r = &mut methods[m];
            r.ms_per_pair += t0.elapsed().as_secs_f64() * 1e3;
            if r.flow.is_some() {
                add(r, &p.flow);
            }
            if let Some(frames) = r.detection.as_mut() {
                frames.push(FrameBoxes {
                    detections: p.detections.iter().map(|d| (d.bbox, d.score)).collect(),
                    truth: truth.clone(),
                    ignored: ignored.clone(),
                });
            }
            if first.is_none() {
                first = Some((pair.clone(), p));
            }
            m += 1;
        }
        progress(i + 1, pairs);
    }
    for r in &mut methods {
        r.ms_per_pair /= pairs.max(1) as f64;
    }
    Ok(Report { data: set.dir.root.clone(), pairs, points, dynamic_points, vehicles, methods, first })
}

fn cm(v: f64) -> String {
    if v.is_nan() { "-".into() } else { format!("{:.1} cm", 100.0 * v) }
}
fn pct(v: f64) -> String {
    if v.is_nan() { "-".into() } else { format!("{:.1} %", 100.0 * v) }
}
fn ap_pct(v: Option<f64>) -> String {
    v.map(|x| format!("{:.1} %", 100.0 * x)).unwrap_or_else(|| "-".into())
}

/// AP at (3D 0.7, 3D 0.5, BEV 0.7, BEV 0.5).
pub fn aps(frames: &[FrameBoxes]) -> [Option<f64>; 4] {
    [
        average_precision(frames, IouKind::Full3d, 0.7),
        average_precision(frames, IouKind::Full3d, 0.5),
        average_precision(frames, IouKind::Bev, 0.7),
        average_precision(frames, IouKind::Bev, 0.5),
    ]
}

impl Report {
    pub fn tables(&self) -> String {
        let mut s = format!(
            "{} frame pairs of {} ({} points of first sweeps, {:.1}% dynamic; {} vehicles with >= {} points)\n",
            self.pairs,
            self.data.display(),
            self.points,
            100.0 * self.dynamic_points as f64 / self.points.max(1) as f64,
            self.vehicles,
            super::MIN_BOX_POINTS
        );
        let w = self.methods.iter().map(|m| m.method.len()).max().unwrap_or(10).max(10);
        s.push_str("\nScene flow (Table 3.2): average endpoint error and average cosine distance (eps 0.05 m)\n");
        s.push_str(&format!(
            "{:<w$} {:<4} {:>9} {:>9} {:>9} {:>7} {:>7} {:>7}\n",
            "method", "mode", "AEE all", "static", "dynamic", "ACD all", "static", "dynamic"
        ));
        for m in &self.methods {
            if let Some(f) = &m.flow {
                s.push_str(&format!(
                    "{:<w$} {:<4} {:>9} {:>9} {:>9} {:>7.3} {:>7.3} {:>7.3}\n",
                    m.method,
                    m.mode,
                    cm(f.all.aee()),
                    cm(f.stat.aee()),
                    cm(f.dynamic.aee()),
                    f.all.acd(),
                    f.stat.acd(),
                    f.dynamic.acd()
                ));
            }
        }
        s.push_str("\nScene flow (Table 3.3): inliers (EE < 10 cm) and outliers (EE > 30 cm)\n");
        s.push_str(&format!(
            "{:<w$} {:<4} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8}\n",
            "method", "mode", "in all", "static", "dynamic", "out all", "static", "dynamic"
        ));
        for m in &self.methods {
            if let Some(f) = &m.flow {
                s.push_str(&format!(
                    "{:<w$} {:<4} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8}\n",
                    m.method,
                    m.mode,
                    pct(f.all.inlier_rate()),
                    pct(f.stat.inlier_rate()),
                    pct(f.dynamic.inlier_rate()),
                    pct(f.all.outlier_rate()),
                    pct(f.stat.outlier_rate()),
                    pct(f.dynamic.outlier_rate())
                ));
            }
        }
        let ground = self
            .methods
            .iter()
            .filter_map(|m| m.flow.as_ref())
            .next()
            .map(|f| f.static_ground.points as f64 / f.stat.points.max(1) as f64);
        s.push_str(&format!(
            "\nStatic points by height (diagnostic, not in the dissertation): AEE at ground level (z < {} m, {:.0}% \
             of static points) and above\n",
            crate::metrics::scene_flow::GROUND_LEVEL_Z,
            100.0 * ground.unwrap_or(f64::NAN)
        ));
        s.push_str(&format!("{:<w$} {:<4} {:>9} {:>9}\n", "method", "mode", "ground", "above"));
        for m in &self.methods {
            if let Some(f) = &m.flow {
                s.push_str(&format!(
                    "{:<w$} {:<4} {:>9} {:>9}\n",
                    m.method,
                    m.mode,
                    cm(f.static_ground.aee()),
                    cm(f.static_above.aee())
                ));
            }
        }
        s.push_str(&self.readout_table(w));
        s.push_str("\n3D detection of cars and vans (Table 3.4): AP over 40 recall points\n");
        s.push_str(&format!(
            "{:<w$} {:<4} {:>9} {:>9} {:>9} {:>9}\n",
            "method", "mode", "3D @0.7", "3D @0.5", "BEV @0.7", "BEV @0.5"
        ));
        for m in &self.methods {
            if let Some(frames) = &m.detection {
                let a = aps(frames);
                s.push_str(&format!(
                    "{:<w$} {:<4} {:>9} {:>9} {:>9} {:>9}\n",
                    m.method,
                    m.mode,
                    ap_pct(a[0]),
                    ap_pct(a[1]),
                    ap_pct(a[2]),
                    ap_pct(a[3])
                ));
            }
        }
        s
    }

    /// The ego-motion readout (`metrics::ego_readout`): error and gain per
    /// method, then each sequence's true step beside each method's.
    fn readout_table(&self, w: usize) -> String {
        let flows: Vec<(&MethodResult, &EgoReadout)> =
            self.methods.iter().filter_map(|m| m.readout.as_ref().map(|r| (m, r))).collect();
        let Some((_, first)) = flows.first() else { return String::new() };
        let mut s = String::from(
            "\nStatic flow as an ego-motion readout (diagnostic, not in the dissertation): per pair the mean flow of \
             the static points, predicted against true; ego error = mean distance between the two, gain = slope of \
             the predicted on the true (1: follows the motion, 0: one step for every pair)\n",
        );
        s.push_str(&format!("{:<w$} {:<4} {:>9} {:>6}\n", "method", "mode", "ego error", "gain"));
        for (m, r) in &flows {
            let gain = r.gain();
            let gain = if gain.is_nan() { "-".to_string() } else { format!("{gain:.2}") };
            s.push_str(&format!("{:<w$} {:<4} {:>9} {:>6}\n", m.method, m.mode, cm(r.ego_error()), gain));
        }
        s.push_str("mean step per sequence (m per sweep): true, then each method's in the order above\n");
        let per: Vec<_> = flows.iter().map(|(_, r)| r.sequences()).collect();
        for (i, seq) in first.sequences().iter().enumerate() {
            s.push_str(&format!("  {:<12} {:>3} pairs  true {:>5.2} |", seq.sequence, seq.pairs, seq.truth));
            for p in &per {
                s.push_str(&format!(" {:>5.2}", p[i].predicted));
            }
            s.push('\n');
        }
        s
    }

    pub fn json(&self) -> Value {
        let num = |v: f64| if v.is_nan() { Value::Null } else { json!(v) };
        let methods: Vec<Value> = self
            .methods
            .iter()
            .map(|m| {
                // No timings here: the JSON must reproduce bit for bit.
                let mut o = json!({"method": m.method, "mode": m.mode});
                if let Some(f) = &m.flow {
                    let groups = [
                        ("all", &f.all),
                        ("static", &f.stat),
                        ("dynamic", &f.dynamic),
                        ("static_ground", &f.static_ground),
                        ("static_above", &f.static_above),
                    ];
                    for (name, g) in groups {
                        o["flow"][name] = json!({"aee": num(g.aee()), "acd": num(g.acd()),
                            "inliers": num(g.inlier_rate()), "outliers": num(g.outlier_rate()), "points": g.points});
                    }
                }
                if let Some(r) = &m.readout {
                    let seqs: Vec<Value> = r
                        .sequences()
                        .iter()
                        .map(|q| {
                            json!({"sequence": q.sequence, "pairs": q.pairs, "true_step": q.truth,
                            "predicted_step": q.predicted})
                        })
                        .collect();
                    o["ego_readout"] =
                        json!({"ego_error": num(r.ego_error()), "gain": num(r.gain()), "sequences": seqs});
                }
                if let Some(frames) = &m.detection {
                    let a = aps(frames);
                    o["detection"] = json!({"ap3d_0.7": a[0], "ap3d_0.5": a[1], "ap_bev_0.7": a[2],
                        "ap_bev_0.5": a[3]});
                }
                o
            })
            .collect();
        json!({"data": self.data.display().to_string(), "pairs": self.pairs, "points": self.points,
            "dynamic_points": self.dynamic_points, "vehicles": self.vehicles, "methods": methods})
    }
}
