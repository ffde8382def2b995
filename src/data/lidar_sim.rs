//! A LiDAR simulator for PillarFlowNet (no KITTI sweeps can be downloaded
//! here): a 64-beam spinning sensor like the HDL-64E (32 lasers from +2° to
//! -8.33° in 1/3° steps, 32 from -8.83° to -24.33° in 1/2° steps; 4500 azimuth
//! steps of 0.08°; 10 Hz; 1.73 m above the ground) ray-cast against a street:
//! a ground plane, buildings, poles and trees, parked cars, moving cars and
//! vans in lanes, cyclists and pedestrians, while the ego vehicle drives with
//! a gentle weave. First hit wins (occlusion), ranges get Gaussian noise
//! (2 cm), 40% of the returns drop out (dark and specular surfaces) and weak
//! far returns fade: a return at range r is kept with chance
//! 0.6 exp(-r / 50 m), and nothing returns beyond 120 m. The ray casting runs
//! on the CPU (two threads, primitives bucketed by azimuth): about 30 ms per
//! sweep, so a compute shader would not pay for its upload here.
//! `percept synth-lidar` writes the KITTI tracking layout (`kitti.rs`), so
//! everything downstream reads simulated and real data alike.
//!
//! Every primitive is a z-aligned oriented box; cars are a body and a cabin.
//! Not simulated: the sweep's rolling shutter (each sweep is an instant),
//! beam divergence, multiple returns, weather.
//!
//! Deterministic: a sequence is a function of (seed, sequence index) only.

use super::fusion::Draws;
use super::kitti::{self, Box7, Calib, Label, Rigid};
use crate::{Error, Result};
use std::f32::consts::PI;
use std::path::Path;

/// Sensor height above the ground (KITTI's HDL-64E mount).
pub const SENSOR_HEIGHT: f32 = 1.73;
pub const AZIMUTH_STEPS: usize = 4500;
pub const MAX_RANGE: f32 = 120.0;
pub const RANGE_NOISE: f32 = 0.02;
pub const DROPOUT: f32 = 0.40;
/// A return at range r is kept with probability (1 - DROPOUT) exp(-r / FADE_RANGE).
pub const FADE_RANGE: f32 = 50.0;
const FRAME_DT: f32 = 0.1;
const SIM_STREAM: u32 = 0x5111;
/// Azimuth buckets for culling primitives per ray.
const BUCKETS: usize = 720;

/// The 64 elevations of the HDL-64E, degrees, top to bottom.
pub fn elevations() -> Vec<f32> {
    let upper = (0..32).map(|i| 2.0 - i as f32 / 3.0);
    let lower = (0..32).map(|i| -8.83 - i as f32 * 0.5);
    upper.chain(lower).collect()
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Kind {
    Car,
    Van,
    Cyclist,
    Pedestrian,
    Building,
    Pole,
    Tree,
}

impl Kind {
    pub fn label(self) -> Option<&'static str> {
        match self {
            Kind::Car => Some("Car"),
            Kind::Van => Some("Van"),
            Kind::Cyclist => Some("Cyclist"),
            Kind::Pedestrian => Some("Pedestrian"),
            _ => None,
        }
    }
    fn reflectance(self) -> f32 {
        match self {
            Kind::Car | Kind::Van => 0.45,
            Kind::Cyclist => 0.35,
            Kind::Pedestrian => 0.3,
            Kind::Building => 0.2,
            Kind::Pole => 0.6,
            Kind::Tree => 0.12,
        }
    }
}

/// Something in the world: a label box and the solid parts rays hit
/// (relative to the box centre, in its frame), moving at constant velocity.
#[derive(Clone, Debug)]
pub struct Actor {
    pub kind: Kind,
    pub track: i64,
    /// World box at t = 0 (x, y, z centre, l, w, h, yaw).
    pub start: Box7,
    pub velocity: [f32; 2],
    /// Parts: (dx, dy, dz, l, w, h) in the box frame.
    pub parts: Vec<[f32; 6]>,
}

impl Actor {
    pub fn at(&self, t: f32) -> Box7 {
        let mut b = self.start;
        b[0] += self.velocity[0] * t;
        b[1] += self.velocity[1] * t;
        b
    }
}

/// One sequence's world: actors and the ego trajectory.
#[derive(Clone, Debug)]
pub struct Scene {
    pub actors: Vec<Actor>,
    pub ego_speed: f32,
    pub weave_amplitude: f32,
    pub weave_period: f32,
}

fn vehicle(kind: Kind, track: i64, x: f32, y: f32, yaw: f32, speed: f32, d: &mut Draws) -> Actor {
    let (l, w, h) = match kind {
        Kind::Van => (d.range(4.6, 5.4), d.range(1.85, 2.05), d.range(1.9, 2.3)),
        _ => (d.range(3.6, 4.3), d.range(1.5, 1.75), d.range(1.42, 1.62)),
    };
    let parts = if kind == Kind::Van {
        vec![[0.0, 0.0, 0.05, l, w, h - 0.1]]
    } else {
        // A body to 60% of the height and a narrower cabin set back a little.
        let body_h = 0.6 * h - 0.15;
        vec![
            [0.0, 0.0, -0.5 * h + 0.15 + 0.5 * body_h, l, w, body_h],
            [-0.1 * l, 0.0, 0.5 * h - 0.2 * h, 0.5 * l, 0.9 * w, 0.4 * h],
        ]
    };
    let (s, c) = yaw.sin_cos();
    Actor { kind, track, start: [x, y, 0.5 * h, l, w, h, yaw], velocity: [speed * c, speed * s], parts }
}

fn solid(kind: Kind, track: i64, b: Box7, velocity: [f32; 2]) -> Actor {
    Actor { kind, track, start: b, velocity, parts: vec![[0.0, 0.0, 0.0, b[3], b[4], b[5]]] }
}

/// The world of sequence `index` under `seed`.
pub fn scene(seed: u64, index: usize, frames: usize) -> Scene {
    let mut d = Draws::new(seed, SIM_STREAM, (index as u64) << 24);
    let ego_speed = if d.uniform() < 0.15 { 0.0 } else { d.range(4.0, 14.0) };
    let span = ego_speed * frames as f32 * FRAME_DT;
    let (x0, x1) = (-40.0, span + 110.0);
    let mut actors = Vec::new();
    let mut track = 0i64;
    let mut next = || {
        track += 1;
        track - 1
    };
    // Lanes: (centre y, direction, speed). Two each way; ego drives in y = 0.
    let lanes = [(0.0, 1.0f32), (3.5, 1.0), (-3.5, -1.0), (-7.0, -1.0)];
    for (y, dir) in lanes {
        let speed = d.range(5.0, 15.0) * if d.uniform() < 0.1 { 0.0 } else { 1.0 };
        let mut x = x0 + d.range(0.0, 15.0);
        while x < x1 {
            // Keep the ego's own spot free.
            if !(y == 0.0 && (-12.0..12.0).contains(&x)) {
                let kind = if d.uniform() < 0.2 { Kind::Van } else { Kind::Car };
                let yaw = if dir > 0.0 { 0.0 } else { PI };
                let yn = y + d.range(-0.3, 0.3);
                let id = next();
                actors.push(vehicle(kind, id, x, yn, yaw + d.range(-0.03, 0.03), speed, &mut d));
            }
            x += d.range(9.0, 35.0);
        }
    }
    // Parked cars along both curbs, some angled.
    for side in [-1.0f32, 1.0] {
        let mut x = x0 + d.range(0.0, 6.0);
        while x < x1 {
            if d.uniform() < 0.7 {
                let angled = d.uniform() < 0.2;
                let (y, yaw) = if angled {
                    (side * 11.2, side * d.range(0.9, 1.3))
                } else {
                    (side * 10.0, if d.uniform() < 0.5 { 0.0 } else { PI } + d.range(-0.08, 0.08))
                };
                let kind = if d.uniform() < 0.15 { Kind::Van } else { Kind::Car };
                let id = next();
                actors.push(vehicle(kind, id, x, y, yaw, 0.0, &mut d));
                x += if angled { 3.2 } else { 6.0 } + d.range(0.0, 6.0);
            } else {
                x += d.range(5.0, 12.0);
            }
        }
    }
    // Cyclists at the road's edge and pedestrians on the sidewalks.
    for _ in 0..d.int(2, 6) {
        let dir = if d.uniform() < 0.5 { 1.0 } else { -1.0 };
        let (x, y, speed) = (d.range(x0, x1), dir * -8.2 + d.range(-0.3, 0.3), d.range(3.0, 6.5));
        let yaw = if dir > 0.0 { 0.0 } else { PI };
        let id = next();
        let (s, c) = yaw.sin_cos();
        let b = [x, y, 0.87, d.range(1.6, 1.9), d.range(0.55, 0.7), d.range(1.65, 1.8), yaw];
        let mut a = solid(Kind::Cyclist, id, b, [speed * c, speed * s]);
        // Wheels-and-frame low, rider above: a thin lower part and a torso.
        a.parts = vec![[0.0, 0.0, -0.45, b[3], 0.12, 0.75], [-0.1, 0.0, 0.35, 0.55, b[4], 0.95]];
        actors.push(a);
    }
    for _ in 0..d.int(6, 16) {
        let side = if d.uniform() < 0.5 { 1.0 } else { -1.0 };
        let crossing = d.uniform() < 0.15;
        let (x, y) = (d.range(x0, x1), if crossing { d.range(-9.0, 9.0) } else { side * d.range(12.5, 14.5) });
        let heading = if crossing {
            side * PI * 0.5
        } else if d.uniform() < 0.5 {
            0.0
        } else {
            PI
        };
        let speed = if d.uniform() < 0.2 { 0.0 } else { d.range(0.8, 1.7) };
        let h = d.range(1.55, 1.9);
        let b = [x, y, 0.5 * h, d.range(0.5, 0.8), d.range(0.5, 0.7), h, heading];
        let id = next();
        actors.push(solid(Kind::Pedestrian, id, b, [speed * heading.cos(), speed * heading.sin()]));
    }
    // Static structure: building fronts, poles and trees (not labelled).
    for side in [-1.0f32, 1.0] {
        let mut x = x0 - 30.0;
        while x < x1 + 30.0 {
            let len = d.range(8.0, 30.0);
            if d.uniform() < 0.85 {
                let setback = d.range(16.0, 24.0);
                let depth = d.range(6.0, 14.0);
                let b = [
                    x + 0.5 * len,
                    side * (setback + 0.5 * depth),
                    0.0,
                    len,
                    depth,
                    d.range(6.0, 20.0),
                    d.range(-0.05, 0.05),
                ];
                let b = [b[0], b[1], 0.5 * b[5], b[3], b[4], b[5], b[6]];
                actors.push(solid(Kind::Building, -1, b, [0.0, 0.0]));
            }
            x += len + d.range(0.0, 6.0);
        }
        let mut x = x0;
        while x < x1 {
            let y = side * d.range(11.6, 12.2);
            if d.uniform() < 0.5 {
                actors.push(solid(Kind::Pole, -1, [x, y, 3.5, 0.25, 0.25, 7.0, 0.0], [0.0, 0.0]));
            } else {
                let mut t = solid(Kind::Tree, -1, [x, y, 3.0, 3.0, 3.0, 6.0, d.range(0.0, 1.5)], [0.0, 0.0]);
                t.parts = vec![[0.0, 0.0, -1.5, 0.35, 0.35, 3.0], [0.0, 0.0, 1.4, 3.0, 3.0, 2.6]];
                actors.push(t);
            }
            x += d.range(8.0, 25.0);
        }
    }
    Scene { actors, ego_speed, weave_amplitude: d.range(0.0, 0.06), weave_period: d.range(3.0, 8.0) }
}

impl Scene {
    /// The ego's LiDAR -> world pose at frame `f` (position integrated in 10 ms steps).
    pub fn ego_pose(&self, f: usize) -> Rigid {
        let (mut x, mut y) = (0.0f64, 0.0f64);
        let yaw_at =
            |t: f64| self.weave_amplitude as f64 * (std::f64::consts::TAU * t / self.weave_period as f64).sin();
        let steps = f * 10;
        for k in 0..steps {
            let t = (k as f64 + 0.5) * 0.01;
            x += self.ego_speed as f64 * yaw_at(t).cos() * 0.01;
            y += self.ego_speed as f64 * yaw_at(t).sin() * 0.01;
        }
        Rigid::from_yaw(yaw_at(f as f64 * FRAME_DT as f64), [x, y, SENSOR_HEIGHT as f64])
    }
}

/// A solid part in the sensor frame, ready for slab tests.
struct Slab {
    centre: [f32; 3],
    cos: f32,
    sin: f32,
    half: [f32; 3],
    reflectance: f32,
}

impl Slab {
    /// Ray (origin 0) distance to the box, if hit.
    fn hit(&self, d: [f32; 3]) -> Option<f32> {
        // Box frame: rotate the relative origin and the direction by -yaw.
        let o = [-self.centre[0], -self.centre[1], -self.centre[2]];
        let ol = [o[0] * self.cos + o[1] * self.sin, -o[0] * self.sin + o[1] * self.cos, o[2]];
        let dl = [d[0] * self.cos + d[1] * self.sin, -d[0] * self.sin + d[1] * self.cos, d[2]];
        let (mut t0, mut t1) = (0.0f32, f32::INFINITY);
        for a in 0..3 {
            if dl[a].abs() < 1e-9 {
                if ol[a].abs() > self.half[a] {
                    return None;
                }
                continue;
            }
            let inv = 1.0 / dl[a];
            let (mut ta, mut tb) = ((-self.half[a] - ol[a]) * inv, (self.half[a] - ol[a]) * inv);
            if ta > tb {
                std::mem::swap(&mut ta, &mut tb);
            }
            t0 = t0.max(ta);
            t1 = t1.min(tb);
            if t0 > t1 {
                return None;
            }
        }
        (t0 > 0.0).then_some(t0)
    }
}

/// The boxes of every actor at frame `f` in that frame's LiDAR coordinates.
pub fn boxes_at(scene: &Scene, f: usize) -> Vec<Box7> {
    let to_sensor = scene.ego_pose(f).inverse();
    let yaw0 = to_sensor.yaw() as f32;
    let t = f as f32 * FRAME_DT;
    scene
        .actors
        .iter()
        .map(|a| {
            let b = a.at(t);
            let c = to_sensor.apply([b[0] as f64, b[1] as f64, b[2] as f64]);
            [c[0] as f32, c[1] as f32, c[2] as f32, b[3], b[4], b[5], kitti::wrap_angle(b[6] + yaw0)]
        })
        .collect()
}

/// Ray-casts frame `f`: (x, y, z, reflectance) per return, sensor frame.
pub fn sweep(scene: &Scene, f: usize, seed: u64, index: usize) -> Vec<[f32; 4]> {
    let boxes = boxes_at(scene, f);
    let mut slabs = Vec::new();
    let mut buckets: Vec<Vec<u32>> = vec![Vec::new(); BUCKETS];
    for (a, b) in scene.actors.iter().zip(&boxes) {
        let (s, c) = b[6].sin_cos();
        if (b[0] * b[0] + b[1] * b[1]).sqrt() - 0.5 * (b[3] + b[4]) > MAX_RANGE {
            continue;
        }
        for p in &a.parts {
            let centre = [b[0] + p[0] * c - p[1] * s, b[1] + p[0] * s + p[1] * c, b[2] + p[2]];
            let slab = Slab {
                centre,
                cos: c,
                sin: s,
                half: [0.5 * p[3], 0.5 * p[4], 0.5 * p[5]],
                reflectance: a.kind.reflectance(),
            };
            // Azimuths of the corners (a box never contains the sensor here) bound the buckets it can be hit from.
            let az: Vec<f32> = (0..4)
                .map(|k| {
                    let (hx, hy) = ([1.0, -1.0, -1.0, 1.0][k] * slab.half[0], [1.0, 1.0, -1.0, -1.0][k] * slab.half[1]);
                    (centre[1] + hx * s + hy * c).atan2(centre[0] + hx * c - hy * s)
                })
                .collect();
            let mid = centre[1].atan2(centre[0]);
            let rel: Vec<f32> = az.iter().map(|&v| kitti::wrap_angle(v - mid)).collect();
            let lo = rel.iter().cloned().fold(f32::INFINITY, f32::min) + mid;
            let hi = rel.iter().cloned().fold(f32::NEG_INFINITY, f32::max) + mid;
            let id = slabs.len() as u32;
            slabs.push(slab);
            let step = 2.0 * PI / BUCKETS as f32;
            let (b0, b1) = (((lo + PI) / step).floor() as i64 - 1, ((hi + PI) / step).floor() as i64 + 1);
            let span = (b1 - b0).min(BUCKETS as i64 - 1);
            for k in 0..=span {
                buckets[(b0 + k).rem_euclid(BUCKETS as i64) as usize].push(id);
            }
        }
    }
    let elev = elevations();
    let rows: Vec<usize> = (0..elev.len()).collect();
    let cast_rows = |rows: &[usize]| -> Vec<[f32; 4]> {
        let mut out = Vec::new();
        for &r in rows {
            // One stream of draws per (sequence, frame, beam): the same wherever it runs.
            let mut d = Draws::new(seed, SIM_STREAM + 1, ((index as u64) << 40) | ((f as u64) << 16) | r as u64);
            let e = elev[r].to_radians();
            let (se, ce) = e.sin_cos();
            for j in 0..AZIMUTH_STEPS {
                let az = -PI + (j as f32 + 0.5) * (2.0 * PI / AZIMUTH_STEPS as f32);
                let (sa, ca) = az.sin_cos();
                let dir = [ce * ca, ce * sa, se];
                let mut best = if se < 0.0 { -SENSOR_HEIGHT / se } else { f32::INFINITY };
                let mut refl = 0.28;
                let bucket = (((az + PI) / (2.0 * PI) * BUCKETS as f32) as usize).min(BUCKETS - 1);
                for &k in &buckets[bucket] {
                    let s = &slabs[k as usize];
                    if let Some(t) = s.hit(dir)
                        && t < best
                    {
                        best = t;
                        refl = s.reflectance;
                    }
                }
                let (drop, noise, shade) = (d.uniform(), d.normal(), d.uniform());
                // Weak far returns fade out: the keep chance falls with range.
                if best > MAX_RANGE || drop > (1.0 - DROPOUT) * (-best / FADE_RANGE).exp() {
                    continue;
                }
                let range = best + RANGE_NOISE * noise;
                out.push([
                    range * dir[0],
                    range * dir[1],
                    range * dir[2],
                    (refl + 0.1 * (shade - 0.5)).clamp(0.0, 1.0),
                ]);
            }
        }
        out
    };
    let (a, b) = rows.split_at(rows.len() / 2);
    let (pa, pb) = std::thread::scope(|s| {
        let h = s.spawn(|| cast_rows(b));
        (cast_rows(a), h.join().unwrap_or_default())
    });
    let mut pts = pa;
    pts.extend(pb);
    pts
}

/// Options of `percept synth-lidar`.
#[derive(Clone, Copy, Debug)]
pub struct SynthOptions {
    pub sequences: usize,
    pub frames: usize,
    pub seed: u64,
    /// The first sequence's index (a test split continues where training stopped).
    pub first: usize,
}

/// Labels of frame `f`: every road user whose box centre lies within 80 m
/// ahead and 45 m to the side (in front of and beside the sensor, where the
/// crop keeps points).
fn labels_at(scene: &Scene, f: usize, calib: &Calib) -> Vec<Label> {
    boxes_at(scene, f)
        .iter()
        .zip(&scene.actors)
        .filter_map(|(b, a)| {
            let kind = a.kind.label()?;
            let near = b[0] > -5.0 && b[0] < 80.0 && b[1].abs() < 45.0;
            near.then(|| calib.box_to_label(b, f, a.track, kind, None))
        })
        .collect()
}

/// Writes `sequences` sequences of `frames` sweeps in the KITTI tracking layout under `out`.
pub fn write_dataset(out: &Path, opt: SynthOptions, mut progress: impl FnMut(usize, usize)) -> Result<u64> {
    if opt.sequences == 0 || opt.frames < 2 {
        return Err(Error::Invalid("synth-lidar: needs at least one sequence of at least two frames".into()));
    }
    let calib = kitti::default_calib();
    // The whole dataset or nothing: staged, then moved under `out` at the end.
    let set = crate::fsutil::OutputSet::create(out)?;
    let mut points = 0u64;
    let total = opt.sequences * opt.frames;
    for s in 0..opt.sequences {
        let index = opt.first + s;
        let name = format!("{index:04}");
        let sc = scene(opt.seed, index, opt.frames);
        let dir = Path::new("velodyne").join(&name);
        let mut labels = Vec::new();
        let mut poses = Vec::new();
        for f in 0..opt.frames {
            let pts = sweep(&sc, f, opt.seed, index);
            points += pts.len() as u64;
            kitti::write_velodyne(&set.path(dir.join(format!("{f:06}.bin")))?, &pts)?;
            labels.extend(labels_at(&sc, f, &calib));
            poses.push(sc.ego_pose(f));
            progress(s * opt.frames + f + 1, total);
        }
        let first = poses[0].inverse();
        let rel: Vec<Rigid> = poses.iter().map(|p| first.compose(p)).collect();
        kitti::write_labels(&set.path(Path::new("label_02").join(format!("{name}.txt")))?, &labels, true)?;
        kitti::write_calib(&set.path(Path::new("calib").join(format!("{name}.txt")))?, &calib)?;
        kitti::write_oxts(
            &set.path(Path::new("oxts").join(format!("{name}.txt")))?,
            &kitti::oxts_from_poses(&rel, &calib, 49.0 + 0.01 * index as f64, 8.4),
        )?;
    }
    set.commit()?;
    Ok(points)
}
