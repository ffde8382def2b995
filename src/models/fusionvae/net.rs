//! The NVAE residual cells FusionVAE is made of, as blocks of the layer
//! collector (`crate::nn::collector::Net`).

use crate::Result;
use crate::graph::ValueId;
use crate::nn::collector::Net;

impl Net<'_> {
    /// NVAE encoder cell: x + 0.1 SE(conv3(swish(BN(conv3(swish(BN(x))))))).
    pub fn encoder_cell(&mut self, name: &str, x: ValueId) -> Result<ValueId> {
        let c = self.channels(x);
        self.scoped(name, |net| {
            let t = net.bn("bn0", x)?;
            let t = net.g.silu(t)?;
            let t = net.conv("conv0", t, c, 3, 1, 1)?;
            let t = net.bn("bn1", t)?;
            let t = net.g.silu(t)?;
            let t = net.conv("conv1", t, c, 3, 1, 1)?;
            let t = net.se("se", t)?;
            net.residual(x, t)
        })
    }

    /// NVAE generator cell: BN, 1x1 expand, BN, swish, depthwise 5x5, BN,
    /// swish, 1x1 project, BN, SE; added to x with weight 0.1.
    pub fn decoder_cell(&mut self, name: &str, x: ValueId, expand: usize) -> Result<ValueId> {
        let c = self.channels(x);
        let e = c * expand;
        self.scoped(name, |net| {
            let t = net.bn("bn0", x)?;
            let t = net.conv("expand", t, e, 1, 1, 1)?;
            let t = net.bn("bn1", t)?;
            let t = net.g.silu(t)?;
            let t = net.conv("depthwise", t, e, 5, 1, e)?;
            let t = net.bn("bn2", t)?;
            let t = net.g.silu(t)?;
            let t = net.conv("project", t, c, 1, 1, 1)?;
            let t = net.bn("bn3", t)?;
            let t = net.se("se", t)?;
            net.residual(x, t)
        })
    }

    fn residual(&mut self, x: ValueId, t: ValueId) -> Result<ValueId> {
        let k = self.g.scalar(0.1)?;
        let t = self.g.mul(t, k)?;
        self.g.add(x, t)
    }
}
