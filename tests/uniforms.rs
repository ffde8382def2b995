//! The typed uniform blocks (`percept::ops::uniforms`) agree with the WGSL:
//! every registered Rust struct has the field names, types and byte offsets
//! (and the size) of the WGSL struct naga parses, and every struct a shader
//! binds as `var<uniform>` has a registered Rust struct. No device needed.

use percept::ops::kernel::PARAMS_BYTES;
use percept::ops::uniforms::{BLOCKS, UniformLayout, wgsl_struct};
use percept::shaders;
use std::collections::HashSet;

fn scalar_name(s: naga::Scalar) -> String {
    match (s.kind, s.width) {
        (naga::ScalarKind::Uint, 4) => "u32".into(),
        (naga::ScalarKind::Sint, 4) => "i32".into(),
        (naga::ScalarKind::Float, 4) => "f32".into(),
        _ => format!("{s:?}"),
    }
}

/// A naga type spelt as `WgslType::WGSL` spells the Rust field types.
fn type_name(module: &naga::Module, ty: naga::Handle<naga::Type>) -> String {
    match &module.types[ty].inner {
        naga::TypeInner::Scalar(s) => scalar_name(*s),
        naga::TypeInner::Vector { size, scalar } => format!("vec{}<{}>", *size as u8, scalar_name(*scalar)),
        naga::TypeInner::Array { base, size: naga::ArraySize::Constant(n), .. } => {
            format!("array<{}, {n}>", type_name(module, *base))
        }
        other => format!("{other:?}"),
    }
}

/// The differences between a Rust block and the WGSL struct `ty`.
fn compare(block: &UniformLayout, module: &naga::Module, ty: naga::Handle<naga::Type>) -> Vec<String> {
    let naga::TypeInner::Struct { members, span } = &module.types[ty].inner else {
        return vec!["the WGSL uniform is not a struct".into()];
    };
    let wgsl: Vec<(String, String, usize)> = members
        .iter()
        .map(|m| (m.name.clone().unwrap_or_default(), type_name(module, m.ty), m.offset as usize))
        .collect();
    let rust: Vec<(String, String, usize)> =
        block.fields.iter().map(|f| (f.name.to_string(), f.wgsl.to_string(), f.offset)).collect();
    let mut diffs = Vec::new();
    for k in 0..wgsl.len().max(rust.len()) {
        if wgsl.get(k) != rust.get(k) {
            diffs.push(format!("field {k}: WGSL {:?}, Rust {:?}", wgsl.get(k), rust.get(k)));
        }
    }
    if *span as usize != block.size {
        diffs.push(format!("size: WGSL {span} bytes, Rust {}", block.size));
    }
    diffs
}

/// (struct type, variable name) of every `var<uniform>` of a module.
fn uniform_structs(module: &naga::Module) -> Vec<(naga::Handle<naga::Type>, String)> {
    module
        .global_variables
        .iter()
        .filter(|(_, v)| v.space == naga::AddressSpace::Uniform)
        .map(|(_, v)| (v.ty, v.name.clone().unwrap_or_default()))
        .collect()
}

fn parse(what: &str, src: &str) -> naga::Module {
    naga::front::wgsl::parse_str(src).unwrap_or_else(|e| panic!("{what}: {}", e.emit_to_string(src)))
}

/// Shaders that read their includer's uniforms (rect.wgsl): checked through the includer.
fn is_fragment(stem: &str) -> bool {
    shaders::source(stem).is_ok_and(|src| src.starts_with("// fragment"))
}

#[test]
fn every_shader_uniform_struct_is_its_rust_block() {
    let mut failures = Vec::new();
    let mut seen = HashSet::new();
    let mut blocks_found = 0;
    for stem in shaders::stems().filter(|s| !is_fragment(s)) {
        let src = shaders::source(stem).unwrap();
        let module = parse(&format!("shaders/{stem}.wgsl"), &src);
        for (ty, var) in uniform_structs(&module) {
            let name = module.types[ty].name.clone().unwrap_or_default();
            let block = BLOCKS.iter().find(|b| !b.generated && b.wgsl_name == name && b.shaders.contains(&stem));
            let Some(block) = block else {
                failures.push(format!(
                    "shaders/{stem}.wgsl: `var<uniform> {var}: {name}` has no Rust struct in ops::uniforms::BLOCKS"
                ));
                continue;
            };
            blocks_found += 1;
            seen.insert((stem, block.rust_name));
            for d in compare(block, &module, ty) {
                failures.push(format!("shaders/{stem}.wgsl {name} vs {}: {d}", block.rust_name));
            }
        }
    }
    // And no Rust block names a shader that does not declare it.
    for b in BLOCKS.iter().filter(|b| !b.generated) {
        for stem in b.shaders {
            if !seen.contains(&(*stem, b.rust_name)) {
                failures.push(format!("{}: shaders/{stem}.wgsl binds no uniform struct {}", b.rust_name, b.wgsl_name));
            }
        }
    }
    assert!(blocks_found >= 50, "only {blocks_found} uniform structs found in the shaders");
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// Blocks of kernels generated at run time: their WGSL is `wgsl_struct` of
/// the layout, so this checks that the Rust struct's padding follows WGSL's
/// layout rules (naga computes the offsets from the text).
#[test]
fn generated_blocks_follow_the_wgsl_layout() {
    let mut failures = Vec::new();
    for b in BLOCKS.iter().filter(|b| b.generated) {
        let src = format!("{}@group(0) @binding(0) var<uniform> q: {};\n", wgsl_struct(b), b.wgsl_name);
        let module = parse(b.rust_name, &src);
        let (ty, _) = uniform_structs(&module)[0].clone();
        for d in compare(b, &module, ty) {
            failures.push(format!("{} (generated {}): {d}", b.rust_name, b.wgsl_name));
        }
    }
    assert!(BLOCKS.iter().any(|b| b.generated), "no generated blocks registered");
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn blocks_fit_the_uniform_slot_and_are_named_once() {
    let mut names = HashSet::new();
    let mut homes = HashSet::new();
    for b in BLOCKS {
        assert!(b.size <= PARAMS_BYTES, "{}: {} bytes exceed PARAMS_BYTES = {PARAMS_BYTES}", b.rust_name, b.size);
        assert!(names.insert(b.rust_name), "{} is registered twice", b.rust_name);
        for s in b.shaders {
            assert!(homes.insert((*s, b.wgsl_name)), "two Rust structs for {s} {}", b.wgsl_name);
        }
    }
}

/// The uniform variables an entry point reads (through the functions it calls).
fn read_uniforms(module: &naga::Module, info: &naga::valid::ModuleInfo, entry: &str) -> Vec<naga::Handle<naga::Type>> {
    let Some(k) = module.entry_points.iter().position(|e| e.name == entry) else {
        panic!("no entry point {entry}");
    };
    let used = info.get_entry_point(k);
    module
        .global_variables
        .iter()
        .filter(|(h, v)| v.space == naga::AddressSpace::Uniform && !used[*h].is_empty())
        .map(|(_, v)| v.ty)
        .collect()
}

fn validated(what: &str, src: &str) -> (naga::Module, naga::valid::ModuleInfo) {
    let module = parse(what, src);
    let mut v = naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::all());
    let info = v.validate(&module).unwrap_or_else(|e| panic!("{what}: {}", e.emit_to_string(src)));
    (module, info)
}

/// Every dispatch of every conformance sample (encoded for the WebGPU
/// defaults and for an adapter with subgroups, without a device) fills the
/// uniform block its entry point reads: the Rust struct of that WGSL struct,
/// nothing for an entry point that reads none, and for the generated
/// kernels whose block is an `array<vec4<u32>, N>` at most N vec4s of words.
#[test]
fn every_dispatch_fills_the_block_its_entry_point_reads() {
    use percept::ops::{Caps, EncodeCtx};
    use std::collections::HashMap;
    let with_subgroups = Caps { subgroups: true, subgroup_min: 8, ..Caps::default() };
    let mut modules: HashMap<String, (naga::Module, naga::valid::ModuleInfo)> = HashMap::new();
    let mut failures = HashSet::new();
    let (mut checked, mut typed) = (0, 0);
    for s in percept::ops::samples() {
        let ins: Vec<percept::TensorInfo> = s.inputs.iter().map(|t| t.info()).collect();
        let Ok(outs) = s.op.infer(&ins) else { continue };
        for caps in [Caps::default(), with_subgroups] {
            let Ok(dispatches) = s.op.encode(&EncodeCtx { inputs: &ins, outputs: &outs, caps }) else { continue };
            for d in dispatches {
                let (key, src) = match &d.generated {
                    Some(g) => (g.to_string(), g.to_string()),
                    None => (d.shader.to_string(), shaders::source(d.shader).unwrap()),
                };
                let (module, info) = modules.entry(key).or_insert_with(|| validated(d.shader, &src));
                let at = format!("{} ({}::{})", s.name, d.shader, d.entry);
                checked += 1;
                let read = read_uniforms(module, info, d.entry);
                let Some(&ty) = read.first() else {
                    if d.uniform_block.is_some() || !d.params.is_empty() {
                        failures.insert(format!("{at}: the entry point reads no uniforms, but it is given some"));
                    }
                    continue;
                };
                if let naga::TypeInner::Array { size: naga::ArraySize::Constant(n), .. } = module.types[ty].inner {
                    if d.generated.is_none() || d.uniform_block.is_some() || d.params.len() > 4 * n.get() as usize {
                        failures.insert(format!("{at}: {} words for an array<vec4<u32>, {n}>", d.params.len()));
                    }
                    continue;
                }
                let name = module.types[ty].name.clone().unwrap_or_default();
                let block = BLOCKS.iter().find(|b| Some(b.rust_name) == d.uniform_block);
                match block {
                    Some(b) if b.wgsl_name == name && b.generated == d.generated.is_some() => typed += 1,
                    _ => {
                        failures.insert(format!("{at} reads {name} but is given {:?}", d.uniform_block));
                    }
                }
            }
        }
    }
    assert!(checked > 1000 && typed > 500, "only {checked} dispatches ({typed} typed) checked");
    let mut failures: Vec<String> = failures.into_iter().collect();
    failures.sort();
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
