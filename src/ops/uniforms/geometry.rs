//! The uniform blocks of shaders/geometry.wgsl.

use crate::uniform_block;

uniform_block! {
    /// shaders/geometry.wgsl `Params`.
    pub struct MeanShiftParams: "Params" in "geometry" {
        b: u32,
        n: u32,
        has_mask: u32,
        blurring: u32,
        /// 1 / (2 bandwidth^2)
        inv_2bw2: f32,
        /// bandwidth^2
        bw2: f32,
        /// (bandwidth * 1e-3)^2
        stop2: f32,
        one: f32,
        /// this dispatch's iteration (ping-pong parity)
        iter: u32,
        _p0: u32,
        _p1: u32,
        _p2: u32,
    }
}

uniform_block! {
    /// shaders/geometry.wgsl `FitParams`.
    pub struct FitParams: "FitParams" in "geometry" {
        b: u32,
        k: u32,
        has_weights: u32,
        one: f32,
    }
}

uniform_block! {
    /// shaders/geometry.wgsl `PoseParams`.
    pub struct PoseParams: "PoseParams" in "geometry" {
        b: u32,
        /// model points
        pts: u32,
        symmetric: u32,
        one: f32,
    }
}

uniform_block! {
    /// shaders/geometry.wgsl `UnprojectParams`.
    pub struct UnprojectParams: "UnprojectParams" in "geometry" {
        v: u32,
        h: u32,
        w: u32,
        one: f32,
    }
}
