//! The pillar feature net of PointPillars (Lang et al. 2019) as PillarFlowNet
//! uses it (dissertation ch. 3.3.1): per point, linear (9 -> C, no bias),
//! batch norm (eps 1e-3, momentum 0.01, as OpenPCDet's PFNLayer), ReLU; then
//! the per-pillar maximum scattered into the BEV pseudo-image [C, ny, nx]
//! (`pillar_scatter_max`). Names follow OpenPCDet: `<name>.linear.weight`,
//! `<name>.norm.{weight, bias, running_mean, running_var}`.
//!
//! Batch statistics run over every point of the sweep; out-of-range and
//! dropped points carry zero features (as OpenPCDet's zero-padded pillar
//! slots do) and are masked out of the maximum.

use super::module::Module;
use super::{BatchNorm2d, Linear};
use crate::Result;
use crate::graph::{Graph, ValueId};
use crate::ops::norm::BatchNorm2d as BatchNormOp;
use crate::tensor::Tensor;

#[derive(Clone, Debug)]
pub struct PillarFeatureNet {
    pub name: String,
    pub linear: Linear,
    pub norm: BatchNorm2d,
    pub nx: usize,
    pub ny: usize,
}

impl PillarFeatureNet {
    /// 9 input features (see `pillarize`) to `channels` (64 in PillarFlowNet).
    pub fn new(
        g: &mut Graph,
        name: &str,
        channels: usize,
        nx: usize,
        ny: usize,
        training: bool,
    ) -> Result<PillarFeatureNet> {
        let linear = Linear::new(g, &format!("{name}.linear"), 9, channels, false)?;
        let mut norm = BatchNorm2d::new(g, &format!("{name}.norm"), channels, training)?;
        norm.op = BatchNormOp { eps: 1e-3, momentum: 0.01, training };
        Ok(PillarFeatureNet { name: name.to_string(), linear, norm, nx, ny })
    }

    /// features [N, 9] and pillar [N] (from `pillarize`) -> BEV [C, ny, nx].
    /// Channels first throughout: h^T = W features^T [C, N] is what the
    /// batch norm over points needs ([1, C, N, 1], a view) and what the
    /// scatter reads, so no transpose is ever copied.
    pub fn forward(&self, g: &mut Graph, features: ValueId, pillar: ValueId) -> Result<ValueId> {
        let n = g.shape(features).dims()[0] as i64;
        let c = self.linear.out_features as i64;
        let h = g.matmul_t(self.linear.weight, features, false, true)?;
        let t = g.reshape(h, &[1, c, n, 1])?;
        let t = self.norm.forward(g, t)?;
        let t = g.relu(t)?;
        let t = g.reshape(t, &[c, n])?;
        g.pillar_scatter_max_cf(t, pillar, self.nx, self.ny)
    }

    pub fn parameters(&self) -> Vec<ValueId> {
        self.linear.parameters().into_iter().chain(self.norm.parameters()).collect()
    }

    pub fn init(&self, seed: u64, stream: u32) -> Result<Vec<(String, Tensor)>> {
        let mut v = self.linear.init(seed, stream)?;
        v.extend(self.norm.init()?);
        Ok(v)
    }

    pub fn init_state(&self) -> Result<Vec<(String, Tensor)>> {
        self.norm.init_state()
    }
}

impl Module for PillarFeatureNet {
    fn name(&self) -> &str {
        &self.name
    }
    fn parameters(&self) -> Vec<ValueId> {
        PillarFeatureNet::parameters(self)
    }
    /// The linear layer's weights, the norm's, then its running statistics.
    fn initial_values(&self, _g: &Graph, seed: u64, stream: u32) -> Result<Vec<(String, Tensor)>> {
        Ok(self.init(seed, stream)?.into_iter().chain(self.init_state()?).collect())
    }
}
