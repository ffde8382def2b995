//! Layers made of ops, with PyTorch-compatible parameter names and
//! initialisation, so that weights move between percept and PyTorch by name.
//! Each layer declares its parameters (and state) in the graph when built,
//! appends its ops in `forward`, and gives its initial values in `init`.

pub mod collector;
pub mod conv;
pub mod linear;
pub mod module;
pub mod norm;
pub mod pillar;
pub mod se;

pub use collector::Net;
pub use conv::{Conv2d, ConvTranspose2d};
pub use linear::Linear;
pub use module::{FilledParameter, Module, uniform_init};
pub use norm::BatchNorm2d;
pub use pillar::PillarFeatureNet;
pub use se::SqueezeExcitation;
