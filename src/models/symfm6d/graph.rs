//! The SyMFM6D network (Fig. 4.4, Tables B.2-B.4) and its objective (sec. 4.5.7).
//!
//! - Point branch, RandLA-Net (Hu et al. 2020) as FFB6D uses it: a first
//!   fully connected layer to 8 channels, then per level a
//!   `dilated_residual_block` (two `local_feature_aggregation`s of
//!   `local_spatial_encoding` + `attentive_pooling` over the 16 nearest
//!   points) and `random_sampling` to a quarter of the points; back up by
//!   `nearest_interpolation` with skip connections. Random sampling keeps a
//!   prefix of the cloud, which `sample` shuffles: every level is a prefix
//!   of the one before, so the neighbours of a level's kept points are the
//!   first rows of that level's neighbour lists.
//! - Image branch, shared over the views (folded into the batch): two
//!   stride-2 convolutions to 1/4, encoder stages (ResNet layers; `paper`
//!   ends with PSPNet's pyramid pooling), decoder stages (bilinear
//!   upsampling + 3x3 convolution, PSPNet's up blocks) to 1/2.
//! - `point_to_pixel_fusion` (eq. 4.3) and `pixel_to_point_fusion` (eq. 4.4)
//!   after each of the 4 encoder and 3 decoder levels, FFB6D's order: both
//!   take the features before this level's fusion. The XYZ map of every view
//!   is resized to each level's stride (`xyz_resize`: the kernel centres);
//!   each pixel takes its nearest point (K_p = 1, `knn`), each point its 16
//!   nearest pixels over all views (`pixel_knn`).
//! - Final features: each point's own-view pixel feature (c_i) next to its
//!   point feature (c_p), then MV6D's three heads at Table B.3's widths.
//! - `objective`: eq. 4.1's weights with eq. 4.5's symmetry-aware keypoint
//!   loss (`symmetric_kp_loss`), the centre L1 and the focal loss as MV6D.
//!   Without symmetries (every instance given only the identity) it is the
//!   plain per-instance keypoint loss.

use super::{CnnStage, Config, KEYPOINTS};
use crate::Result;
use crate::graph::{Graph, ValueId};
use crate::models::mv6d::graph::{Heads, heads_with, offset_l1, pyramid_pooling, residual_block};
use crate::models::mv6d::{FOCAL_GAMMA, LAMBDA_CTR, LAMBDA_KP, LAMBDA_SEM};
use crate::nn::Net;
use crate::ops::resample::Target;
use crate::tensor::{DType, Shape};
use crate::train::Optimizer;

pub use crate::models::{Built, Purpose};

/// Gradients are clipped to this global norm (as MV6D).
pub const GRAD_CLIP: f32 = 10.0;
/// RandLA-Net's leaky ReLU slope after each residual block.
const LEAKY_SLOPE: f64 = 0.2;
/// Instance slots per scene of a training batch (an instance beyond them is refused by `sample`).
pub const INSTANCES_PER_SCENE: usize = 24;

fn dims(net: &Net, x: ValueId) -> Vec<i64> {
    net.g.shape(x).dims().iter().map(|&d| d as i64).collect()
}

fn leaky_relu(g: &mut Graph, x: ValueId) -> Result<ValueId> {
    let s = g.scalar(LEAKY_SLOPE)?;
    let sx = g.mul(x, s)?;
    g.maximum(x, sx)
}

/// One level of the point cloud: its points and their neighbour lists.
#[derive(Clone, Copy)]
struct Level {
    /// [B, N_l, 3].
    xyz: ValueId,
    /// The 16 nearest points of each point [B, N_l, K] and the relative
    /// position encoding of each pair [B, 10, N_l, K] (none at the coarsest level).
    neighbours: Option<(ValueId, ValueId)>,
    points: usize,
}

/// RandLA-Net's relative point position encoding: for each point i and
/// neighbour k, (|p_i - p_k|, p_i - p_k, p_i, p_k) -> [B, 10, N, K].
fn local_spatial_encoding(g: &mut Graph, xyz_t: ValueId, neighbours: ValueId, d2: ValueId) -> Result<ValueId> {
    let d = g.shape(neighbours).dims().to_vec();
    let (b, n, k) = (d[0], d[1], d[2]);
    let nbr = g.group_points(xyz_t, neighbours)?;
    let centre = g.reshape(xyz_t, &[b as i64, 3, n as i64, 1])?;
    let centre = g.expand(centre, &Shape::new(vec![b, 3, n, k]))?;
    let rel = g.sub(centre, nbr)?;
    let dist = g.reshape(d2, &[b as i64, 1, n as i64, k as i64])?;
    let dist = g.sqrt(dist)?;
    g.concat(&[dist, rel, centre, nbr], 1)
}

/// Attentive pooling: scores by a shared fully connected layer (no bias),
/// softmax over the neighbours, the weighted sum, then a shared MLP to
/// `out`: [B, d, N, K] -> [B, out, N, 1].
fn attentive_pooling(net: &mut Net, name: &str, x: ValueId, out: usize) -> Result<ValueId> {
    let d = net.channels(x);
    net.scoped(name, |net| {
        let scores = net.conv_with("fc", x, d, 1, 1, 1, false)?;
        let pooled = net.g.attentive_pool(x, scores)?;
        net.conv_bn_relu("mlp", pooled, out, 1, 1)
    })
}

/// The neighbours' features [B, C, N, 1] -> [B, C, N, K].
fn neighbour_features(g: &mut Graph, f: ValueId, neighbours: ValueId) -> Result<ValueId> {
    let d = g.shape(f).dims().to_vec();
    let f = g.reshape(f, &[d[0] as i64, d[1] as i64, d[2] as i64])?;
    g.group_points(f, neighbours)
}

/// RandLA-Net's local feature aggregation (its building block): [B, d_out/2, N, 1] -> [B, d_out, N, 1].
fn local_feature_aggregation(net: &mut Net, level: &Level, f: ValueId, d_out: usize) -> Result<ValueId> {
    let (neighbours, encoding) = level.neighbours.expect("aggregation runs on levels with neighbours");
    let f_xyz = net.conv_bn_relu("mlp1", encoding, d_out / 2, 1, 1)?;
    let f_nb = neighbour_features(net.g, f, neighbours)?;
    let cat = net.g.concat(&[f_nb, f_xyz], 1)?;
    let agg = attentive_pooling(net, "att1", cat, d_out / 2)?;
    let f_xyz = net.conv_bn_relu("mlp2", f_xyz, d_out / 2, 1, 1)?;
    let f_nb = neighbour_features(net.g, agg, neighbours)?;
    let cat = net.g.concat(&[f_nb, f_xyz], 1)?;
    attentive_pooling(net, "att2", cat, d_out)
}

/// RandLA-Net's dilated residual block: [B, d_in, N, 1] -> [B, 2 d_out, N, 1].
fn dilated_residual_block(net: &mut Net, name: &str, level: &Level, f: ValueId, d_out: usize) -> Result<ValueId> {
    net.scoped(name, |net| {
        let x = net.conv_bn_relu("in", f, d_out / 2, 1, 1)?;
        let x = local_feature_aggregation(net, level, x, d_out)?;
        let x = net.conv_with("out.conv", x, 2 * d_out, 1, 1, 1, false)?;
        let x = net.bn("out.bn", x)?;
        let s = net.conv_with("shortcut.conv", f, 2 * d_out, 1, 1, 1, false)?;
        let s = net.bn("shortcut.bn", s)?;
        let y = net.g.add(x, s)?;
        leaky_relu(net.g, y)
    })
}

/// Random sampling: the first `m` points (the cloud is in random order),
/// each with the maximum of its neighbours' features: [B, C, N, 1] -> [B, C, m, 1].
fn random_sampling(g: &mut Graph, f: ValueId, neighbours: ValueId, m: usize) -> Result<ValueId> {
    let kept = g.slice(neighbours, 1, 0, m as i64, 1)?;
    let grouped = neighbour_features(g, f, kept)?;
    g.reduce_max(grouped, 3, true)
}

/// Nearest interpolation: each dense point takes the features of its nearest
/// sparse point: sparse [B, C, M, 1], nearest [B, N, 1] -> [B, C, N, 1].
fn nearest_interpolation(g: &mut Graph, f: ValueId, nearest: ValueId) -> Result<ValueId> {
    neighbour_features(g, f, nearest)
}

/// One view's XYZ maps at a stride, and its points as queries [B, V h w, 3].
#[derive(Clone, Copy)]
struct PixelGeometry {
    /// [B V, 3, h, w].
    map: ValueId,
    /// [B, V h w, 3].
    queries: ValueId,
    hw: [usize; 2],
}

fn pixel_geometry(g: &mut Graph, maps: ValueId, stride: usize, batch: usize, views: usize) -> Result<PixelGeometry> {
    let map = if stride == 1 { maps } else { g.xyz_resize(maps, stride)? };
    let d = g.shape(map).dims().to_vec();
    let (h, w) = (d[2], d[3]);
    let q = g.reshape(map, &[batch as i64, views as i64, 3, (h * w) as i64])?;
    let q = g.permute(q, &[0, 1, 3, 2])?;
    let queries = g.reshape(q, &[batch as i64, (views * h * w) as i64, 3])?;
    Ok(PixelGeometry { map, queries, hw: [h, w] })
}

/// Point-to-pixel fusion (eq. 4.3, Fig. 4.5a): each pixel of each view takes
/// the features of its K_p nearest points through MLP_p, max-pooled, and
/// MLP_fp fuses them with the pixel's own: pixels [B V, c_i, h, w], points
/// [B, c_p, N, 1] -> [B V, c_i, h, w].
fn point_to_pixel_fusion(
    net: &mut Net,
    cfg: &Config,
    pixels: ValueId,
    points: ValueId,
    level: &Level,
    geo: &PixelGeometry,
    batch: usize,
) -> Result<ValueId> {
    let c_i = net.channels(pixels);
    let views = net.g.shape(pixels).dims()[0] / batch;
    let [h, w] = geo.hw;
    let (nearest, _) = net.g.knn(geo.queries, level.xyz, None, cfg.k_p)?;
    let p = net.conv_bn_relu("mlp_p", points, c_i, 1, 1)?;
    let p = neighbour_features(net.g, p, nearest)?;
    let p = net.g.reduce_max(p, 3, false)?;
    let p = net.g.reshape(p, &[batch as i64, c_i as i64, views as i64, h as i64, w as i64])?;
    let p = net.g.permute(p, &[0, 2, 1, 3, 4])?;
    let p = net.g.reshape(p, &[(batch * views) as i64, c_i as i64, h as i64, w as i64])?;
    let both = net.g.concat(&[p, pixels], 1)?;
    net.conv_bn_relu("mlp_fp", both, c_i, 1, 1)
}

/// Pixel-to-point fusion (eq. 4.4, Fig. 4.5b): each point takes the max of
/// its K_i nearest pixel features over all views (the i2v map is in the
/// global pixel index), MLP_i, and MLP_fi fuses them with the point's own:
/// -> [B, c_p, N, 1].
fn pixel_to_point_fusion(
    net: &mut Net,
    cfg: &Config,
    pixels: ValueId,
    points: ValueId,
    level: &Level,
    geo: &PixelGeometry,
    batch: usize,
) -> Result<ValueId> {
    let d = dims(net, pixels);
    let (bv, c_i) = (d[0], d[1]);
    let views = bv as usize / batch;
    let c_p = net.channels(points);
    let n = level.points as i64;
    let (nearest, _) = net.g.pixel_knn(level.xyz, geo.map, views, cfg.k_i)?;
    // All pixels of the batch as one cloud [1, c_i, B V h w]; the indices are global.
    let flat = net.g.permute(pixels, &[1, 0, 2, 3])?;
    let flat = net.g.reshape(flat, &[1, c_i, -1])?;
    let nearest = net.g.reshape(nearest, &[1, batch as i64 * n, cfg.k_i as i64])?;
    let gathered = net.g.group_points(flat, nearest)?;
    let pooled = net.g.reduce_max(gathered, 3, false)?;
    let pooled = net.g.reshape(pooled, &[c_i, batch as i64, n])?;
    let pooled = net.g.permute(pooled, &[1, 0, 2])?;
    let pooled = net.g.reshape(pooled, &[batch as i64, c_i, n, 1])?;
    let i = net.conv_bn_relu("mlp_i", pooled, c_p, 1, 1)?;
    let both = net.g.concat(&[i, points], 1)?;
    net.conv_bn_relu("mlp_fi", both, c_p, 1, 1)
}

/// Both fusions of one level, each from the features before it (FFB6D's order).
#[allow(clippy::too_many_arguments)]
fn fuse(
    net: &mut Net,
    cfg: &Config,
    name: &str,
    pixels: ValueId,
    points: ValueId,
    level: &Level,
    geo: &PixelGeometry,
    batch: usize,
) -> Result<(ValueId, ValueId)> {
    net.scoped(name, |net| {
        let new_pixels = point_to_pixel_fusion(net, cfg, pixels, points, level, geo, batch)?;
        let new_points = pixel_to_point_fusion(net, cfg, pixels, points, level, geo, batch)?;
        Ok((new_pixels, new_points))
    })
}

/// One encoder stage of the image branch.
fn cnn_down_stage(net: &mut Net, name: &str, x: ValueId, stage: &CnnStage, stride_in: usize) -> Result<ValueId> {
    net.scoped(name, |net| match stage {
        CnnStage::Res { stride, layers } => {
            let mut x = x;
            for (li, &(width, blocks)) in layers.iter().enumerate() {
                let s = if li == 0 && *stride > stride_in { 2 } else { 1 };
                x = net.conv_bn_relu(&format!("layer{li}.down"), x, width, 3, s)?;
                for b in 0..blocks {
                    x = residual_block(net, &format!("layer{li}.res{b}"), x)?;
                }
            }
            Ok(x)
        }
        CnnStage::Pyramid { bins, out } => pyramid_pooling(net, x, bins, *out),
    })
}

/// One decoder stage: bilinear x2 where the stride halves, then a 3x3 convolution (PSPNet's up block).
fn cnn_up_stage(net: &mut Net, name: &str, x: ValueId, width: usize, upsample: bool) -> Result<ValueId> {
    let x = if upsample {
        let d = net.g.shape(x).dims().to_vec();
        net.g.upsample_bilinear2d(x, Target::Size([d[2] * 2, d[3] * 2]), false)?
    } else {
        x
    };
    net.conv_bn_relu(name, x, width, 3, 1)
}

fn stride_of(stage: &CnnStage, before: usize) -> usize {
    match stage {
        CnnStage::Res { stride, .. } => *stride,
        CnnStage::Pyramid { .. } => before,
    }
}

/// The graph inputs every purpose has.
pub struct Inputs {
    pub xyz: ValueId,
    pub feats: ValueId,
    pub pixel: ValueId,
    pub images: ValueId,
    pub maps: ValueId,
}

/// The network up to the heads: -> the heads and, for the pictures, nothing else.
pub fn network(net: &mut Net, cfg: &Config, x: &Inputs, batch: usize, views: usize) -> Result<Heads> {
    let counts = cfg.level_points(views);
    let bt = batch as i64;
    // The cloud's levels: prefixes of the shuffled cloud, with their neighbours.
    let mut levels = Vec::new();
    for (l, &m) in counts.iter().enumerate() {
        let xyz = if l == 0 { x.xyz } else { net.g.slice(x.xyz, 1, 0, m as i64, 1)? };
        let neighbours = if l < cfg.encoder.len() {
            let xyz_t = net.g.transpose(xyz, 1, 2)?;
            let (idx, d2) = net.g.knn(xyz, xyz, None, cfg.neighbours)?;
            Some((idx, local_spatial_encoding(net.g, xyz_t, idx, d2)?))
        } else {
            None
        };
        levels.push(Level { xyz, neighbours, points: m });
    }
    let mut geometry: std::collections::BTreeMap<usize, PixelGeometry> = Default::default();
    let mut geo = |net: &mut Net, stride: usize| -> Result<PixelGeometry> {
        if let Some(g) = geometry.get(&stride) {
            return Ok(*g);
        }
        let g = pixel_geometry(net.g, x.maps, stride, batch, views)?;
        geometry.insert(stride, g);
        Ok(g)
    };

    // Layer 1 of Table B.2: the image stem to 1/4, the points' first fully connected layer.
    let mut pixels = net.conv_bn_relu("image.stem0", x.images, cfg.stem[0], 3, 2)?;
    pixels = net.conv_bn_relu("image.stem1", pixels, cfg.stem[1], 3, 2)?;
    let xyz_feats = net.g.transpose(x.xyz, 1, 2)?;
    let input = net.g.concat(&[xyz_feats, x.feats], 1)?;
    let c_in = net.g.shape(input).dims()[1] as i64;
    let input = net.g.reshape(input, &[bt, c_in, counts[0] as i64, 1])?;
    let mut points = net.conv_bn_relu("point.fc0", input, cfg.fc0, 1, 1)?;

    // Encoder: layers 2-5.
    let mut skips = Vec::new();
    let mut stride = 4;
    for (i, (stage, &d_out)) in cfg.cnn_down.iter().zip(&cfg.encoder).enumerate() {
        pixels = cnn_down_stage(net, &format!("image.down{i}"), pixels, stage, stride)?;
        stride = stride_of(stage, stride);
        let encoded = dilated_residual_block(net, &format!("point.down{i}"), &levels[i], points, d_out)?;
        if i == 0 {
            skips.push(encoded);
        }
        let (neighbours, _) = levels[i].neighbours.expect("encoder levels have neighbours");
        let sampled = random_sampling(net.g, encoded, neighbours, levels[i + 1].points)?;
        let g = geo(net, stride)?;
        (pixels, points) = fuse(net, cfg, &format!("fusion.down{i}"), pixels, sampled, &levels[i + 1], &g, batch)?;
        skips.push(points);
    }

    // Decoder: layers 6-8.
    let top = levels.len() - 1;
    for (j, (&(up_stride, width), &c_p)) in cfg.cnn_up.iter().zip(&cfg.decoder).enumerate() {
        pixels = cnn_up_stage(net, &format!("image.up{j}"), pixels, width, up_stride < stride)?;
        stride = up_stride;
        let (dense, sparse) = (&levels[top - j - 1], &levels[top - j]);
        let (nearest, _) = net.g.knn(dense.xyz, sparse.xyz, None, 1)?;
        let up = nearest_interpolation(net.g, points, nearest)?;
        let cat = net.g.concat(&[skips[skips.len() - j - 2], up], 1)?;
        let decoded = net.conv_bn_relu(&format!("point.up{j}"), cat, c_p, 1, 1)?;
        let g = geo(net, stride)?;
        (pixels, points) = fuse(net, cfg, &format!("fusion.up{j}"), pixels, decoded, dense, &g, batch)?;
    }

    // The last interpolation to every point, the final pixel features, and each point's own pixel.
    let (nearest, _) = net.g.knn(levels[0].xyz, levels[1].xyz, None, 1)?;
    let up = nearest_interpolation(net.g, points, nearest)?;
    let cat = net.g.concat(&[skips[0], up], 1)?;
    let points = net.conv_bn_relu("point.out", cat, cfg.c_p, 1, 1)?;
    let pixels = net.conv_bn_relu("image.out", pixels, cfg.c_i, 1, 1)?;
    let own = own_view_pixel_features(net.g, pixels, x.pixel, batch, counts[0])?;
    let fused = net.g.concat(&[own, points], 1)?;
    heads_with(net, &cfg.head, cfg.classes(), fused)
}

/// Each point's pixel feature in its own view: pixels [B V, c, h, w], pixel [B N] -> [B, c, N, 1].
fn own_view_pixel_features(g: &mut Graph, pixels: ValueId, pixel: ValueId, b: usize, n: usize) -> Result<ValueId> {
    let d = g.shape(pixels).dims().to_vec();
    let (c, hw) = (d[1] as i64, (d[2] * d[3]) as i64);
    let p = g.reshape(pixels, &[d[0] as i64, c, hw])?;
    let p = g.permute(p, &[0, 2, 1])?;
    let p = g.reshape(p, &[d[0] as i64 * hw, c])?;
    let p = g.gather(p, pixel, 0)?;
    let p = g.reshape(p, &[b as i64, n as i64, c])?;
    let p = g.permute(p, &[0, 2, 1])?;
    g.reshape(p, &[b as i64, c, n as i64, 1])
}

/// The training targets (names as `sample` feeds them).
pub struct Targets {
    pub label: ValueId,
    /// [B N, S, KEYPOINTS, 3]: the keypoint offsets under each symmetry of the point's object (slot 0: identity).
    pub kp_sym: ValueId,
    /// [B N] the point's instance slot (>= I: background), [I] valid symmetries per instance, [I] 1 where present.
    pub instance: ValueId,
    pub symmetries: ValueId,
    pub instance_weight: ValueId,
    pub ctr_target: ValueId,
    pub obj_weight: ValueId,
}

/// Sec. 4.5.7: 2 L_kp (eq. 4.5, averaged over the instances) + L_sem + L_ctr.
pub fn objective(g: &mut Graph, h: &Heads, t: &Targets) -> Result<(ValueId, [ValueId; 3])> {
    let (per_instance, _) = g.symmetric_kp_loss(h.kp_offsets, t.kp_sym, t.instance, t.symmetries)?;
    let weighted = g.mul(per_instance, t.instance_weight)?;
    let total = g.sum_all(weighted)?;
    let present = g.sum_all(t.instance_weight)?;
    let one = g.scalar(1.0)?;
    let present = g.maximum(present, one)?;
    let l_kp = g.div(total, present)?;
    let l_ctr = offset_l1(g, h.ctr_offsets, t.ctr_target, t.obj_weight, 1)?;
    let l_sem = g.softmax_focal_loss(h.semantic, t.label, FOCAL_GAMMA)?;
    let (a, b, c) = (g.scalar(LAMBDA_KP as f64)?, g.scalar(LAMBDA_SEM as f64)?, g.scalar(LAMBDA_CTR as f64)?);
    let t1 = g.mul(l_kp, a)?;
    let t2 = g.mul(l_sem, b)?;
    let t3 = g.mul(l_ctr, c)?;
    let s = g.add(t1, t2)?;
    let total = g.add(s, t3)?;
    Ok((total, [l_kp, l_sem, l_ctr]))
}

/// The network for `batch` scenes of `views` views each; for training with
/// `slots` symmetry slots per point.
pub fn build(cfg: &Config, batch: usize, views: usize, slots: usize, purpose: Purpose) -> Result<Built> {
    cfg.check(views)?;
    if batch == 0 || slots == 0 {
        return Err(crate::Error::Invalid("symfm6d: a graph needs at least one scene and one symmetry slot".into()));
    }
    let mut g = Graph::new();
    let n = cfg.points_per_view * views;
    let (bv, bn) = (batch * views, batch * n);
    let x = Inputs {
        xyz: g.input("xyz", DType::F32, [batch, n, 3])?,
        feats: g.input("feats", DType::F32, [batch, 6, n])?,
        pixel: g.input("pixel", DType::U32, [bn])?,
        images: g.input("images", DType::F32, [bv, 3, cfg.height, cfg.width])?,
        maps: g.input("maps", DType::F32, [bv, 3, cfg.height, cfg.width])?,
    };
    let mut net = Net::new(&mut g, purpose == Purpose::Train);
    let stages = vec![(net.g.nodes().len(), "network")];
    let h = network(&mut net, cfg, &x, batch, views)?;
    let params = net.parameters();
    let init = net.init(cfg.seed)?;
    drop(net);
    let parameters = params.iter().map(|&p| g.shape(p).numel()).sum();
    match purpose {
        Purpose::Train => {
            let instances = batch * INSTANCES_PER_SCENE;
            let t = Targets {
                label: g.input("label", DType::U32, [bn])?,
                kp_sym: g.input("kp_sym", DType::F32, [bn, slots, KEYPOINTS, 3])?,
                instance: g.input("instance", DType::U32, [bn])?,
                symmetries: g.input("symmetries", DType::U32, [instances])?,
                instance_weight: g.input("instance_weight", DType::F32, [instances])?,
                ctr_target: g.input("ctr_target", DType::F32, [bn, 3])?,
                obj_weight: g.input("obj_weight", DType::F32, [bn])?,
            };
            let (total, [l_kp, l_sem, l_ctr]) = objective(&mut g, &h, &t)?;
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
