//! Elementwise fusion, the first lowering pass of `Plan`: maximal chains of
//! f32 elementwise nodes become one `Fused` node each (src/ops/fused.rs), so
//! that a chain costs one dispatch and writes only its last value.
//!
//! A chain grows from a root (walking the schedule backwards, so each chain
//! starts at its last node) into the producers of its operands while
//! - the producer is an elementwise node that no other chain took,
//! - every reader of the value it produces is already in the chain (so the
//!   value is needed nowhere else) and the value is not a graph output,
//! - the chain still fits one kernel (inputs, constants, steps, rank).
//!
//! Fills are folded in as constants (and stay nodes only while something
//! else reads them). Values keep their ids; fused-away intermediates simply
//! lose their producer.

use super::{Graph, NodeId, ValueId};
use crate::Result;
use crate::ops::fused::{self, Elementwise, Fused, FusedConst, FusedStep, Operand};
use crate::tensor::{DType, TensorInfo};
use std::collections::BTreeSet;
use std::sync::Arc;

/// A graph after fusion, with counts for the plan's report.
pub struct Lowered {
    pub graph: Graph,
    pub fused_kernels: usize,
    pub fused_nodes: usize,
    /// Per node of `graph`: the node of the built graph it stands for (a
    /// fused kernel: the last node of its chain).
    pub origin: Vec<NodeId>,
}

/// The graph unchanged (the `fuse: false` plan option).
pub fn unfused(graph: &Graph) -> Lowered {
    Lowered { graph: graph.clone(), fused_kernels: 0, fused_nodes: 0, origin: (0..graph.nodes().len()).map(NodeId).collect() }
}

/// What fusion sees of a node: its elementwise kind when every input and
/// its single output are f32 and it updates nothing in place.
fn kind_of(g: &Graph, n: NodeId) -> Option<Elementwise> {
    let node = g.node(n);
    let kind = node.op.elementwise()?;
    let [out] = node.outputs.as_slice() else { return None };
    let f32_only = g.dtype(*out) == DType::F32 && node.inputs.iter().all(|&v| g.dtype(v) == DType::F32);
    (f32_only && g.value(*out).updates.is_none() && node.op.inplace().is_empty()).then_some(kind)
}

/// The constant a value is, when a fill produced it.
fn constant_of(g: &Graph, v: ValueId) -> Option<NodeId> {
    let (p, _) = g.value(v).producer?;
    matches!(kind_of(g, p), Some(Elementwise::Constant(_))).then_some(p)
}

/// A chain's external inputs and constants, in order of first use.
fn chain_io(g: &Graph, members: &BTreeSet<NodeId>) -> (Vec<ValueId>, Vec<ValueId>) {
    let (mut inputs, mut consts) = (Vec::new(), Vec::new());
    for &m in members {
        for &v in &g.node(m).inputs {
            let inside = g.value(v).producer.is_some_and(|(p, _)| members.contains(&p));
            if inside {
                continue;
            }
            let list = if constant_of(g, v).is_some() { &mut consts } else { &mut inputs };
            if !list.contains(&v) {
                list.push(v);
            }
        }
    }
    (inputs, consts)
}

/// Whether `members` still make one kernel.
fn chain_fits(g: &Graph, members: &BTreeSet<NodeId>, root_out: ValueId) -> bool {
    let (inputs, consts) = chain_io(g, members);
    let infos: Vec<TensorInfo> = inputs.iter().map(|&v| g.info(v).clone()).collect();
    fused::fits(g.shape(root_out), &infos, consts.len(), members.len())
}

/// Fuses the elementwise chains among the scheduled nodes.
pub fn fuse_elementwise(graph: &Graph, schedule: &[NodeId]) -> Result<Lowered> {
    let g = graph;
    let mut readers: Vec<Vec<NodeId>> = vec![Vec::new(); g.values().len()];
    for &n in schedule {
        for &v in &g.node(n).inputs {
            if !readers[v.0].contains(&n) {
                readers[v.0].push(n);
            }
        }
    }
    let mut is_output = vec![false; g.values().len()];
    for (_, v) in g.outputs() {
        is_output[v.0] = true;
    }
    let mut taken = vec![false; g.nodes().len()];
    let mut chains: Vec<BTreeSet<NodeId>> = Vec::new();
    for &root in schedule.iter().rev() {
        if taken[root.0] || !matches!(kind_of(g, root), Some(k) if !matches!(k, Elementwise::Constant(_))) {
            continue;
        }
        let root_out = g.node(root).outputs[0];
        let mut members = BTreeSet::from([root]);
        loop {
            let mut grown = false;
            let snapshot: Vec<NodeId> = members.iter().copied().collect();
            for m in snapshot {
                for &v in &g.node(m).inputs {
                    let Some((p, _)) = g.value(v).producer else { continue };
                    let fusable = matches!(kind_of(g, p), Some(k) if !matches!(k, Elementwise::Constant(_)));
                    if members.contains(&p) || !fusable || taken[p.0] || is_output[v.0] {
                        continue;
                    }
                    if !readers[v.0].iter().all(|r| members.contains(r)) {
                        continue;
                    }
                    members.insert(p);
                    if chain_fits(g, &members, root_out) {
                        grown = true;
                    } else {
                        members.remove(&p);
                    }
                }
            }
            if !grown {
                break;
            }
        }
        let (_, consts) = chain_io(g, &members);
        if (members.len() >= 2 || !consts.is_empty()) && chain_fits(g, &members, root_out) {
            for &m in &members {
                taken[m.0] = true;
            }
            chains.push(members);
        }
    }
    build(g, chains)
}

/// The lowered graph: each chain's root replaced by its fused node, the
/// other members dropped.
fn build(g: &Graph, chains: Vec<BTreeSet<NodeId>>) -> Result<Lowered> {
    let mut chain_of: Vec<Option<usize>> = vec![None; g.nodes().len()];
    for (c, members) in chains.iter().enumerate() {
        for &m in members {
            chain_of[m.0] = Some(c);
        }
    }
    let mut out = g.clone();
    out.nodes.clear();
    let mut origin = Vec::new();
    let mut fused_nodes = 0;
    for (i, node) in g.nodes().iter().enumerate() {
        let n = NodeId(i);
        let Some(c) = chain_of[i] else {
            out.nodes.push(node.clone());
            origin.push(n);
            continue;
        };
        let members = &chains[c];
        let root = *members.iter().next_back().expect("chains are not empty");
        if n != root {
            continue;
        }
        let (inputs, consts) = chain_io(g, members);
        let order: Vec<NodeId> = members.iter().copied().collect();
        let mut steps = Vec::with_capacity(order.len());
        for &m in &order {
            let mn = g.node(m);
            let args = mn
                .inputs
                .iter()
                .map(|&v| match g.value(v).producer {
                    Some((p, _)) if members.contains(&p) => Operand::Step(order.iter().position(|&o| o == p).expect("member")),
                    _ => match consts.iter().position(|&c| c == v) {
                        Some(k) => Operand::Const(k),
                        None => Operand::Input(inputs.iter().position(|&x| x == v).expect("chain input")),
                    },
                })
                .collect();
            let kind = kind_of(g, m).expect("members are elementwise");
            steps.push(FusedStep { op: mn.op.clone(), kind, args, out: g.info(mn.outputs[0]).clone() });
        }
        let consts = consts
            .iter()
            .map(|&v| {
                let p = constant_of(g, v).expect("constant");
                let Some(Elementwise::Constant(value)) = kind_of(g, p) else { unreachable!("constant_of checked the kind") };
                FusedConst { op: g.node(p).op.clone(), value }
            })
            .collect();
        fused_nodes += order.len();
        out.nodes.push(super::Node { op: Arc::new(Fused { steps, consts }), inputs, outputs: node.outputs.clone() });
        origin.push(n);
    }
    // Producers point into the new node list; fused-away values have none.
    for v in &mut out.values {
        v.producer = None;
    }
    for (i, node) in out.nodes.iter().enumerate() {
        for (k, &o) in node.outputs.iter().enumerate() {
            out.values[o.0].producer = Some((NodeId(i), k));
        }
    }
    Ok(Lowered { graph: out, fused_kernels: chains.len(), fused_nodes, origin })
}
