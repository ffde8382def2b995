//! Random fills: `random_uniform` (low + (high - low) u, u in [0, 1)) and
//! `random_normal` (mean + std z) from Philox4x32-10 (src/rng.rs). Kernels:
//! shaders/random.wgsl. GPU and CPU produce identical bits, so conformance is
//! exact. An optional u32[2] `offset` input is added to the counter offset, so
//! a training loop draws fresh numbers each step without recompiling.

use super::kernel::u32_of;
use super::uniforms::RandomParams;
use super::{AttrSpec, Attrs, Dispatch, EncodeCtx, Op, OpRef, OpSpec, Sample, Slot, Tol, expect_inputs};
use crate::graph::{Graph, ValueId};
use crate::rng::RngStream;
use crate::tensor::{DType, Shape, Tensor, TensorInfo};
use crate::{Error, Result, shape_err};
use std::sync::Arc;

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Distribution {
    /// low + (high - low) u
    Uniform { low: f32, high: f32 },
    /// mean + std z
    Normal { mean: f32, std: f32 },
}

#[derive(Debug, Clone)]
pub struct RandomFill {
    pub dist: Distribution,
    pub shape: Shape,
    pub seed: u64,
    pub stream: u32,
    pub offset: u64,
}

impl RandomFill {
    fn ab(&self) -> (f32, f32) {
        match self.dist {
            Distribution::Uniform { low, high } => (low, high - low),
            Distribution::Normal { mean, std } => (mean, std),
        }
    }
}

impl Op for RandomFill {
    fn name(&self) -> &'static str {
        match self.dist {
            Distribution::Uniform { .. } => "random_uniform",
            Distribution::Normal { .. } => "random_normal",
        }
    }
    fn infer(&self, inputs: &[TensorInfo]) -> Result<Vec<TensorInfo>> {
        expect_inputs(self.name(), inputs, 0, 1)?;
        if let Some(o) = inputs.first()
            && (o.dtype != DType::U32 || o.shape.dims() != [2])
        {
            return Err(shape_err!("{}: input offset is {o}, expected u32[2] (low word, high word)", self.name()));
        }
        Ok(vec![TensorInfo::new(DType::F32, self.shape.clone())])
    }
    fn cpu(&self, inputs: &[&Tensor]) -> Result<Vec<Tensor>> {
        let extra = match inputs.first() {
            Some(t) => {
                let w = t.as_u32()?;
                w[0] as u64 | (w[1] as u64) << 32
            }
            None => 0,
        };
        let r = RngStream { seed: self.seed, stream: self.stream, offset: self.offset.wrapping_add(extra) };
        let n = self.shape.numel();
        let z = match self.dist {
            Distribution::Uniform { .. } => r.uniform(n),
            Distribution::Normal { .. } => r.normal(n),
        };
        let (a, b) = self.ab();
        // `b * z` is a product feeding a sum: the GPU multiplies it by `one` (see rng.rs).
        let v = z.into_iter().map(|z| a + (b * z) * 1.0).collect();
        Ok(vec![Tensor::from_f32(self.shape.clone(), v)?])
    }
    fn encode(&self, cx: &EncodeCtx) -> Result<Vec<Dispatch>> {
        let n = self.shape.numel();
        let blocks = n.div_ceil(4);
        u32_of(blocks, "Philox blocks")?;
        let (a, b) = self.ab();
        let with_offset = !cx.inputs.is_empty();
        let params = RandomParams {
            n: u32_of(n, "elements")?,
            stream: self.stream,
            seed_lo: self.seed as u32,
            seed_hi: (self.seed >> 32) as u32,
            offset_lo: self.offset as u32,
            offset_hi: (self.offset >> 32) as u32,
            a,
            b,
            one: 1.0,
            has_offset_input: with_offset as u32,
        };
        let normal = matches!(self.dist, Distribution::Normal { .. });
        let d = if with_offset {
            Dispatch::new("random", "random_offset_main").read(Slot::In(0))
        } else {
            Dispatch::new("random", "random_main")
        };
        Ok(vec![
            d.constant("NORMAL", if normal { 1.0 } else { 0.0 })
                .uniforms(params)
                .write(Slot::Out(0))
                .groups(cx.grid(blocks, 64)),
        ])
    }
}

impl Graph {
    pub fn random(&mut self, dist: Distribution, shape: impl Into<Shape>, seed: u64, stream: u32) -> Result<ValueId> {
        self.apply1(Arc::new(RandomFill { dist, shape: shape.into(), seed, stream, offset: 0 }), &[])
    }
    /// Like `random`, with a u32[2] counter offset read at run time.
    pub fn random_with_offset(
        &mut self,
        dist: Distribution,
        shape: impl Into<Shape>,
        seed: u64,
        stream: u32,
        offset: ValueId,
    ) -> Result<ValueId> {
        self.apply1(Arc::new(RandomFill { dist, shape: shape.into(), seed, stream, offset: 0 }), &[offset])
    }
}

fn common(a: &Attrs, dist: Distribution) -> Result<OpRef> {
    let dims = a.ints("shape", &[])?;
    if dims.is_empty() || dims.iter().any(|&d| d < 0) {
        return Err(Error::Attr("random: attribute 'shape' (non-negative dims) is required".into()));
    }
    let stream =
        u32::try_from(a.u64("stream", 0)?).map_err(|_| Error::Attr("random: stream must fit in 32 bits".into()))?;
    Ok(Arc::new(RandomFill {
        dist,
        shape: Shape::new(dims.into_iter().map(|d| d as usize).collect::<Vec<_>>()),
        seed: a.u64("seed", 0)?,
        stream,
        offset: a.u64("offset", 0)?,
    }))
}

const ATTRS_U: &[AttrSpec] = &[
    AttrSpec { name: "shape", doc: "list (required)" },
    AttrSpec { name: "low", doc: "number = 0" },
    AttrSpec { name: "high", doc: "number = 1" },
    AttrSpec { name: "seed", doc: "integer = 0" },
    AttrSpec { name: "stream", doc: "integer = 0" },
    AttrSpec { name: "offset", doc: "integer = 0 (Philox counter offset)" },
];
const ATTRS_N: &[AttrSpec] = &[
    AttrSpec { name: "shape", doc: "list (required)" },
    AttrSpec { name: "mean", doc: "number = 0" },
    AttrSpec { name: "std", doc: "number = 1" },
    AttrSpec { name: "seed", doc: "integer = 0" },
    AttrSpec { name: "stream", doc: "integer = 0" },
    AttrSpec { name: "offset", doc: "integer = 0 (Philox counter offset)" },
];

pub fn specs() -> Vec<OpSpec> {
    vec![
        OpSpec {
            name: "random_uniform",
            summary: "Philox uniform floats in [low, high)",
            inputs: &["offset?"],
            outputs: &["out"],
            attrs: ATTRS_U,
            build: |a: &Attrs| -> Result<OpRef> {
                common(
                    a,
                    Distribution::Uniform { low: a.float("low", 0.0)? as f32, high: a.float("high", 1.0)? as f32 },
                )
            },
        },
        OpSpec {
            name: "random_normal",
            summary: "Philox normal floats (Box-Muller), identical on CPU and GPU",
            inputs: &["offset?"],
            outputs: &["out"],
            attrs: ATTRS_N,
            build: |a: &Attrs| -> Result<OpRef> {
                common(a, Distribution::Normal { mean: a.float("mean", 0.0)? as f32, std: a.float("std", 1.0)? as f32 })
            },
        },
    ]
}

pub fn samples() -> Vec<Sample> {
    let mut v = Vec::new();
    let dists = [
        Distribution::Uniform { low: 0.0, high: 1.0 },
        Distribution::Uniform { low: -3.0, high: 5.0 },
        Distribution::Normal { mean: 0.0, std: 1.0 },
        Distribution::Normal { mean: 2.0, std: 0.5 },
    ];
    for (k, dist) in dists.into_iter().enumerate() {
        for (shape, seed, stream, offset) in [
            (vec![7], 1, 0, 0),
            (vec![1], 2, 3, 0),
            (vec![33, 65], 0xDEAD_BEEF_1234, 7, 1 << 40),
            (vec![100_003], 9, 1, 5),
            (vec![0], 1, 0, 0),
        ] {
            let op = RandomFill { dist, shape: Shape::new(shape.clone()), seed, stream, offset };
            v.push(Sample {
                name: format!("{} {shape:?} seed={seed} stream={stream} offset={offset}", op.name()),
                op: Arc::new(op),
                inputs: vec![],
                tol: Tol::EXACT,
                edge_case: false,
            });
        }
        let op = RandomFill { dist, shape: Shape::new([1000]), seed: 5, stream: k as u32, offset: u64::MAX - 1 };
        let off = Tensor::from_u32([2], vec![3, 0]).expect("2 words"); // carries into the high word
        v.push(Sample {
            name: format!("{} with offset input (carry)", op.name()),
            op: Arc::new(op),
            inputs: vec![off],
            tol: Tol::EXACT,
            edge_case: false,
        });
    }
    v
}
