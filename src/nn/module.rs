//! What every layer is to the collector (`Net`): a name, its trainable
//! parameters and its initial values. One trait instead of a match per layer
//! kind, so a new layer needs no change to the collector.

use crate::Result;
use crate::graph::{Graph, ValueId};
use crate::tensor::{DType, Tensor};

pub trait Module {
    /// The layer's dotted, PyTorch-style name: its values are `<name>.weight`, ...
    fn name(&self) -> &str;
    /// Trainable parameters, in declaration order.
    fn parameters(&self) -> Vec<ValueId>;
    /// Initial values of its parameters and state (PyTorch's defaults), drawn
    /// from Philox (`seed`, `stream`) where they are random.
    fn initial_values(&self, g: &Graph, seed: u64, stream: u32) -> Result<Vec<(String, Tensor)>>;
}

/// A free parameter filled with one value (FusionVAE's top vector h,
/// PillarFlowNet's uncertainty weights).
pub struct FilledParameter {
    pub name: String,
    pub value: ValueId,
    pub fill: f32,
}

impl FilledParameter {
    pub fn new(g: &mut Graph, name: &str, shape: &[usize], fill: f32) -> Result<FilledParameter> {
        Ok(FilledParameter { name: name.to_string(), value: g.parameter(name, DType::F32, shape.to_vec())?, fill })
    }
}

impl Module for FilledParameter {
    fn name(&self) -> &str {
        &self.name
    }
    fn parameters(&self) -> Vec<ValueId> {
        vec![self.value]
    }
    fn initial_values(&self, g: &Graph, _seed: u64, _stream: u32) -> Result<Vec<(String, Tensor)>> {
        let shape = g.shape(self.value).clone();
        let n = shape.numel();
        Ok(vec![(self.name.clone(), Tensor::from_f32(shape, vec![self.fill; n])?)])
    }
}

/// Uniform in (-bound, bound) from Philox (seed, stream): PyTorch's default
/// initialisation of linear and convolution layers (kaiming_uniform with
/// a = sqrt(5) gives bound = 1/sqrt(fan_in), the bias too).
pub fn uniform_init(shape: impl Into<crate::tensor::Shape>, bound: f32, seed: u64, stream: u32) -> Result<Tensor> {
    let shape = shape.into();
    let v = crate::rng::RngStream::new(seed, stream)
        .uniform(shape.numel())
        .into_iter()
        .map(|u| (2.0 * u - 1.0) * bound)
        .collect();
    Tensor::from_f32(shape, v)
}
