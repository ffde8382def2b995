//! The bird's-eye view of a prediction (Fig. 3.1 / 3.7): the first sweep's
//! points coloured by flow direction on the HSV wheel, predicted boxes in
//! blue; with ground truth, a second panel on the left shows the true flow
//! and true boxes (green) beside the prediction.

use super::RANGE;
use crate::Result;
use crate::data::kitti::Box7;
use crate::viz::bev::{Canvas, View, flow_colour};
use crate::viz::save_png;
use image::RgbImage;
use std::path::Path;

const PIXELS_PER_METRE: f32 = 10.0;
/// Flows of this length (m per sweep) are drawn at full brightness.
const FULL_FLOW: f32 = 1.5;
pub const PREDICTED: [u8; 3] = [70, 140, 255];
pub const TRUTH: [u8; 3] = [60, 230, 90];

pub fn view() -> View {
    View { x: [RANGE[0], RANGE[3]], y: [RANGE[1], RANGE[4]], scale: PIXELS_PER_METRE }
}

/// One panel: points coloured by `flow` (white when there is none) and boxes.
pub fn panel(points: &[[f32; 4]], flow: &[[f32; 3]], boxes: &[(Box7, [u8; 3])]) -> RgbImage {
    let mut c = Canvas::new(view());
    for (i, p) in points.iter().enumerate() {
        let col = flow.get(i).map(|f| flow_colour(*f, FULL_FLOW)).unwrap_or([200, 200, 200]);
        c.point(p[0], p[1], col);
    }
    for (b, col) in boxes {
        c.rotated_box(b, *col);
    }
    // The ego vehicle at the bottom centre and the wheel in the corner.
    let ego = [1.0, 0.0, 0.0, 3.9, 1.6, 1.5, 0.0];
    c.rotated_box(&ego, [255, 255, 255]);
    let w = c.img.width() as i64;
    c.wheel(w - 40, 40, 30);
    c.img
}

/// Side by side: [truth | prediction] (truth only when given).
pub fn write(
    path: &Path,
    points: &[[f32; 4]],
    flow: &[[f32; 3]],
    boxes: &[Box7],
    truth: Option<(&[[f32; 3]], &[Box7])>,
) -> Result<()> {
    let pred_boxes: Vec<(Box7, [u8; 3])> = boxes.iter().map(|b| (*b, PREDICTED)).collect();
    let right = panel(points, flow, &pred_boxes);
    let img = match truth {
        None => right,
        Some((tflow, tboxes)) => {
            let tb: Vec<(Box7, [u8; 3])> = tboxes.iter().map(|b| (*b, TRUTH)).collect();
            let left = panel(points, tflow, &tb);
            let gap = 8;
            let mut both = RgbImage::from_pixel(left.width() * 2 + gap, left.height(), image::Rgb([255, 255, 255]));
            image::imageops::replace(&mut both, &left, 0, 0);
            image::imageops::replace(&mut both, &right, (left.width() + gap) as i64, 0);
            both
        }
    };
    save_png(&img, path)
}
