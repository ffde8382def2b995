//! Bird's-eye-view pictures of LiDAR scenes (dissertation Fig. 3.1, 3.7):
//! points seen from above, forward up, coloured by the direction of their
//! flow on the HSV wheel (hue = direction in the ground plane, brightness =
//! length), boxes as rotated outlines with a heading tick, and the wheel
//! itself as a legend.

use image::{Rgb, RgbImage};

/// The area shown: x (forward) and y (left) ranges in metres, pixels per metre.
#[derive(Clone, Copy, Debug)]
pub struct View {
    pub x: [f32; 2],
    pub y: [f32; 2],
    pub scale: f32,
}

impl View {
    pub fn size(&self) -> (u32, u32) {
        (((self.y[1] - self.y[0]) * self.scale).ceil() as u32, ((self.x[1] - self.x[0]) * self.scale).ceil() as u32)
    }
    /// Pixel of a ground point: left is +y, up is +x.
    pub fn pixel(&self, x: f32, y: f32) -> (f32, f32) {
        ((self.y[1] - y) * self.scale, (self.x[1] - x) * self.scale)
    }
}

/// HSV (h in turns, s, v in [0, 1]) to RGB.
pub fn hsv(h: f32, s: f32, v: f32) -> [u8; 3] {
    let h = h.rem_euclid(1.0) * 6.0;
    let (i, f) = (h.floor() as i32, h - h.floor());
    let (p, q, t) = (v * (1.0 - s), v * (1.0 - s * f), v * (1.0 - s * (1.0 - f)));
    let (r, g, b) = match i {
        0 => (v, t, p),
        1 => (q, v, p),
        2 => (p, v, t),
        3 => (p, q, v),
        4 => (t, p, v),
        _ => (v, p, q),
    };
    [(r * 255.0) as u8, (g * 255.0) as u8, (b * 255.0) as u8]
}

/// The colour of a flow vector: hue from its ground-plane direction, brightness from its length (full at `full` m).
pub fn flow_colour(f: [f32; 3], full: f32) -> [u8; 3] {
    let len = (f[0] * f[0] + f[1] * f[1]).sqrt();
    let hue = f[1].atan2(f[0]) / std::f32::consts::TAU;
    hsv(hue, 1.0, (0.25 + 0.75 * (len / full)).min(1.0))
}

pub struct Canvas {
    pub img: RgbImage,
    pub view: View,
}

impl Canvas {
    pub fn new(view: View) -> Canvas {
        let (w, h) = view.size();
        Canvas { img: RgbImage::from_pixel(w, h, Rgb([12, 12, 16])), view }
    }

    fn put(&mut self, px: i64, py: i64, c: [u8; 3]) {
        if px >= 0 && py >= 0 && (px as u32) < self.img.width() && (py as u32) < self.img.height() {
            self.img.put_pixel(px as u32, py as u32, Rgb(c));
        }
    }

    pub fn point(&mut self, x: f32, y: f32, c: [u8; 3]) {
        let (px, py) = self.view.pixel(x, y);
        self.put(px as i64, py as i64, c);
    }

    pub fn line(&mut self, a: (f32, f32), b: (f32, f32), c: [u8; 3]) {
        let (pa, pb) = (self.view.pixel(a.0, a.1), self.view.pixel(b.0, b.1));
        let steps = ((pb.0 - pa.0).abs().max((pb.1 - pa.1).abs()).ceil() as usize).max(1);
        for k in 0..=steps {
            let t = k as f32 / steps as f32;
            self.put((pa.0 + (pb.0 - pa.0) * t) as i64, (pa.1 + (pb.1 - pa.1) * t) as i64, c);
        }
    }

    /// A box (x, y, z, l, w, h, yaw) as a rotated outline with a tick to its front.
    pub fn rotated_box(&mut self, b: &[f32; 7], c: [u8; 3]) {
        let (s, co) = b[6].sin_cos();
        let corner = |u: f32, v: f32| (b[0] + u * co - v * s, b[1] + u * s + v * co);
        let (hl, hw) = (0.5 * b[3], 0.5 * b[4]);
        let k = [corner(hl, hw), corner(-hl, hw), corner(-hl, -hw), corner(hl, -hw)];
        for i in 0..4 {
            self.line(k[i], k[(i + 1) % 4], c);
        }
        self.line((b[0], b[1]), corner(hl, 0.0), c);
    }

    /// The HSV wheel (radius r pixels) with its centre at pixel (cx, cy).
    pub fn wheel(&mut self, cx: i64, cy: i64, r: i64) {
        for dy in -r..=r {
            for dx in -r..=r {
                let d = ((dx * dx + dy * dy) as f32).sqrt();
                if d <= r as f32 {
                    // Image up is +x and left is +y: a flow (fx, fy) points to (-fy, -fx) in pixels.
                    let (fx, fy) = (-dy as f32, -dx as f32);
                    self.put(cx + dx, cy + dy, hsv(fy.atan2(fx) / std::f32::consts::TAU, d / r as f32, 1.0));
                }
            }
        }
    }
}
