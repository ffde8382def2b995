//! SIFT-FPS keypoints (FFB6D; dissertation sec. 4.5.4): SyMFM6D's 8 target
//! keypoints per object lie on salient texture and shape features instead
//! of PVN3D's farthest mesh vertices (`ycb_objects::keypoints`, MV6D's).
//!
//! 1. Views: `VIEWS` cameras on a sphere around the model centre (a
//!    Fibonacci lattice: evenly spread, deterministic) look at the centre
//!    from a distance at which the bounding sphere fills the `SIDE` x `SIDE`
//!    image (focal length SIDE pixels). The object alone is rasterised
//!    (`raster`) on black with its vertex colours, lit by Lambert shading
//!    from a light beside the camera plus ambient, and turned grey (Rec. 601
//!    luma, [0, 1]). The mesh is drawn scaled to a unit bounding sphere so
//!    that no object is too small for the rasteriser's near plane.
//! 2. Detection: Lowe's scale space (`scale_space`, an engine graph on the
//!    CPU executor), `OCTAVES` octaves of S = 3, `dog_extrema` with
//!    OpenCV's defaults (contrast 0.04 / S * 0.5, edge 10). A keypoint of
//!    octave o at (x, y) is the pixel (x 2^o, y 2^o); no sub-pixel
//!    refinement (the points are snapped to the surface anyway).
//! 3. Lifting: each detected pixel with depth on the object (the raster's
//!    exact depth, no sensor noise) becomes its surface point in the model
//!    frame (the camera pose is known); a pixel found at several scales of
//!    one view counts once. The points of all views are gathered in view
//!    order.
//! 4. FPS (`ycb_objects::farthest_points`, as PVN3D): the first keypoint is
//!    the detection farthest from the model centre (the bounding-box
//!    centre), each next the one farthest from those chosen.
//!
//! Deterministic: the result is a function of the mesh. Cost: FFB6D
//! renders many more and larger views; here 16 views of 96 x 96 (128 x 128
//! found more detections for twice the time) keep all 22 catalogue objects
//! at about 2.7 s of CPU (2.4-2.6 s user + 0.3-0.4 s system, measured with
//! `percept keypoints` on this 2-core machine while others were building:
//! 3.8-4.5 s wall on both cores), almost all of it the reference
//! convolutions of the scale space; `synth-rgbd` computes it once per
//! process (`rgbd_sim`). Detections per object: 11 (the plain bowl) to 120
//! (the bunny).
//! Fewer distinct detections than keypoints asked for is an error, not a
//! silent fallback to plain FPS.

mod files;
mod scale_space;

pub use files::{keypoints_sift_json, sift_fps_all, write_dataset_keypoints};
pub use scale_space::{CONTRAST, EDGE, OctaveKeypoints, SCALES, SIGMA0, ScaleSpace, gaussian_taps, octave_blurs};

use super::mesh::Mesh;
use super::raster::{Frame, Pinhole, Placed, rasterize};
use super::rgbd_scene::{Rigid, look_at};
use super::ycb_objects::farthest_points;
use crate::tensor::Tensor;
use crate::{Error, Result};
use glam::Vec3;

/// Rendered views per object.
pub const VIEWS: usize = 16;
/// Width and height of a view, pixels.
pub const SIDE: usize = 96;
/// Octaves of the scale space (96, 48 pixels).
pub const OCTAVES: usize = 2;
/// The most keypoints one call may ask for (a bound on the work).
pub const MAX_KEYPOINTS: usize = 256;
/// Bounding sphere radius over the image's half width at the camera distance (a margin around the object).
const MARGIN: f32 = 1.08;
/// Direction towards the light in camera axes (above left of the camera) and the ambient level.
const LIGHT: [f32; 3] = [-0.35, -0.5, -1.0];
const AMBIENT: f32 = 0.3;

/// One rendered view and what was detected in it.
#[derive(Clone, Debug, PartialEq)]
pub struct ViewDetections {
    pub camera: Pinhole,
    /// Model to camera, in the mesh's units.
    pub pose: Rigid,
    /// The grey image, row-major, [0, 1].
    pub grey: Vec<f32>,
    /// Depth along the optical axis (mesh units; 0 off the object), row-major.
    pub depth: Vec<f32>,
    /// Detected pixels with depth on the object (column, row), one per pixel.
    pub pixels: Vec<[u32; 2]>,
    /// Their surface points in the model frame (mesh units), in the same order.
    pub points: Vec<[f32; 3]>,
}

/// SIFT-FPS keypoints of one mesh.
#[derive(Clone, Debug, PartialEq)]
pub struct SiftFps {
    /// The keypoints, model frame, in the mesh's units (metres for the catalogue).
    pub keypoints: Vec<[f32; 3]>,
    /// The model centre FPS starts from (the bounding-box centre).
    pub centre: [f32; 3],
    /// Detections over all views (distinct pixels per view with depth on the object).
    pub detections: usize,
    pub views: Vec<ViewDetections>,
}

/// Points on the unit sphere, evenly spread (the Fibonacci lattice), deterministic.
pub fn sphere_directions(n: usize) -> Vec<Vec3> {
    let golden = std::f32::consts::PI * (3.0 - 5f32.sqrt());
    (0..n)
        .map(|i| {
            let z = 1.0 - (2 * i + 1) as f32 / n as f32;
            let r = (1.0 - z * z).max(0.0).sqrt();
            let phi = golden * i as f32;
            Vec3::new(r * phi.cos(), r * phi.sin(), z)
        })
        .collect()
}

/// How many views of what size, over how many octaves; `Default` is what
/// `sift_fps_keypoints` uses (`VIEWS`, `SIDE`, `OCTAVES`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SiftSettings {
    pub views: usize,
    pub side: usize,
    pub octaves: usize,
}

impl Default for SiftSettings {
    fn default() -> SiftSettings {
        SiftSettings { views: VIEWS, side: SIDE, octaves: OCTAVES }
    }
}

/// The largest view side and view count (bounds on the work).
pub const MAX_SIDE: usize = 512;
pub const MAX_VIEWS: usize = 64;

/// The square camera of `side` x `side` views (focal length `side` pixels).
pub fn view_camera(side: usize) -> Pinhole {
    let c = (side as f32 - 1.0) * 0.5;
    Pinhole { fx: side as f32, fy: side as f32, cx: c, cy: c, width: side, height: side }
}

/// Grey [0, 1] of a frame: albedo times (ambient + Lambert), Rec. 601 luma; black background.
fn grey_image(f: &Frame) -> Vec<f32> {
    let l = Vec3::from(LIGHT).normalize();
    (0..f.width * f.height)
        .map(|i| {
            if f.depth[i] == 0.0 {
                return 0.0;
            }
            let shade = AMBIENT + (1.0 - AMBIENT) * Vec3::from(f.normal[i]).dot(l).max(0.0);
            let a = f.albedo[i];
            ((0.299 * a[0] + 0.587 * a[1] + 0.114 * a[2]) * shade).clamp(0.0, 1.0)
        })
        .collect()
}

/// The bounding-box centre and the bounding sphere's radius about it.
fn centre_radius(mesh: &Mesh) -> Result<(Vec3, f32)> {
    if mesh.vertices.is_empty() || mesh.faces.is_empty() {
        return Err(Error::Invalid("sift-fps: the mesh has no vertices or no faces".into()));
    }
    if mesh.vertices.iter().flatten().any(|x| !x.is_finite()) {
        return Err(Error::Invalid("sift-fps: the mesh has a vertex that is not finite".into()));
    }
    let (lo, hi) = mesh.bounds();
    let c = (Vec3::from(lo) + Vec3::from(hi)) * 0.5;
    let r = mesh.vertices.iter().map(|&v| Vec3::from(v).distance(c)).fold(0.0f32, f32::max);
    if !(r > 0.0 && r.is_finite()) {
        return Err(Error::Invalid(format!("sift-fps: the mesh has no extent (bounding radius {r})")));
    }
    Ok((c, r))
}

/// SIFT-FPS: `count` keypoints of `mesh` (model frame, its units; the
/// catalogue's are metres) from SIFT detections on rendered views, then
/// farthest-point sampling among them (see the module notes).
pub fn sift_fps_keypoints(mesh: &Mesh, count: usize) -> Result<SiftFps> {
    sift_fps_keypoints_with(mesh, count, SiftSettings::default())
}

/// `sift_fps_keypoints` with other view counts, sizes or octaves.
pub fn sift_fps_keypoints_with(mesh: &Mesh, count: usize, set: SiftSettings) -> Result<SiftFps> {
    if count == 0 || count > MAX_KEYPOINTS {
        return Err(Error::Invalid(format!("sift-fps: keypoint count must be 1..={MAX_KEYPOINTS}, got {count}")));
    }
    if set.views == 0 || set.views > MAX_VIEWS || set.side > MAX_SIDE {
        return Err(Error::Invalid(format!(
            "sift-fps: {} views of {} pixels: at most {MAX_VIEWS} views of {MAX_SIDE}",
            set.views, set.side
        )));
    }
    let SiftSettings { views: n_views, side, octaves: n_octaves } = set;
    // Checked before rendering: octaves too deep for the side.
    let space = ScaleSpace::new(n_views, side, n_octaves)?;
    let (centre, radius) = centre_radius(mesh)?;
    let cam = view_camera(side);
    // The half field of view is atan(1/2): at this distance the bounding sphere spans the image less the margin.
    let dist = MARGIN * (1.0 + 0.25f32).sqrt() / 0.5;
    let mut frames = Vec::with_capacity(n_views);
    let mut grey = Vec::with_capacity(n_views * side * side);
    let mut poses = Vec::with_capacity(n_views);
    for dir in sphere_directions(n_views) {
        // Unit-sphere frame: p_unit = (p - centre) / radius; the camera sits at dir * dist there.
        let w2c = look_at(dir * dist, Vec3::ZERO);
        let placed = Placed { mesh, r: w2c.r * (1.0 / radius), t: w2c.t - w2c.r * centre / radius, id: 1 };
        let f = rasterize(&cam, &[placed], 1);
        grey.extend(grey_image(&f));
        // The same pose in mesh units: p_cam = R p + (radius t - R c).
        poses.push(Rigid { r: w2c.r, t: w2c.t * radius - w2c.r * centre });
        frames.push(f);
    }
    let grey_t = Tensor::from_f32([n_views, 1, side, side], grey)?;
    let octaves = space.run(&grey_t)?;
    let grey = grey_t.as_f32()?;
    let mut views = Vec::with_capacity(n_views);
    for (v, (frame, pose)) in frames.iter().zip(&poses).enumerate() {
        let hits = detected_pixels(&octaves, v, side)?;
        let inv = pose.r.transpose();
        let (mut pixels, mut points) = (Vec::new(), Vec::new());
        for [x, y] in hits {
            let z_unit = frame.depth[y as usize * side + x as usize];
            if z_unit == 0.0 {
                continue;
            }
            let z = z_unit * radius;
            let pc = Vec3::new((x as f32 - cam.cx) / cam.fx * z, (y as f32 - cam.cy) / cam.fy * z, z);
            pixels.push([x, y]);
            points.push((inv * (pc - pose.t)).to_array());
        }
        views.push(ViewDetections {
            camera: cam,
            pose: *pose,
            grey: grey[v * side * side..(v + 1) * side * side].to_vec(),
            depth: frame.depth.iter().map(|z| z * radius).collect(),
            pixels,
            points,
        });
    }
    let all: Vec<[f32; 3]> = views.iter().flat_map(|v| v.points.iter().copied()).collect();
    let mut distinct = all.clone();
    distinct.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
    distinct.dedup();
    if distinct.len() < count {
        return Err(Error::Invalid(format!(
            "sift-fps: only {} distinct SIFT detections on the object's surface over {n_views} views, fewer than \
                the {count} keypoints asked for (a mesh without texture or shape features?)",
            distinct.len()
        )));
    }
    let keypoints = farthest_points(&all, centre.to_array(), count).into_iter().map(|i| all[i]).collect();
    Ok(SiftFps { keypoints, centre: centre.to_array(), detections: all.len(), views })
}

/// The distinct full-resolution pixels of view `v` flagged at any scale of any octave, in row-major order.
fn detected_pixels(octaves: &[OctaveKeypoints], v: usize, side: usize) -> Result<Vec<[u32; 2]>> {
    let mut hit = vec![false; side * side];
    for o in octaves {
        let d = o.flags.shape().dims();
        let (s, h, w) = (d[1], d[2], d[3]);
        let f = &o.flags.as_u32()?[v * s * h * w..(v + 1) * s * h * w];
        for (i, _) in f.iter().enumerate().filter(|(_, k)| **k == 1) {
            let (y, x) = ((i / w % h) << o.octave, (i % w) << o.octave);
            hit[y * side + x] = true;
        }
    }
    Ok((0..side * side).filter(|&i| hit[i]).map(|i| [(i % side) as u32, (i / side) as u32]).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn views_surround_the_object_and_see_all_of_it() {
        let d = sphere_directions(VIEWS);
        assert!(d.iter().all(|v| (v.length() - 1.0).abs() < 1e-5));
        let mean = d.iter().copied().sum::<Vec3>() / VIEWS as f32;
        assert!(mean.length() < 0.1, "evenly spread: {mean}");
        // The bounding sphere fits in the image: its projection's radius is below half the width.
        let dist = MARGIN * 1.25f32.sqrt() / 0.5;
        let half = (1.0 / dist).asin().tan() * SIDE as f32;
        assert!(half < SIDE as f32 * 0.5 && half > SIDE as f32 * 0.4, "{half}");
    }

    #[test]
    fn bad_counts_and_meshes_are_refused() {
        let o = crate::data::ycb_objects::catalog_object(3).unwrap();
        assert!(sift_fps_keypoints(&o.mesh, 0).is_err());
        assert!(sift_fps_keypoints(&o.mesh, MAX_KEYPOINTS + 1).is_err());
        assert!(sift_fps_keypoints(&Mesh::default(), 8).is_err());
        let mut flat = o.mesh.clone();
        flat.vertices.iter_mut().for_each(|v| *v = [0.0; 3]);
        assert!(sift_fps_keypoints(&flat, 8).is_err());
    }
}
