//! Fig. 4.10's picture: the keypoint votes of one symmetric object in the
//! first view, with the voted keypoints (white rings, red centres) and the
//! target keypoints (black rings, yellow centres), one panel per network.
//! Each vote (a point plus its predicted offset to keypoint j) is a dot in
//! keypoint j's colour. Trained with the plain loss, the votes of a
//! symmetric object's keypoints collapse towards its symmetry axis (the
//! mean of the targets of the equivalent poses); with eq. 4.5 they stay on
//! one of the equivalent keypoint sets.

use super::KEYPOINTS;
use crate::data::bop::Rgb8;
use crate::data::raster::Pinhole;
use crate::data::rgbd_scene::Rigid;
use crate::models::mv6d::picture::{enlarge, side_by_side};
use crate::models::mv6d::pose::{Estimate, PointVotes};
use crate::models::mv6d::sample::{LoadedView, ObjectModel};
use crate::viz::bev::hsv;
use crate::{Error, Result};
use glam::Vec3;

/// The panel's enlargement (160 x 120 views become 480 x 360).
const MIN_WIDTH: usize = 480;

struct Panel {
    img: Rgb8,
    scale: f32,
    cam: Pinhole,
}

impl Panel {
    fn new(view: &LoadedView) -> Panel {
        let mut img = Rgb8 { width: view.width, height: view.height, data: view.rgb.clone() };
        for x in img.data.iter_mut() {
            *x = (*x as f32 * 0.5) as u8;
        }
        let img = enlarge(&img, MIN_WIDTH);
        let scale = img.width as f32 / view.width as f32;
        let cam = Pinhole {
            fx: view.k[0],
            fy: view.k[1],
            cx: view.k[2],
            cy: view.k[3],
            width: view.width,
            height: view.height,
        };
        Panel { img, scale, cam }
    }

    /// The enlarged pixel of a point in the view's frame (None behind the camera).
    fn project(&self, p: Vec3) -> Option<(f32, f32)> {
        (p.z > 1e-3).then(|| {
            let (u, v) = (self.cam.fx * p.x / p.z + self.cam.cx, self.cam.fy * p.y / p.z + self.cam.cy);
            ((u + 0.5) * self.scale, (v + 0.5) * self.scale)
        })
    }

    fn disc(&mut self, (x, y): (f32, f32), r: f32, c: [u8; 3]) {
        let ri = r.ceil() as i64;
        for dy in -ri..=ri {
            for dx in -ri..=ri {
                if (dx * dx + dy * dy) as f32 > r * r {
                    continue;
                }
                let (px, py) = (x as i64 + dx, y as i64 + dy);
                if px >= 0 && py >= 0 && (px as usize) < self.img.width && (py as usize) < self.img.height {
                    let i = (py as usize * self.img.width + px as usize) * 3;
                    self.img.data[i..i + 3].copy_from_slice(&c);
                }
            }
        }
    }

    fn ring(&mut self, at: (f32, f32), outer: [u8; 3], centre: [u8; 3]) {
        self.disc(at, 5.0, outer);
        self.disc(at, 2.0, centre);
    }
}

/// Keypoint j's colour.
fn colour(j: usize) -> [u8; 3] {
    hsv(j as f32 / KEYPOINTS as f32, 0.9, 1.0)
}

/// One panel: `votes` of the points classed as `class`, the estimate of `obj` if any, the truth.
pub fn panel(
    view: &LoadedView,
    votes: &PointVotes,
    class: u32,
    estimate: Option<&Estimate>,
    model: &ObjectModel,
    truth: &Rigid,
) -> Rgb8 {
    let mut p = Panel::new(view);
    for (i, &c) in votes.class.iter().enumerate() {
        if c != class {
            continue;
        }
        let q = Vec3::from_slice(&votes.xyz[i * 3..i * 3 + 3]);
        for j in 0..KEYPOINTS {
            let o = &votes.kp_offsets[(i * KEYPOINTS + j) * 3..(i * KEYPOINTS + j) * 3 + 3];
            if let Some(at) = p.project(q + Vec3::from_slice(o)) {
                p.disc(at, 1.0, colour(j));
            }
        }
    }
    for kp in &model.keypoints {
        if let Some(at) = p.project(truth.r * *kp + truth.t) {
            p.ring(at, [0, 0, 0], [255, 230, 0]);
        }
    }
    if let Some(e) = estimate {
        for kp in e.voted.iter().take(KEYPOINTS) {
            if let Some(at) = p.project(*kp) {
                p.ring(at, [255, 255, 255], [230, 20, 20]);
            }
        }
    }
    p.img
}

/// Panels side by side.
pub fn figure(panels: &[Rgb8]) -> Result<Rgb8> {
    if panels.is_empty() {
        return Err(Error::Invalid("the keypoint picture needs at least one panel".into()));
    }
    side_by_side(panels)
}
