//! A generated shader family, kept as parts so that each entry point can also
//! get a small module of its own.
//!
//! Why: naga parses and validates a whole module before the first pipeline of
//! it compiles, and the conv family is 21k lines (1 MB), so the first conv
//! pipeline of a process took 470-646 ms on llvmpipe (670-910 ms on a loaded
//! machine), nearly all of it for kernels it never runs. A module with only
//! the shared declarations and one kernel is a few hundred lines: 18-47 ms on
//! the same loaded machine; the first matmul 50-72 -> 7-17 ms.

/// A piece of a family's text, in the order of the whole family.
pub(crate) enum Part {
    /// Declarations every kernel of the family may use: structs, bindings,
    /// overrides, helper functions. Every module gets all of them (WGSL
    /// declarations may come in any order).
    Shared(String),
    /// One generated kernel and its entry point.
    Kernel { entry: &'static str, text: String },
    /// Hand-written kernels (with their own structs and bindings), one module
    /// for all of them.
    Helpers { entries: Vec<&'static str>, text: String },
}

impl Part {
    /// Hand-written WGSL of a family, followed by an empty line; its entry
    /// points are the functions declared on the line after an `@compute`
    /// attribute (tests/shaders.rs checks them against naga's).
    pub(crate) fn helpers(wgsl: &'static str) -> Part {
        let mut entries = Vec::new();
        let mut lines = wgsl.lines();
        while let Some(line) = lines.next() {
            if line.starts_with("@compute") {
                let name = lines.next().and_then(|l| l.strip_prefix("fn ")).and_then(|l| l.split('(').next());
                entries.extend(name);
            }
        }
        Part::Helpers { entries, text: format!("{wgsl}\n") }
    }

    fn text(&self) -> &str {
        match self {
            Part::Shared(text) | Part::Kernel { text, .. } | Part::Helpers { text, .. } => text,
        }
    }
}

/// One module of a generated family: the family's shared declarations and
/// one generated kernel, or the shared declarations and the family's
/// hand-written kernels.
pub struct Module {
    /// The entry points it defines.
    pub entries: Vec<&'static str>,
    pub source: String,
}

pub(crate) struct Family {
    /// The whole family, parts in order (what `shaders::source` serves).
    pub source: String,
    pub modules: Vec<Module>,
}

impl Family {
    pub fn new(parts: Vec<Part>) -> Family {
        let source: String = parts.iter().map(Part::text).collect();
        let shared: String =
            parts.iter().filter_map(|p| if let Part::Shared(text) = p { Some(text.as_str()) } else { None }).collect();
        let modules = parts
            .into_iter()
            .filter_map(|p| match p {
                Part::Shared(_) => None,
                Part::Kernel { entry, text } => Some(Module { entries: vec![entry], source: shared.clone() + &text }),
                Part::Helpers { entries, text } => Some(Module { entries, source: shared.clone() + &text }),
            })
            .collect();
        Family { source, modules }
    }
}
