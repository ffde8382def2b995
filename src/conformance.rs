//! The conformance suite: every op's samples run on the GPU and checked
//! against the CPU reference, element by element, at each sample's stated
//! tolerance. `percept conformance` prints it as a table; tests assert it.

use crate::device::Device;
use crate::graph::{CpuExecutor, GpuExecutor, Graph, Plan};
use crate::ops::{Sample, Tol};
use crate::tensor::Tensor;
use crate::{Error, Result};
use std::sync::Arc;

/// The outcome of one sample.
#[derive(Clone, Debug)]
pub struct SampleResult {
    pub name: String,
    pub op: &'static str,
    pub elements: usize,
    pub max_abs: f64,
    pub max_rel: f64,
    pub tol: Tol,
    /// Wall time of a second (warm) GPU run, submit and read-back included.
    pub gpu_seconds: f64,
    /// Why it failed (None = passed).
    pub failure: Option<String>,
}

impl SampleResult {
    pub fn passed(&self) -> bool {
        self.failure.is_none()
    }
}

/// Inputs an op updates in place: they become state values of the sample graph.
fn state_inputs(s: &Sample) -> Vec<usize> {
    s.op.inplace().into_iter().map(|(_, i)| i).collect()
}

/// A one-node graph applying the sample's op to values `in0, in1, ...`
/// (inputs, or state values where the op updates them in place).
pub fn sample_graph(s: &Sample) -> Result<Graph> {
    let mut g = Graph::new();
    let states = state_inputs(s);
    let ins = s
        .inputs
        .iter()
        .enumerate()
        .map(|(i, t)| {
            let name = format!("in{i}");
            if states.contains(&i) {
                g.state(&name, t.dtype(), t.shape().clone())
            } else {
                g.input(&name, t.dtype(), t.shape().clone())
            }
        })
        .collect::<Result<Vec<_>>>()?;
    let outs = g.apply(s.op.clone(), &ins)?;
    for (i, v) in outs.into_iter().enumerate() {
        g.output(&format!("out{i}"), v)?;
    }
    Ok(g)
}

/// Compares a GPU output with the CPU reference. Exact tolerance means equal
/// bits (any NaN matches any NaN); otherwise |g - c| <= abs + rel |c|, with
/// NaN matching NaN and infinities matching themselves.
pub fn compare(got: &Tensor, want: &Tensor, tol: Tol) -> (f64, f64, Option<String>) {
    if got.info() != want.info() {
        return (f64::INFINITY, f64::INFINITY, Some(format!("GPU gave {}, CPU {}", got.info(), want.info())));
    }
    let (g, w) = (got.to_f64_vec(), want.to_f64_vec());
    let exact = tol.abs == 0.0 && tol.rel == 0.0;
    let (mut max_abs, mut max_rel) = (0.0f64, 0.0f64);
    let mut first_bad = None;
    for i in 0..g.len() {
        let (a, b) = (g[i], w[i]);
        if a.is_nan() && b.is_nan() {
            continue;
        }
        let ok = if exact {
            got.bits(i) == want.bits(i)
        } else if a.is_infinite() || b.is_infinite() || a.is_nan() || b.is_nan() {
            a == b
        } else {
            (a - b).abs() <= tol.abs + tol.rel * b.abs()
        };
        let err = if a == b {
            0.0
        } else if a.is_finite() && b.is_finite() {
            (a - b).abs()
        } else {
            f64::INFINITY
        };
        max_abs = max_abs.max(err);
        if b != 0.0 && err.is_finite() {
            max_rel = max_rel.max(err / b.abs());
        } else if err > 0.0 {
            max_rel = f64::INFINITY;
        }
        if !ok && first_bad.is_none() {
            first_bad = Some(format!("element {i}: GPU {a:e} vs CPU {b:e}"));
        }
    }
    (max_abs, max_rel, first_bad)
}

/// Runs one sample on `device` and on the CPU.
pub fn run_sample(device: &Arc<Device>, s: &Sample) -> SampleResult {
    let op = s.op.name();
    let mut r = SampleResult {
        name: s.name.clone(),
        op,
        elements: 0,
        max_abs: 0.0,
        max_rel: 0.0,
        tol: s.tol,
        gpu_seconds: 0.0,
        failure: None,
    };
    let outcome = (|| -> Result<(Vec<Tensor>, Vec<Tensor>)> {
        let plan = Plan::new(&sample_graph(s)?)?;
        let states = state_inputs(s);
        let names: Vec<String> = (0..s.inputs.len()).map(|i| format!("in{i}")).collect();
        let feed: Vec<(&str, &Tensor)> = names
            .iter()
            .map(|n| n.as_str())
            .zip(s.inputs.iter())
            .enumerate()
            .filter(|(i, _)| !states.contains(i))
            .map(|(_, f)| f)
            .collect();
        let mut exe = GpuExecutor::new(device.clone(), &plan)?;
        let mut cpu_exe = CpuExecutor::new(&plan);
        for &i in &states {
            exe.set_state(&names[i], &s.inputs[i])?;
            cpu_exe.set_state(&names[i], &s.inputs[i])?;
        }
        let gpu = exe.run(&feed)?;
        let cpu = cpu_exe.run(&feed)?;
        // A second, timed run (in-place ops then update twice; their outputs were read already).
        let t0 = std::time::Instant::now();
        exe.run(&feed)?;
        r.gpu_seconds = t0.elapsed().as_secs_f64();
        Ok((gpu.into_tensors(), cpu.into_tensors()))
    })();
    match outcome {
        Err(e) => r.failure = Some(e.to_string()),
        Ok((gpu, cpu)) => {
            for (g, c) in gpu.iter().zip(&cpu) {
                r.elements += g.numel();
                let (a, rel, bad) = compare(g, c, s.tol);
                r.max_abs = r.max_abs.max(a);
                r.max_rel = r.max_rel.max(rel);
                if r.failure.is_none() {
                    r.failure = bad;
                }
            }
        }
    }
    r
}

/// Every sample whose op or name contains `filter`.
pub fn run_all(
    device: &Arc<Device>,
    filter: Option<&str>,
    mut progress: impl FnMut(usize, usize, &SampleResult),
) -> Result<Vec<SampleResult>> {
    let samples: Vec<Sample> = crate::ops::samples()
        .into_iter()
        .filter(|s| filter.is_none_or(|f| s.name.contains(f) || s.op.name().contains(f)))
        .collect();
    if samples.is_empty() {
        return Err(Error::Invalid(format!("no conformance sample matches '{}'", filter.unwrap_or(""))));
    }
    let mut out = Vec::with_capacity(samples.len());
    for (i, s) in samples.iter().enumerate() {
        let r = run_sample(device, s);
        progress(i + 1, samples.len(), &r);
        out.push(r);
    }
    Ok(out)
}

/// Per-op summary rows: (op, cases, failed, worst abs, worst rel, loosest tolerance).
pub struct OpSummary {
    pub op: &'static str,
    pub cases: usize,
    pub failed: usize,
    pub worst_abs: f64,
    pub worst_rel: f64,
    pub tol: Tol,
}

pub fn summarize(results: &[SampleResult]) -> Vec<OpSummary> {
    let mut rows: Vec<OpSummary> = Vec::new();
    for r in results {
        let row = match rows.iter_mut().find(|x| x.op == r.op) {
            Some(row) => row,
            None => {
                rows.push(OpSummary { op: r.op, cases: 0, failed: 0, worst_abs: 0.0, worst_rel: 0.0, tol: Tol::EXACT });
                rows.last_mut().expect("just pushed")
            }
        };
        row.cases += 1;
        row.failed += (!r.passed()) as usize;
        row.worst_abs = row.worst_abs.max(r.max_abs);
        row.worst_rel = row.worst_rel.max(r.max_rel);
        row.tol = Tol { abs: row.tol.abs.max(r.tol.abs), rel: row.tol.rel.max(r.tol.rel) };
    }
    rows
}
