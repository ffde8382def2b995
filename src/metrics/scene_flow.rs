//! Scene-flow metrics (dissertation sec. 3.5.3, Tables 3.2-3.3): average
//! endpoint error (AEE), the average cosine distance of eq. 3.7 over points
//! whose true flow is longer than ε = 0.05 m, and inlier (EE < 10 cm) and
//! outlier (EE > 30 cm) rates; each for all, static and dynamic points
//! (dynamic: inside a ground-truth box). Accumulated over frames point by point.

pub const ACD_EPSILON: f32 = 0.05;
pub const INLIER: f32 = 0.10;
pub const OUTLIER: f32 = 0.30;

/// Running sums of one point group.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FlowSums {
    pub points: u64,
    pub ee: f64,
    pub inliers: u64,
    pub outliers: u64,
    pub cos_points: u64,
    pub cos_distance: f64,
}

impl FlowSums {
    pub fn add(&mut self, pred: [f32; 3], truth: [f32; 3]) {
        let d: f64 = (0..3).map(|k| ((pred[k] - truth[k]) as f64).powi(2)).sum::<f64>().sqrt();
        self.points += 1;
        self.ee += d;
        self.inliers += (d < INLIER as f64) as u64;
        self.outliers += (d > OUTLIER as f64) as u64;
        let nt: f64 = truth.iter().map(|v| (*v as f64).powi(2)).sum::<f64>().sqrt();
        if nt > ACD_EPSILON as f64 {
            let np: f64 = pred.iter().map(|v| (*v as f64).powi(2)).sum::<f64>().sqrt();
            let dot: f64 = (0..3).map(|k| pred[k] as f64 * truth[k] as f64).sum();
            // A zero prediction has no direction: similarity 0.
            let sim = if np > 0.0 { dot / (np * nt) } else { 0.0 };
            self.cos_points += 1;
            self.cos_distance += 1.0 - sim;
        }
    }
    fn ratio(a: f64, n: u64) -> f64 {
        if n == 0 { f64::NAN } else { a / n as f64 }
    }
    pub fn aee(&self) -> f64 {
        Self::ratio(self.ee, self.points)
    }
    pub fn acd(&self) -> f64 {
        Self::ratio(self.cos_distance, self.cos_points)
    }
    pub fn inlier_rate(&self) -> f64 {
        Self::ratio(self.inliers as f64, self.points)
    }
    pub fn outlier_rate(&self) -> f64 {
        Self::ratio(self.outliers as f64, self.points)
    }
}

/// Static points below this height in the sensor frame (m) are "ground
/// level": the KITTI-mounted sensor sits 1.73 m above the road, so these are
/// returns from the road and the first 30 cm above it (curbs, wheels of
/// parked cars). A diagnostic split, not one of the dissertation's metrics.
pub const GROUND_LEVEL_Z: f32 = -1.43;

/// All, static and dynamic points; the static ones also split at ground level.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FlowMetrics {
    pub all: FlowSums,
    pub stat: FlowSums,
    pub dynamic: FlowSums,
    /// Static points with z < GROUND_LEVEL_Z, and the others (filled by `add_frame_at`).
    pub static_ground: FlowSums,
    pub static_above: FlowSums,
}

impl FlowMetrics {
    pub fn add_frame(&mut self, pred: &[[f32; 3]], truth: &[[f32; 3]], dynamic: &[bool]) {
        for ((p, t), &d) in pred.iter().zip(truth).zip(dynamic) {
            self.all.add(*p, *t);
            if d { self.dynamic.add(*p, *t) } else { self.stat.add(*p, *t) }
        }
    }

    /// As `add_frame`, with the points' heights for the ground-level split of the static points.
    pub fn add_frame_at(&mut self, pred: &[[f32; 3]], truth: &[[f32; 3]], dynamic: &[bool], z: &[f32]) {
        self.add_frame(pred, truth, dynamic);
        for (((p, t), &d), &z) in pred.iter().zip(truth).zip(dynamic).zip(z) {
            if !d {
                if z < GROUND_LEVEL_Z { self.static_ground.add(*p, *t) } else { self.static_above.add(*p, *t) }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoint_errors_cosines_and_rates() {
        let mut m = FlowMetrics::default();
        // Exact, 0.2 m off, 0.5 m off (a dynamic point), and a tiny true flow (no cosine).
        let truth = [[1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.01, 0.0, 0.0]];
        let pred = [[1.0, 0.0, 0.0], [1.0, 0.2, 0.0], [0.0, 1.5, 0.0], [0.0, 0.0, 0.0]];
        m.add_frame(&pred, &truth, &[false, false, true, false]);
        assert!((m.all.aee() - (0.0 + 0.2 + 0.5 + 0.01) / 4.0).abs() < 1e-7);
        assert!((m.dynamic.aee() - 0.5).abs() < 1e-7);
        assert_eq!(m.all.inlier_rate(), 0.5);
        assert_eq!(m.all.outlier_rate(), 0.25);
        assert_eq!(m.all.cos_points, 3);
        let cos1 = 1.0 / (1.0f64 + 0.04).sqrt();
        assert!((m.all.acd() - (1.0 - cos1) / 3.0).abs() < 1e-7);
        assert!(FlowSums::default().aee().is_nan());
        let mut at = FlowMetrics::default();
        at.add_frame_at(&pred, &truth, &[false, false, true, false], &[-1.7, 0.5, -1.7, -1.5]);
        assert_eq!((at.all, at.stat, at.dynamic), (m.all, m.stat, m.dynamic), "the same three groups");
        assert_eq!((at.static_ground.points, at.static_above.points), (2, 1), "the dynamic point is in neither");
        assert!((at.static_ground.aee() - 0.005).abs() < 1e-7 && (at.static_above.aee() - 0.2).abs() < 1e-7);
    }
}
