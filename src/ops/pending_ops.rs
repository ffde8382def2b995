//! TEMPORARY composite stand-ins for the SyMFM6D ops being written on other
//! branches (xyz_resize, pixel_knn), so the
//! model can be built and run meanwhile. Replaced by the real ops at merge.

use crate::Result;
use crate::graph::{Graph, ValueId};
use crate::tensor::DType;

impl Graph {
    pub fn xyz_resize(&mut self, x: ValueId, stride: usize) -> Result<ValueId> {
        let d = self.shape(x).dims().to_vec();
        let y = self.slice(x, 2, 0, d[2] as i64, stride as i64)?;
        self.slice(y, 3, 0, d[3] as i64, stride as i64)
    }

    pub fn pixel_knn(&mut self, points: ValueId, maps: ValueId, views: usize, k: usize) -> Result<(ValueId, ValueId)> {
        let d = self.shape(maps).dims().to_vec();
        let b = d[0] / views;
        let hw = d[2] * d[3];
        let q = self.reshape(maps, &[b as i64, views as i64, 3, hw as i64])?;
        let q = self.permute(q, &[0, 1, 3, 2])?;
        let cloud = self.reshape(q, &[b as i64, (views * hw) as i64, 3])?;
        let (idx, d2) = self.knn(points, cloud, None, k)?;
        let off = self.arange(0.0, (views * hw) as f64, b, DType::U32)?;
        let off = self.reshape(off, &[b as i64, 1, 1])?;
        let idx = self.add(idx, off)?;
        Ok((idx, d2))
    }
}
