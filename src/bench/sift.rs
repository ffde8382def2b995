//! SIFT-FPS's keypoint test as a bench case: `dog_extrema` on one octave of
//! five DoG images at 640 x 480. The input is noise, so nearly every pixel
//! passes the contrast test and runs the whole 26-neighbour comparison and
//! the Hessian: the kernel's worst case (a rendered object's DoG stack is
//! mostly black background, which returns after one load).

use super::Case;
use crate::Result;

pub fn cases() -> Result<Vec<Case>> {
    Ok(vec![super::single(
        "dog_extrema 1x5x480x640",
        |g| {
            use crate::tensor::DType;
            let x = g.input("x", DType::F32, [1, 5, 480, 640])?;
            let dog = crate::ops::testdata::normal([1, 5, 480, 640], 1880);
            Ok((vec![("x".into(), dog)], g.dog_extrema(x, 0.5 * 0.04 / 3.0, crate::ops::dog::DEFAULT_EDGE)?))
        },
        false,
    )?])
}
