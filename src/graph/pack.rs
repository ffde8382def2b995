//! Packed inputs, the lowering pass behind `Op::packed_inputs`: the members
//! of each packed range of a node live back to back in one buffer of their
//! own (`kernel::pack_layout`), so one binding covers them all and a
//! multi-tensor kernel (the optimizer's update of every parameter, the
//! global gradient norm) is one dispatch instead of one per tensor.
//!
//! A range is either persistent (parameters or state: the pack is where they
//! live, and their in-place updates write there) or intermediate (values the
//! producers then write straight into the pack). A value lives in one place
//! only, so an intermediate member that is already packed elsewhere (one
//! gradient shared by two parameters), or that is not a plain intermediate
//! (an input, a parameter), is first copied by an inserted `copy` node.

use super::fusion::Lowered;
use super::{Graph, Node, NodeId, Value, ValueId, ValueKind};
use crate::ops::kernel::pack_layout;
use crate::ops::layout::Copy;
use crate::tensor::TensorInfo;
use crate::{Error, Result};
use std::sync::Arc;

/// One packed buffer.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Pack {
    pub members: Vec<ValueId>,
    /// Byte offset of each member.
    pub offsets: Vec<u64>,
    pub bytes: u64,
}

/// Every pack of a lowered graph.
#[derive(Clone, Debug, Default)]
pub struct Packs {
    pub packs: Vec<Pack>,
    /// Per value: (pack, byte offset) for members.
    pub member_of: Vec<Option<(usize, u64)>>,
}

fn is_base_persistent(g: &Graph, v: ValueId) -> bool {
    let val = g.value(v);
    matches!(val.kind, ValueKind::Parameter | ValueKind::State) && val.updates.is_none()
}

fn is_plain_intermediate(g: &Graph, v: ValueId) -> bool {
    let val = g.value(v);
    val.kind == ValueKind::Intermediate && val.updates.is_none() && val.producer.is_some()
}

/// Inserts the copies that give every member of an intermediate range a
/// place of its own, in front of the node that packs it.
pub fn separate(lowered: &mut Lowered) -> Result<()> {
    let g = &lowered.graph;
    let mut claimed = vec![false; g.values().len()];
    let mut packed_lists: Vec<Vec<ValueId>> = Vec::new();
    let mut values = g.values.clone();
    let mut nodes: Vec<Node> = Vec::with_capacity(g.nodes().len());
    let mut origin = Vec::with_capacity(g.nodes().len());
    for (i, node) in g.nodes().iter().enumerate() {
        let mut node = node.clone();
        for range in node.op.packed_inputs() {
            let Some(&first) = node.inputs.get(range.start) else {
                return Err(Error::Invalid(format!(
                    "node {i} ({}): packed range {range:?} is out of its inputs",
                    node.op.name()
                )));
            };
            if range.end > node.inputs.len() {
                return Err(Error::Invalid(format!(
                    "node {i} ({}): packed range {range:?} is out of its inputs",
                    node.op.name()
                )));
            }
            // The same members in the same order as an earlier range share its pack.
            if packed_lists.iter().any(|l: &Vec<ValueId>| l.as_slice() == &node.inputs[range.clone()]) {
                continue;
            }
            let persistent = is_base_persistent(g, first);
            for k in range.clone() {
                let v = node.inputs[k];
                if persistent {
                    if !is_base_persistent(g, v) || claimed[v.0] {
                        return Err(Error::Invalid(format!(
                            "node {i} ({}): '{}' cannot join the packed parameters and state of input {k}: it is {}",
                            node.op.name(),
                            g.label(v),
                            if claimed[v.0] {
                                "packed twice"
                            } else {
                                "not a parameter or state (or is an updated version of one)"
                            }
                        )));
                    }
                } else if claimed.get(v.0).copied().unwrap_or(false) || !is_plain_intermediate(g, v) {
                    // A copy that this pack owns.
                    let c = ValueId(values.len());
                    values.push(Value {
                        info: g.info(v).clone(),
                        kind: ValueKind::Intermediate,
                        name: None,
                        producer: None,
                        updates: None,
                        data: None,
                    });
                    claimed.push(false);
                    nodes.push(Node { op: Arc::new(Copy), inputs: vec![v], outputs: vec![c] });
                    origin.push(lowered.origin[i]);
                    node.inputs[k] = c;
                }
                let v = node.inputs[k];
                claimed[v.0] = true;
            }
            packed_lists.push(node.inputs[range].to_vec());
        }
        nodes.push(node);
        origin.push(lowered.origin[i]);
    }
    for v in &mut values {
        v.producer = None;
    }
    for (i, node) in nodes.iter().enumerate() {
        for (k, &o) in node.outputs.iter().enumerate() {
            values[o.0].producer = Some((NodeId(i), k));
        }
    }
    lowered.graph.values = values;
    lowered.graph.nodes = nodes;
    lowered.origin = origin;
    Ok(())
}

/// The packs of the scheduled nodes (after `separate`).
pub fn plan(g: &Graph, steps: &[NodeId]) -> Packs {
    let mut packs = Packs { packs: Vec::new(), member_of: vec![None; g.values().len()] };
    for &n in steps {
        let node = g.node(n);
        for range in node.op.packed_inputs() {
            let members: Vec<ValueId> = node.inputs[range].to_vec();
            if packs.packs.iter().any(|p| p.members == members) {
                continue;
            }
            let infos: Vec<TensorInfo> = members.iter().map(|&v| g.info(v).clone()).collect();
            let (offsets, bytes) = pack_layout(&infos);
            let k = packs.packs.len();
            for (&v, &o) in members.iter().zip(&offsets) {
                packs.member_of[v.0] = Some((k, o));
            }
            packs.packs.push(Pack { members, offsets, bytes });
        }
    }
    packs
}

impl Packs {
    /// The pack that holds the k-th packed range of node `n`.
    pub fn of_range(&self, g: &Graph, n: NodeId, k: usize) -> Option<usize> {
        let range = g.node(n).op.packed_inputs().into_iter().nth(k)?;
        let first = *g.node(n).inputs.get(range.start)?;
        self.member_of[first.0].map(|(p, _)| p)
    }
}
