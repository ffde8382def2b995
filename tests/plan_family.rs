//! `PlanFamily`: several plans of one model sharing their parameters and
//! state (MV6D's variable view counts). Training through the family must be
//! bit for bit the same as training separate executors and moving every
//! value by checkpoint between them by hand.

mod common;

use percept::graph::{AnyExecutor, Executor, PlanFamily};
use percept::nn::Net;
use percept::ops::testdata::normal;
use percept::train::Optimizer;
use percept::train::trainer::{checkpoint_of, load_into, set_values};
use percept::{DType, Graph, Plan, Tensor};

/// conv-BN-ReLU-conv on [batch, 2, 4, 4], MSE to a target, Adam: parameters, BN statistics and Adam moments persist.
fn model(batch: usize) -> (Graph, Vec<(String, Tensor)>) {
    let mut g = Graph::new();
    let x = g.input("x", DType::F32, [batch, 2, 4, 4]).unwrap();
    let t = g.input("t", DType::F32, [batch, 3, 4, 4]).unwrap();
    let mut net = Net::new(&mut g, true);
    let h = net.conv_bn_relu("a", x, 4, 3, 1).unwrap();
    let y = net.conv("b", h, 3, 1, 1, 1).unwrap();
    let params = net.parameters();
    let init = net.init(7).unwrap();
    drop(net);
    let loss = g.mse_loss(y, t).unwrap();
    let loss = g.reshape(loss, &[]).unwrap();
    g.output("loss", loss).unwrap();
    Optimizer::adam().minimize(&mut g, loss, &params).unwrap();
    (g, init)
}

fn feed(batch: usize, step: u64) -> Vec<(String, Tensor)> {
    vec![
        ("x".into(), normal([batch, 2, 4, 4], 100 + step)),
        ("t".into(), normal([batch, 3, 4, 4], 200 + step)),
        (percept::train::optimizer::LR_INPUT.into(), Tensor::from_f32([1], vec![0.01]).unwrap()),
    ]
}

fn refs(f: &[(String, Tensor)]) -> Vec<(&str, &Tensor)> {
    f.iter().map(|(n, t)| (n.as_str(), t)).collect()
}

/// The batch sizes of the steps: the family switches plans on all but one.
const BATCHES: [usize; 6] = [2, 1, 1, 3, 2, 1];

fn executors(device: Option<&std::sync::Arc<percept::Device>>) -> (Vec<AnyExecutor>, Vec<(String, Tensor)>) {
    let mut init = Vec::new();
    let members = [1, 2, 3]
        .iter()
        .map(|&b| {
            let (g, i) = model(b);
            init = i;
            AnyExecutor::new(device, &Plan::new(&g).unwrap()).unwrap()
        })
        .collect();
    (members, init)
}

/// Every persistent value after the steps, through the family and by hand.
type Values = Vec<(String, Tensor)>;

fn both_ways(device: Option<&std::sync::Arc<percept::Device>>) -> (Values, Values, Vec<f32>) {
    let (members, init) = executors(device);
    let mut family = PlanFamily::new(members).unwrap();
    set_values(&mut family, &init).unwrap();
    let mut losses = Vec::new();
    for (s, &b) in BATCHES.iter().enumerate() {
        let out = family.run(&refs(&feed(b, s as u64))).unwrap();
        losses.push(out.get("loss").unwrap().as_f32().unwrap()[0]);
    }
    let through_family = checkpoint_of(&family, &Default::default()).unwrap().tensors.into_iter().collect();

    let (mut by_hand, _) = executors(device);
    set_values(&mut by_hand[0], &init).unwrap();
    let mut holder = 0;
    for (s, &b) in BATCHES.iter().enumerate() {
        let i = b - 1;
        if i != holder {
            let ck = checkpoint_of(&by_hand[holder], &Default::default()).unwrap();
            load_into(&mut by_hand[i], &ck).unwrap();
            holder = i;
        }
        by_hand[i].run(&refs(&feed(b, s as u64))).unwrap();
    }
    let manual = checkpoint_of(&by_hand[holder], &Default::default()).unwrap().tensors.into_iter().collect();
    (through_family, manual, losses)
}

fn assert_same_bits(a: &[(String, Tensor)], b: &[(String, Tensor)], what: &str) {
    assert_eq!(a.len(), b.len());
    for ((na, ta), (nb, tb)) in a.iter().zip(b) {
        assert_eq!(na, nb);
        let (x, y) = (ta.to_gpu_bytes(), tb.to_gpu_bytes());
        assert!(x == y, "{what}: '{na}' differs between the family and the values moved by hand");
    }
}

#[test]
fn training_through_a_family_equals_moving_the_values_by_hand() {
    let (family, manual, losses) = both_ways(None);
    assert_same_bits(&family, &manual, "cpu");
    // The values did move: the Adam step counter counts every step of every plan.
    let step =
        family.iter().find(|(n, _)| n == percept::train::optimizer::STEP_STATE).expect("the step counter persists");
    assert_eq!(step.1.as_u32().unwrap()[0] as usize, BATCHES.len());
    assert!(losses.iter().all(|l| l.is_finite()));
    if let Some(dev) = common::device() {
        let (gpu_family, gpu_manual, gpu_losses) = both_ways(Some(&dev));
        // The GPU family copies buffer to buffer; by hand goes through the host: same bits.
        assert_same_bits(&gpu_family, &gpu_manual, "gpu");
        for (c, g) in losses.iter().zip(&gpu_losses) {
            assert!((c - g).abs() <= 1e-4 * c.abs().max(1.0), "losses cpu {c} vs gpu {g}");
        }
    }
}

#[test]
fn a_family_refuses_plans_of_different_models_and_unknown_shapes() {
    let (a, _) = model(1);
    let mut g = Graph::new();
    let x = g.input("x", DType::F32, [1, 2, 4, 4]).unwrap();
    let mut net = Net::new(&mut g, true);
    let y = net.conv("other", x, 3, 1, 1, 1).unwrap();
    drop(net);
    g.output("y", y).unwrap();
    let members = vec![
        AnyExecutor::new(None, &Plan::new(&a).unwrap()).unwrap(),
        AnyExecutor::new(None, &Plan::new(&g).unwrap()).unwrap(),
    ];
    let err = PlanFamily::new(members).err().expect("different models are refused").to_string();
    assert!(err.contains("must be of one model"), "{err}");

    let (members, init) = executors(None);
    let mut family = PlanFamily::new(members).unwrap();
    set_values(&mut family, &init).unwrap();
    let err = family.run(&refs(&feed(4, 0))).map(|_| ()).expect_err("batch 4 has no plan").to_string();
    assert!(err.contains("no plan of the family takes these inputs") && err.contains("x "), "{err}");
}
