//! The search itself: initial axes, the coarse and fine stages, the
//! decision per axis and the closure into a group (the module notes of
//! `symmetry_search.rs` pin what each step decides).

use super::group::{self, Mat3, axis_angle_deg};
use super::objective::{Objective, optimise_axes};
use super::sampling::{SurfacePoints, surface_points};
use super::{Candidate, Estimated, Fit, FoundAxis, GENERIC_TURN, MAX_GROUP, ORDERS, Order, SearchOptions, Stage};
use crate::data::mesh::Mesh;
use crate::ops::neighbors::MAX_SEARCH_VISITS;
use crate::{Device, Error, Result};
use std::f64::consts::TAU;
use std::sync::Arc;

/// Principal variances closer than this ratio make their axes ill-defined
/// (a square cross-section, a body of revolution): their bisectors join the
/// initial axes.
const NEAR_EQUAL_VARIANCE: f64 = 1.25;

/// The initial axes: principal, coordinate, bisectors of principal pairs of
/// near-equal variance, then the caller's, each kept unless within 1 degree
/// of an earlier one.
fn initial_axes(pts: &SurfacePoints, extra: &[[f64; 3]]) -> Vec<[f64; 3]> {
    let (p, var) = (pts.principal_axes, pts.variances);
    let mut all: Vec<[f64; 3]> = p.to_vec();
    all.extend([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
    for (i, j) in [(0, 1), (0, 2), (1, 2)] {
        if var[i] > NEAR_EQUAL_VARIANCE * var[j] {
            continue;
        }
        for s in [1.0, -1.0] {
            all.push(group::unit([0, 1, 2].map(|k| p[i][k] + s * p[j][k])));
        }
    }
    all.extend(extra.iter().map(|&a| group::unit(a)));
    let mut out: Vec<[f64; 3]> = Vec::new();
    for a in all {
        let a = group::canonical(a);
        if out.iter().all(|b| axis_angle_deg(a, *b) > 1.0) {
            out.push(a);
        }
    }
    out
}

fn turn(order: u32) -> f64 {
    if order == 0 { TAU * GENERIC_TURN } else { TAU / order as f64 }
}

/// One stage over `start` (axes) x `angles`, with the unturned floor as one
/// more candidate: (axes, ADD-S, floor), ADD-S and floor in diameters.
fn stage(
    pts: &SurfacePoints,
    opts: &SearchOptions,
    st: &Stage,
    start: &[[f64; 3]],
    angles: &[f64],
    device: Option<&Arc<Device>>,
) -> Result<(Vec<[f64; 3]>, Vec<f64>, f64)> {
    let obj = Objective {
        targets: st.targets,
        queries: st.queries,
        neighbours: opts.neighbours,
        colour_weight: opts.colour_weight,
    };
    // Angle 0 turns nothing, so its axis gets no gradient: it measures the floor in the same run.
    let mut from = start.to_vec();
    from.push([0.0, 0.0, 1.0]);
    let mut at = angles.to_vec();
    at.push(0.0);
    let (mut axes, mut add_s) = optimise_axes(pts, &obj, &from, &at, st.steps, st.lr, device)?;
    let floor = add_s.pop().unwrap_or(0.0);
    axes.pop();
    Ok((axes, add_s, floor))
}

pub fn run(mesh: &Mesh, opts: &SearchOptions, device: Option<&Arc<Device>>) -> Result<Estimated> {
    // The worst case of both stages before any work: at most 12 initial axes of our own, every candidate kept,
    // plus the floor.
    let most = (12 + opts.extra_axes.len()) * ORDERS.len() + 1;
    for (what, st) in [("coarse", &opts.coarse), ("fine", &opts.fine)] {
        let pairs = most as u64 * st.queries as u64 * st.targets as u64;
        if pairs > MAX_SEARCH_VISITS {
            return Err(Error::Attr(format!(
                "symmetry search: the {what} stage could compare {} candidates x {} queries x {} targets = {pairs} \
                    pairs, more than the kNN's limit of {MAX_SEARCH_VISITS}; use fewer points or extra axes",
                most, st.queries, st.targets
            )));
        }
    }
    let pts = surface_points(mesh, opts.fine.targets, opts.fine.queries, opts.seed)?;
    let starts = initial_axes(&pts, &opts.extra_axes);
    let (mut start, mut orders) = (Vec::new(), Vec::new());
    for a in &starts {
        for &n in &ORDERS {
            start.push(*a);
            orders.push(n);
        }
    }
    let angles: Vec<f64> = orders.iter().map(|&n| turn(n)).collect();
    let (coarse_axes, coarse_add_s, coarse_floor) = stage(&pts, opts, &opts.coarse, &start, &angles, device)?;
    let coarse_excess: Vec<f64> = coarse_add_s.iter().map(|a| a - coarse_floor).collect();
    let kept: Vec<usize> = (0..start.len()).filter(|&i| coarse_excess[i] < opts.screen).collect();
    let mut fine: Vec<Option<Fit>> = vec![None; start.len()];
    let mut axes = coarse_axes.clone();
    let mut fine_floor = None;
    if !kept.is_empty() {
        let from: Vec<[f64; 3]> = kept.iter().map(|&i| coarse_axes[i]).collect();
        let at: Vec<f64> = kept.iter().map(|&i| angles[i]).collect();
        let (fine_axes, add_s, floor) = stage(&pts, opts, &opts.fine, &from, &at, device)?;
        fine_floor = Some(floor);
        for (k, &i) in kept.iter().enumerate() {
            fine[i] = Some(Fit { order: orders[i], add_s: add_s[k], excess: add_s[k] - floor });
            axes[i] = fine_axes[k];
        }
    }
    let candidates: Vec<Candidate> = (0..start.len())
        .map(|i| Candidate {
            start: start[i],
            order: orders[i],
            axis: group::canonical(axes[i]),
            coarse_excess: coarse_excess[i],
            fine: fine[i],
            passed: fine[i].is_some_and(|f| f.excess < opts.threshold),
        })
        .collect();
    let found = found_axes(&candidates, opts.merge_degrees, pts.centroid);
    let (discrete, continuous, closed) = symmetry_group(&found, opts.merge_degrees, pts.centroid);
    Ok(Estimated {
        discrete,
        continuous,
        axes: found,
        candidates,
        closed,
        coarse_floor,
        fine_floor,
        diameter: pts.diameter,
        centroid: pts.centroid,
        continuous_steps: opts.continuous_steps,
    })
}

/// Passing candidates clustered by axis (best excess first: a candidate
/// joins the first cluster whose first axis is within `merge_degrees`), a
/// cluster's axis the mean of its members' (sign-aligned), its fits the best
/// per angle; each cluster's order decided; discrete axes along a
/// continuous one dropped.
fn found_axes(candidates: &[Candidate], merge_degrees: f64, centroid: [f64; 3]) -> Vec<FoundAxis> {
    let mut passing: Vec<(&Candidate, Fit)> =
        candidates.iter().filter(|c| c.passed).filter_map(|c| c.fine.map(|f| (c, f))).collect();
    passing.sort_by(|a, b| a.1.excess.total_cmp(&b.1.excess));
    // (first axis, sum of aligned member axes, best fit per angle)
    let mut clusters: Vec<([f64; 3], [f64; 3], Vec<Fit>)> = Vec::new();
    for (c, fit) in passing {
        match clusters.iter_mut().find(|(a, _, _)| axis_angle_deg(*a, c.axis) < merge_degrees) {
            Some((first, sum, fits)) => {
                let s = if group::dot(*first, c.axis) < 0.0 { -1.0 } else { 1.0 };
                *sum = [0, 1, 2].map(|k| sum[k] + s * c.axis[k]);
                if !fits.iter().any(|f| f.order == fit.order) {
                    fits.push(fit);
                }
            }
            None => clusters.push((c.axis, c.axis, vec![fit])),
        }
    }
    let mut out: Vec<FoundAxis> = Vec::new();
    for (_, sum, mut fits) in clusters {
        let axis = group::canonical(group::unit(sum));
        fits.sort_by_key(|f| if f.order == 0 { u32::MAX } else { f.order });
        let has = |n: u32| fits.iter().any(|f| f.order == n);
        let order = if has(0) && has(5) && has(7) && has(8) {
            Order::Continuous
        } else {
            match (2..=8u32).rev().find(|&n| (2..=n).filter(|d| n % d == 0).all(has)) {
                Some(n) => Order::Discrete(n),
                None => continue,
            }
        };
        out.push(FoundAxis { axis, offset: centroid, order, fits });
    }
    let cont: Vec<[f64; 3]> = out.iter().filter(|a| a.order == Order::Continuous).map(|a| a.axis).collect();
    out.retain(|a| a.order == Order::Continuous || cont.iter().all(|c| axis_angle_deg(*c, a.axis) >= merge_degrees));
    // About one continuous axis, half turns about every perpendicular axis are one coset (a plain cylinder is
    // found flipped about each initial axis in that plane): keep the best of each class.
    if let [c] = cont.as_slice() {
        let same = group::same_coset(*c, merge_degrees.to_radians());
        let mut kept: Vec<Mat3> = Vec::new();
        out.retain(|a| match a.order {
            Order::Continuous => true,
            Order::Discrete(n) => {
                let g = group::rodrigues(a.axis, TAU / n as f64);
                let new = kept.iter().all(|k| !same(k, &g));
                if new {
                    kept.push(g);
                }
                new
            }
        });
    }
    out
}

/// (discrete 4x4s, continuous (axis, offset), closed) of the found axes, as the module notes pin.
fn symmetry_group(
    found: &[FoundAxis],
    merge_degrees: f64,
    centroid: [f64; 3],
) -> (Vec<[f64; 16]>, Vec<([f64; 3], [f64; 3])>, bool) {
    let tol = merge_degrees.to_radians();
    let cont: Vec<[f64; 3]> = found.iter().filter(|a| a.order == Order::Continuous).map(|a| a.axis).collect();
    let continuous = cont.iter().map(|&a| (a, centroid)).collect();
    let gens: Vec<Mat3> = found
        .iter()
        .filter_map(|a| match a.order {
            Order::Discrete(n) => Some(group::rodrigues(a.axis, TAU / n as f64)),
            Order::Continuous => None,
        })
        .collect();
    let closed = match cont.as_slice() {
        [] => group::close_group(&gens, &group::within(tol), MAX_GROUP),
        [c] => group::close_group(&gens, &group::same_coset(*c, tol), MAX_GROUP),
        // Two continuous axes (a sphere) generate every rotation: no discrete list represents it.
        _ => None,
    };
    let (elements, is_closed) = match closed {
        Some(g) => (g, true),
        None => {
            let mut powers = vec![group::IDENTITY];
            for a in found {
                if let Order::Discrete(n) = a.order {
                    powers.extend((1..n).map(|k| group::rodrigues(a.axis, TAU * k as f64 / n as f64)));
                }
            }
            (powers, false)
        }
    };
    let discrete = elements[1..].iter().map(|r| group::about_point(r, centroid)).collect();
    (discrete, continuous, is_closed)
}
