//! MV6D: the sample's targets, the pose stage on perfect votes, late fusion,
//! the focal loss, training steps of a shrunken config, deterministic
//! inference (the CLI round trip is in tests/cli.rs).

mod common;

use glam::Vec3;
use percept::data::rgbd_scene::Preset;
use percept::data::ycb_objects::FIXCAM_OBJECTS;
use percept::graph::{AnyExecutor, Executor, Graph};
use percept::models::mv6d::eval::{distances, late_fusion};
use percept::models::mv6d::graph::{self, Purpose};
use percept::models::mv6d::pose::{PointVotes, PoseStage};
use percept::models::mv6d::sample::{build_sample, inputs, synthetic_scene};
use percept::models::mv6d::{Config, KEYPOINTS};
use percept::{DType, Plan, Tensor};

/// The tiny config shrunk so that a training step takes a moment.
fn small_config() -> Config {
    let mut cfg = Config::new("tiny", FIXCAM_OBJECTS.to_vec()).unwrap();
    cfg.width = 80;
    cfg.height = 60;
    cfg.points_per_view = 256;
    cfg.sa = vec![(64, vec![(0.03, 8), (0.08, 8)], vec![16]), (16, vec![(0.1, 8)], vec![32])];
    cfg.fp = vec![vec![32], vec![32]];
    cfg.branch = 16;
    cfg.cnn = vec![16, 32];
    cfg.cnn_blocks = vec![1, 1];
    cfg.fusion_point = 16;
    cfg.fusion_global = 32;
    cfg.head = vec![32];
    cfg
}

fn perfect_votes(s: &percept::models::mv6d::sample::Sample) -> PointVotes {
    PointVotes {
        xyz: s.xyz.clone(),
        kp_offsets: s.kp_target.clone(),
        ctr_offsets: s.ctr_target.clone(),
        class: s.label.clone(),
    }
}

#[test]
fn targets_point_from_every_object_point_to_its_keypoints() {
    let cfg = Config::new("tiny", FIXCAM_OBJECTS.to_vec()).unwrap();
    let (scene, models) = synthetic_scene(Preset::FixCam, 3, 0, cfg.width, cfg.height).unwrap();
    let s = build_sample(&cfg, &scene, &[1, 2, 0], &models, 4, false).unwrap();
    let n = 3 * cfg.points_per_view;
    assert_eq!((s.xyz.len(), s.label.len(), s.kp_target.len(), s.pixel.len()), (n * 3, n, n * KEYPOINTS * 3, n));
    let objects = s.label.iter().filter(|&&l| l > 0).count();
    assert!(objects > n / 10, "only {objects} of {n} points on objects");
    // Every object point's centre vote is the same point: its object's centre in the reference frame.
    for (i, &l) in s.label.iter().enumerate() {
        if l == 0 {
            assert!(s.kp_target[i * 24..i * 24 + 24].iter().all(|&x| x == 0.0));
            continue;
        }
        let obj = cfg.objects[l as usize - 1];
        let (_, pose) = s.gt.iter().find(|(id, _)| *id == obj).expect("labelled objects are in the ground truth");
        let p = Vec3::from_slice(&s.xyz[i * 3..i * 3 + 3]);
        let c = p + Vec3::from_slice(&s.ctr_target[i * 3..i * 3 + 3]);
        assert!(c.distance(pose.t) < 1e-4, "point {i}: centre vote {c} vs {}", pose.t);
        // A labelled point lies near its model (within the model's diameter of the centre).
        assert!(
            p.distance(pose.t) < models[&obj].diameter,
            "point {i} is {} from its object's centre",
            p.distance(pose.t)
        );
    }
    // Same draw, same sample; another draw, other points.
    let again = build_sample(&cfg, &scene, &[1, 2, 0], &models, 4, false).unwrap();
    assert_eq!(again.xyz, s.xyz);
    assert_ne!(build_sample(&cfg, &scene, &[1, 2, 0], &models, 5, false).unwrap().xyz, s.xyz);
    let e = build_sample(&cfg, &scene, &[0, 3], &models, 4, false).unwrap_err().to_string();
    assert!(e.contains("has no view 3"), "{e}");
}

#[test]
fn the_pose_stage_recovers_every_pose_from_perfect_votes_and_late_fusion_keeps_them() {
    let cfg = Config::new("tiny", FIXCAM_OBJECTS.to_vec()).unwrap();
    let (scene, models) = synthetic_scene(Preset::FixCam, 11, 0, cfg.width, cfg.height).unwrap();
    let s = build_sample(&cfg, &scene, &[0, 1, 2], &models, 1, false).unwrap();
    let mut stage = PoseStage::new(common::device());
    let est = stage.run(&perfect_votes(&s), &cfg.objects, &models).unwrap();
    assert!(est.len() >= 8, "{} objects with poses", est.len());
    for e in &est {
        let (_, truth) = s.gt.iter().find(|(id, _)| *id == e.obj_id).unwrap();
        let (add, _) = distances(&models[&e.obj_id], &e.pose, truth).unwrap();
        assert!(add < 1e-3, "object {}: ADD {add} m from perfect votes", e.obj_id);
        assert!(e.score > 0.5 && e.score <= 1.0);
    }
    // Late fusion of perfect single-view estimates: the reference camera's poses again.
    let mut per_view = Vec::new();
    for v in 0..3 {
        let sv = build_sample(&cfg, &scene, &[v], &models, 1, false).unwrap();
        per_view.push((v, stage.run(&perfect_votes(&sv), &cfg.objects, &models).unwrap()));
    }
    let fused = late_fusion(&scene, &per_view, &models);
    let mut checked = 0;
    for e in &fused {
        if let Some((_, truth)) = s.gt.iter().find(|(id, _)| *id == e.obj_id) {
            let (add, _) = distances(&models[&e.obj_id], &e.pose, truth).unwrap();
            assert!(add < 2e-3, "object {}: late fusion ADD {add} m", e.obj_id);
            checked += 1;
        }
    }
    assert!(checked >= est.len().min(8));
}

#[test]
fn softmax_focal_loss_matches_its_formula() {
    let mut g = Graph::new();
    let x = g.input("x", DType::F32, [2, 3]).unwrap();
    let y = g.input("y", DType::U32, [2]).unwrap();
    let l = g.softmax_focal_loss(x, y, 2.0).unwrap();
    g.output("l", l).unwrap();
    let logits = [0.5f32, -1.0, 2.0, 0.0, 0.0, 0.0];
    let labels = [2u32, 0];
    let mut want = 0.0f64;
    for r in 0..2 {
        let row = &logits[r * 3..r * 3 + 3];
        let z: f64 = row.iter().map(|&v| (v as f64).exp()).sum();
        let p = (row[labels[r] as usize] as f64).exp() / z;
        want += -(1.0 - p).powi(2) * p.ln();
    }
    want /= 2.0;
    let plan = Plan::new(&g).unwrap();
    let (xt, yt) =
        (Tensor::from_f32([2, 3], logits.to_vec()).unwrap(), Tensor::from_u32([2], labels.to_vec()).unwrap());
    for dev in [None, common::device()] {
        let mut exe = AnyExecutor::new(dev.as_ref(), &plan).unwrap();
        let got = exe.run(&[("x", &xt), ("y", &yt)]).unwrap().get("l").unwrap().as_f32().unwrap()[0];
        assert!((got as f64 - want).abs() < 1e-5, "{got} vs {want}");
    }
}

#[test]
fn training_steps_of_a_small_config_lower_the_loss() {
    let cfg = small_config();
    let (scene, models) = synthetic_scene(Preset::FixCam, 2, 0, cfg.width, cfg.height).unwrap();
    let s = build_sample(&cfg, &scene, &[0, 1], &models, 1, false).unwrap();
    let built = graph::build(&cfg, 2, Purpose::Train).unwrap();
    let plan = Plan::new(&built.graph).unwrap();
    let dev = common::device();
    let mut exe = AnyExecutor::new(dev.as_ref(), &plan).unwrap();
    percept::train::trainer::set_values(&mut exe, &built.init).unwrap();
    let mut feed_t = inputs(&cfg, &s, true).unwrap();
    feed_t.push((percept::train::optimizer::LR_INPUT.to_string(), Tensor::from_f32([1], vec![3e-3]).unwrap()));
    let feed: Vec<(&str, &Tensor)> = feed_t.iter().map(|(k, t)| (k.as_str(), t)).collect();
    let mut losses = Vec::new();
    for _ in 0..8 {
        losses.push(exe.run(&feed).unwrap().get("loss").unwrap().as_f32().unwrap()[0]);
    }
    assert!(losses.iter().all(|l| l.is_finite()), "{losses:?}");
    assert!(losses[7] < 0.8 * losses[0], "eight steps on one sample: {losses:?}");
}

#[test]
fn inference_is_deterministic_and_poses_land_in_the_reference_frame() {
    let cfg = small_config();
    let (scene, models) = synthetic_scene(Preset::FixCam, 5, 0, cfg.width, cfg.height).unwrap();
    let built = graph::build(&cfg, 3, Purpose::Infer).unwrap();
    let plan = Plan::new(&built.graph).unwrap();
    let dev = common::device();
    let run = || {
        let mut exe = AnyExecutor::new(dev.as_ref(), &plan).unwrap();
        percept::train::trainer::set_values(&mut exe, &built.init).unwrap();
        let s = build_sample(&cfg, &scene, &[2, 0, 1], &models, 9, false).unwrap();
        let feed_t = inputs(&cfg, &s, false).unwrap();
        let feed: Vec<(&str, &Tensor)> = feed_t.iter().map(|(k, t)| (k.as_str(), t)).collect();
        let out = exe.run(&feed).unwrap();
        (
            out.get("kp_offsets").unwrap().as_f32().unwrap().to_vec(),
            out.get("class").unwrap().as_u32().unwrap().to_vec(),
        )
    };
    let (a, b) = (run(), run());
    assert!(
        a.0.iter().zip(&b.0).all(|(x, y)| x.to_bits() == y.to_bits()) && a.1 == b.1,
        "same inputs and weights, same bits"
    );
    assert_eq!(a.0.len(), 3 * cfg.points_per_view * KEYPOINTS * 3);
    assert!(a.1.iter().all(|&c| (c as usize) < cfg.classes()));
}

#[test]
fn image_sizes_the_visual_branch_cannot_halve_are_refused() {
    let mut cfg = small_config();
    cfg.width = 78;
    let e = graph::build(&cfg, 1, Purpose::Infer).err().unwrap().to_string();
    assert!(e.contains("multiples of 4"), "{e}");
}

#[test]
fn the_paper_config_builds_with_table_b1s_sizes() {
    let cfg = Config::new("paper", (1..=21).collect()).unwrap();
    let built = graph::build(&cfg, 3, Purpose::Infer).unwrap();
    // DenseFusion's 1792 channels per point: 256 (point + pixel) + 512 (point-wise) + 1024 (global).
    let n = 3 * cfg.points_per_view;
    let widest_per_point = built
        .graph
        .values()
        .iter()
        .filter(|v| v.info.shape.rank() == 4 && v.info.shape.dims()[2] == n)
        .map(|v| v.info.shape.dims()[1])
        .max()
        .unwrap();
    assert_eq!(widest_per_point, 1792);
    // PSPNet's pyramid: the 512-channel map and its four bins (1, 2, 3, 6), concatenated.
    assert!(
        built.graph.values().iter().any(|v| v.info.shape.dims() == [3, 2560, 30, 40]),
        "the pyramid pooling module's concat"
    );
    println!("mv6d paper: {} parameters (the dissertation: 39.2 M)", built.parameters);
    assert!(built.parameters > 20_000_000 && built.parameters < 60_000_000, "{}", built.parameters);
}

#[test]
fn views_without_camera_poses_serve_single_view_samples_only() {
    let cfg = small_config();
    let (mut scene, models) = synthetic_scene(Preset::FixCam, 6, 0, cfg.width, cfg.height).unwrap();
    scene.views[1].known_pose = false;
    assert!(build_sample(&cfg, &scene, &[1], &models, 1, false).is_ok());
    let e = build_sample(&cfg, &scene, &[0, 1], &models, 1, false).unwrap_err().to_string();
    assert!(e.contains("view 1 has no camera pose") && e.contains("cam_R_w2c"), "{e}");
}

/// A batch of scenes (`build_batched`, fewer-view steps hold more scenes) is
/// the scenes one by one: in inference every layer but training's batch norm
/// is per scene, so the outputs are each scene's own.
#[test]
fn a_batch_of_scenes_infers_each_scene_as_alone() {
    use percept::models::mv6d::sample::batch_inputs;
    let cfg = small_config();
    let (scene, models) = synthetic_scene(Preset::FixCam, 8, 0, cfg.width, cfg.height).unwrap();
    let (other, _) = synthetic_scene(Preset::FixCam, 8, 1, cfg.width, cfg.height).unwrap();
    let samples = [
        build_sample(&cfg, &scene, &[1, 2], &models, 3, false).unwrap(),
        build_sample(&cfg, &other, &[0, 1], &models, 4, false).unwrap(),
    ];
    let init = graph::build(&cfg, 2, Purpose::Infer).unwrap().init;
    for dev in [None, common::device()] {
        let run = |batch: usize, feed_t: Vec<(String, Tensor)>| {
            let built = graph::build_batched(&cfg, batch, 2, Purpose::Infer).unwrap();
            let mut exe = AnyExecutor::new(dev.as_ref(), &Plan::new(&built.graph).unwrap()).unwrap();
            percept::train::trainer::set_values(&mut exe, &init).unwrap();
            let feed: Vec<(&str, &Tensor)> = feed_t.iter().map(|(k, t)| (k.as_str(), t)).collect();
            let out = exe.run(&feed).unwrap();
            (
                out.get("kp_offsets").unwrap().as_f32().unwrap().to_vec(),
                out.get("class").unwrap().as_u32().unwrap().to_vec(),
            )
        };
        let (kp, class) = run(2, batch_inputs(&cfg, &[&samples[0], &samples[1]], false).unwrap());
        let mut alone = (Vec::new(), Vec::new());
        for s in &samples {
            let (k, c) = run(1, inputs(&cfg, s, false).unwrap());
            alone.0.extend(k);
            alone.1.extend(c);
        }
        let worst = kp.iter().zip(&alone.0).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        assert!(worst <= 1e-5, "{}: batch vs alone differ by {worst}", if dev.is_some() { "gpu" } else { "cpu" });
        assert_eq!(class, alone.1);
    }
    let e = batch_inputs(&cfg, &[&samples[0], &build_sample(&cfg, &scene, &[0], &models, 3, false).unwrap()], false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("mixes samples of 2 and 1 views"), "{e}");
}

/// The variable-view sampler deals each epoch's shuffled scenes out: every
/// count gets the same number of steps, fewer views more scenes per step,
/// no scene twice in an epoch.
#[test]
fn the_view_count_sampler_balances_counts_and_deals_every_scene_once() {
    use percept::models::mv6d::job::{SampleStream, scenes_per_step};
    assert_eq!(scenes_per_step(&[1, 2, 3, 4]), vec![4, 2, 1, 1]);
    assert_eq!(scenes_per_step(&[3]), vec![1]);
    let cfg = small_config();
    let scenes: Vec<_> =
        (0..19).map(|i| synthetic_scene(Preset::MovingCam, 9, i, cfg.width, cfg.height).unwrap().0).collect();
    let models = synthetic_scene(Preset::MovingCam, 9, 0, cfg.width, cfg.height).unwrap().1;
    let stream = SampleStream::new(&cfg, scenes, models, &[1, 2, 3, 4], false).unwrap();
    use percept::train::DataSource;
    // 19 scenes, 8 per round of four steps: 2 rounds, 3 scenes wait for the next epoch.
    assert_eq!(stream.batches(), 8);
    for epoch in 0..3 {
        let mut seen = std::collections::BTreeSet::new();
        let mut per_count = [0usize; 4];
        for i in 0..stream.batches() {
            let (count, picks) = stream.pick(epoch, i);
            per_count[count] += 1;
            assert_eq!(picks.len(), [4, 2, 1, 1][count]);
            for (_, si, views) in picks {
                assert!(seen.insert(si), "epoch {epoch}: scene {si} twice");
                assert_eq!(views.len(), count + 1);
            }
        }
        assert_eq!(per_count, [2, 2, 2, 2]);
        assert_eq!(seen.len(), 16);
    }
    let inputs = stream.batch(0, 0).unwrap();
    let xyz = &inputs.iter().find(|(n, _)| n == "xyz").unwrap().1;
    assert_eq!(xyz.shape().dims()[1] * xyz.shape().dims()[0] % cfg.points_per_view, 0);
}
