//! Layers made of ops, with PyTorch-compatible parameter names and
//! initialisation, so that weights move between percept and PyTorch by name.

pub mod linear;

pub use linear::Linear;
