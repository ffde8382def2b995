//! symmetric_kp_loss: SyMFM6D's symmetry-aware keypoint loss (dissertation
//! eq. 4.5), the L1 of PVN3D's of_l1_loss (which MV6D uses) taken against the
//! closest of each object's symmetric target sets. Inputs: pred f32 [N, M, 3]
//! (keypoint offsets per point), targets f32 [N, S, M, 3] (per point the
//! target offsets under each of S symmetry transformations of its object,
//! slot 0 the identity), instance u32 [N] (the point's object instance,
//! 0..I), symmetries u32 [I] (how many slots are valid per instance).
//! Outputs: loss f32 [I] and choice u32 [I], per instance I
//! loss = min_{s < S_I} sum_{i in I} sum_{j < M} |pred[i, j] - targets[i, s, j]|_1 / (N_I M)
//! and choice the argmin s. Backward (pred only; targets are data):
//! d pred[i, j] = g[inst_i] sign(pred[i, j] - targets[i, choice, j]) / (N_I M).
//! Kernels: shaders/symmetric_kp_loss.wgsl.
//!
//! Pinned: a point whose instance is >= I is background and counts nowhere;
//! a symmetry count above S is clamped to S; an instance with no points or
//! no valid slot has loss 0 and choice 0 (and gives no gradient). The argmin
//! takes the lowest slot on ties, and a NaN sum wins (the first NaN slot, loss
//! NaN), as argmin does. sign(0) = 0, as abs's backward (so a prediction on
//! its target gets no gradient); a NaN difference also gives 0. Those zeros,
//! and the gradient of points that belong to no valid instance, are +0 even
//! where g is NaN. A choice >= S fed to the backward reads slot S - 1.
//!
//! Deterministic without float atomics: kernel 1 sums each (point, slot)'s
//! error over its keypoints (as vec4s when M is a multiple of 4: 11 -> 3.8 ms
//! at N = 4096, M = 8, S = 16); the points are sorted by instance
//! (`sort_segments`, stable, so each instance's points stay in index order);
//! one workgroup per instance sums its segment per slot (lane partials, then
//! the lanes in order) and takes the min. Limits on the GPU: M <= 16666, and
//! S (ceil(N / 64) + 1) + 100 ceil(S / 32) + 2 <= 50000 (the loop budget),
//! e.g. N <= 99.7k points at S = 32 or 199.5k at S = 16; larger sizes are refused.

use super::kernel::{LOOP_BUDGET, u32_of};
use super::sort::{segments_scratch, sort_segments};
use super::testdata::{normal, uints, uniform};
use super::uniforms::SymKpLossParams;
use super::{Dispatch, EncodeCtx, Op, OpRef, OpSpec, Sample, Slot, Tol, expect_inputs};
use crate::graph::{Graph, ValueId};
use crate::tensor::{DType, Tensor, TensorInfo};
use crate::{Error, Result, shape_err};
use std::sync::Arc;

/// Lanes per workgroup (shaders/symmetric_kp_loss.wgsl: WG).
const WG: usize = 64;
/// Slots one pass of the reduction holds in workgroup memory (SLOT_BLOCK).
const SLOT_BLOCK: usize = 32;
/// Most keypoints per point: the backward kernel walks 3 M values per point.
pub const MAX_KEYPOINTS: usize = LOOP_BUDGET / 3;

/// The sizes of one problem.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Dims {
    n: usize,
    m: usize,
    s: usize,
    instances: usize,
}

impl Dims {
    /// Checks pred, targets, instance and symmetries against each other.
    fn of(op: &str, inputs: &[TensorInfo]) -> Result<Dims> {
        let (pred, targets, instance, sym) = (&inputs[0], &inputs[1], &inputs[2], &inputs[3]);
        let pd = pred.shape.dims();
        if pred.dtype != DType::F32 || pd.len() != 3 || pd[2] != 3 {
            return Err(shape_err!("{op}: pred is {pred}, expected f32 [N, M, 3]"));
        }
        let (n, m) = (pd[0], pd[1]);
        if m == 0 {
            return Err(shape_err!("{op}: pred {} has no keypoints (M = 0)", pred.shape));
        }
        let td = targets.shape.dims();
        if targets.dtype != DType::F32 || td.len() != 4 || td[0] != n || td[2] != m || td[3] != 3 {
            return Err(shape_err!("{op}: targets are {targets}, expected f32 [{n}, S, {m}, 3] (pred is {pred})"));
        }
        let s = td[1];
        if s == 0 {
            return Err(shape_err!("{op}: targets {} have no symmetry slots (S = 0)", targets.shape));
        }
        if instance.dtype != DType::U32 || instance.shape.dims() != [n] {
            return Err(shape_err!("{op}: instance is {instance}, expected u32 [{n}]"));
        }
        if sym.dtype != DType::U32 || sym.shape.rank() != 1 || sym.shape.numel() == 0 {
            return Err(shape_err!("{op}: symmetries are {sym}, expected u32 [I] with at least one instance"));
        }
        u32_of(targets.shape.numel(), "target elements")?;
        Ok(Dims { n, m, s, instances: sym.shape.dims()[0] })
    }

    fn params(&self) -> SymKpLossParams {
        SymKpLossParams { n: self.n as u32, m: self.m as u32, s: self.s as u32, instances: self.instances as u32 }
    }

    /// What the kernels cannot do: more keypoints, instances or points x slots than the loop budget and the grid allow.
    fn check_gpu(&self, op: &str, cx: &EncodeCtx) -> Result<()> {
        let max_dim = cx.caps.max_workgroups_per_dim as usize;
        if self.m > MAX_KEYPOINTS {
            return Err(Error::Limit(format!(
                "{op}: M = {} keypoints per point exceed the kernels' {MAX_KEYPOINTS} (the loop budget)",
                self.m
            )));
        }
        if self.instances > max_dim || self.s > max_dim {
            return Err(Error::Limit(format!(
                "{op}: {} instances or {} slots exceed the dispatch grid's {max_dim}",
                self.instances, self.s
            )));
        }
        let work = reduce_iterations(self.n, self.s);
        if work > LOOP_BUDGET {
            return Err(Error::Limit(format!(
                "{op}: N = {} points x S = {} slots need {work} loop iterations per lane of the per-instance \
                    reduction, beyond the loop budget of {LOOP_BUDGET}; use fewer points or slots",
                self.n, self.s
            )));
        }
        Ok(())
    }
}

/// Loop iterations of one lane of the reduction kernel when one instance holds all `n` points: per slot its
/// share of the points plus the loop exit, per block of 32 slots the lane sums (64) and the min (32), rounded up.
pub fn reduce_iterations(n: usize, s: usize) -> usize {
    s * (n.div_ceil(WG) + 1) + s.div_ceil(SLOT_BLOCK) * 100 + 2
}

/// Points per instance (background points, instance >= I, count nowhere).
fn counts(instance: &[u32], instances: usize) -> Vec<usize> {
    let mut c = vec![0usize; instances];
    for &k in instance {
        if let Some(n) = c.get_mut(k as usize) {
            *n += 1;
        }
    }
    c
}

/// The valid slots of each instance: its symmetry count clamped to S.
fn slots(sym: &[u32], s: usize) -> impl Iterator<Item = usize> + '_ {
    sym.iter().map(move |&k| (k as usize).min(s))
}

/// scale sign(x), with sign(0) = 0 as abs's backward takes it (and 0 for NaN): a constant +0, whatever scale is.
fn signed(scale: f32, x: f32) -> f32 {
    if x > 0.0 {
        scale
    } else if x < 0.0 {
        -scale
    } else {
        0.0
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SymmetricKpLoss;

impl Op for SymmetricKpLoss {
    fn name(&self) -> &'static str {
        "symmetric_kp_loss"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs("symmetric_kp_loss", inputs, 4, 4)?;
        let d = Dims::of("symmetric_kp_loss", inputs)?;
        Ok(vec![TensorInfo::new(DType::F32, [d.instances]), TensorInfo::new(DType::U32, [d.instances])])
    }
    fn scratch(&self, inputs: &[TensorInfo], _outputs: &[TensorInfo]) -> Vec<TensorInfo> {
        let (n, s, instances) = (inputs[0].shape.dims()[0], inputs[1].shape.dims()[1], inputs[3].shape.dims()[0]);
        // err [N, S], the clamped instance keys [N], then the sort's buffers and the segments.
        let mut v = vec![TensorInfo::new(DType::F32, [(n * s).max(1)]), TensorInfo::new(DType::U32, [n.max(1)])];
        v.extend(segments_scratch(n, instances));
        v
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let infos: Vec<TensorInfo> = inputs.iter().map(|t| t.info()).collect();
        let d = Dims::of("symmetric_kp_loss", &infos)?;
        let (pred, targets) = (inputs[0].as_f32()?, inputs[1].as_f32()?);
        let (instance, sym) = (inputs[2].as_u32()?, inputs[3].as_u32()?);
        let valid: Vec<usize> = slots(sym, d.s).collect();
        // The L1 error of every (instance, slot), summed over the instance's points in index order, in f64.
        let mut totals = vec![0f64; d.instances * d.s];
        for (i, &k) in instance.iter().enumerate() {
            let k = k as usize;
            if k >= d.instances {
                continue;
            }
            let p = &pred[i * d.m * 3..(i + 1) * d.m * 3];
            for s in 0..valid[k] {
                let t = &targets[(i * d.s + s) * d.m * 3..(i * d.s + s + 1) * d.m * 3];
                totals[k * d.s + s] += p.iter().zip(t).map(|(&a, &b)| (a - b).abs() as f64).sum::<f64>();
            }
        }
        let n_i = counts(instance, d.instances);
        let (mut loss, mut choice) = (vec![0f32; d.instances], vec![0u32; d.instances]);
        for k in 0..d.instances {
            if valid[k] == 0 || n_i[k] == 0 {
                continue;
            }
            let t = &totals[k * d.s..k * d.s + valid[k]];
            // The lowest slot of the minimum; the first NaN beats every number.
            let mut best = 0;
            for s in 1..t.len() {
                if (t[s].is_nan() && !t[best].is_nan()) || t[s] < t[best] {
                    best = s;
                }
            }
            loss[k] = (t[best] / (n_i[k] * d.m) as f64) as f32;
            choice[k] = best as u32;
        }
        Ok(vec![Tensor::from_f32([d.instances], loss)?, Tensor::from_u32([d.instances], choice)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let d = Dims::of("symmetric_kp_loss", cx.inputs)?;
        d.check_gpu("symmetric_kp_loss", cx)?;
        let p = d.params();
        let mut v = Vec::new();
        let mut order = Slot::Scratch(1);
        if d.n > 0 {
            let mut groups = cx.grid(d.n, WG as u32);
            groups[2] = d.s as u32;
            v.push(
                Dispatch::new("symmetric_kp_loss", if d.m % 4 == 0 { "skl_point_errors4" } else { "skl_point_errors" })
                    .uniforms(p)
                    .read(Slot::In(0))
                    .read(Slot::In(1))
                    .read(Slot::In(2))
                    .read(Slot::In(3))
                    .write(Slot::Scratch(0))
                    .write(Slot::Scratch(1))
                    .groups(groups),
            );
            let (sort, sorted) = sort_segments(cx, d.n, d.instances, Slot::Scratch(1), 2)?;
            v.extend(sort);
            order = sorted;
        }
        // With no points the segments are never written: the kernel reads them as empty (p.n == 0).
        v.push(
            Dispatch::new("symmetric_kp_loss", "skl_reduce")
                .uniforms(p)
                .read(Slot::Scratch(0))
                .read(order)
                .read(Slot::Scratch(7))
                .read(Slot::Scratch(8))
                .read(Slot::In(3))
                .write(Slot::Out(0))
                .write(Slot::Out(1))
                .groups([d.instances as u32, 1, 1]),
        );
        Ok(v)
    }
    fn flops(&self, inputs: &[TensorInfo]) -> f64 {
        // A subtraction, an absolute value and an addition per target element.
        3.0 * inputs[1].shape.numel() as f64
    }
    fn backward(
        &self,
        g: &mut Graph,
        inputs: &[ValueId],
        outputs: &[ValueId],
        d: &[Option<ValueId>],
    ) -> Result<Vec<Option<ValueId>>> {
        let Some(dloss) = d[0] else { return Ok(vec![None; 4]) };
        let mut ins = inputs.to_vec();
        ins.extend([outputs[1], dloss]);
        Ok(vec![Some(g.apply1(Arc::new(SymmetricKpLossBackward), &ins)?), None, None, None])
    }
}

/// The backward of symmetric_kp_loss: inputs (pred, targets, instance,
/// symmetries, choice [I], dloss [I]); output d pred [N, M, 3].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SymmetricKpLossBackward;

impl SymmetricKpLossBackward {
    fn dims(inputs: &[TensorInfo]) -> Result<Dims> {
        let op = "symmetric_kp_loss_backward";
        expect_inputs(op, inputs, 6, 6)?;
        let d = Dims::of(op, inputs)?;
        let (choice, dloss) = (&inputs[4], &inputs[5]);
        if choice.dtype != DType::U32 || choice.shape.dims() != [d.instances] {
            return Err(shape_err!("{op}: choice is {choice}, expected u32 [{}]", d.instances));
        }
        if dloss.dtype != DType::F32 || dloss.shape.dims() != [d.instances] {
            return Err(shape_err!("{op}: dloss is {dloss}, expected f32 [{}]", d.instances));
        }
        Ok(d)
    }
}

impl Op for SymmetricKpLossBackward {
    fn name(&self) -> &'static str {
        "symmetric_kp_loss_backward"
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        Self::dims(inputs)?;
        Ok(vec![inputs[0].clone()])
    }
    fn scratch(&self, inputs: &[TensorInfo], _outputs: &[TensorInfo]) -> Vec<TensorInfo> {
        vec![TensorInfo::new(DType::U32, [inputs[3].shape.numel().max(1)])]
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let infos: Vec<TensorInfo> = inputs.iter().map(|t| t.info()).collect();
        let d = Self::dims(&infos)?;
        let (pred, targets) = (inputs[0].as_f32()?, inputs[1].as_f32()?);
        let (instance, sym, choice) = (inputs[2].as_u32()?, inputs[3].as_u32()?, inputs[4].as_u32()?);
        let dloss = inputs[5].as_f32()?;
        let valid: Vec<usize> = slots(sym, d.s).collect();
        let n_i = counts(instance, d.instances);
        let mut dpred = vec![0f32; pred.len()];
        for (i, &k) in instance.iter().enumerate() {
            let k = k as usize;
            if k >= d.instances || valid[k] == 0 || n_i[k] == 0 {
                continue;
            }
            // The same f32 operations as the kernel: one division per instance, then a sign per element.
            let scale = dloss[k] / (n_i[k] * d.m) as f32;
            let c = (choice[k] as usize).min(d.s - 1);
            let t = &targets[(i * d.s + c) * d.m * 3..(i * d.s + c + 1) * d.m * 3];
            for (e, &b) in t.iter().enumerate() {
                let at = i * d.m * 3 + e;
                dpred[at] = signed(scale, pred[at] - b);
            }
        }
        Ok(vec![Tensor::from_f32(inputs[0].shape().clone(), dpred)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let d = Self::dims(cx.inputs)?;
        let op = "symmetric_kp_loss_backward";
        if d.m > MAX_KEYPOINTS {
            return Err(Error::Limit(format!("{op}: M = {} keypoints exceed the kernel's {MAX_KEYPOINTS}", d.m)));
        }
        if d.instances > cx.caps.max_workgroups_per_dim as usize {
            return Err(Error::Limit(format!("{op}: {} instances exceed the dispatch grid", d.instances)));
        }
        // A lane of the count kernel visits N / 64 points, then lane 0 adds the 64 lane counts.
        if d.n.div_ceil(WG) + WG + 4 > LOOP_BUDGET {
            return Err(Error::Limit(format!("{op}: N = {} points exceed the count kernel's loop budget", d.n)));
        }
        if d.n == 0 {
            return Ok(Vec::new());
        }
        let p = d.params();
        Ok(vec![
            Dispatch::new("symmetric_kp_loss", "skl_counts")
                .uniforms(p)
                .read(Slot::In(2))
                .write(Slot::Scratch(0))
                .groups([d.instances as u32, 1, 1]),
            Dispatch::new("symmetric_kp_loss", "skl_backward")
                .uniforms(p)
                .read(Slot::In(0))
                .read(Slot::In(1))
                .read(Slot::In(2))
                .read(Slot::In(3))
                .read(Slot::In(4))
                .read(Slot::Scratch(0))
                .read(Slot::In(5))
                .write(Slot::Out(0))
                .groups(cx.grid(d.n, WG as u32)),
        ])
    }
}

impl Graph {
    /// SyMFM6D's symmetry-aware keypoint loss (eq. 4.5): pred [N, M, 3], targets [N, S, M, 3], instance u32 [N],
    /// symmetries u32 [I] -> (loss f32 [I], choice u32 [I]), the per-instance L1 against its closest symmetric
    /// target set and that set's slot.
    pub fn symmetric_kp_loss(
        &mut self,
        pred: ValueId,
        targets: ValueId,
        instance: ValueId,
        symmetries: ValueId,
    ) -> Result<(ValueId, ValueId)> {
        let out = self.apply(Arc::new(SymmetricKpLoss), &[pred, targets, instance, symmetries])?;
        Ok((out[0], out[1]))
    }
}

pub fn specs() -> Vec<OpSpec> {
    vec![
        OpSpec {
            name: "symmetric_kp_loss",
            summary: "per-instance keypoint L1 against the closest symmetric target set (SyMFM6D eq. 4.5)",
            inputs: &["pred", "targets", "instance", "symmetries"],
            outputs: &["loss", "choice"],
            attrs: &[],
            build: |_| -> Result<OpRef> { Ok(Arc::new(SymmetricKpLoss)) },
        },
        OpSpec {
            name: "symmetric_kp_loss_backward",
            summary: "backward of symmetric_kp_loss in pred from its inputs, choice and dloss",
            inputs: &["pred", "targets", "instance", "symmetries", "choice", "dloss"],
            outputs: &["d_pred"],
            attrs: &[],
            build: |_| -> Result<OpRef> { Ok(Arc::new(SymmetricKpLossBackward)) },
        },
    ]
}

/// A problem with a clear best slot per instance, every |pred - target| at least 0.1 (away from the kink at 0,
/// for the gradient check) and every slot's sum far from every other's: slot s of a point of instance k lies
/// 0.1 + 0.4 ((s - best_k) mod S) + u (u < 0.05) from pred, on a random side, per coordinate. Instances take
/// 0..=I (I is background); symmetries as given.
pub fn clear_problem(n: usize, m: usize, s: usize, sym: &[u32], seed: u64) -> Vec<Tensor> {
    let instances = sym.len();
    let pred = normal([n, m, 3], seed);
    let instance = uints([n], instances as u32 + 1, seed + 1);
    let jitter = uniform([n, s, m, 3], 0.0, 0.05, seed + 2);
    let side = uints([n, s, m, 3], 2, seed + 3);
    let (p, inst) = (pred.as_f32().expect("f32"), instance.as_u32().expect("u32"));
    let (u, sd) = (jitter.as_f32().expect("f32"), side.as_u32().expect("u32"));
    let mut t = vec![0f32; n * s * m * 3];
    for i in 0..n {
        let best = (inst[i] as usize * 5 + seed as usize) % s;
        for slot in 0..s {
            let gap = 0.1 + 0.4 * ((slot + s - best) % s) as f32;
            for e in 0..m * 3 {
                let at = (i * s + slot) * m * 3 + e;
                let off = gap + u[at];
                t[at] = p[i * m * 3 + e] + if sd[at] == 0 { off } else { -off };
            }
        }
    }
    let targets = Tensor::from_f32([n, s, m, 3], t).expect("numel matches");
    let symmetries = Tensor::from_u32([instances], sym.to_vec()).expect("numel matches");
    vec![pred, targets, instance, symmetries]
}

/// The backward's inputs for a forward problem: its choice (from the CPU reference) and a random dloss.
fn backward_inputs(forward: &[Tensor], seed: u64) -> Vec<Tensor> {
    let refs: Vec<&Tensor> = forward.iter().collect();
    let out = SymmetricKpLoss.cpu(&refs).expect("the sample is valid");
    let mut v = forward.to_vec();
    v.push(out[1].clone());
    v.push(normal(out[0].shape().clone(), seed));
    v
}

pub fn samples() -> Vec<Sample> {
    let mut v = Vec::new();
    let tol = Tol::new(1e-6, 2e-5);
    let mut push = |name: String, inputs: Vec<Tensor>, edge_case: bool, seed: u64| {
        v.push(Sample {
            name: format!("symmetric_kp_loss_backward {name}"),
            op: Arc::new(SymmetricKpLossBackward),
            inputs: backward_inputs(&inputs, seed),
            tol: Tol::new(0.0, 1e-6),
            edge_case,
        });
        v.push(Sample {
            name: format!("symmetric_kp_loss {name}"),
            op: Arc::new(SymmetricKpLoss),
            inputs,
            tol,
            edge_case,
        });
    };
    // Small enough for the gradient check: an instance with one slot, one with all four, one absent (0 slots).
    push("N=20 M=8 S=4 I=3".into(), clear_problem(20, 8, 4, &[1, 4, 0], 2300), false, 2309);
    push("N=37 M=9 S=5 I=4".into(), clear_problem(37, 9, 5, &[5, 2, 3, 1], 2310), false, 2319);
    // SyMFM6D's scale: 16 slots (a continuous symmetry), 8 instances, points not a multiple of the workgroup.
    push("N=3001 M=8 S=16 I=8".into(), clear_problem(3001, 8, 16, &[16, 1, 16, 4, 2, 16, 8, 1], 2320), false, 2329);
    // More than one block of 32 slots, and long segments (about 4000 points per instance).
    push("N=20000 M=2 S=40 I=4".into(), clear_problem(20_000, 2, 40, &[40, 33, 32, 7], 2330), false, 2339);
    // One point, one keypoint, one slot.
    push("N=1 M=1 S=1 I=1".into(), clear_problem(1, 1, 1, &[1], 2340), false, 2349);
    // No points: every loss 0; more instances than the workgroup has lanes.
    push("N=0 M=8 S=4 I=3".into(), clear_problem(0, 8, 4, &[4, 4, 4], 2350), true, 2359);
    push("N=500 M=3 S=2 I=70".into(), clear_problem(500, 3, 2, &[2; 70], 2360), false, 2369);
    // Counts above S (clamped), background values far above I, an instance with slots but no points.
    let mut p = clear_problem(64, 4, 3, &[9, 0, 2, 3], 2370);
    let inst: Vec<u32> = p[2]
        .as_u32()
        .expect("u32")
        .iter()
        .enumerate()
        .map(|(i, &k)| match (i % 7, k) {
            (0, _) => u32::MAX,
            (1, _) => 4 + i as u32,
            (_, 3) => 0,
            (_, k) => k,
        })
        .collect();
    p[2] = Tensor::from_u32([64], inst).expect("64");
    push("clamped counts and background".into(), p, true, 2379);
    // Ties: slot 2 repeats slot 1 and slot 3 repeats slot 0, so the lower slot must win either way.
    let mut p = clear_problem(30, 5, 4, &[4, 4], 2380);
    let per = 5 * 3;
    let mut t = p[1].as_f32().expect("f32").to_vec();
    for i in 0..30 {
        for e in 0..per {
            t[(i * 4 + 2) * per + e] = t[(i * 4 + 1) * per + e];
            t[(i * 4 + 3) * per + e] = t[(i * 4) * per + e];
        }
    }
    p[1] = Tensor::from_f32([30, 4, 5, 3], t).expect("numel matches");
    push("tied slots".into(), p, true, 2389);
    // A NaN prediction: its instance's sums are NaN in every slot, so slot 0 wins with loss NaN.
    let mut p = clear_problem(16, 2, 3, &[3, 3], 2390);
    let mut pr = p[0].as_f32().expect("f32").to_vec();
    let first = p[2].as_u32().expect("u32").iter().position(|&k| k == 0).expect("instance 0 has points");
    pr[first * 6 + 4] = f32::NAN;
    p[0] = Tensor::from_f32([16, 2, 3], pr).expect("numel matches");
    push("NaN prediction".into(), p, true, 2399);
    v
}
