//! `percept curves`: learning curves from training metrics logs (the JSON
//! lines of `--metrics`) as a PNG line chart: one line per run, a metric of
//! its epoch lines (e.g. the held-out `eval_mse_min` of `--eval-every`)
//! against the samples seen, and dashed reference lines for values a run
//! logs but does not train (e.g. `eval_icp_aee_static`, ICP on the same
//! held-out pairs).

use crate::viz::chart::{Chart, Series};
use crate::{Error, Result};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub struct CurvesArgs {
    /// (legend label, metrics log).
    pub runs: Vec<(String, PathBuf)>,
    /// The metric: a key of the logs' epoch lines.
    pub y: String,
    /// Multiplies every value (100: metres to cm, or values in 10^-2).
    pub scale: f64,
    /// (legend label, key): the key's last value in the first run's log, dashed across the chart.
    pub references: Vec<(String, String)>,
    pub title: Option<String>,
    pub y_label: Option<String>,
    pub y_range: Option<(f64, f64)>,
    pub out: PathBuf,
}

/// Splits "LABEL=VALUE" (the label may not be empty; the value may hold '=').
pub fn labelled(arg: &str, what: &str) -> Result<(String, String)> {
    match arg.split_once('=') {
        Some((l, v)) if !l.is_empty() && !v.is_empty() => Ok((l.to_string(), v.to_string())),
        _ => Err(Error::Invalid(format!("{what} must be LABEL=VALUE, got '{arg}'"))),
    }
}

/// (samples seen, value) of every epoch line of `path` that has `key`, in
/// order of samples; where a resumed run logged a point twice, the later line wins.
pub fn read_curve(path: &Path, key: &str) -> Result<Vec<(f64, f64)>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut points = BTreeMap::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let v: serde_json::Value = serde_json::from_str(line)
            .map_err(|e| Error::file(path, format!("line {}: not a JSON metrics line ({e})", i + 1)))?;
        if v["kind"] != "epoch" || v.get(key).is_none() {
            continue;
        }
        // Logs written before "samples" existed have the step only.
        let x = v["samples"]
            .as_u64()
            .or_else(|| v["step"].as_u64())
            .ok_or_else(|| Error::file(path, format!("line {}: an epoch line without 'samples' or 'step'", i + 1)))?;
        // null: a NaN the log could not hold (e.g. an AP without detections).
        points.insert(x, v[key].as_f64().unwrap_or(f64::NAN));
    }
    if points.is_empty() {
        return Err(Error::file(
            path,
            format!("has no epoch line with '{key}' (was the run trained with --eval-every?)"),
        ));
    }
    Ok(points.into_iter().map(|(x, y)| (x as f64, y)).collect())
}

pub fn curves(args: &CurvesArgs) -> Result<()> {
    if args.runs.is_empty() {
        return Err(Error::Invalid("give at least one --run LABEL=METRICS.jsonl".into()));
    }
    if !args.scale.is_finite() || args.scale == 0.0 {
        return Err(Error::Invalid(format!("--scale must be finite and non-zero, got {}", args.scale)));
    }
    crate::fsutil::check_writable_file(&args.out, "the picture (--out)")?;
    let scaled = |p: Vec<(f64, f64)>| p.into_iter().map(|(x, y)| (x, y * args.scale)).collect::<Vec<_>>();
    let mut series = Vec::new();
    for (label, path) in &args.runs {
        series.push(Series { label: label.clone(), points: scaled(read_curve(path, &args.y)?), dashed: false });
    }
    let x_max = series.iter().flat_map(|s| s.points.iter().map(|p| p.0)).fold(0.0, f64::max);
    for (label, key) in &args.references {
        let curve = read_curve(&args.runs[0].1, key)?;
        let y = curve.last().expect("read_curve returns points").1 * args.scale;
        series.push(Series { label: label.clone(), points: vec![(0.0, y), (x_max, y)], dashed: true });
    }
    let chart = Chart {
        title: args.title.clone().unwrap_or_else(|| args.y.clone()),
        x_label: "samples seen".into(),
        y_label: args.y_label.clone().unwrap_or_else(|| args.y.clone()),
        series,
        y_range: args.y_range,
    };
    if let Some((what, text, most)) = chart.text_too_long() {
        let flag = match what {
            "title" => "--title",
            "y label" => "--y-label",
            _ => "a --run or --reference label",
        };
        return Err(Error::Invalid(format!(
            "{flag} '{text}' is {} characters; at most {most} fit the chart",
            text.chars().count()
        )));
    }
    crate::viz::save_png(&chart.render(), &args.out)?;
    for s in &chart.series {
        let last = s.points.last().map(|p| p.1).unwrap_or(f64::NAN);
        println!("{:<24} {} points, last {last:.4}", s.label, s.points.len());
    }
    println!("wrote {}", args.out.display());
    Ok(())
}
