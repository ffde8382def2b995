//! Symmetries as axes with orders, and an estimate held against a known set
//! (models_info.json's, the catalogue's): per known axis, the estimated axis
//! of the same order nearest to it and the angle between them.

use super::Order;
use super::group::{self, axis_angle_deg};

/// An axis (unit, canonical sign) and its order.
pub type Axis = ([f64; 3], Order);

/// The axes of BOP-style symmetries: each continuous axis, then the axes of
/// the discrete rotations (4x4 row-major) that are not about a continuous
/// one, each with the order 2 pi / (its smallest turn), rounded; rotations
/// whose axes lie within `tol_deg` are one axis.
pub fn symmetry_axes(discrete: &[[f64; 16]], continuous: &[[f64; 3]], tol_deg: f64) -> Vec<Axis> {
    let mut out: Vec<Axis> =
        continuous.iter().map(|&a| (group::canonical(group::unit(a)), Order::Continuous)).collect();
    let mut smallest: Vec<([f64; 3], f64)> = Vec::new();
    for m in discrete {
        let r = group::rotation_part(m);
        let angle = group::angle_of(&r);
        if angle < tol_deg.to_radians() {
            continue;
        }
        let axis = group::axis_of(&r);
        if continuous.iter().any(|&c| axis_angle_deg(c, axis) < tol_deg) {
            continue;
        }
        match smallest.iter_mut().find(|(a, _)| axis_angle_deg(*a, axis) < tol_deg) {
            Some((_, t)) => *t = t.min(angle),
            None => smallest.push((axis, angle)),
        }
    }
    out.extend(smallest.into_iter().map(|(a, t)| (a, Order::Discrete((std::f64::consts::TAU / t).round() as u32))));
    out
}

/// One known axis and its estimated partner.
#[derive(Clone, Debug, PartialEq)]
pub struct AxisMatch {
    pub known: Axis,
    /// The estimated axis of the same order nearest to it, and the angle to it (degrees), if one lies within the
    /// tolerance.
    pub estimated: Option<([f64; 3], f64)>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Comparison {
    pub axes: Vec<AxisMatch>,
    /// Estimated axes that match no known one.
    pub extra: Vec<Axis>,
}

impl Comparison {
    /// Every known axis found with its order, and nothing else.
    pub fn matches(&self) -> bool {
        self.extra.is_empty() && self.axes.iter().all(|a| a.estimated.is_some())
    }
    /// The largest angle between a known axis and its partner (degrees); None with no known axes or when one
    /// has no partner.
    pub fn worst_error_deg(&self) -> Option<f64> {
        if self.axes.is_empty() {
            return None;
        }
        self.axes.iter().map(|a| a.estimated.map(|e| e.1)).try_fold(0.0, |m: f64, e| e.map(|e| m.max(e)))
    }
}

/// Holds `estimated` against `known` (axes within `tol_deg`, equal orders).
/// Half turns about axes perpendicular to a continuous axis both sides share
/// are one family (any of them composes with the continuous turns into all
/// of them), so they match each other at any angle in that plane.
pub fn compare(known: &[Axis], estimated: &[Axis], tol_deg: f64) -> Comparison {
    let shared: Vec<[f64; 3]> = known
        .iter()
        .filter(|(a, o)| {
            *o == Order::Continuous && estimated.iter().any(|(b, p)| p == o && axis_angle_deg(*a, *b) < tol_deg)
        })
        .map(|(a, _)| *a)
        .collect();
    let across = |a: [f64; 3], b: [f64; 3]| {
        shared.iter().any(|&c| (90.0 - axis_angle_deg(a, c)) < tol_deg && (90.0 - axis_angle_deg(b, c)) < tol_deg)
    };
    let mut used = vec![false; estimated.len()];
    let mut axes = Vec::new();
    for &(ka, ko) in known {
        let best = estimated
            .iter()
            .enumerate()
            .filter(|(i, (_, eo))| !used[*i] && *eo == ko)
            .map(|(i, (ea, _))| {
                let flip = ko == Order::Discrete(2) && across(ka, *ea);
                (i, *ea, if flip { 0.0 } else { axis_angle_deg(ka, *ea) })
            })
            .filter(|(_, _, e)| *e < tol_deg)
            .min_by(|a, b| a.2.total_cmp(&b.2));
        if let Some((i, _, _)) = best {
            used[i] = true;
        }
        axes.push(AxisMatch { known: (ka, ko), estimated: best.map(|(_, a, e)| (a, e)) });
    }
    let extra = estimated.iter().zip(&used).filter(|(_, u)| !**u).map(|(a, _)| *a).collect();
    Comparison { axes, extra }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    fn m(axis: [f64; 3], angle: f64) -> [f64; 16] {
        group::about_point(&group::rodrigues(axis, angle), [0.0; 3])
    }

    #[test]
    fn axes_and_orders_of_d4_and_of_a_cylinder() {
        let z = [0.0, 0.0, 1.0];
        let d4 = [m(z, FRAC_PI_2), m(z, PI), m(z, 3.0 * FRAC_PI_2), m([1.0, 0.0, 0.0], PI), m([0.0, 1.0, 0.0], PI)];
        let axes = symmetry_axes(&d4, &[], 2.0);
        assert_eq!(axes.len(), 3);
        assert_eq!(axes[0].1, Order::Discrete(4));
        assert!(axis_angle_deg(axes[0].0, z) < 1e-9);
        // A cylinder written with its flip about x matches one written with the flip about y, not a bare axis.
        let a = symmetry_axes(&[m([1.0, 0.0, 0.0], PI)], &[z], 2.0);
        let b = symmetry_axes(&[m([0.0, 1.0, 0.0], PI), m(z, 0.3)], &[z], 2.0);
        assert_eq!(b.len(), 2, "the turn about the continuous axis adds nothing");
        assert!(compare(&a, &b, 2.0).matches());
        let bare = compare(&symmetry_axes(&[], &[z], 2.0), &a, 2.0);
        assert!(!bare.matches() && bare.extra.len() == 1);
        // An axis 3 degrees off matches at 5 degrees, with its error, and not at 2.
        let tilted = symmetry_axes(&[m([3f64.to_radians().sin(), 0.0, 3f64.to_radians().cos()], PI)], &[], 2.0);
        let c = compare(&symmetry_axes(&[m(z, PI)], &[], 2.0), &tilted, 5.0);
        assert!(c.matches() && (c.worst_error_deg().unwrap() - 3.0).abs() < 1e-9);
        assert!(!compare(&symmetry_axes(&[m(z, PI)], &[], 2.0), &tilted, 2.0).matches());
    }
}
