//! Triangle meshes with vertex colours, and the PLY files BOP datasets keep
//! their object models in (`models/obj_000001.ply`: millimetres, vertex
//! positions, normals and colours, triangle faces).
//!
//! Reading takes `ascii` and `binary_little_endian` PLY with any vertex
//! properties (x, y, z required; red, green, blue optional, other properties
//! such as nx or texture_u skipped) and faces as a list of vertex indices
//! (triangles; larger polygons are fanned). A model textured by an image
//! (`comment TextureFile`, texture_u/v) loads with its geometry and a grey
//! colour: the texture image is not read (said in the README). Writing gives
//! `binary_little_endian` with x y z nx ny nz red green blue, as the BOP
//! toolkit's models do.

use crate::{Error, Result};
use std::path::Path;

#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mesh {
    /// Vertex positions, in the unit of the file (BOP: mm).
    pub vertices: Vec<[f32; 3]>,
    /// Vertex colours, sRGB.
    pub colors: Vec<[u8; 3]>,
    pub faces: Vec<[u32; 3]>,
}

impl Mesh {
    /// Appends another mesh (its indices shifted).
    pub fn append(&mut self, other: &Mesh) {
        let base = self.vertices.len() as u32;
        self.vertices.extend_from_slice(&other.vertices);
        self.colors.extend_from_slice(&other.colors);
        self.faces.extend(other.faces.iter().map(|f| f.map(|i| i + base)));
    }

    /// Every vertex multiplied by `s` (metres <-> millimetres).
    pub fn scaled(&self, s: f32) -> Mesh {
        Mesh { vertices: self.vertices.iter().map(|v| v.map(|x| x * s)).collect(), ..self.clone() }
    }

    /// Area-weighted vertex normals (unit; zero for a vertex of no face with area).
    pub fn vertex_normals(&self) -> Vec<[f32; 3]> {
        let mut n = vec![[0.0f32; 3]; self.vertices.len()];
        for f in &self.faces {
            let [a, b, c] = f.map(|i| glam::Vec3::from(self.vertices[i as usize]));
            let fn_ = (b - a).cross(c - a);
            for &i in f {
                let v = &mut n[i as usize];
                *v = (glam::Vec3::from(*v) + fn_).into();
            }
        }
        n.into_iter().map(|v| glam::Vec3::from(v).normalize_or_zero().into()).collect()
    }

    /// (min, max) corner of the axis-aligned bounding box.
    pub fn bounds(&self) -> ([f32; 3], [f32; 3]) {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for v in &self.vertices {
            for a in 0..3 {
                lo[a] = lo[a].min(v[a]);
                hi[a] = hi[a].max(v[a]);
            }
        }
        (lo, hi)
    }

    /// The largest distance between two vertices (BOP's `diameter`), exact: O(V^2).
    pub fn diameter(&self) -> f32 {
        let mut d2 = 0.0f32;
        for (i, a) in self.vertices.iter().enumerate() {
            for b in &self.vertices[i + 1..] {
                let (x, y, z) = (a[0] - b[0], a[1] - b[1], a[2] - b[2]);
                d2 = d2.max(x * x + y * y + z * z);
            }
        }
        d2.sqrt()
    }

    fn check(&self, path: &Path) -> Result<()> {
        if self.vertices.is_empty() || self.faces.is_empty() {
            return Err(Error::file(
                path,
                format!("PLY has {} vertices and {} faces: a model needs both", self.vertices.len(), self.faces.len()),
            ));
        }
        if let Some(f) = self.faces.iter().find(|f| f.iter().any(|&i| i as usize >= self.vertices.len())) {
            return Err(Error::file(
                path,
                format!("PLY face {f:?} names a vertex beyond the {} vertices", self.vertices.len()),
            ));
        }
        if self.vertices.iter().flatten().any(|x| !x.is_finite()) {
            return Err(Error::file(path, "PLY vertex position is not finite"));
        }
        Ok(())
    }
}

/// Writes `mesh` as a binary little-endian PLY with vertex normals and colours.
pub fn write_ply(path: &Path, mesh: &Mesh) -> Result<()> {
    let normals = mesh.vertex_normals();
    let mut out = format!(
        "ply\nformat binary_little_endian 1.0\ncomment written by percept\nelement vertex {}\n\
            property float x\nproperty float y\nproperty float z\nproperty float nx\nproperty float ny\n\
            property float nz\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n\
            element face {}\nproperty list uchar int vertex_indices\nend_header\n",
        mesh.vertices.len(),
        mesh.faces.len()
    )
    .into_bytes();
    for (i, v) in mesh.vertices.iter().enumerate() {
        for x in v.iter().chain(&normals[i]) {
            out.extend_from_slice(&x.to_le_bytes());
        }
        out.extend_from_slice(&mesh.colors.get(i).copied().unwrap_or([128; 3]));
    }
    for f in &mesh.faces {
        out.push(3);
        for &i in f {
            out.extend_from_slice(&(i as i32).to_le_bytes());
        }
    }
    crate::fsutil::write_atomic(path, &out)
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(s: &str) -> Option<Scalar> {
        Some(match s {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }
    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }
    fn read_le(self, b: &[u8]) -> f64 {
        match self {
            Scalar::I8 => b[0] as i8 as f64,
            Scalar::U8 => b[0] as f64,
            Scalar::I16 => i16::from_le_bytes([b[0], b[1]]) as f64,
            Scalar::U16 => u16::from_le_bytes([b[0], b[1]]) as f64,
            Scalar::I32 => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::U32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::F32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::F64 => f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]),
        }
    }
}

/// A property: a scalar, or a list (count type, item type).
#[derive(Clone, Debug)]
struct Property {
    name: String,
    scalar: Scalar,
    list_count: Option<Scalar>,
}

#[derive(Clone, Debug)]
struct Element {
    name: String,
    count: usize,
    props: Vec<Property>,
}

/// The most vertices or faces a model may have (a scanned YCB model has ~300k).
pub const MAX_ELEMENTS: usize = 20_000_000;

fn parse_header(path: &Path, text: &str) -> Result<(bool, Vec<Element>)> {
    let bad = |msg: String| Error::file(path, msg);
    let mut lines = text.lines();
    if lines.next().map(str::trim) != Some("ply") {
        return Err(bad("not a PLY file (the first line is not 'ply')".into()));
    }
    let mut binary = None;
    let mut elements: Vec<Element> = Vec::new();
    for line in lines {
        let w: Vec<&str> = line.split_whitespace().collect();
        match w.as_slice() {
            ["format", "ascii", _] => binary = Some(false),
            ["format", "binary_little_endian", _] => binary = Some(true),
            ["format", other, ..] => {
                return Err(bad(format!("PLY format '{other}' is not supported (ascii or binary_little_endian)")));
            }
            ["element", name, count] => {
                let count: usize =
                    count.parse().map_err(|_| bad(format!("PLY element '{name}' has a bad count '{count}'")))?;
                if count > MAX_ELEMENTS {
                    return Err(bad(format!(
                        "PLY element '{name}' has {count} entries, more than the {MAX_ELEMENTS} a model may have"
                    )));
                }
                elements.push(Element { name: name.to_string(), count, props: Vec::new() });
            }
            ["property", "list", c, t, name] => {
                let e = elements.last_mut().ok_or_else(|| bad("PLY property before any element".into()))?;
                let (c, t) = (Scalar::parse(c), Scalar::parse(t));
                let (Some(c), Some(t)) = (c, t) else {
                    return Err(bad(format!("PLY list property '{name}' has an unknown type")));
                };
                e.props.push(Property { name: name.to_string(), scalar: t, list_count: Some(c) });
            }
            ["property", t, name] => {
                let e = elements.last_mut().ok_or_else(|| bad("PLY property before any element".into()))?;
                let scalar =
                    Scalar::parse(t).ok_or_else(|| bad(format!("PLY property '{name}' has an unknown type '{t}'")))?;
                e.props.push(Property { name: name.to_string(), scalar, list_count: None });
            }
            ["end_header"] => break,
            _ => {}
        }
    }
    let binary = binary.ok_or_else(|| bad("PLY header has no 'format' line".into()))?;
    Ok((binary, elements))
}

/// Reads the values of one element entry, ascii or binary, into `row` (lists flattened into `lists`).
struct Cursor<'a> {
    bytes: &'a [u8],
    pos: usize,
    binary: bool,
}

impl Cursor<'_> {
    fn next(&mut self, s: Scalar) -> Option<f64> {
        if self.binary {
            let b = self.bytes.get(self.pos..self.pos + s.size())?;
            self.pos += s.size();
            return Some(s.read_le(b));
        }
        while self.bytes.get(self.pos).is_some_and(|b| b.is_ascii_whitespace()) {
            self.pos += 1;
        }
        let start = self.pos;
        while self.bytes.get(self.pos).is_some_and(|b| !b.is_ascii_whitespace()) {
            self.pos += 1;
        }
        std::str::from_utf8(&self.bytes[start..self.pos]).ok()?.parse().ok()
    }
}

/// Reads a PLY model (see the module notes for what is taken).
pub fn read_ply(path: &Path) -> Result<Mesh> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    if !bytes.starts_with(b"ply") {
        return Err(Error::file(path, "not a PLY file (the first line is not 'ply')"));
    }
    let end = bytes
        .windows(11)
        .position(|w| w == b"end_header\n" || w == b"end_header\r")
        .ok_or_else(|| Error::file(path, "PLY header has no 'end_header' line"))?;
    let header = String::from_utf8_lossy(&bytes[..end + 11]).to_string();
    let (binary, elements) = parse_header(path, &header)?;
    let mut body = end + 11;
    if bytes.get(body - 1) == Some(&b'\r') && bytes.get(body) == Some(&b'\n') {
        body += 1;
    }
    let mut cur = Cursor { bytes: &bytes, pos: body, binary };
    let mut mesh = Mesh::default();
    let truncated = |what: &str, i: usize| Error::file(path, format!("PLY data ends inside {what} {i}"));
    for e in &elements {
        let col = |n: &str| e.props.iter().position(|p| p.name == n && p.list_count.is_none());
        let (x, y, z) = (col("x"), col("y"), col("z"));
        let (r, g, b) = (
            col("red").or(col("diffuse_red")),
            col("green").or(col("diffuse_green")),
            col("blue").or(col("diffuse_blue")),
        );
        if e.name == "vertex" && (x.is_none() || y.is_none() || z.is_none()) {
            return Err(Error::file(path, "PLY vertex element lacks one of the properties x, y, z"));
        }
        let mut row = vec![0.0f64; e.props.len()];
        for i in 0..e.count {
            let mut list: Vec<u32> = Vec::new();
            for (k, p) in e.props.iter().enumerate() {
                match p.list_count {
                    None => row[k] = cur.next(p.scalar).ok_or_else(|| truncated(&e.name, i))?,
                    Some(c) => {
                        let n = cur.next(c).ok_or_else(|| truncated(&e.name, i))? as usize;
                        for _ in 0..n {
                            let v = cur.next(p.scalar).ok_or_else(|| truncated(&e.name, i))?;
                            if e.name == "face" && (p.name == "vertex_indices" || p.name == "vertex_index") {
                                if v < 0.0 {
                                    return Err(Error::file(path, format!("PLY face {i} has a negative vertex index")));
                                }
                                list.push(v as u32);
                            }
                        }
                    }
                }
            }
            match e.name.as_str() {
                "vertex" => {
                    let (x, y, z) = (x.unwrap_or(0), y.unwrap_or(0), z.unwrap_or(0));
                    mesh.vertices.push([row[x] as f32, row[y] as f32, row[z] as f32]);
                    let c = |k: Option<usize>| k.map_or(160u8, |k| row[k].clamp(0.0, 255.0) as u8);
                    mesh.colors.push([c(r), c(g), c(b)]);
                }
                "face" => {
                    for t in 1..list.len().saturating_sub(1) {
                        mesh.faces.push([list[0], list[t], list[t + 1]]);
                    }
                }
                _ => {}
            }
        }
    }
    mesh.check(path)?;
    Ok(mesh)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> std::path::PathBuf {
        std::env::temp_dir().join(format!("percept-mesh-{name}-{}.ply", std::process::id()))
    }

    fn tetra() -> Mesh {
        Mesh {
            vertices: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 3.0]],
            colors: vec![[255, 0, 0], [0, 255, 0], [0, 0, 255], [9, 9, 9]],
            faces: vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
        }
    }

    #[test]
    fn binary_round_trip_keeps_positions_colours_and_faces() {
        let p = tmp("rt");
        write_ply(&p, &tetra()).unwrap();
        let m = read_ply(&p).unwrap();
        assert_eq!(m, tetra());
        std::fs::remove_file(p).unwrap();
    }

    #[test]
    fn ascii_with_quads_extra_properties_and_no_colour_reads() {
        let p = tmp("ascii");
        let text = "ply\nformat ascii 1.0\ncomment TextureFile obj.png\nelement vertex 4\nproperty float x\n\
            property float y\nproperty float z\nproperty float texture_u\nproperty float texture_v\n\
            element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0 0 0\n1 0 0 1 0\n\
            1 1 0 1 1\n0 1 0 0 1\n4 0 1 2 3\n";
        std::fs::write(&p, text).unwrap();
        let m = read_ply(&p).unwrap();
        assert_eq!(m.faces, vec![[0, 1, 2], [0, 2, 3]]);
        assert_eq!(m.vertices[2], [1.0, 1.0, 0.0]);
        assert_eq!(m.colors[0], [160; 3]);
        std::fs::remove_file(p).unwrap();
    }

    #[test]
    fn bad_files_name_the_problem() {
        let p = tmp("bad");
        for (text, want) in [
            ("plx\n", "not a PLY file"),
            ("ply\nformat binary_big_endian 1.0\nend_header\n", "binary_big_endian"),
            (
                "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n\
            property float z\nend_header\n0 0 0\n",
                "ends inside vertex 1",
            ),
            (
                "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n\
            property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n\
            3 0 1 2\n",
                "beyond the 1 vertices",
            ),
            (
                "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float z\nend_header\n0 0\n\
            ",
                "lacks one of the properties",
            ),
        ] {
            std::fs::write(&p, text).unwrap();
            let e = read_ply(&p).unwrap_err().to_string();
            assert!(e.contains(want) && e.contains("percept-mesh-bad"), "{e}");
        }
        std::fs::remove_file(p).unwrap();
    }

    #[test]
    fn diameter_and_bounds() {
        let m = tetra();
        assert_eq!(m.bounds(), ([0.0; 3], [1.0, 2.0, 3.0]));
        assert!((m.diameter() - 13f32.sqrt()).abs() < 1e-6);
    }
}
