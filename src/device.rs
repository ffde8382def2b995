//! The GPU: adapter choice, the limits and features actually granted, and the
//! caches of shader modules, layouts and pipelines.
//!
//! Adapter choice: `PERCEPT_BACKEND` (vulkan by default) picks the API,
//! `PERCEPT_ADAPTER` (a case-insensitive substring of the adapter name) picks
//! the adapter; otherwise a discrete GPU beats an integrated one beats a
//! virtual one beats a CPU (lavapipe) one. The device gets the adapter's real
//! limits and whichever of SHADER_F16, SUBGROUP and TIMESTAMP_QUERY it offers;
//! if that request fails it falls back to the WebGPU defaults.
//! Pipelines are keyed by (shader, entry point, constants), never by shape.

use crate::ops::kernel::{Caps, PARAMS_BYTES};
use crate::{Error, Result, shaders};
use std::borrow::Cow;
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

const INSTALL_HINT: &str = "install a Vulkan driver: on Debian/Ubuntu \
     `sudo apt-get install mesa-vulkan-drivers libvulkan1` gives the software driver lavapipe \
     (`make demo` and `make test` do this for you), or install your GPU vendor's driver";

#[derive(Clone, Debug, Default)]
pub struct DeviceOptions {
    /// Case-insensitive substring of the adapter name (default: $PERCEPT_ADAPTER).
    pub adapter: Option<String>,
    /// vulkan, metal, dx12 or all (default: $PERCEPT_BACKEND, else vulkan).
    pub backend: Option<String>,
}

impl DeviceOptions {
    pub fn from_env() -> DeviceOptions {
        DeviceOptions {
            adapter: std::env::var("PERCEPT_ADAPTER").ok().filter(|s| !s.is_empty()),
            backend: std::env::var("PERCEPT_BACKEND").ok().filter(|s| !s.is_empty()),
        }
    }
}

/// Key of a compiled pipeline: shader stem, entry point, constants (as bits),
/// and which storage bindings are written.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
struct PipelineKey {
    module: ModuleKey,
    entry: &'static str,
    constants: Vec<(&'static str, u64)>,
    writes: Vec<bool>,
}

/// A shader module: a file of shaders/ by stem, one of the small modules of
/// a generated family (`shaders::modules`, by index: only the kernel an entry
/// needs gets parsed), or WGSL generated at run time (fused kernels), keyed
/// by its text.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
enum ModuleKey {
    File(&'static str),
    Part(&'static str, usize),
    Generated(Arc<str>),
}

#[derive(Default)]
struct Caches {
    modules: HashMap<ModuleKey, Arc<wgpu::ShaderModule>>,
    layouts: HashMap<Vec<bool>, (Arc<wgpu::BindGroupLayout>, Arc<wgpu::PipelineLayout>)>,
    pipelines: HashMap<PipelineKey, Arc<wgpu::ComputePipeline>>,
}

/// An open GPU device. Share it with `Arc`; it is `Send + Sync`.
pub struct Device {
    pub adapter_info: wgpu::AdapterInfo,
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub limits: wgpu::Limits,
    pub features: wgpu::Features,
    lost: Arc<AtomicBool>,
    caches: Mutex<Caches>,
}

/// "vulkan", "vulkan, metal": backend names for messages.
fn backend_names(b: wgpu::Backends) -> String {
    let names: Vec<&str> = [
        (wgpu::Backends::VULKAN, "vulkan"),
        (wgpu::Backends::METAL, "metal"),
        (wgpu::Backends::DX12, "dx12"),
        (wgpu::Backends::GL, "gl"),
        (wgpu::Backends::BROWSER_WEBGPU, "webgpu"),
    ]
    .into_iter()
    .filter(|(f, _)| b.contains(*f))
    .map(|(_, n)| n)
    .collect();
    if names.is_empty() { "no".to_string() } else { names.join(", ") }
}

fn parse_backend(name: Option<&str>) -> Result<wgpu::Backends> {
    let b = match name.map(|s| s.to_ascii_lowercase()).as_deref() {
        None | Some("vulkan") | Some("vk") => wgpu::Backends::VULKAN,
        Some("metal") => wgpu::Backends::METAL,
        Some("dx12") => wgpu::Backends::DX12,
        Some("all") => wgpu::Backends::all(),
        Some("cpu") => {
            return Err(Error::Invalid(
                "PERCEPT_BACKEND=cpu: PERCEPT_BACKEND picks the GPU API (vulkan, metal, dx12 or \
                all); for the CPU reference give --backend cpu"
                    .into(),
            ));
        }
        Some(other) => {
            return Err(Error::Invalid(format!(
                "PERCEPT_BACKEND={other}: expected vulkan, metal, dx12 or all (for the CPU reference: --backend cpu)"
            )));
        }
    };
    let compiled = wgpu::Instance::enabled_backend_features();
    if !compiled.intersects(b) {
        return Err(Error::NoAdapter(format!(
            "PERCEPT_BACKEND={}: this build of percept has only the {} backend(s)",
            name.unwrap_or("vulkan"),
            backend_names(compiled)
        )));
    }
    Ok(b & compiled)
}

/// wgpu's errors span several indented lines ("Caused by: ..."); ours are one.
pub fn one_line(msg: &str) -> String {
    msg.lines().map(str::trim).filter(|l| !l.is_empty() && *l != "Caused by:").collect::<Vec<_>>().join(" > ")
}

fn type_rank(t: wgpu::DeviceType) -> u8 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    }
}

impl Device {
    /// Opens the adapter chosen by $PERCEPT_ADAPTER / $PERCEPT_BACKEND.
    pub fn new() -> Result<Device> {
        Device::with_options(&DeviceOptions::from_env())
    }

    /// Every adapter the chosen backend(s) can see.
    pub fn list_adapters(opts: &DeviceOptions) -> Result<Vec<wgpu::AdapterInfo>> {
        let backends = parse_backend(opts.backend.as_deref())?;
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor {
            backends,
            ..wgpu::InstanceDescriptor::new_without_display_handle()
        });
        Ok(pollster::block_on(instance.enumerate_adapters(backends)).iter().map(|a| a.get_info()).collect())
    }

    pub fn with_options(opts: &DeviceOptions) -> Result<Device> {
        let backends = parse_backend(opts.backend.as_deref())?;
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor {
            backends,
            ..wgpu::InstanceDescriptor::new_without_display_handle()
        });
        let mut adapters = pollster::block_on(instance.enumerate_adapters(backends));
        if adapters.is_empty() {
            return Err(Error::NoAdapter(format!(
                "no GPU adapter found for the {} backend: {INSTALL_HINT}",
                backend_names(backends)
            )));
        }
        if let Some(want) = &opts.adapter {
            let w = want.to_lowercase();
            let names: Vec<String> = adapters.iter().map(|a| a.get_info().name).collect();
            adapters.retain(|a| a.get_info().name.to_lowercase().contains(&w));
            if adapters.is_empty() {
                return Err(Error::NoAdapter(format!(
                    "PERCEPT_ADAPTER={want} matches none of the adapters: {}",
                    names.join("; ")
                )));
            }
        }
        adapters.sort_by_key(|a| type_rank(a.get_info().device_type));
        let adapter = adapters.swap_remove(0);
        Device::open(adapter)
    }

    fn open(adapter: wgpu::Adapter) -> Result<Device> {
        let wanted = wgpu::Features::SHADER_F16
            | wgpu::Features::SUBGROUP
            | wgpu::Features::TIMESTAMP_QUERY
            | wgpu::Features::TIMESTAMP_QUERY_INSIDE_PASSES
            | wgpu::Features::TIMESTAMP_QUERY_INSIDE_ENCODERS;
        let features = adapter.features() & wanted;
        let request = |features: wgpu::Features, limits: wgpu::Limits| {
            pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
                label: Some("percept"),
                required_features: features,
                required_limits: limits,
                experimental_features: wgpu::ExperimentalFeatures::disabled(),
                memory_hints: wgpu::MemoryHints::Performance,
                trace: wgpu::Trace::Off,
            }))
        };
        let (device, queue, features, limits) = match request(features, adapter.limits()) {
            Ok((d, q)) => (d, q, features, adapter.limits()),
            Err(first) => {
                let (d, q) = request(wgpu::Features::empty(), wgpu::Limits::default()).map_err(|e| {
                    Error::Device(format!("cannot open {}: {first}; with default limits: {e}", adapter.get_info().name))
                })?;
                (d, q, wgpu::Features::empty(), wgpu::Limits::default())
            }
        };
        let lost = Arc::new(AtomicBool::new(false));
        let flag = lost.clone();
        device.set_device_lost_callback(move |_, _| flag.store(true, Ordering::SeqCst));
        // Errors outside an error scope would otherwise panic inside wgpu; they
        // are reported where they happen through error scopes instead.
        device.on_uncaptured_error(Arc::new(|e| eprintln!("percept: uncaptured GPU error: {e}")));
        Ok(Device {
            adapter_info: adapter.get_info(),
            device,
            queue,
            limits,
            features,
            lost,
            caches: Mutex::new(Caches::default()),
        })
    }

    /// What kernels may rely on.
    pub fn caps(&self) -> Caps {
        Caps {
            max_workgroups_per_dim: self.limits.max_compute_workgroups_per_dimension,
            shader_f16: self.features.contains(wgpu::Features::SHADER_F16),
            subgroups: self.features.contains(wgpu::Features::SUBGROUP),
            subgroup_min: if self.features.contains(wgpu::Features::SUBGROUP) {
                self.adapter_info.subgroup_min_size
            } else {
                0
            },
        }
    }

    /// "llvmpipe (LLVM 15.0.6, 256 bits) / Vulkan / Cpu", the label benches print.
    pub fn label(&self) -> String {
        let i = &self.adapter_info;
        format!("{} ({}, {:?}, {:?})", i.name, i.driver_info, i.backend, i.device_type)
    }

    pub fn has_timestamps(&self) -> bool {
        self.features.contains(wgpu::Features::TIMESTAMP_QUERY | wgpu::Features::TIMESTAMP_QUERY_INSIDE_PASSES)
    }

    /// Fails if the device was lost.
    pub fn check_alive(&self) -> Result<()> {
        if self.lost.load(Ordering::SeqCst) {
            return Err(Error::Device(format!("{} was lost", self.adapter_info.name)));
        }
        Ok(())
    }

    /// Runs `f` inside validation and out-of-memory error scopes and turns
    /// anything they catch into an `Error` that starts with `what`.
    pub fn scoped<T>(&self, what: &str, f: impl FnOnce() -> T) -> Result<T> {
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let val = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let out = f();
        let v = pollster::block_on(val.pop());
        let o = pollster::block_on(oom.pop());
        if let Some(e) = o {
            return Err(Error::Device(format!("{what}: out of GPU memory: {}", one_line(&e.to_string()))));
        }
        if let Some(e) = v {
            return Err(Error::Device(format!("{what}: {}", one_line(&e.to_string()))));
        }
        Ok(out)
    }

    /// Waits for all submitted work.
    pub fn wait(&self) -> Result<()> {
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| Error::Device(format!("waiting for the GPU: {e}")))?;
        self.check_alive()
    }

    fn module(&self, caches: &mut Caches, key: &ModuleKey, shader: &'static str) -> Result<Arc<wgpu::ShaderModule>> {
        if let Some(m) = caches.modules.get(key) {
            return Ok(m.clone());
        }
        let (src, what): (Cow<'static, str>, String) = match key {
            ModuleKey::File(stem) => (shaders::source(stem)?.into(), format!("shaders/{stem}.wgsl")),
            ModuleKey::Part(stem, i) => {
                let m = &shaders::modules(stem)[*i];
                (m.source.as_str().into(), format!("generated {stem} module of {}", m.entries.join(", ")))
            }
            ModuleKey::Generated(text) => (text.to_string().into(), format!("generated {shader} kernel")),
        };
        let m = self.scoped(&what, || {
            self.device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(shader),
                source: wgpu::ShaderSource::Wgsl(src),
            })
        })?;
        let m = Arc::new(m);
        caches.modules.insert(key.clone(), m.clone());
        Ok(m)
    }

    fn layout(&self, caches: &mut Caches, writes: &[bool]) -> (Arc<wgpu::BindGroupLayout>, Arc<wgpu::PipelineLayout>) {
        if let Some(l) = caches.layouts.get(writes) {
            return l.clone();
        }
        let mut entries = vec![wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: true,
                min_binding_size: wgpu::BufferSize::new(PARAMS_BYTES as u64),
            },
            count: None,
        }];
        for (i, &w) in writes.iter().enumerate() {
            entries.push(wgpu::BindGroupLayoutEntry {
                binding: 1 + i as u32,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Storage { read_only: !w },
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            });
        }
        let bgl =
            self.device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor { label: None, entries: &entries });
        let pl = self.device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: None,
            bind_group_layouts: &[Some(&bgl)],
            immediate_size: 0,
        });
        let l = (Arc::new(bgl), Arc::new(pl));
        caches.layouts.insert(writes.to_vec(), l.clone());
        l
    }

    /// The pipeline for an entry point with given constants and binding
    /// access, compiled once per device, and its bind group layout.
    /// `generated`: the module's WGSL when it is generated at run time
    /// (`shader` then only names its family in messages).
    pub fn pipeline(
        &self,
        shader: &'static str,
        generated: Option<&Arc<str>>,
        entry: &'static str,
        constants: &[(&'static str, f64)],
        writes: &[bool],
    ) -> Result<(Arc<wgpu::ComputePipeline>, Arc<wgpu::BindGroupLayout>)> {
        let mut caches = self.caches.lock().map_err(|_| Error::Device("pipeline cache poisoned".into()))?;
        let module_key = match generated {
            Some(text) => ModuleKey::Generated(text.clone()),
            None => match shaders::module_of(shader, entry)? {
                Some(i) => ModuleKey::Part(shader, i),
                None => ModuleKey::File(shader),
            },
        };
        let key = PipelineKey {
            module: module_key.clone(),
            entry,
            constants: constants.iter().map(|(n, v)| (*n, v.to_bits())).collect(),
            writes: writes.to_vec(),
        };
        let (bgl, pl) = self.layout(&mut caches, writes);
        if let Some(p) = caches.pipelines.get(&key) {
            return Ok((p.clone(), bgl));
        }
        let module = self.module(&mut caches, &module_key, shader)?;
        let p = self.scoped(&format!("pipeline {shader}::{entry}"), || {
            self.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(entry),
                layout: Some(&pl),
                module: &module,
                entry_point: Some(entry),
                compilation_options: wgpu::PipelineCompilationOptions {
                    constants,
                    // Kernels initialise the workgroup memory they read.
                    zero_initialize_workgroup_memory: false,
                },
                cache: None,
            })
        })?;
        let p = Arc::new(p);
        caches.pipelines.insert(key, p.clone());
        Ok((p, bgl))
    }

    /// Number of pipelines compiled so far (for tests of the cache).
    pub fn pipeline_count(&self) -> usize {
        self.caches.lock().map(|c| c.pipelines.len()).unwrap_or(0)
    }
}
