//! TEMPORARY composite stand-ins for the SyMFM6D ops being written on other
//! branches (attentive_pool, xyz_resize, pixel_knn, symmetric_kp_loss), so the
//! model can be built and run meanwhile. Replaced by the real ops at merge.

use crate::Result;
use crate::graph::{Graph, ValueId};
use crate::tensor::{DType, Shape};

impl Graph {
    pub fn attentive_pool(&mut self, features: ValueId, scores: ValueId) -> Result<ValueId> {
        let w = self.softmax(scores, 3)?;
        let p = self.mul(w, features)?;
        self.sum(p, 3, true)
    }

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

    pub fn symmetric_kp_loss(
        &mut self,
        pred: ValueId,
        targets: ValueId,
        instance: ValueId,
        symmetries: ValueId,
    ) -> Result<(ValueId, ValueId)> {
        let td = self.shape(targets).dims().to_vec();
        let (n, s, m) = (td[0], td[1], td[2]);
        let i = self.shape(symmetries).dims()[0];
        let p = self.reshape(pred, &[n as i64, 1, m as i64, 3])?;
        let p = self.expand(p, &Shape::new(vec![n, s, m, 3]))?;
        let diff = self.sub(p, targets)?;
        let diff = self.abs(diff)?;
        let err = self.reshape(diff, &[n as i64, s as i64, (m * 3) as i64])?;
        let err = self.sum(err, 2, false)?;
        let onehot = self.one_hot(instance, i)?;
        let sums = self.matmul_t(onehot, err, true, false)?;
        let ones = self.fill(1.0, DType::F32, [n, 1])?;
        let counts = self.matmul_t(onehot, ones, true, false)?;
        let slot = self.arange(0.0, 1.0, s, DType::F32)?;
        let slot = self.reshape(slot, &[1, s as i64])?;
        let valid = self.cast(symmetries, DType::F32)?;
        let valid = self.reshape(valid, &[i as i64, 1])?;
        // 1 where slot >= valid (integer-valued floats), else 0.
        let gap = self.sub(slot, valid)?;
        let one = self.scalar(1.0)?;
        let zero = self.scalar(0.0)?;
        let gap = self.add(gap, one)?;
        let gap = self.maximum(gap, zero)?;
        let invalid = self.minimum(gap, one)?;
        let big = self.scalar(1e30)?;
        let penalty = self.mul(invalid, big)?;
        let sums = self.add(sums, penalty)?;
        let best = self.reduce_min(sums, 1, false)?;
        let choice = self.argmin(sums, 1, false)?;
        let counts = self.reshape(counts, &[i as i64])?;
        let mm = self.scalar(m as f64)?;
        let denom = self.mul(counts, mm)?;
        let eps = self.scalar(1e-9)?;
        let denom = self.maximum(denom, eps)?;
        let present = self.minimum(counts, one)?;
        let best = self.mul(best, present)?;
        let loss = self.div(best, denom)?;
        Ok((loss, choice))
    }
}
