//! Deterministic inputs for conformance samples and tests (Philox-based, so
//! the same on every machine).

use crate::rng::RngStream;
use crate::tensor::{Shape, Tensor};

/// Uniform floats in [lo, hi).
pub fn uniform(shape: impl Into<Shape>, lo: f32, hi: f32, seed: u64) -> Tensor {
    let shape = shape.into();
    let v = RngStream::new(seed, 0xDA7A).uniform(shape.numel());
    Tensor::from_f32(shape, v.into_iter().map(|u| lo + (hi - lo) * u).collect()).expect("numel matches")
}

/// Standard normal floats.
pub fn normal(shape: impl Into<Shape>, seed: u64) -> Tensor {
    let shape = shape.into();
    let v = RngStream::new(seed, 0xDA7B).normal(shape.numel());
    Tensor::from_f32(shape, v).expect("numel matches")
}

/// Integers uniform in [lo, hi).
pub fn ints(shape: impl Into<Shape>, lo: i32, hi: i32, seed: u64) -> Tensor {
    let shape = shape.into();
    let r = RngStream::new(seed, 0xDA7C);
    let span = (hi as i64 - lo as i64).max(1) as u64;
    let v = (0..shape.numel() as u64).map(|i| (lo as i64 + (r.word(i) as u64 % span) as i64) as i32).collect();
    Tensor::from_i32(shape, v).expect("numel matches")
}

/// Unsigned integers uniform in [0, hi).
pub fn uints(shape: impl Into<Shape>, hi: u32, seed: u64) -> Tensor {
    let shape = shape.into();
    let r = RngStream::new(seed, 0xDA7D);
    let v = (0..shape.numel() as u64).map(|i| r.word(i) % hi.max(1)).collect();
    Tensor::from_u32(shape, v).expect("numel matches")
}

/// The floats that break kernels: signed zeros, infinities, NaN, the largest
/// and smallest normals, and ordinary values around them.
pub fn extremes() -> Tensor {
    let v = vec![
        0.0,
        -0.0,
        1.0,
        -1.0,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::NAN,
        f32::MAX,
        -f32::MAX,
        f32::MIN_POSITIVE,
        -f32::MIN_POSITIVE,
        1e30,
        -1e30,
        1e-30,
        -1e-30,
        88.0,
        -88.0,
        100.0,
        -100.0,
        0.5,
        -0.5,
        3.0,
        -3.0,
        1e-7,
    ];
    let n = v.len();
    Tensor::from_f32([n], v).expect("numel matches")
}
