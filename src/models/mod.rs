//! Models built from layers and ops, with their training and evaluation.

pub mod digits_mlp;
pub mod fusionvae;
pub mod mv6d;
pub mod pillarflownet;
