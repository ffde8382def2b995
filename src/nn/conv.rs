//! torch.nn.Conv2d and torch.nn.ConvTranspose2d as graph layers, with
//! PyTorch's parameter names (`<name>.weight`, `<name>.bias`), shapes and
//! default initialisation (kaiming_uniform with a = sqrt(5): uniform in
//! +-1/sqrt(fan_in), the bias too).

use super::module::{Module, uniform_init};
use crate::Result;
use crate::graph::{Graph, ValueId};
use crate::ops::conv::ConvGeom;
use crate::tensor::{DType, Tensor};

#[derive(Clone, Debug)]
pub struct Conv2d {
    pub name: String,
    pub geom: ConvGeom,
    pub weight: ValueId,
    pub bias: Option<ValueId>,
}

impl Conv2d {
    /// Conv2d(in, out, kernel, geom, bias): weight [out, in / groups, kh, kw].
    pub fn new(
        g: &mut Graph,
        name: &str,
        in_channels: usize,
        out_channels: usize,
        kernel: [usize; 2],
        geom: ConvGeom,
        bias: bool,
    ) -> Result<Conv2d> {
        let weight = g.parameter(
            &format!("{name}.weight"),
            DType::F32,
            [out_channels, in_channels / geom.groups.max(1), kernel[0], kernel[1]],
        )?;
        let bias = if bias { Some(g.parameter(&format!("{name}.bias"), DType::F32, [out_channels])?) } else { None };
        Ok(Conv2d { name: name.to_string(), geom, weight, bias })
    }
    pub fn forward(&self, g: &mut Graph, x: ValueId) -> Result<ValueId> {
        g.conv2d(x, self.weight, self.bias, self.geom)
    }
    pub fn parameters(&self) -> Vec<ValueId> {
        std::iter::once(self.weight).chain(self.bias).collect()
    }
    /// fan_in = in / groups * kh * kw.
    pub fn init(&self, g: &Graph, seed: u64, stream: u32) -> Result<Vec<(String, Tensor)>> {
        let ws = g.shape(self.weight).clone();
        let fan_in = ws.dims()[1] * ws.dims()[2] * ws.dims()[3];
        let bound = 1.0 / (fan_in as f32).sqrt();
        let mut v = vec![(format!("{}.weight", self.name), uniform_init(ws.clone(), bound, seed, 2 * stream)?)];
        if self.bias.is_some() {
            v.push((format!("{}.bias", self.name), uniform_init([ws.dims()[0]], bound, seed, 2 * stream + 1)?));
        }
        Ok(v)
    }
}

#[derive(Clone, Debug)]
pub struct ConvTranspose2d {
    pub name: String,
    pub geom: ConvGeom,
    pub output_padding: [usize; 2],
    pub weight: ValueId,
    pub bias: Option<ValueId>,
}

impl ConvTranspose2d {
    /// ConvTranspose2d(in, out, kernel, ...): weight [in, out / groups, kh, kw].
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        g: &mut Graph,
        name: &str,
        in_channels: usize,
        out_channels: usize,
        kernel: [usize; 2],
        geom: ConvGeom,
        output_padding: [usize; 2],
        bias: bool,
    ) -> Result<ConvTranspose2d> {
        let weight = g.parameter(
            &format!("{name}.weight"),
            DType::F32,
            [in_channels, out_channels / geom.groups.max(1), kernel[0], kernel[1]],
        )?;
        let bias = if bias { Some(g.parameter(&format!("{name}.bias"), DType::F32, [out_channels])?) } else { None };
        Ok(ConvTranspose2d { name: name.to_string(), geom, output_padding, weight, bias })
    }
    pub fn forward(&self, g: &mut Graph, x: ValueId) -> Result<ValueId> {
        g.conv_transpose2d(x, self.weight, self.bias, self.geom, self.output_padding)
    }
    pub fn parameters(&self) -> Vec<ValueId> {
        std::iter::once(self.weight).chain(self.bias).collect()
    }
    /// PyTorch computes fan_in from weight dim 1: out / groups * kh * kw.
    pub fn init(&self, g: &Graph, seed: u64, stream: u32) -> Result<Vec<(String, Tensor)>> {
        let ws = g.shape(self.weight).clone();
        let fan_in = ws.dims()[1] * ws.dims()[2] * ws.dims()[3];
        let bound = 1.0 / (fan_in as f32).sqrt();
        let out = ws.dims()[1] * self.geom.groups;
        let mut v = vec![(format!("{}.weight", self.name), uniform_init(ws, bound, seed, 2 * stream)?)];
        if self.bias.is_some() {
            v.push((format!("{}.bias", self.name), uniform_init([out], bound, seed, 2 * stream + 1)?));
        }
        Ok(v)
    }
}

impl Module for Conv2d {
    fn name(&self) -> &str {
        &self.name
    }
    fn parameters(&self) -> Vec<ValueId> {
        Conv2d::parameters(self)
    }
    fn initial_values(&self, g: &Graph, seed: u64, stream: u32) -> Result<Vec<(String, Tensor)>> {
        self.init(g, seed, stream)
    }
}

impl Module for ConvTranspose2d {
    fn name(&self) -> &str {
        &self.name
    }
    fn parameters(&self) -> Vec<ValueId> {
        ConvTranspose2d::parameters(self)
    }
    fn initial_values(&self, g: &Graph, seed: u64, stream: u32) -> Result<Vec<(String, Tensor)>> {
        self.init(g, seed, stream)
    }
}
