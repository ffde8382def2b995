//! The MV6D network (Fig. 4.3, Table B.1) and its loss (eq. 4.1).
//!
//! - `geometric_branch`: PointNet++ with multi-scale grouping: per level,
//!   `fps` picks the centres, `ball_query` + `group_points` gather each
//!   scale's neighbours (relative coordinates and features), a shared MLP
//!   (1x1 convolutions + BN + ReLU) and a max over the neighbours; feature
//!   propagation back to every point by `three_nn` / `three_interpolate`
//!   and MLPs; `branch` channels per point.
//! - `visual_branch`: a CNN over all views at once (views folded into the
//!   batch, sec. 4.7): stride-2 stages of residual blocks (`paper`:
//!   ResNet-34's widths and 3-4-6-3 blocks; `tiny`: 3 stages of one), then a
//!   decoder with skip connections to half resolution; `branch` channels per
//!   pixel. `paper` adds PSPNet's pyramid pooling module on the deepest map
//!   (`pyramid_pooling`); unlike the dissertation's PSPNet the encoder is
//!   not dilated (it reaches 1/16, not 1/8) and starts with a 3x3 stride-2
//!   convolution instead of ResNet's 7x7 and max pool; its ImageNet weights
//!   could not be downloaded here anyway, so it trains from scratch.
//! - `dense_fusion`: each point takes its own view's pixel feature; point
//!   and pixel features (concatenated), point-wise MLPs of each, and a global
//!   feature (MLP + average pooling) broadcast to every point, all
//!   concatenated (paper: 256 + 512 + 1024 = 1792 channels).
//! - `heads`: keypoint offsets (8 x 3), centre offset (3) and semantic
//!   logits, each an MLP (paper 1792-1024-512-128-out). Table B.1 prints the
//!   keypoint and segmentation heads' output sizes swapped; these follow PVN3D.
//! - `loss`: eq. 4.1, 2 L_kp + L_sem + L_ctr with L1 offsets averaged over
//!   object points and a softmax focal loss (gamma 2) over all points.

use super::{Config, FOCAL_GAMMA, KEYPOINTS, LAMBDA_CTR, LAMBDA_KP, LAMBDA_SEM};
use crate::Result;
use crate::graph::{Graph, ValueId};
use crate::nn::Net;
use crate::tensor::DType;
use crate::train::Optimizer;

pub use crate::models::{Built, Purpose};

/// Gradients are clipped to this global norm.
pub const GRAD_CLIP: f32 = 10.0;

/// A point-wise MLP over [1, C, N, K] (1x1 convolutions + BN + ReLU).
pub fn shared_mlp(net: &mut Net, name: &str, mut x: ValueId, widths: &[usize]) -> Result<ValueId> {
    net.scoped(name, |net| {
        for (i, &w) in widths.iter().enumerate() {
            x = net.conv_bn_relu(&i.to_string(), x, w, 1, 1)?;
        }
        Ok(x)
    })
}

/// A ResNet basic block at constant width.
pub fn residual_block(net: &mut Net, name: &str, x: ValueId) -> Result<ValueId> {
    let c = net.channels(x);
    net.scoped(name, |net| {
        let t = net.conv_bn_relu("0", x, c, 3, 1)?;
        let t = net.conv_with("1.conv", t, c, 3, 1, 1, false)?;
        let t = net.bn("1.bn", t)?;
        let t = net.g.add(t, x)?;
        net.g.relu(t)
    })
}

/// PointNet++ MSG (sec. 4.4.1): xyz [B, N, 3], features [B, C, N] -> [B, branch, N].
pub fn geometric_branch(net: &mut Net, cfg: &Config, xyz: ValueId, feats: ValueId) -> Result<ValueId> {
    let d = net.g.shape(xyz).dims().to_vec();
    let (b, n) = (d[0] as i64, d[1]);
    // Level 0 is the input cloud; each set abstraction adds a level.
    let mut levels: Vec<(ValueId, ValueId, usize)> = vec![(xyz, feats, n)];
    for (li, (m, scales, widths)) in cfg.sa.iter().enumerate() {
        let (pxyz, pfeat, _) = *levels.last().expect("level 0 exists");
        let idx = net.g.fps(pxyz, None, *m)?;
        // Each cloud's centres, gathered per batch entry: [B, 3, m, 1].
        let idx = net.g.reshape(idx, &[b, *m as i64, 1])?;
        let xyz_t = net.g.transpose(pxyz, 1, 2)?;
        let centres_t = net.g.group_points(xyz_t, idx)?;
        let centres = net.g.reshape(centres_t, &[b, 3, *m as i64])?;
        let centres = net.g.transpose(centres, 1, 2)?;
        let mut outs = Vec::new();
        for (si, &(radius, k)) in scales.iter().enumerate() {
            let (nbr, _) = net.g.ball_query(centres, pxyz, None, radius, k)?;
            let gx = net.g.group_points(xyz_t, nbr)?;
            let rel = net.g.sub(gx, centres_t)?;
            let inv = net.g.scalar(1.0 / radius as f64)?;
            let rel = net.g.mul(rel, inv)?;
            let gf = net.g.group_points(pfeat, nbr)?;
            let grouped = net.g.concat(&[rel, gf], 1)?;
            let h = shared_mlp(net, &format!("geometric.sa{li}.scale{si}"), grouped, widths)?;
            outs.push(net.g.reduce_max(h, 3, false)?);
        }
        let f = if outs.len() == 1 { outs[0] } else { net.g.concat(&outs, 1)? };
        levels.push((centres, f, *m));
    }
    // Feature propagation, coarsest to finest.
    let mut f = levels.last().expect("at least one level").1;
    for li in (0..levels.len() - 1).rev() {
        let (dense_xyz, skip, dn) = levels[li];
        let (sparse_xyz, _, _) = levels[li + 1];
        let (idx, d2) = net.g.three_nn(dense_xyz, sparse_xyz, None)?;
        let wts = net.g.three_interpolate_weights(d2)?;
        let up = net.g.three_interpolate(f, idx, wts)?;
        let cat = net.g.concat(&[up, skip], 1)?;
        let c = net.g.shape(cat).dims()[1];
        let cat = net.g.reshape(cat, &[b, c as i64, dn as i64, 1])?;
        let widths = &cfg.fp[(levels.len() - 2 - li).min(cfg.fp.len() - 1)];
        let mut h = shared_mlp(net, &format!("geometric.fp{li}"), cat, widths)?;
        if li == 0 {
            h = net.conv_bn_relu("geometric.out", h, cfg.branch, 1, 1)?;
        }
        let c = net.g.shape(h).dims()[1];
        f = net.g.reshape(h, &[b, c as i64, dn as i64])?;
    }
    Ok(f)
}

/// PSPNet's pyramid pooling module (Zhao et al. 2017) as PVN3D's PSPModule
/// has it: per bin count b, adaptive average pooling to b x b and a 1x1
/// convolution (C -> C, no bias, no norm), bilinear upsampling back to the
/// map's size; the input and every bin concatenated, then a 1x1 convolution
/// to `out` with ReLU (the bottleneck).
pub fn pyramid_pooling(net: &mut Net, x: ValueId, bins: &[usize], out: usize) -> Result<ValueId> {
    use crate::ops::resample::Target;
    let d = net.g.shape(x).dims().to_vec();
    let (c, h, w) = (d[1], d[2], d[3]);
    let mut parts = vec![x];
    for &b in bins {
        let pooled = net.g.adaptive_avg_pool2d(x, b, b)?;
        let stage = net.conv_with(&format!("visual.pyramid.bin{b}"), pooled, c, 1, 1, 1, false)?;
        parts.push(net.g.upsample_bilinear2d(stage, Target::Size([h, w]), false)?);
    }
    let cat = net.g.concat(&parts, 1)?;
    let y = net.conv("visual.pyramid.bottleneck", cat, out, 1, 1, 1)?;
    net.g.relu(y)
}

/// The CNN shared over the views: images [V, 3, H, W] -> [V, branch, H/2, W/2].
pub fn visual_branch(net: &mut Net, cfg: &Config, images: ValueId) -> Result<ValueId> {
    let mut skips = Vec::new();
    let mut x = images;
    for (i, &c) in cfg.cnn.iter().enumerate() {
        x = net.conv_bn_relu(&format!("visual.stage{i}.down"), x, c, 3, 2)?;
        for b in 0..cfg.cnn_blocks.get(i).copied().unwrap_or(1) {
            // The first block keeps the name it had when every stage had one.
            let name = if b == 0 { format!("visual.stage{i}.res") } else { format!("visual.stage{i}.res{b}") };
            x = residual_block(net, &name, x)?;
        }
        skips.push(x);
    }
    if !cfg.pyramid.is_empty() {
        x = pyramid_pooling(net, x, &cfg.pyramid, cfg.pyramid_out)?;
    }
    for i in (0..cfg.cnn.len() - 1).rev() {
        let c = cfg.cnn[i].max(cfg.branch);
        let up = net.up(&format!("visual.up{i}.deconv"), x, c)?;
        let cat = net.g.concat(&[up, skips[i]], 1)?;
        x = net.conv_bn_relu(&format!("visual.up{i}.fuse"), cat, c, 3, 1)?;
    }
    net.conv_bn_relu("visual.out", x, cfg.branch, 1, 1)
}

/// DenseFusion (Fig. 4.3): geometric [B, C, N], pixel features [B V, C, h, w], each point's pixel [B N] -> [B, D, N,
/// 1].
pub fn dense_fusion(
    net: &mut Net,
    cfg: &Config,
    geometric: ValueId,
    pixels: ValueId,
    pixel_of_point: ValueId,
) -> Result<ValueId> {
    let gd = net.g.shape(geometric).dims().to_vec();
    let (b, n) = (gd[0] as i64, gd[2] as i64);
    let d = net.g.shape(pixels).dims().to_vec();
    let (v, c, hw) = (d[0] as i64, d[1] as i64, (d[2] * d[3]) as i64);
    let p = net.g.reshape(pixels, &[v, c, hw])?;
    let p = net.g.permute(p, &[0, 2, 1])?;
    let p = net.g.reshape(p, &[v * hw, c])?;
    let p = net.g.gather(p, pixel_of_point, 0)?;
    let p = net.g.reshape(p, &[b, n, c])?;
    let p = net.g.permute(p, &[0, 2, 1])?;
    let colour = net.g.reshape(p, &[b, c, n, 1])?;
    let geo = net.g.reshape(geometric, &[b, cfg.branch as i64, n, 1])?;
    let both = net.g.concat(&[geo, colour], 1)?;
    let geo2 = net.conv_bn_relu("fusion.geometric", geo, cfg.fusion_point, 1, 1)?;
    let colour2 = net.conv_bn_relu("fusion.colour", colour, cfg.fusion_point, 1, 1)?;
    let point_wise = net.g.concat(&[geo2, colour2], 1)?;
    let g = net.conv_bn_relu("fusion.global", point_wise, cfg.fusion_global, 1, 1)?;
    let g = net.g.global_avg_pool2d(g)?;
    let g = net.g.expand(g, &crate::tensor::Shape::new(vec![b as usize, cfg.fusion_global, n as usize, 1]))?;
    net.g.concat(&[both, point_wise, g], 1)
}

/// One head: the MLP then a plain 1x1 convolution to `out` channels -> [B N, out].
fn head(net: &mut Net, widths: &[usize], name: &str, x: ValueId, out: usize) -> Result<ValueId> {
    let h = shared_mlp(net, name, x, widths)?;
    let y = net.scoped(name, |net| net.conv("out", h, out, 1, 1, 1))?;
    let d = net.g.shape(y).dims().to_vec();
    let (b, n) = (d[0] as i64, d[2] as i64);
    let y = net.g.reshape(y, &[b, out as i64, n])?;
    let y = net.g.permute(y, &[0, 2, 1])?;
    net.g.reshape(y, &[b * n, out as i64])
}

pub struct Heads {
    /// [B N, KEYPOINTS, 3], [B N, 3], [B N, classes] (batch entry by batch entry).
    pub kp_offsets: ValueId,
    pub ctr_offsets: ValueId,
    pub semantic: ValueId,
}

pub fn heads(net: &mut Net, cfg: &Config, fused: ValueId) -> Result<Heads> {
    heads_with(net, &cfg.head, cfg.classes(), fused)
}

/// The three heads on fused features [B, D, N, 1], each an MLP of `widths` (SyMFM6D: Table B.3's 128-128-128).
pub fn heads_with(net: &mut Net, widths: &[usize], classes: usize, fused: ValueId) -> Result<Heads> {
    let kp = head(net, widths, "head.keypoints", fused, KEYPOINTS * 3)?;
    let n = net.g.shape(kp).dims()[0] as i64;
    let kp_offsets = net.g.reshape(kp, &[n, KEYPOINTS as i64, 3])?;
    let ctr_offsets = head(net, widths, "head.centre", fused, 3)?;
    let semantic = head(net, widths, "head.semantic", fused, classes)?;
    Ok(Heads { kp_offsets, ctr_offsets, semantic })
}

/// Sum of |pred - target| over the last axes, weighted per point, over (sum of weights x rows): PVN3D's of_l1_loss.
pub fn offset_l1(g: &mut Graph, pred: ValueId, target: ValueId, weight: ValueId, rows: usize) -> Result<ValueId> {
    let d = g.sub(pred, target)?;
    let d = g.abs(d)?;
    let n = g.shape(d).dims()[0] as i64;
    let per = g.reshape(d, &[n, -1])?;
    let per = g.sum(per, 1, false)?;
    let per = g.mul(per, weight)?;
    let total = g.sum_all(per)?;
    let w = g.sum_all(weight)?;
    let rows = g.scalar(rows as f64)?;
    let w = g.mul(w, rows)?;
    let eps = g.scalar(1e-3)?;
    let w = g.add(w, eps)?;
    g.div(total, w)
}

/// Eq. 4.1 and its terms.
pub fn loss(
    g: &mut Graph,
    h: &Heads,
    label: ValueId,
    kp_target: ValueId,
    ctr_target: ValueId,
    weight: ValueId,
) -> Result<(ValueId, [ValueId; 3])> {
    let l_kp = offset_l1(g, h.kp_offsets, kp_target, weight, KEYPOINTS)?;
    let l_ctr = offset_l1(g, h.ctr_offsets, ctr_target, weight, 1)?;
    let l_sem = g.softmax_focal_loss(h.semantic, label, FOCAL_GAMMA)?;
    let (a, b, c) = (g.scalar(LAMBDA_KP as f64)?, g.scalar(LAMBDA_SEM as f64)?, g.scalar(LAMBDA_CTR as f64)?);
    let t1 = g.mul(l_kp, a)?;
    let t2 = g.mul(l_sem, b)?;
    let t3 = g.mul(l_ctr, c)?;
    let s = g.add(t1, t2)?;
    let total = g.add(s, t3)?;
    Ok((total, [l_kp, l_sem, l_ctr]))
}

/// The network for `views` views of a scene, for training or inference.
pub fn build(cfg: &Config, views: usize, purpose: Purpose) -> Result<Built> {
    build_batched(cfg, 1, views, purpose)
}

/// The network for a batch of `batch` scenes of `views` views each: inputs
/// stacked scene after scene (`sample::batch_inputs`), batch norm over the
/// whole batch in training, every other layer per scene.
pub fn build_batched(cfg: &Config, batch: usize, views: usize, purpose: Purpose) -> Result<Built> {
    let m = 1usize << cfg.cnn.len();
    if !cfg.width.is_multiple_of(m) || !cfg.height.is_multiple_of(m) || cfg.width == 0 || cfg.height == 0 {
        return Err(crate::Error::Invalid(format!(
            "mv6d {}: the visual branch halves the image {} times, so width and height must be multiples of {m}; got \
                {}x{}",
            cfg.size,
            cfg.cnn.len(),
            cfg.width,
            cfg.height
        )));
    }
    if views == 0 || batch == 0 {
        return Err(crate::Error::Invalid("mv6d: a graph needs at least one view and one scene".into()));
    }
    let mut g = Graph::new();
    let n = cfg.points_per_view * views;
    let xyz = g.input("xyz", DType::F32, [batch, n, 3])?;
    let feats = g.input("feats", DType::F32, [batch, 6, n])?;
    let pixel = g.input("pixel", DType::U32, [batch * n])?;
    let images = g.input("images", DType::F32, [batch * views, 3, cfg.height, cfg.width])?;
    let mut net = Net::new(&mut g, purpose == Purpose::Train);
    let mut stages = vec![(net.g.nodes().len(), "geometric branch")];
    let geometric = geometric_branch(&mut net, cfg, xyz, feats)?;
    stages.push((net.g.nodes().len(), "visual branch"));
    let pixels = visual_branch(&mut net, cfg, images)?;
    stages.push((net.g.nodes().len(), "fusion + heads"));
    let fused = dense_fusion(&mut net, cfg, geometric, pixels, pixel)?;
    let h = heads(&mut net, cfg, fused)?;
    let params = net.parameters();
    let init = net.init(cfg.seed)?;
    drop(net);
    let parameters = params.iter().map(|&p| g.shape(p).numel()).sum();
    match purpose {
        Purpose::Train => {
            let label = g.input("label", DType::U32, [batch * n])?;
            let kp_target = g.input("kp_target", DType::F32, [batch * n, KEYPOINTS, 3])?;
            let ctr_target = g.input("ctr_target", DType::F32, [batch * n, 3])?;
            let weight = g.input("obj_weight", DType::F32, [batch * n])?;
            let (total, [l_kp, l_sem, l_ctr]) = loss(&mut g, &h, label, kp_target, ctr_target, weight)?;
            let total = g.reshape(total, &[])?;
            g.output("l_kp", l_kp)?;
            g.output("l_sem", l_sem)?;
            g.output("l_ctr", l_ctr)?;
            g.output("loss", total)?;
            Optimizer::adam().with_clip_grad_norm(GRAD_CLIP).minimize(&mut g, total, &params)?;
        }
        Purpose::Infer => {
            let class = g.argmax(h.semantic, 1, false)?;
            g.output("kp_offsets", h.kp_offsets)?;
            g.output("ctr_offsets", h.ctr_offsets)?;
            g.output("class", class)?;
        }
    }
    Ok(Built { graph: g, parameters, init, stages })
}
