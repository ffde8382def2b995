//! The symmetry objective as an engine graph, and its optimisation.
//!
//! For B candidates at once (an initial axis and a rotation angle each), with
//! the axis a parameter `symmetry.axis` [B, 3]:
//!
//! ```text
//! a  = axis / |axis|                              normalised inside the graph
//! R  = cos t I + sin t [a]x + (1 - cos t) a a^T    Rodrigues, [a]x = reshape(a E) for a constant E [3, 9]
//! Q  = P R^T                                       the query points P [Nq, 3] turned about a, per candidate
//!                                                  (a sample independent of the targets: `sampling.rs`)
//! j  = knn(Q, T, k)                                k nearest targets T [Nt, 3] of every turned point (no gradient)
//! c  = |Q - T[j]| + lambda |col(P) - col(T[j])|    geometry plus colour, [B, Nq, k]
//! add_s[b] = mean over points of min over the k of c          loss = sum over b of add_s[b]
//! ```
//!
//! The points are in the frame of `sampling.rs` (centroid at the origin, unit
//! diameter), so the axis passes through the centroid and lambda is in
//! diameters per unit of RGB distance. Candidates do not interact: the loss
//! is a sum, each axis gets only its own term's gradient, and Adam's update
//! is elementwise, so B searches run as one graph, one run per step.
//!
//! Why min over k geometric neighbours of distance plus lambda colour: the
//! engine's kNN is geometric (3-D), and the nearest point alone ignores the
//! texture (a labelled can turned about its axis is a perfect geometric
//! fit). Among the k = 8 nearest, a turned point finds a neighbour of its
//! own colour if one lies within a few point spacings; if none does (a logo
//! turned onto plain label) it pays lambda times the colour difference. The
//! geometric part keeps the gradient (the chosen neighbour's distance), the
//! colour part decides which neighbour is chosen and lifts the ADD-S of
//! rotations that break the texture. A 6-D kNN on (xyz, lambda rgb) would
//! let colour pull points across the object; the k-limited minimum keeps the
//! match local.

use super::sampling::SurfacePoints;
use crate::Result;
use crate::graph::{AnyExecutor, Executor, Graph, Plan};
use crate::tensor::{DType, Tensor};
use crate::train::{LrSchedule, Optimizer};
use std::sync::Arc;

pub const AXIS_PARAM: &str = "symmetry.axis";
pub const ADD_S_OUTPUT: &str = "add_s";

/// Keeps sqrt differentiable where a turned point lands on a target (unit: diameters).
const DIST_EPS2: f64 = 1e-10;

/// What one optimisation needs besides the points.
#[derive(Clone, Debug, PartialEq)]
pub struct Objective {
    /// Points matched against (the first `targets` of the spread surface points).
    pub targets: usize,
    /// Points turned (the first `queries` of the independent query sample).
    pub queries: usize,
    /// Geometric neighbours the colour-aware minimum runs over.
    pub neighbours: usize,
    /// lambda: diameters per unit of RGB distance (RGB in [0, 1]).
    pub colour_weight: f32,
}

/// The objective graph for one rotation angle per candidate (radians), with the
/// optimizer's Adam step appended when `train` is set.
pub fn objective_graph(pts: &SurfacePoints, obj: &Objective, angles: &[f64], train: bool) -> Result<Graph> {
    let b = angles.len();
    let nt = obj.targets.min(pts.points.len());
    let (nq, k) = (obj.queries.min(pts.queries.len()), obj.neighbours);
    if b == 0 || nt == 0 || nq == 0 || pts.colours.len() < nt || pts.query_colours.len() < nq {
        return Err(crate::Error::Shape(format!(
            "symmetry objective: needs candidates, targets and queries with colours, got {b} angles, {nt} targets \
                ({} colours), {nq} queries ({} colours)",
            pts.colours.len(),
            pts.query_colours.len()
        )));
    }
    let mut g = Graph::new();
    let flat = |v: &[[f32; 3]]| v.iter().flatten().copied().collect::<Vec<f32>>();
    let targets = g.constant("symmetry.targets", Tensor::from_f32([nt, 3], flat(&pts.points[..nt]))?)?;
    let target_colours = g.constant("symmetry.target_colours", Tensor::from_f32([nt, 3], flat(&pts.colours[..nt]))?)?;
    let queries = g.constant("symmetry.queries", Tensor::from_f32([1, nq, 3], flat(&pts.queries[..nq]))?)?;
    let query_colours =
        g.constant("symmetry.query_colours", Tensor::from_f32([1, nq, 1, 3], flat(&pts.query_colours[..nq]))?)?;
    let cos =
        g.constant("symmetry.cos", Tensor::from_f32([b, 1, 1], angles.iter().map(|t| t.cos() as f32).collect())?)?;
    let sin =
        g.constant("symmetry.sin", Tensor::from_f32([b, 1, 1], angles.iter().map(|t| t.sin() as f32).collect())?)?;
    let versine = g.constant(
        "symmetry.versine",
        Tensor::from_f32([b, 1, 1], angles.iter().map(|t| (1.0 - t.cos()) as f32).collect())?,
    )?;
    // [a]x = [[0, -z, y], [z, 0, -x], [-y, x, 0]] row-major: E maps (x, y, z) to those nine entries.
    let mut e = vec![0.0f32; 27];
    for (entry, axis, sign) in [(1, 2, -1.0), (2, 1, 1.0), (3, 2, 1.0), (5, 0, -1.0), (6, 1, -1.0), (7, 0, 1.0)] {
        e[axis * 9 + entry] = sign;
    }
    let skew = g.constant("symmetry.skew", Tensor::from_f32([3, 9], e)?)?;
    let eye = g.constant("symmetry.identity", Tensor::from_f32([3, 3], vec![1., 0., 0., 0., 1., 0., 0., 0., 1.])?)?;

    let axis = g.parameter(AXIS_PARAM, DType::F32, [b, 3])?;
    let sq = g.mul(axis, axis)?;
    let n2 = g.sum(sq, -1, true)?;
    let len = g.sqrt(n2)?;
    let a = g.div(axis, len)?;
    let k_flat = g.matmul(a, skew)?;
    let kx = g.reshape(k_flat, &[b as i64, 3, 3])?;
    let col = g.reshape(a, &[b as i64, 3, 1])?;
    let row = g.reshape(a, &[b as i64, 1, 3])?;
    let outer = g.matmul(col, row)?;
    let r = {
        let t0 = g.mul(eye, cos)?;
        let t1 = g.mul(kx, sin)?;
        let t2 = g.mul(outer, versine)?;
        let s = g.add(t0, t1)?;
        g.add(s, t2)?
    };
    let q = g.matmul_t(queries, r, false, true)?;
    let q_flat = g.reshape(q, &[1, (b * nq) as i64, 3])?;
    let cloud = g.reshape(targets, &[1, nt as i64, 3])?;
    let (idx, _) = g.knn(q_flat, cloud, None, k)?;
    // The matched targets and their colours are data: the gradient moves the turned points only.
    let near = g.gather(targets, idx, 0)?;
    let near = g.stop_gradient(near)?;
    let near = g.reshape(near, &[b as i64, nq as i64, k as i64, 3])?;
    let q4 = g.reshape(q, &[b as i64, nq as i64, 1, 3])?;
    let diff = g.sub(near, q4)?;
    let d2 = g.mul(diff, diff)?;
    let d2 = g.sum(d2, -1, false)?;
    let eps = g.scalar(DIST_EPS2)?;
    let d2 = g.add(d2, eps)?;
    let dist = g.sqrt(d2)?;
    let near_c = g.gather(target_colours, idx, 0)?;
    let near_c = g.stop_gradient(near_c)?;
    let near_c = g.reshape(near_c, &[b as i64, nq as i64, k as i64, 3])?;
    let dc = g.sub(near_c, query_colours)?;
    let dc2 = g.mul(dc, dc)?;
    let dc2 = g.sum(dc2, -1, false)?;
    let dcol = g.sqrt(dc2)?;
    let lambda = g.scalar(obj.colour_weight as f64)?;
    let dcol = g.mul(dcol, lambda)?;
    let cost = g.add(dist, dcol)?;
    let best = g.reduce_min(cost, -1, false)?;
    let add_s = g.mean(best, -1, false)?;
    g.output(ADD_S_OUTPUT, add_s)?;
    if train {
        let loss = g.sum(add_s, 0, false)?;
        Optimizer::adam().minimize(&mut g, loss, &[axis])?;
    }
    Ok(g)
}

/// Adam on every candidate's axis for `steps` steps, the learning rate
/// annealed by a cosine from `lr` to lr / 20; then the axes (unit) and their
/// final ADD-S (diameters), evaluated after the last step.
pub fn optimise_axes(
    pts: &SurfacePoints,
    obj: &Objective,
    start: &[[f64; 3]],
    angles: &[f64],
    steps: usize,
    lr: f32,
    device: Option<&Arc<crate::Device>>,
) -> Result<(Vec<[f64; 3]>, Vec<f64>)> {
    let b = angles.len();
    let init: Vec<f32> = start.iter().flat_map(|a| a.map(|x| x as f32)).collect();
    let init = Tensor::from_f32([b, 3], init)?;
    let mut ex = AnyExecutor::new(device, &Plan::new(&objective_graph(pts, obj, angles, true)?)?)?;
    ex.set_parameter(AXIS_PARAM, &init)?;
    let schedule = LrSchedule::Cosine { from: lr, to: lr / 20.0, total_steps: steps };
    for step in 0..steps {
        let lr = Tensor::from_f32([1], vec![schedule.at(0, step)])?;
        ex.run(&[(crate::train::optimizer::LR_INPUT, &lr)])?;
    }
    let axes = ex.read_value(AXIS_PARAM)?;
    let mut eval = AnyExecutor::new(device, &Plan::new(&objective_graph(pts, obj, angles, false)?)?)?;
    eval.set_parameter(AXIS_PARAM, &axes)?;
    let out = eval.run(&[])?;
    let add_s = out.get(ADD_S_OUTPUT)?.as_f32()?.iter().map(|&x| x as f64).collect();
    let axes = axes
        .as_f32()?
        .chunks(3)
        .map(|a| {
            let a = [a[0] as f64, a[1] as f64, a[2] as f64];
            let n = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
            a.map(|x| x / n)
        })
        .collect();
    Ok((axes, add_s))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::symmetry_search::sampling::surface_points;
    use crate::data::ycb_objects::catalog_object;
    use crate::graph::CpuExecutor;
    use std::f64::consts::PI;

    fn clamp_points(targets: usize, queries: usize) -> SurfacePoints {
        surface_points(&catalog_object(19).unwrap().mesh, targets, queries, 3).unwrap()
    }

    fn axis_tensor(a: [f64; 3]) -> Tensor {
        Tensor::from_f32([1, 3], a.map(|x| x as f32).to_vec()).unwrap()
    }

    /// The objective's add_s and its gradient for one candidate at `axis`.
    fn value_and_grad(pts: &SurfacePoints, obj: &Objective, axis: [f64; 3], angle: f64) -> (f64, [f64; 3]) {
        let mut g = objective_graph(pts, obj, &[angle], false).unwrap();
        let add_s = g.outputs()[0].1;
        let loss = g.sum(add_s, 0, false).unwrap();
        let p = g.find(AXIS_PARAM).unwrap();
        let d = g.grad(loss, &[p]).unwrap()[0];
        g.output("grad", d).unwrap();
        let mut ex = CpuExecutor::new(&Plan::new(&g).unwrap());
        ex.set_parameter(AXIS_PARAM, &axis_tensor(axis)).unwrap();
        let out = ex.run(&[]).unwrap();
        let v = out.get(ADD_S_OUTPUT).unwrap().as_f32().unwrap()[0] as f64;
        let gr = out.get("grad").unwrap().as_f32().unwrap();
        (v, [gr[0] as f64, gr[1] as f64, gr[2] as f64])
    }

    #[test]
    fn the_gradient_through_rodrigues_matches_finite_differences() {
        let pts = clamp_points(256, 48);
        let obj = Objective { targets: 256, queries: 48, neighbours: 8, colour_weight: 1.0 };
        let axis = [0.15, -0.1, 1.0];
        let (v, grad) = value_and_grad(&pts, &obj, axis, PI);
        assert!(v > 0.01, "off the symmetry axis the turned clamp does not fit: {v}");
        let h = 1e-3;
        for k in 0..3 {
            let (mut lo, mut hi) = (axis, axis);
            lo[k] -= h;
            hi[k] += h;
            let fd = (value_and_grad(&pts, &obj, hi, PI).0 - value_and_grad(&pts, &obj, lo, PI).0) / (2.0 * h);
            assert!(
                (fd - grad[k]).abs() <= 0.05 * grad.iter().map(|g| g.abs()).fold(0.0, f64::max),
                "{k}: {fd} vs {grad:?}"
            );
        }
        // The length of the axis does not matter (it is normalised in the graph): no gradient along it.
        let along: f64 = (0..3).map(|k| grad[k] * axis[k]).sum();
        assert!(along.abs() < 1e-3 * grad.iter().map(|g| g.abs()).sum::<f64>(), "{along}");
    }

    #[test]
    fn adam_brings_tilted_axes_back_to_the_clamps_half_turn() {
        // The search's two stages (SearchOptions::default()) from 10 degrees off the axis, towards x and y.
        let pts = clamp_points(4096, 256);
        let (s, c) = 10f64.to_radians().sin_cos();
        let start = [[s, 0.0, c], [0.0, s, c], [0.0, 0.0, 1.0]];
        let angles = [PI, PI, 0.0];
        let coarse = Objective { targets: 512, queries: 64, neighbours: 8, colour_weight: 1.0 };
        let (axes, _) = optimise_axes(&pts, &coarse, &start, &angles, 25, 0.03, None).unwrap();
        let fine = Objective { targets: 4096, queries: 256, ..coarse };
        let (axes, add_s) = optimise_axes(&pts, &fine, &axes, &angles, 15, 0.01, None).unwrap();
        for a in &axes[..2] {
            let err = super::super::axis_angle_deg(*a, [0.0, 0.0, 1.0]);
            assert!(err < 1.0, "ends {err} degrees off z: {a:?}");
        }
        assert!((add_s[0] - add_s[2]).abs() < 0.002, "the half turn fits as well as no turn: {add_s:?}");
        assert_eq!(axes[2], [0.0, 0.0, 1.0], "angle 0 gets no gradient: the floor's axis stays");
    }

    #[test]
    fn a_quarter_turn_about_z_moves_a_point_as_rodrigues_says() {
        // One target at (0, 1, 0) and one query at (1, 0, 0): a quarter turn about z puts the query on it.
        let pts = SurfacePoints {
            points: vec![[0.0, 1.0, 0.0], [0.0, -1.0, 0.0]],
            colours: vec![[0.0; 3]; 2],
            queries: vec![[1.0, 0.0, 0.0]],
            query_colours: vec![[0.0; 3]],
            centroid: [0.0; 3],
            diameter: 1.0,
            principal_axes: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            variances: [1.0; 3],
        };
        let obj = Objective { targets: 2, queries: 1, neighbours: 1, colour_weight: 0.0 };
        let g = objective_graph(&pts, &obj, &[PI / 2.0, -PI / 2.0, 0.0], false).unwrap();
        let mut ex = CpuExecutor::new(&Plan::new(&g).unwrap());
        ex.set_parameter(AXIS_PARAM, &Tensor::from_f32([3, 3], vec![0., 0., 2., 0., 0., 2., 0., 0., 2.]).unwrap())
            .unwrap();
        let out = ex.run(&[]).unwrap();
        let d = out.get(ADD_S_OUTPUT).unwrap().as_f32().unwrap().to_vec();
        assert!(d[0] < 1e-4 && d[1] < 1e-4, "{d:?}");
        assert!((d[2] - 2f32.sqrt()).abs() < 1e-5, "unturned, (1, 0, 0) is sqrt 2 from both: {d:?}");
    }
}
