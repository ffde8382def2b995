//! Lowe's Gaussian scale space and DoG keypoint test as one engine graph,
//! run by the CPU executor (the reference ops: the same bits on every
//! machine, no adapter needed). Per octave S + 3 Gaussian images: the first
//! octave starts from the grey image blurred from its assumed sigma 0.5 to
//! sigma0 = 1.6, each later octave from the image of twice the sigma of
//! the octave before, every other pixel (Lowe; OpenCV without the image
//! doubling); each next image adds the blur that takes sigma0 k^(i-1) to
//! sigma0 k^i, k = 2^(1/S), by a horizontal and a vertical Gaussian conv2d
//! (radius round(3 sigma): OpenCV takes 4 sigma, which costs a third more
//! for 0.3 % of the weight; zero padding: the views are rendered on black).
//! DoG = neighbouring differences (S + 2 images), then `dog_extrema` with
//! OpenCV's default contrast 0.5 * 0.04 / S on [0, 1] images and edge 10.

use crate::graph::{CpuExecutor, Graph, Plan, ValueId};
use crate::ops::conv::ConvGeom;
use crate::tensor::{DType, Tensor};
use crate::{Error, Result};

/// DoG images per octave that can hold keypoints (Lowe's S).
pub const SCALES: usize = 3;
/// Lowe's sigma of the first Gaussian image of each octave.
pub const SIGMA0: f32 = 1.6;
/// The blur a rendered image is taken to have already.
pub const SIGMA_IMAGE: f32 = 0.5;
/// OpenCV's default contrast threshold (divided by S and halved, as OpenCV does).
pub const CONTRAST: f32 = 0.5 * 0.04 / SCALES as f32;
/// Lowe's edge ratio.
pub const EDGE: f32 = 10.0;

/// Gaussian taps reach this many sigmas out.
pub const TAP_SIGMAS: f32 = 3.0;

/// The Gaussian taps of `sigma` (radius round(TAP_SIGMAS sigma), at least 1), summing to 1.
pub fn gaussian_taps(sigma: f32) -> Vec<f32> {
    let r = ((TAP_SIGMAS * sigma).round() as i64).max(1);
    let w: Vec<f64> = (-r..=r).map(|i| (-((i * i) as f64) / (2.0 * (sigma as f64).powi(2))).exp()).collect();
    let sum: f64 = w.iter().sum();
    w.iter().map(|x| (x / sum) as f32).collect()
}

/// The incremental blurs of one octave: image i = image i-1 blurred by blurs[i-1] (i = 1..S+3).
pub fn octave_blurs() -> Vec<f32> {
    let k = 2f32.powf(1.0 / SCALES as f32);
    (1..SCALES + 3).map(|i| SIGMA0 * k.powi(i as i32 - 1) * (k * k - 1.0).sqrt()).collect()
}

/// A built scale-space graph for `views` grey images of `side` x `side`.
pub struct ScaleSpace {
    plan: Plan,
    pub views: usize,
    pub side: usize,
    pub octaves: usize,
}

/// One octave's keypoint flags, u32 [V, S + 2, side >> o, side >> o].
pub struct OctaveKeypoints {
    pub octave: usize,
    pub flags: Tensor,
}

fn blur(g: &mut Graph, x: ValueId, sigma: f32, tag: &str) -> Result<ValueId> {
    let taps = gaussian_taps(sigma);
    let (k, r) = (taps.len(), taps.len() / 2);
    let row = g.constant(&format!("{tag}.row"), Tensor::from_f32([1, 1, 1, k], taps.clone())?)?;
    let col = g.constant(&format!("{tag}.col"), Tensor::from_f32([1, 1, k, 1], taps)?)?;
    let geom = |p: [usize; 2]| ConvGeom { padding: p, ..ConvGeom::default() };
    let h = g.conv2d(x, row, None, geom([0, r]))?;
    g.conv2d(h, col, None, geom([r, 0]))
}

impl ScaleSpace {
    /// The graph for `views` images of `side` x `side` over `octaves` octaves (the smallest at least 8 pixels).
    pub fn new(views: usize, side: usize, octaves: usize) -> Result<ScaleSpace> {
        if views == 0 || octaves == 0 || side >> (octaves - 1) < 8 {
            return Err(Error::Invalid(format!(
                "sift: {views} views of {side} pixels over {octaves} octaves: need views, octaves >= 1 and >= 8 \
                    pixels in the last octave"
            )));
        }
        let mut g = Graph::new();
        let img = g.input("grey", DType::F32, [views, 1, side, side])?;
        let first = (SIGMA0 * SIGMA0 - SIGMA_IMAGE * SIGMA_IMAGE).sqrt();
        let mut base = blur(&mut g, img, first, "init")?;
        for o in 0..octaves {
            let mut gauss = vec![base];
            for (i, &s) in octave_blurs().iter().enumerate() {
                let next = blur(&mut g, gauss[i], s, &format!("o{o}.g{}", i + 1))?;
                gauss.push(next);
            }
            let dogs: Vec<ValueId> = (0..SCALES + 2).map(|i| g.sub(gauss[i + 1], gauss[i])).collect::<Result<_>>()?;
            let stack = g.concat(&dogs, 1)?;
            let flags = g.dog_extrema(stack, CONTRAST, EDGE)?;
            g.output(&format!("keypoints{o}"), flags)?;
            // Image S has twice sigma0: every other pixel of it starts the next octave.
            if o + 1 < octaves {
                let half = g.slice(gauss[SCALES], 2, 0, i64::MAX, 2)?;
                base = g.slice(half, 3, 0, i64::MAX, 2)?;
            }
        }
        Ok(ScaleSpace { plan: Plan::new(&g)?, views, side, octaves })
    }

    /// Keypoint flags of every octave for `grey` ([V, 1, side, side] values in [0, 1]).
    pub fn run(&self, grey: &Tensor) -> Result<Vec<OctaveKeypoints>> {
        let mut exe = CpuExecutor::new(&self.plan);
        let out = exe.run(&[("grey", grey)])?;
        (0..self.octaves)
            .map(|o| Ok(OctaveKeypoints { octave: o, flags: out.get(&format!("keypoints{o}"))?.clone() }))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn taps_sum_to_one_and_blurs_compose_to_sigma0_k_to_the_i() {
        for s in [0.5f32, 1.23, 3.1] {
            let t = gaussian_taps(s);
            assert_eq!(t.len() % 2, 1);
            assert!((t.iter().sum::<f32>() - 1.0).abs() < 1e-5);
            assert_eq!(t[0], t[t.len() - 1], "symmetric");
        }
        // Variances add: sigma0^2 + sum of blurs^2 up to image i is (sigma0 k^i)^2.
        let k = 2f32.powf(1.0 / SCALES as f32);
        let mut var = SIGMA0 * SIGMA0;
        for (i, b) in octave_blurs().iter().enumerate() {
            var += b * b;
            assert!((var.sqrt() - SIGMA0 * k.powi(i as i32 + 1)).abs() < 1e-4);
        }
        assert_eq!(octave_blurs().len(), SCALES + 2);
    }

    #[test]
    fn a_blob_is_found_at_its_scale_and_place() {
        // A Gaussian blob of sigma 2.5 centred at (20, 24): a DoG minimum (bright blob) near its centre.
        let side = 48;
        let mut v = vec![0f32; side * side];
        for y in 0..side {
            for x in 0..side {
                let d2 = ((x as f32 - 24.0).powi(2) + (y as f32 - 20.0).powi(2)) / (2.0 * 2.5 * 2.5);
                v[y * side + x] = (-d2).exp();
            }
        }
        let ss = ScaleSpace::new(1, side, 1).unwrap();
        let out = ss.run(&Tensor::from_f32([1, 1, side, side], v).unwrap()).unwrap();
        let f = out[0].flags.as_u32().unwrap();
        let hits: Vec<(usize, usize, usize)> =
            (0..f.len()).filter(|&i| f[i] == 1).map(|i| (i / (side * side), i / side % side, i % side)).collect();
        assert_eq!(hits.len(), 1, "{hits:?}");
        assert_eq!((hits[0].1, hits[0].2), (20, 24));
        assert!(ScaleSpace::new(1, 16, 3).is_err(), "an octave under 8 pixels is refused");
    }
}
