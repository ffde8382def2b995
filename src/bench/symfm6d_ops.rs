//! SyMFM6D's own ops as bench cases: attentive pooling at two of RandLA-Net's
//! encoder scales (64 channels x 3072 points and 256 x 192, K = 16
//! neighbours) and the symmetry-aware keypoint loss at N = 4096 points, M = 8
//! keypoints, S = 16 slots, I = 8 instances, each forward and backward.

use super::{Case, single};
use crate::Result;
use crate::graph::Graph;
use crate::ops::attentive_pool::AttentivePoolBackward;
use crate::ops::symmetric_kp_loss::{SymmetricKpLoss, SymmetricKpLossBackward, clear_problem};
use crate::ops::testdata::normal;
use crate::tensor::{DType, Tensor};
use std::sync::Arc;

pub fn cases() -> Result<Vec<Case>> {
    let mut v = Vec::new();
    for (k, [b, c, n, nb]) in [[1usize, 64, 3072, 16], [1, 256, 192, 16]].into_iter().enumerate() {
        let shape = [b, c, n, nb];
        let seed = 2400 + 10 * k as u64;
        let feed = vec![("f".to_string(), normal(shape, seed)), ("s".to_string(), normal(shape, seed + 1))];
        let fwd = feed.clone();
        v.push(single(
            &format!("attentive_pool {b}x{c}x{n}x{nb}"),
            |g| {
                let f = g.input("f", DType::F32, shape)?;
                let s = g.input("s", DType::F32, shape)?;
                Ok((fwd, g.attentive_pool(f, s)?))
            },
            false,
        )?);
        if k == 0 {
            // The graph ops the kernel replaces, for comparison.
            let composed = feed.clone();
            v.push(single(
                &format!("attentive_pool {b}x{c}x{n}x{nb} as softmax, mul, sum"),
                |g| {
                    let f = g.input("f", DType::F32, shape)?;
                    let s = g.input("s", DType::F32, shape)?;
                    let w = g.softmax(s, 3)?;
                    let wf = g.mul(w, f)?;
                    Ok((composed, g.sum(wf, 3, true)?))
                },
                false,
            )?);
        }
        // Two outputs: a case of its own rather than `single`.
        let mut g = Graph::new();
        let f = g.input("f", DType::F32, shape)?;
        let s = g.input("s", DType::F32, shape)?;
        let dy = g.input("dy", DType::F32, [b, c, n, 1])?;
        let d = g.apply(Arc::new(AttentivePoolBackward), &[f, s, dy])?;
        g.output("d_features", d[0])?;
        g.output("d_scores", d[1])?;
        let mut inputs = feed;
        inputs.push(("dy".to_string(), normal([b, c, n, 1], seed + 2)));
        v.push(Case {
            name: format!("attentive_pool_backward {b}x{c}x{n}x{nb}"),
            graph: g,
            inputs,
            compute_bound: false,
            model: false,
        });
    }
    let (n, m, s, i) = (4096usize, 8usize, 16usize, 8usize);
    let sym: Vec<u32> = vec![16, 1, 16, 4, 2, 16, 8, 1];
    let problem = clear_problem(n, m, s, &sym, 2450);
    let names = ["pred", "targets", "instance", "symmetries"];
    let fed = |extra: Vec<(String, Tensor)>| -> Vec<(String, Tensor)> {
        names.iter().map(|k| k.to_string()).zip(problem.iter().cloned()).chain(extra).collect()
    };
    let problem_inputs = |g: &mut Graph| -> Result<Vec<crate::ValueId>> {
        Ok(vec![
            g.input("pred", DType::F32, [n, m, 3])?,
            g.input("targets", DType::F32, [n, s, m, 3])?,
            g.input("instance", DType::U32, [n])?,
            g.input("symmetries", DType::U32, [i])?,
        ])
    };
    let label = format!("N={n} M={m} S={s} I={i}");
    let fwd_inputs = fed(Vec::new());
    v.push(single(
        &format!("symmetric_kp_loss {label}"),
        |g| {
            let ins = problem_inputs(g)?;
            Ok((fwd_inputs, g.symmetric_kp_loss(ins[0], ins[1], ins[2], ins[3])?.0))
        },
        false,
    )?);
    let refs: Vec<&Tensor> = problem.iter().collect();
    let choice = crate::ops::Op::cpu(&SymmetricKpLoss, &refs)?.remove(1);
    let back_inputs = fed(vec![("choice".to_string(), choice), ("dloss".to_string(), normal([i], 2459))]);
    v.push(single(
        &format!("symmetric_kp_loss_backward {label}"),
        |g| {
            let mut ins = problem_inputs(g)?;
            ins.push(g.input("choice", DType::U32, [i])?);
            ins.push(g.input("dloss", DType::F32, [i])?);
            Ok((back_inputs, g.apply1(Arc::new(SymmetricKpLossBackward), &ins)?))
        },
        false,
    )?);
    Ok(v)
}
