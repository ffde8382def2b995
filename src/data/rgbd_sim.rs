//! `percept synth-rgbd`: renders the scenes of `rgbd_scene` into a BOP
//! dataset (`bop.rs`): models (PLY in mm, models_info.json with the
//! symmetries, keypoints.json), and per scene the RGB, depth and masks of
//! every view with scene_camera / scene_gt / scene_gt_info. Scenes split
//! 90/10 into train/ and test/ (the last tenth of the indices, at least one
//! scene when there are two or more).
//!
//! Rendering: the CPU rasteriser (`raster.rs`), Lambert shading with one
//! directional light per scene plus ambient, sRGB noise of 2/255. Depth as a
//! structured-light sensor gives it (the axial noise model of Nguyen et al.
//! 2012 for the Kinect: sigma(z) = 1.2 mm + 1.9 mm (z - 0.4 m)^2), no depth
//! where the surface is seen at a grazing angle (|cos| < GRAZING_COS) and
//! 0.5 % random dropout; stored in units of 0.1 mm (YCB-Video's depth_scale).
//! Default size 640x480 with YCB-Video's intrinsics; a smaller size scales
//! them. Deterministic: a dataset is a function of its options.

use super::bop::{self, CameraInfo, GtInfo, GtObject, ModelInfo, Rgb8};
use super::fusion::Draws;
use super::mesh::{Mesh, write_ply};
use super::raster::{Frame, Pinhole, Placed, rasterize};
use super::rgbd_scene::{Preset, Scene, bowl_mesh, make_scene, table_mesh};
use super::ycb_objects::{ALL_OBJECTS, CatalogObject, catalog_object, keypoints};
use crate::fsutil::OutputSet;
use crate::{Error, Result};
use glam::Vec3;
use serde_json::json;
use std::collections::BTreeMap;
use std::path::Path;

/// YCB-Video's camera (BOP ycbv camera_uw.json) at 640x480.
pub const YCBV_K: [f32; 4] = [1066.778, 1067.487, 312.9869, 241.3109];
pub const DEPTH_SCALE: f64 = 0.1;
pub const GRAZING_COS: f32 = 0.12;
pub const DROPOUT: f32 = 0.005;
/// The most scenes one command writes (a bound on the work; about 0.65 s per fixcam scene at 640x480).
pub const MAX_SCENES: usize = 100_000;
const NOISE_STREAM: u32 = 0x6d78;

#[derive(Clone, Debug)]
pub struct SynthOptions {
    pub preset: Preset,
    pub scenes: usize,
    pub seed: u64,
    pub width: usize,
    pub height: usize,
    /// Write only the scenes of this split ("train" or "test"; the same scenes a full run writes there).
    pub only: Option<&'static str>,
    /// The object ids scenes hold (symmovcam: draw from), instead of the preset's.
    pub objects: Option<Vec<u32>>,
}

impl SynthOptions {
    /// `preset`'s defaults for the rest: every scene, the preset's objects.
    pub fn new(preset: Preset, scenes: usize, seed: u64, width: usize, height: usize) -> SynthOptions {
        SynthOptions { preset, scenes, seed, width, height, only: None, objects: None }
    }
}

/// YCB-Video's intrinsics scaled to `width x height` (pixel centres kept: u' = s (u + 0.5) - 0.5).
pub fn pinhole(width: usize, height: usize) -> Pinhole {
    let (sx, sy) = (width as f32 / 640.0, height as f32 / 480.0);
    Pinhole {
        fx: YCBV_K[0] * sx,
        fy: YCBV_K[1] * sy,
        cx: (YCBV_K[2] + 0.5) * sx - 0.5,
        cy: (YCBV_K[3] + 0.5) * sy - 0.5,
        width,
        height,
    }
}

/// Everything rendered for one view.
pub struct RenderedView {
    pub rgb: Rgb8,
    /// Sensor depth, metres (0 = none).
    pub depth_m: Vec<f32>,
    /// Object index (into scene.objects) + 1 per pixel, 0 for table, bowl and background.
    pub ids: Vec<u16>,
    /// Per object: the pixels it covers when drawn alone.
    pub full_masks: Vec<Vec<bool>>,
}

fn srgb(x: f32) -> u8 {
    (x.clamp(0.0, 1.0) * 255.0).round() as u8
}

/// Renders view `v` of a scene as the camera really is (`actual_w2c`).
pub fn render_view(
    scene: &Scene,
    catalog: &[CatalogObject],
    cam: &Pinhole,
    v: usize,
    noise: &mut Draws,
) -> RenderedView {
    let w2c = scene.cameras[v].actual_w2c;
    let (table, bowl) = (table_mesh(scene.table_color), bowl_mesh(scene.bowl_color));
    let mut placed =
        vec![Placed { mesh: &table, r: w2c.r, t: w2c.t, id: 0 }, Placed { mesh: &bowl, r: w2c.r, t: w2c.t, id: 0 }];
    for (i, (id, m2w)) in scene.objects.iter().enumerate() {
        let m2c = w2c.after(m2w);
        placed.push(Placed { mesh: &catalog[*id as usize - 1].mesh, r: m2c.r, t: m2c.t, id: i as u16 + 1 });
    }
    let frame = rasterize(cam, &placed, 2);
    let full_masks = placed[2..]
        .iter()
        .map(|p| rasterize(cam, &[Placed { id: 1, ..*p }], 2).ids.into_iter().map(|i| i == 1).collect())
        .collect();
    let light_c = w2c.r * scene.light_dir;
    let (rgb, depth_m) = shade(&frame, cam, light_c, scene, noise);
    RenderedView { rgb, depth_m, ids: frame.ids, full_masks }
}

/// Lambert + ambient colour and the sensor's depth.
fn shade(f: &Frame, cam: &Pinhole, light_c: Vec3, scene: &Scene, noise: &mut Draws) -> (Rgb8, Vec<f32>) {
    let (w, h) = (f.width, f.height);
    let mut rgb = Vec::with_capacity(w * h * 3);
    let mut depth = vec![0.0f32; w * h];
    for i in 0..w * h {
        let (u, v) = ((i % w) as f32, (i / w) as f32);
        let z = f.depth[i];
        if z == 0.0 {
            // Beyond the table: a dim wall, no depth (out of the sensor's range).
            let c = 0.35 + 0.1 * v / h as f32;
            rgb.extend([c, c, c * 1.05].map(srgb));
            continue;
        }
        let n = Vec3::from(f.normal[i]);
        let lambert = n.dot(light_c).max(0.0);
        let a = f.albedo[i];
        for k in 0..3 {
            rgb.push(srgb(a[k] * (scene.ambient + scene.light[k] * lambert) + noise.normal() * 2.0 / 255.0));
        }
        let ray = Vec3::new((u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, 1.0).normalize();
        let grazing = n.dot(ray).abs() < GRAZING_COS;
        let dropped = noise.uniform() < DROPOUT;
        if !grazing && !dropped {
            let sigma = 0.0012 + 0.0019 * (z - 0.4) * (z - 0.4);
            depth[i] = (z + sigma * noise.normal()).max(0.0);
        }
    }
    (Rgb8 { width: w, height: h, data: rgb }, depth)
}

fn bbox(mask: impl Iterator<Item = bool>, w: usize) -> [i64; 4] {
    let (mut x0, mut y0, mut x1, mut y1) = (i64::MAX, i64::MAX, -1i64, -1i64);
    for (i, m) in mask.enumerate() {
        if m {
            let (x, y) = ((i % w) as i64, (i / w) as i64);
            (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
        }
    }
    if x1 < 0 { [-1; 4] } else { [x0, y0, x1 - x0 + 1, y1 - y0 + 1] }
}

/// models/: PLY files in mm, models_info.json, keypoints.json (mm, PVN3D's FPS: MV6D's) and keypoints_sift.json
/// (mm, SIFT-FPS: SyMFM6D's).
fn write_models(set: &OutputSet, catalog: &[CatalogObject]) -> Result<()> {
    let mut infos = BTreeMap::new();
    let mut kps = serde_json::Map::new();
    let mut meshes_mm = Vec::with_capacity(catalog.len());
    for o in catalog {
        let mm: Mesh = o.mesh.scaled(1000.0);
        write_ply(&set.path(format!("models/obj_{:06}.ply", o.id))?, &mm)?;
        let (lo, hi) = mm.bounds();
        let discrete = o.symmetries.discrete.iter().map(|s| {
            let r = s.rotation;
            let t = s.translation;
            [
                r[0],
                r[1],
                r[2],
                t[0] * 1000.0,
                r[3],
                r[4],
                r[5],
                t[1] * 1000.0,
                r[6],
                r[7],
                r[8],
                t[2] * 1000.0,
                0.0,
                0.0,
                0.0,
                1.0,
            ]
            .map(|x| x as f64)
        });
        let continuous =
            o.symmetries.continuous.iter().map(|s| (s.axis.map(|x| x as f64), s.offset.map(|x| x as f64 * 1000.0)));
        infos.insert(
            o.id,
            ModelInfo {
                diameter: mm.diameter() as f64,
                min: lo.map(|x| x as f64),
                size: [0, 1, 2].map(|a| (hi[a] - lo[a]) as f64),
                symmetries_discrete: discrete.collect(),
                symmetries_continuous: continuous.collect(),
            },
        );
        let k = keypoints(&mm, [0.0; 3]);
        kps.insert(o.id.to_string(), json!({"name": o.name, "keypoints": k[..k.len() - 1], "center": k[k.len() - 1]}));
        meshes_mm.push((o.id, o.name.to_string(), mm));
    }
    crate::fsutil::write_atomic(&set.path("models/keypoints_sift.json")?, catalogue_sift_json(&meshes_mm)?.as_bytes())?;
    bop::write_models_info(&set.path("models/models_info.json")?, &infos)?;
    let text =
        serde_json::to_string_pretty(&serde_json::Value::Object(kps)).map_err(|e| Error::Invalid(e.to_string()))?;
    crate::fsutil::write_atomic(&set.path("models/keypoints.json")?, text.as_bytes())
}

/// keypoints_sift.json of the catalogue: a function of the catalogue alone (about 3 s of CPU), so one process
/// computes it once however many datasets it writes (the tests write a dozen).
fn catalogue_sift_json(meshes_mm: &[(u32, String, Mesh)]) -> Result<String> {
    static TEXT: std::sync::OnceLock<std::result::Result<String, String>> = std::sync::OnceLock::new();
    let all: Vec<u32> = ALL_OBJECTS.collect();
    if meshes_mm.iter().map(|m| m.0).ne(all.iter().copied()) {
        return super::sift_fps::keypoints_sift_json(&super::sift_fps::sift_fps_all(meshes_mm)?);
    }
    TEXT.get_or_init(|| {
        super::sift_fps::sift_fps_all(meshes_mm)
            .and_then(|r| super::sift_fps::keypoints_sift_json(&r))
            .map_err(|e| e.to_string())
    })
    .clone()
    .map_err(Error::Invalid)
}

/// Writes one scene's directory `rel` (e.g. train/000003).
fn write_scene(
    set: &OutputSet,
    rel: &str,
    scene: &Scene,
    catalog: &[CatalogObject],
    cam: &Pinhole,
    noise: &mut Draws,
) -> Result<()> {
    let (w, h) = (cam.width, cam.height);
    let (mut cams, mut gts, mut infos) = (BTreeMap::new(), BTreeMap::new(), BTreeMap::new());
    for v in 0..scene.cameras.len() {
        let im = v as u32;
        let view = render_view(scene, catalog, cam, v, noise);
        bop::write_rgb(&set.path(format!("{rel}/rgb/{}", bop::image_name(im)))?, &view.rgb)?;
        let raw: Vec<u16> =
            view.depth_m.iter().map(|&d| (d as f64 * 1000.0 / DEPTH_SCALE).round().min(65535.0) as u16).collect();
        bop::write_depth(&set.path(format!("{rel}/depth/{}", bop::image_name(im)))?, w, h, &raw)?;
        let stored = scene.cameras[v].stored_w2c;
        cams.insert(
            im,
            CameraInfo {
                k: cam.k(),
                r_w2c: Some(stored.r_rows()),
                t_w2c_m: Some(stored.t.to_array().map(|x| x as f64)),
                depth_scale: DEPTH_SCALE,
            },
        );
        let actual = scene.cameras[v].actual_w2c;
        let (mut gt, mut info) = (Vec::new(), Vec::new());
        for (i, (id, m2w)) in scene.objects.iter().enumerate() {
            let m2c = actual.after(m2w);
            gt.push(GtObject { obj_id: *id, r_m2c: m2c.r_rows(), t_m2c_m: m2c.t.to_array().map(|x| x as f64) });
            let visib: Vec<bool> = view.ids.iter().map(|&p| p as usize == i + 1).collect();
            let full = &view.full_masks[i];
            let count = |m: &[bool]| m.iter().filter(|&&b| b).count() as u64;
            let valid = visib.iter().zip(&view.depth_m).filter(|(m, d)| **m && **d > 0.0).count() as u64;
            let (all, vis) = (count(full), count(&visib));
            info.push(GtInfo {
                bbox_obj: bbox(full.iter().copied(), w),
                bbox_visib: bbox(visib.iter().copied(), w),
                px_count_all: all,
                px_count_valid: valid,
                px_count_visib: vis,
                visib_fract: if all > 0 { vis as f64 / all as f64 } else { 0.0 },
            });
            bop::write_mask(&set.path(format!("{rel}/mask_visib/{}", bop::mask_name(im, i)))?, w, h, &visib)?;
            bop::write_mask(&set.path(format!("{rel}/mask/{}", bop::mask_name(im, i)))?, w, h, full)?;
        }
        gts.insert(im, gt);
        infos.insert(im, info);
    }
    bop::write_scene_camera(&set.path(format!("{rel}/scene_camera.json"))?, &cams)?;
    bop::write_scene_gt(&set.path(format!("{rel}/scene_gt.json"))?, &gts)?;
    bop::write_scene_gt_info(&set.path(format!("{rel}/scene_gt_info.json"))?, &infos)
}

/// The number of test scenes of `n` (the last tenth, at least one of two or more).
pub fn test_scenes(n: usize) -> usize {
    if n < 2 { 0 } else { (n / 10).max(1) }
}

/// Writes the whole dataset under `out` (all or nothing); `progress(done, total)` after each scene.
pub fn write_dataset(out: &Path, opt: SynthOptions, mut progress: impl FnMut(usize, usize)) -> Result<()> {
    if opt.scenes == 0 || opt.scenes > MAX_SCENES {
        return Err(Error::Invalid(format!("synth-rgbd: --scenes must be 1..{MAX_SCENES}, got {}", opt.scenes)));
    }
    if opt.width < 32 || opt.height < 24 || opt.width > 4096 || opt.height > 4096 {
        return Err(Error::Invalid(format!(
            "synth-rgbd: --size {}x{} is outside 32x24..4096x4096",
            opt.width, opt.height
        )));
    }
    let catalog: Vec<CatalogObject> = ALL_OBJECTS.filter_map(catalog_object).collect();
    let pool = opt.objects.clone().unwrap_or_else(|| opt.preset.object_pool());
    let mut distinct = pool.clone();
    distinct.sort_unstable();
    distinct.dedup();
    if pool.is_empty() || distinct.len() != pool.len() {
        return Err(Error::Invalid(format!("synth-rgbd: --objects must list distinct object ids, got {pool:?}")));
    }
    if let Some(&bad) = pool.iter().find(|&&id| !ALL_OBJECTS.contains(&id)) {
        return Err(Error::Invalid(format!(
            "synth-rgbd: --objects: {bad} is not an object id of the catalogue ({}..={})",
            ALL_OBJECTS.start(),
            ALL_OBJECTS.end()
        )));
    }
    let cam = pinhole(opt.width, opt.height);
    let set = OutputSet::create(out)?;
    write_models(&set, &catalog)?;
    let camera = json!({"cx": cam.cx, "cy": cam.cy, "depth_scale": DEPTH_SCALE, "fx": cam.fx, "fy": cam.fy,
        "height": cam.height, "width": cam.width});
    crate::fsutil::write_atomic(
        &set.path("camera.json")?,
        serde_json::to_string_pretty(&camera).unwrap_or_default().as_bytes(),
    )?;
    let n_test = test_scenes(opt.scenes);
    for s in 0..opt.scenes {
        let split = if s >= opt.scenes - n_test { "test" } else { "train" };
        if opt.only.is_some_and(|o| o != split) {
            continue;
        }
        let scene = make_scene(opt.preset, opt.seed, s as u64, &catalog, &pool)?;
        let mut noise = Draws::new(opt.seed, NOISE_STREAM + opt.preset as u32, s as u64);
        write_scene(&set, &format!("{split}/{s:06}"), &scene, &catalog, &cam, &mut noise)?;
        progress(s + 1, opt.scenes);
    }
    let meta = json!({"generator": "percept \
        synth-rgbd", "preset": opt.preset.name(), "scenes": opt.scenes, "test_scenes": n_test, "seed": opt.seed,
                      "views": opt.preset.views(), "width": opt.width, "height": opt.height, "objects": pool});
    crate::fsutil::write_atomic(
        &set.path("dataset_info.json")?,
        serde_json::to_string_pretty(&meta).unwrap_or_default().as_bytes(),
    )?;
    set.commit()
}
