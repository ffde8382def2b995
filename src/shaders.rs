//! The WGSL sources, embedded at build time (see build.rs), and the one
//! preprocessing step they get: a line `//!include NAME` is replaced by the
//! text of shaders/NAME.wgsl (shared helpers such as Philox). Nothing about a
//! tensor's shape is ever written into shader text; shapes travel in uniforms.

use crate::{Result, invalid};

include!(concat!(env!("OUT_DIR"), "/shader_sources.rs"));

/// Stems of every shader file, sorted.
pub fn stems() -> impl Iterator<Item = &'static str> {
    SOURCES.iter().map(|(s, _)| *s)
}

fn raw(stem: &str) -> Result<&'static str> {
    SOURCES
        .iter()
        .find(|(s, _)| *s == stem)
        .map(|(_, src)| *src)
        .ok_or_else(|| invalid!("no shader named '{stem}' (shaders/{stem}.wgsl)"))
}

/// The source of shaders/STEM.wgsl with its includes expanded (each at most
/// once), after the named op codes it switches on (`shader_codes`).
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
