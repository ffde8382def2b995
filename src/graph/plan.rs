//! Compiling a graph: which nodes run in which order, how long each value
//! lives, and which buffer holds it. Device-independent: both executors run
//! the same `Plan`.
//!
//! A plan holds the graph twice. The CPU executor runs it as built, node by
//! node through each op's reference: it is the oracle. The GPU executor runs
//! the *lowered* graph (`plan::lower`): chains of elementwise ops fused into
//! generated kernels, and view ops (reshape, contiguous slices, size-1
//! expands) turned into aliases of their input's buffer, so that they cost
//! neither a dispatch nor memory. Every value of the built graph keeps its id
//! in the lowered one, so names, inputs and outputs mean the same in both.

use super::memory::{Lifetime, MemoryPlan};
use super::{Graph, NodeId, ValueId, ValueKind};
use crate::tensor::TensorInfo;
use crate::{Error, Result};
use std::sync::Arc;

/// Byte offsets of views into their input's buffer are multiples of this:
/// WebGPU's largest allowed `min_storage_buffer_offset_alignment`, so a view
/// binds on every adapter. Views that would start elsewhere stay copies.
pub const VIEW_ALIGN: u64 = 256;

/// The buffer behind a value.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Buffer {
    /// A buffer of its own: inputs, parameters, state and graph outputs
    /// (and intermediates a graph output views).
    Dedicated(ValueId),
    /// A shared buffer of the memory plan.
    Shared(usize),
    /// A packed buffer (`Op::packed_inputs`): members at their offsets.
    Pack(usize),
}

/// Where a value's bytes live on the GPU: a buffer and a byte offset into it
/// (non-zero only for views).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Placement {
    pub buffer: Buffer,
    pub offset: u64,
}

/// What lowering did to a graph (printed by `percept bench`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LoweringReport {
    /// Nodes of the built graph that run (the CPU executor's schedule).
    pub nodes: usize,
    /// View nodes that became aliases (no dispatch, no buffer).
    pub views: usize,
    /// Concats whose inputs are written in place by their producers (no dispatch).
    pub placed: usize,
    /// Generated kernels that replace chains of elementwise nodes, and the nodes they replace.
    pub fused_kernels: usize,
    pub fused_nodes: usize,
    /// Fused kernels that became the epilogue of the kernel producing their input.
    pub epilogues: usize,
    /// Nodes the GPU runs.
    pub gpu_nodes: usize,
}

/// Which lowering passes run (both by default; switched off to compare a
/// model's speed and bits with and without them).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PlanOptions {
    /// Replace nodes by their lowerings (`Op::lower`), then fuse chains of
    /// elementwise nodes into generated kernels.
    pub fuse: bool,
    /// Let view nodes alias their input's buffer instead of copying.
    pub views: bool,
    /// Storage buffers a fused kernel may bind (the GPU executor plans again
    /// with its adapter's limit when that is lower).
    pub max_bindings: usize,
}

impl Default for PlanOptions {
    fn default() -> PlanOptions {
        PlanOptions { fuse: true, views: true, max_bindings: crate::ops::fused::MAX_BINDINGS }
    }
}

impl PlanOptions {
    /// Neither pass: every node runs its own kernels, as the graph was built.
    pub const NONE: PlanOptions =
        PlanOptions { fuse: false, views: false, max_bindings: crate::ops::fused::MAX_BINDINGS };
}

/// A compiled graph.
#[derive(Clone, Debug)]
pub struct Plan {
    /// The graph as built, and the nodes the CPU executor runs, in order.
    graph: Arc<Graph>,
    schedule: Vec<NodeId>,
    /// The lowered graph and the nodes the GPU executor runs (views excluded).
    lowered: Arc<Graph>,
    steps: Vec<NodeId>,
    /// Per node of the lowered graph: the built graph's node it stands for.
    origin: Vec<NodeId>,
    /// Per value of the lowered graph: its placement (None for values no GPU step touches).
    placement: Vec<Option<Placement>>,
    /// Per GPU step: the shared buffer of each scratch buffer of the node.
    scratch: Vec<Vec<(TensorInfo, usize)>>,
    memory: MemoryPlan,
    packs: super::pack::Packs,
    report: LoweringReport,
    options: PlanOptions,
}

impl Plan {
    /// Schedules the nodes the outputs need, lowers the graph for the GPU,
    /// computes lifetimes and plans memory.
    pub fn new(graph: &Graph) -> Result<Plan> {
        Plan::with_options(graph, PlanOptions::default())
    }

    /// `new` with a choice of lowering passes.
    pub fn with_options(graph: &Graph, options: PlanOptions) -> Result<Plan> {
        if graph.outputs().is_empty() && graph.side_effect_nodes().is_empty() {
            return Err(Error::Invalid("the graph has no outputs: declare some with Graph::output".into()));
        }
        let schedule = schedule(graph);
        check_update_order(graph, &schedule)?;
        let mut lowered = if options.fuse {
            // Ops with elementwise parts (batch_norm2d) first come apart, so that fusion sees those parts.
            let decomposed = super::lower::decompose(graph, &schedule)?;
            let mut fused = super::fusion::fuse_elementwise(
                &decomposed.graph,
                &self::schedule(&decomposed.graph),
                options.max_bindings,
            )?;
            fused.origin = fused.origin.iter().map(|n| decomposed.origin[n.0]).collect();
            fused
        } else {
            super::fusion::unfused(graph)
        };
        super::pack::separate(&mut lowered)?;
        let all_steps = self::schedule(&lowered.graph);
        let packs = super::pack::plan(&lowered.graph, &all_steps);
        let mut views = if options.views {
            Views::find(&lowered.graph, &all_steps, &packs.member_of)
        } else {
            Views::none(lowered.graph.values().len())
        };
        if options.views {
            views.place_inputs(&lowered.graph, &all_steps, &packs.member_of);
        }
        let steps: Vec<NodeId> = all_steps
            .iter()
            .copied()
            .filter(|n| !views.is_alias_node(&lowered.graph, *n) && !views.elided.contains(n))
            .collect();
        let g = &lowered.graph;
        let n_values = g.values().len();

        // Lifetimes of buffers: from the first step that writes a value (or
        // an input placed in it) to the last step that reads it or any view
        // of it (through its root).
        let mut first = vec![usize::MAX; n_values];
        let mut last = vec![0usize; n_values];
        for (step, &nid) in steps.iter().enumerate() {
            let node = g.node(nid);
            for &v in &node.outputs {
                let r = views.root(v).0;
                first[r.0] = first[r.0].min(step);
                last[r.0] = last[r.0].max(step);
            }
            for &v in &node.inputs {
                let r = views.root(v).0;
                last[r.0] = last[r.0].max(step);
            }
        }
        let is_output = |v: usize| g.outputs().iter().any(|(_, o)| o.0 == v);
        // A root any graph output aliases gets a buffer of its own (outputs are read after the run).
        let mut dedicated_root = vec![false; n_values];
        for (_, o) in g.outputs() {
            dedicated_root[views.root(*o).0.0] = true;
        }

        let mut items = Vec::new();
        let mut owners = Vec::new(); // Ok(value) or Err((step, k)) for scratch
        for v in 0..n_values {
            let val = &g.values()[v];
            let placed_elsewhere = dedicated_root[v] || views.alias[v].is_some() || packs.member_of[v].is_some();
            if val.kind == ValueKind::Intermediate
                && val.updates.is_none()
                && first[v] != usize::MAX
                && !placed_elsewhere
            {
                items.push(Lifetime { bytes: val.info.gpu_bytes(), first: first[v], last: last[v] });
                owners.push(Ok(v));
            }
        }
        let mut scratch_infos = Vec::new();
        for (step, &nid) in steps.iter().enumerate() {
            let node = g.node(nid);
            let ins: Vec<TensorInfo> = node.inputs.iter().map(|&v| g.info(v).clone()).collect();
            let outs: Vec<TensorInfo> = node.outputs.iter().map(|&v| g.info(v).clone()).collect();
            let s = node.op.scratch(&ins, &outs);
            for (k, info) in s.iter().enumerate() {
                items.push(Lifetime { bytes: info.gpu_bytes(), first: step, last: step });
                owners.push(Err((step, k)));
            }
            scratch_infos.push(s);
        }
        let memory = MemoryPlan::new(&items);

        let mut own: Vec<Option<Buffer>> = vec![None; n_values];
        let mut scratch: Vec<Vec<(TensorInfo, usize)>> = scratch_infos.iter().map(|_| Vec::new()).collect();
        for (i, owner) in owners.iter().enumerate() {
            match *owner {
                Ok(v) => own[v] = Some(Buffer::Shared(memory.slot_of[i])),
                Err((step, k)) => scratch[step].push((scratch_infos[step][k].clone(), memory.slot_of[i])),
            }
        }
        // Where each value that owns bytes starts: its buffer and offset.
        let mut own_at: Vec<Option<Placement>> =
            own.iter().map(|b| b.map(|buffer| Placement { buffer, offset: 0 })).collect();
        for v in 0..n_values {
            let val = &g.values()[v];
            if views.alias[v].is_some() || val.updates.is_some() {
                continue;
            }
            if let Some((k, offset)) = packs.member_of[v] {
                own_at[v] = Some(Placement { buffer: Buffer::Pack(k), offset });
            } else if own_at[v].is_none() && (val.kind != ValueKind::Intermediate || is_output(v) || dedicated_root[v])
            {
                own_at[v] = Some(Placement { buffer: Buffer::Dedicated(ValueId(v)), offset: 0 });
            }
        }
        // An in-place update's output lives where the value it overwrites lives.
        for v in 0..n_values {
            if let Some(base) = g.values()[v].updates {
                own_at[v] = own_at[base.0];
            }
        }
        let placement: Vec<Option<Placement>> = (0..n_values)
            .map(|v| {
                let (root, offset) = views.root(ValueId(v));
                own_at[root.0].map(|p| Placement { buffer: p.buffer, offset: p.offset + offset })
            })
            .collect();
        let report = LoweringReport {
            nodes: schedule.len(),
            views: views.count,
            placed: views.elided.len(),
            fused_kernels: lowered.fused_kernels,
            fused_nodes: lowered.fused_nodes,
            epilogues: lowered.epilogues,
            gpu_nodes: steps.len(),
        };
        Ok(Plan {
            graph: Arc::new(graph.clone()),
            schedule,
            lowered: Arc::new(lowered.graph),
            steps,
            origin: lowered.origin,
            placement,
            scratch,
            memory,
            packs,
            report,
            options,
        })
    }

    /// The graph as built (what the CPU executor runs).
    pub fn graph(&self) -> &Graph {
        &self.graph
    }
    /// The nodes of `graph()` that run, in order.
    pub fn schedule(&self) -> &[NodeId] {
        &self.schedule
    }
    /// The lowered graph the GPU executor runs.
    pub fn gpu_graph(&self) -> &Graph {
        &self.lowered
    }
    /// The nodes of `gpu_graph()` that the GPU runs, in order (views excluded).
    pub fn gpu_schedule(&self) -> &[NodeId] {
        &self.steps
    }
    /// The node of `graph()` that node `n` of `gpu_graph()` stands for (for a
    /// fused kernel, the last node of its chain).
    pub fn origin(&self, n: NodeId) -> NodeId {
        self.origin[n.0]
    }
    /// Where a value of `gpu_graph()` lives.
    pub fn placement(&self, v: ValueId) -> Option<Placement> {
        self.placement[v.0]
    }
    /// Scratch buffers of GPU step `step`: their info and shared buffer.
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
    /// The options it was lowered with.
    pub fn options(&self) -> PlanOptions {
        self.options
    }
    /// The packed buffers (`Op::packed_inputs`).
    pub fn packs(&self) -> &super::pack::Packs {
        &self.packs
    }
    /// How many nodes became views or fused kernels.
    pub fn lowering(&self) -> LoweringReport {
        self.report
    }
}

/// The view nodes of a lowered graph that alias their input's buffer, and
/// the concats whose inputs live inside their output.
struct Views {
    /// Per value: Some((value, byte offset)) when it lives in that value's
    /// buffer: a view's input, or the concat output an input is placed in.
    alias: Vec<Option<(ValueId, u64)>>,
    count: usize,
    /// Concat nodes dropped because their producers write in place.
    elided: Vec<NodeId>,
}

impl Views {
    /// Every node whose op declares a view becomes an alias, unless its bytes
    /// would change under a reader: a parameter or state updated in place
    /// while a view of its old version is still read stays a copy.
    fn find(g: &Graph, steps: &[NodeId], packed: &[Option<(usize, u64)>]) -> Views {
        let n_values = g.values().len();
        let mut alias: Vec<Option<(ValueId, u64)>> = vec![None; n_values];
        let mut view_node = vec![false; g.nodes().len()];
        for &nid in steps {
            let node = g.node(nid);
            let (Some(&input), [out]) = (node.inputs.first(), node.outputs.as_slice()) else { continue };
            // A packed value owns its place in the pack: it is never an alias.
            if g.value(*out).updates.is_some() || g.dtype(input) != g.dtype(*out) || packed[out.0].is_some() {
                continue;
            }
            let infos = |vs: &[ValueId]| vs.iter().map(|&v| g.info(v).clone()).collect::<Vec<_>>();
            if let Some(offset) = node.op.view(&infos(&node.inputs), &infos(&node.outputs))
                && offset % VIEW_ALIGN == 0
                && offset + g.info(*out).gpu_bytes() <= g.info(input).gpu_bytes()
            {
                alias[out.0] = Some((input, offset));
                view_node[nid.0] = true;
            }
        }
        // When each version of a persistent buffer stops being current: the
        // step of the in-place node that overwrites it.
        let mut overwritten = vec![usize::MAX; n_values];
        let pos: Vec<usize> = {
            let mut p = vec![usize::MAX; g.nodes().len()];
            for (i, &n) in steps.iter().enumerate() {
                p[n.0] = i;
            }
            p
        };
        for &nid in steps {
            let node = g.node(nid);
            for (o, i) in node.op.inplace() {
                if let (Some(_), Some(&old)) = (node.outputs.get(o), node.inputs.get(i)) {
                    overwritten[old.0] = overwritten[old.0].min(pos[nid.0]);
                }
            }
        }
        // Un-alias views read after their root was overwritten, until none is.
        loop {
            let mut views = Views { alias: alias.clone(), count: 0, elided: Vec::new() };
            let mut changed = false;
            let end = steps.len();
            let mut reads: Vec<(ValueId, usize)> = Vec::new();
            for &nid in steps {
                if !view_node[nid.0] {
                    reads.extend(g.node(nid).inputs.iter().map(|&v| (v, pos[nid.0])));
                }
            }
            reads.extend(g.outputs().iter().map(|(_, v)| (*v, end)));
            for (v, at) in reads {
                if views.alias[v.0].is_none() {
                    continue;
                }
                let root = views.root(v).0;
                if at > overwritten[root.0] {
                    // v becomes a copy made at its own node's step.
                    alias[v.0] = None;
                    if let Some((n, _)) = g.value(v).producer {
                        view_node[n.0] = false;
                    }
                    views.alias[v.0] = None;
                    changed = true;
                }
            }
            if !changed {
                views.count = alias.iter().filter(|a| a.is_some()).count();
                return views;
            }
        }
    }

    fn none(n_values: usize) -> Views {
        Views { alias: vec![None; n_values], count: 0, elided: Vec::new() }
    }

    /// Concats (`Op::placed_inputs`) whose every input can be written by its
    /// producer straight into the output: each input becomes an alias of the
    /// output at its offset and the concat runs nothing. An input qualifies
    /// when a step writes it, it lives nowhere else yet (not a view, a pack
    /// member, a graph output, persistent, or placed by another concat),
    /// appears once, and its offset is aligned for binding; and no input's
    /// producer reads another input of the concat (it would bind the one
    /// buffer for reading and for writing in one dispatch, which the API
    /// refuses: e.g. concat([a, f(a)])).
    fn place_inputs(&mut self, g: &Graph, steps: &[NodeId], packed: &[Option<(usize, u64)>]) {
        let mut written = vec![false; g.values().len()];
        for &nid in steps {
            for &v in &g.node(nid).outputs {
                written[v.0] = true;
            }
        }
        let is_output = |v: ValueId| g.outputs().iter().any(|(_, o)| *o == v);
        for &nid in steps {
            let node = g.node(nid);
            let ([out], false) = (node.outputs.as_slice(), node.inputs.is_empty()) else { continue };
            let infos = |vs: &[ValueId]| vs.iter().map(|&v| g.info(v).clone()).collect::<Vec<_>>();
            let Some(offsets) = node.op.placed_inputs(&infos(&node.inputs), &infos(&node.outputs)) else { continue };
            let out_free = self.alias[out.0].is_none() && packed[out.0].is_none() && g.value(*out).updates.is_none();
            let placeable = |i: usize, v: ValueId| {
                let val = g.value(v);
                written[v.0]
                    && val.kind == ValueKind::Intermediate
                    && val.updates.is_none()
                    && self.alias[v.0].is_none()
                    && packed[v.0].is_none()
                    && !is_output(v)
                    && !self.alias.iter().any(|a| a.is_some_and(|(r, _)| r == v))
                    && node.inputs.iter().filter(|&&u| u == v).count() == 1
                    && offsets[i].is_multiple_of(VIEW_ALIGN)
            };
            let reads_sibling = node.inputs.iter().any(|&v| {
                g.value(v).producer.is_some_and(|(p, _)| g.node(p).inputs.iter().any(|u| node.inputs.contains(u)))
            });
            if out_free && !reads_sibling && node.inputs.iter().enumerate().all(|(i, &v)| placeable(i, v)) {
                for (&v, &at) in node.inputs.iter().zip(&offsets) {
                    self.alias[v.0] = Some((*out, at));
                }
                self.elided.push(nid);
            }
        }
    }

    /// The value whose buffer `v` lives in, and the byte offset into it.
    fn root(&self, v: ValueId) -> (ValueId, u64) {
        let (mut r, mut off) = (v, 0);
        while let Some((src, o)) = self.alias[r.0] {
            r = src;
            off += o;
        }
        (r, off)
    }

    /// A view node: its output aliases its own input (a producer whose
    /// output is placed in a concat still runs).
    fn is_alias_node(&self, g: &Graph, n: NodeId) -> bool {
        let node = g.node(n);
        node.outputs.first().is_some_and(|o| self.alias[o.0].is_some_and(|(r, _)| node.inputs.first() == Some(&r)))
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
pub(super) fn schedule(graph: &Graph) -> Vec<NodeId> {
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
