//! A layer collector for models with many layers: each call declares a layer
//! in the graph under a dotted PyTorch-style name, applies it at once and
//! remembers it, so that the model's parameters and their initial values
//! come from one list. Models add their own blocks in `impl Net` blocks of
//! their own (FusionVAE's NVAE cells, PillarFlowNet's backbone).

use super::{
    BatchNorm2d, Conv2d, ConvTranspose2d, FilledParameter, Linear, Module, PillarFeatureNet, SqueezeExcitation,
};
use crate::Result;
use crate::graph::{Graph, ValueId};
use crate::ops::conv::ConvGeom;
use crate::tensor::Tensor;

pub struct Net<'g> {
    pub g: &'g mut Graph,
    /// Batch norm uses batch statistics (and updates running ones) when training.
    pub training: bool,
    layers: Vec<Box<dyn Module>>,
    bias_overrides: Vec<(String, f32)>,
    /// The open name scopes, outermost first (`scoped`).
    scopes: Vec<String>,
}

/// A stable stream number per layer name, so init does not depend on layer order.
fn stream_of(name: &str) -> u32 {
    let h = name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x100_0000_01b3));
    (h ^ (h >> 32)) as u32 & 0x3fff_ffff
}

impl<'g> Net<'g> {
    pub fn new(g: &'g mut Graph, training: bool) -> Net<'g> {
        Net { g, training, layers: Vec::new(), bias_overrides: Vec::new(), scopes: Vec::new() }
    }

    /// Runs `build` with `name` as one more name scope: a layer `conv` built
    /// inside `scoped("enc", ..)` inside `scoped("cell1", ..)` is
    /// `cell1.enc.conv` (candle's `VarBuilder::pp`). Names, not order, choose
    /// a layer's random stream, so scopes change nothing else.
    pub fn scoped<T>(&mut self, name: &str, build: impl FnOnce(&mut Self) -> Result<T>) -> Result<T> {
        self.scopes.push(name.to_string());
        let out = build(self);
        self.scopes.pop();
        out
    }

    /// `name` inside the open scopes.
    pub fn path(&self, name: &str) -> String {
        if self.scopes.is_empty() { name.to_string() } else { format!("{}.{name}", self.scopes.join(".")) }
    }

    fn keep<M: Module + 'static>(&mut self, layer: M) {
        self.layers.push(Box::new(layer));
    }

    pub fn channels(&self, x: ValueId) -> usize {
        self.g.shape(x).dims()[1]
    }

    /// A k x k convolution with 'same' padding (for odd k) and the given stride and groups.
    pub fn conv(
        &mut self,
        name: &str,
        x: ValueId,
        out: usize,
        k: usize,
        stride: usize,
        groups: usize,
    ) -> Result<ValueId> {
        self.conv_with(name, x, out, k, stride, groups, true)
    }

    /// As `conv`, with or without a bias (none before a batch norm).
    #[allow(clippy::too_many_arguments)]
    pub fn conv_with(
        &mut self,
        name: &str,
        x: ValueId,
        out: usize,
        k: usize,
        stride: usize,
        groups: usize,
        bias: bool,
    ) -> Result<ValueId> {
        let cin = self.channels(x);
        let geom = ConvGeom { stride: [stride; 2], padding: [k / 2; 2], dilation: [1, 1], groups };
        let c = Conv2d::new(self.g, &self.path(name), cin, out, [k, k], geom, bias)?;
        let y = c.forward(self.g, x)?;
        self.keep(c);
        Ok(y)
    }

    /// A k x k convolution without bias, batch norm, ReLU: `<name>.conv`, `<name>.bn`.
    pub fn conv_bn_relu(&mut self, name: &str, x: ValueId, out: usize, k: usize, stride: usize) -> Result<ValueId> {
        self.scoped(name, |net| {
            let t = net.conv_with("conv", x, out, k, stride, 1, false)?;
            let t = net.bn("bn", t)?;
            net.g.relu(t)
        })
    }

    /// A fully connected layer on the last axis of x: x W^T + b.
    pub fn linear(&mut self, name: &str, x: ValueId, out: usize, bias: bool) -> Result<ValueId> {
        let cin = *self.g.shape(x).dims().last().unwrap_or(&1);
        let l = Linear::new(self.g, &self.path(name), cin, out, bias)?;
        let y = l.forward(self.g, x)?;
        self.keep(l);
        Ok(y)
    }

    /// A 2x2 stride-2 transposed convolution: doubles the resolution.
    pub fn up(&mut self, name: &str, x: ValueId, out: usize) -> Result<ValueId> {
        self.up_by(name, x, out, 2, true)
    }

    /// A k x k stride-k transposed convolution: k times the resolution.
    pub fn up_by(&mut self, name: &str, x: ValueId, out: usize, k: usize, bias: bool) -> Result<ValueId> {
        let cin = self.channels(x);
        let geom = ConvGeom { stride: [k, k], ..ConvGeom::default() };
        let c = ConvTranspose2d::new(self.g, &self.path(name), cin, out, [k, k], geom, [0, 0], bias)?;
        let y = c.forward(self.g, x)?;
        self.keep(c);
        Ok(y)
    }

    /// A pillar feature net (sweep features -> BEV pseudo-image).
    pub fn pillar_net(
        &mut self,
        name: &str,
        features: ValueId,
        pillar: ValueId,
        channels: usize,
        nx: usize,
        ny: usize,
    ) -> Result<ValueId> {
        let pfn = PillarFeatureNet::new(self.g, &self.path(name), channels, nx, ny, self.training)?;
        let y = pfn.forward(self.g, features, pillar)?;
        self.keep(pfn);
        Ok(y)
    }

    pub fn bn(&mut self, name: &str, x: ValueId) -> Result<ValueId> {
        let c = self.channels(x);
        let bn = BatchNorm2d::new(self.g, &self.path(name), c, self.training)?;
        let y = bn.forward(self.g, x)?;
        self.keep(bn);
        Ok(y)
    }

    /// Squeeze-and-excitation with NVAE's reduction (channels / 16, at least 4).
    pub fn se(&mut self, name: &str, x: ValueId) -> Result<ValueId> {
        let c = self.channels(x);
        let se = SqueezeExcitation::new(self.g, &self.path(name), c, (c / 16).max(4))?;
        let y = se.forward(self.g, x)?;
        self.keep(se);
        Ok(y)
    }

    pub fn zeros_parameter(&mut self, name: &str, shape: &[usize]) -> Result<ValueId> {
        self.filled_parameter(name, shape, 0.0)
    }

    pub fn filled_parameter(&mut self, name: &str, shape: &[usize], value: f32) -> Result<ValueId> {
        let p = FilledParameter::new(self.g, &self.path(name), shape, value)?;
        let v = p.value;
        self.keep(p);
        Ok(v)
    }

    /// Overrides the initial value of a layer's bias (a focal-loss prior on a classification head).
    pub fn set_bias_init(&mut self, conv_name: &str, value: f32) {
        self.bias_overrides.push((format!("{}.bias", self.path(conv_name)), value));
    }

    /// Every trainable parameter, in declaration order.
    pub fn parameters(&self) -> Vec<ValueId> {
        self.layers.iter().flat_map(|l| l.parameters()).collect()
    }

    /// Initial parameters and state (PyTorch's defaults) from the seed.
    pub fn init(&self, seed: u64) -> Result<Vec<(String, Tensor)>> {
        let mut v = Vec::new();
        for l in &self.layers {
            v.extend(l.initial_values(self.g, seed, stream_of(l.name()))?);
        }
        for (name, x) in &self.bias_overrides {
            if let Some((_, t)) = v.iter_mut().find(|(n, _)| n == name) {
                *t = Tensor::from_f32(t.shape().clone(), vec![*x; t.numel()])?;
            }
        }
        Ok(v)
    }
}
