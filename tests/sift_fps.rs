//! SIFT-FPS keypoints (`data::sift_fps`, SyMFM6D's): detections on the
//! surface, spread and deterministic keypoints that are not PVN3D's, the
//! files synth-rgbd writes (keypoints.json unchanged) and `percept keypoints`.

mod common;

use common::{assert_clean_failure, distance_to_triangle};
use glam::Vec3;
use percept::data::mesh::Mesh;
use percept::data::rgbd_scene::Preset;
use percept::data::rgbd_sim::{SynthOptions, write_dataset};
use percept::data::sift_fps::{SiftFps, sift_fps_keypoints};
use percept::data::ycb_objects::{ALL_OBJECTS, KEYPOINTS, catalog_object, keypoints};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn distance_to_mesh(p: Vec3, m: &Mesh) -> f32 {
    m.faces
        .iter()
        .map(|f| distance_to_triangle(p, &f.map(|i| Vec3::from(m.vertices[i as usize]))))
        .fold(f32::INFINITY, f32::min)
}

/// A can (labelled), the banana, the mug and the scanned bunny: texture, thin shapes and a real scan.
#[test]
fn detections_lie_on_the_surface_and_the_keypoints_are_spread_among_them() {
    for id in [1, 10, 14, 22] {
        let o = catalog_object(id).unwrap();
        let s = sift_fps_keypoints(&o.mesh, KEYPOINTS).unwrap();
        let all: Vec<[f32; 3]> = s.views.iter().flat_map(|v| v.points.iter().copied()).collect();
        assert_eq!(all.len(), s.detections);
        assert!(s.detections >= 2 * KEYPOINTS, "{}: {} detections", o.name, s.detections);
        for v in &s.views {
            assert_eq!(v.points.len(), v.pixels.len());
            for (p, px) in v.points.iter().zip(&v.pixels) {
                let d = distance_to_mesh(Vec3::from(*p), &o.mesh);
                assert!(d < 0.002, "{}: detection {p:?} is {d} m from the mesh", o.name);
                // The point projects back onto its pixel through the view's pose.
                let c = v.pose.r * Vec3::from(*p) + v.pose.t;
                let (u, w) = (v.camera.fx * c.x / c.z + v.camera.cx, v.camera.fy * c.y / c.z + v.camera.cy);
                assert!((u - px[0] as f32).abs() < 0.01 && (w - px[1] as f32).abs() < 0.01, "{u} {w} vs {px:?}");
            }
        }
        assert_eq!(s.keypoints.len(), KEYPOINTS);
        assert!(s.keypoints.iter().all(|k| all.contains(k)), "keypoints are detections");
        let diameter = o.mesh.diameter();
        for (i, a) in s.keypoints.iter().enumerate() {
            for b in &s.keypoints[i + 1..] {
                let d = Vec3::from(*a).distance(Vec3::from(*b));
                assert!(d > 0.08 * diameter, "{}: keypoints {a:?} and {b:?} only {d} m apart", o.name);
            }
        }
        // FPS starts from the detection farthest from the centre.
        let far = |p: &[f32; 3]| Vec3::from(*p).distance_squared(Vec3::from(s.centre));
        assert!(all.iter().all(|p| far(p) <= far(&s.keypoints[0])));
    }
}

fn bits(s: &SiftFps) -> Vec<u32> {
    let pts = s.keypoints.iter().chain(s.views.iter().flat_map(|v| v.points.iter()));
    pts.flatten().map(|x| x.to_bits()).chain([s.detections as u32]).collect()
}

#[test]
fn sift_fps_is_deterministic_and_differs_from_plain_fps_on_a_textured_can() {
    let can = catalog_object(1).unwrap();
    let a = sift_fps_keypoints(&can.mesh, KEYPOINTS).unwrap();
    let b = sift_fps_keypoints(&can.mesh, KEYPOINTS).unwrap();
    assert_eq!(bits(&a), bits(&b), "same bits twice");
    assert_eq!(a, b);
    // PVN3D's FPS picks the can's rim vertices; SIFT-FPS points on the label and rims where the texture changes.
    let plain = keypoints(&can.mesh, [0.0; 3]);
    let away = a
        .keypoints
        .iter()
        .filter(|k| plain[..KEYPOINTS].iter().all(|p| Vec3::from(**k).distance(Vec3::from(*p)) > 0.005));
    assert!(away.count() >= KEYPOINTS / 2, "sift {:?}\nplain {:?}", a.keypoints, plain);
}

/// FNV-1a 64 of a file's bytes.
fn fnv(path: &Path) -> u64 {
    std::fs::read(path).unwrap().iter().fold(0xcbf29ce484222325, |h, &b| (h ^ b as u64).wrapping_mul(0x100000001b3))
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn dataset(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("percept-sift-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    write_dataset(&dir, SynthOptions::new(Preset::FixCam, 1, 0, 64, 48), |_, _| {}).unwrap();
    dir
}

#[test]
fn synth_rgbd_writes_sift_keypoints_beside_an_unchanged_keypoints_json() {
    let dir = dataset("synth");
    // MV6D's shipped weights were trained on these keypoints: the file is byte for byte what it was before
    // SIFT-FPS existed (percept synth-rgbd at commit 8d05ad2).
    assert_eq!(fnv(&dir.join("models/keypoints.json")), 0xd0dd6230e5ba6728, "keypoints.json changed");
    let plain = json(&dir.join("models/keypoints.json"));
    let sift = json(&dir.join("models/keypoints_sift.json"));
    let info = json(&dir.join("models/models_info.json"));
    let entries = sift.as_object().unwrap();
    assert_eq!(entries.len(), ALL_OBJECTS.count());
    for (id, e) in entries {
        assert_eq!(e["name"], plain[id]["name"]);
        let k = e["keypoints"].as_array().unwrap();
        assert_eq!(k.len(), KEYPOINTS);
        let c: Vec<f64> = e["center"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        assert!(c.iter().all(|x| x.abs() < 1e-3), "the catalogue is centred: {c:?}");
        assert!(e["detections"].as_u64().unwrap() >= KEYPOINTS as u64);
        // Millimetres: every keypoint within the model's diameter (mm) of its centre, and not all tiny.
        let diameter = info[id]["diameter"].as_f64().unwrap();
        let r: Vec<f64> =
            k.iter().map(|p| (0..3).map(|a| p[a].as_f64().unwrap().powi(2)).sum::<f64>().sqrt()).collect();
        assert!(r.iter().all(|&x| x <= diameter) && r.iter().any(|&x| x > 0.2 * diameter), "{id}: {r:?}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

fn percept(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_percept")).args(args).output().expect("the binary runs")
}

#[test]
fn percept_keypoints_adds_the_file_to_a_bop_copy_and_fails_cleanly() {
    let dir = dataset("cli");
    let written = std::fs::read(dir.join("models/keypoints_sift.json")).unwrap();
    // A BOP copy without the file: the command computes it from the PLYs, the same bytes synth-rgbd wrote.
    std::fs::remove_file(dir.join("models/keypoints_sift.json")).unwrap();
    let pic = dir.join("sift.png");
    let d = dir.to_str().unwrap();
    let out = percept(&["keypoints", "--data", d, "--picture", pic.to_str().unwrap(), "--show", "1,22"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(std::fs::read(dir.join("models/keypoints_sift.json")).unwrap(), written);
    let png = image::open(&pic).unwrap();
    assert!(png.width() > 4 * 96 * 3 && png.height() > 2 * 96 * 3, "{} x {}", png.width(), png.height());
    let p = pic.to_str().unwrap();
    assert_clean_failure(&percept(&["keypoints", "--data", d, "--picture", p, "--show", "99"]), "--show: object 99");
    assert_clean_failure(&percept(&["keypoints", "--data", d, "--show", "1"]), "--picture");
    assert_clean_failure(&percept(&["keypoints", "--data", dir.join("nowhere").to_str().unwrap()]), "nowhere");
    // A broken model: an error naming it, and the previous file is left as it was.
    std::fs::write(dir.join("models/obj_000003.ply"), b"ply\nformat ascii 1.0\nelement vertex 3\nend_header\n1 2\n")
        .unwrap();
    assert_clean_failure(&percept(&["keypoints", "--data", d]), "obj_000003.ply");
    assert_eq!(std::fs::read(dir.join("models/keypoints_sift.json")).unwrap(), written);
    let _ = std::fs::remove_dir_all(&dir);
}
