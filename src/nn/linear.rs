//! A fully connected layer, torch.nn.Linear: y = x W^T + b with W [out, in]
//! (`<name>.weight`) and b [out] (`<name>.bias`).

use super::module::{Module, uniform_init};
use crate::Result;
use crate::graph::{Graph, ValueId};
use crate::tensor::{DType, Tensor};

#[derive(Clone, Debug)]
pub struct Linear {
    pub name: String,
    pub in_features: usize,
    pub out_features: usize,
    pub weight: ValueId,
    pub bias: Option<ValueId>,
}

impl Linear {
    /// Declares the layer's parameters in `g`.
    pub fn new(g: &mut Graph, name: &str, in_features: usize, out_features: usize, bias: bool) -> Result<Linear> {
        let weight = g.parameter(&format!("{name}.weight"), DType::F32, [out_features, in_features])?;
        let bias = if bias { Some(g.parameter(&format!("{name}.bias"), DType::F32, [out_features])?) } else { None };
        Ok(Linear { name: name.to_string(), in_features, out_features, weight, bias })
    }

    /// y = x W^T + b for x [.., in] (the `linear` op).
    pub fn forward(&self, g: &mut Graph, x: ValueId) -> Result<ValueId> {
        g.linear(x, self.weight, self.bias)
    }

    pub fn parameters(&self) -> Vec<ValueId> {
        std::iter::once(self.weight).chain(self.bias).collect()
    }

    /// PyTorch's default initialisation: weight and bias uniform in
    /// (-1/sqrt(in), 1/sqrt(in)) (kaiming_uniform with a = sqrt(5)), drawn
    /// from Philox (seed, stream) so that it is reproducible everywhere.
    pub fn init(&self, seed: u64, stream: u32) -> Result<Vec<(String, Tensor)>> {
        let bound = 1.0 / (self.in_features as f32).sqrt();
        let (o, i) = (self.out_features, self.in_features);
        let mut out = vec![(format!("{}.weight", self.name), uniform_init([o, i], bound, seed, 2 * stream)?)];
        if self.bias.is_some() {
            out.push((format!("{}.bias", self.name), uniform_init([o], bound, seed, 2 * stream + 1)?));
        }
        Ok(out)
    }
}

impl Module for Linear {
    fn name(&self) -> &str {
        &self.name
    }
    fn parameters(&self) -> Vec<ValueId> {
        Linear::parameters(self)
    }
    fn initial_values(&self, _g: &Graph, seed: u64, stream: u32) -> Result<Vec<(String, Tensor)>> {
        self.init(seed, stream)
    }
}
