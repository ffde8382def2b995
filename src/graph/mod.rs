//! The static graph: values with known dtypes and shapes, and the op nodes
//! that compute them. Shapes are inferred as nodes are added, so a bad shape
//! is refused at build time with the node, the input and both shapes named.
//!
//! `Plan::new(&graph)` schedules it and plans its memory; `GpuExecutor` and
//! `CpuExecutor` run a plan.

pub mod autodiff;
pub mod cpu;
pub mod family;
pub mod fusion;
pub mod gpu;
pub mod lower;
pub mod memory;
pub mod pack;
pub mod plan;

/// The largest value a graph may hold: 4 GiB (the kernels index 32-bit words).
pub const MAX_VALUE_BYTES: u64 = 1 << 32;

pub use cpu::CpuExecutor;
pub use family::PlanFamily;
pub use gpu::GpuExecutor;
pub use memory::MemoryPlan;
pub use plan::{LoweringReport, Plan, PlanOptions, VIEW_ALIGN};

use crate::ops::OpRef;
use crate::tensor::{DType, Shape, Tensor, TensorInfo};
use crate::{Error, Result};
use std::fmt;
use std::sync::Arc;

/// A value of a graph.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ValueId(pub usize);

/// A node of a graph.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct NodeId(pub usize);

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ValueKind {
    /// Given anew on every run.
    Input,
    /// Named weights, set once (e.g. from safetensors).
    Parameter,
    /// Persistent buffers that runs update in place (BN running stats, optimizer moments).
    State,
    /// Produced by a node; lives only while needed.
    Intermediate,
    /// Fixed data the graph carries (anchors, an index list): an executor
    /// loads it once when it is made; no run takes it and no checkpoint
    /// holds it.
    Constant,
}

#[derive(Clone, Debug)]
pub struct Value {
    pub info: TensorInfo,
    pub kind: ValueKind,
    /// Inputs, parameters and state are named; intermediates may be.
    pub name: Option<String>,
    /// The node and output position that produce an intermediate.
    pub producer: Option<(NodeId, usize)>,
    /// For the output of an in-place update: the parameter or state value
    /// whose buffer it overwrites (this value is its new version).
    pub updates: Option<ValueId>,
    /// The data of a `Constant`.
    pub data: Option<Arc<Tensor>>,
}

#[derive(Clone, Debug)]
pub struct Node {
    pub op: OpRef,
    pub inputs: Vec<ValueId>,
    pub outputs: Vec<ValueId>,
}

#[derive(Clone, Debug, Default)]
pub struct Graph {
    values: Vec<Value>,
    nodes: Vec<Node>,
    outputs: Vec<(String, ValueId)>,
}

impl Graph {
    pub fn new() -> Graph {
        Graph::default()
    }

    pub fn values(&self) -> &[Value] {
        &self.values
    }
    pub fn nodes(&self) -> &[Node] {
        &self.nodes
    }
    pub fn value(&self, v: ValueId) -> &Value {
        &self.values[v.0]
    }
    pub fn node(&self, n: NodeId) -> &Node {
        &self.nodes[n.0]
    }
    pub fn info(&self, v: ValueId) -> &TensorInfo {
        &self.values[v.0].info
    }
    pub fn shape(&self, v: ValueId) -> &Shape {
        &self.values[v.0].info.shape
    }
    pub fn dtype(&self, v: ValueId) -> DType {
        self.values[v.0].info.dtype
    }
    /// Named outputs in the order they were declared.
    pub fn outputs(&self) -> &[(String, ValueId)] {
        &self.outputs
    }

    fn named(&mut self, name: &str, info: TensorInfo, kind: ValueKind) -> Result<ValueId> {
        if name.is_empty() {
            return Err(Error::Invalid("graph values need a non-empty name".into()));
        }
        if self.find(name).is_some() {
            return Err(Error::Invalid(format!("the graph already has a value named '{name}'")));
        }
        self.values.push(Value { info, kind, name: Some(name.to_string()), producer: None, updates: None, data: None });
        Ok(ValueId(self.values.len() - 1))
    }

    /// Fixed data every run reads (see `ValueKind::Constant`).
    pub fn constant(&mut self, name: &str, t: Tensor) -> Result<ValueId> {
        let v = self.named(name, t.info(), ValueKind::Constant)?;
        self.values[v.0].data = Some(Arc::new(t));
        Ok(v)
    }

    /// Every constant with its data.
    pub fn constants(&self) -> impl Iterator<Item = (ValueId, &Tensor)> {
        self.values.iter().enumerate().filter_map(|(i, v)| v.data.as_deref().map(|t| (ValueId(i), t)))
    }

    /// A value given anew on every run.
    pub fn input(&mut self, name: &str, dtype: DType, shape: impl Into<Shape>) -> Result<ValueId> {
        self.named(name, TensorInfo::new(dtype, shape), ValueKind::Input)
    }
    /// A named weight (PyTorch-style dotted names: `backbone.block1.0.weight`).
    pub fn parameter(&mut self, name: &str, dtype: DType, shape: impl Into<Shape>) -> Result<ValueId> {
        self.named(name, TensorInfo::new(dtype, shape), ValueKind::Parameter)
    }
    /// A persistent buffer that survives between runs.
    pub fn state(&mut self, name: &str, dtype: DType, shape: impl Into<Shape>) -> Result<ValueId> {
        self.named(name, TensorInfo::new(dtype, shape), ValueKind::State)
    }

    /// The value called `name`, if any (inputs, parameters, state, named intermediates).
    pub fn find(&self, name: &str) -> Option<ValueId> {
        self.values.iter().position(|v| v.name.as_deref() == Some(name)).map(ValueId)
    }

    /// Declares `v` an output under `name`; outputs are what a run reads back.
    pub fn output(&mut self, name: &str, v: ValueId) -> Result<()> {
        self.check_id(v)?;
        if self.outputs.iter().any(|(n, _)| n == name) {
            return Err(Error::Invalid(format!("the graph already has an output named '{name}'")));
        }
        self.outputs.push((name.to_string(), v));
        Ok(())
    }

    fn check_id(&self, v: ValueId) -> Result<()> {
        if v.0 >= self.values.len() {
            return Err(Error::Invalid(format!("value {} does not belong to this graph", v.0)));
        }
        Ok(())
    }

    /// Adds a node applying `op` to `inputs`; returns its outputs. Outputs
    /// larger than `MAX_VALUE_BYTES` are refused. Shapes are
    /// inferred now: a mismatch is an error naming the node and its op.
    pub fn apply(&mut self, op: OpRef, inputs: &[ValueId]) -> Result<Vec<ValueId>> {
        for &v in inputs {
            self.check_id(v)?;
        }
        let infos: Vec<TensorInfo> = inputs.iter().map(|&v| self.info(v).clone()).collect();
        let node = NodeId(self.nodes.len());
        let out_infos = op.infer(&infos).map_err(|e| {
            let shapes: Vec<String> = infos.iter().map(|i| i.to_string()).collect();
            e.context(format_args!("node {} ({}) with inputs ({})", node.0, op.name(), shapes.join(", ")))
        })?;
        // Bounded memory: no value larger than the kernels can index (a size
        // attribute such as n = 10^9 is refused here, before any allocation).
        for (k, info) in out_infos.iter().enumerate() {
            if info.gpu_bytes() > MAX_VALUE_BYTES {
                return Err(Error::Shape(format!(
                    "node {} ({}): output {k} would be {info} = {} bytes, more than the limit of {MAX_VALUE_BYTES} (4 \
                        GiB)",
                    node.0,
                    op.name(),
                    info.gpu_bytes()
                )));
            }
        }
        // In-place outputs must overwrite a persistent value (or a later version of one) of their own type.
        let mut updates = vec![None; out_infos.len()];
        for (o, i) in op.inplace() {
            let (Some(info), Some(&x)) = (out_infos.get(o), inputs.get(i)) else {
                return Err(Error::Invalid(format!("{}: in-place pair ({o}, {i}) is out of range", op.name())));
            };
            let base = self.persistent_base(x).ok_or_else(|| {
                Error::Invalid(format!(
                    "node {} ({}): input {i} ({}) is updated in place, so it must be a parameter or state value",
                    node.0,
                    op.name(),
                    self.label(x)
                ))
            })?;
            if info != self.info(x) {
                return Err(Error::Shape(format!(
                    "node {} ({}): in-place output {o} is {info} but input {i} is {}",
                    node.0,
                    op.name(),
                    self.info(x)
                )));
            }
            updates[o] = Some(base);
        }
        let outputs: Vec<ValueId> = out_infos
            .into_iter()
            .enumerate()
            .map(|(k, info)| {
                self.values.push(Value {
                    info,
                    kind: ValueKind::Intermediate,
                    name: None,
                    producer: Some((node, k)),
                    updates: updates[k],
                    data: None,
                });
                ValueId(self.values.len() - 1)
            })
            .collect();
        self.nodes.push(Node { op, inputs: inputs.to_vec(), outputs: outputs.clone() });
        Ok(outputs)
    }

    /// The parameter or state value whose buffer `v` lives in: itself, or the
    /// value an in-place update of it overwrote. None for other values.
    pub fn persistent_base(&self, v: ValueId) -> Option<ValueId> {
        let val = &self.values[v.0];
        match val.kind {
            ValueKind::Parameter | ValueKind::State => Some(v),
            _ => val.updates,
        }
    }

    /// Nodes that update a parameter or state in place: they run even when no output needs them.
    pub fn side_effect_nodes(&self) -> Vec<NodeId> {
        (0..self.nodes.len())
            .filter(|&i| self.nodes[i].outputs.iter().any(|o| self.values[o.0].updates.is_some()))
            .map(NodeId)
            .collect()
    }

    /// `apply` for ops with exactly one output.
    pub fn apply1(&mut self, op: OpRef, inputs: &[ValueId]) -> Result<ValueId> {
        let name = op.name();
        let out = self.apply(op, inputs)?;
        match out.as_slice() {
            [v] => Ok(*v),
            _ => Err(Error::Invalid(format!("{name} has {} outputs, not one", out.len()))),
        }
    }

    /// Gives an intermediate a name (shown by debug dumps and errors).
    pub fn name_value(&mut self, v: ValueId, name: &str) -> Result<()> {
        self.check_id(v)?;
        if self.find(name).is_some() {
            return Err(Error::Invalid(format!("the graph already has a value named '{name}'")));
        }
        self.values[v.0].name = Some(name.to_string());
        Ok(())
    }

    /// A readable label for a value: its name, or `%id`.
    pub fn label(&self, v: ValueId) -> String {
        match &self.values[v.0].name {
            Some(n) => n.clone(),
            None => format!("%{}", v.0),
        }
    }
}

impl fmt::Display for Graph {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, v) in self.values.iter().enumerate() {
            if v.kind != ValueKind::Intermediate {
                writeln!(f, "{:?} {} : {}", v.kind, self.label(ValueId(i)), v.info)?;
            }
        }
        for (i, n) in self.nodes.iter().enumerate() {
            let ins: Vec<String> = n.inputs.iter().map(|&v| self.label(v)).collect();
            let outs: Vec<String> =
                n.outputs.iter().map(|&v| format!("{} : {}", self.label(v), self.info(v))).collect();
            writeln!(f, "node {i}: {} = {:?}({})", outs.join(", "), n.op, ins.join(", "))?;
        }
        for (name, v) in &self.outputs {
            writeln!(f, "output {name} = {}", self.label(*v))?;
        }
        Ok(())
    }
}

/// Named host tensors: what a run returns (outputs in declared order).
#[derive(Clone, Debug, Default)]
pub struct Outputs(pub Vec<(String, Tensor)>);

impl Outputs {
    pub fn get(&self, name: &str) -> Result<&Tensor> {
        self.0
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, t)| t)
            .ok_or_else(|| Error::Invalid(format!("no output named '{name}'")))
    }
    pub fn into_tensors(self) -> Vec<Tensor> {
        self.0.into_iter().map(|(_, t)| t).collect()
    }
}

/// What both executors offer, so that training loops and tools work with
/// either (the CPU one is the reference in tests).
pub trait Executor {
    fn plan(&self) -> &Plan;
    fn run(&mut self, inputs: &[(&str, &Tensor)]) -> Result<Outputs>;
    fn set_parameter(&mut self, name: &str, t: &Tensor) -> Result<()>;
    fn set_state(&mut self, name: &str, t: &Tensor) -> Result<()>;
    /// A parameter's or state's current value.
    fn read_value(&self, name: &str) -> Result<Tensor>;

    /// Names and infos of every parameter and state value: what a checkpoint holds.
    fn persistent_values(&self) -> Vec<(String, TensorInfo, ValueKind)> {
        let g = self.plan().graph();
        g.values()
            .iter()
            .filter(|v| matches!(v.kind, ValueKind::Parameter | ValueKind::State))
            .filter_map(|v| v.name.clone().map(|n| (n, v.info.clone(), v.kind)))
            .collect()
    }

    /// Takes every parameter and state value of `other`, an executor of
    /// another plan of the same model (`PlanFamily` switching plans).
    fn take_persistent_from(&mut self, other: &Self) -> Result<()>
    where
        Self: Sized,
    {
        for (name, _, kind) in other.persistent_values() {
            let t = other.read_value(&name)?;
            match kind {
                ValueKind::Parameter => self.set_parameter(&name, &t)?,
                _ => self.set_state(&name, &t)?,
            }
        }
        Ok(())
    }
}

impl Executor for GpuExecutor {
    fn plan(&self) -> &Plan {
        GpuExecutor::plan(self)
    }
    fn run(&mut self, inputs: &[(&str, &Tensor)]) -> Result<Outputs> {
        GpuExecutor::run(self, inputs)
    }
    fn set_parameter(&mut self, name: &str, t: &Tensor) -> Result<()> {
        GpuExecutor::set_parameter(self, name, t)
    }
    fn set_state(&mut self, name: &str, t: &Tensor) -> Result<()> {
        GpuExecutor::set_state(self, name, t)
    }
    fn read_value(&self, name: &str) -> Result<Tensor> {
        GpuExecutor::read_value(self, name)
    }
    fn take_persistent_from(&mut self, other: &Self) -> Result<()> {
        self.copy_persistent_from(other)
    }
}

impl Executor for CpuExecutor {
    fn plan(&self) -> &Plan {
        CpuExecutor::plan(self)
    }
    fn run(&mut self, inputs: &[(&str, &Tensor)]) -> Result<Outputs> {
        CpuExecutor::run(self, inputs)
    }
    fn set_parameter(&mut self, name: &str, t: &Tensor) -> Result<()> {
        CpuExecutor::set_parameter(self, name, t)
    }
    fn set_state(&mut self, name: &str, t: &Tensor) -> Result<()> {
        CpuExecutor::set_state(self, name, t)
    }
    fn read_value(&self, name: &str) -> Result<Tensor> {
        CpuExecutor::read_value(self, name)
    }
}

/// Either executor, chosen at run time (`--backend gpu|cpu`).
#[allow(
    clippy::large_enum_variant,
    reason = "a few executors per program, each held for its plan's lifetime: the size does not matter, an indirection \
        on every call would"
)]
pub enum AnyExecutor {
    Gpu(GpuExecutor),
    Cpu(CpuExecutor),
}

impl AnyExecutor {
    /// A GPU executor on `device`, or the CPU reference when `device` is None.
    pub fn new(device: Option<&std::sync::Arc<crate::Device>>, plan: &Plan) -> Result<AnyExecutor> {
        Ok(match device {
            Some(d) => AnyExecutor::Gpu(GpuExecutor::new(d.clone(), plan)?),
            None => AnyExecutor::Cpu(CpuExecutor::new(plan)),
        })
    }
}

impl Executor for AnyExecutor {
    fn plan(&self) -> &Plan {
        match self {
            AnyExecutor::Gpu(e) => e.plan(),
            AnyExecutor::Cpu(e) => e.plan(),
        }
    }
    fn run(&mut self, inputs: &[(&str, &Tensor)]) -> Result<Outputs> {
        match self {
            AnyExecutor::Gpu(e) => e.run(inputs),
            AnyExecutor::Cpu(e) => e.run(inputs),
        }
    }
    fn set_parameter(&mut self, name: &str, t: &Tensor) -> Result<()> {
        match self {
            AnyExecutor::Gpu(e) => e.set_parameter(name, t),
            AnyExecutor::Cpu(e) => e.set_parameter(name, t),
        }
    }
    fn set_state(&mut self, name: &str, t: &Tensor) -> Result<()> {
        match self {
            AnyExecutor::Gpu(e) => e.set_state(name, t),
            AnyExecutor::Cpu(e) => e.set_state(name, t),
        }
    }
    fn read_value(&self, name: &str) -> Result<Tensor> {
        match self {
            AnyExecutor::Gpu(e) => e.read_value(name),
            AnyExecutor::Cpu(e) => e.read_value(name),
        }
    }
    fn take_persistent_from(&mut self, other: &Self) -> Result<()> {
        match (self, other) {
            (AnyExecutor::Gpu(a), AnyExecutor::Gpu(b)) => a.copy_persistent_from(b),
            (AnyExecutor::Cpu(a), AnyExecutor::Cpu(b)) => a.take_persistent_from(b),
            _ => Err(Error::Invalid("persistent values can only be copied between executors of one backend".into())),
        }
    }
}
