//! Fusion tasks (dissertation sec. 5.4.1): a target image and up to three
//! corrupted views of it, generated live from (seed, task id) with Philox, so
//! the training stream is endless and every task can be regenerated exactly.
//!
//! - FusionMNIST / FusionFashion: each view keeps the target inside a mask
//!   that is the union of 1-4 random ellipses (random centre in the central
//!   24x24, semi-axes 3-11 px, orientation); the rest is black; then Gaussian noise with a
//!   fixed standard deviation of 0.1 is added and the result clipped to [0, 1].
//! - FusionOcclusion (the T-LESS role): each view pastes 5-8 items cut out of
//!   other images (pixels above 0.15, like the paper's edge-detector cut-outs)
//!   with a random flip, rotation, scale (0.25-0.45) and position over the
//!   target. Occluders come from classes disjoint between training and
//!   evaluation, as in the paper (see `OCCLUSION_*`).

use super::mnist::{self, ImageSet, PIXELS, SIDE, Split};
use crate::rng::{RngStream, box_muller, uniform_f32};
use crate::{Error, Result};

/// Most views a task has (K is 0..=MAX_VIEWS).
pub const MAX_VIEWS: usize = 3;
/// The noise every masked view gets (standard deviation, on [0, 1] pixels).
pub const NOISE_STD: f32 = 0.1;
/// Fashion-MNIST classes of FusionOcclusion's targets: footwear (sandal, sneaker, ankle boot).
pub const OCCLUSION_TARGETS: &[u8] = &[5, 7, 9];
/// Occluder classes for training (t-shirt, trouser, pullover, dress) ...
pub const OCCLUSION_TRAIN_OCCLUDERS: &[u8] = &[0, 1, 2, 3];
/// ... and disjoint ones for evaluation (coat, shirt, bag).
pub const OCCLUSION_EVAL_OCCLUDERS: &[u8] = &[4, 6, 8];
/// A pasted item covers the pixels where it is brighter than this.
pub const CUTOUT_THRESHOLD: f32 = 0.15;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FusionKind {
    Mnist,
    Fashion,
    Occlusion,
}

impl FusionKind {
    pub const ALL: [FusionKind; 3] = [FusionKind::Mnist, FusionKind::Fashion, FusionKind::Occlusion];
    pub fn name(self) -> &'static str {
        match self {
            FusionKind::Mnist => "fusion-mnist",
            FusionKind::Fashion => "fusion-fashion",
            FusionKind::Occlusion => "fusion-occlusion",
        }
    }
    pub fn parse(s: &str) -> Result<FusionKind> {
        FusionKind::ALL.into_iter().find(|k| k.name() == s).ok_or_else(|| {
            Error::Invalid(format!("unknown dataset '{s}' (datasets: fusion-mnist, fusion-fashion, fusion-occlusion)"))
        })
    }
}

/// One task: the target and three views; a model given K views sees the first K.
#[derive(Clone, Debug, PartialEq)]
pub struct Task {
    pub target: [f32; PIXELS],
    pub views: [[f32; PIXELS]; MAX_VIEWS],
}

/// A stream of uniform draws in [0, 1) from one Philox stream.
pub struct Draws {
    rng: RngStream,
    next: u64,
}

impl Draws {
    pub fn new(seed: u64, stream: u32, offset: u64) -> Draws {
        Draws { rng: RngStream { seed, stream, offset }, next: 0 }
    }
    pub fn uniform(&mut self) -> f32 {
        self.next += 1;
        uniform_f32(self.rng.word(self.next - 1))
    }
    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.uniform()
    }
    /// An integer in lo..=hi.
    pub fn int(&mut self, lo: usize, hi: usize) -> usize {
        (lo + (self.uniform() * (hi - lo + 1) as f32) as usize).min(hi)
    }
    pub fn normal(&mut self) -> f32 {
        self.next += 2;
        box_muller(self.rng.word(self.next - 2), self.rng.word(self.next - 1)).0
    }
}

/// The union of 1-4 random ellipses, as a 0/1 mask.
pub fn ellipse_mask(d: &mut Draws) -> [bool; PIXELS] {
    let mut mask = [false; PIXELS];
    for _ in 0..d.int(1, 4) {
        let (cx, cy) = (d.range(4.0, 28.0), d.range(4.0, 28.0));
        let (a, b) = (d.range(3.0, 11.0), d.range(3.0, 11.0));
        let (s, c) = d.range(0.0, std::f32::consts::PI).sin_cos();
        for (i, m) in mask.iter_mut().enumerate() {
            let (dx, dy) = ((i % SIDE) as f32 + 0.5 - cx, (i / SIDE) as f32 + 0.5 - cy);
            let (u, v) = ((dx * c + dy * s) / a, (-dx * s + dy * c) / b);
            *m |= u * u + v * v <= 1.0;
        }
    }
    mask
}

/// A masked, noisy view of `target`.
pub fn masked_view(target: &[f32; PIXELS], d: &mut Draws) -> [f32; PIXELS] {
    let mask = ellipse_mask(d);
    let mut out = [0.0f32; PIXELS];
    for i in 0..PIXELS {
        let v = if mask[i] { target[i] } else { 0.0 };
        out[i] = (v + NOISE_STD * d.normal()).clamp(0.0, 1.0);
    }
    out
}

/// `item` flipped, rotated, scaled and moved at random, pasted over `canvas`
/// where the transformed item is brighter than the cut-out threshold.
pub fn paste_occluder(canvas: &mut [f32; PIXELS], item: &[f32; PIXELS], d: &mut Draws) {
    let flip = d.uniform() < 0.5;
    let (s, c) = d.range(0.0, 2.0 * std::f32::consts::PI).sin_cos();
    let scale = d.range(0.25, 0.45);
    let (tx, ty) = (d.range(4.0, 28.0), d.range(4.0, 28.0));
    let half = SIDE as f32 / 2.0;
    for (i, px) in canvas.iter_mut().enumerate() {
        // Inverse map: canvas pixel -> item coordinates (nearest neighbour).
        let (dx, dy) = (((i % SIDE) as f32 + 0.5 - tx) / scale, ((i / SIDE) as f32 + 0.5 - ty) / scale);
        let (mut u, v) = (dx * c + dy * s, -dx * s + dy * c);
        if flip {
            u = -u;
        }
        let (x, y) = ((u + half).floor(), (v + half).floor());
        if x < 0.0 || y < 0.0 || x >= SIDE as f32 || y >= SIDE as f32 {
            continue;
        }
        let val = item[y as usize * SIDE + x as usize];
        if val > CUTOUT_THRESHOLD {
            *px = val;
        }
    }
}

/// Where tasks come from: a target set (and occluders for FusionOcclusion).
#[derive(Clone, Debug)]
pub struct FusionSource {
    pub kind: FusionKind,
    pub split: Split,
    pub images: ImageSet,
    targets: Vec<usize>,
    occluders: Vec<usize>,
}

impl FusionSource {
    /// Loads the images of a dataset's split (Fashion-MNIST must be installed for two of them).
    pub fn load(kind: FusionKind, split: Split) -> Result<FusionSource> {
        let images = match kind {
            FusionKind::Mnist => mnist::mnist(split)?,
            FusionKind::Fashion | FusionKind::Occlusion => mnist::fashion(split)?,
        };
        FusionSource::from_images(kind, split, images)
    }

    pub fn from_images(kind: FusionKind, split: Split, images: ImageSet) -> Result<FusionSource> {
        let (targets, occluders) = match kind {
            FusionKind::Occlusion => {
                let occ = if split == Split::Train { OCCLUSION_TRAIN_OCCLUDERS } else { OCCLUSION_EVAL_OCCLUDERS };
                (images.of_classes(OCCLUSION_TARGETS), images.of_classes(occ))
            }
            _ => ((0..images.len()).collect(), Vec::new()),
        };
        if targets.is_empty() || (kind == FusionKind::Occlusion && occluders.is_empty()) {
            return Err(Error::Invalid(format!("{}: no images of the needed classes", kind.name())));
        }
        Ok(FusionSource { kind, split, images, targets, occluders })
    }

    /// Target images a fixed evaluation runs over.
    pub fn target_count(&self) -> usize {
        self.targets.len()
    }

    /// Task `id` of the stream `seed`: with `target` given, that target (an
    /// index into `target_count()`), otherwise one drawn at random.
    pub fn task(&self, seed: u64, id: u64, target: Option<usize>) -> Task {
        let mut d = Draws::new(seed, 0xF05E, id << 16);
        let t = target.unwrap_or_else(|| d.int(0, self.targets.len() - 1)) % self.targets.len();
        let target = self.images.images[self.targets[t]];
        let mut views = [[0.0f32; PIXELS]; MAX_VIEWS];
        for view in views.iter_mut() {
            *view = match self.kind {
                FusionKind::Occlusion => {
                    let mut canvas = target;
                    for _ in 0..d.int(5, 8) {
                        let item = self.occluders[d.int(0, self.occluders.len() - 1)];
                        paste_occluder(&mut canvas, &self.images.images[item], &mut d);
                    }
                    canvas
                }
                _ => masked_view(&target, &mut d),
            };
        }
        Task { target, views }
    }
}

/// The number of views of training batch `batch` (uniform in 0..=3, sec. 5.4.4).
pub fn views_of_batch(seed: u64, batch: u64) -> usize {
    Draws::new(seed, 0xC0DE, batch << 8).int(0, MAX_VIEWS)
}
