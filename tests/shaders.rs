//! Every shader parses and validates with naga, on any machine (no device).

use percept::shaders;

fn validate(stem: &str) -> Result<(), String> {
    let src = shaders::source(stem).map_err(|e| e.to_string())?;
    let module = naga::front::wgsl::parse_str(&src).map_err(|e| e.emit_to_string(&src))?;
    let mut v = naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::all());
    v.validate(&module).map_err(|e| e.emit_to_string(&src))?;
    Ok(())
}

#[test]
fn every_shader_validates_with_naga() {
    let stems: Vec<&str> = shaders::stems().collect();
    // The families of the engine core must all be there (and the bench probes).
    for want in [
        "common",
        "philox",
        "elementwise",
        "fill",
        "matmul",
        "reduce",
        "softmax",
        "layout",
        "gather",
        "random",
        "bench",
    ] {
        assert!(stems.contains(&want), "shaders/{want}.wgsl is missing");
    }
    // Fragments (rect.wgsl) read their includer's uniforms; they are validated inside those.
    let whole: Vec<&str> =
        stems.iter().copied().filter(|s| !shaders::source(s).is_ok_and(|src| src.starts_with("// fragment"))).collect();
    assert!(whole.len() + 1 >= stems.len(), "only rect.wgsl is a fragment");
    let failures: Vec<String> =
        whole.iter().filter_map(|s| validate(s).err().map(|e| format!("shaders/{s}.wgsl:\n{e}"))).collect();
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn includes_expand_once() {
    let src = shaders::source("random").unwrap();
    assert_eq!(src.matches("fn philox4x32_10(").count(), 1);
    assert_eq!(src.matches("fn linear_index(").count(), 1);
    assert!(!src.lines().any(|l| l.trim_start().starts_with("//!include ")));
}

#[test]
fn unknown_shader_is_an_error() {
    assert!(shaders::source("no_such_family").is_err());
}

/// Kernels generated at run time (fused chains, direct convolutions, strided
/// copies) validate too: every conformance sample's dispatches, encoded for
/// the WebGPU defaults and for an adapter with subgroups, without a device.
#[test]
fn every_generated_kernel_validates_with_naga() {
    use percept::ops::{Caps, EncodeCtx};
    let with_subgroups = Caps { subgroups: true, subgroup_min: 8, ..Caps::default() };
    let mut seen = std::collections::HashSet::new();
    let mut failures = Vec::new();
    for s in percept::ops::samples() {
        let ins: Vec<percept::TensorInfo> = s.inputs.iter().map(|t| t.info()).collect();
        let Ok(outs) = s.op.infer(&ins) else { continue };
        for caps in [Caps::default(), with_subgroups] {
            let Ok(dispatches) = s.op.encode(&EncodeCtx { inputs: &ins, outputs: &outs, caps }) else { continue };
            for d in dispatches {
                let Some(src) = d.generated else { continue };
                if !seen.insert(src.clone()) {
                    continue;
                }
                let module = match naga::front::wgsl::parse_str(&src) {
                    Ok(m) => m,
                    Err(e) => {
                        failures.push(format!("{}: {}", s.name, e.emit_to_string(&src)));
                        continue;
                    }
                };
                let mut v =
                    naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::all());
                if let Err(e) = v.validate(&module) {
                    failures.push(format!("{}: {}", s.name, e.emit_to_string(&src)));
                }
            }
        }
    }
    assert!(seen.len() > 50, "only {} generated kernels", seen.len());
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// TEMPORARY (removed with the files): the Rust generators reproduce the
/// committed shaders/{conv,matmul,matmul_shared,topk}.wgsl byte for byte.
/// Also writes the generated text to $TMPDIR/percept-gen/ for `cmp`.
#[test]
fn generated_families_match_the_committed_files() {
    let out = std::env::temp_dir().join("percept-gen");
    std::fs::create_dir_all(&out).unwrap();
    for stem in ["conv", "matmul", "matmul_shared", "topk"] {
        let file = std::fs::read(format!("{}/shaders/{stem}.wgsl", env!("CARGO_MANIFEST_DIR"))).unwrap();
        let generated = shaders::generated_text(stem).unwrap();
        std::fs::write(out.join(format!("{stem}.wgsl")), generated).unwrap();
        assert!(generated.as_bytes() == file.as_slice(), "{stem}: the generated text differs from shaders/{stem}.wgsl");
    }
}
