//! The WGSL sources. Hand-written shaders are the files shaders/*.wgsl,
//! embedded at build time (see build.rs). The register-tiled families are
//! generated here at first use, from the same tile tables their dispatch code
//! chooses from: conv (gen_conv.rs, tables in ops/conv/tiles.rs), matmul and
//! matmul_shared (gen_matmul.rs, tables in ops/matmul.rs) and the top-k list
//! fragment topk (gen_topk.rs, neighbors::KMAX slots).
//!
//! One preprocessing step: a line `//!include NAME` is replaced by the text of
//! shader NAME (shared helpers such as Philox, or the top-k list). Nothing
//! about a tensor's shape is ever written into shader text; shapes travel in
//! uniforms.

use crate::{Result, invalid};
use std::sync::OnceLock;

include!(concat!(env!("OUT_DIR"), "/shader_sources.rs"));

/// Appends one line of WGSL to a String: `emit!(s, "fn {name}() {{")` is
/// `writeln!`; `emit!(s)` appends an empty line.
macro_rules! emit {
    ($s:expr) => {
        $s.push('\n')
    };
    ($s:expr, $($fmt:tt)+) => {{
        use std::fmt::Write as _;
        writeln!($s, $($fmt)+).expect("writing to a String cannot fail")
    }};
}

mod family;
mod gen_conv;
mod gen_matmul;
mod gen_topk;

pub use family::Module;
use family::{Family, Part};

/// The generated families: stem and generator.
const GENERATED: [(&str, fn() -> Vec<Part>); 4] = [
    ("conv", gen_conv::parts),
    ("matmul", gen_matmul::own_loads),
    ("matmul_shared", gen_matmul::shared_loads),
    ("topk", gen_topk::parts),
];

/// Each generated family, built once (the conv family is 1 MB of text).
static BUILT: [OnceLock<Family>; GENERATED.len()] = [const { OnceLock::new() }; GENERATED.len()];

fn generated(stem: &str) -> Option<&'static Family> {
    let i = GENERATED.iter().position(|(s, _)| *s == stem)?;
    Some(BUILT[i].get_or_init(|| Family::new(GENERATED[i].1())))
}

/// Stems of every shader, hand-written and generated, sorted.
pub fn stems() -> impl Iterator<Item = &'static str> {
    static ALL: OnceLock<Vec<&'static str>> = OnceLock::new();
    ALL.get_or_init(|| {
        let mut all: Vec<&str> = SOURCES.iter().map(|(s, _)| *s).chain(GENERATED.iter().map(|(s, _)| *s)).collect();
        all.sort();
        all
    })
    .iter()
    .copied()
}

fn raw(stem: &str) -> Result<&'static str> {
    if let Some(f) = generated(stem) {
        return Ok(&f.source);
    }
    SOURCES
        .iter()
        .find(|(s, _)| *s == stem)
        .map(|(_, src)| *src)
        .ok_or_else(|| invalid!("no shader named '{stem}' (shaders/{stem}.wgsl)"))
}

/// The source of shader STEM (a file of shaders/, or a whole generated
/// family) with its includes expanded (each at most once), after the named
/// op codes it switches on (`shader_codes`).
pub fn source(stem: &str) -> Result<String> {
    let mut seen = vec![stem.to_string()];
    let body = expand(stem, &mut seen)?;
    Ok(crate::shader_codes::wgsl_constants(stem) + &body)
}

fn expand(stem: &str, seen: &mut Vec<String>) -> Result<String> {
    let mut out = String::new();
    for line in raw(stem)?.lines() {
        if let Some(name) = line.trim().strip_prefix("//!include ") {
            let name = name.trim();
            if !seen.iter().any(|s| s == name) {
                seen.push(name.to_string());
                out.push_str(&expand(name, seen)?);
            }
        } else {
            out.push_str(line);
            out.push('\n');
        }
    }
    Ok(out)
}

/// The small modules of a generated family (see `Module`); empty for a
/// hand-written file and for the topk fragment.
pub fn modules(stem: &str) -> &'static [Module] {
    generated(stem).map_or(&[], |f| &f.modules)
}

/// Which of `modules(stem)` defines `entry`: None for a hand-written file
/// (the whole file is the module), an error for an entry point a generated
/// family does not have.
pub fn module_of(stem: &str, entry: &str) -> Result<Option<usize>> {
    let Some(f) = generated(stem) else { return Ok(None) };
    match f.modules.iter().position(|m| m.entries.contains(&entry)) {
        Some(i) => Ok(Some(i)),
        None => Err(invalid!("the generated shader family '{stem}' has no entry point '{entry}'")),
    }
}
