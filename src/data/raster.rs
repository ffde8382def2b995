//! A CPU triangle rasteriser for the synthetic RGB-D views: a z-buffer over
//! pinhole pixels, giving per pixel the depth (metres along the optical
//! axis), the instance id, the vertex colour (interpolated perspective-
//! correctly) and the face normal in the camera frame. Shading and sensor
//! effects are the caller's (`rgbd_sim`).
//!
//! Conventions match `unproject_depth`: the centre of pixel (u, v) (column,
//! row) is the image point (u, v), i.e. u = fx x / z + cx. A pixel is
//! covered when its centre lies inside the triangle or on a top-left edge
//! (so two triangles sharing an edge never both cover a pixel). Triangles
//! with a vertex nearer than NEAR are dropped, not clipped: scene geometry
//! is split finely enough (the table is a grid) that only pieces outside
//! the view are lost. Rows are split over threads; each thread runs every
//! triangle over its own rows, so the result does not depend on the thread
//! count (ties in depth go to the triangle drawn first).

use super::mesh::Mesh;
use glam::{Mat3, Vec3};

/// The nearest depth drawn (m).
pub const NEAR: f32 = 0.05;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pinhole {
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
    pub width: usize,
    pub height: usize,
}

impl Pinhole {
    /// BOP's cam_K, row-major.
    pub fn k(&self) -> [f64; 9] {
        [self.fx as f64, 0.0, self.cx as f64, 0.0, self.fy as f64, self.cy as f64, 0.0, 0.0, 1.0]
    }
}

/// A mesh placed in the camera frame: x_cam = r x_model + t.
pub struct Placed<'a> {
    pub mesh: &'a Mesh,
    pub r: Mat3,
    pub t: Vec3,
    /// Written into `Frame::ids` (0 means background: use 1..).
    pub id: u16,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub width: usize,
    pub height: usize,
    /// Metres; 0 where nothing was drawn.
    pub depth: Vec<f32>,
    pub ids: Vec<u16>,
    /// Linear RGB in [0, 1] (the vertex colours' sRGB values / 255).
    pub albedo: Vec<[f32; 3]>,
    /// Unit face normal in the camera frame, facing the camera.
    pub normal: Vec<[f32; 3]>,
}

struct Tri {
    /// Screen x, y and camera z of the three corners.
    p: [[f32; 3]; 3],
    c: [[f32; 3]; 3],
    n: [f32; 3],
    id: u16,
}

fn project(cam: &Pinhole, placed: &[Placed]) -> Vec<Tri> {
    let mut tris = Vec::new();
    for pl in placed {
        let v: Vec<Vec3> = pl.mesh.vertices.iter().map(|&x| pl.r * Vec3::from(x) + pl.t).collect();
        for f in &pl.mesh.faces {
            let [a, b, c] = f.map(|i| v[i as usize]);
            if a.z < NEAR || b.z < NEAR || c.z < NEAR {
                continue;
            }
            let mut n = (b - a).cross(c - a);
            if n.length_squared() < 1e-20 {
                continue;
            }
            // Facing the camera (no culling: thin open surfaces show both sides).
            if n.dot(a) > 0.0 {
                n = -n;
            }
            let s = |p: Vec3| [cam.fx * p.x / p.z + cam.cx, cam.fy * p.y / p.z + cam.cy, p.z];
            let col = |i: u32| pl.mesh.colors.get(i as usize).map_or([0.6; 3], |c| c.map(|x| x as f32 / 255.0));
            tris.push(Tri {
                p: [s(a), s(b), s(c)],
                c: [col(f[0]), col(f[1]), col(f[2])],
                n: n.normalize().into(),
                id: pl.id,
            });
        }
    }
    tris
}

/// Edge function: twice the signed area of (a, b, p).
fn edge(a: [f32; 3], b: [f32; 3], px: f32, py: f32) -> f32 {
    (b[0] - a[0]) * (py - a[1]) - (b[1] - a[1]) * (px - a[0])
}

/// Top-left rule for an edge a -> b of a triangle of positive orientation.
fn top_left(a: [f32; 3], b: [f32; 3]) -> bool {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    (dy == 0.0 && dx > 0.0) || dy < 0.0
}

fn draw_rows(cam: &Pinhole, tris: &[Tri], rows: std::ops::Range<usize>, out: &mut FrameRows) {
    let w = cam.width;
    for t in tris {
        let [mut a, mut b, c] = t.p;
        let (mut ca, mut cb, cc) = (t.c[0], t.c[1], t.c[2]);
        let area = edge(a, b, c[0], c[1]);
        if area == 0.0 {
            continue;
        }
        if area < 0.0 {
            std::mem::swap(&mut a, &mut b);
            std::mem::swap(&mut ca, &mut cb);
        }
        let area = area.abs();
        let x0 = a[0].min(b[0]).min(c[0]).ceil().max(0.0) as usize;
        let x1 = (a[0].max(b[0]).max(c[0]).floor() as i64).min(w as i64 - 1);
        let y0 = (a[1].min(b[1]).min(c[1]).ceil().max(0.0) as usize).max(rows.start);
        let y1 = (a[1].max(b[1]).max(c[1]).floor() as i64).min(rows.end as i64 - 1);
        if x1 < 0 || y1 < 0 || x0 as i64 > x1 || y0 as i64 > y1 {
            continue;
        }
        let (tl0, tl1, tl2) = (top_left(b, c), top_left(c, a), top_left(a, b));
        for y in y0..=y1 as usize {
            for x in x0..=x1 as usize {
                let (px, py) = (x as f32, y as f32);
                let (w0, w1, w2) = (edge(b, c, px, py), edge(c, a, px, py), edge(a, b, px, py));
                let inside = |e: f32, tl: bool| e > 0.0 || (e == 0.0 && tl);
                if !(inside(w0, tl0) && inside(w1, tl1) && inside(w2, tl2)) {
                    continue;
                }
                // Perspective-correct: interpolate 1/z and attributes / z.
                let (l0, l1, l2) = (w0 / area, w1 / area, w2 / area);
                let iz = l0 / a[2] + l1 / b[2] + l2 / c[2];
                let z = 1.0 / iz;
                let i = (y - rows.start) * w + x;
                if out.depth[i] != 0.0 && z >= out.depth[i] {
                    continue;
                }
                out.depth[i] = z;
                out.ids[i] = t.id;
                out.albedo[i] = [0, 1, 2].map(|k| (l0 * ca[k] / a[2] + l1 * cb[k] / b[2] + l2 * cc[k] / c[2]) * z);
                out.normal[i] = t.n;
            }
        }
    }
}

struct FrameRows {
    depth: Vec<f32>,
    ids: Vec<u16>,
    albedo: Vec<[f32; 3]>,
    normal: Vec<[f32; 3]>,
}

impl FrameRows {
    fn new(n: usize) -> FrameRows {
        FrameRows { depth: vec![0.0; n], ids: vec![0; n], albedo: vec![[0.0; 3]; n], normal: vec![[0.0; 3]; n] }
    }
}

/// Draws every placed mesh into a fresh frame, on `threads` threads.
pub fn rasterize(cam: &Pinhole, placed: &[Placed], threads: usize) -> Frame {
    let tris = project(cam, placed);
    let (w, h) = (cam.width, cam.height);
    let threads = threads.clamp(1, h.max(1));
    let band = h.div_ceil(threads);
    let parts: Vec<FrameRows> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads)
            .map(|k| {
                let rows = (k * band).min(h)..((k + 1) * band).min(h);
                let tris = &tris;
                s.spawn(move || {
                    let mut out = FrameRows::new(rows.len() * w);
                    draw_rows(cam, tris, rows, &mut out);
                    out
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().expect("a raster thread panicked")).collect()
    });
    let mut f = Frame {
        width: w,
        height: h,
        depth: Vec::with_capacity(w * h),
        ids: Vec::with_capacity(w * h),
        albedo: Vec::with_capacity(w * h),
        normal: Vec::with_capacity(w * h),
    };
    for p in parts {
        f.depth.extend(p.depth);
        f.ids.extend(p.ids);
        f.albedo.extend(p.albedo);
        f.normal.extend(p.normal);
    }
    f
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::shapes::cuboid;

    fn cam() -> Pinhole {
        Pinhole { fx: 100.0, fy: 100.0, cx: 31.5, cy: 23.5, width: 64, height: 48 }
    }

    #[test]
    fn a_box_facing_the_camera_has_its_depth_extent_and_colour() {
        let m = cuboid([0.2, 0.2, 0.2], 2, |_| [255, 0, 0]);
        let placed = [Placed { mesh: &m, r: Mat3::IDENTITY, t: Vec3::new(0.0, 0.0, 1.0), id: 3 }];
        let f = rasterize(&cam(), &placed, 2);
        // The near face is at z = 0.9, spanning x in +-0.1: +-11.1 px around the centre.
        let covered: Vec<usize> = (0..64).filter(|&x| f.ids[24 * 64 + x] == 3).collect();
        assert_eq!(covered.len(), 22, "{covered:?}");
        let i = 24 * 64 + 32;
        assert!((f.depth[i] - 0.9).abs() < 1e-5);
        assert_eq!(f.albedo[i], [1.0, 0.0, 0.0]);
        assert!((Vec3::from(f.normal[i]) - Vec3::new(0.0, 0.0, -1.0)).length() < 1e-5);
        assert_eq!(f.ids[0], 0);
        assert_eq!(f.depth[0], 0.0);
    }

    #[test]
    fn nearer_wins_and_threads_do_not_change_the_picture() {
        let a = cuboid([0.3, 0.3, 0.1], 3, |_| [0, 255, 0]);
        let b = cuboid([0.1, 0.1, 0.1], 3, |_| [0, 0, 255]);
        let placed = [
            Placed { mesh: &a, r: Mat3::from_rotation_y(0.3), t: Vec3::new(0.0, 0.0, 1.5), id: 1 },
            Placed { mesh: &b, r: Mat3::from_rotation_x(0.5), t: Vec3::new(0.05, 0.0, 1.0), id: 2 },
        ];
        let one = rasterize(&cam(), &placed, 1);
        assert_eq!(one, rasterize(&cam(), &placed, 3));
        let i = 24 * 64 + 35;
        assert_eq!(one.ids[i], 2, "the small box in front covers the big one");
        // No pixel is missed or drawn twice along shared edges: the big box's silhouette is solid.
        let row: Vec<u16> = (24..40).map(|x| one.ids[30 * 64 + x]).collect();
        assert!(row.iter().all(|&id| id != 0), "{row:?}");
    }
}
