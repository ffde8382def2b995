//! Runs a `Plan` on the GPU: buffers from the memory plan, pipelines from the
//! device cache, one bind group and one uniform block per dispatch, all made
//! once at construction. `run` writes the inputs, encodes every dispatch into
//! one command encoder, submits once and reads back only the outputs.

use super::plan::{Buffer, Placement, Plan};
use super::{Executor, NodeId, Outputs, ValueId, ValueKind};
use crate::device::Device;
use crate::ops::kernel::{FAULT_WORDS, PARAMS_BYTES, Slot};
use crate::ops::{Dispatch, EncodeCtx};
use crate::tensor::{Tensor, TensorInfo};
use crate::{Error, Result};
use std::collections::{HashMap, HashSet};
use std::path::PathBuf;
use std::sync::Arc;

struct Encoded {
    pipeline: Arc<wgpu::ComputePipeline>,
    bind_group: wgpu::BindGroup,
    uniform_offset: u32,
    workgroups: [u32; 3],
    entry: &'static str,
}

/// GPU time of one dispatch, from timestamp queries (`GpuExecutor::profile`).
#[derive(Clone, Debug)]
pub struct DispatchTime {
    pub step: usize,
    pub op: &'static str,
    pub entry: &'static str,
    pub workgroups: [u32; 3],
    pub seconds: f64,
    /// The node's input shapes, e.g. "f32[16, 8, 32, 32], f32[8, 8, 3, 3]".
    pub shapes: String,
    /// The node's label (a fused kernel: the chain it computes).
    pub label: String,
}

struct Step {
    node: NodeId,
    dispatches: Vec<Encoded>,
}

/// Every buffer the plan places values in.
struct Buffers {
    shared: Vec<wgpu::Buffer>,
    dedicated: HashMap<ValueId, wgpu::Buffer>,
    packs: Vec<wgpu::Buffer>,
    /// The fault regions of the steps that bind `Slot::Fault`, FAULT_WORDS
    /// words each, and the byte offset of each such step's region.
    fault: Option<wgpu::Buffer>,
    fault_at: HashMap<usize, u64>,
}

const FAULT_BYTES: u64 = (FAULT_WORDS * 4) as u64;

impl Buffers {
    fn get(&self, b: Buffer) -> &wgpu::Buffer {
        match b {
            Buffer::Shared(s) => &self.shared[s],
            Buffer::Dedicated(v) => &self.dedicated[&v],
            Buffer::Pack(k) => &self.packs[k],
        }
    }
}

/// Options of `GpuExecutor::run_debug`.
#[derive(Clone, Debug, Default)]
pub struct DebugOptions {
    /// Write every node output as `DIR/NNN_op_outK.npy`.
    pub dump_dir: Option<PathBuf>,
    /// Check every node against its CPU reference on the GPU's own inputs.
    pub check_cpu: bool,
}

/// What `run_debug` saw at one node.
#[derive(Clone, Debug)]
pub struct NodeReport {
    pub step: usize,
    pub op: &'static str,
    pub outputs: Vec<String>,
    /// Largest |gpu - cpu| over the node's float outputs (when checked).
    pub max_abs_err: Option<f64>,
    pub seconds: f64,
}

pub struct GpuExecutor {
    device: Arc<Device>,
    plan: Plan,
    buffers: Buffers,
    steps: Vec<Step>,
    _uniforms: wgpu::Buffer,
    staging: Vec<wgpu::Buffer>,
    /// Read-back of the fault regions (when any step has one).
    fault_staging: Option<wgpu::Buffer>,
    parameters_set: HashSet<ValueId>,
}

fn mib(b: u64) -> String {
    format!("{:.1} MiB", b as f64 / (1 << 20) as f64)
}

impl GpuExecutor {
    /// Allocates, compiles and binds everything the plan needs; refuses with a
    /// clear error anything the adapter's limits do not allow.
    pub fn new(device: Arc<Device>, plan: &Plan) -> Result<GpuExecutor> {
        // Fused kernels bind at most the plan's max_bindings buffers: plan
        // again for an adapter that allows fewer.
        let allowed = device.limits.max_storage_buffers_per_shader_stage as usize;
        let plan = if plan.options().fuse && plan.options().max_bindings > allowed {
            Plan::with_options(plan.graph(), super::PlanOptions { max_bindings: allowed, ..plan.options() })?
        } else {
            plan.clone()
        };
        let g = plan.gpu_graph();
        let limits = &device.limits;
        let usage = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC;
        let make = |bytes: u64, what: &str| -> Result<wgpu::Buffer> {
            if bytes > limits.max_buffer_size {
                return Err(Error::Limit(format!(
                    "{what} needs a buffer of {} but {} allows at most {} (max_buffer_size)",
                    mib(bytes),
                    device.adapter_info.name,
                    mib(limits.max_buffer_size)
                )));
            }
            device.scoped(what, || {
                device.device.create_buffer(&wgpu::BufferDescriptor {
                    label: None,
                    size: bytes,
                    usage,
                    mapped_at_creation: false,
                })
            })
        };
        // Build every dispatch, check it against the limits, lay out its uniforms.
        let caps = device.caps();
        let mut all: Vec<(usize, Dispatch)> = Vec::new();
        for (step, &nid) in plan.gpu_schedule().iter().enumerate() {
            let node = g.node(nid);
            let ins: Vec<TensorInfo> = node.inputs.iter().map(|&v| g.info(v).clone()).collect();
            let outs: Vec<TensorInfo> = node.outputs.iter().map(|&v| g.info(v).clone()).collect();
            let cx = EncodeCtx { inputs: &ins, outputs: &outs, caps };
            let here = |e: Error| e.context(format_args!("node {} ({})", nid.0, node.op.label()));
            for d in node.op.encode(&cx).map_err(here)? {
                if d.is_empty() {
                    continue;
                }
                check_dispatch(&device, &plan, step, &d, &ins, &outs)?;
                all.push((step, d));
            }
        }
        // Only now allocate: a plan the adapter cannot run is refused before any memory is taken.
        let shared = (plan.memory().slot_bytes.iter().enumerate())
            .map(|(i, &b)| make(b, &format!("shared buffer {i}")))
            .collect::<Result<Vec<_>>>()?;
        let mut dedicated = HashMap::new();
        for v in 0..g.values().len() {
            if let Some(Placement { buffer: Buffer::Dedicated(id), .. }) = plan.placement(ValueId(v))
                && !dedicated.contains_key(&id)
            {
                dedicated.insert(id, make(g.info(id).gpu_bytes(), &format!("value {}", g.label(id)))?);
            }
        }
        // Packs are buffers of their own: created zeroed, written only inside their members.
        let packs = (plan.packs().packs.iter().enumerate())
            .map(|(i, p)| make(p.bytes, &format!("packed buffer {i} ({} members)", p.members.len())))
            .collect::<Result<Vec<_>>>()?;
        // One fault region per step whose dispatches bind Slot::Fault.
        let mut fault_at = HashMap::new();
        for (step, d) in &all {
            if d.bindings.iter().any(|b| b.slot == Slot::Fault) && !fault_at.contains_key(step) {
                fault_at.insert(*step, fault_at.len() as u64 * FAULT_BYTES);
            }
        }
        let fault_bytes = fault_at.len() as u64 * FAULT_BYTES;
        let fault = if fault_at.is_empty() { None } else { Some(make(fault_bytes, "fault words")?) };
        let fault_staging = match fault {
            None => None,
            Some(_) => Some(device.scoped("read-back buffer of the fault words", || {
                device.device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("faults"),
                    size: fault_bytes,
                    usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                    mapped_at_creation: false,
                })
            })?),
        };
        let buffers = Buffers { shared, dedicated, packs, fault, fault_at };

        let stride = (PARAMS_BYTES as u64).next_multiple_of(limits.min_uniform_buffer_offset_alignment as u64);
        let mut uniform_bytes = vec![0u8; (all.len().max(1) as u64 * stride) as usize];
        for (i, (_, d)) in all.iter().enumerate() {
            let at = i * stride as usize;
            uniform_bytes[at..at + d.params.len() * 4].copy_from_slice(bytemuck::cast_slice(&d.params));
        }
        let uniforms = device.scoped("uniform buffer", || {
            device.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("uniforms"),
                size: uniform_bytes.len() as u64,
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        })?;
        device.queue.write_buffer(&uniforms, 0, &uniform_bytes);

        let mut steps: Vec<Step> =
            plan.gpu_schedule().iter().map(|&n| Step { node: n, dispatches: Vec::new() }).collect();
        for (i, (step, d)) in all.into_iter().enumerate() {
            let nid = plan.gpu_schedule()[step];
            let writes: Vec<bool> = d.bindings.iter().map(|b| b.write).collect();
            let (pipeline, bgl) = device.pipeline(d.shader, d.generated.as_ref(), d.entry, &d.constants, &writes)?;
            let mut entries = vec![wgpu::BindGroupEntry {
                binding: 0,
                resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                    buffer: &uniforms,
                    offset: 0,
                    size: wgpu::BufferSize::new(PARAMS_BYTES as u64),
                }),
            }];
            let bufs: Vec<(&wgpu::Buffer, u64, u64)> =
                d.bindings.iter().map(|b| resolve(&plan, &buffers, step, b.slot)).collect::<Result<_>>()?;
            for (k, (buf, offset, bytes)) in bufs.iter().enumerate() {
                entries.push(wgpu::BindGroupEntry {
                    binding: 1 + k as u32,
                    resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                        buffer: buf,
                        offset: *offset,
                        size: wgpu::BufferSize::new(*bytes),
                    }),
                });
            }
            let what = format!("bind group of node {} ({})", nid.0, g.node(nid).op.name());
            let bind_group = device.scoped(&what, || {
                device.device.create_bind_group(&wgpu::BindGroupDescriptor {
                    label: None,
                    layout: &bgl,
                    entries: &entries,
                })
            })?;
            steps[step].dispatches.push(Encoded {
                pipeline,
                bind_group,
                uniform_offset: (i as u64 * stride) as u32,
                workgroups: d.workgroups,
                entry: d.entry,
            });
        }

        let staging = g
            .outputs()
            .iter()
            .map(|(name, v)| {
                device.scoped(&format!("read-back buffer of {name}"), || {
                    device.device.create_buffer(&wgpu::BufferDescriptor {
                        label: Some(name),
                        size: g.info(*v).gpu_bytes(),
                        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                        mapped_at_creation: false,
                    })
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let exe = GpuExecutor {
            device,
            plan,
            buffers,
            steps,
            _uniforms: uniforms,
            staging,
            fault_staging,
            parameters_set: HashSet::new(),
        };
        for (v, t) in exe.plan.gpu_graph().constants() {
            exe.write(v, t)?;
        }
        Ok(exe)
    }

    pub fn plan(&self) -> &Plan {
        &self.plan
    }
    pub fn device(&self) -> &Arc<Device> {
        &self.device
    }
    /// Number of dispatches one run records.
    pub fn dispatch_count(&self) -> usize {
        self.steps.iter().map(|s| s.dispatches.len()).sum()
    }

    fn named(&self, name: &str, kinds: &[ValueKind]) -> Result<ValueId> {
        let g = self.plan.gpu_graph();
        match g.find(name) {
            Some(v) if kinds.contains(&g.value(v).kind) => Ok(v),
            Some(v) => Err(Error::Invalid(format!("'{name}' is a {:?}, not a {:?}", g.value(v).kind, kinds[0]))),
            None => Err(Error::Invalid(format!("the graph has no {:?} named '{name}'", kinds[0]))),
        }
    }

    fn write(&self, v: ValueId, t: &Tensor) -> Result<()> {
        let g = self.plan.gpu_graph();
        let info = g.info(v);
        if t.info() != *info {
            return Err(Error::Shape(format!("'{}' is {info}, got a {} tensor", g.label(v), t.info())));
        }
        let (buf, offset, _) = self.buffer_of(v)?;
        self.device.queue.write_buffer(buf, offset, &t.to_gpu_bytes());
        Ok(())
    }

    /// Sets a parameter (weights). Every parameter must be set before a run.
    pub fn set_parameter(&mut self, name: &str, t: &Tensor) -> Result<()> {
        let v = self.named(name, &[ValueKind::Parameter])?;
        self.write(v, t)?;
        self.parameters_set.insert(v);
        Ok(())
    }

    /// Sets a state buffer (state starts as zeros).
    pub fn set_state(&mut self, name: &str, t: &Tensor) -> Result<()> {
        let v = self.named(name, &[ValueKind::State])?;
        self.write(v, t)
    }

    /// Reads back a parameter or state buffer.
    pub fn read_value(&self, name: &str) -> Result<Tensor> {
        let v = self.named(name, &[ValueKind::Parameter, ValueKind::State, ValueKind::Input])?;
        let (buf, offset, _) = self.buffer_of(v)?;
        self.read_buffers(&[(buf, offset, self.plan.gpu_graph().info(v).clone())]).map(|mut v| v.remove(0))
    }

    /// Copies every parameter and state value of `other` (an executor of
    /// another plan of the same model on the same device) into this one's
    /// buffers: one buffer-to-buffer copy each, no read back.
    pub fn copy_persistent_from(&mut self, other: &GpuExecutor) -> Result<()> {
        if !Arc::ptr_eq(&self.device, &other.device) {
            return Err(Error::Invalid("persistent values can only be copied between executors of one device".into()));
        }
        let mut enc = self.device.device.create_command_encoder(&Default::default());
        let mut set = Vec::new();
        for (name, info, kind) in Executor::persistent_values(other) {
            let dst = self.named(&name, &[kind])?;
            let here = self.plan.gpu_graph().info(dst);
            if *here != info {
                return Err(Error::Shape(format!(
                    "'{name}' is {here} here but {info} in the executor it is copied from"
                )));
            }
            let (from, from_offset, bytes) = other.buffer_of(other.named(&name, &[kind])?)?;
            let (to, to_offset, _) = self.buffer_of(dst)?;
            enc.copy_buffer_to_buffer(from, from_offset, to, to_offset, bytes);
            if kind == ValueKind::Parameter {
                set.push(dst);
            }
        }
        self.device.queue.submit([enc.finish()]);
        self.parameters_set.extend(set);
        Ok(())
    }

    fn write_inputs(&self, inputs: &[(&str, &Tensor)]) -> Result<()> {
        let g = self.plan.gpu_graph();
        let mut given = HashSet::new();
        for (name, t) in inputs {
            let v = self.named(name, &[ValueKind::Input])?;
            self.write(v, t)?;
            given.insert(v);
        }
        for (i, val) in g.values().iter().enumerate() {
            let v = ValueId(i);
            if val.kind == ValueKind::Input && !given.contains(&v) {
                return Err(Error::Invalid(format!("input '{}' ({}) was not given", g.label(v), val.info)));
            }
            if val.kind == ValueKind::Parameter && !self.parameters_set.contains(&v) {
                return Err(Error::Invalid(format!("parameter '{}' ({}) was never set", g.label(v), val.info)));
            }
        }
        Ok(())
    }

    fn record(&self, pass: &mut wgpu::ComputePass<'_>, step: &Step) {
        for d in &step.dispatches {
            pass.set_pipeline(&d.pipeline);
            pass.set_bind_group(0, &d.bind_group, &[d.uniform_offset]);
            pass.dispatch_workgroups(d.workgroups[0], d.workgroups[1], d.workgroups[2]);
        }
    }

    /// The buffer, byte offset and byte size of a value.
    fn buffer_of(&self, v: ValueId) -> Result<(&wgpu::Buffer, u64, u64)> {
        let g = self.plan.gpu_graph();
        let bytes = g.info(v).gpu_bytes();
        match self.plan.placement(v) {
            Some(Placement { buffer, offset }) => Ok((self.buffers.get(buffer), offset, bytes)),
            None => Err(Error::Invalid(format!("value {} has no buffer", g.label(v)))),
        }
    }

    /// One run: inputs written, every dispatch in one encoder, one submit,
    /// outputs read back.
    pub fn run(&mut self, inputs: &[(&str, &Tensor)]) -> Result<Outputs> {
        self.device.check_alive()?;
        self.write_inputs(inputs)?;
        let g = self.plan.gpu_graph();
        let mut enc = self.device.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("run") });
        self.clear_faults(&mut enc);
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: None, timestamp_writes: None });
            for step in &self.steps {
                self.record(&mut pass, step);
            }
        }
        for ((_, v), staging) in g.outputs().iter().zip(&self.staging) {
            let (buf, offset, bytes) = self.buffer_of(*v)?;
            enc.copy_buffer_to_buffer(buf, offset, staging, 0, bytes);
        }
        let mut infos: Vec<(&wgpu::Buffer, TensorInfo)> =
            g.outputs().iter().zip(&self.staging).map(|((_, v), s)| (s, g.info(*v).clone())).collect();
        if let (Some(fault), Some(staging)) = (&self.buffers.fault, &self.fault_staging) {
            enc.copy_buffer_to_buffer(fault, 0, staging, 0, fault.size());
            infos.push((staging, TensorInfo::new(crate::tensor::DType::U32, [(fault.size() / 4) as usize])));
        }
        self.device.scoped("submitting a run", || self.device.queue.submit([enc.finish()]))?;
        let mut tensors = self.map_staging(&infos)?;
        if self.buffers.fault.is_some() {
            let words = tensors.pop().expect("the fault words were read back");
            self.check_faults(words.as_u32()?, None)?;
        }
        Ok(Outputs(g.outputs().iter().map(|(n, _)| n.clone()).zip(tensors).collect()))
    }

    /// Zeroes every fault region (the start of each run).
    fn clear_faults(&self, enc: &mut wgpu::CommandEncoder) {
        if let Some(fault) = &self.buffers.fault {
            enc.clear_buffer(fault, 0, None);
        }
    }

    /// The error of the first step (or of `only` that step) whose kernels
    /// wrote a fault code: a run that could not finish returns no outputs.
    fn check_faults(&self, words: &[u32], only: Option<usize>) -> Result<()> {
        let g = self.plan.gpu_graph();
        let mut faulted: Vec<(usize, u64)> = self
            .buffers
            .fault_at
            .iter()
            .map(|(&s, &at)| (s, at))
            .filter(|(s, _)| only.is_none_or(|o| o == *s))
            .collect();
        faulted.sort_unstable();
        for (step, at) in faulted {
            let region = &words[(at / 4) as usize..][..FAULT_WORDS];
            if region[0] != 0 {
                let node = g.node(self.steps[step].node);
                return Err(Error::Invalid(format!(
                    "node {} ({}): {}",
                    self.steps[step].node.0,
                    node.op.label(),
                    node.op.fault_message(region)
                )));
            }
        }
        Ok(())
    }

    /// Maps read-back buffers (already filled by a submitted copy) and decodes them.
    fn map_staging(&self, bufs: &[(&wgpu::Buffer, TensorInfo)]) -> Result<Vec<Tensor>> {
        for (b, _) in bufs {
            b.map_async(wgpu::MapMode::Read, .., |_| {});
        }
        self.device.wait()?;
        let mut out = Vec::with_capacity(bufs.len());
        for (b, info) in bufs {
            let t = {
                let view =
                    b.get_mapped_range(..).map_err(|e| Error::Device(format!("mapping a read-back buffer: {e}")))?;
                Tensor::from_gpu_bytes(info, &view)?
            };
            b.unmap();
            out.push(t);
        }
        Ok(out)
    }

    /// Copies storage buffers to fresh read-back buffers and decodes them.
    fn read_buffers(&self, bufs: &[(&wgpu::Buffer, u64, TensorInfo)]) -> Result<Vec<Tensor>> {
        let mut enc = self.device.device.create_command_encoder(&Default::default());
        let mut stagings = Vec::new();
        for (b, offset, info) in bufs {
            let s = self.device.device.create_buffer(&wgpu::BufferDescriptor {
                label: None,
                size: info.gpu_bytes(),
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            enc.copy_buffer_to_buffer(b, *offset, &s, 0, info.gpu_bytes());
            stagings.push((s, info.clone()));
        }
        self.device.queue.submit([enc.finish()]);
        let refs: Vec<(&wgpu::Buffer, TensorInfo)> = stagings.iter().map(|(s, i)| (s, i.clone())).collect();
        self.map_staging(&refs)
    }

    /// Runs node by node (one submit each), reading back every node's outputs:
    /// for finding which kernel goes wrong on a driver. Optionally dumps each
    /// output as .npy and checks each node against its CPU reference, fed with
    /// the GPU's own inputs so that errors do not accumulate.
    pub fn run_debug(&mut self, inputs: &[(&str, &Tensor)], opts: &DebugOptions) -> Result<(Outputs, Vec<NodeReport>)> {
        self.device.check_alive()?;
        self.write_inputs(inputs)?;
        if let Some(dir) = &opts.dump_dir {
            std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        }
        let g = self.plan.gpu_graph();
        let mut reports = Vec::new();
        for (step_i, step) in self.steps.iter().enumerate() {
            let node = g.node(step.node);
            let t0 = std::time::Instant::now();
            let mut enc = self.device.device.create_command_encoder(&Default::default());
            if step_i == 0 {
                self.clear_faults(&mut enc);
            }
            {
                let mut pass = enc.begin_compute_pass(&Default::default());
                self.record(&mut pass, step);
            }
            self.device.scoped("submitting a node", || self.device.queue.submit([enc.finish()]))?;
            self.device.wait()?;
            let seconds = t0.elapsed().as_secs_f64();
            let read = |vs: &[ValueId]| -> Result<Vec<Tensor>> {
                let bufs: Vec<(&wgpu::Buffer, u64, TensorInfo)> = vs
                    .iter()
                    .map(|&v| self.buffer_of(v).map(|(b, offset, _)| (b, offset, g.info(v).clone())))
                    .collect::<Result<_>>()?;
                self.read_buffers(&bufs)
            };
            if let Some(fault) = &self.buffers.fault
                && self.buffers.fault_at.contains_key(&step_i)
            {
                let words = self.read_buffers(&[(
                    fault,
                    0,
                    TensorInfo::new(crate::tensor::DType::U32, [(fault.size() / 4) as usize]),
                )])?;
                self.check_faults(words[0].as_u32()?, Some(step_i))?;
            }
            let outs = read(&node.outputs)?;
            let mut max_abs_err = None;
            if opts.check_cpu {
                let ins = read(&node.inputs)?;
                let refs: Vec<&Tensor> = ins.iter().collect();
                let want = node.op.cpu(&refs)?;
                let mut worst = 0.0f64;
                for (a, b) in outs.iter().zip(&want) {
                    for (x, y) in a.to_f64_vec().iter().zip(b.to_f64_vec()) {
                        if !(x.is_nan() && y.is_nan()) && x != &y {
                            worst = worst.max((x - y).abs());
                        }
                    }
                }
                max_abs_err = Some(worst);
            }
            let mut names = Vec::new();
            for (k, (&v, t)) in node.outputs.iter().zip(&outs).enumerate() {
                names.push(g.label(v));
                if let Some(dir) = &opts.dump_dir {
                    let file = dir.join(format!("{step_i:03}_{}_out{k}.npy", node.op.name()));
                    crate::npy::write(&file, t)?;
                }
            }
            reports.push(NodeReport { step: step_i, op: node.op.name(), outputs: names, max_abs_err, seconds });
        }
        let outs: Vec<(&wgpu::Buffer, u64, TensorInfo)> = g
            .outputs()
            .iter()
            .map(|(_, v)| self.buffer_of(*v).map(|(b, offset, _)| (b, offset, g.info(*v).clone())))
            .collect::<Result<_>>()?;
        let tensors = self.read_buffers(&outs)?;
        Ok((Outputs(g.outputs().iter().map(|(n, _)| n.clone()).zip(tensors).collect()), reports))
    }

    /// GPU time of every dispatch of one run, from timestamps written before
    /// and after each (needs TIMESTAMP_QUERY inside passes; lavapipe has it).
    /// Inputs must have been written by an earlier `run`.
    pub fn profile(&self) -> Result<Vec<DispatchTime>> {
        if !self.device.has_timestamps() {
            return Err(Error::Device(format!(
                "{} offers no timestamp queries inside passes",
                self.device.adapter_info.name
            )));
        }
        let all: Vec<(usize, &Encoded)> =
            self.steps.iter().enumerate().flat_map(|(i, s)| s.dispatches.iter().map(move |d| (i, d))).collect();
        let mut times = Vec::with_capacity(all.len());
        // A query set holds at most 4096 timestamps: profile in chunks.
        for chunk in all.chunks(2000) {
            let count = 2 * chunk.len() as u32;
            let qs = self.device.device.create_query_set(&wgpu::QuerySetDescriptor {
                label: None,
                ty: wgpu::QueryType::Timestamp,
                count,
            });
            let bytes = count as u64 * 8;
            let resolve = self.device.device.create_buffer(&wgpu::BufferDescriptor {
                label: None,
                size: bytes,
                usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            });
            let read = self.device.device.create_buffer(&wgpu::BufferDescriptor {
                label: None,
                size: bytes,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            let mut enc = self.device.device.create_command_encoder(&Default::default());
            self.clear_faults(&mut enc);
            {
                let mut pass = enc.begin_compute_pass(&Default::default());
                for (k, (_, d)) in chunk.iter().enumerate() {
                    pass.write_timestamp(&qs, 2 * k as u32);
                    pass.set_pipeline(&d.pipeline);
                    pass.set_bind_group(0, &d.bind_group, &[d.uniform_offset]);
                    pass.dispatch_workgroups(d.workgroups[0], d.workgroups[1], d.workgroups[2]);
                    pass.write_timestamp(&qs, 2 * k as u32 + 1);
                }
            }
            enc.resolve_query_set(&qs, 0..count, &resolve, 0);
            enc.copy_buffer_to_buffer(&resolve, 0, &read, 0, bytes);
            self.device.scoped("submitting a profile", || self.device.queue.submit([enc.finish()]))?;
            read.map_async(wgpu::MapMode::Read, .., |_| {});
            self.device.wait()?;
            let ticks: Vec<u64> = {
                let view = read.get_mapped_range(..).map_err(|e| Error::Device(format!("mapping timestamps: {e}")))?;
                bytemuck::pod_collect_to_vec(&view)
            };
            let period = self.device.queue.get_timestamp_period() as f64 * 1e-9;
            let g = self.plan.gpu_graph();
            for (k, (step, d)) in chunk.iter().enumerate() {
                let dt = ticks[2 * k + 1].saturating_sub(ticks[2 * k]) as f64 * period;
                let node = g.node(self.steps[*step].node);
                let shapes = node.inputs.iter().map(|&v| g.info(v).to_string()).collect::<Vec<_>>().join(", ");
                times.push(DispatchTime {
                    step: *step,
                    op: node.op.name(),
                    entry: d.entry,
                    workgroups: d.workgroups,
                    seconds: dt,
                    shapes,
                    label: node.op.label(),
                });
            }
        }
        Ok(times)
    }

    /// Records `reps` copies of the whole run's dispatches into one submit and
    /// waits: for benchmarks (no input writes, no read-back).
    pub fn run_repeated(&self, reps: usize) -> Result<()> {
        let mut enc = self.device.device.create_command_encoder(&Default::default());
        self.clear_faults(&mut enc);
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            for _ in 0..reps {
                for step in &self.steps {
                    self.record(&mut pass, step);
                }
            }
        }
        self.device.scoped("submitting a benchmark", || self.device.queue.submit([enc.finish()]))?;
        self.device.wait()
    }
}

/// The buffer, byte offset and binding size behind a dispatch binding.
fn resolve<'a>(plan: &Plan, buffers: &'a Buffers, step: usize, slot: Slot) -> Result<(&'a wgpu::Buffer, u64, u64)> {
    let g = plan.gpu_graph();
    let node = g.node(plan.gpu_schedule()[step]);
    let value = |v: ValueId| -> Result<(&'a wgpu::Buffer, u64, u64)> {
        let bytes = g.info(v).gpu_bytes();
        match plan.placement(v) {
            Some(Placement { buffer, offset }) => Ok((buffers.get(buffer), offset, bytes)),
            None => Err(Error::Invalid(format!("value {} has no buffer", g.label(v)))),
        }
    };
    let missing = || {
        Error::Invalid(format!(
            "node {} ({}) binds {slot:?}, which it does not have",
            plan.gpu_schedule()[step].0,
            node.op.name()
        ))
    };
    match slot {
        Slot::In(i) => value(*node.inputs.get(i).ok_or_else(missing)?),
        Slot::Out(i) => value(*node.outputs.get(i).ok_or_else(missing)?),
        Slot::Scratch(i) => {
            let (info, s) = plan.scratch(step).get(i).ok_or_else(missing)?;
            Ok((&buffers.shared[*s], 0, info.gpu_bytes()))
        }
        Slot::Pack(k) => {
            let p = plan.packs().of_range(g, plan.gpu_schedule()[step], k).ok_or_else(missing)?;
            Ok((&buffers.packs[p], 0, plan.packs().packs[p].bytes))
        }
        Slot::Fault => match (&buffers.fault, buffers.fault_at.get(&step)) {
            (Some(f), Some(&at)) => Ok((f, at, FAULT_BYTES)),
            _ => Err(missing()),
        },
    }
}

/// Refuses a dispatch the adapter cannot run, naming the node and the limit.
fn check_dispatch(
    device: &Device,
    plan: &Plan,
    step: usize,
    d: &Dispatch,
    ins: &[TensorInfo],
    outs: &[TensorInfo],
) -> Result<()> {
    let limits = &device.limits;
    let nid = plan.gpu_schedule()[step];
    let op = plan.gpu_graph().node(nid).op.label();
    let adapter = &device.adapter_info.name;
    let at = format!("node {} ({op}, {}::{})", nid.0, d.shader, d.entry);
    if d.params.len() * 4 > PARAMS_BYTES {
        return Err(Error::Invalid(format!("{at}: {} bytes of uniforms exceed {PARAMS_BYTES}", d.params.len() * 4)));
    }
    if d.bindings.len() as u32 > limits.max_storage_buffers_per_shader_stage {
        return Err(Error::Limit(format!(
            "{at} binds {} storage buffers but {adapter} allows {} (max_storage_buffers_per_shader_stage)",
            d.bindings.len(),
            limits.max_storage_buffers_per_shader_stage
        )));
    }
    // A buffer written by a dispatch may not be bound to it twice (an in-place
    // op reads its parameter through the output binding).
    // Byte ranges, not values, are compared: views share their input's
    // buffer and packed members share their pack.
    let place = |slot: Slot| -> Option<(Buffer, u64, u64)> {
        let node = plan.gpu_graph().node(nid);
        let value = |v: Option<&ValueId>| {
            v.and_then(|&v| {
                plan.placement(v).map(|p| (p.buffer, p.offset, p.offset + plan.gpu_graph().info(v).gpu_bytes()))
            })
        };
        match slot {
            Slot::In(i) => value(node.inputs.get(i)),
            Slot::Out(i) => value(node.outputs.get(i)),
            Slot::Scratch(i) => plan.scratch(step).get(i).map(|(info, s)| (Buffer::Shared(*s), 0, info.gpu_bytes())),
            Slot::Pack(k) => plan
                .packs()
                .of_range(plan.gpu_graph(), nid, k)
                .map(|p| (Buffer::Pack(p), 0, plan.packs().packs[p].bytes)),
            // The executor's own buffer: nothing else is bound to it.
            Slot::Fault => None,
        }
    };
    for (i, a) in d.bindings.iter().enumerate() {
        for b in &d.bindings[..i] {
            let (Some(pa), Some(pb)) = (place(a.slot), place(b.slot)) else { continue };
            if (a.write || b.write) && pa.0 == pb.0 && pa.1 < pb.2 && pb.1 < pa.2 {
                return Err(Error::Invalid(format!(
                    "{at}: binds overlapping bytes of one buffer twice ({:?} and {:?}) and writes them",
                    b.slot, a.slot
                )));
            }
        }
    }
    for b in &d.bindings {
        let (what, bytes) = match b.slot {
            Slot::In(i) => ins.get(i).map(|i| (i.to_string(), i.gpu_bytes())),
            Slot::Out(i) => outs.get(i).map(|i| (i.to_string(), i.gpu_bytes())),
            Slot::Scratch(i) => plan.scratch(step).get(i).map(|(info, _)| (info.to_string(), info.gpu_bytes())),
            Slot::Pack(k) => {
                let p = plan.packs().of_range(plan.gpu_graph(), nid, k).map(|p| &plan.packs().packs[p]);
                let p = p.ok_or_else(|| {
                    Error::Invalid(format!("{at}: binds packed range {k}, which the plan did not pack"))
                })?;
                Some((format!("a pack of {} tensors", p.members.len()), p.bytes))
            }
            Slot::Fault => Some(("the fault words".to_string(), FAULT_BYTES)),
        }
        .ok_or_else(|| Error::Invalid(format!("{at}: binds {:?}, which the node does not have", b.slot)))?;
        if bytes > limits.max_storage_buffer_binding_size {
            return Err(Error::Limit(format!(
                "{at} binds {:?} = {what} ({}) but {adapter} allows storage bindings of at most {} \
                    (max_storage_buffer_binding_size)",
                b.slot,
                mib(bytes),
                mib(limits.max_storage_buffer_binding_size)
            )));
        }
    }
    for (axis, &n) in d.workgroups.iter().enumerate() {
        if n > limits.max_compute_workgroups_per_dimension {
            return Err(Error::Limit(format!(
                "{at} dispatches {n} workgroups along {} but {adapter} allows {} \
                    (max_compute_workgroups_per_dimension)",
                ["x", "y", "z"][axis],
                limits.max_compute_workgroups_per_dimension
            )));
        }
    }
    Ok(())
}
