//! The NVAE residual cells FusionVAE is made of, as blocks of the layer
//! collector (`crate::nn::collector::Net`).

use crate::Result;
use crate::graph::ValueId;
use crate::nn::collector::Net;

impl Net<'_> {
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
}
