//! From BOP scenes to the network's inputs (sec. 4.4.1, 4.6.2-4.6.3).
//!
//! A sample is a scene seen by an ordered list of its views; the first view
//! is the reference: every view's depth is unprojected and moved into its
//! frame with the stored (known) camera poses, and the poses are predicted
//! in it. Each view gives `points_per_view` points, drawn without
//! replacement among its pixels with depth (with repeats when it has fewer),
//! each with its RGB, a surface normal from the depth map (the cross product
//! of central differences, facing the camera) and its pixel, so that the
//! fusion can take the pixel's visual feature. Targets per point: the class
//! of the object whose visible mask holds the pixel (0: background), and
//! the offsets from the point to the object's 8 keypoints and centre in the
//! reference frame (zero on background). RGB augmentation (training only):
//! colour jitter, sharpening, motion blur, Gaussian blur, Gaussian noise,
//! drawn per view; depth is never augmented.

use super::{Config, KEYPOINTS};
use crate::data::bop::{self, Scene};
use crate::data::fusion::Draws;
use crate::data::mesh::read_ply;
use crate::data::rgbd_scene::Rigid;
use crate::data::ycb_objects::keypoints;
use crate::rng::RngStream;
use crate::tensor::Tensor;
use crate::{Error, Result};
use glam::Vec3;
use std::collections::BTreeMap;
use std::path::Path;

/// ImageNet's channel statistics (the visual branch's input normalisation).
const MEAN: [f32; 3] = [0.485, 0.456, 0.406];
const STD: [f32; 3] = [0.229, 0.224, 0.225];
/// Model points kept per object for ADD(-S) (PVN3D and the BOP toolkit subsample too).
pub const EVAL_MODEL_POINTS: usize = 1000;
const SAMPLE_STREAM: u32 = 0x6d36;
const AUGMENT_STREAM: u32 = 0x6d37;

/// What the pose stage and the evaluation need of each object model (metres).
#[derive(Clone, Debug)]
pub struct ObjectModel {
    pub keypoints: Vec<Vec3>,
    pub centre: Vec3,
    pub points: Vec<Vec3>,
    pub diameter: f32,
    pub symmetric: bool,
    /// The rotations (with translations, metres) that map the model onto
    /// itself, the identity first: models_info.json's discrete ones, its
    /// continuous ones discretised to `CONTINUOUS_STEPS` turns (sec. 4.5.6),
    /// and their products. SyMFM6D's symmetry-aware loss takes the minimum over them.
    pub symmetries: Vec<Rigid>,
}

/// A continuous rotational symmetry becomes this many rotations (sec. 4.5.6: 16).
pub const CONTINUOUS_STEPS: usize = 16;

/// The symmetry set of `ObjectModel::symmetries` from models_info.json's
/// form: discrete 4x4 row-major matrices (mm) and continuous (axis, offset mm).
pub fn symmetry_set(discrete: &[[f64; 16]], continuous: &[([f64; 3], [f64; 3])]) -> Vec<Rigid> {
    let identity = Rigid { r: glam::Mat3::IDENTITY, t: Vec3::ZERO };
    let mut turns = vec![identity];
    for (axis, offset) in continuous {
        let a = Vec3::new(axis[0] as f32, axis[1] as f32, axis[2] as f32).normalize_or_zero();
        let o = Vec3::new(offset[0] as f32, offset[1] as f32, offset[2] as f32) * 0.001;
        for k in 1..CONTINUOUS_STEPS {
            let r = glam::Mat3::from_axis_angle(a, std::f32::consts::TAU * k as f32 / CONTINUOUS_STEPS as f32);
            turns.push(Rigid { r, t: o - r * o });
        }
    }
    let mut out = turns.clone();
    for m in discrete {
        let d = Rigid::from_rows(
            &[m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]],
            &[m[3] * 0.001, m[7] * 0.001, m[11] * 0.001],
        );
        out.extend(turns.iter().map(|c| d.after(c)));
    }
    out
}

/// The models of a dataset: models_info.json, obj_*.ply and keypoints.json
/// (computed by FPS from the PLY where a dataset has none, as a real BOP copy).
pub fn load_models(dataset: &Path, ids: &[u32]) -> Result<BTreeMap<u32, ObjectModel>> {
    load_models_with(dataset, ids, KEYPOINTS_FPS)
}

/// MV6D's keypoints (PVN3D's FPS) and SyMFM6D's (FFB6D's SIFT-FPS), in models/.
pub const KEYPOINTS_FPS: &str = "keypoints.json";
pub const KEYPOINTS_SIFT_FPS: &str = "keypoints_sift.json";

/// `load_models` with the keypoints of `keypoints_file` in models/ (FPS over
/// the PLY's vertices where the file is missing).
pub fn load_models_with(dataset: &Path, ids: &[u32], keypoints_file: &str) -> Result<BTreeMap<u32, ObjectModel>> {
    let mdir = dataset.join("models");
    let info = bop::read_models_info(&mdir.join("models_info.json"))?;
    let kp_path = mdir.join(keypoints_file);
    let kp_json: Option<serde_json::Value> = if kp_path.exists() {
        let text = std::fs::read_to_string(&kp_path).map_err(|e| Error::io(&kp_path, e))?;
        Some(serde_json::from_str(&text).map_err(|e| Error::file(&kp_path, format!("is not valid JSON: {e}")))?)
    } else {
        None
    };
    let mut out = BTreeMap::new();
    for &id in ids {
        let i = info
            .get(&id)
            .ok_or_else(|| Error::file(mdir.join("models_info.json"), format!("has no entry for object id {id}")))?;
        let ply = mdir.join(format!("obj_{id:06}.ply"));
        let mesh = read_ply(&ply)?.scaled(0.001);
        let stored = kp_json.as_ref().and_then(|j| j.get(id.to_string()));
        let (kps, centre) = match stored {
            Some(e) => {
                let pts = |v: Option<&serde_json::Value>| -> Option<Vec<Vec3>> {
                    v?.as_array()?
                        .iter()
                        .map(|p| {
                            Some(
                                Vec3::new(
                                    p.get(0)?.as_f64()? as f32,
                                    p.get(1)?.as_f64()? as f32,
                                    p.get(2)?.as_f64()? as f32,
                                ) * 0.001,
                            )
                        })
                        .collect()
                };
                let k = pts(e.get("keypoints")).filter(|k| k.len() == KEYPOINTS).ok_or_else(|| {
                    Error::file(&kp_path, format!("entry '{id}': field 'keypoints' must be {KEYPOINTS} points"))
                })?;
                let c = e
                    .get("center")
                    .and_then(|c| pts(Some(&serde_json::json!([c]))))
                    .and_then(|v| v.first().copied())
                    .ok_or_else(|| Error::file(&kp_path, format!("entry '{id}': field 'center' must be a point")))?;
                (k, c)
            }
            None => {
                let (lo, hi) = mesh.bounds();
                let c = (Vec3::from(lo) + Vec3::from(hi)) * 0.5;
                let k = keypoints(&mesh, c.into());
                (k[..KEYPOINTS].iter().map(|&p| Vec3::from(p)).collect(), c)
            }
        };
        let stride = mesh.vertices.len().div_ceil(EVAL_MODEL_POINTS).max(1);
        let points = mesh.vertices.iter().step_by(stride).map(|&p| Vec3::from(p)).collect();
        let symmetric = !i.symmetries_discrete.is_empty() || !i.symmetries_continuous.is_empty();
        let symmetries = symmetry_set(&i.symmetries_discrete, &i.symmetries_continuous);
        let diameter = i.diameter as f32 / 1000.0;
        out.insert(id, ObjectModel { keypoints: kps, centre, points, diameter, symmetric, symmetries });
    }
    Ok(out)
}

/// The catalogue's model of `id` as the evaluation sees it (no files: benches and tests).
pub fn catalog_model(o: &crate::data::ycb_objects::CatalogObject) -> ObjectModel {
    let k = keypoints(&o.mesh, [0.0; 3]);
    let stride = o.mesh.vertices.len().div_ceil(EVAL_MODEL_POINTS).max(1);
    ObjectModel {
        keypoints: k[..KEYPOINTS].iter().map(|&p| Vec3::from(p)).collect(),
        centre: Vec3::ZERO,
        points: o.mesh.vertices.iter().step_by(stride).map(|&p| Vec3::from(p)).collect(),
        diameter: o.mesh.diameter(),
        symmetric: o.symmetries.is_symmetric(),
        symmetries: catalog_symmetries(&o.symmetries),
    }
}

/// A catalogue object's symmetries as `symmetry_set` has them (no files).
pub fn catalog_symmetries(s: &crate::data::ycb_objects::Symmetries) -> Vec<Rigid> {
    let discrete: Vec<[f64; 16]> = s
        .discrete
        .iter()
        .map(|d| {
            let (r, t) = (d.rotation.map(|x| x as f64), d.translation.map(|x| x as f64 * 1000.0));
            [r[0], r[1], r[2], t[0], r[3], r[4], r[5], t[1], r[6], r[7], r[8], t[2], 0.0, 0.0, 0.0, 1.0]
        })
        .collect();
    let continuous: Vec<([f64; 3], [f64; 3])> =
        s.continuous.iter().map(|c| (c.axis.map(|x| x as f64), c.offset.map(|x| x as f64 * 1000.0))).collect();
    symmetry_set(&discrete, &continuous)
}

/// Scene `index` of a preset rendered in memory, as `load_scene` would read it from disk
/// (depth not quantised to 0.1 mm), with the catalogue's models.
pub fn synthetic_scene(
    preset: crate::data::rgbd_scene::Preset,
    seed: u64,
    index: u64,
    width: usize,
    height: usize,
) -> Result<(LoadedScene, BTreeMap<u32, ObjectModel>)> {
    use crate::data::rgbd_sim::{pinhole, render_view};
    use crate::data::ycb_objects::{ALL_OBJECTS, catalog_object};
    let catalog: Vec<_> = ALL_OBJECTS.filter_map(catalog_object).collect();
    let scene = crate::data::rgbd_scene::make_scene(preset, seed, index, &catalog, &preset.object_pool())?;
    let cam = pinhole(width, height);
    let mut noise = Draws::new(seed, 0x6d79, index);
    let mut views = Vec::new();
    for v in 0..scene.cameras.len() {
        let r = render_view(&scene, &catalog, &cam, v, &mut noise);
        let actual = scene.cameras[v].actual_w2c;
        views.push(LoadedView {
            width,
            height,
            rgb: r.rgb.data,
            depth: r.depth_m,
            instance: r.ids,
            k: [cam.fx, cam.fy, cam.cx, cam.cy],
            w2c: scene.cameras[v].stored_w2c,
            known_pose: true,
            gt: scene.objects.iter().map(|(id, m2w)| (*id, actual.after(m2w))).collect(),
        });
    }
    let models = scene.objects.iter().map(|(id, _)| (*id, catalog_model(&catalog[*id as usize - 1]))).collect();
    Ok((LoadedScene { id: index as u32, views }, models))
}

/// One view in memory.
#[derive(Clone, Debug)]
pub struct LoadedView {
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<u8>,
    pub depth: Vec<f32>,
    /// Ground-truth index + 1 of the instance visible at each pixel (0: none).
    pub instance: Vec<u16>,
    /// fx, fy, cx, cy.
    pub k: [f32; 4],
    /// World to camera as stored (the known camera pose; identity when the dataset gives none).
    pub w2c: Rigid,
    /// Whether scene_camera.json gave the pose (multi-view samples need it).
    pub known_pose: bool,
    /// (object id, model to this camera): the true poses.
    pub gt: Vec<(u32, Rigid)>,
}

#[derive(Clone, Debug)]
pub struct LoadedScene {
    pub id: u32,
    pub views: Vec<LoadedView>,
}

/// Reads every view of a BOP scene into memory (masks from mask_visib/).
pub fn load_scene(dir: &Path) -> Result<LoadedScene> {
    let scene = Scene::load(dir)?;
    let mut views = Vec::new();
    for im in scene.image_ids() {
        let v = scene.view(im)?;
        let (w, h) = (v.rgb.width, v.rgb.height);
        // A dataset of single views (YCB-V, LM-O) may give no camera poses: fine for one view.
        let known_pose = v.camera.r_w2c.is_some() && v.camera.t_w2c_m.is_some();
        let (r, t) = (
            v.camera.r_w2c.unwrap_or([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]),
            v.camera.t_w2c_m.unwrap_or([0.0; 3]),
        );
        let mut instance = vec![0u16; w * h];
        for (gi, _) in v.gt.iter().enumerate() {
            let p = dir.join("mask_visib").join(bop::mask_name(im, gi));
            let (mw, mh, mask) = bop::read_mask(&p)?;
            if (mw, mh) != (w, h) {
                return Err(Error::file(&p, format!("is {mw}x{mh} but the image is {w}x{h}")));
            }
            for (dst, m) in instance.iter_mut().zip(mask) {
                if m {
                    *dst = gi as u16 + 1;
                }
            }
        }
        let k = v.camera.k;
        views.push(LoadedView {
            width: w,
            height: h,
            rgb: v.rgb.data,
            depth: v.depth_m,
            instance,
            k: [k[0] as f32, k[4] as f32, k[2] as f32, k[5] as f32],
            w2c: Rigid::from_rows(&r, &t),
            known_pose,
            gt: v.gt.iter().map(|g| (g.obj_id, Rigid::from_rows(&g.r_m2c, &g.t_m2c_m))).collect(),
        });
    }
    Ok(LoadedScene { id: scene.id, views })
}

/// Refuses scenes whose ground truth names an object the dataset's models_info.json does not list.
pub fn check_object_ids(dataset: &Path, scenes: &[LoadedScene]) -> Result<()> {
    let path = dataset.join("models/models_info.json");
    let known = bop::read_models_info(&path)?;
    for s in scenes {
        for (vi, v) in s.views.iter().enumerate() {
            if let Some((id, _)) = v.gt.iter().find(|(id, _)| !known.contains_key(id)) {
                return Err(Error::file(
                    &path,
                    format!("has no object {id}, which scene {} view {vi} names in its scene_gt.json", s.id),
                ));
            }
        }
    }
    Ok(())
}

/// Everything the graph and the pose stage need of one sample.
#[derive(Clone, Debug)]
pub struct Sample {
    pub views: Vec<usize>,
    /// [N, 3] in the reference camera's frame.
    pub xyz: Vec<f32>,
    /// [6, N]: RGB in [0, 1] and the normal.
    pub feats: Vec<f32>,
    /// [N]: the point's pixel in the stacked feature maps [V, fh, fw].
    pub pixel: Vec<u32>,
    /// [V, 3, H, W], normalised.
    pub images: Vec<f32>,
    /// [N]: class per point.
    pub label: Vec<u32>,
    /// [N, KEYPOINTS, 3] and [N, 3]: target minus point (0 on background).
    pub kp_target: Vec<f32>,
    pub ctr_target: Vec<f32>,
    /// [N]: 1 on object points.
    pub obj_weight: Vec<f32>,
    /// (object id, model to reference camera) of the objects visible in any view of the sample.
    pub gt: Vec<(u32, Rigid)>,
}

/// The view's intrinsics as a row-major 3x3 (no skew).
fn k_matrix(v: &LoadedView) -> [f32; 9] {
    [v.k[0], 0.0, v.k[2], 0.0, v.k[1], v.k[3], 0.0, 0.0, 1.0]
}

/// The pixel's 3D point in the view's frame (None without depth).
pub fn unproject(v: &LoadedView, x: usize, y: usize) -> Option<Vec3> {
    let z = *v.depth.get(y * v.width + x)?;
    (z > 0.0).then(|| Vec3::from(crate::ops::normals::point_at(&k_matrix(v), x, y, z)))
}

/// The depth map's normal at (x, y) in the view's frame, facing the camera
/// (the `depth_normals` op's reference, so loader and op agree).
pub fn depth_normal(v: &LoadedView, x: usize, y: usize) -> Vec3 {
    Vec3::from(crate::ops::normals::normal_at(&v.depth, v.width, v.height, &k_matrix(v), x, y))
}

/// RGB augmentation of one view in place (values in [0, 1], [H, W, 3]).
fn augment(img: &mut [f32], w: usize, h: usize, d: &mut Draws) {
    // Colour jitter: brightness, contrast, saturation.
    let (b, c, s) = (d.range(0.75, 1.25), d.range(0.75, 1.25), d.range(0.7, 1.3));
    let mean = img.iter().sum::<f32>() / img.len().max(1) as f32;
    for px in img.chunks_mut(3) {
        let grey = 0.299 * px[0] + 0.587 * px[1] + 0.114 * px[2];
        for x in px.iter_mut() {
            *x = ((grey + (*x - grey) * s - mean) * c + mean) * b;
        }
    }
    let kernel: Option<Vec<(i64, i64, f32)>> = match d.int(0, 4) {
        0 => Some(vec![(0, 0, 5.0), (-1, 0, -1.0), (1, 0, -1.0), (0, -1, -1.0), (0, 1, -1.0)]),
        1 => {
            let len = d.int(2, 4) as i64;
            let horizontal = d.uniform() < 0.5;
            Some(
                (-len..=len)
                    .map(|k| {
                        if horizontal { (k, 0, 1.0 / (2 * len + 1) as f32) } else { (0, k, 1.0 / (2 * len + 1) as f32) }
                    })
                    .collect(),
            )
        }
        2 => Some(
            [(-1, 1.0), (0, 2.0), (1, 1.0)]
                .iter()
                .flat_map(|&(dx, wx)| [(-1, 1.0), (0, 2.0), (1, 1.0)].map(|(dy, wy)| (dx, dy, wx * wy / 16.0)))
                .collect(),
        ),
        _ => None,
    };
    if let Some(k) = kernel {
        let src = img.to_vec();
        for y in 0..h as i64 {
            for x in 0..w as i64 {
                for ch in 0..3 {
                    let mut acc = 0.0;
                    for &(dx, dy, wt) in &k {
                        let (xx, yy) = ((x + dx).clamp(0, w as i64 - 1), (y + dy).clamp(0, h as i64 - 1));
                        acc += wt * src[(yy as usize * w + xx as usize) * 3 + ch];
                    }
                    img[(y as usize * w + x as usize) * 3 + ch] = acc;
                }
            }
        }
    }
    if d.uniform() < 0.5 {
        let sigma = d.range(0.0, 0.03);
        for x in img.iter_mut() {
            *x += sigma * d.normal();
        }
    }
    for x in img.iter_mut() {
        *x = x.clamp(0.0, 1.0);
    }
}

/// Builds the sample of `scene` seen by `views` (the first is the reference).
/// `draw` separates the point draws of different epochs; `augment_rgb` switches the RGB augmentation on.
pub fn build_sample(
    cfg: &Config,
    scene: &LoadedScene,
    views: &[usize],
    models: &BTreeMap<u32, ObjectModel>,
    draw: u64,
    augment_rgb: bool,
) -> Result<Sample> {
    if views.is_empty() {
        return Err(Error::Invalid("a sample needs at least one view".into()));
    }
    for &v in views {
        let Some(view) = scene.views.get(v) else {
            return Err(Error::Invalid(format!("scene {}: has no view {v} (it has {})", scene.id, scene.views.len())));
        };
        if views.len() > 1 && !view.known_pose {
            return Err(Error::Invalid(format!(
                "scene {} view {v} has no camera pose (cam_R_w2c, cam_t_w2c in scene_camera.json): fusing several \
                    views needs known cameras",
                scene.id
            )));
        }
        if (view.width, view.height) != (cfg.width, cfg.height) {
            return Err(Error::Invalid(format!(
                "scene {} view {v} is {}x{}, the model takes {}x{} (generate the data with --size {}x{})",
                scene.id, view.width, view.height, cfg.width, cfg.height, cfg.width, cfg.height
            )));
        }
    }
    let (w, h) = (cfg.width, cfg.height);
    let (fw, fh) = cfg.feature_dims();
    let reference = &scene.views[views[0]];
    let ref_w2c = reference.w2c;
    let ppv = cfg.points_per_view;
    let n = ppv * views.len();
    let mut s = Sample {
        views: views.to_vec(),
        xyz: Vec::with_capacity(n * 3),
        feats: vec![0.0; 6 * n],
        pixel: Vec::with_capacity(n),
        images: Vec::with_capacity(views.len() * 3 * w * h),
        label: Vec::with_capacity(n),
        kp_target: Vec::with_capacity(n * KEYPOINTS * 3),
        ctr_target: Vec::with_capacity(n * 3),
        obj_weight: Vec::with_capacity(n),
        gt: Vec::new(),
    };
    // Ground truth in the reference frame: the reference view's own poses (true ones).
    let gt_ref: Vec<(u32, Rigid)> = reference.gt.clone();
    let mut seen = vec![false; gt_ref.len()];
    for (slot, &vi) in views.iter().enumerate() {
        let v = &scene.views[vi];
        let to_ref = ref_w2c.after(&v.w2c.inverse());
        let mut img: Vec<f32> = v.rgb.iter().map(|&x| x as f32 / 255.0).collect();
        if augment_rgb {
            let mut d = Draws::new(draw ^ 0xa5a5, AUGMENT_STREAM, ((scene.id as u64) << 8) | vi as u64);
            augment(&mut img, w, h, &mut d);
        }
        for ch in 0..3 {
            s.images.extend((0..w * h).map(|p| (img[p * 3 + ch] - MEAN[ch]) / STD[ch]));
        }
        let candidates: Vec<usize> = (0..w * h).filter(|&p| v.depth[p] > 0.0).collect();
        if candidates.is_empty() {
            return Err(Error::Invalid(format!("scene {} view {vi} has no pixel with depth", scene.id)));
        }
        let rng = RngStream { seed: draw, stream: SAMPLE_STREAM, offset: ((scene.id as u64) << 8) | vi as u64 };
        let mut keyed: Vec<(u32, usize)> =
            candidates.iter().enumerate().map(|(i, &p)| (rng.word(i as u64), p)).collect();
        keyed.sort_unstable();
        for j in 0..ppv {
            let p = keyed[j % keyed.len()].1;
            let (x, y) = (p % w, p / w);
            let local = unproject(v, x, y).unwrap_or(Vec3::ZERO);
            let q = to_ref.r * local + to_ref.t;
            let normal = to_ref.r * depth_normal(v, x, y);
            let i = s.pixel.len();
            s.xyz.extend(q.to_array());
            for ch in 0..3 {
                s.feats[ch * n + i] = img[p * 3 + ch];
                s.feats[(3 + ch) * n + i] = normal[ch];
            }
            s.pixel.push((slot * fh * fw + (y / 2).min(fh - 1) * fw + (x / 2).min(fw - 1)) as u32);
            // The object at this pixel, matched to the reference view's instance of the same id.
            let inst = v.instance[p] as usize;
            let obj = (inst > 0)
                .then(|| v.gt[inst - 1].0)
                .and_then(|id| gt_ref.iter().position(|(g, _)| *g == id).map(|k| (id, k)));
            match obj.and_then(|(id, k)| Some((cfg.class_of(id)?, models.get(&id)?, k))) {
                Some((class, model, k)) => {
                    seen[k] = true;
                    let pose = gt_ref[k].1;
                    s.label.push(class as u32);
                    for kp in &model.keypoints {
                        s.kp_target.extend((pose.r * *kp + pose.t - q).to_array());
                    }
                    s.ctr_target.extend((pose.r * model.centre + pose.t - q).to_array());
                    s.obj_weight.push(1.0);
                }
                None => {
                    s.label.push(0);
                    s.kp_target.extend([0.0; KEYPOINTS * 3]);
                    s.ctr_target.extend([0.0; 3]);
                    s.obj_weight.push(0.0);
                }
            }
        }
    }
    s.gt =
        gt_ref.into_iter().zip(seen).filter(|(g, seen)| *seen && cfg.class_of(g.0).is_some()).map(|(g, _)| g).collect();
    Ok(s)
}

/// The graph inputs of a sample (names as in `graph`).
pub fn inputs(cfg: &Config, s: &Sample, training: bool) -> Result<Vec<(String, Tensor)>> {
    batch_inputs(cfg, &[s], training)
}

/// The inputs of a batch graph (`graph::build_batched`): the samples, all of
/// one view count, stacked one after the other; each point's pixel index
/// moves past the earlier samples' feature maps.
pub fn batch_inputs(cfg: &Config, samples: &[&Sample], training: bool) -> Result<Vec<(String, Tensor)>> {
    let first = samples.first().ok_or_else(|| Error::Invalid("mv6d: a batch needs at least one sample".into()))?;
    let (n, v) = (first.pixel.len(), first.views.len());
    if let Some(s) = samples.iter().find(|s| s.pixel.len() != n || s.views.len() != v) {
        return Err(Error::Invalid(format!("mv6d: a batch mixes samples of {} and {} views", v, s.views.len())));
    }
    let b = samples.len();
    let (fw, fh) = cfg.feature_dims();
    let maps = (v * fw * fh) as u32;
    let cat =
        |f: &dyn Fn(&Sample) -> &Vec<f32>| samples.iter().flat_map(|s| f(s).iter().copied()).collect::<Vec<f32>>();
    let pixel: Vec<u32> =
        samples.iter().enumerate().flat_map(|(i, s)| s.pixel.iter().map(move |&p| p + i as u32 * maps)).collect();
    let mut out = vec![
        ("xyz".to_string(), Tensor::from_f32([b, n, 3], cat(&|s| &s.xyz))?),
        ("feats".to_string(), Tensor::from_f32([b, 6, n], cat(&|s| &s.feats))?),
        ("pixel".to_string(), Tensor::from_u32([b * n], pixel)?),
        ("images".to_string(), Tensor::from_f32([b * v, 3, cfg.height, cfg.width], cat(&|s| &s.images))?),
    ];
    if training {
        out.push((
            "label".to_string(),
            Tensor::from_u32([b * n], samples.iter().flat_map(|s| s.label.iter().copied()).collect())?,
        ));
        out.push(("kp_target".to_string(), Tensor::from_f32([b * n, KEYPOINTS, 3], cat(&|s| &s.kp_target))?));
        out.push(("ctr_target".to_string(), Tensor::from_f32([b * n, 3], cat(&|s| &s.ctr_target))?));
        out.push(("obj_weight".to_string(), Tensor::from_f32([b * n], cat(&|s| &s.obj_weight))?));
    }
    Ok(out)
}

/// The camera lists of sec. 4.6.3 for `count` of a scene's `total` views:
/// every combination of `count` views, each rotated so that every member leads once
/// ([c1, c2, c3], [c2, c3, c1], [c3, c1, c2] for three of three).
pub fn view_lists(total: usize, count: usize) -> Vec<Vec<usize>> {
    let mut combos: Vec<Vec<usize>> = Vec::new();
    fn rec(start: usize, total: usize, count: usize, cur: &mut Vec<usize>, out: &mut Vec<Vec<usize>>) {
        if cur.len() == count {
            out.push(cur.clone());
            return;
        }
        for i in start..total {
            cur.push(i);
            rec(i + 1, total, count, cur, out);
            cur.pop();
        }
    }
    rec(0, total, count, &mut Vec::new(), &mut combos);
    let mut out = Vec::new();
    for c in combos {
        for r in 0..c.len() {
            out.push(c[r..].iter().chain(&c[..r]).copied().collect());
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_lists_rotate_every_combination() {
        assert_eq!(view_lists(3, 3), vec![vec![0, 1, 2], vec![1, 2, 0], vec![2, 0, 1]]);
        assert_eq!(view_lists(3, 1), vec![vec![0], vec![1], vec![2]]);
        assert_eq!(view_lists(3, 2), vec![vec![0, 1], vec![1, 0], vec![0, 2], vec![2, 0], vec![1, 2], vec![2, 1]]);
        assert_eq!(view_lists(4, 4).len(), 4);
    }

    #[test]
    fn a_plane_has_the_normal_facing_the_camera() {
        // A plane z = 1 + 0.5 x seen by a 40 x 30 camera.
        let (w, h) = (40, 30);
        let k = [50.0, 50.0, 19.5, 14.5];
        let mut depth = vec![0.0; w * h];
        for y in 0..h {
            for x in 0..w {
                // Ray (a, b, 1) meets z = 1 + 0.5 a z: z = 1 / (1 - 0.5 a).
                let a = (x as f32 - k[2]) / k[0];
                depth[y * w + x] = 1.0 / (1.0 - 0.5 * a);
            }
        }
        let v = LoadedView {
            width: w,
            height: h,
            rgb: vec![0; w * h * 3],
            depth,
            instance: vec![0; w * h],
            k,
            w2c: Rigid { r: glam::Mat3::IDENTITY, t: Vec3::ZERO },
            known_pose: true,
            gt: vec![],
        };
        let want = Vec3::new(0.5, 0.0, -1.0).normalize();
        for (x, y) in [(20, 15), (0, 0), (39, 29)] {
            let n = depth_normal(&v, x, y);
            assert!(n.distance(want) < 1e-3, "({x}, {y}): {n} vs {want}");
        }
    }
}
