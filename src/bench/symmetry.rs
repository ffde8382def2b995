//! The symmetry search's training steps as bench cases (`percept bench
//! --filter symmetry`): one Adam step of the objective graph for the
//! candidates of the wood block (src/data/symmetry_search), at the coarse
//! and the fine stage's sizes of `SearchOptions::default()`.

use super::{Case, model_case};
use crate::Result;
use crate::data::symmetry_search::{AXIS_PARAM, Objective, SearchOptions, objective_graph, surface_points};
use crate::data::ycb_objects::catalog_object;
use crate::tensor::Tensor;
use crate::train::optimizer::LR_INPUT;

pub fn cases() -> Result<Vec<Case>> {
    let opts = SearchOptions::default();
    let Some(block) = catalog_object(16) else { return Ok(Vec::new()) };
    let pts = surface_points(&block.mesh, opts.fine.targets, opts.fine.queries, opts.seed)?;
    let mut v = Vec::new();
    // The wood block's search: 5 initial axes x 8 angles (+ the floor) coarse, 24 of them fine.
    for (stage, b) in [(&opts.coarse, 41), (&opts.fine, 24)] {
        let obj = Objective {
            targets: stage.targets,
            queries: stage.queries,
            neighbours: opts.neighbours,
            colour_weight: opts.colour_weight,
        };
        let angles: Vec<f64> = (0..b).map(|i| std::f64::consts::TAU / (2 + i % 7) as f64).collect();
        let graph = objective_graph(&pts, &obj, &angles, true)?;
        let axes = Tensor::from_f32([b, 3], (0..b).flat_map(|i| [0.0, (i % 3) as f32 * 0.1, 1.0]).collect())?;
        let name = format!(
            "symmetry search step: {b} candidates x {} queries, kNN among {} targets, Adam",
            stage.queries, stage.targets
        );
        let lr = Tensor::from_f32([1], vec![stage.lr])?;
        v.push(model_case(&name, graph, vec![(LR_INPUT.to_string(), lr)], vec![(AXIS_PARAM.to_string(), axes)])?);
    }
    Ok(v)
}
