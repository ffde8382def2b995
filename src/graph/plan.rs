//! Compiling a graph: which nodes run in which order, how long each value
//! lives, and which buffer holds it. Device-independent: both executors run
//! the same `Plan`.

use super::memory::{Lifetime, MemoryPlan};
use super::{Graph, NodeId, ValueId, ValueKind};
use crate::tensor::TensorInfo;
use crate::{Error, Result};
use std::sync::Arc;

/// Where a buffer the GPU executor needs comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Placement {
    /// Its own buffer: inputs, parameters, state and graph outputs.
    Dedicated(ValueId),
    /// A shared buffer of the memory plan.
    Shared(usize),
}

/// A compiled graph.
#[derive(Clone, Debug)]
pub struct Plan {
    graph: Arc<Graph>,
    schedule: Vec<NodeId>,
    /// Per value: the plan's placement (None for values no scheduled node touches).
    placement: Vec<Option<Placement>>,
    /// Per schedule step: the shared buffer of each scratch buffer of the node.
    scratch: Vec<Vec<(TensorInfo, usize)>>,
    memory: MemoryPlan,
}

impl Plan {
    /// Schedules the nodes the outputs need, computes lifetimes and plans memory.
    pub fn new(graph: &Graph) -> Result<Plan> {
        if graph.outputs().is_empty() && graph.side_effect_nodes().is_empty() {
            return Err(Error::Invalid("the graph has no outputs: declare some with Graph::output".into()));
        }
        let schedule = schedule(graph);
        let n_values = graph.values().len();

        // Lifetimes of intermediates: from the step that writes them to the last step that reads them.
        let mut first = vec![usize::MAX; n_values];
        let mut last = vec![0usize; n_values];
        for (step, &nid) in schedule.iter().enumerate() {
            let node = graph.node(nid);
            for &v in &node.outputs {
                first[v.0] = step;
                last[v.0] = last[v.0].max(step);
            }
            for &v in &node.inputs {
                last[v.0] = last[v.0].max(step);
            }
        }
        let is_output = |v: usize| graph.outputs().iter().any(|(_, o)| o.0 == v);
        check_update_order(graph, &schedule)?;

        let mut items = Vec::new();
        let mut owners = Vec::new(); // Ok(value) or Err((step, k)) for scratch
        for v in 0..n_values {
            let val = &graph.values()[v];
            if val.kind == ValueKind::Intermediate && val.updates.is_none() && first[v] != usize::MAX && !is_output(v) {
                items.push(Lifetime { bytes: val.info.gpu_bytes(), first: first[v], last: last[v] });
                owners.push(Ok(v));
            }
        }
        let mut scratch_infos = Vec::new();
        for (step, &nid) in schedule.iter().enumerate() {
            let node = graph.node(nid);
            let ins: Vec<TensorInfo> = node.inputs.iter().map(|&v| graph.info(v).clone()).collect();
            let outs: Vec<TensorInfo> = node.outputs.iter().map(|&v| graph.info(v).clone()).collect();
            let s = node.op.scratch(&ins, &outs);
            for (k, info) in s.iter().enumerate() {
                items.push(Lifetime { bytes: info.gpu_bytes(), first: step, last: step });
                owners.push(Err((step, k)));
            }
            scratch_infos.push(s);
        }
        let memory = MemoryPlan::new(&items);

        let mut placement = vec![None; n_values];
        let mut scratch: Vec<Vec<(TensorInfo, usize)>> = scratch_infos.iter().map(|_| Vec::new()).collect();
        for (i, owner) in owners.iter().enumerate() {
            match *owner {
                Ok(v) => placement[v] = Some(Placement::Shared(memory.slot_of[i])),
                Err((step, k)) => scratch[step].push((scratch_infos[step][k].clone(), memory.slot_of[i])),
            }
        }
        for v in 0..n_values {
            let val = &graph.values()[v];
            if let Some(base) = val.updates {
                placement[v] = Some(Placement::Dedicated(base));
            } else if placement[v].is_none() && (val.kind != ValueKind::Intermediate || is_output(v)) {
                placement[v] = Some(Placement::Dedicated(ValueId(v)));
            }
        }
        Ok(Plan { graph: Arc::new(graph.clone()), schedule, placement, scratch, memory })
    }

    pub fn graph(&self) -> &Graph {
        &self.graph
    }
    /// The nodes that run, in order.
    pub fn schedule(&self) -> &[NodeId] {
        &self.schedule
    }
    pub fn placement(&self, v: ValueId) -> Option<Placement> {
        self.placement[v.0]
    }
    /// Scratch buffers of schedule step `step`: their info and shared buffer.
    pub fn scratch(&self, step: usize) -> &[(TensorInfo, usize)] {
        &self.scratch[step]
    }
    pub fn memory(&self) -> &MemoryPlan {
        &self.memory
    }
    /// Bytes of intermediates and scratch after sharing, and without it.
    pub fn memory_report(&self) -> (u64, u64) {
        (self.memory.planned_bytes(), self.memory.unshared_bytes)
    }
}

/// An in-place update overwrites its parameter's buffer, so every reader of
/// the old version must run before (or be) the updating node.
fn check_update_order(graph: &Graph, schedule: &[NodeId]) -> Result<()> {
    for (s, &nid) in schedule.iter().enumerate() {
        let node = graph.node(nid);
        for &o in &node.outputs {
            let Some(base) = graph.value(o).updates else { continue };
            // The version this node overwrites: its input living in the same buffer.
            for &old in node.inputs.iter().filter(|&&i| graph.persistent_base(i) == Some(base)) {
                if let Some(&reader) = schedule[s + 1..].iter().find(|&&r| graph.node(r).inputs.contains(&old)) {
                    return Err(Error::Invalid(format!(
                        "node {} ({}) reads '{}' after node {} ({}) updated it in place",
                        reader.0,
                        graph.node(reader).op.name(),
                        graph.label(base),
                        nid.0,
                        node.op.name()
                    )));
                }
            }
        }
    }
    Ok(())
}

/// Nodes the outputs and the in-place updates depend on, in insertion order
/// (which is topological: a node's inputs exist before it is added).
fn schedule(graph: &Graph) -> Vec<NodeId> {
    let mut needed = vec![false; graph.nodes().len()];
    let mut stack: Vec<ValueId> = graph.outputs().iter().map(|(_, v)| *v).collect();
    for n in graph.side_effect_nodes() {
        needed[n.0] = true;
        stack.extend(graph.node(n).inputs.iter().copied());
    }
    let mut seen = vec![false; graph.values().len()];
    while let Some(v) = stack.pop() {
        if std::mem::replace(&mut seen[v.0], true) {
            continue;
        }
        if let Some((n, _)) = graph.value(v).producer {
            needed[n.0] = true;
            stack.extend(graph.node(n).inputs.iter().copied());
        }
    }
    (0..graph.nodes().len()).filter(|&i| needed[i]).map(NodeId).collect()
}
