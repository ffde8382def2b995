//! PillarFlowNet end to end: the KITTI readers and writers, scene-flow ground
//! truth, the LiDAR simulator, augmentations, anchor assignment, the ICP
//! baseline and metrics, and a tiny training run whose loss falls.

mod common;

use percept::data::kitti::{self, Box7, Rigid};
use percept::data::lidar_sim::{self, SynthOptions};
use percept::graph::{CpuExecutor, GpuExecutor, Graph, Plan};
use percept::models::pillarflownet::curve::HeldOut;
use percept::models::pillarflownet::frames::{FramePair, PairSet};
use percept::models::pillarflownet::graph::{self as pgraph, Purpose};
use percept::models::pillarflownet::job::TrainJob;
use percept::models::pillarflownet::{Config, Mode, augment, eval, icp::Icp};
use percept::ops::anchors::{UNMATCHED, anchor_grid};
use percept::{DType, Tensor};
use std::path::PathBuf;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("percept-pfn-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn readers_name_the_file_and_line_of_bad_input() {
    assert!(kitti::parse_velodyne(&[0u8; 17]).unwrap_err().contains("16-byte records"));
    let mut nan = vec![0u8; 32];
    nan[16..20].copy_from_slice(&f32::NAN.to_le_bytes());
    assert!(kitti::parse_velodyne(&nan).unwrap_err().contains("point 1 is not finite"));
    assert_eq!(kitti::parse_velodyne(&[0u8; 32]).unwrap().len(), 2);
    let good = "0 1 Car 0 0 -1.5 0 0 0 0 1.5 1.6 3.9 0.5 1.6 20.0 -1.57";
    let e = kitti::parse_labels(&format!("{good}\n0 1 Car 0 0\n"), "label_02/0001.txt").unwrap_err().to_string();
    assert!(e.starts_with("label_02/0001.txt:2: 5 fields"), "{e}");
    let e = kitti::parse_labels(&good.replace("3.9", "x"), "l.txt").unwrap_err().to_string();
    assert!(e.contains("l.txt:1:") && e.contains("'x' is not a finite number"), "{e}");
    let e = kitti::parse_labels(&good.replace(" 1.5 1.6 3.9", " 1.5 1.6 0"), "l.txt").unwrap_err().to_string();
    assert!(e.contains("sizes must be positive"), "{e}");
    let e = kitti::parse_calib("P2: 1 2 3\n", "calib/0000.txt").unwrap_err().to_string();
    assert!(e.contains("no Tr_velo_cam"), "{e}");
    let e = kitti::parse_oxts("1 2 3\n", "oxts/0000.txt").unwrap_err().to_string();
    assert!(e.starts_with("oxts/0000.txt:1: 3 values"), "{e}");
}

#[test]
fn labels_calibration_and_poses_round_trip() {
    let calib = kitti::default_calib();
    let dir = tmp("roundtrip");
    kitti::write_calib(&dir.join("calib.txt"), &calib).unwrap();
    let back = kitti::read_calib(&dir.join("calib.txt")).unwrap();
    let b: Box7 = [12.3, -4.5, -0.9, 4.1, 1.7, 1.5, 0.7];
    let l = calib.box_to_label(&b, 3, 7, "Car", None);
    let parsed = kitti::parse_labels(&kitti::format_label(&l, true), "x").unwrap();
    let r = back.label_to_box(&parsed[0]);
    for k in 0..7 {
        assert!((r[k] - b[k]).abs() < 0.011, "{r:?} vs {b:?}");
    }
    assert_eq!((parsed[0].frame, parsed[0].track), (3, 7));
    // Poses through oxts (Mercator, IMU mount) and back: millimetres.
    let poses: Vec<Rigid> =
        (0..5).map(|i| Rigid::from_yaw(0.05 * i as f64, [12.0 * i as f64, 0.7 * i as f64, 1.73])).collect();
    let rel: Vec<Rigid> = poses.iter().map(|p| poses[0].inverse().compose(p)).collect();
    kitti::write_oxts(&dir.join("oxts.txt"), &kitti::oxts_from_poses(&rel, &calib, 49.0, 8.4)).unwrap();
    let got = kitti::poses_from_oxts(&kitti::read_oxts(&dir.join("oxts.txt")).unwrap(), &calib);
    for (a, b) in got.iter().zip(&rel) {
        for r in 0..3 {
            for c in 0..4 {
                assert!((a.0[r][c] - b.0[r][c]).abs() < 2e-3, "{a:?} vs {b:?}");
            }
        }
    }
}

#[test]
fn scene_flow_moves_static_points_by_the_ego_motion_and_box_points_with_their_box() {
    let pose0 = Rigid::IDENTITY;
    let pose1 = Rigid::from_yaw(0.0, [1.0, 0.0, 0.0]);
    // The car moves 2 m forward in the world: 1 m in the ego's frame.
    let b0 = (5, "Car".to_string(), [10.0, 0.0, -1.0, 4.0, 2.0, 2.0, 0.0]);
    let b1 = (5, "Car".to_string(), [11.0, 0.0, -1.0, 4.0, 2.0, 2.0, 0.0]);
    let pts = [[20.0, 5.0, -1.7, 0.1], [10.5, 0.2, -0.5, 0.4]];
    let (flow, dynamic) = kitti::scene_flow(&pts, &[b0], &[b1], &pose0, &pose1);
    assert_eq!(dynamic, vec![false, true]);
    for (got, want) in flow.iter().zip([[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]) {
        for k in 0..3 {
            assert!((got[k] - want[k]).abs() < 1e-5, "{flow:?}");
        }
    }
}

#[test]
fn the_simulator_is_deterministic_and_writes_what_the_readers_read() {
    let (a, b) = (tmp("sim-a"), tmp("sim-b"));
    let opt = SynthOptions { sequences: 1, frames: 3, seed: 5, first: 2 };
    let pa = lidar_sim::write_dataset(&a, opt, |_, _| {}).unwrap();
    let pb = lidar_sim::write_dataset(&b, opt, |_, _| {}).unwrap();
    assert_eq!(pa, pb);
    for f in ["velodyne/0002/000001.bin", "label_02/0002.txt", "oxts/0002.txt", "calib/0002.txt"] {
        assert_eq!(std::fs::read(a.join(f)).unwrap(), std::fs::read(b.join(f)).unwrap(), "{f}");
    }
    let per_sweep = pa / 3;
    assert!((90_000..180_000).contains(&per_sweep), "{per_sweep} returns per sweep");
    let set = PairSet::open(&a).unwrap();
    assert_eq!(set.pairs.len(), 2);
    let mut pair = set.load(0).unwrap();
    pair.crop();
    let (targets, _) = pair.vehicles();
    assert!(targets.len() >= 3, "{} vehicles to detect", targets.len());
    // The disk round trip agrees with the in-memory simulation (labels carry four decimals).
    let mut mem = FramePair::simulated(5, 2, 0);
    mem.crop();
    assert_eq!(mem.points0, pair.points0);
    // Points near a box face may change sides with the rounding; the rest agree to centimetres.
    let errs: Vec<f32> =
        mem.flow.iter().zip(&pair.flow).map(|(a, b)| (0..3).map(|k| (a[k] - b[k]).abs()).fold(0.0, f32::max)).collect();
    let off = errs.iter().filter(|e| **e > 0.05).count();
    assert!(errs.len() > 50_000 && off * 200 < errs.len(), "{off} of {} flows differ by more than 5 cm", errs.len());
    assert!(mem.dynamic.iter().filter(|d| **d).count() > 500);
}

#[test]
fn augmentations_transform_points_flow_and_boxes_together() {
    let mut pair = FramePair::simulated(3, 0, 0);
    let inside = |p: &FramePair| -> Vec<usize> { p.objects.iter().map(|o| p.points_in(&o.box0)).collect() };
    let before = inside(&pair);
    let speeds: Vec<f32> = pair.flow.iter().map(|f| (f[0] * f[0] + f[1] * f[1]).sqrt()).collect();
    augment::mirror(&mut pair);
    augment::rotate(&mut pair, 0.4);
    // Points stay inside their boxes (up to float rounding on a face).
    for (a, b) in inside(&pair).iter().zip(&before) {
        assert!(a.abs_diff(*b) <= 1 + b / 100, "{a} vs {b}");
    }
    for (f, s) in pair.flow.iter().zip(&speeds) {
        assert!(((f[0] * f[0] + f[1] * f[1]).sqrt() - s).abs() < 1e-4);
    }
    // Pasting: the new objects' points are dynamic and lie in their boxes.
    let set_objects = pair.objects.len();
    let donor = FramePair::simulated(3, 1, 0);
    let dir = tmp("paste");
    lidar_sim::write_dataset(&dir, SynthOptions { sequences: 1, frames: 2, seed: 3, first: 1 }, |_, _| {}).unwrap();
    let db = augment::database(&PairSet::open(&dir).unwrap(), 1, 50).unwrap();
    assert!(!db.is_empty() && donor.objects.len() > 3);
    let mut d = percept::data::fusion::Draws::new(1, 2, 3);
    augment::paste(&mut pair, &db, &mut d);
    assert!(pair.objects.len() > set_objects, "something was pasted");
    for o in &pair.objects[set_objects..] {
        let idx: Vec<usize> = (0..pair.points0.len())
            .filter(|&i| kitti::inside_box(&o.box0, [pair.points0[i][0], pair.points0[i][1], pair.points0[i][2]]))
            .collect();
        assert!(!idx.is_empty() && idx.iter().all(|&i| pair.dynamic[i]));
        assert!(percept::models::pillarflownet::in_range(&o.box0));
    }
    assert_eq!(pair.points0.len(), pair.flow.len());
    assert_eq!(pair.points0.len(), pair.dynamic.len());
}

#[test]
fn the_ego_shift_moves_sweep_one_and_every_flow_alike() {
    let mut pair = FramePair::simulated(3, 0, 0);
    pair.crop();
    let before = pair.clone();
    // Where each flow lands, against the nearest point of sweep 1 (a few, for speed).
    let landing_gap = |p: &FramePair| -> Vec<f32> {
        (0..p.points0.len())
            .step_by(997)
            .map(|i| {
                let t = [p.points0[i][0] + p.flow[i][0], p.points0[i][1] + p.flow[i][1]];
                p.points1.iter().map(|q| (q[0] - t[0]).hypot(q[1] - t[1])).fold(f32::INFINITY, f32::min)
            })
            .collect()
    };
    let gaps = landing_gap(&pair);
    augment::shift_ego(&mut pair, 0.7, -0.2, 0.01);
    // A rigid motion of sweep 1 and of the flows' ends keeps every landing gap.
    for (a, b) in landing_gap(&pair).iter().zip(&gaps) {
        assert!((a - b).abs() < 1e-3, "{a} vs {b}");
    }
    // Sweep 0, its boxes and the dynamic flags stay; frame-1 boxes keep their points.
    assert_eq!(pair.points0, before.points0);
    assert_eq!(pair.dynamic, before.dynamic);
    for (o, b) in pair.objects.iter().zip(&before.objects) {
        assert_eq!(o.box0, b.box0);
        if let (Some(new), Some(old)) = (o.box1, b.box1) {
            let count = |bx: &[f32; 7], pts: &[[f32; 4]]| {
                pts.iter().filter(|p| kitti::inside_box(bx, [p[0], p[1], p[2]])).count()
            };
            assert!(count(&new, &pair.points1).abs_diff(count(&old, &before.points1)) <= 1);
        }
    }
    // A pure shift adds itself to every flow (the sign: sweep 1 moves by +dx).
    let mut plain = before.clone();
    augment::shift_ego(&mut plain, 0.5, 0.0, 0.0);
    for (f, g) in plain.flow.iter().zip(&before.flow) {
        // (Up to the rounding of p0 + f - p0 at ranges of tens of metres.)
        assert!((f[0] - g[0] - 0.5).abs() < 1e-4 && (f[1] - g[1]).abs() < 1e-4 && f[2] == g[2]);
    }
}

#[test]
fn box_coding_is_seconds_residual_code_and_inverts() {
    // An anchor and a box 1 m ahead, 0.4 m up, 10% longer, turned by 0.3 rad.
    let anchor = [10.0f32, 2.0, -1.0, 3.9, 1.6, 1.56, 0.0];
    let b = [11.0f32, 2.0, -0.6, 4.29, 1.6, 1.56, 0.3];
    let mut g = Graph::new();
    let a = g.input("a", DType::F32, [1, 7]).unwrap();
    let x = g.input("b", DType::F32, [1, 7]).unwrap();
    let code = g.box_encode(a, x).unwrap();
    let back = g.box_decode(a, code).unwrap();
    let delta = g.box_residual_delta(code, x).unwrap();
    for (n, v) in [("code", code), ("back", back), ("delta", delta)] {
        g.output(n, v).unwrap();
    }
    let plan = Plan::new(&g).unwrap();
    let (ta, tb) = (Tensor::from_f32([1, 7], anchor.to_vec()).unwrap(), Tensor::from_f32([1, 7], b.to_vec()).unwrap());
    let feed = [("a", &ta), ("b", &tb)];
    let mut runs = vec![CpuExecutor::new(&plan).run(&feed).unwrap()];
    if let Some(dev) = common::device() {
        runs.push(GpuExecutor::new(dev, &plan).unwrap().run(&feed).unwrap());
    }
    let diag = (3.9f32 * 3.9 + 1.6 * 1.6).sqrt();
    for out in runs {
        let c = out.get("code").unwrap().as_f32().unwrap();
        let want = [1.0 / diag, 0.0, 0.4 / 1.56, 1.1f32.ln(), 0.0, 0.0, 0.3];
        for k in 0..7 {
            assert!((c[k] - want[k]).abs() < 1e-6, "code {c:?} vs {want:?}");
        }
        let r = out.get("back").unwrap().as_f32().unwrap();
        for k in 0..7 {
            assert!((r[k] - b[k]).abs() < 1e-5, "decode(encode(b)) = {r:?}");
        }
        // The angle column of the residual difference is a sine: sin(0.3 - 0.3) = 0 for the code's own angle.
        let d = out.get("delta").unwrap().as_f32().unwrap();
        assert!((d[6] - (0.3f32 - 0.3).sin()).abs() < 1e-7 && (d[0] - (c[0] - b[0])).abs() < 1e-6);
    }
}

/// Runs anchor_targets on the CPU reference and, when there is an adapter, on the GPU.
fn assign(anchors: &Tensor, gt: &Tensor) -> Vec<Vec<Tensor>> {
    let mut g = Graph::new();
    let a = g.input("a", DType::F32, anchors.shape().clone()).unwrap();
    let b = g.input("g", DType::F32, gt.shape().clone()).unwrap();
    let (l, w, t, m) = g.anchor_targets(a, b, 0.6, 0.45).unwrap();
    for (n, v) in [("labels", l), ("weights", w), ("targets", t), ("matched", m)] {
        g.output(n, v).unwrap();
    }
    let plan = Plan::new(&g).unwrap();
    let feed = [("a", anchors), ("g", gt)];
    let mut runs = vec![CpuExecutor::new(&plan).run(&feed).unwrap().into_tensors()];
    if let Some(dev) = common::device() {
        runs.push(GpuExecutor::new(dev, &plan).unwrap().run(&feed).unwrap().into_tensors());
    }
    runs
}

#[test]
fn anchor_assignment_follows_the_pinned_rules() {
    // Five anchors 1 m apart along x (yaw 0) and one at 90°.
    let anchors = anchor_grid([0.0, -0.5], [1.0, 1.0], 5, 1, [3.9, 1.6, 1.56], -1.0, &[0.0]).unwrap();
    let mut rows = anchors.as_f32().unwrap().to_vec();
    rows.extend([20.0, 0.0, -1.0, 3.9, 1.6, 1.56, std::f32::consts::FRAC_PI_2]);
    let anchors = Tensor::from_f32([6, 7], rows).unwrap();
    // A box on anchor 0 (IoU 1); a box at 90° 1.2 m along its length from
    // anchor 5 (IoU 2.7 / 5.1 = 0.53 < 0.6: positive only as that box's best
    // anchor); and a zero padding row, which matches nothing.
    let gt = Tensor::from_f32(
        [3, 7],
        vec![
            0.5,
            0.0,
            -1.0,
            3.9,
            1.6,
            1.56,
            0.0,
            20.0,
            1.2,
            -1.0,
            3.9,
            1.6,
            1.56,
            std::f32::consts::FRAC_PI_2,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
        ],
    )
    .unwrap();
    for out in assign(&anchors, &gt) {
        let (labels, weights, targets, matched) =
            (out[0].as_f32().unwrap(), out[1].as_f32().unwrap(), out[2].as_f32().unwrap(), out[3].as_u32().unwrap());
        // IoU of a 3.9 m box shifted by 1 m: 2.9 / 4.9 = 0.59 (ignored); by 2 m: 0.32 (negative).
        assert_eq!(labels, &[1.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
        assert_eq!(weights, &[1.0, 0.0, 1.0, 1.0, 1.0, 1.0]);
        assert_eq!(matched, &[0, UNMATCHED, UNMATCHED, UNMATCHED, UNMATCHED, 1]);
        assert!(targets[..7].iter().all(|v| v.abs() < 1e-6), "a box on its anchor has a zero code");
        let diag = (3.9f32 * 3.9 + 1.6 * 1.6).sqrt();
        assert!((targets[5 * 7 + 1] - 1.2 / diag).abs() < 1e-6);
        assert!(targets[7..5 * 7].iter().all(|v| *v == 0.0));
    }
}

/// anchor_iou skips the pairs whose bounding circles are apart: a box that
/// overlaps its only nearby anchor by a corner sliver (1 cm x 1 cm) still
/// gets that anchor as its forced positive, on the CPU reference and the GPU.
#[test]
fn a_corner_sliver_still_makes_the_box_s_best_anchor_positive() {
    let anchors = anchor_grid([-0.5, -0.5], [1.0, 1.0], 1, 1, [3.9, 1.6, 1.56], -1.0, &[0.0]).unwrap();
    let mut rows = anchors.as_f32().unwrap().to_vec();
    rows.extend([30.0, 0.0, -1.0, 3.9, 1.6, 1.56, 0.0]);
    let anchors = Tensor::from_f32([2, 7], rows).unwrap();
    // Corner (1.95, 0.8) of anchor 0 meets corner (1.94, 0.79) of the box; a second box far from both.
    let gt =
        Tensor::from_f32([2, 7], vec![3.89, 1.59, -1.0, 3.9, 1.6, 1.56, 0.0, 60.0, 20.0, -1.0, 3.9, 1.6, 1.56, 0.0])
            .unwrap();
    for out in assign(&anchors, &gt) {
        let (labels, matched) = (out[0].as_f32().unwrap(), out[3].as_u32().unwrap());
        assert_eq!(labels, &[1.0, 0.0], "the sliver's anchor is its box's best, the far box matches nothing");
        assert_eq!(matched, &[0, UNMATCHED]);
    }
}

#[test]
fn icp_recovers_the_ego_motion_of_a_static_scene() {
    let Some(dev) = common::device() else { return };
    let mut pair = FramePair::simulated(11, 4, 0);
    pair.crop();
    let mut icp = Icp::new(Some(&dev)).unwrap();
    let flow = icp.flow(&pair.points0, &pair.points1).unwrap();
    let mut m = percept::metrics::scene_flow::FlowMetrics::default();
    m.add_frame(&flow, &pair.flow, &pair.dynamic);
    let mut zero = percept::metrics::scene_flow::FlowMetrics::default();
    zero.add_frame(&vec![[0.0; 3]; flow.len()], &pair.flow, &pair.dynamic);
    assert!(m.stat.aee() < 0.08, "ICP static AEE {} m", m.stat.aee());
    assert!(zero.stat.aee() > 2.0 * m.stat.aee(), "zero flow {} vs ICP {}", zero.stat.aee(), m.stat.aee());
}

fn small_dataset(name: &str, sequences: usize, frames: usize) -> PathBuf {
    let dir = tmp(name);
    lidar_sim::write_dataset(&dir, SynthOptions { sequences, frames, seed: 21, first: 0 }, |_, _| {}).unwrap();
    dir
}

fn train(data: &std::path::Path, epochs: usize, out: &str) -> Vec<f32> {
    train_with(data, epochs, out, Config::new("tiny", Mode::MultiTask).unwrap(), None, None)
}

fn train_with(
    data: &std::path::Path,
    epochs: usize,
    out: &str,
    cfg: Config,
    metrics: Option<PathBuf>,
    held_out: Option<HeldOut>,
) -> Vec<f32> {
    let dev = common::device();
    let built = pgraph::build(&cfg, Purpose::Train).unwrap();
    let plan = Plan::new(&built.graph).unwrap();
    let job = TrainJob {
        cfg,
        data: data.to_path_buf(),
        epochs,
        lr: 1e-3,
        augment: false,
        ego_shift: 0.0,
        limit: None,
        out: data.join(out),
        metrics,
        resume: None,
        progress: false,
        held_out,
    };
    match dev {
        Some(d) => job.run(&mut GpuExecutor::new(d, &plan).unwrap(), |_| {}).unwrap().losses,
        None => Vec::new(),
    }
}

#[test]
fn tiny_training_lowers_the_loss_and_repeats_bit_for_bit() {
    if common::device().is_none() {
        return;
    }
    let data = small_dataset("train", 1, 3);
    let losses = train(&data, 10, "a.safetensors");
    assert_eq!(losses.len(), 20);
    let first: f32 = losses[..4].iter().sum::<f32>() / 4.0;
    let last: f32 = losses[16..].iter().sum::<f32>() / 4.0;
    assert!(last < 0.7 * first, "loss {first} -> {last}: {losses:?}");
    let again = train(&data, 2, "b.safetensors");
    assert_eq!(again, losses[..4].to_vec(), "same seed, same data: same bits");
    // The checkpoint evaluates (baselines beside), deterministically.
    let w = vec![data.join("a.safetensors")];
    let dev = common::device();
    let set = PairSet::open(&data).unwrap();
    let r1 = eval::evaluate(&w, &set, Some(1), true, dev.as_ref(), |_, _| {}).unwrap().json();
    let r2 = eval::evaluate(&w, &set, Some(1), true, dev.as_ref(), |_, _| {}).unwrap().json();
    assert_eq!(r1, r2);
    assert_eq!(r1["methods"].as_array().unwrap().len(), 3);
}

#[test]
fn the_global_context_branch_is_recorded_and_old_checkpoints_are_without_it() {
    let mut cfg = Config::new("tiny", Mode::MultiTask).unwrap();
    let plain = pgraph::build(&cfg, Purpose::Infer).unwrap().parameters;
    cfg.global_context = true;
    let with = pgraph::build(&cfg, Purpose::Infer).unwrap().parameters;
    // Two linear layers from block 3's 64 channels to the flow head's 16: 64 x 16 + 16 + 16 x 16 + 16.
    assert_eq!(with - plain, 64 * 16 + 16 + 16 * 16 + 16);
    let path = std::path::Path::new("x.safetensors");
    let mut meta: std::collections::BTreeMap<String, String> = cfg.metadata().into_iter().collect();
    assert_eq!(Config::from_metadata(&meta, path).unwrap(), cfg);
    assert_eq!(cfg.label(), "tiny+GC");
    meta.remove("global_context");
    assert!(!Config::from_metadata(&meta, path).unwrap().global_context, "a checkpoint from before the branch");
    meta.insert("global_context".into(), "yes".into());
    let e = Config::from_metadata(&meta, path).unwrap_err().to_string();
    assert!(e.contains("x.safetensors") && e.contains("'yes'"), "{e}");
}

#[test]
fn the_held_out_curve_logs_what_eval_says_of_the_weights() {
    let Some(dev) = common::device() else { return };
    let data = small_dataset("curve", 1, 3);
    let log = data.join("run.metrics.jsonl");
    let mut cfg = Config::new("tiny", Mode::MultiTask).unwrap();
    cfg.global_context = true;
    let held = HeldOut { every_epochs: 1, data: data.clone(), pairs: 1, device: Some(dev.clone()) };
    let losses = train_with(&data, 2, "gc.safetensors", cfg, Some(log.clone()), Some(held));
    assert_eq!(losses.len(), 4);
    let curve = percept::train::curves::read_curve(&log, "eval_aee_static").unwrap();
    assert_eq!(curve.iter().map(|p| p.0).collect::<Vec<_>>(), vec![2.0, 4.0], "after each epoch of 2 pairs");
    let set = PairSet::open(&data).unwrap();
    let w = vec![data.join("gc.safetensors")];
    let report = eval::evaluate(&w, &set, Some(1), true, Some(&dev), |_, _| {}).unwrap().json();
    let methods = report["methods"].as_array().unwrap();
    assert!(methods[2]["method"].as_str().unwrap().contains("tiny+GC"), "{}", methods[2]["method"]);
    assert_eq!(curve[1].1, methods[2]["flow"]["static"]["aee"].as_f64().unwrap(), "the last point is eval's number");
    let icp = percept::train::curves::read_curve(&log, "eval_icp_aee_static").unwrap();
    assert_eq!(icp[1].1, methods[1]["flow"]["static"]["aee"].as_f64().unwrap(), "ICP on the same pair");
    assert!(percept::train::curves::read_curve(&log, "eval_ap_bev_0.5").is_ok());
    let ego = percept::train::curves::read_curve(&log, "eval_ego_error").unwrap();
    assert_eq!(ego[1].1, methods[2]["ego_readout"]["ego_error"].as_f64().unwrap(), "the ego-motion readout too");
}
