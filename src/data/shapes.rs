//! Procedural mesh builders for the object catalogue (`ycb_objects.rs`):
//! boxes, surfaces of revolution and swept tubes, each coloured per vertex by
//! a function of where the vertex lies on the surface, so that a pattern
//! (a label, a logo, a cap) is part of the model. Units: metres.

use super::mesh::Mesh;
use glam::{Mat3, Vec3};
use std::f32::consts::TAU;

pub type Rgb = [u8; 3];

/// Where on a box a vertex lies: the face (0..6: +x, -x, +y, -y, +z, -z) and
/// (u, v) in [0, 1] across it.
#[derive(Clone, Copy, Debug)]
pub struct BoxPoint {
    pub face: usize,
    pub u: f32,
    pub v: f32,
}

/// An axis-aligned box of `size` centred at the origin, each face a grid of
/// `n x n` quads (own vertices per face: sharp edges).
pub fn cuboid(size: [f32; 3], n: usize, color: impl Fn(BoxPoint) -> Rgb) -> Mesh {
    let h = Vec3::from(size) * 0.5;
    let mut m = Mesh::default();
    // (normal axis, sign, u axis, v axis) with u x v = sign * normal, so faces wind outwards.
    let faces = [(0, 1.0, 1, 2), (0, -1.0, 2, 1), (1, 1.0, 2, 0), (1, -1.0, 0, 2), (2, 1.0, 0, 1), (2, -1.0, 1, 0)];
    for (face, &(a, s, ua, va)) in faces.iter().enumerate() {
        let base = m.vertices.len() as u32;
        for j in 0..=n {
            for i in 0..=n {
                let (u, v) = (i as f32 / n as f32, j as f32 / n as f32);
                let mut p = Vec3::ZERO;
                p[a] = s * h[a];
                p[ua] = (2.0 * u - 1.0) * h[ua];
                p[va] = (2.0 * v - 1.0) * h[va];
                m.vertices.push(p.into());
                m.colors.push(color(BoxPoint { face, u, v }));
            }
        }
        grid_faces(&mut m, base, n, n, false);
    }
    m
}

/// Quads of a (cols + 1) x (rows + 1) vertex grid as triangles; `flip` reverses the winding.
fn grid_faces(m: &mut Mesh, base: u32, cols: usize, rows: usize, flip: bool) {
    let w = cols as u32 + 1;
    for j in 0..rows as u32 {
        for i in 0..cols as u32 {
            let (a, b, c, d) =
                (base + j * w + i, base + j * w + i + 1, base + (j + 1) * w + i + 1, base + (j + 1) * w + i);
            if flip {
                m.faces.push([a, c, b]);
                m.faces.push([a, d, c]);
            } else {
                m.faces.push([a, b, c]);
                m.faces.push([a, c, d]);
            }
        }
    }
}

/// A surface of revolution about z: the profile (radius, z) from one end to
/// the other, turned in `segments` steps; a profile end at radius 0 closes
/// the surface there. `color(theta, k)` colours the vertex at angle theta on
/// profile point k. The profile must run so that the outside is on its right
/// when walking it (bottom centre -> rim -> top centre for a closed can).
pub fn lathe(profile: &[(f32, f32)], segments: usize, color: impl Fn(f32, usize) -> Rgb) -> Mesh {
    let mut m = Mesh::default();
    for (k, &(r, z)) in profile.iter().enumerate() {
        for s in 0..=segments {
            let t = s as f32 / segments as f32 * TAU;
            m.vertices.push([r * t.cos(), r * t.sin(), z]);
            m.colors.push(color(t, k));
        }
    }
    grid_faces(&mut m, 0, segments, profile.len() - 1, false);
    // Triangles of a ring at radius 0 are degenerate: drop them.
    let v = m.vertices.clone();
    m.faces.retain(|f| {
        let [a, b, c] = f.map(|i| Vec3::from(v[i as usize]));
        (b - a).cross(c - a).length_squared() > 1e-14
    });
    m
}

/// A closed cylinder about z from z = -h/2 to h/2 with `rings` rings on its side.
pub fn cylinder(radius: f32, height: f32, segments: usize, rings: usize, color: impl Fn(f32, f32, Cap) -> Rgb) -> Mesh {
    let mut profile = vec![(0.0, -height / 2.0), (radius, -height / 2.0)];
    profile.extend((0..=rings).map(|i| (radius, -height / 2.0 + height * i as f32 / rings as f32)));
    profile.extend([(radius, height / 2.0), (0.0, height / 2.0)]);
    let last = profile.len() - 1;
    lathe(&profile, segments, |t, k| match k {
        0 | 1 => color(t, 0.0, Cap::Bottom),
        k if k == last || k == last - 1 => color(t, 1.0, Cap::Top),
        k => color(t, (k - 2) as f32 / rings as f32, Cap::Side),
    })
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Cap {
    Bottom,
    Side,
    Top,
}

/// A tube of circular cross-section along a polyline, radius per point, ends
/// closed. `color(k, theta)` colours the vertex at path point k, angle theta.
pub fn tube(path: &[Vec3], radii: &[f32], segments: usize, color: impl Fn(usize, f32) -> Rgb) -> Mesh {
    let mut m = Mesh::default();
    let n = path.len();
    let tangent = |k: usize| (path[(k + 1).min(n - 1)] - path[k.saturating_sub(1)]).normalize();
    // A frame carried along the path (parallel transport), so the tube does not twist.
    let t0 = tangent(0);
    let mut normal = if t0.x.abs() < 0.9 { Vec3::X } else { Vec3::Y };
    normal = (normal - t0 * normal.dot(t0)).normalize();
    for k in 0..n {
        let t = tangent(k);
        normal = (normal - t * normal.dot(t)).normalize();
        let bin = t.cross(normal);
        for s in 0..=segments {
            let a = s as f32 / segments as f32 * TAU;
            m.vertices.push((path[k] + (normal * a.cos() + bin * a.sin()) * radii[k]).into());
            m.colors.push(color(k, a));
        }
    }
    grid_faces(&mut m, 0, segments, n - 1, false);
    // End caps: a fan to the end points.
    for (k, flip) in [(0, true), (n - 1, false)] {
        let c = m.vertices.len() as u32;
        m.vertices.push(path[k].into());
        m.colors.push(color(k, 0.0));
        let ring = (k * (segments + 1)) as u32;
        for s in 0..segments as u32 {
            let (a, b) = (ring + s, ring + s + 1);
            m.faces.push(if flip { [c, b, a] } else { [c, a, b] });
        }
    }
    m
}

/// `mesh` rotated by `r` then moved by `t`.
pub fn transformed(mesh: &Mesh, r: Mat3, t: Vec3) -> Mesh {
    Mesh { vertices: mesh.vertices.iter().map(|&v| (r * Vec3::from(v) + t).into()).collect(), ..mesh.clone() }
}

/// Moves a mesh so that its bounding-box centre is the origin (the model frame of the catalogue).
pub fn centred(mut mesh: Mesh) -> Mesh {
    let (lo, hi) = mesh.bounds();
    let c = (Vec3::from(lo) + Vec3::from(hi)) * 0.5;
    for v in &mut mesh.vertices {
        *v = (Vec3::from(*v) - c).into();
    }
    mesh
}

/// Linear blend of two colours.
pub fn mix(a: Rgb, b: Rgb, t: f32) -> Rgb {
    let t = t.clamp(0.0, 1.0);
    [0, 1, 2].map(|i| (a[i] as f32 * (1.0 - t) + b[i] as f32 * t).round() as u8)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Signed volume by the divergence theorem: positive when every face winds outwards.
    fn volume(m: &Mesh) -> f32 {
        m.faces
            .iter()
            .map(|f| {
                let [a, b, c] = f.map(|i| Vec3::from(m.vertices[i as usize]));
                a.dot(b.cross(c)) / 6.0
            })
            .sum()
    }

    #[test]
    fn primitives_are_closed_and_wind_outwards() {
        let b = cuboid([0.1, 0.2, 0.3], 4, |_| [0; 3]);
        assert!((volume(&b) - 0.006).abs() < 1e-6, "{}", volume(&b));
        let c = cylinder(0.05, 0.1, 64, 3, |_, _, _| [0; 3]);
        let want = std::f32::consts::PI * 0.05 * 0.05 * 0.1;
        assert!((volume(&c) - want).abs() < 0.01 * want, "{} vs {want}", volume(&c));
        let path: Vec<Vec3> = (0..5).map(|i| Vec3::new(0.0, 0.0, i as f32 * 0.05)).collect();
        let t = tube(&path, &[0.01; 5], 64, |_, _| [0; 3]);
        let want = std::f32::consts::PI * 0.01 * 0.01 * 0.2;
        assert!((volume(&t) - want).abs() < 0.01 * want, "{} vs {want}", volume(&t));
    }
}
