//! Rotations (f64, row-major 3x3) for the symmetry search: Rodrigues'
//! formula, distances between rotations and between axes, the closure of a
//! set of rotations into the group they generate, and BOP's 4x4 form.

pub type Mat3 = [[f64; 3]; 3];

pub const IDENTITY: Mat3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

pub fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

pub fn unit(a: [f64; 3]) -> [f64; 3] {
    let n = dot(a, a).sqrt();
    a.map(|x| x / n)
}

/// The rotation by `angle` about the unit `axis` (right hand).
pub fn rodrigues(axis: [f64; 3], angle: f64) -> Mat3 {
    let [x, y, z] = unit(axis);
    let (s, c) = angle.sin_cos();
    let v = 1.0 - c;
    [
        [c + x * x * v, x * y * v - z * s, x * z * v + y * s],
        [y * x * v + z * s, c + y * y * v, y * z * v - x * s],
        [z * x * v - y * s, z * y * v + x * s, c + z * z * v],
    ]
}

pub fn mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut out = [[0.0; 3]; 3];
    for (r, row) in out.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = (0..3).map(|k| a[r][k] * b[k][c]).sum();
        }
    }
    out
}

pub fn apply(r: &Mat3, p: [f64; 3]) -> [f64; 3] {
    [dot(r[0], p), dot(r[1], p), dot(r[2], p)]
}

/// The rotation angle of `r` (radians, 0..pi).
pub fn angle_of(r: &Mat3) -> f64 {
    ((r[0][0] + r[1][1] + r[2][2] - 1.0) / 2.0).clamp(-1.0, 1.0).acos()
}

/// The angle of the rotation that takes `a` to `b` (radians).
pub fn rotation_distance(a: &Mat3, b: &Mat3) -> f64 {
    let mut at_b = [[0.0; 3]; 3];
    for (r, row) in at_b.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = (0..3).map(|k| a[k][r] * b[k][c]).sum();
        }
    }
    angle_of(&at_b)
}

/// The angle between two axes as lines (the sign of an axis does not matter), degrees.
pub fn axis_angle_deg(a: [f64; 3], b: [f64; 3]) -> f64 {
    dot(unit(a), unit(b)).abs().min(1.0).acos().to_degrees()
}

/// The unit axis of a rotation that is not the identity, sign chosen so that its largest component is positive.
pub fn axis_of(r: &Mat3) -> [f64; 3] {
    let w = [r[2][1] - r[1][2], r[0][2] - r[2][0], r[1][0] - r[0][1]];
    let a = if dot(w, w) > 1e-12 {
        w
    } else {
        // A half turn: R + I = 2 a a^T; take its largest column.
        let cols: Vec<[f64; 3]> = (0..3).map(|c| [r[0][c], r[1][c], r[2][c]]).collect();
        let c = (0..3).max_by(|&i, &j| r[i][i].total_cmp(&r[j][j])).unwrap_or(0);
        let mut v = cols[c];
        v[c] += 1.0;
        v
    };
    canonical(unit(a))
}

/// `a` or `-a`, whichever has its largest-magnitude component positive.
pub fn canonical(a: [f64; 3]) -> [f64; 3] {
    let k = (0..3).max_by(|&i, &j| a[i].abs().total_cmp(&a[j].abs())).unwrap_or(0);
    if a[k] < 0.0 { a.map(|x| -x) } else { a }
}

pub fn transpose(a: &Mat3) -> Mat3 {
    [[a[0][0], a[1][0], a[2][0]], [a[0][1], a[1][1], a[2][1]], [a[0][2], a[1][2], a[2][2]]]
}

/// The group `generators` generate, one element per class of `same` (an
/// equivalence: rotations within a tolerance, or cosets of a continuous
/// subgroup): the identity first, then the generators in order, then
/// products in the order found. None when it would exceed `max` classes (the
/// generators do not form a finite group at this tolerance).
pub fn close_group(generators: &[Mat3], same: &dyn Fn(&Mat3, &Mat3) -> bool, max: usize) -> Option<Vec<Mat3>> {
    let mut group = vec![IDENTITY];
    let known = |g: &[Mat3], r: &Mat3| g.iter().any(|h| same(h, r));
    for r in generators {
        if !known(&group, r) {
            if group.len() == max {
                return None;
            }
            group.push(*r);
        }
    }
    let mut i = 0;
    while i < group.len() {
        for j in 0..=i {
            for r in [mul(&group[i], &group[j]), mul(&group[j], &group[i])] {
                if !known(&group, &r) {
                    if group.len() == max {
                        return None;
                    }
                    group.push(r);
                }
            }
        }
        i += 1;
    }
    Some(group)
}

/// Rotations within `tol` radians of each other.
pub fn within(tol: f64) -> impl Fn(&Mat3, &Mat3) -> bool {
    move |a, b| rotation_distance(a, b) < tol
}

/// Rotations that differ by a turn about `axis` (b = Z a with Z about the
/// axis, or within `tol` radians of that): one class per coset of the
/// continuous subgroup, as BOP composes a continuous axis with discrete ones.
pub fn same_coset(axis: [f64; 3], tol: f64) -> impl Fn(&Mat3, &Mat3) -> bool {
    move |a, b| {
        let z = mul(b, &transpose(a));
        angle_of(&z) < tol || axis_angle_deg(axis_of(&z), axis) < tol.to_degrees()
    }
}

/// Two 4x4 row-major rigid transforms composed: a after b.
pub fn compose(a: &[f64; 16], b: &[f64; 16]) -> [f64; 16] {
    let mut out = [0.0; 16];
    for r in 0..4 {
        for c in 0..4 {
            out[r * 4 + c] = (0..4).map(|k| a[r * 4 + k] * b[k * 4 + c]).sum();
        }
    }
    out
}

/// BOP's 4x4 row-major form of x -> R (x - c) + c: translation c - R c.
pub fn about_point(r: &Mat3, c: [f64; 3]) -> [f64; 16] {
    let rc = apply(r, c);
    let t = [c[0] - rc[0], c[1] - rc[1], c[2] - rc[2]];
    [
        r[0][0], r[0][1], r[0][2], t[0], r[1][0], r[1][1], r[1][2], t[1], r[2][0], r[2][1], r[2][2], t[2], 0.0, 0.0,
        0.0, 1.0,
    ]
}

/// The rotation part of a BOP 4x4 row-major matrix.
pub fn rotation_part(m: &[f64; 16]) -> Mat3 {
    [[m[0], m[1], m[2]], [m[4], m[5], m[6]], [m[8], m[9], m[10]]]
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    #[test]
    fn rodrigues_turns_x_to_y_about_z() {
        let r = rodrigues([0.0, 0.0, 2.0], FRAC_PI_2);
        let p = apply(&r, [1.0, 0.0, 0.0]);
        assert!((p[0]).abs() < 1e-15 && (p[1] - 1.0).abs() < 1e-15 && p[2].abs() < 1e-15, "{p:?}");
        assert!((angle_of(&r) - FRAC_PI_2).abs() < 1e-12);
        assert_eq!(axis_of(&r), [0.0, 0.0, 1.0]);
        let half = rodrigues([1.0, -1.0, 0.0], PI);
        let a = axis_of(&half);
        assert!(axis_angle_deg(a, [1.0, -1.0, 0.0]) < 1e-6, "{a:?}");
    }

    #[test]
    fn closures_have_the_orders_of_their_groups() {
        let z4 = rodrigues([0.0, 0.0, 1.0], FRAC_PI_2);
        let x2 = rodrigues([1.0, 0.0, 0.0], PI);
        let y2 = rodrigues([0.0, 1.0, 0.0], PI);
        let tight = within(1e-6);
        assert_eq!(close_group(&[x2, y2], &tight, 64).unwrap().len(), 4, "D2");
        assert_eq!(close_group(&[z4, x2], &tight, 64).unwrap().len(), 8, "D4");
        assert_eq!(close_group(&[z4], &tight, 64).unwrap().len(), 4, "C4");
        // Two half turns one radian apart generate no finite group (their product turns by 2 radians).
        let tilted = rodrigues([1f64.cos(), 1f64.sin(), 0.0], PI);
        assert!(close_group(&[x2, tilted], &within(1e-3), 64).is_none());
        // Modulo turns about z, half turns about any horizontal axes are one class: a cylinder's {I, flip}.
        let cosets = close_group(&[x2, tilted, z4], &same_coset([0.0, 0.0, 1.0], 1e-3), 64).unwrap();
        assert_eq!(cosets.len(), 2);
    }

    #[test]
    fn about_point_fixes_the_point() {
        let r = rodrigues([0.0, 0.0, 1.0], 1.0);
        let m = about_point(&r, [1.0, 2.0, 3.0]);
        let p = apply(&rotation_part(&m), [1.0, 2.0, 3.0]);
        for k in 0..3 {
            assert!((p[k] + m[4 * k + 3] - [1.0, 2.0, 3.0][k]).abs() < 1e-12);
        }
    }
}
