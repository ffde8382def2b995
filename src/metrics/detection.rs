//! 3D detection metrics (dissertation Table 3.4): average precision over 40
//! recall points (KITTI's R40, Simonelli et al. 2019) at an IoU threshold,
//! with rotated 3D or BEV IoU.
//!
//! Matching per frame, detections by descending score: a detection is a true
//! positive when its best still-unmatched ground-truth box reaches the
//! threshold, ignored when it instead reaches it with a "don't care" box
//! (too few points to count), a false positive otherwise. Precision at recall
//! r is the best precision at any recall >= r; AP is the mean over
//! r = 1/40, 2/40, ..., 1.

use crate::ops::anchors::bev_iou7;
use crate::ops::boxes::box_iou;

pub type Box7 = [f32; 7];

/// One frame: scored detections, boxes that count, boxes that are ignored.
#[derive(Clone, Debug, Default)]
pub struct FrameBoxes {
    pub detections: Vec<(Box7, f32)>,
    pub truth: Vec<Box7>,
    pub ignored: Vec<Box7>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IouKind {
    Bev,
    Full3d,
}

pub fn iou(kind: IouKind, a: &Box7, b: &Box7) -> f32 {
    match kind {
        IouKind::Full3d => box_iou(a, b),
        IouKind::Bev => bev_iou7(a, b),
    }
}

/// AP (R40) over frames, or None when no box counts.
pub fn average_precision(frames: &[FrameBoxes], kind: IouKind, threshold: f32) -> Option<f64> {
    let mut scored: Vec<(f32, bool)> = Vec::new();
    let mut positives = 0usize;
    for f in frames {
        positives += f.truth.len();
        let mut order: Vec<usize> = (0..f.detections.len()).collect();
        order.sort_by(|&a, &b| f.detections[b].1.total_cmp(&f.detections[a].1).then(a.cmp(&b)));
        let mut used = vec![false; f.truth.len()];
        for i in order {
            let (d, score) = &f.detections[i];
            let best = (0..f.truth.len())
                .filter(|&g| !used[g])
                .map(|g| (iou(kind, d, &f.truth[g]), g))
                .max_by(|a, b| a.0.total_cmp(&b.0).then(b.1.cmp(&a.1)));
            match best {
                Some((v, g)) if v >= threshold => {
                    used[g] = true;
                    scored.push((*score, true));
                }
                _ if f.ignored.iter().any(|b| iou(kind, d, b) >= threshold) => {}
                _ => scored.push((*score, false)),
            }
        }
    }
    if positives == 0 {
        return None;
    }
    scored.sort_by(|a, b| b.0.total_cmp(&a.0));
    let (mut tp, mut fp) = (0usize, 0usize);
    let mut curve: Vec<(f64, f64)> = Vec::with_capacity(scored.len());
    for (_, hit) in scored {
        if hit {
            tp += 1
        } else {
            fp += 1
        }
        curve.push((tp as f64 / positives as f64, tp as f64 / (tp + fp) as f64));
    }
    let ap = (1..=40)
        .map(|k| {
            let r = k as f64 / 40.0;
            curve.iter().filter(|(rec, _)| *rec >= r - 1e-12).map(|(_, p)| *p).fold(0.0, f64::max)
        })
        .sum::<f64>()
        / 40.0;
    Some(ap)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn car(x: f32) -> Box7 {
        [x, 0.0, -1.0, 3.9, 1.6, 1.56, 0.0]
    }

    #[test]
    fn perfect_detections_give_one_and_misses_lower_it() {
        let perfect = FrameBoxes {
            detections: vec![(car(0.0), 0.9), (car(10.0), 0.8)],
            truth: vec![car(0.0), car(10.0)],
            ignored: vec![],
        };
        assert_eq!(average_precision(&[perfect], IouKind::Full3d, 0.7), Some(1.0));
        // Half the boxes found: precision 1 up to recall 0.5, then nothing: 20 of 40 points.
        let half = FrameBoxes { detections: vec![(car(0.0), 0.9)], truth: vec![car(0.0), car(10.0)], ignored: vec![] };
        assert_eq!(average_precision(&[half], IouKind::Bev, 0.5), Some(0.5));
        // A higher-scored false positive halves the precision.
        let fp =
            FrameBoxes { detections: vec![(car(30.0), 0.95), (car(0.0), 0.9)], truth: vec![car(0.0)], ignored: vec![] };
        assert_eq!(average_precision(std::slice::from_ref(&fp), IouKind::Bev, 0.5), Some(0.5));
        // ... unless it matches an ignored box.
        let ig = FrameBoxes { ignored: vec![car(30.0)], ..fp };
        assert_eq!(average_precision(&[ig], IouKind::Bev, 0.5), Some(1.0));
        assert_eq!(average_precision(&[FrameBoxes::default()], IouKind::Bev, 0.5), None);
    }

    #[test]
    fn a_shifted_box_passes_bev_05_but_not_3d_07() {
        // 1 m shift along a 3.9 m box: IoU = 2.9 / 4.9 = 0.59.
        let f = FrameBoxes { detections: vec![(car(1.0), 0.9)], truth: vec![car(0.0)], ignored: vec![] };
        assert_eq!(average_precision(std::slice::from_ref(&f), IouKind::Bev, 0.5), Some(1.0));
        assert_eq!(average_precision(&[f], IouKind::Full3d, 0.7), Some(0.0));
    }
}
