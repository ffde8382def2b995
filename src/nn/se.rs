//! Squeeze-and-Excitation (Hu et al. 2018) as torchvision.ops.SqueezeExcitation:
//! global average pool, `<name>.fc1` (1x1 conv C -> squeeze), ReLU, `<name>.fc2`
//! (1x1 conv squeeze -> C), sigmoid, then the input scaled per channel.
//! Parameter names and shapes match torchvision's, so its weights load by name.

use super::conv::Conv2d;
use super::module::Module;
use crate::Result;
use crate::graph::{Graph, ValueId};
use crate::ops::conv::ConvGeom;
use crate::ops::se::SeGate;
use crate::tensor::{DType, Tensor};

#[derive(Clone, Debug)]
pub struct SqueezeExcitation {
    pub name: String,
    pub fc1: Conv2d,
    pub fc2: Conv2d,
}

impl SqueezeExcitation {
    pub fn new(g: &mut Graph, name: &str, channels: usize, squeeze_channels: usize) -> Result<SqueezeExcitation> {
        let fc1 =
            Conv2d::new(g, &format!("{name}.fc1"), channels, squeeze_channels, [1, 1], ConvGeom::default(), true)?;
        let fc2 =
            Conv2d::new(g, &format!("{name}.fc2"), squeeze_channels, channels, [1, 1], ConvGeom::default(), true)?;
        Ok(SqueezeExcitation { name: name.to_string(), fc1, fc2 })
    }
    /// x [N, C, H, W] -> x * sigmoid(fc2(relu(fc1(mean_hw(x))))). The pooling
    /// and the gate are one `se_gate` node (one dispatch forward, two
    /// backward) where its fused kernels take the sizes, else the chain of
    /// layers (the same parameters either way).
    pub fn forward(&self, g: &mut Graph, x: ValueId) -> Result<ValueId> {
        let d = g.shape(x).dims().to_vec();
        let squeeze = g.shape(self.fc1.weight).dims()[0];
        if let (Some(b1), Some(b2)) = (self.fc1.bias, self.fc2.bias)
            && d.len() == 4
            && g.dtype(x) == DType::F32
            && SeGate::fits(d[0], d[1], squeeze, d[2] * d[3])
        {
            let (gate, _) = g.se_gate(x, self.fc1.weight, b1, self.fc2.weight, b2)?;
            return g.mul(x, gate);
        }
        let s = g.global_avg_pool2d(x)?;
        let s = self.fc1.forward(g, s)?;
        let s = g.relu(s)?;
        let s = self.fc2.forward(g, s)?;
        let s = g.sigmoid(s)?;
        g.mul(x, s)
    }
    pub fn parameters(&self) -> Vec<ValueId> {
        self.fc1.parameters().into_iter().chain(self.fc2.parameters()).collect()
    }
    pub fn init(&self, g: &Graph, seed: u64, stream: u32) -> Result<Vec<(String, Tensor)>> {
        let mut v = self.fc1.init(g, seed, 2 * stream)?;
        v.extend(self.fc2.init(g, seed, 2 * stream + 1)?);
        Ok(v)
    }
}

impl Module for SqueezeExcitation {
    fn name(&self) -> &str {
        &self.name
    }
    fn parameters(&self) -> Vec<ValueId> {
        SqueezeExcitation::parameters(self)
    }
    fn initial_values(&self, g: &Graph, seed: u64, stream: u32) -> Result<Vec<(String, Tensor)>> {
        self.init(g, seed, stream)
    }
}
