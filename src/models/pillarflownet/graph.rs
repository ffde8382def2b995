//! The PillarFlowNet graph (sec. 3.3-3.4; Fig. 3.3-3.5).
//!
//! - Two pillar feature encoders (one per sweep, own weights): `pillarize`
//!   (T points per pillar, 9 features), linear + BN + ReLU, per-pillar max
//!   scattered into a [C, ny, nx] pseudo-image.
//! - Backbone: both pseudo-images concatenated; block 1 at full resolution,
//!   blocks 2 and 3 start with a stride-2 convolution (3x3 conv + BN + ReLU
//!   throughout). Transposed convolutions bring blocks 2 and 3 up to full
//!   resolution for the flow head (concatenated with block 1) and block 3 to
//!   half resolution for the detection head (concatenated with block 2).
//! - Flow head: 3x3 conv + BN + ReLU, then a 1x1 conv to a 3D vector per
//!   pillar; every point takes its pillar's vector.
//! - Anchor head at half resolution: 1x1 convs to 2 logits (one per anchor
//!   orientation; bias at the focal prior -log(99)) and 2 x 7 residuals.
//!
//! Training loss: focal (eq. 3.4, but both sums divided by the positives'
//! count as in RetinaNet and OpenPCDet: divided by N_neg = 17,600 anchors the
//! hard negatives weighed nothing and a first run fired on every building
//! front, BEV AP 2% after 600 steps) + 2 x (smooth L1 with sin(Δθ), eq. 3.5)
//! for detection, δ-weighted L1 (eq. 3.6) for flow, combined by learnable
//! homoscedastic uncertainties (eq. 3.2) in the multi-task mode; Adam.
//! Inference: sigmoid scores, box decoding, top-k, rotated NMS on the GPU.

use super::{
    Config, FOCAL_ALPHA, FOCAL_GAMMA, LAMBDA_CLS, LAMBDA_REG, MAX_BOXES, Mode, NEG_IOU, POS_IOU, SMOOTH_L1_BETA,
};
use crate::Result;
use crate::graph::{Graph, ValueId};
use crate::nn::Net;
use crate::tensor::{DType, Tensor};
use crate::train::Optimizer;
use crate::train::losses::FocalNorm;

pub const POINTS0: &str = "points0";
pub const POINTS1: &str = "points1";
/// Each first-sweep point's full-resolution pillar cell (u32; out of range: 0xFFFFFFFF).
pub const CELLS0: &str = "cells0";
pub const ANCHORS: &str = "anchors";
pub const GT_BOXES: &str = "gt_boxes";
pub const FLOW_TARGET: &str = "flow_target";
/// δ_k / K per point (0 for padding), so that the weighted sum is eq. 3.6.
pub const FLOW_WEIGHT: &str = "flow_weight";

/// Candidates kept after sorting by score, before NMS.
pub const PRE_NMS: usize = 1000;
/// Detections NMS keeps at most.
pub const MAX_DETECTIONS: usize = 100;
/// Boxes overlapping a kept box by more than this BEV IoU are suppressed.
pub const NMS_IOU: f32 = 0.1;
/// The Philox seed of the pillars' point subsets (fixed: inference is deterministic).
pub const PILLAR_SEED: u64 = 0x5eed;
/// Gradients are clipped to this global norm (OpenPCDet's PointPillars recipe).
pub const GRAD_CLIP: f32 = 10.0;

pub use crate::models::{Built, Purpose};

/// The stages of the speed breakdown.
pub const STAGES: [&str; 6] = ["pillarize", "encoders", "scatter", "backbone", "heads", "decoding + NMS"];

/// The stage of node `node` (an index into graph.nodes()) whose op is `op`.
pub fn stage_of(stages: &[(usize, &'static str)], node: usize, op: &str) -> &'static str {
    match op {
        "pillarize" => "pillarize",
        "pillar_scatter_max" => "scatter",
        _ => stages.iter().rev().find(|(start, _)| *start <= node).map(|(_, s)| *s).unwrap_or("encoders"),
    }
}

struct Heads {
    /// [N, 3] per-point flow.
    flow: Option<ValueId>,
    /// [A] logits and [A, 7] residual codes.
    cls: Option<ValueId>,
    reg: Option<ValueId>,
}

fn up_bn_relu(net: &mut Net, name: &str, x: ValueId, out: usize, k: usize) -> Result<ValueId> {
    net.scoped(name, |net| {
        let t = net.up_by("deconv", x, out, k, false)?;
        let t = net.bn("bn", t)?;
        net.g.relu(t)
    })
}

/// The global-context branch (`Config::global_context`): block 3's features
/// averaged over the whole grid, through two linear layers (ReLU between) to
/// a [1, u, 1, 1] vector that the flow head adds to every pillar before its
/// ReLU. The static world's flow is the ego-motion, one rigid motion for the
/// sweep; the 16-m receptive field of a pillar cannot read it where the
/// scene looks the same in both sweeps (ground rings, facades along the
/// road), the mean over the sweep can.
fn global_context(net: &mut Net, block3: ValueId, u: usize) -> Result<ValueId> {
    net.scoped("flow_context", |net| {
        let c3 = net.channels(block3);
        let m = net.g.global_avg_pool2d(block3)?;
        let m = net.g.reshape(m, &[1, c3 as i64])?;
        let h = net.linear("0", m, u, true)?;
        let h = net.g.relu(h)?;
        let c = net.linear("1", h, u, true)?;
        net.g.reshape(c, &[1, u as i64, 1, 1])
    })
}

fn encoder(net: &mut Net, cfg: &Config, name: &str, points: ValueId) -> Result<ValueId> {
    let (nx, ny) = cfg.dims();
    let (features, pillar) = net.g.pillarize(points, cfg.grid(), cfg.max_points_per_pillar, PILLAR_SEED)?;
    net.pillar_net(name, features, pillar, cfg.channels, nx, ny)
}

fn forward(
    net: &mut Net,
    cfg: &Config,
    points0: ValueId,
    points1: ValueId,
    cells0: ValueId,
    stages: &mut Vec<(usize, &'static str)>,
) -> Result<Heads> {
    let (nx, ny) = cfg.dims();
    let mut mark = |net: &Net, stage: &'static str| stages.push((net.g.nodes().len(), stage));
    mark(net, "encoders");
    let bev0 = encoder(net, cfg, "encoder0", points0)?;
    let bev1 = encoder(net, cfg, "encoder1", points1)?;
    mark(net, "backbone");
    let x = net.g.concat(&[bev0, bev1], 0)?;
    let x = net.g.reshape(x, &[1, 2 * cfg.channels as i64, ny as i64, nx as i64])?;
    let mut outs = Vec::new();
    let mut t = x;
    for (b, &(c, layers)) in cfg.blocks.iter().enumerate() {
        for l in 0..layers.max(1) {
            let stride = if b > 0 && l == 0 { 2 } else { 1 };
            t = net.conv_bn_relu(&format!("backbone.block{b}.{l}"), t, c, 3, stride)?;
        }
        outs.push(t);
    }
    let u = cfg.up_channels;
    let flow = if cfg.mode.flows() {
        let u2 = up_bn_relu(net, "flow_up.1", outs[1], u, 2)?;
        let u3 = up_bn_relu(net, "flow_up.2", outs[2], u, 4)?;
        let f = net.g.concat(&[outs[0], u2, u3], 1)?;
        mark(net, "heads");
        let context = if cfg.global_context { Some(global_context(net, outs[2], u)?) } else { None };
        let f = net.scoped("flow_head.0", |net| {
            let t = net.conv_with("conv", f, u, 3, 1, 1, false)?;
            let t = net.bn("bn", t)?;
            let t = match context {
                Some(c) => net.g.add(t, c)?,
                None => t,
            };
            net.g.relu(t)
        })?;
        let f = net.conv("flow_head.out", f, 3, 1, 1, 1)?;
        // [1, 3, ny, nx] -> [ny * nx, 3] -> each point's pillar row (0 outside the grid).
        let f = net.g.reshape(f, &[3, (ny * nx) as i64])?;
        let f = net.g.transpose(f, 0, 1)?;
        Some(net.g.gather(f, cells0, 0)?)
    } else {
        None
    };
    let (cls, reg) = if cfg.mode.detects() {
        let (hx, hy) = cfg.head_dims();
        let cells = (hx * hy) as i64;
        mark(net, "backbone");
        let u3 = up_bn_relu(net, "det_up.2", outs[2], u, 2)?;
        let d = net.g.concat(&[outs[1], u3], 1)?;
        mark(net, "heads");
        let cls = net.conv("det_head.cls", d, 2, 1, 1, 1)?;
        net.set_bias_init("det_head.cls", -(99.0f32).ln());
        let reg = net.conv("det_head.reg", d, 14, 1, 1, 1)?;
        // cls [1, 2, hy, hx] -> [cells, 2] -> [A]; reg [1, 14, hy, hx] -> [cells, 2, 7] -> [A, 7].
        let cls = net.g.reshape(cls, &[2, cells])?;
        let cls = net.g.transpose(cls, 0, 1)?;
        let cls = net.g.reshape(cls, &[2 * cells])?;
        let reg = net.g.reshape(reg, &[2, 7, cells])?;
        let reg = net.g.permute(reg, &[2, 0, 1])?;
        let reg = net.g.reshape(reg, &[2 * cells, 7])?;
        (Some(cls), Some(reg))
    } else {
        (None, None)
    };
    Ok(Heads { flow, cls, reg })
}

/// Eq. 3.5 summed over positives, divided by their number (at least 1).
fn regression_loss(g: &mut Graph, reg: ValueId, targets: ValueId, labels: ValueId) -> Result<ValueId> {
    let d = g.box_residual_delta(reg, targets)?;
    let s = g.smooth_l1(d, SMOOTH_L1_BETA)?;
    let per = g.sum(s, 1, false)?;
    let per = g.mul(per, labels)?;
    let total = g.sum_all(per)?;
    let n = g.sum_all(labels)?;
    let one = g.scalar(1.0)?;
    let n = g.maximum(n, one)?;
    g.div(total, n)
}

/// Eq. 3.6 with the 1/K and δ_k folded into `weight` [N].
fn flow_loss(g: &mut Graph, flow: ValueId, target: ValueId, weight: ValueId) -> Result<ValueId> {
    let d = g.sub(flow, target)?;
    let d = g.abs(d)?;
    let per = g.sum(d, 1, false)?;
    let per = g.mul(per, weight)?;
    g.sum_all(per)
}

pub fn build(cfg: &Config, purpose: Purpose) -> Result<Built> {
    let mut g = Graph::new();
    let n = cfg.max_points;
    let points0 = g.input(POINTS0, DType::F32, [n, 4])?;
    let points1 = g.input(POINTS1, DType::F32, [n, 4])?;
    let cells0 = g.input(CELLS0, DType::U32, [n])?;
    let anchors = if cfg.mode.detects() { Some(g.constant(ANCHORS, cfg.anchor_tensor()?)?) } else { None };
    let mut net = Net::new(&mut g, purpose == Purpose::Train);
    let mut stages = Vec::new();
    let heads = forward(&mut net, cfg, points0, points1, cells0, &mut stages)?;
    let sigmas = if purpose == Purpose::Train && cfg.mode == Mode::MultiTask {
        Some((net.filled_parameter("loss.sigma_od", &[1], 1.0)?, net.filled_parameter("loss.sigma_sf", &[1], 1.0)?))
    } else {
        None
    };
    let params = net.parameters();
    let init = net.init(cfg.seed)?;
    drop(net);
    let parameters = params.iter().map(|&p| g.shape(p).numel()).sum();
    match purpose {
        Purpose::Train => {
            let mut terms = Vec::new();
            if let (Some(cls), Some(reg), Some(anchors)) = (heads.cls, heads.reg, anchors) {
                let gt = g.input(GT_BOXES, DType::F32, [MAX_BOXES, 7])?;
                let (labels, weights, targets, _) = g.anchor_targets(anchors, gt, POS_IOU, NEG_IOU)?;
                let l_cls = g.focal_loss_with(cls, labels, weights, FOCAL_ALPHA, FOCAL_GAMMA, FocalNorm::Positives)?;
                let l_reg = regression_loss(&mut g, reg, targets, labels)?;
                let positives = g.sum_all(labels)?;
                g.output("l_cls", l_cls)?;
                g.output("l_reg", l_reg)?;
                g.output("positives", positives)?;
                let (a, b) = (g.scalar(LAMBDA_CLS as f64)?, g.scalar(LAMBDA_REG as f64)?);
                let wc = g.mul(l_cls, a)?;
                let wr = g.mul(l_reg, b)?;
                let l_od = g.add(wc, wr)?;
                g.output("l_od", l_od)?;
                terms.push(l_od);
            }
            if let Some(flow) = heads.flow {
                let target = g.input(FLOW_TARGET, DType::F32, [n, 3])?;
                let weight = g.input(FLOW_WEIGHT, DType::F32, [n])?;
                let l_sf = flow_loss(&mut g, flow, target, weight)?;
                g.output("l_sf", l_sf)?;
                terms.push(l_sf);
            }
            let loss = match sigmas {
                Some((s_od, s_sf)) => {
                    g.output("sigma_od", s_od)?;
                    g.output("sigma_sf", s_sf)?;
                    g.uncertainty_weighted(&terms, &[s_od, s_sf])?
                }
                None => g.reshape(terms[0], &[])?,
            };
            g.output("loss", loss)?;
            Optimizer::adam().with_clip_grad_norm(GRAD_CLIP).minimize(&mut g, loss, &params)?;
        }
        Purpose::Infer => {
            if let Some(flow) = heads.flow {
                g.output("flow", flow)?;
            }
            if let (Some(cls), Some(reg), Some(anchors)) = (heads.cls, heads.reg, anchors) {
                stages.push((g.nodes().len(), "decoding + NMS"));
                let scores = g.sigmoid(cls)?;
                let boxes = g.box_decode(anchors, reg)?;
                let order = g.argsort(scores, true)?;
                let k = PRE_NMS.min(cfg.anchors()) as i64;
                let top = g.slice(order, 0, 0, k, 1)?;
                let top_scores = g.gather(scores, top, 0)?;
                let top_boxes = g.gather(boxes, top, 0)?;
                // The BEV box of a 7-vector: x, y, l, w, yaw.
                let cols = g.constant("bev_columns", Tensor::from_u32([5], vec![0, 1, 3, 4, 6])?)?;
                let bev = g.gather(top_boxes, cols, 1)?;
                let (keep, count) = g.nms_rotated(bev, top_scores, NMS_IOU, MAX_DETECTIONS)?;
                g.output("top_boxes", top_boxes)?;
                g.output("top_scores", top_scores)?;
                g.output("keep", keep)?;
                g.output("count", count)?;
            }
        }
    }
    Ok(Built { graph: g, parameters, init, stages })
}
