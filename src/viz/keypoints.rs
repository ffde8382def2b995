//! SIFT-FPS keypoints as a picture (docs/img/sift-fps-keypoints.png): per
//! object one row of its rendered grey views, enlarged 3x, with every SIFT
//! detection of that view as a green dot and the chosen keypoints as red
//! squares (white-rimmed where the view sees the keypoint, a dim outline
//! where the object hides it).

use crate::data::sift_fps::{SiftFps, ViewDetections};
use glam::Vec3;
use image::{Rgb, RgbImage};

const ZOOM: u32 = 3;
const GAP: u32 = 6;
const DETECTION: Rgb<u8> = Rgb([60, 230, 90]);
const KEYPOINT: Rgb<u8> = Rgb([255, 40, 40]);
const RIM: Rgb<u8> = Rgb([255, 255, 255]);
const HIDDEN: Rgb<u8> = Rgb([150, 40, 40]);
const HOLE: Rgb<u8> = Rgb([0, 0, 0]);

/// The `per_row` views of `s` with the most detections (ties: the lower view), in view order.
fn busiest_views(s: &SiftFps, per_row: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..s.views.len()).collect();
    order.sort_by_key(|&v| (std::cmp::Reverse(s.views[v].pixels.len()), v));
    order.truncate(per_row);
    order.sort_unstable();
    order
}

/// Fills the zoomed pixel (x, y) of a tile at (x0, y0), `grow` zoomed pixels around it too.
fn dot(img: &mut RgbImage, x0: u32, y0: u32, side: u32, (x, y): (i64, i64), grow: i64, c: Rgb<u8>) {
    for yy in y * ZOOM as i64 - grow..(y + 1) * ZOOM as i64 + grow {
        for xx in x * ZOOM as i64 - grow..(x + 1) * ZOOM as i64 + grow {
            if xx >= 0 && yy >= 0 && xx < (side * ZOOM) as i64 && yy < (side * ZOOM) as i64 {
                img.put_pixel(x0 + xx as u32, y0 + yy as u32, c);
            }
        }
    }
}

/// Where keypoint `p` (model frame) lands in view `v`, and whether the view sees it (in front of the surface
/// there, within `tol`).
fn project(v: &ViewDetections, p: [f32; 3], tol: f32) -> Option<((i64, i64), bool)> {
    let c = v.pose.r * Vec3::from(p) + v.pose.t;
    if c.z <= 0.0 {
        return None;
    }
    let (u, w) = (v.camera.fx * c.x / c.z + v.camera.cx, v.camera.fy * c.y / c.z + v.camera.cy);
    let (x, y) = (u.round() as i64, w.round() as i64);
    let side = v.camera.width as i64;
    if x < 0 || y < 0 || x >= side || y >= v.camera.height as i64 {
        return None;
    }
    let d = v.depth[y as usize * v.camera.width + x as usize];
    Some(((x, y), d > 0.0 && c.z <= d + tol))
}

/// One row per object: its `per_row` busiest views with detections and keypoints.
pub fn sift_fps_picture(objects: &[&SiftFps], per_row: usize) -> RgbImage {
    let side = objects.iter().flat_map(|s| s.views.first()).map(|v| v.camera.width).max().unwrap_or(1) as u32;
    let tile = side * ZOOM;
    let cols = objects.iter().map(|s| s.views.len().min(per_row)).max().unwrap_or(0) as u32;
    let (w, h) = (cols * (tile + GAP) + GAP, objects.len() as u32 * (tile + GAP) + GAP);
    let mut img = RgbImage::from_pixel(w.max(1), h.max(1), Rgb([255, 255, 255]));
    for (row, s) in objects.iter().enumerate() {
        // The keypoint's own surface may lie a little behind the rendered depth at the rounded pixel.
        let extent = s.keypoints.iter().map(|k| Vec3::from(*k).distance(Vec3::from(s.centre))).fold(0.0, f32::max);
        for (col, &vi) in busiest_views(s, per_row).iter().enumerate() {
            let v = &s.views[vi];
            let (x0, y0) = (GAP + col as u32 * (tile + GAP), GAP + row as u32 * (tile + GAP));
            let vs = v.camera.width as u32;
            for y in 0..vs * ZOOM {
                for x in 0..vs * ZOOM {
                    let g = (v.grey[(y / ZOOM * vs + x / ZOOM) as usize].clamp(0.0, 1.0) * 255.0).round() as u8;
                    img.put_pixel(x0 + x, y0 + y, Rgb([g, g, g]));
                }
            }
            for p in &v.pixels {
                dot(&mut img, x0, y0, vs, (p[0] as i64, p[1] as i64), 1, DETECTION);
            }
            for k in &s.keypoints {
                match project(v, *k, 0.05 * extent) {
                    Some((at, true)) => {
                        dot(&mut img, x0, y0, vs, at, 4, RIM);
                        dot(&mut img, x0, y0, vs, at, 2, KEYPOINT);
                    }
                    Some((at, false)) => {
                        dot(&mut img, x0, y0, vs, at, 1, HIDDEN);
                        dot(&mut img, x0, y0, vs, at, 0, HOLE);
                    }
                    None => {}
                }
            }
        }
    }
    img
}
