//! How well a scene-flow estimate reads the ego-motion (a diagnostic, not in
//! the dissertation). The static world's flow between two sweeps is the
//! sensor's own motion, one value per pair; a network that has not learned
//! to read it from the sweeps can still keep its static loss low by
//! predicting the few steps its training sequences drove at. Per pair this
//! takes the mean flow of the static points (x, y), predicted and true, and
//! over the pairs reports:
//!
//! - the ego error: the mean distance between the two means (the part of the
//!   static AEE that a wrong ego-motion explains);
//! - the gain: the least-squares slope of the predicted means on the true
//!   ones, sum (t - t̄)·(p - p̄) / sum |t - t̄|², 1 for a readout that follows
//!   the motion and 0 for one that predicts the same step everywhere;
//! - per sequence, the mean length of both (the ego's step against what the
//!   estimate says it is).

/// One pair's mean static flow (x, y), true and predicted.
#[derive(Clone, Debug, PartialEq)]
pub struct PairMeans {
    pub sequence: String,
    pub truth: [f64; 2],
    pub predicted: [f64; 2],
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct EgoReadout {
    pub pairs: Vec<PairMeans>,
}

/// One sequence's mean step lengths (m per sweep), true and predicted, over its pairs.
#[derive(Clone, Debug, PartialEq)]
pub struct SequenceSteps {
    pub sequence: String,
    pub pairs: usize,
    pub truth: f64,
    pub predicted: f64,
}

fn norm(v: [f64; 2]) -> f64 {
    v[0].hypot(v[1])
}

impl EgoReadout {
    /// Adds a pair: its static points' (`!dynamic`) mean flow; a pair without
    /// static points adds nothing.
    pub fn add(&mut self, sequence: &str, pred: &[[f32; 3]], truth: &[[f32; 3]], dynamic: &[bool]) {
        let (mut p, mut t, mut n) = ([0.0f64; 2], [0.0f64; 2], 0usize);
        for ((a, b), &d) in pred.iter().zip(truth).zip(dynamic) {
            if !d {
                for k in 0..2 {
                    p[k] += a[k] as f64;
                    t[k] += b[k] as f64;
                }
                n += 1;
            }
        }
        if n > 0 {
            let mean = |v: [f64; 2]| v.map(|x| x / n as f64);
            self.pairs.push(PairMeans { sequence: sequence.to_string(), truth: mean(t), predicted: mean(p) });
        }
    }

    /// Mean distance between the predicted and the true mean static flow (m; NaN without pairs).
    pub fn ego_error(&self) -> f64 {
        let sum: f64 =
            self.pairs.iter().map(|m| norm([m.predicted[0] - m.truth[0], m.predicted[1] - m.truth[1]])).sum();
        sum / self.pairs.len() as f64
    }

    /// The least-squares slope of the predicted means on the true ones (NaN
    /// when the true means do not vary: one pair, or one motion everywhere).
    pub fn gain(&self) -> f64 {
        let n = self.pairs.len() as f64;
        let centre = |f: fn(&PairMeans) -> [f64; 2]| {
            let s = self.pairs.iter().map(f).fold([0.0; 2], |a, v| [a[0] + v[0], a[1] + v[1]]);
            s.map(|x| x / n)
        };
        let (tc, pc) = (centre(|m| m.truth), centre(|m| m.predicted));
        let (mut cross, mut var) = (0.0, 0.0);
        for m in &self.pairs {
            let dt = [m.truth[0] - tc[0], m.truth[1] - tc[1]];
            let dp = [m.predicted[0] - pc[0], m.predicted[1] - pc[1]];
            cross += dt[0] * dp[0] + dt[1] * dp[1];
            var += dt[0] * dt[0] + dt[1] * dt[1];
        }
        if var > 1e-12 { cross / var } else { f64::NAN }
    }

    /// Mean step lengths per sequence, in the order the sequences first appear.
    pub fn sequences(&self) -> Vec<SequenceSteps> {
        let mut out: Vec<SequenceSteps> = Vec::new();
        for m in &self.pairs {
            let i = match out.iter().position(|s| s.sequence == m.sequence) {
                Some(i) => i,
                None => {
                    out.push(SequenceSteps { sequence: m.sequence.clone(), pairs: 0, truth: 0.0, predicted: 0.0 });
                    out.len() - 1
                }
            };
            out[i].pairs += 1;
            out[i].truth += norm(m.truth);
            out[i].predicted += norm(m.predicted);
        }
        for s in &mut out {
            s.truth /= s.pairs as f64;
            s.predicted /= s.pairs as f64;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn readout(steps: &[(f32, f32)]) -> EgoReadout {
        // Two static points and a dynamic one per pair; the dynamic one must not count.
        let mut r = EgoReadout::default();
        for (i, &(t, p)) in steps.iter().enumerate() {
            let truth = [[-t, 0.0, 0.0], [-t, 0.0, 0.0], [5.0, 0.0, 0.0]];
            let pred = [[-p, 0.1, 0.0], [-p, -0.1, 0.0], [-9.0, 0.0, 0.0]];
            r.add(if i < 2 { "a" } else { "b" }, &pred, &truth, &[false, false, true]);
        }
        r
    }

    #[test]
    fn a_faithful_readout_has_gain_one_and_a_constant_one_gain_zero() {
        let faithful = readout(&[(0.0, 0.0), (0.5, 0.5), (1.3, 1.3)]);
        assert!((faithful.gain() - 1.0).abs() < 1e-12 && faithful.ego_error() < 1e-12);
        let constant = readout(&[(0.0, 0.7), (0.5, 0.7), (1.3, 0.7)]);
        assert!(constant.gain().abs() < 1e-12);
        assert!((constant.ego_error() - (0.7 + 0.2 + 0.6) / 3.0).abs() < 1e-6);
        let half = readout(&[(0.0, 0.4), (1.0, 0.9)]);
        assert!((half.gain() - 0.5).abs() < 1e-6);
        // One motion everywhere: no slope to fit.
        assert!(readout(&[(0.8, 0.1), (0.8, 0.2)]).gain().is_nan());
    }

    #[test]
    fn sequences_average_their_pairs_and_static_free_pairs_are_skipped() {
        let mut r = readout(&[(1.0, 0.5), (0.0, 0.5), (1.2, 1.1)]);
        r.add("c", &[[1.0, 0.0, 0.0]], &[[1.0, 0.0, 0.0]], &[true]);
        let s = r.sequences();
        assert_eq!(s.len(), 2);
        assert_eq!((s[0].sequence.as_str(), s[0].pairs), ("a", 2));
        assert!((s[0].truth - 0.5).abs() < 1e-6 && (s[0].predicted - 0.5).abs() < 1e-6);
        assert!((s[1].truth - 1.2).abs() < 1e-6 && (s[1].predicted - 1.1).abs() < 1e-6);
    }
}
