//! Symmetry estimation by gradient descent (dissertation sec. 4.5.6): the
//! rotations that map an object model onto itself, in BOP's models_info.json
//! form, for SyMFM6D's symmetry-aware keypoint loss (eq. 4.5).
//!
//! As the dissertation does it: given the mesh and an initial axis, turn the
//! model about the axis and optimise the axis by minimising the ADD-S
//! between the model and the turned model; several initial axes find several
//! symmetry axes. Here (`objective.rs`) the rotation is Rodrigues' formula
//! built from graph ops, the nearest points come from the engine's `knn`,
//! the distances and their colour term are graph ops, the gradient comes
//! from `Graph::grad` and Adam (`Optimizer::minimize`) takes the steps; all
//! candidates of a stage run as one graph, by the CPU executor (the same
//! bits on every machine) or on a GPU.
//!
//! The candidates: the surface's three principal axes, the coordinate axes,
//! the two bisectors of each pair of principal axes whose variances are
//! within 25% (there the principal axes are arbitrary and the true axes lie
//! anywhere in their plane: a square cross-section, a body of revolution)
//! and the caller's axes; each turned by 2 pi / n for n = 2..=8 and by a
//! generic angle (13/28 of a turn, 12.9 degrees from every rotation of order
//! <= 8). Two stages: 25 Adam steps on 64 points matched against 512, then
//! the candidates that fit go on for 15 steps with 256 points against 4096
//! (`SearchOptions::default()`; about 1-5 s per object on the CPU executor
//! with 2 cores).
//!
//! Decisions, pinned:
//! - The turned points are a sample independent of the points they are
//!   matched against, and every stage also runs the angle 0: its ADD-S is the
//!   sampling floor (what any exact symmetry scores too, in expectation; see
//!   `sampling.rs`). A candidate's *excess* is its ADD-S less the floor, in
//!   diameters; it passes the coarse stage below `screen` (0.02) and the
//!   search below `threshold` (0.004). Measured on the catalogue (test
//!   `survey_of_the_catalogue`, table in notes/symm-readme.md): exact
//!   symmetries score |excess| <= 0.0008, the nearest non-symmetry 0.0100
//!   (the wood block's generic angle, 12.9 degrees from a half turn), then
//!   the scissors' flip 0.0122 and the pitcher 0.015.
//! - Passing axes within `merge_degrees` (5) of each other, as lines, are one
//!   axis, its direction the mean of theirs; it is continuous when the generic
//!   angle and the orders 5, 7 and 8 all pass, else of the largest order n
//!   that passes together with every divisor of n; an axis with no such n is
//!   dropped.
//! - Every axis passes through the area-weighted surface centroid (a
//!   rotation that maps the surface onto itself fixes its centroid), so only
//!   directions are optimised, and a rotation's BOP translation is c - R c.
//! - The discrete rotations are the group the found ones generate (closed
//!   under composition, rotations within `merge_degrees` taken as one: three
//!   half turns give D2's 3, a quarter and a half turn D4's 7), identity
//!   excluded. With one continuous axis its turns are the continuous entry
//!   and the discrete list holds one rotation per coset (a plain cylinder:
//!   one half turn about one horizontal axis), as BOP's toolkit composes
//!   them; `rotations` lists the whole set with the continuous axis
//!   discretised to `continuous_steps` (16, as the loss uses). If the found
//!   rotations generate no group of at most `MAX_GROUP` classes, or there are
//!   two continuous axes, `closed` is false and the discrete list holds the
//!   found rotations' powers only.
//! - Colour matters: points carry the vertex colours (interpolated), and a
//!   match costs `colour_weight` (1) diameters per unit of RGB distance, so a
//!   labelled can is not symmetric about its axis while a plain bowl is
//!   (`objective.rs` says why the minimum runs over 8 geometric neighbours).
//! - Work is bounded: point sets, steps, extra axes and neighbours have
//!   documented limits, and a stage's candidates x queries x targets must
//!   stay within the kNN's `MAX_SEARCH_VISITS`; all checked before any work.

use crate::data::bop::ModelInfo;
use crate::data::mesh::Mesh;
use crate::{Device, Error, Result};
use std::f64::consts::TAU;
use std::sync::Arc;

pub mod command;
mod compare;
mod group;
mod objective;
mod sampling;
mod search;

pub use compare::{Axis, AxisMatch, Comparison, compare, symmetry_axes};
pub use group::{Mat3, axis_angle_deg, rotation_distance};
pub use objective::{ADD_S_OUTPUT, AXIS_PARAM, Objective, objective_graph};
pub use sampling::{SurfacePoints, principal_axes, surface_points};

/// The most rotations a closed group may have (the icosahedral group has 60;
/// a continuous axis of 16 steps with a half turn, 32).
pub const MAX_GROUP: usize = 120;
/// The largest point sets the search takes.
pub const MAX_TARGETS: usize = 16384;
pub const MAX_STEPS: usize = 10_000;
pub const MAX_EXTRA_AXES: usize = 64;
/// The orders tried; 0 stands for the generic angle.
pub const ORDERS: [u32; 8] = [2, 3, 4, 5, 6, 7, 8, 0];
/// The generic angle: 13/28 of a turn, midway between 3/7 and 1/2.
pub const GENERIC_TURN: f64 = 13.0 / 28.0;

/// One stage of the search: how many points, how many Adam steps.
#[derive(Clone, Debug, PartialEq)]
pub struct Stage {
    /// Surface points the turned points are matched against.
    pub targets: usize,
    /// Surface points turned (the first of the spread targets).
    pub queries: usize,
    /// Adam steps, the learning rate cosine-annealed from `lr` to a twentieth.
    pub steps: usize,
    pub lr: f32,
}

/// How the search runs; `Default` is what the CLI and the tests use.
///
/// Two stages: every candidate is optimised on a coarse point set and kept
/// when its ADD-S is below `screen`; the kept ones go on from where they
/// stopped on the fine set and pass below `threshold`. The coarse set is a
/// prefix of the fine one (farthest-point order), so it is spread too.
#[derive(Clone, Debug, PartialEq)]
pub struct SearchOptions {
    pub coarse: Stage,
    pub fine: Stage,
    /// Coarse ADD-S (diameters) below which a candidate goes on to the fine stage.
    pub screen: f64,
    /// Fine ADD-S (diameters) below which a candidate passes.
    pub threshold: f64,
    /// Geometric neighbours of the colour-aware minimum (k).
    pub neighbours: usize,
    /// lambda: diameters per unit of RGB distance (RGB in [0, 1]).
    pub colour_weight: f32,
    /// Axes closer than this are one; rotations closer than this are one.
    pub merge_degrees: f64,
    /// Rotations a continuous axis is discretised to in `rotations`.
    pub continuous_steps: usize,
    /// The Philox stream of the surface samples.
    pub seed: u64,
    /// Initial axes besides the principal, coordinate and bisector ones.
    pub extra_axes: Vec<[f64; 3]>,
}

impl Default for SearchOptions {
    fn default() -> SearchOptions {
        SearchOptions {
            coarse: Stage { targets: 512, queries: 64, steps: 25, lr: 0.03 },
            fine: Stage { targets: 4096, queries: 256, steps: 15, lr: 0.01 },
            screen: 0.02,
            threshold: 0.004,
            neighbours: 8,
            colour_weight: 1.0,
            merge_degrees: 5.0,
            continuous_steps: 16,
            seed: 0,
            extra_axes: Vec::new(),
        }
    }
}

impl Stage {
    fn validate(&self, what: &str, most: usize) -> Result<()> {
        let bad = |m: String| Err(Error::Attr(format!("symmetry search: {what} stage: {m}")));
        if !(16..=most).contains(&self.targets) {
            return bad(format!("targets must be 16..={most}, got {}", self.targets));
        }
        if self.queries < 8 || self.queries > self.targets {
            return bad(format!("queries must be 8..=targets ({}), got {}", self.targets, self.queries));
        }
        if self.steps > MAX_STEPS || !(self.lr.is_finite() && self.lr >= 0.0 && self.lr <= 1.0) {
            return bad(format!("steps must be <= {MAX_STEPS} and lr in [0, 1], got {} and {}", self.steps, self.lr));
        }
        Ok(())
    }
}

impl SearchOptions {
    /// Refuses options outside their documented ranges, before any work.
    pub fn validate(&self) -> Result<()> {
        self.fine.validate("fine", MAX_TARGETS)?;
        self.coarse.validate("coarse", self.fine.targets)?;
        let bad = |m: String| Err(Error::Attr(format!("symmetry search: {m}")));
        if !(1..=crate::ops::neighbors::KMAX).contains(&self.neighbours) {
            return bad(format!("neighbours must be 1..={}, got {}", crate::ops::neighbors::KMAX, self.neighbours));
        }
        if !(self.colour_weight.is_finite() && self.colour_weight >= 0.0) {
            return bad(format!("colour weight must be finite and >= 0, got {}", self.colour_weight));
        }
        if !(self.threshold > 0.0 && self.threshold < 1.0 && self.screen >= self.threshold && self.screen < 1.0) {
            return bad(format!(
                "threshold must be in (0, 1) diameters and screen in [threshold, 1), got {} and {}",
                self.threshold, self.screen
            ));
        }
        if !(self.merge_degrees > 0.0 && self.merge_degrees <= 30.0) {
            return bad(format!("merge angle must be in (0, 30] degrees, got {}", self.merge_degrees));
        }
        if !(2..=360).contains(&self.continuous_steps) {
            return bad(format!("continuous steps must be 2..=360, got {}", self.continuous_steps));
        }
        if self.extra_axes.len() > MAX_EXTRA_AXES {
            return bad(format!("at most {MAX_EXTRA_AXES} extra axes, got {}", self.extra_axes.len()));
        }
        if let Some(a) =
            self.extra_axes.iter().find(|a| !a.iter().all(|x| x.is_finite()) || group::dot(**a, **a) == 0.0)
        {
            return bad(format!("an extra axis must be finite and non-zero, got {a:?}"));
        }
        Ok(())
    }
}

/// What kind of rotational symmetry an axis has.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Order {
    /// Turns by 2 pi / n map the model onto itself.
    Discrete(u32),
    /// Every turn does.
    Continuous,
}

impl std::fmt::Display for Order {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Order::Discrete(n) => write!(f, "order {n}"),
            Order::Continuous => write!(f, "continuous"),
        }
    }
}

/// The fit of one angle about one axis, in diameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fit {
    /// 2..=8 (the turn 2 pi / n), or 0 for the generic angle.
    pub order: u32,
    /// ADD-S between the turned query points and the model's points.
    pub add_s: f64,
    /// `add_s` less the sampling floor (the ADD-S of the unturned queries).
    pub excess: f64,
}

/// One symmetry axis the search found.
#[derive(Clone, Debug, PartialEq)]
pub struct FoundAxis {
    /// Unit direction, largest component positive, in the model frame.
    pub axis: [f64; 3],
    /// A point on the axis (the surface centroid), mesh units.
    pub offset: [f64; 3],
    pub order: Order,
    /// The best fine-stage fit at each passing angle, by order (the generic angle last).
    pub fits: Vec<Fit>,
}

impl FoundAxis {
    /// The largest excess ADD-S over the angles that make up its symmetry (diameters).
    pub fn worst_excess(&self) -> f64 {
        let used = |n: u32| match self.order {
            Order::Continuous => true,
            Order::Discrete(k) => n != 0 && k % n == 0,
        };
        self.fits.iter().filter(|f| used(f.order)).map(|f| f.excess).fold(0.0, f64::max)
    }
}

/// One optimisation: where it started, its angle, where it ended.
#[derive(Clone, Debug, PartialEq)]
pub struct Candidate {
    pub start: [f64; 3],
    /// 2..=8, or 0 for the generic angle.
    pub order: u32,
    /// Where the last stage it ran left the axis (unit, canonical sign).
    pub axis: [f64; 3],
    /// Excess ADD-S (diameters) after the coarse stage.
    pub coarse_excess: f64,
    /// After the fine stage; None when the screen stopped it.
    pub fine: Option<Fit>,
    pub passed: bool,
}

/// The estimate, in BOP's terms (mesh units), with its diagnostics.
#[derive(Clone, Debug, PartialEq)]
pub struct Estimated {
    /// 4x4 row-major rotations about the centroid (translation c - R c), identity excluded.
    pub discrete: Vec<[f64; 16]>,
    /// (axis, offset) of each continuous symmetry.
    pub continuous: Vec<([f64; 3], [f64; 3])>,
    pub axes: Vec<FoundAxis>,
    pub candidates: Vec<Candidate>,
    /// Whether `discrete` is the whole group the found rotations generate.
    pub closed: bool,
    /// The sampling floor (ADD-S of the unturned queries, diameters) of the coarse stage.
    pub coarse_floor: f64,
    /// And of the fine stage; None when no candidate got there.
    pub fine_floor: Option<f64>,
    /// Of the surface samples, mesh units.
    pub diameter: f64,
    pub centroid: [f64; 3],
    pub continuous_steps: usize,
}

impl Estimated {
    pub fn is_symmetric(&self) -> bool {
        !self.discrete.is_empty() || !self.continuous.is_empty()
    }

    /// Every symmetry as BOP's toolkit builds it (`get_symmetry_transformations`):
    /// each continuous axis in `continuous_steps` turns, times the identity and
    /// each discrete rotation; the identity is first.
    pub fn rotations(&self) -> Vec<[f64; 16]> {
        let identity = group::about_point(&group::IDENTITY, [0.0; 3]);
        let mut disc = vec![identity];
        disc.extend(self.discrete.iter().copied());
        let mut cont = vec![identity];
        for (axis, offset) in &self.continuous {
            for i in 1..self.continuous_steps {
                let r = group::rodrigues(*axis, TAU * i as f64 / self.continuous_steps as f64);
                cont.push(group::about_point(&r, *offset));
            }
        }
        cont.iter().flat_map(|c| disc.iter().map(|d| group::compose(c, d))).collect()
    }

    /// The models_info.json entry: `mesh`'s extent and this estimate's symmetries (mesh units, BOP: mm).
    pub fn model_info(&self, mesh: &Mesh) -> ModelInfo {
        let (lo, hi) = mesh.bounds();
        ModelInfo {
            diameter: self.diameter,
            min: lo.map(|x| x as f64),
            size: [0, 1, 2].map(|a| (hi[a] - lo[a]) as f64),
            symmetries_discrete: self.discrete.clone(),
            symmetries_continuous: self.continuous.clone(),
        }
    }
}

/// `estimate_symmetries_on` with the CPU executor (the same bits on every machine).
pub fn estimate_symmetries(mesh: &Mesh, opts: &SearchOptions) -> Result<Estimated> {
    estimate_symmetries_on(mesh, opts, None)
}

/// The search of the module notes, its graphs run on `device` (None: the CPU executor).
pub fn estimate_symmetries_on(mesh: &Mesh, opts: &SearchOptions, device: Option<&Arc<Device>>) -> Result<Estimated> {
    opts.validate()?;
    search::run(mesh, opts, device)
}
