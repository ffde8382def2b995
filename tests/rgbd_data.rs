//! The synthetic multi-view RGB-D datasets (`percept synth-rgbd`) read back
//! through the BOP reader: layout, conventions (depth, intrinsics, poses
//! agree with each other), presets and determinism.

mod common;

use common::distance_to_triangle;
use glam::{Mat3, Vec3};
use percept::data::bop::{self, Scene};
use percept::data::mesh::read_ply;
use percept::data::rgbd_scene::{Preset, Rigid};
use percept::data::rgbd_sim::{SynthOptions, write_dataset};
use std::path::{Path, PathBuf};

fn generate(preset: Preset, scenes: usize, seed: u64, tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("percept-rgbd-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    write_dataset(&dir, SynthOptions::new(preset, scenes, seed, 160, 120), |_, _| {}).unwrap();
    dir
}

fn scene(dir: &Path, split: &str, id: u32) -> Scene {
    Scene::load(&dir.join(split).join(format!("{id:06}"))).unwrap()
}

fn world_from_camera(s: &Scene, im: u32) -> Rigid {
    let c = &s.cameras[&im];
    Rigid::from_rows(&c.r_w2c.unwrap(), &c.t_w2c_m.unwrap()).inverse()
}

/// Unprojected sensor depth on every visible object's mask lies on the posed
/// PLY model (90 % of the pixels within 8 mm); returns the ids checked, per view.
fn depth_lies_on_the_models(dir: &Path, s: &Scene) -> Vec<u32> {
    let info = s.gt_info.as_ref().unwrap();
    let mut checked = Vec::new();
    for im in s.image_ids() {
        let v = s.view(im).unwrap();
        let k = v.camera.k;
        for (gi, g) in v.gt.iter().enumerate() {
            let gi_info = &info[&im][gi];
            if gi_info.px_count_visib < 30 {
                continue;
            }
            assert!(gi_info.visib_fract > 0.0 && gi_info.visib_fract <= 1.0);
            let (_, _, mask) = bop::read_mask(&s.dir.join("mask_visib").join(bop::mask_name(im, gi))).unwrap();
            assert_eq!(mask.iter().filter(|&&m| m).count() as u64, gi_info.px_count_visib);
            // Unprojected sensor depth on the object's mask lies on the posed model.
            let mesh = read_ply(&dir.join(format!("models/obj_{:06}.ply", g.obj_id))).unwrap();
            let m2c = Rigid::from_rows(&g.r_m2c, &g.t_m2c_m);
            let posed: Vec<Vec3> = mesh.vertices.iter().map(|&p| m2c.r * (Vec3::from(p) / 1000.0) + m2c.t).collect();
            let tris: Vec<[Vec3; 3]> = mesh.faces.iter().map(|f| f.map(|i| posed[i as usize])).collect();
            let (mut near, mut total) = (0, 0);
            for (p, &m) in mask.iter().enumerate() {
                let z = v.depth_m[p];
                if !m || z == 0.0 {
                    continue;
                }
                let (u, vv) = ((p % 160) as f64, (p / 160) as f64);
                let y = (vv - k[5]) / k[4];
                let x = (u - k[2]) / k[0];
                let q = Vec3::new((x * z as f64) as f32, (y * z as f64) as f32, z);
                let d = tris.iter().map(|t| distance_to_triangle(q, t)).fold(f32::INFINITY, f32::min);
                total += 1;
                near += (d < 0.008) as usize;
            }
            assert!(
                total > 0 && near * 10 >= total * 9,
                "view {im}, object {}: only {near} of {total} depth pixels lie on the model",
                g.obj_id
            );
            checked.push(g.obj_id);
        }
    }
    checked
}

#[test]
fn fixcam_depth_masks_and_poses_agree_through_the_bop_reader() {
    let dir = generate(Preset::FixCam, 2, 5, "fix");
    assert!(
        dir.join("train/000000").is_dir() && dir.join("test/000001").is_dir(),
        "90/10 split, at least one test scene"
    );
    let models = bop::read_models_info(&dir.join("models/models_info.json")).unwrap();
    assert_eq!(models.len(), 22, "YCB-Video's 21 and the bunny");
    let s = scene(&dir, "train", 0);
    assert_eq!(s.image_ids(), vec![0, 1, 2]);
    let gt_ids: Vec<u32> = s.gt[&0].iter().map(|g| g.obj_id).collect();
    let mut sorted = gt_ids.clone();
    sorted.sort();
    assert_eq!(sorted, percept::data::ycb_objects::FIXCAM_OBJECTS.to_vec(), "one instance of each of the 11 objects");
    let checked = depth_lies_on_the_models(&dir, &s);
    assert!(checked.len() >= 15, "only {} visible objects were checked", checked.len());
    // Fixed cameras: every view's ground truth names the same world pose.
    for (a, b) in s.gt[&0].iter().zip(&s.gt[&1]) {
        let wa = world_from_camera(&s, 0).after(&Rigid::from_rows(&a.r_m2c, &a.t_m2c_m));
        let wb = world_from_camera(&s, 1).after(&Rigid::from_rows(&b.r_m2c, &b.t_m2c_m));
        assert!(wa.t.distance(wb.t) < 1e-4, "{} vs {}", wa.t, wb.t);
        assert!((wa.r - wb.r).abs().to_cols_array().iter().all(|&x| x < 1e-4));
    }
    // Determinism: the same options give the same bytes.
    let again = generate(Preset::FixCam, 2, 5, "fix-again");
    for f in [
        "train/000000/rgb/000001.png",
        "train/000000/depth/000002.png",
        "train/000000/scene_gt.json",
        "models/obj_000010.ply",
    ] {
        assert!(
            std::fs::read(dir.join(f)).unwrap() == std::fs::read(again.join(f)).unwrap(),
            "{f} differs between two runs"
        );
    }
    // --only test writes the same test scenes and nothing of train.
    let only = std::env::temp_dir().join(format!("percept-rgbd-only-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&only);
    write_dataset(
        &only,
        SynthOptions { only: Some("test"), ..SynthOptions::new(Preset::FixCam, 2, 5, 160, 120) },
        |_, _| {},
    )
    .unwrap();
    assert!(!only.join("train").exists());
    assert!(
        std::fs::read(dir.join("test/000001/rgb/000000.png")).unwrap()
            == std::fs::read(only.join("test/000001/rgb/000000.png")).unwrap()
    );
    for d in [dir, again, only] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

#[test]
fn wigglecam_keeps_fixcams_scenes_and_stored_poses_but_renders_displaced_cameras() {
    let fix = generate(Preset::FixCam, 1, 9, "w-fix");
    let wig = generate(Preset::WiggleCam, 1, 9, "w-wig");
    let (a, b) = (scene(&fix, "train", 0), scene(&wig, "train", 0));
    assert_eq!(a.cameras, b.cameras, "the stored (nominal) camera poses are fixcam's");
    assert_ne!(
        std::fs::read(fix.join("train/000000/rgb/000000.png")).unwrap(),
        std::fs::read(wig.join("train/000000/rgb/000000.png")).unwrap()
    );
    // The true object poses in each camera differ by a few centimetres at most.
    let mut max = 0.0f32;
    for im in 0..3 {
        for (x, y) in a.gt[&im].iter().zip(&b.gt[&im]) {
            assert_eq!(x.obj_id, y.obj_id);
            let d =
                Vec3::from_array(x.t_m2c_m.map(|v| v as f32)).distance(Vec3::from_array(y.t_m2c_m.map(|v| v as f32)));
            max = max.max(d);
        }
    }
    assert!(max > 0.002 && max < 0.12, "camera offsets of sigma 2 cm: largest shift {max}");
    std::fs::remove_dir_all(fix).unwrap();
    std::fs::remove_dir_all(wig).unwrap();
}

#[test]
fn movingcam_puts_one_camera_in_each_quadrant_and_symmovcam_draws_8_to_16_of_all() {
    let dir = generate(Preset::MovingCam, 2, 3, "mov");
    for split in ["train", "test"] {
        let id = if split == "train" { 0 } else { 1 };
        let s = scene(&dir, split, id);
        let mut quadrants: Vec<i32> = s
            .image_ids()
            .iter()
            .map(|&im| {
                let eye = world_from_camera(&s, im).t;
                (eye.y.atan2(eye.x).rem_euclid(std::f32::consts::TAU) / std::f32::consts::FRAC_PI_2) as i32
            })
            .collect();
        quadrants.sort();
        assert_eq!(quadrants, vec![0, 1, 2, 3]);
    }
    std::fs::remove_dir_all(dir).unwrap();
    let dir = generate(Preset::SymMovCam, 3, 4, "sym");
    let models = bop::read_models_info(&dir.join("models/models_info.json")).unwrap();
    for (split, id) in [("train", 0), ("train", 1), ("test", 2)] {
        let s = scene(&dir, split, id);
        let ids: Vec<u32> = s.gt[&0].iter().map(|g| g.obj_id).collect();
        assert!((8..=16).contains(&ids.len()) && ids.iter().all(|i| (1..=22).contains(i)), "{ids:?}");
        let mut unique = ids.clone();
        unique.sort();
        unique.dedup();
        assert_eq!(unique.len(), ids.len(), "one instance per class");
    }
    assert!(
        !models[&13].symmetries_continuous.is_empty()
            && models[&19].symmetries_discrete.len() == 1
            && models[&16].symmetries_discrete.len() == 7
    );
    // Stored symmetries are proper rotations with mm translations, row-major.
    let s = &models[&19].symmetries_discrete[0];
    let r = Mat3::from_cols_array(&[s[0], s[4], s[8], s[1], s[5], s[9], s[2], s[6], s[10]].map(|x| x as f32));
    assert!((r.determinant() - 1.0).abs() < 1e-6 && s[15] == 1.0);
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn the_scanned_bunny_settles_and_renders_like_the_procedural_objects() {
    let dir = std::env::temp_dir().join(format!("percept-rgbd-bunny-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let objects = vec![percept::data::ycb_objects::BUNNY, 1, 2];
    write_dataset(
        &dir,
        SynthOptions { objects: Some(objects.clone()), ..SynthOptions::new(Preset::FixCam, 1, 2, 160, 120) },
        |_, _| {},
    )
    .unwrap();
    let s = scene(&dir, "train", 0);
    let mut ids: Vec<u32> = s.gt[&0].iter().map(|g| g.obj_id).collect();
    ids.sort();
    assert_eq!(ids, vec![1, 2, 22]);
    let checked = depth_lies_on_the_models(&dir, &s);
    assert!(checked.iter().filter(|&&i| i == 22).count() >= 2, "the bunny is seen in at least two views: {checked:?}");
    let models = bop::read_models_info(&dir.join("models/models_info.json")).unwrap();
    let bunny = &models[&22];
    assert!(bunny.symmetries_discrete.is_empty() && bunny.symmetries_continuous.is_empty());
    assert!((bunny.diameter - 150.0).abs() < 60.0, "a figurine-sized scan: diameter {} mm", bunny.diameter);
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("dataset_info.json")).unwrap()).unwrap();
    assert_eq!(info["objects"], serde_json::json!(objects));
    std::fs::remove_dir_all(&dir).unwrap();
    for (bad, says) in [(vec![99], "99 is not an object id"), (vec![1, 1], "distinct"), (vec![], "distinct")] {
        let e = write_dataset(
            &dir,
            SynthOptions { objects: Some(bad), ..SynthOptions::new(Preset::FixCam, 1, 0, 160, 120) },
            |_, _| {},
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains(says), "{e}");
        assert!(!dir.exists());
    }
}

#[test]
fn bad_options_and_missing_files_give_one_line_errors() {
    let dir = std::env::temp_dir().join(format!("percept-rgbd-bad-{}", std::process::id()));
    let e = write_dataset(&dir, SynthOptions::new(Preset::FixCam, 0, 0, 160, 120), |_, _| {}).unwrap_err().to_string();
    assert!(e.contains("--scenes"), "{e}");
    let e = write_dataset(&dir, SynthOptions::new(Preset::FixCam, 1, 0, 8, 120), |_, _| {}).unwrap_err().to_string();
    assert!(e.contains("--size"), "{e}");
    assert!(!dir.exists(), "nothing written on a refused run");
    assert!(Preset::parse("fixcam2").unwrap_err().to_string().contains("unknown --preset"));
    let d = generate(Preset::FixCam, 1, 0, "missing");
    let s = scene(&d, "train", 0);
    // An object id the models do not list is refused with both facts named.
    let gt_path = d.join("train/000000/scene_gt.json");
    let text = std::fs::read_to_string(&gt_path).unwrap();
    let first_id = s.gt[&0][0].obj_id;
    std::fs::write(&gt_path, text.replacen(&format!("\"obj_id\": {first_id}\n"), "\"obj_id\": 99\n", 1)).unwrap();
    let loaded = percept::models::mv6d::sample::load_scene(&d.join("train/000000")).unwrap();
    let e = percept::models::mv6d::sample::check_object_ids(&d, &[loaded]).unwrap_err().to_string();
    assert!(e.contains("has no object 99") && e.contains("models_info.json") && e.contains("scene 0 view 0"), "{e}");
    std::fs::write(&gt_path, text).unwrap();
    let e = s.view(7).unwrap_err().to_string();
    assert!(e.contains("has no view 7") && e.contains("[0, 1, 2]"), "{e}");
    std::fs::remove_file(d.join("train/000000/depth/000001.png")).unwrap();
    let e = s.view(1).unwrap_err().to_string();
    assert!(e.contains("depth/000001.png") && !e.contains('\n'), "{e}");
    std::fs::remove_file(d.join("train/000000/scene_gt.json")).unwrap();
    let e = Scene::load(&d.join("train/000000")).unwrap_err().to_string();
    assert!(e.contains("scene_gt.json"), "{e}");
    std::fs::remove_dir_all(d).unwrap();
}
