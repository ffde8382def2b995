//! FusionVAE end to end: the IDX reader, the fusion tasks, the model's
//! handling of missing views, determinism, a short training run whose ELBO
//! improves, evaluation and `percept fuse`.

mod common;

use percept::Tensor;
use percept::data::fusion::{Draws, FusionKind, FusionSource, MAX_VIEWS, Task, ellipse_mask, views_of_batch};
use percept::data::idx;
use percept::data::mnist::{self, ImageSet, PIXELS, Split};
use percept::graph::{AnyExecutor, Executor, Plan};
use percept::models::fusionvae::eval::{self, EvalOptions};
use percept::models::fusionvae::graph::{self, Mode};
use percept::models::fusionvae::job::{TaskStream, TrainJob, load_for_inference, task_inputs};
use percept::models::fusionvae::{Aggregation, Arch, Config, Posterior, Size};
use percept::train::Checkpoint;

#[test]
fn idx_reader_checks_magic_numbers_and_sizes() {
    let mut good = vec![0, 0, 8, 3, 0, 0, 0, 2, 0, 0, 0, 2, 0, 0, 0, 3];
    good.extend(0..12u8);
    let im = idx::parse_images(&good).unwrap();
    assert_eq!((im.count, im.rows, im.cols), (2, 2, 3));
    assert_eq!(im.image(1), &[6, 7, 8, 9, 10, 11]);
    let mut bad_magic = good.clone();
    bad_magic[3] = 1;
    assert!(idx::parse_images(&bad_magic).unwrap_err().contains("magic number"));
    assert!(idx::parse_images(&good[..20]).unwrap_err().contains("2 images of 2x3"));
    assert!(idx::parse_images(&good[..5]).unwrap_err().contains("too short"));
    assert!(idx::parse_labels(&[0, 0, 8, 1, 0, 0, 0, 3, 1, 2]).unwrap_err().contains("3 labels"));
    assert!(idx::gunzip_if_needed(&[0x1f, 0x8b, 1, 2, 3]).unwrap_err().contains("gzip"));
}

#[test]
fn bundled_mnist_is_split_four_to_one_with_every_class() {
    let train = mnist::mnist(Split::Train).unwrap();
    let test = mnist::mnist(Split::Test).unwrap();
    assert_eq!((train.len(), test.len()), (4000, 1000));
    for c in 0..10u8 {
        assert_eq!(test.of_classes(&[c]).len(), 100);
    }
    // Zero padding: a 2-pixel black frame around every 28x28 digit.
    let frame = |im: &[f32; PIXELS]| {
        (0..PIXELS)
            .filter(|i| i % 32 < 2 || i % 32 >= 30 || i / 32 < 2 || i / 32 >= 30)
            .map(|i| im[i])
            .fold(0f32, f32::max)
    };
    assert!(train.images.iter().all(|im| frame(im) == 0.0));
    assert!(train.images[0].iter().any(|&v| v > 0.9));
}

#[test]
fn missing_fashion_mnist_is_a_clear_error() {
    // SAFETY: this test binary reads PERCEPT_FASHION_MNIST only here.
    unsafe { std::env::set_var("PERCEPT_FASHION_MNIST", "/nonexistent/fashion") };
    let e = mnist::fashion(Split::Train).unwrap_err().to_string();
    assert!(e.contains("make fashion-mnist") && e.contains("/nonexistent/fashion"), "{e}");
    unsafe { std::env::remove_var("PERCEPT_FASHION_MNIST") };
}

#[test]
fn tasks_are_deterministic_masked_noisy_and_clipped() {
    let src = FusionSource::load(FusionKind::Mnist, Split::Train).unwrap();
    let a = src.task(3, 17, None);
    assert_eq!(a, src.task(3, 17, None));
    assert_ne!(a, src.task(3, 18, None));
    for v in &a.views {
        assert!(v.iter().all(|&p| (0.0..=1.0).contains(&p)));
        assert_ne!(v, &a.target);
    }
    // Masks: some pixels inside, most outside; different per draw.
    let (m1, m2) = (ellipse_mask(&mut Draws::new(1, 2, 3)), ellipse_mask(&mut Draws::new(1, 2, 4)));
    let n1 = m1.iter().filter(|&&m| m).count();
    assert!(n1 > 20 && n1 < 900, "{n1} pixels visible");
    assert_ne!(m1, m2);
    // K is uniform over 0..=3.
    let mut counts = [0usize; 4];
    for b in 0..4000 {
        counts[views_of_batch(0, b)] += 1;
    }
    assert!(counts.iter().all(|&c| (850..1150).contains(&c)), "{counts:?}");
}

#[test]
fn occlusion_tasks_paste_occluders_of_disjoint_classes() {
    // Synthetic items: class 5 (target) is a dim square, classes 0 (train occluder) and 4 (eval occluder) bright.
    let mut images = Vec::new();
    let mut labels = Vec::new();
    for (c, v) in [(5u8, 0.3f32), (0, 0.9), (4, 0.6)] {
        let mut im = [0.0f32; PIXELS];
        for y in 8..24 {
            for x in 8..24 {
                im[y * 32 + x] = v;
            }
        }
        images.push(im);
        labels.push(c);
    }
    let set = ImageSet { images, labels };
    for (split, occ) in [(Split::Train, 0.9f32), (Split::Test, 0.6)] {
        let src = FusionSource::from_images(FusionKind::Occlusion, split, set.clone()).unwrap();
        let t = src.task(1, 0, None);
        assert!(t.target.iter().all(|&p| p == 0.0 || p == 0.3), "the target is the class-5 item");
        for v in &t.views {
            assert!(v.contains(&occ), "occluders come from the split's classes");
            let other = if occ == 0.9 { 0.6 } else { 0.9 };
            assert!(!v.contains(&other));
        }
    }
}

fn tiny(arch: Arch, steps: usize) -> Config {
    let mut cfg = Config::new(FusionKind::Mnist, arch, Size::TINY, steps).unwrap();
    cfg.batch = 8;
    cfg
}

fn executor(cfg: &Config, mode: Mode, batch: usize) -> AnyExecutor {
    let built = graph::build(cfg, mode, batch).unwrap();
    let plan = Plan::new(&built.graph).unwrap();
    let dev = common::device();
    let mut exe = AnyExecutor::new(dev.as_ref(), &plan).unwrap();
    for (n, t) in graph::build(cfg, Mode::Score, 1).unwrap().init {
        if exe.set_parameter(&n, &t).is_err() {
            let _ = exe.set_state(&n, &t);
        }
    }
    exe
}

fn run(exe: &mut AnyExecutor, inputs: &[(String, Tensor)], output: &str) -> Vec<f32> {
    let feed: Vec<(&str, &Tensor)> = inputs.iter().map(|(n, t)| (n.as_str(), t)).collect();
    exe.run(&feed).unwrap().get(output).unwrap().as_f32().unwrap().to_vec()
}

fn some_tasks(n: usize) -> Vec<Task> {
    let src = FusionSource::load(FusionKind::Mnist, Split::Test).unwrap();
    (0..n).map(|i| src.task(9, i as u64, Some(i * 97))).collect()
}

#[test]
fn absent_views_do_not_matter_and_no_view_means_a_standard_normal_prior() {
    for agg in ["max-add", "mean-add", "bayes-add", "max-all", "mean-all", "bayes-all"] {
        let mut cfg = tiny(Arch::FusionVae, 10);
        cfg.agg = Aggregation::parse(agg).unwrap();
        let mut exe = executor(&cfg, Mode::Generate, 4);
        let tasks = some_tasks(4);
        for k in 0..=MAX_VIEWS {
            let a = run(&mut exe, &task_inputs(&tasks, k, 7, false).unwrap(), "mean");
            // Scramble every view slot beyond the first k: nothing may change.
            let mut scrambled = tasks.clone();
            for t in scrambled.iter_mut() {
                for v in k..MAX_VIEWS {
                    t.views[v] = t.target;
                }
            }
            let mut inputs = task_inputs(&scrambled, k, 7, false).unwrap();
            // task_inputs fills absent slots with real views; write the scrambled content in instead.
            let views: Vec<f32> = scrambled.iter().flat_map(|t| t.views.iter().flatten().copied()).collect();
            inputs[0].1 = Tensor::from_f32(inputs[0].1.shape().clone(), views).unwrap();
            let b = run(&mut exe, &inputs, "mean");
            assert_eq!(a, b, "{agg}: K={k} output depends on absent views");
        }
    }
}

#[test]
fn absent_view_slots_hold_real_views_and_only_the_mask_says_which_are_present() {
    let tasks = some_tasks(3);
    for k in 0..=MAX_VIEWS {
        let inputs = task_inputs(&tasks, k, 0, false).unwrap();
        let views = inputs[0].1.as_f32().unwrap();
        let present = inputs[1].1.as_f32().unwrap();
        for (i, t) in tasks.iter().enumerate() {
            for v in 0..MAX_VIEWS {
                let slot = &views[(i * MAX_VIEWS + v) * PIXELS..][..PIXELS];
                let want = if k == 0 { &tasks[(i + 1) % 3].views[v] } else { &t.views[v % k] };
                assert_eq!(slot, &want[..], "K={k}: task {i} slot {v}");
                assert!(slot.iter().any(|&p| p > 0.0), "K={k}: task {i} slot {v} is blank");
                assert_eq!(present[i * MAX_VIEWS + v], if v < k { 1.0 } else { 0.0 }, "K={k}: mask of slot {v}");
            }
        }
    }
}

/// One training step at K views from the initial weights on `tasks`; the
/// context encoder's first running mean afterwards.
fn context_running_mean_after_a_step(cfg: &Config, tasks: &[Task], k: usize) -> Vec<f32> {
    let mut exe = executor(cfg, Mode::Train, tasks.len());
    let mut inputs = task_inputs(tasks, k, 0, true).unwrap();
    for name in [graph::BETA, graph::BALANCE] {
        inputs.push((name.to_string(), Tensor::from_f32(percept::Shape::scalar(), vec![1.0]).unwrap()));
    }
    inputs.push((percept::train::optimizer::LR_INPUT.to_string(), Tensor::from_f32([1], vec![1e-3]).unwrap()));
    run(&mut exe, &inputs, "loss");
    exe.read_value("context.cell32.bn0.running_mean").unwrap().as_f32().unwrap().to_vec()
}

#[test]
fn the_context_encoder_s_statistics_see_real_views_at_every_k() {
    // At K = 0 the slots hold the next task's views: over the batch, the
    // same images as at K = 3, in another order. With blank slots the
    // K = 0 step would have pulled the running mean to the stem's bias.
    let cfg = tiny(Arch::FusionVae, 10);
    let tasks = some_tasks(cfg.batch);
    let at0 = context_running_mean_after_a_step(&cfg, &tasks, 0);
    let at3 = context_running_mean_after_a_step(&cfg, &tasks, 3);
    for (c, (a, b)) in at0.iter().zip(&at3).enumerate() {
        assert!((a - b).abs() <= 1e-6 + 1e-5 * b.abs(), "channel {c}: running mean {a} after K=0, {b} after K=3");
    }
    let blank: Vec<Task> = tasks.iter().map(|t| Task { target: t.target, views: [[0.0; PIXELS]; MAX_VIEWS] }).collect();
    let at_blank = context_running_mean_after_a_step(&cfg, &blank, 3);
    assert!(at_blank.iter().zip(&at3).any(|(a, b)| (a - b).abs() > 1e-3), "the check can tell blank views apart");
}

#[test]
fn only_a_posterior_that_depends_on_the_views_lets_them_reach_the_reconstruction() {
    // Under q(z | y) the posterior sample, and so the reconstruction
    // -log p(y | z), cannot depend on the views: the generator of FusionVAE
    // reads nothing but z. Under q(z | x, y), and under the residual
    // posterior (through the prior's mean and sigma), it must.
    let tasks = some_tasks(4);
    let recon_at = |posterior: Posterior, k: usize| {
        let mut cfg = tiny(Arch::FusionVae, 10);
        cfg.posterior = posterior;
        let mut exe = executor(&cfg, Mode::Score, tasks.len());
        run(&mut exe, &task_inputs(&tasks, k, 3, true).unwrap(), "recon")
    };
    for posterior in [Posterior::Target, Posterior::TargetAndViews, Posterior::Residual] {
        let (one, three) = (recon_at(posterior, 1), recon_at(posterior, 3));
        assert!(one.iter().chain(&three).all(|v| v.is_finite() && *v > 0.0), "{posterior:?}: {one:?} {three:?}");
        if posterior == Posterior::Target {
            assert_eq!(one, three, "q(z|y): the reconstruction moved with the views");
        } else {
            // At the initial weights the decoder barely reacts to z (about
            // 1e-5 relative), so any change at all is the evidence.
            let moved = one.iter().zip(&three).all(|(a, b)| a != b);
            assert!(moved, "{posterior:?}: the reconstruction ignores the views: {one:?} vs {three:?}");
        }
    }
}

#[test]
fn every_architecture_builds_with_matched_sizes() {
    let reference = graph::parameter_count(&tiny(Arch::FusionVae, 1)).unwrap();
    for arch in Arch::ALL {
        let cfg = tiny(arch, 1);
        let n = graph::parameter_count(&cfg).unwrap();
        assert!(n.abs_diff(reference) * 3 < reference, "{}: {n} parameters vs FusionVAE's {reference}", arch.label());
        for mode in [Mode::Train, Mode::Score, Mode::Generate] {
            graph::build(&cfg, mode, 2).unwrap();
        }
    }
}

#[test]
fn metadata_round_trips() {
    let mut cfg = tiny(Arch::CvaeS, 40);
    cfg.seed = 12;
    assert_eq!(Config::from_metadata(&cfg.metadata()).unwrap(), cfg);
    for posterior in ["y", "xy", "residual"] {
        let mut fv = tiny(Arch::FusionVae, 40);
        fv.posterior = Posterior::parse(posterior).unwrap();
        assert_eq!(Config::from_metadata(&fv.metadata()).unwrap(), fv);
    }
    assert!(Posterior::parse("x").unwrap_err().to_string().contains("unknown posterior 'x'"));
    let mut meta = cfg.metadata();
    meta.insert("arch".into(), "resnet".into());
    assert!(Config::from_metadata(&meta).unwrap_err().to_string().contains("unknown architecture 'resnet'"));
}

/// Mean negative ELBO (nats/dim) of a model on fixed tasks with one posterior sample.
fn neg_elbo(cfg: &Config, ck: &Checkpoint, tasks: &[Task]) -> f64 {
    let mut exe = executor(cfg, Mode::Score, tasks.len());
    load_for_inference(&mut exe, ck, false).unwrap();
    let mut total = 0.0;
    for k in 0..=MAX_VIEWS {
        let lw = run(&mut exe, &task_inputs(tasks, k, 0, true).unwrap(), "log_weight");
        total += -lw.iter().map(|&v| v as f64).sum::<f64>() / (lw.len() * PIXELS) as f64;
    }
    total / 4.0
}

#[test]
fn tiny_training_improves_the_elbo_and_is_deterministic() {
    let cfg = tiny(Arch::FusionVae, 60);
    let dir = std::env::temp_dir().join(format!("percept-fusionvae-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let tasks = some_tasks(8);
    let mut results = Vec::new();
    for run_id in 0..2 {
        let out = dir.join(format!("run{run_id}.safetensors"));
        let mut exe = executor(&cfg, Mode::Train, cfg.batch);
        let before = {
            let ck = percept::train::trainer::checkpoint_of(&exe, &cfg.metadata()).unwrap();
            neg_elbo(&cfg, &ck, &tasks)
        };
        let job = TrainJob {
            cfg: cfg.clone(),
            out: out.clone(),
            metrics: None,
            resume: None,
            progress: false,
            held_out: None,
        };
        let outcome = job.run(&mut exe, |_| {}).unwrap();
        assert_eq!(outcome.losses.len(), 60);
        let ck = Checkpoint::load(&out).unwrap();
        assert!(!ck.tensors.keys().any(|k| k.starts_with("optimizer.")), "shipped weights carry no optimizer state");
        let after = neg_elbo(&cfg, &ck, &tasks);
        assert!(after < 0.8 * before, "negative ELBO {before:.4} -> {after:.4} nats/dim");
        results.push((outcome.losses, ck.tensors));
    }
    let first_diff = results[0].0.iter().zip(&results[1].0).position(|(a, b)| a.to_bits() != b.to_bits());
    assert_eq!(first_diff, None, "same seed, same loss curve: {:?} vs {:?}", &results[0].0[..5], &results[1].0[..5]);
    assert!(results[0].1 == results[1].1, "same seed, same weights");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn evaluation_is_deterministic_and_covers_every_k() {
    let cfg = tiny(Arch::Cvae, 10);
    let tasks = some_tasks(6);
    let opts = EvalOptions { images: 6, samples: 3, batch: 4 };
    let rows: Vec<_> = (0..2)
        .map(|_| {
            let mut score = executor(&cfg, Mode::Score, 4);
            let mut generate = executor(&cfg, Mode::Generate, 4);
            eval::evaluate(&cfg, &mut score, &mut generate, &tasks, opts, || {}).unwrap()
        })
        .collect();
    assert_eq!(rows[0], rows[1]);
    let nll = rows[0].nll_bpd.unwrap();
    assert!(nll.iter().all(|v| v.is_finite() && *v > 0.0), "{nll:?}");
    assert!((nll[4] - nll[..4].iter().sum::<f64>() / 4.0).abs() < 1e-12);
    // Jensen: the importance-sampled NLL is at most the mean negative ELBO,
    // recon + KL term (both in nats per image), and the KL term is positive on average.
    let elbo = rows[0].elbo.as_ref().expect("a CVAE has ELBO terms");
    for (k, bits) in nll.iter().enumerate() {
        let nll_nats = bits * PIXELS as f64 * std::f64::consts::LN_2;
        let neg_elbo = elbo.recon[k] + elbo.kl[k];
        assert!(nll_nats <= neg_elbo + 1e-6 * neg_elbo, "K={k}: NLL {nll_nats} nats above -ELBO {neg_elbo}");
        assert!(elbo.recon[k] > 0.0 && elbo.kl[k] > 0.0, "K={k}: {elbo:?}");
    }
    let fcn = tiny(Arch::Fcn, 10);
    let mut score = executor(&fcn, Mode::Score, 4);
    let mut generate = executor(&fcn, Mode::Generate, 4);
    let mut ticks = 0;
    let row = eval::evaluate(&fcn, &mut score, &mut generate, &tasks, opts, || ticks += 1).unwrap();
    assert!(row.nll_bpd.is_none() && row.elbo.is_none(), "an FCN has no likelihood estimate");
    assert_eq!(ticks, eval::graph_runs(&fcn, opts, tasks.len()));
    assert_eq!(row.by_samples.len(), 1);
    assert_eq!(row.by_samples[0].mse_min, row.mse_min, "an FCN's samples are all one image");
}

#[test]
fn more_samples_never_raise_mse_min_and_an_fcn_draws_nothing() {
    // The prefixes: 1, 10, ... below the evaluated count.
    assert_eq!(eval::prefix_counts(1), Vec::<usize>::new());
    assert_eq!(eval::prefix_counts(10), vec![1]);
    assert_eq!(eval::prefix_counts(1000), vec![1, 10, 100]);
    assert_eq!(eval::prefix_counts(1001), vec![1, 10, 100, 1000]);
    let cfg = tiny(Arch::FusionVae, 10);
    let tasks = some_tasks(3);
    let opts = EvalOptions { images: 3, samples: 12, batch: 3 };
    let mut score = executor(&cfg, Mode::Score, 3);
    let mut generate = executor(&cfg, Mode::Generate, 3);
    let mut ticks = 0;
    let row = eval::evaluate(&cfg, &mut score, &mut generate, &tasks, opts, || ticks += 1).unwrap();
    assert_eq!(ticks, eval::graph_runs(&cfg, opts, tasks.len()));
    let counts: Vec<usize> = row.by_samples.iter().map(|a| a.samples).collect();
    assert_eq!(counts, vec![1, 10]);
    let mse: Vec<[f64; 5]> = row.by_samples.iter().map(|a| a.mse_min).chain([row.mse_min]).collect();
    for w in mse.windows(2) {
        assert!((0..5).all(|k| w[1][k] <= w[0][k]), "MSE_min rose with more samples: {mse:?}");
    }
    assert!(mse[0][0] > mse[2][0], "a prior's samples differ, so more of them must help: {mse:?}");
    assert!(row.by_samples.iter().all(|a| a.nll_bpd.is_some_and(|v| v.iter().all(|x| x.is_finite()))));
    // Why an FCN is run once per task: its mean image ignores the noise offset.
    let fcn = tiny(Arch::Fcn, 10);
    let mut generate = executor(&fcn, Mode::Generate, 3);
    let at = |exe: &mut AnyExecutor, offset| run(exe, &task_inputs(&tasks, 2, offset, false).unwrap(), "mean");
    assert_eq!(at(&mut generate, 0), at(&mut generate, 77));
}

#[test]
fn kl_warm_up_ramps_beta_and_balances_only_meanwhile() {
    let cfg = tiny(Arch::FusionVae, 100);
    assert_eq!(cfg.warmup, 30);
    assert_eq!(TaskStream::warmup(&cfg, 0), (1.0 / 30.0, 1.0));
    assert_eq!(TaskStream::warmup(&cfg, 14), (0.5, 1.0));
    assert_eq!(TaskStream::warmup(&cfg, 29), (1.0, 1.0));
    assert_eq!(TaskStream::warmup(&cfg, 30), (1.0, 0.0));
}

#[test]
fn held_out_curve_logs_what_eval_says_of_the_weights() {
    use percept::models::fusionvae::curve::HeldOut;
    let cfg = tiny(Arch::FusionVae, 100);
    let dir = std::env::temp_dir().join(format!("percept-fusionvae-curve-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (out, log) = (dir.join("run.safetensors"), dir.join("run.metrics.jsonl"));
    let mut exe = executor(&cfg, Mode::Train, cfg.batch);
    let held_out = Some(HeldOut { every_steps: 50, images: 6, samples: 2, device: common::device() });
    let job = TrainJob {
        cfg: cfg.clone(),
        out: out.clone(),
        metrics: Some(log.clone()),
        resume: None,
        progress: false,
        held_out,
    };
    job.run(&mut exe, |_| {}).unwrap();
    let curve = percept::train::curves::read_curve(&log, "eval_mse_min").unwrap();
    assert_eq!(curve.iter().map(|p| p.0).collect::<Vec<_>>(), vec![400.0, 800.0], "samples after steps 50 and 100");
    assert_ne!(curve[0].1, curve[1].1, "the weights moved between the evaluations");
    // The last point is what `percept eval fusionvae` computes from the final weights.
    let ck = Checkpoint::load(&out).unwrap();
    let tasks = eval::eval_tasks(&FusionSource::load(FusionKind::Mnist, Split::Test).unwrap(), 6);
    let mut score = executor(&cfg, Mode::Score, 6);
    load_for_inference(&mut score, &ck, false).unwrap();
    let mut generate = executor(&cfg, Mode::Generate, 6);
    load_for_inference(&mut generate, &ck, true).unwrap();
    let opts = EvalOptions { images: 6, samples: 2, batch: 6 };
    let row = eval::evaluate(&cfg, &mut score, &mut generate, &tasks, opts, || {}).unwrap();
    assert_eq!(curve[1].1, row.mse_min[4]);
    let nll = percept::train::curves::read_curve(&log, "eval_nll_k3").unwrap();
    assert_eq!(nll[1].1, row.nll_bpd.unwrap()[3]);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn prior_temperature_scales_how_far_samples_spread() {
    // Two noise offsets at K = 0 (every latent from the prior): how much do the mean images differ?
    let tasks = some_tasks(4);
    let spread = |t: f32| {
        let mut cfg = tiny(Arch::FusionVae, 10);
        cfg.temperature = t;
        let mut exe = executor(&cfg, Mode::Generate, 4);
        let a = run(&mut exe, &task_inputs(&tasks, 0, 7, false).unwrap(), "mean");
        let b = run(&mut exe, &task_inputs(&tasks, 0, 8, false).unwrap(), "mean");
        a.iter().zip(&b).map(|(x, y)| (x - y).abs() as f64).sum::<f64>() / a.len() as f64
    };
    let (full, half, cold) = (spread(1.0), spread(0.5), spread(0.01));
    assert!(full > 1e-4, "samples of the prior must differ: {full}");
    // sigma x 0.01: the samples gather at the prior's mean (about linearly this close to it).
    assert!(cold < 0.05 * full, "temperature 0.01 spread {cold}, temperature 1 spread {full}");
    assert!(half < full && half > cold, "{cold} < {half} < {full}");
}

#[test]
fn batch_norm_readjustment_re_estimates_the_generators_statistics_only() {
    use percept::models::fusionvae::temperature::readjust_batch_norm;
    use percept::train::Checkpoint;
    let cfg = tiny(Arch::FusionVae, 10);
    let mut ck = Checkpoint::new();
    ck.tensors.extend(graph::build(&cfg, Mode::Score, 1).unwrap().init);
    let dev = common::device();
    let at = |t: f32| readjust_batch_norm(&Config { temperature: t, ..cfg.clone() }, &ck, 12, dev.as_ref()).unwrap();
    let (warm, cold) = (at(1.0), at(0.01));
    let stat = |n: &str| n.ends_with(".running_mean") || n.ends_with(".running_var");
    let generator_var = |c: &Checkpoint| -> f64 {
        c.tensors
            .iter()
            .filter(|(n, _)| n.ends_with(".running_var") && !n.starts_with("context."))
            .flat_map(|(_, t)| t.as_f32().unwrap().iter().map(|&v| v as f64).collect::<Vec<_>>())
            .sum()
    };
    for (name, t) in &ck.tensors {
        let kept = !stat(name) || name.starts_with("context.") || name.starts_with("target.");
        // Parameters and the encoders' statistics (the views', and the target's, which generation does not run)
        // stay bit for bit; the generator's are re-estimated.
        assert_eq!(kept, warm.tensors[name].to_gpu_bytes() == t.to_gpu_bytes(), "{name}");
    }
    // Colder samples spread less, so the generator's activations do too.
    assert!(generator_var(&cold) < generator_var(&warm), "{} vs {}", generator_var(&cold), generator_var(&warm));
}
