// Embeds every hand-written shaders/*.wgsl into the binary: src/shaders/mod.rs
// includes the generated table, so adding a shader file needs no code change.
// (The tiled conv, matmul and topk families are generated in Rust, at run
// time, by src/shaders/gen_*.rs; their fixed WGSL parts under src/shaders/ are
// include_str!'d there.)
use std::fmt::Write;

fn main() {
    let dir = std::path::Path::new("shaders");
    println!("cargo:rerun-if-changed=shaders");
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .expect("shaders/ exists")
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".wgsl"))
        .collect();
    names.sort();
    let mut out = String::from("pub const SOURCES: &[(&str, &str)] = &[\n");
    for n in &names {
        println!("cargo:rerun-if-changed=shaders/{n}");
        let stem = n.trim_end_matches(".wgsl");
        writeln!(out, "    ({stem:?}, include_str!(concat!(env!(\"CARGO_MANIFEST_DIR\"), \"/shaders/{n}\"))),")
            .unwrap();
    }
    out.push_str("];\n");
    let dest = std::path::Path::new(&std::env::var("OUT_DIR").unwrap()).join("shader_sources.rs");
    std::fs::write(dest, out).unwrap();
}
