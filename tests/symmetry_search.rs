//! Symmetry estimation (src/data/symmetry_search.rs) against the catalogue's
//! known symmetries, and the `percept symmetries` command.

mod common;

use percept::data::bop::{self, ModelInfo};
use percept::data::mesh::{Mesh, write_ply};
use percept::data::symmetry_search::{
    Estimated, Order, SearchOptions, Stage, compare, estimate_symmetries, estimate_symmetries_on, rotation_distance,
    symmetry_axes,
};
use percept::data::ycb_objects::{ALL_OBJECTS, CatalogObject, box_symmetries, catalog_object};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The catalogue's symmetries in BOP's form (4x4 row-major, continuous axes).
fn known(o: &CatalogObject) -> (Vec<[f64; 16]>, Vec<[f64; 3]>) {
    let disc = o
        .symmetries
        .discrete
        .iter()
        .map(|s| {
            let (r, t) = (s.rotation.map(|x| x as f64), s.translation.map(|x| x as f64));
            [r[0], r[1], r[2], t[0], r[3], r[4], r[5], t[1], r[6], r[7], r[8], t[2], 0.0, 0.0, 0.0, 1.0]
        })
        .collect();
    (disc, o.symmetries.continuous.iter().map(|c| c.axis.map(|x| x as f64)).collect())
}

fn rotation(m: &[f64; 16]) -> [[f64; 3]; 3] {
    [[m[0], m[1], m[2]], [m[4], m[5], m[6]], [m[8], m[9], m[10]]]
}

/// Estimates object `id` and checks it against the catalogue: the same axes with the same orders, each within
/// one degree, and every known discrete rotation within one degree of an estimated one.
fn check_symmetric(id: u32) -> Estimated {
    let o = catalog_object(id).unwrap();
    let e = estimate_symmetries(&o.mesh, &SearchOptions::default()).unwrap();
    let (kd, kc) = known(&o);
    let cont: Vec<[f64; 3]> = e.continuous.iter().map(|c| c.0).collect();
    let c = compare(&symmetry_axes(&kd, &kc, 5.0), &symmetry_axes(&e.discrete, &cont, 5.0), 5.0);
    assert!(c.matches(), "{}: {c:?}\n{:?}", o.name, e.axes);
    let err = c.worst_error_deg().unwrap();
    assert!(err < 1.0, "{}: axis error {err} degrees", o.name);
    for k in &kd {
        let near =
            e.discrete.iter().map(|d| rotation_distance(&rotation(d), &rotation(k))).fold(f64::INFINITY, f64::min);
        assert!(
            near.to_degrees() < 1.0,
            "{}: known rotation {k:?} is {} degrees from the estimate",
            o.name,
            near.to_degrees()
        );
        // About the centroid (the origin of a centred catalogue model): no translation to speak of.
    }
    for d in &e.discrete {
        assert!([d[3], d[7], d[11]].iter().all(|t| t.abs() < 1e-3 * e.diameter), "{}: {d:?}", o.name);
    }
    assert!(e.closed, "{}", o.name);
    e
}

#[test]
fn the_bowl_is_continuous_about_z_and_discretised_to_16_turns() {
    let e = check_symmetric(13);
    assert_eq!((e.discrete.len(), e.continuous.len()), (0, 1));
    assert_eq!(e.axes[0].order, Order::Continuous);
    assert_eq!(e.rotations().len(), 16, "the identity and 15 turns of 22.5 degrees");
    assert!(e.axes[0].worst_excess() < SearchOptions::default().threshold);
}

#[test]
fn the_clamps_have_one_half_turn_about_z() {
    for id in [19, 20] {
        let e = check_symmetric(id);
        assert_eq!((e.discrete.len(), e.continuous.len(), e.axes.len()), (1, 0, 1));
        assert_eq!(e.axes[0].order, Order::Discrete(2));
        assert_eq!(e.rotations().len(), 2);
    }
}

#[test]
fn the_plain_boxes_have_the_groups_of_box_symmetries() {
    for (id, size) in [(16, [0.085, 0.085, 0.2]), (21, [0.05, 0.075, 0.065])] {
        let e = check_symmetric(id);
        assert_eq!(e.discrete.len(), box_symmetries(size).len(), "D4 has 7 turns, D2 3");
        assert!(e.continuous.is_empty());
    }
}

fn check_not_symmetric(ids: &[u32]) {
    for &id in ids {
        let o = catalog_object(id).unwrap();
        let e = estimate_symmetries(&o.mesh, &SearchOptions::default()).unwrap();
        assert!(!e.is_symmetric() && e.axes.is_empty(), "{}: {:?}", o.name, e.axes);
        assert_eq!(e.rotations().len(), 1, "the identity only");
    }
}

#[test]
fn labelled_cans_and_a_pitcher_with_a_handle_have_no_symmetry() {
    // Bodies of revolution broken by their texture (the cans) or by a handle and a spout (the pitcher).
    check_not_symmetric(&[1, 4, 6, 11]);
}

#[test]
fn printed_boxes_the_banana_the_scissors_and_the_bunny_have_no_symmetry() {
    // Boxes whose print breaks their D2 shape, and the nearest calls of the catalogue's shapes: the scissors'
    // flip about their long axis and the banana's half turn (see the survey).
    check_not_symmetric(&[2, 3, 7, 10, 17, 22]);
}

#[test]
fn the_estimate_is_the_same_bits_twice_and_agrees_on_the_gpu() {
    let banana = catalog_object(10).unwrap();
    let a = estimate_symmetries(&banana.mesh, &SearchOptions::default()).unwrap();
    assert_eq!(a, estimate_symmetries(&banana.mesh, &SearchOptions::default()).unwrap());
    let o = catalog_object(19).unwrap();
    let a = estimate_symmetries(&o.mesh, &SearchOptions::default()).unwrap();
    let b = estimate_symmetries(&o.mesh, &SearchOptions::default()).unwrap();
    assert_eq!(a, b);
    let Some(device) = common::device() else { return };
    let g = estimate_symmetries_on(&o.mesh, &SearchOptions::default(), Some(&device)).unwrap();
    assert_eq!((g.discrete.len(), g.continuous.len()), (a.discrete.len(), a.continuous.len()));
    for (x, y) in g.candidates.iter().zip(&a.candidates) {
        assert!((x.coarse_excess - y.coarse_excess).abs() < 1e-4, "{x:?} vs {y:?}");
        assert_eq!(x.passed, y.passed);
    }
    assert!(rotation_distance(&rotation(&g.discrete[0]), &rotation(&a.discrete[0])).to_degrees() < 0.05);
}

#[test]
fn bad_options_and_meshes_are_refused_with_one_line() {
    let o = catalog_object(21).unwrap();
    let d = SearchOptions::default();
    let cases: Vec<(SearchOptions, &str)> = vec![
        (SearchOptions { threshold: 0.0, ..d.clone() }, "threshold"),
        (SearchOptions { neighbours: 65, ..d.clone() }, "neighbours"),
        (SearchOptions { colour_weight: f32::NAN, ..d.clone() }, "colour weight"),
        (SearchOptions { extra_axes: vec![[0.0; 3]], ..d.clone() }, "extra axis"),
        (SearchOptions { fine: Stage { targets: 1 << 20, ..d.fine.clone() }, ..d.clone() }, "targets"),
        (SearchOptions { coarse: Stage { queries: 4, ..d.coarse.clone() }, ..d.clone() }, "queries"),
        (SearchOptions { merge_degrees: 90.0, ..d.clone() }, "merge"),
        (
            SearchOptions {
                extra_axes: (0..64).map(|i| [(0.1 * i as f64).cos(), (0.1 * i as f64).sin(), 0.5]).collect(),
                fine: Stage { queries: 4096, ..d.fine.clone() },
                ..d.clone()
            },
            "kNN's limit",
        ),
    ];
    for (opts, want) in cases {
        let e = estimate_symmetries(&o.mesh, &opts).unwrap_err().to_string();
        assert!(e.contains(want) && !e.contains('\n'), "{e}");
    }
    let flat = Mesh {
        vertices: vec![[0.0; 3], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]],
        colors: vec![[0; 3]; 3],
        faces: vec![[0, 1, 2]],
    };
    assert!(estimate_symmetries(&flat, &d).unwrap_err().to_string().contains("no area"));
}

fn percept(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_percept")).args(args).output().expect("the binary runs")
}

/// A BOP models/ directory of catalogue objects in millimetres, with models_info.json from the catalogue.
fn dataset(name: &str, ids: &[u32]) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("percept-symm-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("models")).unwrap();
    let mut infos = BTreeMap::new();
    for &id in ids {
        let o = catalog_object(id).unwrap();
        let mm = o.mesh.scaled(1000.0);
        write_ply(&dir.join(format!("models/obj_{id:06}.ply")), &mm).unwrap();
        let (lo, hi) = mm.bounds();
        let (disc, cont) = known(&o);
        let disc = disc
            .iter()
            .map(|m| {
                let mut m = *m;
                for k in [3, 7, 11] {
                    m[k] *= 1000.0;
                }
                m
            })
            .collect();
        infos.insert(
            id,
            ModelInfo {
                diameter: mm.diameter() as f64,
                min: lo.map(|x| x as f64),
                size: [0, 1, 2].map(|a| (hi[a] - lo[a]) as f64),
                symmetries_discrete: disc,
                symmetries_continuous: cont.iter().map(|a| (*a, [0.0; 3])).collect(),
            },
        );
    }
    bop::write_models_info(&dir.join("models/models_info.json"), &infos).unwrap();
    dir
}

fn bytes(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap()
}

#[test]
fn the_command_writes_the_estimate_beside_models_info_and_compares() {
    let dir = dataset("cli", &[13, 19, 4]);
    let info = dir.join("models/models_info.json");
    let before = bytes(&info);
    let out = percept(&["symmetries", "--data", dir.to_str().unwrap(), "--objects", "19,13,4"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(bytes(&info), before, "the dataset's models_info.json is left alone");
    let est = bop::read_models_info(&dir.join("models/models_info_estimated.json")).unwrap();
    assert_eq!(est.keys().copied().collect::<Vec<_>>(), vec![4, 13, 19]);
    assert_eq!(est[&13].symmetries_continuous.len(), 1);
    assert_eq!(est[&19].symmetries_discrete.len(), 1);
    assert!(est[&4].symmetries_discrete.is_empty() && est[&4].symmetries_continuous.is_empty());
    assert_eq!(est[&19].diameter, bop::read_models_info(&info).unwrap()[&19].diameter);
    assert_eq!(text.matches("match with models_info.json").count(), 3, "{text}");
    assert!(!text.contains("mismatch") && text.contains("continuous") && text.contains("order 2"), "{text}");
    // --out naming models_info.json replaces it (atomically): the user asked.
    let out =
        percept(&["symmetries", "--data", dir.to_str().unwrap(), "--objects", "19", "--out", info.to_str().unwrap()]);
    assert!(out.status.success());
    assert_eq!(bop::read_models_info(&info).unwrap().keys().copied().collect::<Vec<_>>(), vec![19]);
    for (args, want) in [
        (vec!["--objects", "99"], "object 99 has no model"),
        (vec!["--threshold", "2"], "threshold"),
        (vec!["--backend", "tpu"], "expected gpu or cpu"),
    ] {
        let mut a = vec!["symmetries", "--data", dir.to_str().unwrap()];
        a.extend(args);
        let out = percept(&a);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{err}");
        assert!(err.lines().count() == 1 && err.contains(want) && !err.contains("panicked"), "{err}");
    }
    std::fs::write(dir.join("models/obj_000005.ply"), b"ply\nformat ascii 1.0\n").unwrap();
    let out = percept(&["symmetries", "--data", dir.to_str().unwrap(), "--objects", "5"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.code() == Some(1) && err.contains("obj_000005.ply") && err.lines().count() == 1, "{err}");
    let out = percept(&["symmetries", "--data", dir.join("nowhere").to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("DATASET/models"));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The measurements behind the threshold: per catalogue object and order (2..8, 0 the generic angle), the
/// smallest excess ADD-S (diameters) over the initial axes after the coarse / fine stage ("-": screened
/// out). `cargo test --release --test symmetry_search -- --ignored --nocapture`.
#[test]
#[ignore]
fn survey_of_the_catalogue() {
    let opts = SearchOptions::default();
    for id in ALL_OBJECTS {
        let o = catalog_object(id).unwrap();
        let t = std::time::Instant::now();
        let e = estimate_symmetries(&o.mesh, &opts).unwrap();
        let mut line = format!("{id:2} {:18} {:4.1}s", o.name, t.elapsed().as_secs_f64());
        for n in [2u32, 3, 4, 5, 6, 7, 8, 0] {
            let c = e.candidates.iter().filter(|c| c.order == n);
            let coarse = c.clone().map(|c| c.coarse_excess).fold(f64::INFINITY, f64::min);
            let fine = c.filter_map(|c| c.fine.map(|f| f.excess)).fold(f64::INFINITY, f64::min);
            line += &format!(" {n}:{:.3}/{}", coarse, if fine.is_finite() { format!("{fine:.4}") } else { "-".into() });
        }
        println!("{line} floors {:.4} {:.4}", e.coarse_floor, e.fine_floor.unwrap_or(f64::NAN));
        println!(
            "     found {:?} discrete {} closed {}",
            e.axes.iter().map(|a| (a.axis.map(|x| (x * 1000.0).round() / 1000.0), a.order)).collect::<Vec<_>>(),
            e.discrete.len(),
            e.closed
        );
    }
}
