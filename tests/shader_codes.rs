//! The named op codes (`percept::shader_codes`): every code of a family is
//! named by the shaders that switch on it, each of those shaders names the
//! family, and none of them matches a code as a bare number.

use percept::shader_codes::{FAMILIES, wgsl_constants};
use percept::shaders;
use std::collections::HashSet;

/// shaders/STEM.wgsl with its includes, without the constants `source` prepends.
fn body(stem: &str) -> String {
    let src = shaders::source(stem).unwrap();
    src.strip_prefix(wgsl_constants(stem).as_str()).expect("source() starts with the codes").to_string()
}

fn is_ident(c: char) -> bool {
    c.is_ascii_alphanumeric() || c == '_'
}

/// Whether `text` has `name` as a whole identifier.
fn names(text: &str, name: &str) -> bool {
    text.match_indices(name)
        .any(|(i, _)| !text[..i].ends_with(is_ident) && !text[i + name.len()..].starts_with(is_ident))
}

#[test]
fn every_code_is_named_by_the_shaders_of_its_family() {
    let mut failures = Vec::new();
    for f in FAMILIES {
        let bodies: Vec<(&str, String)> = f.shaders.iter().map(|&s| (s, body(s))).collect();
        for (name, _) in f.codes {
            if !bodies.iter().any(|(_, b)| names(b, name)) {
                failures.push(format!("{}: {name} is named by none of {:?}", f.rust_name, f.shaders));
            }
        }
        for (stem, b) in &bodies {
            if !f.codes.iter().any(|(name, _)| names(b, name)) {
                failures.push(format!("shaders/{stem}.wgsl gets the {} codes but names none", f.rust_name));
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn codes_are_distinct_within_a_family_and_named_once() {
    let mut all_names = HashSet::new();
    for f in FAMILIES {
        let values: HashSet<u32> = f.codes.iter().map(|c| c.1).collect();
        assert_eq!(values.len(), f.codes.len(), "{}: two codes share a value", f.rust_name);
        for (name, _) in f.codes {
            assert!(all_names.insert(*name), "{name} is declared twice");
        }
        for s in f.shaders {
            assert!(shaders::stems().any(|t| t == *s), "{}: no shaders/{s}.wgsl", f.rust_name);
        }
    }
}

/// `case 3u` or `OP == 3u` in a shader that gets codes would be a code
/// written as a number (these shaders switch on nothing else).
#[test]
fn no_shader_of_a_family_matches_a_bare_number() {
    let subjects = ["OP", "SRC", "DST", "DT", "pq.kind"];
    let mut failures = Vec::new();
    let stems: HashSet<&str> = FAMILIES.iter().flat_map(|f| f.shaders.iter().copied()).collect();
    for stem in stems {
        for (k, line) in body(stem).lines().enumerate() {
            let code = line.split("//").next().unwrap_or_default();
            let bare_case = code.match_indices("case ").any(|(i, _)| {
                !code[..i].ends_with(is_ident) && code[i + 5..].trim_start().starts_with(|c: char| c.is_ascii_digit())
            });
            let bare_compare = subjects.iter().any(|s| {
                code.match_indices(s).any(|(i, _)| {
                    let rest = code[i + s.len()..].trim_start();
                    let rest = ["==", "!=", ">=", "<=", "<", ">"].iter().find_map(|op| rest.strip_prefix(op));
                    !code[..i].ends_with(is_ident)
                        && rest.is_some_and(|r| r.trim_start().starts_with(|c: char| c.is_ascii_digit()))
                })
            });
            if bare_case || bare_compare {
                failures.push(format!("shaders/{stem}.wgsl (expanded) line {}: {}", k + 1, line.trim()));
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn shaders_without_codes_are_unchanged_by_them() {
    for stem in shaders::stems() {
        if !FAMILIES.iter().any(|f| f.shaders.contains(&stem)) {
            assert!(wgsl_constants(stem).is_empty(), "{stem} gets constants");
        }
    }
}
