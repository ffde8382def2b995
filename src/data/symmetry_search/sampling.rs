//! The point sets the symmetry objective compares: points spread evenly over
//! the mesh surface with their colours, in a frame centred on the surface's
//! centroid and scaled to unit diameter, plus the principal axes of the
//! surface (initial axis guesses).
//!
//! Why the surface and not the vertices: a scan's vertices are dense where
//! the scanner lingered and a procedural mesh's lie on its own lattice, so a
//! rotation that maps the shape onto itself need not map vertices onto
//! vertices (a bowl of 48 segments turned by 2 pi / 5). Area-weighted samples
//! are the shape's own measure: any symmetry maps that measure onto itself,
//! so every angle sees the same sampling floor.
//!
//! Why the centroid: a rotation that maps the surface onto itself maps its
//! area-weighted centroid onto itself, so the centroid lies on every
//! symmetry axis. The axes are searched through it and only their direction
//! is optimised.
//!
//! Why two samples: the turned points (queries) are drawn independently of
//! the points they are matched against (targets). A symmetry maps the
//! surface measure onto itself, so the turned queries are distributed like
//! the queries themselves, and their ADD-S equals, in expectation, the ADD-S
//! of the unturned queries: the sampling floor, which the search measures
//! (angle 0) and subtracts. What is left is the excess the rotation causes.

use crate::data::mesh::Mesh;
use crate::rng::RngStream;
use crate::{Error, Result};

/// Samples drawn per kept point before farthest-point thinning: the kept
/// points are spaced nearly evenly, which lowers the nearest-neighbour floor
/// of the objective compared with plain random samples.
const OVERSAMPLE: usize = 6;

/// The points of one search, in the normalised frame `(x - centroid) / diameter`.
#[derive(Clone, Debug)]
pub struct SurfacePoints {
    /// Evenly spread surface points (farthest-point order: any prefix is spread too).
    pub points: Vec<[f32; 3]>,
    /// Their colours, RGB in [0, 1], interpolated from the vertex colours.
    pub colours: Vec<[f32; 3]>,
    /// A second, independent sample: the points that are turned.
    pub queries: Vec<[f32; 3]>,
    pub query_colours: Vec<[f32; 3]>,
    /// The area-weighted centroid of the surface, in mesh units.
    pub centroid: [f64; 3],
    /// The largest distance between two samples, in mesh units.
    pub diameter: f64,
    /// Principal axes of the surface (unit, by decreasing variance).
    pub principal_axes: [[f64; 3]; 3],
    /// Their variances (area-weighted second moments), mesh units squared.
    pub variances: [f64; 3],
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

fn norm(a: [f64; 3]) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

/// Triangle areas of the mesh (f64), refusing a mesh with none.
fn areas(mesh: &Mesh) -> Result<Vec<f64>> {
    if mesh.vertices.is_empty() || mesh.faces.is_empty() {
        return Err(Error::Invalid(format!(
            "symmetry search: the mesh has {} vertices and {} faces; it needs a surface",
            mesh.vertices.len(),
            mesh.faces.len()
        )));
    }
    if mesh.colors.len() != mesh.vertices.len() {
        return Err(Error::Invalid(format!(
            "symmetry search: the mesh has {} colours for {} vertices",
            mesh.colors.len(),
            mesh.vertices.len()
        )));
    }
    let v = |i: u32| -> Result<[f64; 3]> {
        let p = mesh.vertices.get(i as usize).ok_or_else(|| {
            Error::Invalid(format!("symmetry search: a face names vertex {i} of {}", mesh.vertices.len()))
        })?;
        if p.iter().any(|x| !x.is_finite()) {
            return Err(Error::Invalid(format!("symmetry search: vertex {i} is not finite: {p:?}")));
        }
        Ok(p.map(|x| x as f64))
    };
    let mut out = Vec::with_capacity(mesh.faces.len());
    for f in &mesh.faces {
        let (a, b, c) = (v(f[0])?, v(f[1])?, v(f[2])?);
        out.push(0.5 * norm(cross(sub(b, a), sub(c, a))));
    }
    let total: f64 = out.iter().sum();
    if !(total > 0.0 && total.is_finite()) {
        return Err(Error::Invalid("symmetry search: the mesh's faces have no area".into()));
    }
    Ok(out)
}

/// Eigenvectors of a symmetric 3x3 (cyclic Jacobi), as rows, by decreasing
/// eigenvalue, and the eigenvalues.
pub fn principal_axes(m: [[f64; 3]; 3]) -> ([[f64; 3]; 3], [f64; 3]) {
    let mut a = m;
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for _ in 0..50 {
        let off = a[0][1] * a[0][1] + a[0][2] * a[0][2] + a[1][2] * a[1][2];
        if off < 1e-30 {
            break;
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            if a[p][q].abs() < 1e-300 {
                continue;
            }
            let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let t = if theta == 0.0 { 1.0 } else { t };
            let (c, s) = (1.0 / (t * t + 1.0).sqrt(), t / (t * t + 1.0).sqrt());
            for k in 0..3 {
                let (akp, akq) = (a[k][p], a[k][q]);
                a[k][p] = c * akp - s * akq;
                a[k][q] = s * akp + c * akq;
            }
            for k in 0..3 {
                let (apk, aqk) = (a[p][k], a[q][k]);
                a[p][k] = c * apk - s * aqk;
                a[q][k] = s * apk + c * aqk;
            }
            for row in v.iter_mut() {
                let (vp, vq) = (row[p], row[q]);
                row[p] = c * vp - s * vq;
                row[q] = s * vp + c * vq;
            }
        }
    }
    // Columns of v are the eigenvectors; order them by eigenvalue (ties by index).
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| a[j][j].total_cmp(&a[i][i]).then(i.cmp(&j)));
    (order.map(|i| [v[0][i], v[1][i], v[2][i]]), order.map(|i| a[i][i]))
}

/// `n` target points of `mesh` and an independent `queries` points (at most
/// `n`), each spread by farthest-point thinning of area-weighted draws.
pub fn surface_points(mesh: &Mesh, n: usize, queries: usize, seed: u64) -> Result<SurfacePoints> {
    let area = areas(mesh)?;
    let total: f64 = area.iter().sum();
    let vert = |i: u32| mesh.vertices[i as usize].map(|x| x as f64);
    // Area-weighted centroid (exact: a triangle's centroid times its area) and second moments about it.
    let mut centroid = [0.0f64; 3];
    for (f, &w) in mesh.faces.iter().zip(&area) {
        for &i in f {
            let p = vert(i);
            for k in 0..3 {
                centroid[k] += w * p[k] / (3.0 * total);
            }
        }
    }
    let mut cov = [[0.0f64; 3]; 3];
    for (f, &w) in mesh.faces.iter().zip(&area) {
        // The exact second moment of a triangle: (sum of outer products + outer product of the sum) / 12.
        let p = f.map(|i| sub(vert(i), centroid));
        let s = [p[0][0] + p[1][0] + p[2][0], p[0][1] + p[1][1] + p[2][1], p[0][2] + p[1][2] + p[2][2]];
        for r in 0..3 {
            for c in 0..3 {
                let own: f64 = p.iter().map(|q| q[r] * q[c]).sum();
                cov[r][c] += w * (own + s[r] * s[c]) / 12.0;
            }
        }
    }
    let (principal, variances) = principal_axes(cov.map(|row| row.map(|x| x / total)));

    let (pts, cols) = draw(mesh, &area, centroid, n.max(1), seed, 0x5e11);
    let diameter = sample_diameter(&pts);
    if diameter.is_nan() || diameter <= 0.0 {
        return Err(Error::Invalid("symmetry search: the mesh's surface has no extent".into()));
    }
    let (qpts, qcols) = draw(mesh, &area, centroid, queries.clamp(1, n.max(1)), seed, 0x5e12);
    let unit = |p: &[[f64; 3]]| p.iter().map(|q| q.map(|x| (x / diameter) as f32)).collect();
    let rgb = |c: &[[f64; 3]]| c.iter().map(|q| q.map(|x| x as f32)).collect();
    Ok(SurfacePoints {
        points: unit(&pts),
        colours: rgb(&cols),
        queries: unit(&qpts),
        query_colours: rgb(&qcols),
        centroid,
        diameter,
        principal_axes: principal,
        variances,
    })
}

/// `n` surface points (about the centroid) and colours in farthest-point
/// order, thinned from `OVERSAMPLE * n` area-weighted draws of Philox stream
/// (`seed`, `stream`): a face by the cumulative area, a point in it by the
/// square-root barycentric rule.
fn draw(
    mesh: &Mesh,
    area: &[f64],
    centroid: [f64; 3],
    n: usize,
    seed: u64,
    stream: u32,
) -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
    let total: f64 = area.iter().sum();
    let mut cum = Vec::with_capacity(area.len());
    let mut acc = 0.0;
    for &a in area {
        acc += a;
        cum.push(acc);
    }
    let draws = n * OVERSAMPLE;
    let u = RngStream::new(seed, stream).uniform(draws * 3);
    let mut pts = Vec::with_capacity(draws);
    let mut cols = Vec::with_capacity(draws);
    for d in 0..draws {
        let target = u[3 * d] as f64 * total;
        let f = cum.partition_point(|&c| c <= target).min(area.len() - 1);
        let (r1, r2) = ((u[3 * d + 1] as f64).sqrt(), u[3 * d + 2] as f64);
        let w = [1.0 - r1, r1 * (1.0 - r2), r1 * r2];
        let mut p = [0.0f64; 3];
        let mut c = [0.0f64; 3];
        for (k, &i) in mesh.faces[f].iter().enumerate() {
            let (v, col) = (mesh.vertices[i as usize], mesh.colors[i as usize]);
            for a in 0..3 {
                p[a] += w[k] * v[a] as f64;
                c[a] += w[k] * col[a] as f64 / 255.0;
            }
        }
        pts.push(sub(p, centroid));
        cols.push(c);
    }
    let keep = farthest_points(&pts, n);
    (keep.iter().map(|&i| pts[i]).collect(), keep.iter().map(|&i| cols[i]).collect())
}

/// Farthest-point order of `m` points, from point 0, ties to the lowest index.
fn farthest_points(pts: &[[f64; 3]], m: usize) -> Vec<usize> {
    let d2 = |a: [f64; 3], b: [f64; 3]| {
        let d = sub(a, b);
        d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
    };
    let mut best = vec![f64::INFINITY; pts.len()];
    let mut out = Vec::with_capacity(m.min(pts.len()));
    let mut cur = 0;
    for _ in 0..m.min(pts.len()) {
        out.push(cur);
        let mut next = (0, -1.0);
        for (i, p) in pts.iter().enumerate() {
            best[i] = best[i].min(d2(*p, pts[cur]));
            if best[i] > next.1 {
                next = (i, best[i]);
            }
        }
        cur = next.0;
    }
    out
}

/// The largest distance between two of the points (exact, O(n^2)).
fn sample_diameter(pts: &[[f64; 3]]) -> f64 {
    let mut best = 0.0f64;
    for (i, a) in pts.iter().enumerate() {
        for b in &pts[i + 1..] {
            best = best.max(norm(sub(*a, *b)));
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::ycb_objects::catalog_object;

    #[test]
    fn principal_axes_of_a_diagonal_and_a_rotated_matrix() {
        let (ax, var) = principal_axes([[1.0, 0.0, 0.0], [0.0, 3.0, 0.0], [0.0, 0.0, 2.0]]);
        assert_eq!(ax.map(|a| a.map(f64::abs)), [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]);
        assert_eq!(var, [3.0, 2.0, 1.0]);
        // A 2 on the (1, 1, 0) / sqrt 2 direction, 1 elsewhere.
        let (ax, var) = principal_axes([[1.5, 0.5, 0.0], [0.5, 1.5, 0.0], [0.0, 0.0, 1.0]]);
        assert!((var[0] - 2.0).abs() < 1e-12 && (var[1] - 1.0).abs() < 1e-12, "{var:?}");
        let h = std::f64::consts::FRAC_1_SQRT_2;
        assert!((ax[0][0].abs() - h).abs() < 1e-12 && (ax[0][1].abs() - h).abs() < 1e-12, "{ax:?}");
    }

    #[test]
    fn samples_lie_on_the_box_spread_out_in_the_unit_frame() {
        let o = catalog_object(21).unwrap();
        let s = surface_points(&o.mesh, 256, 64, 7).unwrap();
        assert_eq!((s.points.len(), s.colours.len(), s.queries.len(), s.query_colours.len()), (256, 256, 64, 64));
        assert!(s.queries.iter().all(|q| !s.points.contains(q)), "an independent sample");
        let full = (0.05f64 * 0.05 + 0.075 * 0.075 + 0.065 * 0.065).sqrt();
        assert!(s.diameter <= full + 1e-9 && s.diameter > 0.9 * full, "{} vs {full}", s.diameter);
        assert!(s.centroid.iter().all(|c| c.abs() < 1e-9), "a centred box: {:?}", s.centroid);
        let half = [0.025, 0.0375, 0.0325].map(|h| h / s.diameter);
        for p in s.points.iter().chain(&s.queries) {
            // On the surface: one coordinate at its extreme, all within the box.
            let on = (0..3).any(|a| ((p[a] as f64).abs() - half[a]).abs() < 1e-5);
            assert!(on && (0..3).all(|a| (p[a] as f64).abs() <= half[a] + 1e-5), "{p:?}");
        }
        // The largest extent (y) is the first principal axis.
        assert!((s.principal_axes[0][1].abs() - 1.0).abs() < 1e-9, "{:?}", s.principal_axes);
        assert!(s.colours.iter().all(|c| (c[0] - 0xe0 as f32 / 255.0).abs() < 1e-5));
        assert_eq!(surface_points(&o.mesh, 256, 64, 7).unwrap().points, s.points, "deterministic");
    }

    #[test]
    fn meshes_without_a_surface_are_refused() {
        let flat = Mesh { vertices: vec![[0.0; 3]; 3], colors: vec![[0; 3]; 3], faces: vec![[0, 1, 2]] };
        assert!(surface_points(&flat, 8, 8, 0).unwrap_err().to_string().contains("no area"));
        let none = Mesh::default();
        assert!(surface_points(&none, 8, 8, 0).unwrap_err().to_string().contains("needs a surface"));
        let mut bad = flat.clone();
        bad.faces[0] = [0, 1, 9];
        assert!(surface_points(&bad, 8, 8, 0).unwrap_err().to_string().contains("vertex 9"));
    }
}
