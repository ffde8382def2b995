//! Real scanned meshes that ship inside packages, for the object catalogue
//! next to the procedural YCB stand-ins: the Stanford bunny (Stanford 3D
//! Scanning Repository, Turk & Levoy 1994) as the npm package `bunny` 1.0.1
//! ships it, unchanged, in `data/meshes/npm-bunny-1.0.1/` (the package says
//! "Public Domain"; the repository asks for credit, given in the README).
//! The package is a CommonJS module `exports.positions=[[x,y,z],...]`
//! `exports.cells=[[i,j,k],...]`: 1839 vertices, 3674 triangles, y up, the
//! reconstruction's holes at the base left open. `tools/fetch_bunny.sh`
//! fetches the package again from the npm registry and checks it.

use super::mesh::Mesh;
use crate::{Error, Result};

static BUNNY_JS: &str = include_str!("../../data/meshes/npm-bunny-1.0.1/index.js");

/// The bunny's height in metres (the scan's own unit is arbitrary; a real bunny figurine of a table scene).
pub const BUNNY_HEIGHT: f32 = 0.12;

/// The JSON array after `exports.<field>=` in a CommonJS data module.
fn exported_array<'a>(js: &'a str, field: &str) -> Result<&'a str> {
    let key = format!("exports.{field}=");
    let start = js.find(&key).ok_or_else(|| Error::Invalid(format!("the bunny module has no '{key}'")))? + key.len();
    let rest = &js[start..];
    let end = rest.find("\nexports.").unwrap_or(rest.len());
    Ok(rest[..end].trim().trim_end_matches(';'))
}

/// Positions and triangles of a `bunny`-style module, as the file has them.
pub fn parse_mesh_module(js: &str) -> Result<(Vec<[f32; 3]>, Vec<[u32; 3]>)> {
    let positions: Vec<[f32; 3]> = serde_json::from_str(exported_array(js, "positions")?)
        .map_err(|e| Error::Invalid(format!("the bunny module's positions: {e}")))?;
    let cells: Vec<[u32; 3]> = serde_json::from_str(exported_array(js, "cells")?)
        .map_err(|e| Error::Invalid(format!("the bunny module's cells: {e}")))?;
    if let Some(c) = cells.iter().find(|c| c.iter().any(|&i| i as usize >= positions.len())) {
        return Err(Error::Invalid(format!(
            "the bunny module's cell {c:?} names a vertex past its {} positions",
            positions.len()
        )));
    }
    Ok((positions, cells))
}

/// The Stanford bunny in metres, z up (the scan's y), `BUNNY_HEIGHT` tall,
/// facing +x, one clay colour (its shape alone breaks every symmetry).
pub fn stanford_bunny() -> Result<Mesh> {
    let (positions, cells) = parse_mesh_module(BUNNY_JS)?;
    let lo_y = positions.iter().map(|p| p[1]).fold(f32::INFINITY, f32::min);
    let hi_y = positions.iter().map(|p| p[1]).fold(f32::NEG_INFINITY, f32::max);
    let s = BUNNY_HEIGHT / (hi_y - lo_y);
    // (x, y, z) y-up -> (x, -z, y) z-up: a proper rotation, so the winding keeps its sense.
    let vertices = positions.iter().map(|p| [p[0] * s, -p[2] * s, p[1] * s]).collect::<Vec<_>>();
    let colors = vec![[196, 150, 110]; vertices.len()];
    Ok(Mesh { vertices, colors, faces: cells })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_bunny_parses_with_its_known_size() {
        let (p, c) = parse_mesh_module(BUNNY_JS).unwrap();
        assert_eq!((p.len(), c.len()), (1839, 3674));
        let m = stanford_bunny().unwrap();
        let (lo, hi) = m.bounds();
        assert!((hi[2] - lo[2] - BUNNY_HEIGHT).abs() < 1e-5);
        // Faces wind outward: the enclosed volume (open base and all) is positive.
        let vol: f32 = m
            .faces
            .iter()
            .map(|f| {
                let [a, b, c] = f.map(|i| glam::Vec3::from(m.vertices[i as usize]));
                a.dot(b.cross(c)) / 6.0
            })
            .sum();
        assert!(vol > 0.0, "inward winding: volume {vol}");
    }

    #[test]
    fn bad_modules_are_explained() {
        assert!(parse_mesh_module("exports.cells=[]").unwrap_err().to_string().contains("positions"));
        let e = parse_mesh_module("exports.positions=[[0,0,0]]\nexports.cells=[[0,1,2]]").unwrap_err().to_string();
        assert!(e.contains("past its 1 positions"), "{e}");
    }
}
