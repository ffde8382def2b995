//! Scenes of the synthetic multi-view pose datasets (dissertation sec.
//! 4.6.1, Fig. 4.6): YCB-like objects dropped from about one spawn point
//! into a shallow bowl on a table and settled by a rigid-body engine
//! (rapier3d, enhanced determinism, one thread), so they lean on, touch and
//! occlude each other; then the cameras of a preset around them.
//!
//! World frame: z up, the table top at z = 0, the bowl centred on the
//! origin. Camera frames are OpenCV's (x right, y down, z forward), as BOP's.
//!
//! Presets:
//! - fixcam: the 11 non-symmetric objects, 3 cameras on a circle 120 degrees apart;
//! - wigglecam: fixcam's scenes and cameras, each camera displaced by an
//!   independent normal 3D offset (sigma `WIGGLE_SIGMA`) when rendering,
//!   while the stored poses stay the nominal ones (an inaccurate calibration);
//! - movingcam: the 11 objects, 4 cameras, one per quadrant of azimuth, at a
//!   random elevation and distance on a sphere around the scene;
//! - symmovcam: movingcam's cameras, 8-16 objects drawn from all of the catalogue.
//!
//! A scene is a function of (seed, scene index) only; wigglecam draws its
//! offsets from a stream of its own, so it shows fixcam's scenes.

use super::fusion::Draws;
use super::mesh::Mesh;
use super::shapes::{Rgb, lathe, mix};
use super::ycb_objects::{ALL_OBJECTS, CatalogObject, FIXCAM_OBJECTS};
use crate::{Error, Result};
use glam::{Mat3, Quat, Vec3};
use std::f32::consts::{PI, TAU};

/// The standard deviation of wigglecam's camera offsets (m, per axis).
pub const WIGGLE_SIGMA: f32 = 0.02;
/// The bowl the objects fall into: rim radius and depth (m).
pub const BOWL_RADIUS: f32 = 0.3;
pub const BOWL_DEPTH: f32 = 0.05;
/// Physics steps (at rapier's default 60 Hz) before the poses are read.
pub const SETTLE_STEPS: usize = 360;
/// The point the cameras look at (m, world).
const TARGET: Vec3 = Vec3::new(0.0, 0.0, 0.05);
const SCENE_STREAM: u32 = 0x6d76;
const WIGGLE_STREAM: u32 = 0x6d77;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Preset {
    FixCam,
    WiggleCam,
    MovingCam,
    SymMovCam,
}

impl Preset {
    pub fn parse(s: &str) -> Result<Preset> {
        match s {
            "fixcam" => Ok(Preset::FixCam),
            "wigglecam" => Ok(Preset::WiggleCam),
            "movingcam" => Ok(Preset::MovingCam),
            "symmovcam" => Ok(Preset::SymMovCam),
            _ => Err(Error::Invalid(format!("unknown --preset '{s}' (fixcam, wigglecam, movingcam or symmovcam)"))),
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Preset::FixCam => "fixcam",
            Preset::WiggleCam => "wigglecam",
            Preset::MovingCam => "movingcam",
            Preset::SymMovCam => "symmovcam",
        }
    }
    pub fn views(self) -> usize {
        match self {
            Preset::FixCam | Preset::WiggleCam => 3,
            _ => 4,
        }
    }
    /// The object ids a scene can hold.
    pub fn object_pool(self) -> Vec<u32> {
        match self {
            Preset::SymMovCam => ALL_OBJECTS.collect(),
            _ => FIXCAM_OBJECTS.to_vec(),
        }
    }
}

/// A rigid transform x' = r x + t.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rigid {
    pub r: Mat3,
    pub t: Vec3,
}

impl Rigid {
    pub fn inverse(&self) -> Rigid {
        let rt = self.r.transpose();
        Rigid { r: rt, t: -(rt * self.t) }
    }
    /// self after other: x -> self(other(x)).
    pub fn after(&self, other: &Rigid) -> Rigid {
        Rigid { r: self.r * other.r, t: self.r * other.t + self.t }
    }
    /// Row-major rotation, as BOP writes it.
    pub fn r_rows(&self) -> [f64; 9] {
        let c = self.r.transpose().to_cols_array();
        c.map(|x| x as f64)
    }
    pub fn from_rows(r: &[f64; 9], t: &[f64; 3]) -> Rigid {
        Rigid {
            r: Mat3::from_cols_array(&r.map(|x| x as f32)).transpose(),
            t: Vec3::new(t[0] as f32, t[1] as f32, t[2] as f32),
        }
    }
}

/// One camera of a scene: where it really is and where the dataset says it is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SceneCamera {
    /// World to camera, as rendered.
    pub actual_w2c: Rigid,
    /// World to camera, as stored in scene_camera.json (wigglecam: without the offset).
    pub stored_w2c: Rigid,
}

#[derive(Clone, Debug)]
pub struct Scene {
    /// (object id, model to world).
    pub objects: Vec<(u32, Rigid)>,
    pub cameras: Vec<SceneCamera>,
    /// Unit direction towards the light (world), its colour, the ambient level.
    pub light_dir: Vec3,
    pub light: [f32; 3],
    pub ambient: f32,
    pub table_color: Rgb,
    pub bowl_color: Rgb,
}

/// A camera at `eye` looking at `target`, world z up: world to camera (OpenCV axes).
pub fn look_at(eye: Vec3, target: Vec3) -> Rigid {
    let z = (target - eye).normalize();
    let x = z.cross(Vec3::Z).normalize();
    let y = z.cross(x);
    let r = Mat3::from_cols(x, y, z).transpose();
    Rigid { r, t: -(r * eye) }
}

/// A uniformly random rotation (Shoemake's method).
fn random_rotation(d: &mut Draws) -> Quat {
    let (u1, u2, u3) = (d.uniform(), d.uniform(), d.uniform());
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    Quat::from_xyzw(a * (TAU * u2).sin(), a * (TAU * u2).cos(), b * (TAU * u3).sin(), b * (TAU * u3).cos()).normalize()
}

/// The bowl's inner surface height at radius r (a spherical cap).
fn bowl_sphere_radius() -> f32 {
    (BOWL_RADIUS * BOWL_RADIUS + BOWL_DEPTH * BOWL_DEPTH) / (2.0 * BOWL_DEPTH)
}

/// The bowl the objects fall into: a shallow spherical cap of one colour, with rings.
pub fn bowl_mesh(color: Rgb) -> Mesh {
    let rs = bowl_sphere_radius();
    let n = 16;
    let profile: Vec<(f32, f32)> = (0..=n)
        .map(|i| {
            let r = BOWL_RADIUS * i as f32 / n as f32;
            (r, rs - (rs * rs - r * r).sqrt())
        })
        .collect();
    lathe(&profile, 64, |_, k| if k % 4 == 3 { mix(color, [40, 40, 40], 0.35) } else { color })
}

/// The table: a square grid (so that triangles behind a camera drop in small pieces), a checker of two shades.
pub fn table_mesh(color: Rgb) -> Mesh {
    let (half, n) = (2.0f32, 40usize);
    let mut m = Mesh::default();
    for j in 0..=n {
        for i in 0..=n {
            let (x, y) = (-half + 2.0 * half * i as f32 / n as f32, -half + 2.0 * half * j as f32 / n as f32);
            m.vertices.push([x, y, -0.0005]);
            m.colors.push(if (i / 4 + j / 4) % 2 == 0 { color } else { mix(color, [255, 255, 255], 0.15) });
        }
    }
    let w = n as u32 + 1;
    for j in 0..n as u32 {
        for i in 0..n as u32 {
            let (a, b, c, d) = (j * w + i, j * w + i + 1, (j + 1) * w + i + 1, (j + 1) * w + i);
            m.faces.push([a, b, c]);
            m.faces.push([a, c, d]);
        }
    }
    m
}

/// A mesh's distinct vertices (seams and cap centres repeat some), which the hull builder needs.
fn hull_points(mesh: &Mesh) -> Vec<rapier3d::prelude::Vector> {
    let mut keys: Vec<[i32; 3]> = mesh.vertices.iter().map(|p| p.map(|x| (x * 1e5).round() as i32)).collect();
    keys.sort_unstable();
    keys.dedup();
    keys.into_iter()
        .map(|k| rapier3d::prelude::Vector::new(k[0] as f32 * 1e-5, k[1] as f32 * 1e-5, k[2] as f32 * 1e-5))
        .collect()
}

/// Drops the objects into the bowl and lets them settle: their model-to-world poses.
fn settle(objects: &[&CatalogObject], d: &mut Draws) -> Result<Vec<Rigid>> {
    use rapier3d::prelude::{ColliderBuilder, PhysicsWorld, RigidBodyBuilder, Rotation, Vector};
    let v = |p: Vec3| Vector::new(p.x, p.y, p.z);
    let mut world = PhysicsWorld::new();
    world.gravity = Vector::new(0.0, 0.0, -9.81);
    // A thick table, and continuous collision detection on every object: a thin can falling a metre must not tunnel
    // through the bowl.
    world.insert(
        RigidBodyBuilder::fixed().translation(Vector::new(0.0, 0.0, -0.5)),
        ColliderBuilder::cuboid(3.0, 3.0, 0.5).friction(0.8),
    );
    let bowl = bowl_mesh([0; 3]);
    let verts: Vec<Vector> = bowl.vertices.iter().map(|&p| v(Vec3::from(p))).collect();
    let bowl_collider = ColliderBuilder::trimesh(verts, bowl.faces.clone())
        .map_err(|e| Error::Invalid(format!("synth-rgbd: the bowl mesh is not a valid collider: {e:?}")))?;
    world.insert(RigidBodyBuilder::fixed(), bowl_collider.friction(0.8));
    let mut handles = Vec::new();
    for (i, o) in objects.iter().enumerate() {
        let hull = ColliderBuilder::convex_hull(&hull_points(&o.mesh))
            .ok_or_else(|| Error::Invalid(format!("synth-rgbd: object {} has no convex hull", o.name)))?;
        let q = random_rotation(d);
        let pos = Vec3::new(0.05 * d.normal(), 0.05 * d.normal(), 0.12 + 0.09 * i as f32);
        let body = RigidBodyBuilder::dynamic().translation(v(pos)).ccd_enabled(true).build();
        let (h, _) = world.insert(body, hull.density(400.0).friction(0.7).restitution(0.05));
        world.bodies[h].set_rotation(Rotation::from_xyzw(q.x, q.y, q.z, q.w), true);
        handles.push(h);
    }
    for _ in 0..SETTLE_STEPS {
        world.step();
    }
    let mut poses = Vec::new();
    for (h, o) in handles.iter().zip(objects) {
        let b = &world.bodies[*h];
        let (t, q) = (b.translation(), b.rotation());
        let (t, q) = (Vec3::new(t.x, t.y, t.z), Quat::from_xyzw(q.x, q.y, q.z, q.w).normalize());
        if !t.is_finite() || t.z < -0.05 {
            return Err(Error::Invalid(format!("synth-rgbd: object {} left the table in the physics run", o.name)));
        }
        poses.push(Rigid { r: Mat3::from_quat(q), t });
    }
    Ok(poses)
}

fn cameras(preset: Preset, seed: u64, index: u64, d: &mut Draws) -> Vec<SceneCamera> {
    match preset {
        Preset::FixCam | Preset::WiggleCam => {
            let mut wiggle = Draws::new(seed, WIGGLE_STREAM, index << 8);
            (0..3)
                .map(|k| {
                    let a = PI / 2.0 + TAU * k as f32 / 3.0;
                    let eye = Vec3::new(0.85 * a.cos(), 0.85 * a.sin(), 0.75);
                    let nominal = look_at(eye, TARGET);
                    let actual = if preset == Preset::WiggleCam {
                        // The camera moves, its orientation does not: x_c = R (x - eye - offset).
                        let off = Vec3::new(wiggle.normal(), wiggle.normal(), wiggle.normal()) * WIGGLE_SIGMA;
                        Rigid { r: nominal.r, t: nominal.t - nominal.r * off }
                    } else {
                        nominal
                    };
                    SceneCamera { actual_w2c: actual, stored_w2c: nominal }
                })
                .collect()
        }
        Preset::MovingCam | Preset::SymMovCam => (0..4)
            .map(|k| {
                let az = (k as f32 + d.range(0.1, 0.9)) * PI / 2.0;
                let el = d.range(25.0, 65.0).to_radians();
                let dist = d.range(0.95, 1.25);
                let eye = Vec3::new(dist * el.cos() * az.cos(), dist * el.cos() * az.sin(), dist * el.sin());
                let target = TARGET + Vec3::new(0.03 * d.normal(), 0.03 * d.normal(), 0.0);
                let w2c = look_at(eye, target);
                SceneCamera { actual_w2c: w2c, stored_w2c: w2c }
            })
            .collect(),
    }
}

/// Scene `index` of a preset, with the catalogue `catalog` (index = id - 1),
/// its objects drawn from `pool` (the preset's `object_pool` unless the user chose).
pub fn make_scene(preset: Preset, seed: u64, index: u64, catalog: &[CatalogObject], pool: &[u32]) -> Result<Scene> {
    // Wigglecam shows fixcam's scenes: both draw from the same stream.
    let stream_preset = if preset == Preset::WiggleCam { Preset::FixCam } else { preset };
    let mut d = Draws::new(seed, SCENE_STREAM + stream_preset as u32, index << 16);
    let mut pool = pool.to_vec();
    if let Some(&bad) = pool.iter().find(|&&id| id == 0 || id as usize > catalog.len()) {
        return Err(Error::Invalid(format!(
            "synth-rgbd: object id {bad} is not in the catalogue (1..={})",
            catalog.len()
        )));
    }
    let count = if preset == Preset::SymMovCam { d.int(8.min(pool.len()), 16.min(pool.len())) } else { pool.len() };
    // A seeded shuffle: the drop order (and for symmovcam the choice) varies per scene.
    for i in (1..pool.len()).rev() {
        pool.swap(i, d.int(0, i));
    }
    pool.truncate(count);
    let objs: Vec<&CatalogObject> = pool.iter().map(|&id| &catalog[id as usize - 1]).collect();
    // A drop whose physics throws an object off the table is dropped again
    // with the next draws (still a function of seed and index), twice at most.
    let mut attempt = 0;
    let poses = loop {
        match settle(&objs, &mut d) {
            Ok(p) => break p,
            Err(e) if attempt == 2 => return Err(e),
            Err(_) => attempt += 1,
        }
    };
    let light_dir = Vec3::new(d.normal(), d.normal(), 1.5 + d.uniform()).normalize();
    let tint = [d.range(0.85, 1.15), d.range(0.85, 1.15), d.range(0.85, 1.15)];
    let level = d.range(0.65, 0.9);
    let table_color = [d.int(90, 200) as u8, d.int(70, 170) as u8, d.int(50, 140) as u8];
    let bowl_color = [d.int(120, 240) as u8, d.int(120, 240) as u8, d.int(120, 240) as u8];
    let ambient = d.range(0.25, 0.4);
    let cams = cameras(preset, seed, index, &mut d);
    Ok(Scene {
        objects: pool.into_iter().zip(poses).collect(),
        cameras: cams,
        light_dir,
        light: tint.map(|t| t * level),
        ambient,
        table_color,
        bowl_color,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn look_at_points_the_optical_axis_at_the_target() {
        let eye = Vec3::new(0.5, -0.3, 0.6);
        let w2c = look_at(eye, TARGET);
        let t = w2c.r * TARGET + w2c.t;
        assert!(t.x.abs() < 1e-6 && t.y.abs() < 1e-6 && (t.z - eye.distance(TARGET)).abs() < 1e-5);
        // World up is image up (negative y).
        let up = w2c.r * (TARGET + Vec3::Z * 0.1) + w2c.t;
        assert!(up.y < 0.0);
        assert!((w2c.r.determinant() - 1.0).abs() < 1e-5);
        let back = w2c.inverse().after(&w2c);
        assert!((back.t).length() < 1e-6);
    }
}
