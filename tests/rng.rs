//! Philox4x32-10 against the published known answers (Random123's
//! kat_vectors), and the statistics of the float transforms.

use percept::rng::{RngStream, philox4x32_10, portable_ln, portable_sincos_2pi, portable_sqrt};

#[test]
fn philox_known_answers() {
    let cases: [([u32; 4], [u32; 2], [u32; 4]); 3] = [
        ([0, 0, 0, 0], [0, 0], [0x6627e8d5, 0xe169c58d, 0xbc57ac4c, 0x9b00dbd8]),
        ([u32::MAX; 4], [u32::MAX; 2], [0x408f276d, 0x41c83b0e, 0xa20bc7c6, 0x6d5451fd]),
        (
            [0x243f6a88, 0x85a308d3, 0x13198a2e, 0x03707344],
            [0xa4093822, 0x299f31d0],
            [0xd16cfe09, 0x94fdcceb, 0x5001e420, 0x24126ea1],
        ),
    ];
    for (ctr, key, want) in cases {
        assert_eq!(philox4x32_10(ctr, key), want, "ctr {ctr:08x?} key {key:08x?}");
    }
}

#[test]
fn portable_math_is_accurate() {
    for i in 1..=2000 {
        let a = i as f32 / 2000.0;
        let ln = (a as f64).ln();
        assert!((portable_ln(a) as f64 - ln).abs() < 2e-7 * ln.abs().max(1.0), "ln({a})");
        let s = a * 33.0;
        assert!((portable_sqrt(s) as f64 - (s as f64).sqrt()).abs() < 2e-6 * (s as f64).sqrt().max(1.0), "sqrt({s})");
        let v = (i - 1) as f32 / 2000.0;
        let (sn, cs) = portable_sincos_2pi(v);
        let t = 2.0 * std::f64::consts::PI * v as f64;
        assert!((sn as f64 - t.sin()).abs() < 3e-7 && (cs as f64 - t.cos()).abs() < 3e-7, "sincos({v})");
    }
    assert_eq!(portable_sqrt(0.0), 0.0);
    assert_eq!(portable_ln(1.0), 0.0);
}

fn moments(v: &[f32]) -> (f64, f64) {
    let n = v.len() as f64;
    let mean = v.iter().map(|&x| x as f64).sum::<f64>() / n;
    let var = v.iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / n;
    (mean, var)
}

#[test]
fn uniform_and_normal_have_the_right_moments() {
    let r = RngStream::new(42, 3);
    let u = r.uniform(200_000);
    assert!(u.iter().all(|&x| (0.0..1.0).contains(&x)));
    let (m, v) = moments(&u);
    assert!((m - 0.5).abs() < 0.005 && (v - 1.0 / 12.0).abs() < 0.002, "uniform mean {m} var {v}");
    let z = r.normal(200_000);
    assert!(z.iter().all(|x| x.is_finite()));
    let (m, v) = moments(&z);
    assert!(m.abs() < 0.01 && (v - 1.0).abs() < 0.01, "normal mean {m} var {v}");
    // Tails exist but are bounded by sqrt(-2 ln 2^-24) ~ 5.77.
    let max = z.iter().fold(0f32, |a, &x| a.max(x.abs()));
    assert!(max > 4.0 && max < 5.8, "max |z| = {max}");
}

#[test]
fn streams_seeds_and_offsets_are_independent() {
    let a = RngStream::new(1, 0).uniform(64);
    assert_ne!(a, RngStream::new(2, 0).uniform(64));
    assert_ne!(a, RngStream::new(1, 1).uniform(64));
    assert_ne!(a, RngStream { seed: 1, stream: 0, offset: 1 }.uniform(64));
    assert_eq!(a, RngStream::new(1, 0).uniform(64), "deterministic");
    // Element i does not depend on how many are drawn.
    assert_eq!(&RngStream::new(1, 0).normal(10)[..5], &RngStream::new(1, 0).normal(5)[..]);
}
