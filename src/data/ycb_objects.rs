//! The object catalogue of the synthetic MV-YCB-like scenes (dissertation
//! sec. 4.6.1): the 21 objects of YCB-Video, under their BOP ids and names,
//! as procedural meshes of about their real size. No YCB scan can be
//! downloaded here, so each is built from boxes, surfaces of revolution and
//! tubes, coloured per vertex so that the texture breaks or keeps the
//! shape's symmetry as YCB's does: the labelled cans, the printed boxes, the
//! mug and the tapered banana have none; the bowl and the marker are
//! continuous about their axis; the clamps have one 180-degree turn; the
//! wood block (square cross-section) and the foam brick are plain boxes
//! (their rotation group follows from their extents, `box_symmetries`).
//! FixCam, WiggleCam and MovingCam use the 11 non-symmetric objects of
//! `FIXCAM_OBJECTS` (the dissertation does not list which 11: ours);
//! SymMovCam draws from all of them. After the YCB set, id 22 is a real
//! scan: the Stanford bunny (`scanned_meshes`), non-symmetric, in scenes
//! that ask for it (`synth-rgbd --objects`, and SymMovCam's draws).
//!
//! Keypoints (PVN3D): 8 by farthest-point sampling over the mesh vertices,
//! seeded by the model centre (the origin: every model is centred on its
//! bounding box), plus the centre itself.

use super::mesh::Mesh;
use super::shapes::{BoxPoint, Cap, Rgb, centred, cuboid, cylinder, lathe, transformed, tube};
use glam::{Mat3, Vec3};
use std::f32::consts::{FRAC_PI_2, PI};

/// A proper rotation (row-major 3x3) and translation (model units) that maps the model onto itself.
#[derive(Clone, Debug, PartialEq)]
pub struct DiscreteSymmetry {
    pub rotation: [f32; 9],
    pub translation: [f32; 3],
}

/// Every rotation about `axis` through `offset` maps the model onto itself.
#[derive(Clone, Debug, PartialEq)]
pub struct ContinuousSymmetry {
    pub axis: [f32; 3],
    pub offset: [f32; 3],
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct Symmetries {
    pub discrete: Vec<DiscreteSymmetry>,
    pub continuous: Vec<ContinuousSymmetry>,
}

impl Symmetries {
    pub fn is_symmetric(&self) -> bool {
        !self.discrete.is_empty() || !self.continuous.is_empty()
    }
}

pub struct CatalogObject {
    /// The BOP / YCB-Video object id (1..21; 22 the scanned bunny).
    pub id: u32,
    pub name: &'static str,
    /// Metres, centred on its bounding box.
    pub mesh: Mesh,
    pub symmetries: Symmetries,
}

/// The 11 non-symmetric objects of the FixCam, WiggleCam and MovingCam presets.
pub const FIXCAM_OBJECTS: [u32; 11] = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 14];
/// Object ids of the catalogue: YCB-Video's 21, then the scanned meshes.
pub const ALL_OBJECTS: std::ops::RangeInclusive<u32> = 1..=22;
/// The Stanford bunny's id.
pub const BUNNY: u32 = 22;
pub const KEYPOINTS: usize = 8;

/// The non-identity rotations of the cube group that map a plain box of
/// `size` onto itself (D2 for three different extents, D4 for two equal).
pub fn box_symmetries(size: [f32; 3]) -> Vec<DiscreteSymmetry> {
    let mut out = Vec::new();
    for perm in [[0, 1, 2], [0, 2, 1], [1, 0, 2], [1, 2, 0], [2, 0, 1], [2, 1, 0]] {
        for signs in 0..8 {
            let mut r = [0.0f32; 9];
            for row in 0..3 {
                r[row * 3 + perm[row]] = if signs >> row & 1 == 1 { -1.0 } else { 1.0 };
            }
            let det = Mat3::from_cols_array(&r).determinant();
            let identity = r == [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
            let keeps_extents = (0..3).all(|row| (size[row] - size[perm[row]]).abs() < 1e-6);
            if det > 0.0 && !identity && keeps_extents {
                out.push(DiscreteSymmetry { rotation: r, translation: [0.0; 3] });
            }
        }
    }
    out
}

fn rgb(hex: u32) -> Rgb {
    [(hex >> 16) as u8, (hex >> 8) as u8, hex as u8]
}

/// A printed box: each face its own colour, a logo disc off-centre on the
/// front (+y) face and a text band on the +x side, so no rotation keeps it.
fn printed_box(size: [f32; 3], faces: [u32; 6], logo: u32, band: u32) -> Mesh {
    cuboid(size, 12, |p: BoxPoint| {
        let base = rgb(faces[p.face]);
        let (du, dv) = (p.u - 0.32, p.v - 0.64);
        match p.face {
            2 if du * du + dv * dv < 0.04 => rgb(logo),
            0 if (0.12..0.3).contains(&p.v) => rgb(band),
            _ => base,
        }
    })
}

/// A can with a label: the label's upper and lower halves differ and a
/// logo panel covers 70 degrees of it, so no rotation keeps it; metal caps.
fn labelled_can(radius: f32, height: f32, upper: u32, lower: u32, logo: u32) -> Mesh {
    cylinder(radius, height, 48, 12, |t, h, cap| match cap {
        Cap::Top => rgb(0xb8b8c0),
        Cap::Bottom => rgb(0x8a8a90),
        Cap::Side if (0.3..1.5).contains(&t) && (0.3..0.75).contains(&h) => rgb(logo),
        Cap::Side if h > 0.5 => rgb(upper),
        Cap::Side => rgb(lower),
    })
}

/// A plain cylinder of one colour about z, its +z cap another colour (a marker): continuous about z.
fn marker(radius: f32, length: f32, body: u32, cap: u32) -> Mesh {
    cylinder(radius, length, 32, 8, |_, h, c| if c == Cap::Top || h > 0.85 { rgb(cap) } else { rgb(body) })
}

/// A thin-walled open bowl of one colour (revolution: continuous about z).
fn bowl() -> Mesh {
    let (r, depth, wall) = (0.08, 0.055, 0.006);
    let mut profile = Vec::new();
    // Outside from the bottom centre up to the rim, then the inside back down.
    for i in 0..=10 {
        let a = i as f32 / 10.0 * FRAC_PI_2;
        profile.push((r * a.sin().max(0.0) * 0.95 + 0.004 * (i > 0) as u8 as f32, depth * (1.0 - a.cos())));
    }
    profile[0].0 = 0.0;
    for i in (0..=10).rev() {
        let a = i as f32 / 10.0 * FRAC_PI_2;
        profile.push(((r - wall) * a.sin() * 0.95, wall + (depth - wall) * (1.0 - a.cos())));
    }
    lathe(&profile, 48, |_, _| rgb(0xc23b22))
}

/// A mug: an open cylinder with a floor, a handle on +x and a logo on -x.
fn mug() -> Mesh {
    let (r, h, wall) = (0.04, 0.085, 0.005);
    let profile =
        [(0.0, 0.0), (r, 0.0), (r, h * 0.5), (r, h), (r - wall, h), (r - wall, h * 0.5), (r - wall, wall), (0.0, wall)];
    let mut m = lathe(&profile, 48, |t, k| {
        if (2.6..3.7).contains(&t) && (1..=3).contains(&k) { rgb(0xf2f2f2) } else { rgb(0xb03030) }
    });
    let path: Vec<Vec3> = (0..=12)
        .map(|i| {
            let a = -FRAC_PI_2 + PI * i as f32 / 12.0;
            Vec3::new(r + 0.022 * a.cos(), 0.0, h * 0.5 + 0.028 * a.sin())
        })
        .collect();
    m.append(&tube(&path, &[0.006; 13], 12, |_, _| rgb(0xb03030)));
    m
}

/// A banana: a tapered arc, thick at the stem end (brown), thin and dark at the tip.
fn banana() -> Mesh {
    let n = 16;
    let path: Vec<Vec3> = (0..=n)
        .map(|i| {
            let a = -0.9 + 1.8 * i as f32 / n as f32;
            Vec3::new(0.11 * a.sin(), 0.11 * (1.0 - a.cos()), 0.0)
        })
        .collect();
    let radii: Vec<f32> = (0..=n)
        .map(|i| {
            let s = i as f32 / n as f32;
            0.004 + 0.017 * (PI * s).sin().max(0.0).powf(0.6) * (1.0 - 0.35 * s)
        })
        .collect();
    tube(&path, &radii, 16, |k, _| match k {
        0 | 1 => rgb(0x5a4020),
        k if k >= n - 1 => rgb(0x303018),
        _ => rgb(0xe8d040),
    })
}

/// A C2 clamp: a Z-shaped plate (two jaws pointing opposite ways), one colour,
/// so the half turn about z keeps it and nothing else does.
fn clamp(scale: f32, color: u32) -> Mesh {
    let c = |_: BoxPoint| rgb(color);
    let t = 0.018 * scale;
    let mut m = cuboid([0.11 * scale, t, t], 4, c);
    for s in [1.0, -1.0] {
        let jaw = cuboid([t, 0.07 * scale, t], 4, c);
        m.append(&transformed(&jaw, Mat3::IDENTITY, Vec3::new(s * 0.046 * scale, s * 0.026 * scale, 0.0)));
    }
    m
}

fn object(id: u32) -> (&'static str, Mesh, Symmetries) {
    let none = Symmetries::default();
    let about_z = || Symmetries {
        discrete: vec![],
        continuous: vec![ContinuousSymmetry { axis: [0.0, 0.0, 1.0], offset: [0.0; 3] }],
    };
    match id {
        1 => ("master_chef_can", labelled_can(0.051, 0.14, 0x1f4fa0, 0x2a6ad0, 0xe0c020), none),
        2 => (
            "cracker_box",
            printed_box(
                [0.16, 0.06, 0.21],
                [0xc02020, 0xa01818, 0xe04040, 0xffd040, 0xf0f0f0, 0x802020],
                0xffe060,
                0x2030a0,
            ),
            none,
        ),
        3 => (
            "sugar_box",
            printed_box(
                [0.09, 0.045, 0.175],
                [0xf0e050, 0xd8c840, 0xfafafa, 0x40a040, 0x3050c0, 0xe0e0e0],
                0x2050c0,
                0xd02020,
            ),
            none,
        ),
        4 => ("tomato_soup_can", labelled_can(0.034, 0.10, 0xd02020, 0xf4f4f4, 0xe8c040), none),
        5 => {
            let mut m = cuboid([0.095, 0.058, 0.16], 8, |p| {
                if p.face == 2 && p.v > 0.4 && p.v < 0.8 { rgb(0x6a4010) } else { rgb(0xf0c020) }
            });
            let cap = cylinder(0.013, 0.035, 24, 2, |_, _, _| rgb(0xe8a010));
            m.append(&transformed(&cap, Mat3::IDENTITY, Vec3::new(0.025, 0.0, 0.0975)));
            ("mustard_bottle", m, none)
        }
        6 => ("tuna_fish_can", labelled_can(0.043, 0.033, 0x2050a0, 0x2050a0, 0xf0f0f0), none),
        7 => (
            "pudding_box",
            printed_box(
                [0.11, 0.089, 0.035],
                [0x7a4a2a, 0x5a3a20, 0xe8e0d0, 0x6a3a1a, 0x8a5a3a, 0x4a2a10],
                0xf0e0a0,
                0x203080,
            ),
            none,
        ),
        8 => (
            "gelatin_box",
            printed_box(
                [0.085, 0.07, 0.028],
                [0xd04080, 0xb03060, 0xf4f4f4, 0xe060a0, 0xa02050, 0xf0c0d0],
                0xffffff,
                0x3040a0,
            ),
            none,
        ),
        9 => (
            "potted_meat_can",
            printed_box(
                [0.10, 0.058, 0.083],
                [0x3060b0, 0x204080, 0xe8e020, 0xf0f0f0, 0xb0b0b8, 0x909098],
                0xd03030,
                0xf0f0f0,
            ),
            none,
        ),
        10 => ("banana", banana(), none),
        11 => {
            let profile = [(0.0, 0.0), (0.06, 0.0), (0.07, 0.08), (0.065, 0.17), (0.055, 0.2), (0.0, 0.2)];
            let mut m = lathe(&profile, 40, |_, k| if k == 3 { rgb(0x3070d0) } else { rgb(0x2858b0) });
            let path: Vec<Vec3> = (0..=10)
                .map(|i| {
                    let a = -FRAC_PI_2 + PI * i as f32 / 10.0;
                    Vec3::new(0.068 + 0.035 * a.cos(), 0.0, 0.11 + 0.05 * a.sin())
                })
                .collect();
            m.append(&tube(&path, &[0.009; 11], 10, |_, _| rgb(0x2858b0)));
            let spout = cuboid([0.03, 0.025, 0.02], 2, |_| rgb(0x2858b0));
            m.append(&transformed(&spout, Mat3::IDENTITY, Vec3::new(-0.07, 0.0, 0.19)));
            ("pitcher_base", m, none)
        }
        12 => {
            let mut m = cuboid([0.10, 0.065, 0.20], 10, |p| {
                if p.face == 2 && p.v > 0.3 && p.v < 0.6 { rgb(0x2070d0) } else { rgb(0xf4f4f4) }
            });
            let cap = cylinder(0.018, 0.05, 24, 2, |_, _, _| rgb(0x2040a0));
            m.append(&transformed(&cap, Mat3::IDENTITY, Vec3::new(-0.025, 0.0, 0.125)));
            ("bleach_cleanser", m, none)
        }
        13 => ("bowl", bowl(), about_z()),
        14 => ("mug", mug(), none),
        15 => {
            let mut m = cuboid([0.18, 0.06, 0.07], 6, |_| rgb(0x208040));
            let handle = cuboid([0.05, 0.055, 0.12], 4, |p| if p.face == 5 { rgb(0x202020) } else { rgb(0x1a6030) });
            m.append(&transformed(&handle, Mat3::from_rotation_y(0.25), Vec3::new(0.03, 0.0, -0.09)));
            let chuck = cylinder(0.017, 0.05, 24, 2, |_, _, _| rgb(0x303030));
            m.append(&transformed(&chuck, Mat3::from_rotation_y(FRAC_PI_2), Vec3::new(-0.115, 0.0, 0.01)));
            ("power_drill", m, none)
        }
        16 => {
            let size = [0.085, 0.085, 0.2];
            (
                "wood_block",
                cuboid(size, 8, |_| rgb(0xc8a060)),
                Symmetries { discrete: box_symmetries(size), continuous: vec![] },
            )
        }
        17 => {
            let mut m = cuboid([0.11, 0.018, 0.006], 4, |_| rgb(0xc0c0c8));
            for (y, r, n) in [(0.022, 0.02, 14), (-0.018, 0.014, 12)] {
                let path: Vec<Vec3> = (0..=n)
                    .map(|i| {
                        let a = i as f32 / n as f32 * 2.0 * PI;
                        Vec3::new(-0.075 + r * a.cos(), y * 0.5 + r * a.sin(), 0.0)
                    })
                    .collect();
                m.append(&tube(&path, &vec![0.004; n + 1], 8, |_, _| rgb(0x2050d0)));
            }
            ("scissors", m, none)
        }
        18 => ("large_marker", marker(0.009, 0.12, 0x202020, 0x202020), about_z()),
        19 => ("large_clamp", clamp(1.0, 0x303030), Symmetries { discrete: vec![half_turn_z()], continuous: vec![] }),
        20 => (
            "extra_large_clamp",
            clamp(1.4, 0x303030),
            Symmetries { discrete: vec![half_turn_z()], continuous: vec![] },
        ),
        21 => {
            let size = [0.05, 0.075, 0.065];
            (
                "foam_brick",
                cuboid(size, 6, |_| rgb(0xe05020)),
                Symmetries { discrete: box_symmetries(size), continuous: vec![] },
            )
        }
        // The module is compiled in and its parse is unit-tested (scanned_meshes), so this cannot fail at run time.
        BUNNY => ("stanford_bunny", super::scanned_meshes::stanford_bunny().expect("the shipped bunny parses"), none),
        _ => unreachable!("catalogue ids are 1..=22"),
    }
}

fn half_turn_z() -> DiscreteSymmetry {
    DiscreteSymmetry { rotation: [-1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0], translation: [0.0; 3] }
}

/// The catalogue object `id` (1..=22), None for any other id.
pub fn catalog_object(id: u32) -> Option<CatalogObject> {
    if !ALL_OBJECTS.contains(&id) {
        return None;
    }
    let (name, mesh, symmetries) = object(id);
    let mesh = centred(mesh);
    // Centring moves the frame, not the symmetries: every axis above passes
    // through the bounding-box centre already (the bowl's and marker's z axis,
    // the clamps' and boxes' origin), so they hold in the centred frame too.
    Some(CatalogObject { id, name, mesh, symmetries })
}

/// PVN3D's keypoints: `KEYPOINTS` by farthest-point sampling over the
/// vertices starting from the centre, then the centre (last).
pub fn keypoints(mesh: &Mesh, centre: [f32; 3]) -> Vec<[f32; 3]> {
    let mut out: Vec<[f32; 3]> =
        farthest_points(&mesh.vertices, centre, KEYPOINTS).into_iter().map(|i| mesh.vertices[i]).collect();
    out.push(centre);
    out
}

/// Farthest-point sampling as PVN3D seeds it: the first pick is the point
/// farthest from `centre`, each next one the point farthest from all picked
/// so far (squared distances in f32, ties to the lowest index); `count`
/// indices, fewer when there are fewer points. SIFT-FPS runs the same
/// sampling over its detections (`sift_fps`).
pub fn farthest_points(points: &[[f32; 3]], centre: [f32; 3], count: usize) -> Vec<usize> {
    let c = Vec3::from(centre);
    let pts: Vec<Vec3> = points.iter().map(|&v| Vec3::from(v)).collect();
    let mut dist: Vec<f32> = pts.iter().map(|p| p.distance_squared(c)).collect();
    let mut out = Vec::with_capacity(count.min(pts.len()));
    for _ in 0..count.min(pts.len()) {
        // Ties to the lowest index, so the choice is deterministic.
        let (best, _) =
            dist.iter().enumerate().fold((0, -1.0f32), |(bi, bd), (i, &d)| if d > bd { (i, d) } else { (bi, bd) });
        out.push(best);
        for (d, p) in dist.iter_mut().zip(&pts) {
            *d = d.min(p.distance_squared(pts[best]));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_groups_have_the_expected_orders() {
        assert_eq!(box_symmetries([1.0, 2.0, 3.0]).len(), 3, "D2");
        assert_eq!(box_symmetries([1.0, 1.0, 3.0]).len(), 7, "D4");
        assert_eq!(box_symmetries([1.0, 1.0, 1.0]).len(), 23, "the cube's rotations");
    }

    #[test]
    fn catalogue_has_the_ycb_roles_and_symmetries() {
        let objs: Vec<CatalogObject> = ALL_OBJECTS.map(|i| catalog_object(i).unwrap()).collect();
        let sym: Vec<u32> = objs.iter().filter(|o| o.symmetries.is_symmetric()).map(|o| o.id).collect();
        assert_eq!(sym, vec![13, 16, 18, 19, 20, 21], "YCB-Video's symmetric objects");
        assert!(FIXCAM_OBJECTS.iter().all(|&i| !objs[i as usize - 1].symmetries.is_symmetric()));
        for o in &objs {
            let (lo, hi) = o.mesh.bounds();
            for a in 0..3 {
                assert!((lo[a] + hi[a]).abs() < 1e-5, "{} is centred", o.name);
                assert!(hi[a] - lo[a] > 0.005 && hi[a] - lo[a] < 0.3, "{} is object-sized: {lo:?} {hi:?}", o.name);
            }
            assert_eq!(o.mesh.colors.len(), o.mesh.vertices.len());
            assert!(o.mesh.vertices.iter().flatten().all(|x| x.is_finite()), "{} has a non-finite vertex", o.name);
        }
        assert!(catalog_object(0).is_none() && catalog_object(23).is_none());
    }

    #[test]
    fn a_discrete_symmetry_maps_the_vertex_set_onto_itself() {
        for id in [16, 19, 21] {
            let o = catalog_object(id).unwrap();
            let r = Mat3::from_cols_array(&o.symmetries.discrete[0].rotation).transpose();
            let v: Vec<Vec3> = o.mesh.vertices.iter().map(|&p| Vec3::from(p)).collect();
            for p in &v {
                let q = r * *p;
                let nearest = v.iter().map(|w| w.distance(q)).fold(f32::INFINITY, f32::min);
                assert!(nearest < 1e-5, "{}: {p} maps to {q}, {nearest} from the nearest vertex", o.name);
            }
        }
    }

    #[test]
    fn keypoints_are_spread_vertices_then_the_centre() {
        let o = catalog_object(2).unwrap();
        let k = keypoints(&o.mesh, [0.0; 3]);
        assert_eq!(k.len(), KEYPOINTS + 1);
        assert_eq!(k[KEYPOINTS], [0.0; 3]);
        for (i, a) in k[..KEYPOINTS].iter().enumerate() {
            assert!(o.mesh.vertices.contains(a));
            for b in &k[i + 1..KEYPOINTS] {
                assert!(Vec3::from(*a).distance(Vec3::from(*b)) > 0.03, "FPS spreads the keypoints");
            }
        }
    }
}
