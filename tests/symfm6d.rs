//! SyMFM6D: the sample's symmetric targets and XYZ maps, the objective
//! without symmetries against the plain keypoint loss, training steps of a
//! shrunken config, deterministic inference on CPU and GPU, the paper
//! config's size (the CLI round trip is in tests/cli.rs).

mod common;

use glam::Vec3;
use percept::data::rgbd_scene::Preset;
use percept::data::ycb_objects::ALL_OBJECTS;
use percept::graph::{AnyExecutor, Executor};
use percept::models::mv6d::sample::synthetic_scene;
use percept::models::symfm6d::graph::{self, INSTANCES_PER_SCENE, Purpose};
use percept::models::symfm6d::sample::{batch_inputs, build_sample, slots_for};
use percept::models::symfm6d::{CnnStage, Config, KEYPOINTS};
use percept::{Plan, Tensor};

/// The tiny config shrunk so that a training step takes a moment.
fn small_config() -> Config {
    let mut cfg = Config::new("tiny", ALL_OBJECTS.collect()).unwrap();
    cfg.width = 80;
    cfg.height = 64;
    cfg.points_per_view = 256;
    cfg.encoder = vec![8, 16, 16, 16];
    cfg.decoder = vec![16, 16, 16];
    cfg.c_p = 16;
    cfg.stem = [8, 16];
    cfg.cnn_down = vec![
        CnnStage::Res { stride: 4, layers: vec![(16, 1)] },
        CnnStage::Res { stride: 8, layers: vec![(16, 1)] },
        CnnStage::Res { stride: 8, layers: vec![(16, 1)] },
        CnnStage::Res { stride: 8, layers: vec![(16, 1)] },
    ];
    cfg.cnn_up = vec![(4, 16), (2, 16), (2, 16)];
    cfg.c_i = 16;
    cfg.head = vec![32];
    cfg
}

fn feed(t: &[(String, Tensor)]) -> Vec<(&str, &Tensor)> {
    t.iter().map(|(k, t)| (k.as_str(), t)).collect()
}

#[test]
fn symmetric_targets_are_the_keypoints_of_every_equivalent_pose() {
    let cfg = small_config();
    let (scene, models) = synthetic_scene(Preset::SymMovCam, 1, 0, cfg.width, cfg.height).unwrap();
    let slots = slots_for(&models, true);
    assert!(slots >= 16, "symmovcam has a continuous symmetry (16 turns): {slots} slots");
    let s = build_sample(&cfg, &scene, &[0, 1, 2], &models, 3, false, slots, true).unwrap();
    let n = s.base.pixel.len();
    assert_eq!((s.instance.len(), s.kp_sym.len()), (n, n * slots * KEYPOINTS * 3));
    let mut checked_symmetric = 0;
    for i in 0..n {
        let label = s.base.label[i] as usize;
        let Some(k) = (s.instance[i] != u32::MAX).then_some(s.instance[i] as usize) else {
            assert_eq!(label, 0, "only background points have no instance");
            continue;
        };
        let (obj, pose) = s.base.gt[k];
        assert_eq!(cfg.objects[label - 1], obj, "point {i}'s instance is its labelled object");
        let model = &models[&obj];
        assert_eq!(s.symmetries[k] as usize, model.symmetries.len());
        let q = Vec3::from_slice(&s.base.xyz[i * 3..i * 3 + 3]);
        for (slot, sym) in model.symmetries.iter().enumerate() {
            for (j, kp) in model.keypoints.iter().enumerate() {
                let at = ((i * slots + slot) * KEYPOINTS + j) * 3;
                let want = pose.r * (sym.r * *kp + sym.t) + pose.t - q;
                let got = Vec3::from_slice(&s.kp_sym[at..at + 3]);
                assert!(got.distance(want) < 1e-5, "point {i} slot {slot} keypoint {j}: {got} vs {want}");
            }
        }
        // Slot 0 is the identity: MV6D's target.
        let plain = &s.base.kp_target[i * KEYPOINTS * 3..(i + 1) * KEYPOINTS * 3];
        assert_eq!(&s.kp_sym[i * slots * KEYPOINTS * 3..][..KEYPOINTS * 3], plain);
        checked_symmetric += usize::from(model.symmetric);
    }
    assert!(checked_symmetric > 0, "the scene shows a symmetric object");
    // Without the symmetry loss every instance has the identity alone.
    let plain = build_sample(&cfg, &scene, &[0, 1, 2], &models, 3, false, 1, false).unwrap();
    assert!(plain.symmetries.iter().all(|&c| c == 1));
    assert_eq!(plain.base.xyz, s.base.xyz, "the same draw, the same points in the same order");
}

#[test]
fn the_cloud_is_shuffled_and_every_point_lies_on_its_views_xyz_map() {
    let cfg = small_config();
    let (scene, models) = synthetic_scene(Preset::SymMovCam, 2, 0, cfg.width, cfg.height).unwrap();
    let s = build_sample(&cfg, &scene, &[1, 0], &models, 7, false, 1, false).unwrap();
    let (w, h) = (cfg.width, cfg.height);
    let (fw, fh) = cfg.feature_dims();
    // The first points come from both views (random sampling keeps a prefix of the cloud).
    let prefix: Vec<usize> = s.base.pixel[..64].iter().map(|&p| p as usize / (fw * fh)).collect();
    assert!(prefix.contains(&0) && prefix.contains(&1), "{prefix:?}");
    // Each point is the XYZ map's value at a full-resolution pixel inside its half-resolution feature pixel.
    for i in 0..s.base.pixel.len() {
        let p = s.base.pixel[i] as usize;
        let (slot, fy, fx) = (p / (fw * fh), (p % (fw * fh)) / fw, p % fw);
        let q = Vec3::from_slice(&s.base.xyz[i * 3..i * 3 + 3]);
        let found = (0..2).any(|dy| {
            (0..2).any(|dx| {
                let (x, y) = (fx * 2 + dx, fy * 2 + dy);
                let at = |c: usize| s.maps[((slot * 3 + c) * h + y) * w + x];
                Vec3::new(at(0), at(1), at(2)).distance(q) < 1e-5
            })
        });
        assert!(found, "point {i} is on no pixel of its feature pixel in view slot {slot}");
    }
    let holes = s.maps.iter().filter(|x| x.is_nan()).count();
    let depthless: usize = [1, 0].iter().map(|&v| scene.views[v].depth.iter().filter(|&&d| d <= 0.0).count()).sum();
    assert_eq!(holes, 3 * depthless, "NaN exactly where the depth has none");
}

#[test]
fn training_steps_of_a_small_config_lower_the_loss_with_and_without_symmetries() {
    let cfg = small_config();
    let (scene, models) = synthetic_scene(Preset::SymMovCam, 4, 0, cfg.width, cfg.height).unwrap();
    let dev = common::device();
    for symmetric in [true, false] {
        let slots = slots_for(&models, symmetric);
        let s = build_sample(&cfg, &scene, &[0, 1], &models, 1, false, slots, symmetric).unwrap();
        let built = graph::build(&cfg, 1, 2, slots, Purpose::Train).unwrap();
        let mut exe = AnyExecutor::new(dev.as_ref(), &Plan::new(&built.graph).unwrap()).unwrap();
        percept::train::trainer::set_values(&mut exe, &built.init).unwrap();
        let mut feed_t = batch_inputs(&cfg, &[&s], true).unwrap();
        feed_t.push((percept::train::optimizer::LR_INPUT.to_string(), Tensor::from_f32([1], vec![3e-3]).unwrap()));
        let mut losses = Vec::new();
        for _ in 0..8 {
            losses.push(exe.run(&feed(&feed_t)).unwrap().get("loss").unwrap().as_f32().unwrap()[0]);
        }
        assert!(losses.iter().all(|l| l.is_finite()), "{losses:?}");
        assert!(losses[7] < 0.8 * losses[0], "symmetric {symmetric}: eight steps on one sample: {losses:?}");
    }
}

#[test]
fn without_symmetries_the_keypoint_loss_is_the_plain_per_instance_l1() {
    use percept::graph::Graph;
    use percept::models::mv6d::graph::Heads;
    let cfg = small_config();
    let (scene, models) = synthetic_scene(Preset::SymMovCam, 5, 0, cfg.width, cfg.height).unwrap();
    let s = build_sample(&cfg, &scene, &[0], &models, 2, false, 1, false).unwrap();
    let n = s.instance.len();
    let mut feed_t = batch_inputs(&cfg, &[&s], true).unwrap();
    feed_t.retain(|(k, _)| {
        ["label", "kp_sym", "instance", "symmetries", "instance_weight", "ctr_target", "obj_weight"]
            .contains(&k.as_str())
    });
    let pred = percept::ops::testdata::normal([n, KEYPOINTS, 3], 11);
    feed_t.push(("pred".into(), pred.clone()));
    feed_t.push(("ctr".into(), Tensor::from_f32([n, 3], vec![0.0; n * 3]).unwrap()));
    feed_t.push(("sem".into(), Tensor::from_f32([n, cfg.classes()], vec![0.0; n * cfg.classes()]).unwrap()));
    let mut g = Graph::new();
    let f32 = percept::DType::F32;
    let u32 = percept::DType::U32;
    let instances = INSTANCES_PER_SCENE;
    let h = Heads {
        kp_offsets: g.input("pred", f32, [n, KEYPOINTS, 3]).unwrap(),
        ctr_offsets: g.input("ctr", f32, [n, 3]).unwrap(),
        semantic: g.input("sem", f32, [n, cfg.classes()]).unwrap(),
    };
    let t = graph::Targets {
        label: g.input("label", u32, [n]).unwrap(),
        kp_sym: g.input("kp_sym", f32, [n, 1, KEYPOINTS, 3]).unwrap(),
        instance: g.input("instance", u32, [n]).unwrap(),
        symmetries: g.input("symmetries", u32, [instances]).unwrap(),
        instance_weight: g.input("instance_weight", f32, [instances]).unwrap(),
        ctr_target: g.input("ctr_target", f32, [n, 3]).unwrap(),
        obj_weight: g.input("obj_weight", f32, [n]).unwrap(),
    };
    let (_, [l_kp, _, _]) = graph::objective(&mut g, &h, &t).unwrap();
    g.output("l_kp", l_kp).unwrap();
    let plan = Plan::new(&g).unwrap();
    let pred = pred.as_f32().unwrap().to_vec();
    // Eq. 4.5 with S = {identity}: per instance the mean over its points and keypoints of the L1 error, averaged.
    let mut sums = vec![(0.0f64, 0usize); s.base.gt.len()];
    for (i, &k) in s.instance.iter().enumerate() {
        if k == u32::MAX {
            continue;
        }
        let at = i * KEYPOINTS * 3;
        let e: f64 = (0..KEYPOINTS * 3).map(|j| (pred[at + j] - s.base.kp_target[at + j]).abs() as f64).sum();
        sums[k as usize].0 += e;
        sums[k as usize].1 += 1;
    }
    let present: Vec<f64> = sums.iter().filter(|(_, c)| *c > 0).map(|(e, c)| e / (*c * KEYPOINTS) as f64).collect();
    let want = present.iter().sum::<f64>() / present.len() as f64;
    for dev in [None, common::device()] {
        let mut exe = AnyExecutor::new(dev.as_ref(), &plan).unwrap();
        let l_kp = exe.run(&feed(&feed_t)).unwrap().get("l_kp").unwrap().as_f32().unwrap()[0];
        assert!(((l_kp as f64) - want).abs() < 1e-4 * want, "l_kp {l_kp} vs {want} (gpu: {})", dev.is_some());
    }
}

#[test]
fn inference_is_deterministic_and_the_gpu_agrees_with_the_cpu() {
    let cfg = small_config();
    let (scene, models) = synthetic_scene(Preset::SymMovCam, 6, 0, cfg.width, cfg.height).unwrap();
    let built = graph::build(&cfg, 1, 3, 1, Purpose::Infer).unwrap();
    let plan = Plan::new(&built.graph).unwrap();
    let s = build_sample(&cfg, &scene, &[2, 0, 1], &models, 9, false, 1, false).unwrap();
    let feed_t = batch_inputs(&cfg, &[&s], false).unwrap();
    let run = |dev: Option<&std::sync::Arc<percept::Device>>| {
        let mut exe = AnyExecutor::new(dev, &plan).unwrap();
        percept::train::trainer::set_values(&mut exe, &built.init).unwrap();
        let out = exe.run(&feed(&feed_t)).unwrap();
        (
            out.get("kp_offsets").unwrap().as_f32().unwrap().to_vec(),
            out.get("class").unwrap().as_u32().unwrap().to_vec(),
        )
    };
    let cpu = run(None);
    assert_eq!(cpu.0.len(), 3 * cfg.points_per_view * KEYPOINTS * 3);
    assert!(cpu.1.iter().all(|&c| (c as usize) < cfg.classes()));
    if let Some(dev) = common::device() {
        let (a, b) = (run(Some(&dev)), run(Some(&dev)));
        assert!(a.0.iter().zip(&b.0).all(|(x, y)| x.to_bits() == y.to_bits()), "same inputs and weights, same bits");
        let worst = a.0.iter().zip(&cpu.0).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
        assert!(worst < 1e-3, "GPU vs CPU keypoint offsets differ by {worst}");
    }
}

#[test]
fn point_counts_and_image_sizes_the_network_cannot_take_are_refused() {
    let mut cfg = small_config();
    cfg.points_per_view = 100;
    let e = graph::build(&cfg, 1, 1, 1, Purpose::Infer).err().unwrap().to_string();
    assert!(e.contains("multiple of 256"), "{e}");
    let mut cfg = small_config();
    cfg.width = 84;
    let e = graph::build(&cfg, 1, 1, 1, Purpose::Infer).err().unwrap().to_string();
    assert!(e.contains("multiples of 8"), "{e}");
}

#[test]
fn the_paper_config_builds_with_table_b2s_sizes() {
    let cfg = Config::new("paper", ALL_OBJECTS.take(21).collect()).unwrap();
    let built = graph::build(&cfg, 1, 1, 1, Purpose::Infer).unwrap();
    assert_eq!(cfg.level_points(1), vec![12_800, 3200, 800, 200, 50]);
    println!("SyMFM6D paper: {} parameters (dissertation: 33.9 M)", built.parameters);
    assert!((25_000_000..45_000_000).contains(&built.parameters), "{} parameters", built.parameters);
}
