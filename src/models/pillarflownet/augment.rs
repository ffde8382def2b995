//! Training augmentations of sec. 3.5.2, each applied to both sweeps, the
//! flow and the boxes alike: mirroring across the xz-plane (50%), a rotation
//! about z drawn from [-45°, 45°], and pasting moving objects from other
//! training pairs (their points in both sweeps and their flow) at their
//! original range, rotated about the sensor to a free spot in front of it.
//! As in OpenPCDet's ground-truth sampling, scene points inside a pasted box
//! are removed and pasted objects cast no shadows.
//!
//! Not in the dissertation, and off unless asked for (`--ego-augment`): the
//! ego-motion shift moves the second sweep's sensor by a random planar rigid
//! motion. A training set drives at a few speeds only, and a network can
//! then lower its static-flow loss by predicting their mean step instead of
//! reading the motion from the sweeps (what the tiny runs did: README,
//! PillarFlowNet). With the shift, the static world's flow of a pair is no
//! longer a value the sequence implies, so it has to be read off the sweeps.
//! Its draws come from their own stream: without it, a run's bits are those
//! of before.

use super::frames::{FramePair, Object, PairSet};
use crate::Result;
use crate::data::fusion::Draws;
use crate::data::kitti::{Box7, inside_box, wrap_angle};
use crate::ops::anchors::bev_iou7;

pub const MAX_ROTATION: f32 = std::f32::consts::FRAC_PI_4;
const AUGMENT_STREAM: u32 = 0xa06;
const EGO_STREAM: u32 = 0xa07;
/// The ego-motion shift's yaw range per metre of its translation range (radians):
/// 0.01 rad at 1 m, about the simulated weave's largest turn per sweep.
const EGO_YAW_PER_METRE: f32 = 0.01;
/// Objects pasted into a pair at most, and tries to place them.
pub const PASTE_OBJECTS: usize = 6;
const PASTE_TRIES: usize = 12;
/// A box moving less than this between sweeps is not "moving" (m per 0.1 s).
const MOVING: f32 = 0.05;

/// A moving object cut out of a training pair.
#[derive(Clone, Debug)]
pub struct Cutout {
    pub object: Object,
    pub box1: Box7,
    pub points0: Vec<[f32; 4]>,
    pub flow: Vec<[f32; 3]>,
    pub points1: Vec<[f32; 4]>,
}

/// Moving objects of a training set (every `stride`-th pair, at most `max`).
pub fn database(set: &PairSet, stride: usize, max: usize) -> Result<Vec<Cutout>> {
    let mut out = Vec::new();
    for i in (0..set.pairs.len()).step_by(stride.max(1)) {
        let pair = set.load(i)?;
        for o in &pair.objects {
            let Some(b1) = o.box1 else { continue };
            let moved = ((b1[0] - o.box0[0]).powi(2) + (b1[1] - o.box0[1]).powi(2)).sqrt();
            if !super::in_range(&o.box0) || moved < MOVING {
                continue;
            }
            let idx: Vec<usize> = (0..pair.points0.len())
                .filter(|&k| inside_box(&o.box0, [pair.points0[k][0], pair.points0[k][1], pair.points0[k][2]]))
                .collect();
            let p1: Vec<[f32; 4]> =
                pair.points1.iter().filter(|p| inside_box(&b1, [p[0], p[1], p[2]])).copied().collect();
            if idx.len() < 10 || p1.len() < 10 {
                continue;
            }
            out.push(Cutout {
                object: o.clone(),
                box1: b1,
                points0: idx.iter().map(|&k| pair.points0[k]).collect(),
                flow: idx.iter().map(|&k| pair.flow[k]).collect(),
                points1: p1,
            });
            if out.len() >= max {
                return Ok(out);
            }
        }
    }
    Ok(out)
}

fn rotate_point(p: &mut [f32], s: f32, c: f32) {
    let (x, y) = (p[0], p[1]);
    p[0] = c * x - s * y;
    p[1] = s * x + c * y;
}

fn rotate_box(b: &Box7, s: f32, c: f32, angle: f32) -> Box7 {
    let mut r = *b;
    rotate_point(&mut r, s, c);
    r[6] = wrap_angle(r[6] + angle);
    r
}

/// Rotates everything about z by `angle`.
pub fn rotate(pair: &mut FramePair, angle: f32) {
    let (s, c) = angle.sin_cos();
    for p in pair.points0.iter_mut().chain(pair.points1.iter_mut()) {
        rotate_point(p, s, c);
    }
    for f in &mut pair.flow {
        rotate_point(f, s, c);
    }
    for o in &mut pair.objects {
        o.box0 = rotate_box(&o.box0, s, c, angle);
        o.box1 = o.box1.map(|b| rotate_box(&b, s, c, angle));
    }
}

/// Mirrors across the xz-plane (y -> -y).
pub fn mirror(pair: &mut FramePair) {
    for p in pair.points0.iter_mut().chain(pair.points1.iter_mut()) {
        p[1] = -p[1];
    }
    for f in &mut pair.flow {
        f[1] = -f[1];
    }
    let flip = |b: &Box7| {
        let mut r = *b;
        r[1] = -r[1];
        r[6] = wrap_angle(-r[6]);
        r
    };
    for o in &mut pair.objects {
        o.box0 = flip(&o.box0);
        o.box1 = o.box1.as_ref().map(flip);
    }
}

fn overlaps(b: &Box7, others: &[Box7]) -> bool {
    others.iter().any(|o| bev_iou7(b, o) > 0.0)
}

/// Pastes up to PASTE_OBJECTS cut-outs, each rotated about the sensor so that
/// its centre stays in front (x > 0) and its boxes meet no other box.
pub fn paste(pair: &mut FramePair, db: &[Cutout], d: &mut Draws) {
    if db.is_empty() {
        return;
    }
    let mut taken: Vec<Box7> = pair.objects.iter().flat_map(|o| std::iter::once(o.box0).chain(o.box1)).collect();
    for _ in 0..PASTE_OBJECTS {
        let cut = &db[d.int(0, db.len() - 1)];
        for _ in 0..PASTE_TRIES {
            let angle = d.range(-std::f32::consts::PI, std::f32::consts::PI);
            let (s, c) = angle.sin_cos();
            let (b0, b1) = (rotate_box(&cut.object.box0, s, c, angle), rotate_box(&cut.box1, s, c, angle));
            if !super::in_range(&b0) || overlaps(&b0, &taken) || overlaps(&b1, &taken) {
                continue;
            }
            // Clear the space, then add the object's points and flow.
            let keep0: Vec<bool> = pair.points0.iter().map(|p| !inside_box(&b0, [p[0], p[1], p[2]])).collect();
            pair.retain0(&keep0);
            pair.points1.retain(|p| !inside_box(&b1, [p[0], p[1], p[2]]));
            for (p, f) in cut.points0.iter().zip(&cut.flow) {
                let (mut p, mut f) = (*p, *f);
                rotate_point(&mut p, s, c);
                rotate_point(&mut f, s, c);
                pair.points0.push(p);
                pair.flow.push(f);
                pair.dynamic.push(true);
            }
            for p in &cut.points1 {
                let mut p = *p;
                rotate_point(&mut p, s, c);
                pair.points1.push(p);
            }
            pair.objects.push(Object { track: -1, kind: cut.object.kind.clone(), box0: b0, box1: Some(b1) });
            taken.push(b0);
            taken.push(b1);
            break;
        }
    }
}

/// Moves the second sweep's sensor: every second-sweep coordinate q becomes
/// R(yaw) q + (dx, dy), as if the ego had also moved by the inverse motion
/// between the sweeps. The points of sweep 1, the boxes of frame 1 and every
/// flow vector (which ends in frame-1 coordinates) move alike; sweep 0 and
/// its boxes, hence the detection targets and the dynamic flags, do not.
pub fn shift_ego(pair: &mut FramePair, dx: f32, dy: f32, yaw: f32) {
    let (s, c) = yaw.sin_cos();
    let moved = |x: f32, y: f32| (c * x - s * y + dx, s * x + c * y + dy);
    for p in &mut pair.points1 {
        (p[0], p[1]) = moved(p[0], p[1]);
    }
    for (p, f) in pair.points0.iter().zip(pair.flow.iter_mut()) {
        let (x, y) = moved(p[0] + f[0], p[1] + f[1]);
        (f[0], f[1]) = (x - p[0], y - p[1]);
    }
    for o in &mut pair.objects {
        o.box1 = o.box1.map(|b| {
            let (x, y) = moved(b[0], b[1]);
            [x, y, b[2], b[3], b[4], b[5], wrap_angle(b[6] + yaw)]
        });
    }
}

/// The augmentations with the draws of (seed, epoch, pair): pasting,
/// mirroring and rotation always; the ego-motion shift when `ego_shift`
/// (its translation range in metres along the driving direction, a quarter
/// of it across) is positive.
pub fn augment(pair: &mut FramePair, db: &[Cutout], seed: u64, epoch: usize, index: usize, ego_shift: f32) {
    let key = ((epoch as u64) << 32) | index as u64;
    let mut d = Draws::new(seed, AUGMENT_STREAM, key);
    paste(pair, db, &mut d);
    if d.uniform() < 0.5 {
        mirror(pair);
    }
    let angle = d.range(-MAX_ROTATION, MAX_ROTATION);
    rotate(pair, angle);
    if ego_shift > 0.0 {
        let mut e = Draws::new(seed, EGO_STREAM, key);
        let dx = e.range(-ego_shift, ego_shift);
        let dy = e.range(-0.25 * ego_shift, 0.25 * ego_shift);
        let yaw_range = EGO_YAW_PER_METRE * ego_shift;
        shift_ego(pair, dx, dy, e.range(-yaw_range, yaw_range));
    }
}
