//! Every op's conformance samples: GPU (lavapipe in CI) against the CPU reference.

mod common;

use percept::conformance;

#[test]
fn every_sample_matches_the_cpu_reference() {
    let Some(dev) = common::device() else { return };
    let results = conformance::run_all(&dev, None, |_, _, _| {}).expect("samples exist");
    let failed: Vec<String> = results
        .iter()
        .filter(|r| !r.passed())
        .map(|r| format!("{}: {}", r.name, r.failure.as_deref().unwrap_or("")))
        .collect();
    assert!(
        failed.is_empty(),
        "{} of {} samples failed on {}:\n{}",
        failed.len(),
        results.len(),
        dev.label(),
        failed.join("\n")
    );
    // Every registered op has samples.
    let ops: std::collections::BTreeSet<&str> = results.iter().map(|r| r.op).collect();
    for spec in percept::ops::registry() {
        let name = match spec.name {
            "swish" => "silu", // an alias builds the silu op
            n => n,
        };
        assert!(ops.contains(name), "op {} has no conformance samples", spec.name);
    }
}

#[test]
fn the_comparison_catches_differences() {
    use percept::Tensor;
    use percept::ops::Tol;
    let a = Tensor::from_f32([3], vec![1.0, f32::NAN, f32::INFINITY]).unwrap();
    let same = a.clone();
    assert!(conformance::compare(&a, &same, Tol::EXACT).2.is_none());
    let b = Tensor::from_f32([3], vec![1.0 + 1e-6, f32::NAN, f32::INFINITY]).unwrap();
    assert!(conformance::compare(&b, &a, Tol::EXACT).2.is_some(), "one ulp apart is not exact");
    assert!(conformance::compare(&b, &a, Tol::new(0.0, 1e-5)).2.is_none());
    let c = Tensor::from_f32([3], vec![1.0, 0.0, f32::INFINITY]).unwrap();
    assert!(conformance::compare(&c, &a, Tol::new(1.0, 1.0)).2.is_some(), "a number is not NaN");
    let d = Tensor::from_f32([3], vec![1.0, f32::NAN, f32::NEG_INFINITY]).unwrap();
    assert!(conformance::compare(&d, &a, Tol::new(1.0, 1.0)).2.is_some(), "-inf is not inf");
    let z = Tensor::from_f32([1], vec![-0.0]).unwrap();
    let pz = Tensor::from_f32([1], vec![0.0]).unwrap();
    assert!(conformance::compare(&z, &pz, Tol::EXACT).2.is_some(), "exact means equal bits");
    let wrong_shape = Tensor::from_f32([1, 3], vec![1.0, f32::NAN, f32::INFINITY]).unwrap();
    assert!(conformance::compare(&wrong_shape, &a, Tol::new(1.0, 1.0)).2.is_some());
}
