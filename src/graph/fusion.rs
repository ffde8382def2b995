//! Elementwise fusion, a lowering pass of `Plan`: maximal chains of f32
//! elementwise nodes become one `Fused` node each (src/ops/fused.rs), so
//! that a chain costs one dispatch and writes only the values other nodes
//! read.
//!
//! A chain grows from a root (walking the schedule backwards, so each chain
//! starts at its last node) into the producers of its operands, cheapest
//! first (the producer adding the fewest kernel inputs), while
//! - the producer is an elementwise node that no other chain took,
//! - the chain still fits one kernel (bindings, constants, steps, rank),
//! - the value it produces is read only inside the chain, or has the root's
//!   shape: then it becomes one more output of the kernel (BN-apply feeds
//!   both the swish after it and, in training, the swish's backward),
//! - and every other reader of such an extra output comes after the root:
//!   the fused node takes the root's place in the order, so each reader
//!   still runs after its producer (and no cycle through outside nodes can
//!   form).
//!
//! Lone elementwise nodes become one-step chains too: the generated kernel
//! moves four elements per lane where the static kernels move one.
//!
//! Fills are folded in as constants (and stay nodes only while something
//! else reads them). Values keep their ids; fused-away intermediates simply
//! lose their producer.
//!
//! No member may read a parameter or state that an in-place update changes
//! between the member's place and the root's (it would read the new bytes).
//!
//! Epilogues: a chain whose input is the only use of a convolution's output
//! (`Op::takes_epilogue`) and whose other inputs are single, per-channel or
//! full-shape values becomes that convolution's epilogue: one
//! `WithEpilogue` node at the root's place (src/ops/epilogue.rs), the same
//! bits as the two kernels.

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
    /// Fused kernels that became the epilogue of the node producing their input.
    pub epilogues: usize,
    /// Per node of `graph`: the node of the built graph it stands for (a
    /// fused kernel: the last node of its chain).
    pub origin: Vec<NodeId>,
}

/// The graph unchanged (the `fuse: false` plan option).
pub fn unfused(graph: &Graph) -> Lowered {
    Lowered {
        graph: graph.clone(),
        fused_kernels: 0,
        fused_nodes: 0,
        epilogues: 0,
        origin: (0..graph.nodes().len()).map(NodeId).collect(),
    }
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

fn fusable(g: &Graph, n: NodeId) -> bool {
    matches!(kind_of(g, n), Some(k) if !matches!(k, Elementwise::Constant(_)))
}

/// The constant a value is, when a fill produced it.
fn constant_of(g: &Graph, v: ValueId) -> Option<NodeId> {
    let (p, _) = g.value(v).producer?;
    matches!(kind_of(g, p), Some(Elementwise::Constant(_))).then_some(p)
}

/// Who reads what, among the scheduled nodes, and where parameters and
/// state are updated in place.
struct Uses {
    readers: Vec<Vec<NodeId>>,
    is_output: Vec<bool>,
    /// Per persistent base value: the nodes that update it in place, in order.
    updates: std::collections::HashMap<ValueId, Vec<NodeId>>,
}

impl Uses {
    /// Whether a node after `from` and up to `to` updates in place a
    /// parameter or state that `node` reads. Fused nodes run at their
    /// chain's root (and an epilogue host at its chain's): moved past such
    /// an update, a read would see the new bytes where the CPU reads the old.
    fn updated_between(&self, g: &Graph, node: &super::Node, from: NodeId, to: NodeId) -> bool {
        node.inputs
            .iter()
            .filter_map(|&v| g.persistent_base(v))
            .any(|b| self.updates.get(&b).is_some_and(|at| at.iter().any(|u| from < *u && *u <= to)))
    }
}

/// A chain under construction.
struct Chain {
    members: BTreeSet<NodeId>,
    root: NodeId,
}

impl Chain {
    fn root_out(&self, g: &Graph) -> ValueId {
        g.node(self.root).outputs[0]
    }

    /// External inputs and constants, in order of first use.
    fn io(&self, g: &Graph) -> (Vec<ValueId>, Vec<ValueId>) {
        let (mut inputs, mut consts) = (Vec::new(), Vec::new());
        for &m in &self.members {
            for &v in &g.node(m).inputs {
                if g.value(v).producer.is_some_and(|(p, _)| self.members.contains(&p)) {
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

    /// Member values read outside the chain (besides the root's): extra outputs.
    fn extra_outputs(&self, g: &Graph, uses: &Uses) -> Vec<ValueId> {
        self.members
            .iter()
            .filter(|&&m| m != self.root)
            .map(|&m| g.node(m).outputs[0])
            .filter(|v| uses.is_output[v.0] || uses.readers[v.0].iter().any(|r| !self.members.contains(r)))
            .collect()
    }

    /// Every condition for one kernel: size, output shapes, and a place in the order.
    fn valid(&self, g: &Graph, uses: &Uses, max_bindings: usize) -> bool {
        let (inputs, consts) = self.io(g);
        let extra = self.extra_outputs(g, uses);
        let shape = g.shape(self.root_out(g));
        if extra.iter().any(|&v| g.shape(v) != shape) {
            return false;
        }
        let infos: Vec<TensorInfo> = inputs.iter().map(|&v| g.info(v).clone()).collect();
        if !fused::fits(shape, &infos, 1 + extra.len(), consts.len(), self.members.len(), max_bindings) {
            return false;
        }
        let order_kept = extra
            .iter()
            .all(|&v| uses.readers[v.0].iter().filter(|r| !self.members.contains(r)).all(|r| r.0 > self.root.0));
        order_kept && !self.members.iter().any(|&m| uses.updated_between(g, g.node(m), m, self.root))
    }
}

/// Fuses the elementwise chains among the scheduled nodes; kernels bind at
/// most `max_bindings` buffers.
pub fn fuse_elementwise(graph: &Graph, schedule: &[NodeId], max_bindings: usize) -> Result<Lowered> {
    let g = graph;
    let mut uses = Uses {
        readers: vec![Vec::new(); g.values().len()],
        is_output: vec![false; g.values().len()],
        updates: Default::default(),
    };
    for &n in schedule {
        let node = g.node(n);
        for &v in &node.inputs {
            if !uses.readers[v.0].contains(&n) {
                uses.readers[v.0].push(n);
            }
        }
        for (_, i) in node.op.inplace() {
            if let Some(b) = node.inputs.get(i).and_then(|&v| g.persistent_base(v)) {
                uses.updates.entry(b).or_default().push(n);
            }
        }
    }
    for (_, v) in g.outputs() {
        uses.is_output[v.0] = true;
    }
    let mut taken = vec![false; g.nodes().len()];
    let mut chains: Vec<Chain> = Vec::new();
    for &root in schedule.iter().rev() {
        if taken[root.0] || !fusable(g, root) {
            continue;
        }
        let mut chain = Chain { members: BTreeSet::from([root]), root };
        loop {
            let inputs_now = chain.io(g).0.len();
            let mut best: Option<(usize, NodeId)> = None;
            let candidates: BTreeSet<NodeId> = chain
                .members
                .iter()
                .flat_map(|&m| g.node(m).inputs.iter().filter_map(|&v| g.value(v).producer.map(|(p, _)| p)))
                .collect();
            for p in candidates {
                if chain.members.contains(&p) || taken[p.0] || !fusable(g, p) {
                    continue;
                }
                chain.members.insert(p);
                if chain.valid(g, &uses, max_bindings) {
                    let cost = chain.io(g).0.len().saturating_sub(inputs_now);
                    if best.is_none_or(|b| (cost, p) < b) {
                        best = Some((cost, p));
                    }
                }
                chain.members.remove(&p);
            }
            match best {
                Some((_, p)) => {
                    chain.members.insert(p);
                }
                None => break,
            }
        }
        // Even one node alone runs better as a generated kernel (four
        // elements per lane where the shape allows), if it fits one.
        if chain.valid(g, &uses, max_bindings) {
            for &m in &chain.members {
                taken[m.0] = true;
            }
            chains.push(chain);
        }
    }
    build(g, &uses, chains)
}

/// The fused node of a chain, and its op.
fn fused_node(g: &Graph, uses: &Uses, chain: &Chain) -> (Fused, super::Node) {
    let (inputs, consts) = chain.io(g);
    let order: Vec<NodeId> = chain.members.iter().copied().collect();
    let step_of = |p: NodeId| order.iter().position(|&o| o == p).expect("member");
    let mut steps = Vec::with_capacity(order.len());
    for &m in &order {
        let mn = g.node(m);
        let args = mn
            .inputs
            .iter()
            .map(|&v| match g.value(v).producer {
                Some((p, _)) if chain.members.contains(&p) => Operand::Step(step_of(p)),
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
            let Some(Elementwise::Constant(value)) = kind_of(g, p) else {
                unreachable!("constant_of checked the kind")
            };
            FusedConst { op: g.node(p).op.clone(), value }
        })
        .collect();
    let extra_values = chain.extra_outputs(g, uses);
    let extra = extra_values.iter().map(|&v| step_of(g.value(v).producer.expect("member output").0)).collect();
    let mut outputs = vec![chain.root_out(g)];
    outputs.extend(extra_values);
    let op = Fused { steps, consts, extra };
    (op.clone(), super::Node { op: Arc::new(op), inputs, outputs })
}

/// The node whose only output a fused node can take as its epilogue (the
/// main kernel applies the chain as it stores): a producer of one of the
/// chain's inputs that `takes_epilogue`, whose output nothing else reads,
/// with every other input of the chain one an epilogue can index.
/// Returns the producer and the position of its output among the inputs.
fn epilogue_host(
    g: &Graph,
    uses: &Uses,
    chain: &Chain,
    node: &super::Node,
    chain_of: &[Option<usize>],
) -> Option<(NodeId, usize)> {
    if node.outputs.len() != 1 {
        return None;
    }
    let out_shape = g.shape(node.outputs[0]);
    node.inputs.iter().enumerate().find_map(|(k, &v)| {
        let (p, _) = g.value(v).producer?;
        let host = g.node(p);
        let alone = host.outputs.len() == 1
            && !uses.is_output[v.0]
            && uses.readers[v.0].iter().all(|r| chain.members.contains(r));
        let infos: Vec<TensorInfo> = host.inputs.iter().map(|&i| g.info(i).clone()).collect();
        let indexable = node
            .inputs
            .iter()
            .enumerate()
            .all(|(j, &u)| j == k || fused::EpilogueRead::of(g.info(u), g.shape(v)).is_some());
        let fits = g.shape(v) == out_shape
            && g.dtype(v) == DType::F32
            && host.op.inplace().is_empty()
            && g.value(v).updates.is_none();
        (chain_of[p.0].is_none()
            && alone
            && fits
            && indexable
            && !uses.updated_between(g, host, p, chain.root)
            && host.op.takes_epilogue(&infos))
        .then_some((p, k))
    })
}

/// The lowered graph: each chain's fused node in its root's place, the
/// other members dropped; a chain that is the epilogue of its input's
/// producer takes that producer along (one node, at the root's place).
fn build(g: &Graph, uses: &Uses, chains: Vec<Chain>) -> Result<Lowered> {
    let mut chain_of: Vec<Option<usize>> = vec![None; g.nodes().len()];
    for (c, chain) in chains.iter().enumerate() {
        for &m in &chain.members {
            chain_of[m.0] = Some(c);
        }
    }
    let fused: Vec<(Fused, super::Node)> = chains.iter().map(|c| fused_node(g, uses, c)).collect();
    // Each chain's epilogue host, if any (a host serves one chain).
    let mut hosted: Vec<Option<(NodeId, usize)>> = vec![None; chains.len()];
    let mut is_host = vec![false; g.nodes().len()];
    for (c, chain) in chains.iter().enumerate() {
        if let Some((p, k)) = epilogue_host(g, uses, chain, &fused[c].1, &chain_of)
            && !is_host[p.0]
        {
            is_host[p.0] = true;
            hosted[c] = Some((p, k));
        }
    }
    let mut out = g.clone();
    out.nodes.clear();
    let mut origin = Vec::new();
    let mut fused_nodes = 0;
    for (i, node) in g.nodes().iter().enumerate() {
        match chain_of[i] {
            None if is_host[i] => continue,
            None => out.nodes.push(node.clone()),
            Some(c) if chains[c].root.0 == i => {
                fused_nodes += chains[c].members.len();
                out.nodes.push(match hosted[c] {
                    None => fused[c].1.clone(),
                    Some((p, k)) => with_epilogue(g.node(p), &fused[c].0, &fused[c].1, k),
                });
            }
            Some(_) => continue,
        }
        origin.push(NodeId(i));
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
    let epilogues = hosted.iter().filter(|h| h.is_some()).count();
    Ok(Lowered { graph: out, fused_kernels: chains.len(), fused_nodes, epilogues, origin })
}

/// The host node with the fused chain as its epilogue: the host's inputs,
/// then the chain's other inputs; the chain's output.
fn with_epilogue(host: &super::Node, chain: &Fused, fused: &super::Node, value_input: usize) -> super::Node {
    let chain = chain.clone();
    let mut inputs = host.inputs.clone();
    inputs.extend(fused.inputs.iter().enumerate().filter(|&(j, _)| j != value_input).map(|(_, &v)| v));
    let op = crate::ops::epilogue::WithEpilogue {
        main: host.op.clone(),
        main_inputs: host.inputs.len(),
        chain,
        value_input,
    };
    super::Node { op: Arc::new(op), inputs, outputs: fused.outputs.clone() }
}
