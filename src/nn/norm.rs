//! torch.nn.BatchNorm2d as a graph layer: parameters `<name>.weight` (ones)
//! and `<name>.bias` (zeros), state `<name>.running_mean` (zeros) and
//! `<name>.running_var` (ones). A training graph uses batch statistics and
//! updates the running ones in place; an evaluation graph reads them.

use super::module::Module;
use crate::Result;
use crate::graph::{Graph, ValueId};
use crate::ops::norm::BatchNorm2d as BatchNormOp;
use crate::tensor::{DType, Tensor};

#[derive(Clone, Debug)]
pub struct BatchNorm2d {
    pub name: String,
    pub channels: usize,
    pub op: BatchNormOp,
    pub weight: ValueId,
    pub bias: ValueId,
    pub running_mean: ValueId,
    pub running_var: ValueId,
}

impl BatchNorm2d {
    /// `training` chooses batch statistics (and running-stat updates) or running statistics.
    pub fn new(g: &mut Graph, name: &str, channels: usize, training: bool) -> Result<BatchNorm2d> {
        Ok(BatchNorm2d {
            name: name.to_string(),
            channels,
            op: BatchNormOp { training, ..BatchNormOp::default() },
            weight: g.parameter(&format!("{name}.weight"), DType::F32, [channels])?,
            bias: g.parameter(&format!("{name}.bias"), DType::F32, [channels])?,
            running_mean: g.state(&format!("{name}.running_mean"), DType::F32, [channels])?,
            running_var: g.state(&format!("{name}.running_var"), DType::F32, [channels])?,
        })
    }
    pub fn forward(&self, g: &mut Graph, x: ValueId) -> Result<ValueId> {
        g.batch_norm2d(x, self.weight, self.bias, self.running_mean, self.running_var, self.op)
    }
    pub fn parameters(&self) -> Vec<ValueId> {
        vec![self.weight, self.bias]
    }
    /// PyTorch's initial values: weight 1, bias 0.
    pub fn init(&self) -> Result<Vec<(String, Tensor)>> {
        Ok(vec![
            (format!("{}.weight", self.name), Tensor::from_f32([self.channels], vec![1.0; self.channels])?),
            (format!("{}.bias", self.name), Tensor::from_f32([self.channels], vec![0.0; self.channels])?),
        ])
    }
    /// Initial state: running mean 0, running variance 1.
    pub fn init_state(&self) -> Result<Vec<(String, Tensor)>> {
        Ok(vec![
            (format!("{}.running_mean", self.name), Tensor::from_f32([self.channels], vec![0.0; self.channels])?),
            (format!("{}.running_var", self.name), Tensor::from_f32([self.channels], vec![1.0; self.channels])?),
        ])
    }
}

impl Module for BatchNorm2d {
    fn name(&self) -> &str {
        &self.name
    }
    fn parameters(&self) -> Vec<ValueId> {
        BatchNorm2d::parameters(self)
    }
    /// Parameters, then the running statistics (nothing random).
    fn initial_values(&self, _g: &Graph, _seed: u64, _stream: u32) -> Result<Vec<(String, Tensor)>> {
        Ok(self.init()?.into_iter().chain(self.init_state()?).collect())
    }
}
