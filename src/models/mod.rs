//! Models built from layers and ops, with their training and evaluation.

pub mod cli_support;
pub mod digits_mlp;
pub mod fusionvae;
pub mod mv6d;
pub mod pillarflownet;
pub mod symfm6d;

/// What a model's graph is built for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Purpose {
    Train,
    Infer,
}

/// A model's graph with its parameter count, initial values and stages.
pub struct Built {
    pub graph: crate::graph::Graph,
    pub parameters: usize,
    pub init: Vec<(String, crate::tensor::Tensor)>,
    /// (first node, stage) in build order, for the per-stage timings.
    pub stages: Vec<(usize, &'static str)>,
}
