//! The KITTI Object Tracking layout (dissertation sec. 3.5.1), read and
//! written: `velodyne/<seq>/<frame>.bin` (float32 x, y, z, reflectance),
//! `label_02/<seq>.txt` (one object per line, camera coordinates),
//! `calib/<seq>.txt` (projection matrices, `R_rect`, `Tr_velo_cam`,
//! `Tr_imu_velo`) and `oxts/<seq>.txt` (GPS/IMU, one line per frame).
//! `percept synth-lidar` writes this layout, so simulated and real sequences
//! take one code path. Readers report a bad line as `file:line: reason`.
//!
//! Boxes inside the engine are LiDAR-frame rows (x, y, z, l, w, h, yaw) with
//! z the box centre and yaw counter-clockwise from x, as `iou3d_rotated`
//! takes them; labels convert on reading and writing.

use crate::fsutil::write_atomic;
use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// A LiDAR-frame box: centre x, y, z, length, width, height, yaw.
pub type Box7 = [f32; 7];

/// A rigid transform as a row-major 3x4 matrix [R | t] (f64: poses are
/// kilometres from the origin and must keep millimetres).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rigid(pub [[f64; 4]; 3]);

impl Rigid {
    pub const IDENTITY: Rigid = Rigid([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]]);

    /// Rotation about z by `yaw`, then translation.
    pub fn from_yaw(yaw: f64, t: [f64; 3]) -> Rigid {
        let (s, c) = yaw.sin_cos();
        Rigid([[c, -s, 0.0, t[0]], [s, c, 0.0, t[1]], [0.0, 0.0, 1.0, t[2]]])
    }
    /// R = Rz(yaw) Ry(pitch) Rx(roll) (the oxts convention), then translation.
    pub fn from_rpy(roll: f64, pitch: f64, yaw: f64, t: [f64; 3]) -> Rigid {
        let (sr, cr) = roll.sin_cos();
        let (sp, cp) = pitch.sin_cos();
        let (sy, cy) = yaw.sin_cos();
        Rigid([
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr, t[0]],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr, t[1]],
            [-sp, cp * sr, cp * cr, t[2]],
        ])
    }
    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let m = &self.0;
        std::array::from_fn(|r| m[r][0] * p[0] + m[r][1] * p[1] + m[r][2] * p[2] + m[r][3])
    }
    pub fn rotate(&self, v: [f64; 3]) -> [f64; 3] {
        let m = &self.0;
        std::array::from_fn(|r| m[r][0] * v[0] + m[r][1] * v[1] + m[r][2] * v[2])
    }
    /// self ∘ other (apply `other` first).
    pub fn compose(&self, other: &Rigid) -> Rigid {
        let (a, b) = (&self.0, &other.0);
        let mut m = [[0.0; 4]; 3];
        for r in 0..3 {
            for c in 0..4 {
                m[r][c] = (0..3).map(|k| a[r][k] * b[k][c]).sum::<f64>() + if c == 3 { a[r][3] } else { 0.0 };
            }
        }
        Rigid(m)
    }
    /// The inverse, assuming R is a rotation.
    pub fn inverse(&self) -> Rigid {
        let m = &self.0;
        let mut r = [[0.0; 4]; 3];
        for i in 0..3 {
            for j in 0..3 {
                r[i][j] = m[j][i];
            }
            r[i][3] = -(0..3).map(|k| m[k][i] * m[k][3]).sum::<f64>();
        }
        Rigid(r)
    }
    /// The yaw of the x axis after rotation.
    pub fn yaw(&self) -> f64 {
        self.0[1][0].atan2(self.0[0][0])
    }
}

/// The pose of a box in the LiDAR frame: LiDAR <- box-local coordinates.
pub fn box_pose(b: &Box7) -> Rigid {
    Rigid::from_yaw(b[6] as f64, [b[0] as f64, b[1] as f64, b[2] as f64])
}

/// Is the point inside the box (faces inclusive)?
pub fn inside_box(b: &Box7, p: [f32; 3]) -> bool {
    let (dx, dy) = (p[0] - b[0], p[1] - b[1]);
    let (s, c) = b[6].sin_cos();
    let lx = dx * c + dy * s;
    let ly = -dx * s + dy * c;
    lx.abs() <= 0.5 * b[3] && ly.abs() <= 0.5 * b[4] && (p[2] - b[2]).abs() <= 0.5 * b[5]
}

/// Wraps an angle to [-pi, pi).
pub fn wrap_angle(a: f32) -> f32 {
    let t = std::f32::consts::TAU;
    let w = (a + std::f32::consts::PI).rem_euclid(t) - std::f32::consts::PI;
    if w >= std::f32::consts::PI { w - t } else { w }
}

// ------------------------------------------------------------------ sweeps

/// Reads a velodyne `.bin`: little-endian float32 (x, y, z, reflectance) per point.
pub fn read_velodyne(path: &Path) -> Result<Vec<[f32; 4]>> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse_velodyne(&bytes).map_err(|m| Error::file(path, m))
}

pub fn parse_velodyne(bytes: &[u8]) -> Result<Vec<[f32; 4]>, String> {
    if !bytes.len().is_multiple_of(16) {
        return Err(format!(
            "{} bytes is not a whole number of points (a KITTI velodyne file holds 16-byte records: float32 x, y, z, \
                reflectance)",
            bytes.len()
        ));
    }
    let mut pts = Vec::with_capacity(bytes.len() / 16);
    for (i, rec) in bytes.chunks_exact(16).enumerate() {
        let p: [f32; 4] =
            std::array::from_fn(|k| f32::from_le_bytes([rec[4 * k], rec[4 * k + 1], rec[4 * k + 2], rec[4 * k + 3]]));
        if p.iter().any(|v| !v.is_finite()) {
            return Err(format!("point {i} is not finite ({p:?}); is this a KITTI velodyne file?"));
        }
        if p[..3].iter().any(|v| v.abs() > 1.0e4) {
            return Err(format!("point {i} lies {p:?}, over 10 km from the sensor; is this a KITTI velodyne file?"));
        }
        pts.push(p);
    }
    Ok(pts)
}

pub fn write_velodyne(path: &Path, pts: &[[f32; 4]]) -> Result<()> {
    let mut bytes = Vec::with_capacity(pts.len() * 16);
    for p in pts {
        for v in p {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
    }
    write_atomic(path, &bytes)
}

// ------------------------------------------------------------------ labels

/// One line of `label_02/<seq>.txt` (KITTI tracking; `score` only in results).
#[derive(Clone, Debug, PartialEq)]
pub struct Label {
    pub frame: usize,
    pub track: i64,
    pub kind: String,
    pub truncated: f32,
    pub occluded: i32,
    pub alpha: f32,
    pub bbox: [f32; 4],
    /// Height, width, length (KITTI's order), metres.
    pub hwl: [f32; 3],
    /// Bottom centre in rectified camera coordinates.
    pub location: [f32; 3],
    pub rotation_y: f32,
    pub score: Option<f32>,
}

impl Label {
    /// Cars and vans: what PillarFlowNet detects (sec. 3.3).
    pub fn is_vehicle(&self) -> bool {
        self.kind == "Car" || self.kind == "Van"
    }
    pub fn is_object(&self) -> bool {
        self.kind != "DontCare"
    }
}

fn parse_fields<const N: usize>(f: &[&str], what: &str) -> Result<[f32; N], String> {
    let mut out = [0.0; N];
    for (k, s) in f.iter().enumerate() {
        out[k] = s
            .parse::<f32>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("{what} '{s}' is not a finite number"))?;
    }
    Ok(out)
}

/// Parses a tracking label file (17 fields, or 18 with a score; `#` comments and blank lines skipped).
pub fn parse_labels(text: &str, file: &str) -> Result<Vec<Label>> {
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let f: Vec<&str> = line.split_whitespace().collect();
        let bad = |m: String| Error::Invalid(format!("{file}:{}: {m}", n + 1));
        if f.len() != 17 && f.len() != 18 {
            return Err(bad(format!(
                "{} fields; a tracking label line has 17 (frame track type truncated occluded alpha bbox[4] h w l x y \
                    z rotation_y) or 18 with a score",
                f.len()
            )));
        }
        let frame =
            f[0].parse::<usize>().map_err(|_| bad(format!("frame '{}' is not a non-negative integer", f[0])))?;
        let track = f[1].parse::<i64>().map_err(|_| bad(format!("track id '{}' is not an integer", f[1])))?;
        let occluded = f[4].parse::<i32>().map_err(|_| bad(format!("occluded '{}' is not an integer", f[4])))?;
        let v: [f32; 12] = parse_fields(&[&[f[3]][..], &f[5..16]].concat(), "value").map_err(bad)?;
        let rotation_y: [f32; 1] = parse_fields(&f[16..17], "rotation_y").map_err(bad)?;
        let score = if f.len() == 18 { Some(parse_fields::<1>(&f[17..18], "score").map_err(bad)?[0]) } else { None };
        if f[2] != "DontCare" && (v[6] <= 0.0 || v[7] <= 0.0 || v[8] <= 0.0) {
            return Err(bad(format!(
                "{} box has size h w l = {} {} {}; sizes must be positive",
                f[2], v[6], v[7], v[8]
            )));
        }
        out.push(Label {
            frame,
            track,
            kind: f[2].to_string(),
            truncated: v[0],
            occluded,
            alpha: v[1],
            bbox: [v[2], v[3], v[4], v[5]],
            hwl: [v[6], v[7], v[8]],
            location: [v[9], v[10], v[11]],
            rotation_y: rotation_y[0],
            score,
        });
    }
    Ok(out)
}

pub fn read_labels(path: &Path) -> Result<Vec<Label>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_labels(&text, &path.display().to_string())
}

/// One label line: KITTI's fields and order, two decimals for the image
/// fields and four for the 3D box (KITTI itself writes two; four keep
/// centimetre-thin ground returns on the right side of a simulated box's
/// bottom face, and every KITTI reader parses them).
pub fn format_label(l: &Label, tracking: bool) -> String {
    let mut s = String::new();
    if tracking {
        s.push_str(&format!("{} {} ", l.frame, l.track));
    }
    s.push_str(&format!(
        "{} {:.2} {} {:.2} {:.2} {:.2} {:.2} {:.2} {:.4} {:.4} {:.4} {:.4} {:.4} {:.4} {:.4}",
        l.kind,
        l.truncated,
        l.occluded,
        l.alpha,
        l.bbox[0],
        l.bbox[1],
        l.bbox[2],
        l.bbox[3],
        l.hwl[0],
        l.hwl[1],
        l.hwl[2],
        l.location[0],
        l.location[1],
        l.location[2],
        l.rotation_y
    ));
    if let Some(sc) = l.score {
        s.push_str(&format!(" {sc:.4}"));
    }
    s
}

pub fn write_labels(path: &Path, labels: &[Label], tracking: bool) -> Result<()> {
    let mut text = String::new();
    for l in labels {
        text.push_str(&format_label(l, tracking));
        text.push('\n');
    }
    write_atomic(path, text.as_bytes())
}

// ------------------------------------------------------------- calibration

/// The calibration of one sequence (only what LiDAR work needs is kept typed).
#[derive(Clone, Debug, PartialEq)]
pub struct Calib {
    /// LiDAR -> rectified camera: R_rect · Tr_velo_cam.
    pub velo_to_rect: Rigid,
    pub tr_imu_velo: Rigid,
    /// The raw lines, written back unchanged.
    pub lines: Vec<(String, Vec<f64>)>,
}

/// KITTI's usual matrices, with the axis permutation of the HDL-64 mount.
pub fn default_calib() -> Calib {
    let p2 = vec![721.5377, 0.0, 609.5593, 44.85728, 0.0, 721.5377, 172.854, 0.2163791, 0.0, 0.0, 1.0, 0.002745884];
    let tr_velo_cam = vec![0.0, -1.0, 0.0, -0.004069766, 0.0, 0.0, -1.0, -0.07631618, 1.0, 0.0, 0.0, -0.2717806];
    let tr_imu_velo = vec![1.0, 0.0, 0.0, -0.8086759, 0.0, 1.0, 0.0, 0.3195559, 0.0, 0.0, 1.0, -0.7997231];
    let r_rect = vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    let lines = vec![
        ("P0".to_string(), p2.clone()),
        ("P1".to_string(), p2.clone()),
        ("P2".to_string(), p2.clone()),
        ("P3".to_string(), p2),
        ("R_rect".to_string(), r_rect),
        ("Tr_velo_cam".to_string(), tr_velo_cam),
        ("Tr_imu_velo".to_string(), tr_imu_velo),
    ];
    calib_from_lines(lines, "default").expect("the default calibration is well formed")
}

fn rigid_of(v: &[f64]) -> Rigid {
    Rigid([[v[0], v[1], v[2], v[3]], [v[4], v[5], v[6], v[7]], [v[8], v[9], v[10], v[11]]])
}

fn calib_from_lines(lines: Vec<(String, Vec<f64>)>, file: &str) -> Result<Calib> {
    let find = |names: &[&str], len: usize| -> Result<Option<Vec<f64>>> {
        for (k, v) in &lines {
            if names.contains(&k.as_str()) {
                if v.len() != len {
                    return Err(Error::Invalid(format!("{file}: {k} has {} numbers, expected {len}", v.len())));
                }
                return Ok(Some(v.clone()));
            }
        }
        Ok(None)
    };
    let tr = find(&["Tr_velo_cam", "Tr_velo_to_cam"], 12)?.ok_or_else(|| {
        Error::Invalid(format!(
            "{file}: no Tr_velo_cam (or Tr_velo_to_cam) line: LiDAR boxes need the velodyne -> camera transform"
        ))
    })?;
    let r = find(&["R_rect", "R0_rect"], 9)?.unwrap_or_else(|| vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
    let imu = find(&["Tr_imu_velo", "Tr_imu_to_velo"], 12)?.map(|v| rigid_of(&v)).unwrap_or(Rigid::IDENTITY);
    let rr = Rigid([[r[0], r[1], r[2], 0.0], [r[3], r[4], r[5], 0.0], [r[6], r[7], r[8], 0.0]]);
    Ok(Calib { velo_to_rect: rr.compose(&rigid_of(&tr)), tr_imu_velo: imu, lines })
}

/// Parses `key: v v v ...` or `key v v v ...` lines (tracking files omit the colon).
pub fn parse_calib(text: &str, file: &str) -> Result<Calib> {
    let mut lines = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let mut it = line.split_whitespace();
        let key = it.next().unwrap_or("").trim_end_matches(':').to_string();
        let vals: Result<Vec<f64>, _> = it.map(|s| s.parse::<f64>()).collect();
        let vals = vals.map_err(|_| {
            Error::Invalid(format!("{file}:{}: '{key}' is followed by something that is not a number", n + 1))
        })?;
        lines.push((key, vals));
    }
    calib_from_lines(lines, file)
}

pub fn read_calib(path: &Path) -> Result<Calib> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_calib(&text, &path.display().to_string())
}

pub fn write_calib(path: &Path, c: &Calib) -> Result<()> {
    let mut text = String::new();
    for (k, v) in &c.lines {
        let vals: Vec<String> = v.iter().map(|x| format!("{x:e}")).collect();
        text.push_str(&format!("{k} {}\n", vals.join(" ")));
    }
    write_atomic(path, text.as_bytes())
}

impl Calib {
    /// A label's box in the LiDAR frame.
    pub fn label_to_box(&self, l: &Label) -> Box7 {
        let [h, w, len] = l.hwl;
        let rect_to_velo = self.velo_to_rect.inverse();
        // The label's location is the bottom centre; the camera's y points down.
        let centre_rect = [l.location[0] as f64, (l.location[1] - 0.5 * h) as f64, l.location[2] as f64];
        let c = rect_to_velo.apply(centre_rect);
        // The object's x axis in camera coordinates is (cos ry, 0, -sin ry).
        let (s, co) = (l.rotation_y as f64).sin_cos();
        let d = rect_to_velo.rotate([co, 0.0, -s]);
        [c[0] as f32, c[1] as f32, c[2] as f32, len, w, h, wrap_angle(d[1].atan2(d[0]) as f32)]
    }

    /// The label fields (location, rotation_y, alpha) of a LiDAR-frame box.
    pub fn box_to_label(&self, b: &Box7, frame: usize, track: i64, kind: &str, score: Option<f32>) -> Label {
        let bottom = self.velo_to_rect.apply([b[0] as f64, b[1] as f64, b[2] as f64 - 0.5 * b[5] as f64]);
        let dir = self.velo_to_rect.rotate([(b[6] as f64).cos(), (b[6] as f64).sin(), 0.0]);
        // dir = (cos ry, ., -sin ry) in the camera frame.
        let ry = (-dir[2]).atan2(dir[0]) as f32;
        let alpha = wrap_angle(ry - (bottom[0] as f32).atan2(bottom[2] as f32));
        Label {
            frame,
            track,
            kind: kind.to_string(),
            truncated: 0.0,
            occluded: 0,
            alpha,
            bbox: [0.0; 4],
            hwl: [b[5], b[4], b[3]],
            location: [bottom[0] as f32, bottom[1] as f32, bottom[2] as f32],
            rotation_y: wrap_angle(ry),
            score,
        }
    }
}

// -------------------------------------------------------------------- oxts

const EARTH_RADIUS: f64 = 6_378_137.0;

/// One oxts line: the 30 GPS/IMU values; only lat, lon, alt, roll, pitch, yaw are used.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Oxts(pub [f64; 30]);

pub fn parse_oxts(text: &str, file: &str) -> Result<Vec<Oxts>> {
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let vals: Vec<&str> = line.split_whitespace().collect();
        if vals.len() != 30 {
            return Err(Error::Invalid(format!(
                "{file}:{}: {} values; an oxts line has 30 (lat lon alt roll pitch yaw ...)",
                n + 1,
                vals.len()
            )));
        }
        let mut o = [0.0; 30];
        for (k, s) in vals.iter().enumerate() {
            o[k] = s.parse::<f64>().ok().filter(|v| v.is_finite()).ok_or_else(|| {
                Error::Invalid(format!("{file}:{}: value {} '{s}' is not a finite number", n + 1, k + 1))
            })?;
        }
        out.push(Oxts(o));
    }
    Ok(out)
}

pub fn read_oxts(path: &Path) -> Result<Vec<Oxts>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_oxts(&text, &path.display().to_string())
}

/// LiDAR -> world poses of every frame (KITTI devkit: Mercator with the
/// first frame's latitude as scale, R = Rz(yaw) Ry(pitch) Rx(roll) of the IMU,
/// then the IMU -> LiDAR mount inverted). The first frame's pose is the origin.
pub fn poses_from_oxts(oxts: &[Oxts], calib: &Calib) -> Vec<Rigid> {
    let Some(first) = oxts.first() else { return Vec::new() };
    let scale = (first.0[0].to_radians()).cos();
    let imu_pose = |o: &Oxts| {
        let [lat, lon, alt, roll, pitch, yaw] = [o.0[0], o.0[1], o.0[2], o.0[3], o.0[4], o.0[5]];
        let tx = scale * lon.to_radians() * EARTH_RADIUS;
        let ty = scale * EARTH_RADIUS * ((90.0 + lat).to_radians() * 0.5).tan().ln();
        Rigid::from_rpy(roll, pitch, yaw, [tx, ty, alt])
    };
    let velo_to_imu = calib.tr_imu_velo.inverse();
    let origin = imu_pose(first).compose(&velo_to_imu).inverse();
    oxts.iter().map(|o| origin.compose(&imu_pose(o)).compose(&velo_to_imu)).collect()
}

/// oxts lines whose poses (read back with `poses_from_oxts`) are the given
/// LiDAR -> world poses (planar: roll and pitch 0), `lat0` the first latitude.
pub fn oxts_from_poses(poses: &[Rigid], calib: &Calib, lat0: f64, lon0: f64) -> Vec<Oxts> {
    let scale = lat0.to_radians().cos();
    let ty0 = scale * EARTH_RADIUS * ((90.0 + lat0).to_radians() * 0.5).tan().ln();
    let tx0 = scale * lon0.to_radians() * EARTH_RADIUS;
    poses
        .iter()
        .map(|p| {
            let imu = p.compose(&calib.tr_imu_velo);
            let t = [imu.0[0][3], imu.0[1][3], imu.0[2][3]];
            let mut o = [0.0; 30];
            o[0] = (2.0 * (((t[1] + ty0) / (scale * EARTH_RADIUS)).exp()).atan()).to_degrees() - 90.0;
            o[1] = ((t[0] + tx0) / (scale * EARTH_RADIUS)).to_degrees();
            o[2] = t[2];
            o[5] = imu.yaw();
            o[23] = 0.05; // pos_accuracy
            o[25] = 4.0; // navstat
            o[26] = 10.0; // numsats
            o[27] = 4.0;
            o[28] = 4.0;
            o[29] = 4.0;
            Oxts(o)
        })
        .collect()
}

pub fn write_oxts(path: &Path, oxts: &[Oxts]) -> Result<()> {
    let mut text = String::new();
    for o in oxts {
        let vals: Vec<String> =
            o.0.iter().enumerate().map(|(k, v)| if k < 2 { format!("{v:.13}") } else { format!("{v:.10}") }).collect();
        text.push_str(&vals.join(" "));
        text.push('\n');
    }
    write_atomic(path, text.as_bytes())
}

// --------------------------------------------------------------- sequences

/// A KITTI tracking directory (the one holding velodyne/, label_02/, calib/, oxts/).
#[derive(Clone, Debug)]
pub struct KittiDir {
    pub root: PathBuf,
}

/// One sequence, loaded: calibration, poses and labels per frame.
#[derive(Clone, Debug)]
pub struct Sequence {
    pub name: String,
    pub frames: usize,
    pub calib: Calib,
    pub poses: Vec<Rigid>,
    pub labels: Vec<Vec<Label>>,
    velodyne: PathBuf,
}

impl KittiDir {
    /// `dir` or `dir/training`, whichever holds velodyne/.
    pub fn open(dir: &Path) -> Result<KittiDir> {
        for root in [dir.to_path_buf(), dir.join("training")] {
            if root.join("velodyne").is_dir() {
                return Ok(KittiDir { root });
            }
        }
        Err(Error::file(
            dir,
            "no velodyne/ folder here (expected the KITTI tracking layout: velodyne/, label_02/, calib/, oxts/; \
                `percept synth-lidar` writes one)",
        ))
    }

    /// Sequence names (velodyne's sub-folders), sorted.
    pub fn sequences(&self) -> Result<Vec<String>> {
        let dir = self.root.join("velodyne");
        let mut names: Vec<String> = std::fs::read_dir(&dir)
            .map_err(|e| Error::io(&dir, e))?
            .filter_map(|e| e.ok())
            .filter(|e| e.path().is_dir())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        if names.is_empty() {
            return Err(Error::file(&dir, "holds no sequence folders"));
        }
        Ok(names)
    }

    pub fn load(&self, name: &str) -> Result<Sequence> {
        let velodyne = self.root.join("velodyne").join(name);
        let mut frames = 0;
        while velodyne.join(format!("{frames:06}.bin")).is_file() {
            frames += 1;
        }
        if frames == 0 {
            return Err(Error::file(&velodyne, "holds no 000000.bin"));
        }
        let calib = read_calib(&self.root.join("calib").join(format!("{name}.txt")))?;
        let oxts_path = self.root.join("oxts").join(format!("{name}.txt"));
        let oxts = read_oxts(&oxts_path)?;
        if oxts.len() < frames {
            return Err(Error::file(&oxts_path, format!("has {} lines for {frames} sweeps", oxts.len())));
        }
        let poses = poses_from_oxts(&oxts, &calib);
        let label_path = self.root.join("label_02").join(format!("{name}.txt"));
        let mut labels = vec![Vec::new(); frames];
        if label_path.is_file() {
            for l in read_labels(&label_path)? {
                if l.frame < frames {
                    labels[l.frame].push(l);
                }
            }
        }
        Ok(Sequence { name: name.to_string(), frames, calib, poses, labels, velodyne })
    }
}

impl Sequence {
    pub fn sweep_path(&self, frame: usize) -> PathBuf {
        self.velodyne.join(format!("{frame:06}.bin"))
    }
    pub fn sweep(&self, frame: usize) -> Result<Vec<[f32; 4]>> {
        read_velodyne(&self.sweep_path(frame))
    }
    /// The LiDAR-frame boxes of a frame, with their track ids and kinds.
    pub fn boxes(&self, frame: usize) -> Vec<(i64, String, Box7)> {
        self.labels[frame]
            .iter()
            .filter(|l| l.is_object())
            .map(|l| (l.track, l.kind.clone(), self.calib.label_to_box(l)))
            .collect()
    }
}

/// Ground-truth scene flow of the first sweep (sec. 3.5.1): a point inside a
/// box moves with that box to its pose in the next frame (same track id); any
/// other point is static and moves by the inverse ego-motion. Flow is in the
/// first sweep's LiDAR frame: (where the point is seen from the second pose) - p.
/// Also returns which points are dynamic (inside a box, as the metrics define it).
/// A box whose track ends at t0 moves with the scene.
pub fn scene_flow(
    points: &[[f32; 4]],
    boxes0: &[(i64, String, Box7)],
    boxes1: &[(i64, String, Box7)],
    pose0: &Rigid,
    pose1: &Rigid,
) -> (Vec<[f32; 3]>, Vec<bool>) {
    let ego = pose1.inverse().compose(pose0);
    let motions: Vec<(Box7, Rigid)> = boxes0
        .iter()
        .map(|(id, _, b0)| {
            let m = match boxes1.iter().find(|(j, _, _)| j == id) {
                Some((_, _, b1)) => box_pose(b1).compose(&box_pose(b0).inverse()),
                None => ego,
            };
            (*b0, m)
        })
        .collect();
    let mut flow = Vec::with_capacity(points.len());
    let mut dynamic = Vec::with_capacity(points.len());
    for p in points {
        let q = [p[0], p[1], p[2]];
        let hit = motions.iter().find(|(b, _)| inside_box(b, q));
        let m = hit.map(|(_, m)| m).unwrap_or(&ego);
        let moved = m.apply([q[0] as f64, q[1] as f64, q[2] as f64]);
        flow.push([(moved[0] - q[0] as f64) as f32, (moved[1] - q[1] as f64) as f32, (moved[2] - q[2] as f64) as f32]);
        dynamic.push(hit.is_some());
    }
    (flow, dynamic)
}
