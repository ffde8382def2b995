//! The UCI / scikit-learn 8x8 handwritten digits: 1797 real images of 64
//! pixels with values 0..16 and their labels 0..9, as shipped inside the
//! `smartcore` crate (its `datasets` feature embeds the file). Licence of
//! the data: CC BY 4.0 (Alpaydin and Kaynak, UCI Machine Learning
//! Repository, 1998).
//!
//! The split is fixed: a Philox permutation with seed `SPLIT_SEED` puts 360
//! images (20%) in the test set and 1437 in the training set, whatever the
//! training seed is.

use crate::rng::RngStream;
use crate::tensor::Tensor;
use crate::{Error, Result};

pub const IMAGES: usize = 1797;
pub const PIXELS: usize = 64;
pub const CLASSES: usize = 10;
pub const TEST_IMAGES: usize = 360;
pub const SPLIT_SEED: u64 = 0x00D1_6175;

/// Pixels scaled to [0, 1] and labels.
#[derive(Clone, Debug)]
pub struct Digits {
    pub pixels: Vec<f32>,
    pub labels: Vec<u32>,
}

impl Digits {
    pub fn len(&self) -> usize {
        self.labels.len()
    }
    pub fn is_empty(&self) -> bool {
        self.labels.is_empty()
    }

    /// The rows `idx` as (pixels [n, 64], labels [n]).
    pub fn rows(&self, idx: &[usize]) -> Result<(Tensor, Tensor)> {
        let mut x = Vec::with_capacity(idx.len() * PIXELS);
        let mut y = Vec::with_capacity(idx.len());
        for &i in idx {
            x.extend_from_slice(&self.pixels[i * PIXELS..(i + 1) * PIXELS]);
            y.push(self.labels[i]);
        }
        Ok((Tensor::from_f32([idx.len(), PIXELS], x)?, Tensor::from_u32([idx.len()], y)?))
    }
}

/// All 1797 images, validated.
pub fn load() -> Result<Digits> {
    let ds = smartcore::dataset::digits::load_dataset();
    if ds.num_samples != IMAGES
        || ds.num_features != PIXELS
        || ds.data.len() != IMAGES * PIXELS
        || ds.target.len() != IMAGES
    {
        return Err(Error::Invalid(format!(
            "the digits data in the smartcore crate has {} samples of {} features, expected {IMAGES} of {PIXELS}",
            ds.num_samples, ds.num_features
        )));
    }
    if ds.data.iter().any(|&v| !(0.0..=16.0).contains(&v)) {
        return Err(Error::Invalid("the digits data has pixels outside 0..16".into()));
    }
    let mut labels = Vec::with_capacity(IMAGES);
    for &t in &ds.target {
        if t.fract() != 0.0 || !(0.0..CLASSES as f32).contains(&t) {
            return Err(Error::Invalid(format!("the digits data has label {t}, expected 0..9")));
        }
        labels.push(t as u32);
    }
    Ok(Digits { pixels: ds.data.iter().map(|&v| v / 16.0).collect(), labels })
}

/// A permutation of 0..n from Philox (seed, stream): sort by random keys,
/// ties by index, so it is the same everywhere.
pub fn permutation(n: usize, seed: u64, stream: u32) -> Vec<usize> {
    let r = RngStream::new(seed, stream);
    let mut keyed: Vec<(u32, usize)> = (0..n).map(|i| (r.word(i as u64), i)).collect();
    keyed.sort_unstable();
    keyed.into_iter().map(|(_, i)| i).collect()
}

/// The fixed split: (training indices, test indices).
pub fn split() -> (Vec<usize>, Vec<usize>) {
    let p = permutation(IMAGES, SPLIT_SEED, 0);
    let test = p[..TEST_IMAGES].to_vec();
    let train = p[TEST_IMAGES..].to_vec();
    (train, test)
}
