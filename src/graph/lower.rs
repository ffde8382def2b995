//! The first lowering pass of `Plan`: nodes whose op offers an equivalent
//! made of other nodes (`Op::lower`) are replaced by it, in place, so that
//! fusion sees the elementwise parts (batch_norm2d's normalisation, its
//! backward's input gradient) next to their neighbours.

use super::fusion::Lowered;
use super::{Graph, NodeId};
use crate::{Error, Result};

/// The graph with every scheduled node that lowers replaced by its equivalent.
pub fn decompose(graph: &Graph, schedule: &[NodeId]) -> Result<Lowered> {
    let mut scheduled = vec![false; graph.nodes().len()];
    for &n in schedule {
        scheduled[n.0] = true;
    }
    let mut out = graph.clone();
    out.nodes.clear();
    let mut origin = Vec::new();
    for (i, node) in graph.nodes().iter().enumerate() {
        let start = out.nodes.len();
        let stand_ins = if scheduled[i] { node.op.lower(&mut out, &node.inputs)? } else { None };
        let Some(stand_ins) = stand_ins else {
            out.nodes.truncate(start);
            out.nodes.push(node.clone());
            origin.push(NodeId(i));
            continue;
        };
        if stand_ins.len() != node.outputs.len() {
            return Err(Error::Invalid(format!(
                "node {i} ({}): its lowering gives {} values for {} outputs",
                node.op.name(),
                stand_ins.len(),
                node.outputs.len()
            )));
        }
        // The new nodes compute the node's own output values: rename each stand-in.
        for (&new, &old) in stand_ins.iter().zip(&node.outputs) {
            let made_here = out.nodes[start..].iter().any(|n| n.outputs.contains(&new));
            if !made_here || out.info(new) != out.info(old) {
                return Err(Error::Invalid(format!(
                    "node {i} ({}): its lowering does not compute output {}",
                    node.op.name(),
                    out.label(old)
                )));
            }
            for n in &mut out.nodes[start..] {
                for v in n.inputs.iter_mut().chain(n.outputs.iter_mut()) {
                    if *v == new {
                        *v = old;
                    }
                }
            }
        }
        origin.extend(std::iter::repeat_n(NodeId(i), out.nodes.len() - start));
    }
    for v in &mut out.values {
        v.producer = None;
    }
    for (i, node) in out.nodes.iter().enumerate() {
        for (k, &o) in node.outputs.iter().enumerate() {
            out.values[o.0].producer = Some((NodeId(i), k));
        }
    }
    Ok(Lowered { graph: out, fused_kernels: 0, fused_nodes: 0, epilogues: 0, origin })
}
