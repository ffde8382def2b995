//! A layer collector for models with many layers: each call declares a layer
//! in the graph under a dotted PyTorch-style name, applies it at once and
//! remembers it, so that the model's parameters and their initial values
//! come from one list. Also the NVAE residual cells FusionVAE is made of.

use crate::graph::{Graph, ValueId};
use crate::nn::{BatchNorm2d, Conv2d, ConvTranspose2d, SqueezeExcitation};
use crate::ops::conv::ConvGeom;
use crate::tensor::{DType, Tensor};
use crate::Result;

enum Layer {
    Conv(Conv2d),
    ConvT(ConvTranspose2d),
    Bn(BatchNorm2d),
    Se(SqueezeExcitation),
    /// A free parameter initialised to zeros (FusionVAE's top vector h).
    Zeros(String, ValueId),
}

pub struct Net<'g> {
    pub g: &'g mut Graph,
    /// Batch norm uses batch statistics (and updates running ones) when training.
    pub training: bool,
    layers: Vec<Layer>,
}

/// A stable stream number per layer name, so init does not depend on layer order.
fn stream_of(name: &str) -> u32 {
    let h = name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x100_0000_01b3));
    (h ^ (h >> 32)) as u32 & 0x3fff_ffff
}

impl<'g> Net<'g> {
    pub fn new(g: &'g mut Graph, training: bool) -> Net<'g> {
        Net { g, training, layers: Vec::new() }
    }

    pub fn channels(&self, x: ValueId) -> usize {
        self.g.shape(x).dims()[1]
    }

    /// A k x k convolution with 'same' padding (for odd k) and the given stride and groups.
    pub fn conv(&mut self, name: &str, x: ValueId, out: usize, k: usize, stride: usize, groups: usize) -> Result<ValueId> {
        let cin = self.channels(x);
        let geom = ConvGeom { stride: [stride; 2], padding: [k / 2; 2], dilation: [1, 1], groups };
        let c = Conv2d::new(self.g, name, cin, out, [k, k], geom, true)?;
        let y = c.forward(self.g, x)?;
        self.layers.push(Layer::Conv(c));
        Ok(y)
    }

    /// A 2x2 stride-2 transposed convolution: doubles the resolution.
    pub fn up(&mut self, name: &str, x: ValueId, out: usize) -> Result<ValueId> {
        let cin = self.channels(x);
        let geom = ConvGeom { stride: [2, 2], ..ConvGeom::default() };
        let c = ConvTranspose2d::new(self.g, name, cin, out, [2, 2], geom, [0, 0], true)?;
        let y = c.forward(self.g, x)?;
        self.layers.push(Layer::ConvT(c));
        Ok(y)
    }

    pub fn bn(&mut self, name: &str, x: ValueId) -> Result<ValueId> {
        let c = self.channels(x);
        let bn = BatchNorm2d::new(self.g, name, c, self.training)?;
        let y = bn.forward(self.g, x)?;
        self.layers.push(Layer::Bn(bn));
        Ok(y)
    }

    /// Squeeze-and-excitation with NVAE's reduction (channels / 16, at least 4).
    pub fn se(&mut self, name: &str, x: ValueId) -> Result<ValueId> {
        let c = self.channels(x);
        let se = SqueezeExcitation::new(self.g, name, c, (c / 16).max(4))?;
        let y = se.forward(self.g, x)?;
        self.layers.push(Layer::Se(se));
        Ok(y)
    }

    pub fn zeros_parameter(&mut self, name: &str, shape: &[usize]) -> Result<ValueId> {
        let v = self.g.parameter(name, DType::F32, shape.to_vec())?;
        self.layers.push(Layer::Zeros(name.to_string(), v));
        Ok(v)
    }

    /// NVAE encoder cell: x + 0.1 SE(conv3(swish(BN(conv3(swish(BN(x))))))).
    pub fn encoder_cell(&mut self, name: &str, x: ValueId) -> Result<ValueId> {
        let c = self.channels(x);
        let t = self.bn(&format!("{name}.bn0"), x)?;
        let t = self.g.silu(t)?;
        let t = self.conv(&format!("{name}.conv0"), t, c, 3, 1, 1)?;
        let t = self.bn(&format!("{name}.bn1"), t)?;
        let t = self.g.silu(t)?;
        let t = self.conv(&format!("{name}.conv1"), t, c, 3, 1, 1)?;
        let t = self.se(&format!("{name}.se"), t)?;
        self.residual(x, t)
    }

    /// NVAE generator cell: BN, 1x1 expand, BN, swish, depthwise 5x5, BN,
    /// swish, 1x1 project, BN, SE; added to x with weight 0.1.
    pub fn decoder_cell(&mut self, name: &str, x: ValueId, expand: usize) -> Result<ValueId> {
        let c = self.channels(x);
        let e = c * expand;
        let t = self.bn(&format!("{name}.bn0"), x)?;
        let t = self.conv(&format!("{name}.expand"), t, e, 1, 1, 1)?;
        let t = self.bn(&format!("{name}.bn1"), t)?;
        let t = self.g.silu(t)?;
        let t = self.conv(&format!("{name}.depthwise"), t, e, 5, 1, e)?;
        let t = self.bn(&format!("{name}.bn2"), t)?;
        let t = self.g.silu(t)?;
        let t = self.conv(&format!("{name}.project"), t, c, 1, 1, 1)?;
        let t = self.bn(&format!("{name}.bn3"), t)?;
        let t = self.se(&format!("{name}.se"), t)?;
        self.residual(x, t)
    }

    fn residual(&mut self, x: ValueId, t: ValueId) -> Result<ValueId> {
        let k = self.g.scalar(0.1)?;
        let t = self.g.mul(t, k)?;
        self.g.add(x, t)
    }

    /// Every trainable parameter, in declaration order.
    pub fn parameters(&self) -> Vec<ValueId> {
        let mut v = Vec::new();
        for l in &self.layers {
            match l {
                Layer::Conv(c) => v.extend(c.parameters()),
                Layer::ConvT(c) => v.extend(c.parameters()),
                Layer::Bn(b) => v.extend(b.parameters()),
                Layer::Se(s) => v.extend(s.parameters()),
                Layer::Zeros(_, p) => v.push(*p),
            }
        }
        v
    }

    /// Initial parameters and state (PyTorch's defaults) from the seed.
    pub fn init(&self, seed: u64) -> Result<Vec<(String, Tensor)>> {
        let mut v = Vec::new();
        for l in &self.layers {
            match l {
                Layer::Conv(c) => v.extend(c.init(self.g, seed, stream_of(&c.name))?),
                Layer::ConvT(c) => v.extend(c.init(self.g, seed, stream_of(&c.name))?),
                Layer::Bn(b) => {
                    v.extend(b.init()?);
                    v.extend(b.init_state()?);
                }
                Layer::Se(s) => v.extend(s.init(self.g, seed, stream_of(&s.name))?),
                Layer::Zeros(name, p) => v.push((name.clone(), Tensor::from_f32(self.g.shape(*p).clone(), vec![0.0; self.g.shape(*p).numel()])?)),
            }
        }
        Ok(v)
    }
}
