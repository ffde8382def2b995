//! percept: a GPU compute engine whose every operator is a hand-written WGSL
//! compute shader, scheduled by a static graph executor and checked against a
//! plain-Rust CPU reference. See README.md and DESIGN.md.

// The CPU references index several arrays with one loop variable, as the
// kernels they mirror do; the op tables are literal tuples of shapes.
#![allow(clippy::needless_range_loop, clippy::type_complexity)]

pub mod error;
pub use error::{Error, Result};

pub mod bench;
pub mod conformance;
pub mod data;
pub mod device;
pub mod fsutil;
pub mod graph;
pub mod metrics;
pub mod models;
pub mod nn;
pub mod npy;
pub mod ops;
pub mod progress;
pub mod rng;
pub mod shader_codes;
pub mod shaders;
pub mod tensor;
pub mod train;
pub mod viz;

pub use device::Device;
pub use graph::{CpuExecutor, GpuExecutor, Graph, Outputs, Plan, PlanOptions, ValueId};
pub use tensor::{DType, Data, Shape, Tensor, TensorInfo};

// The README's code blocks run as doctests, so the embedding example there cannot rot.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
mod readme {}
