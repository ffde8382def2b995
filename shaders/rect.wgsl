// fragment: only valid inside a shader that includes it (it reads p.one).
// Rotated rectangles in BEV: corners, and the exact intersection area by
// Sutherland-Hodgman clipping (shared by boxes.wgsl and anchors.wgsl).
// Includers declare `p.one` (a uniform 1.0): multiplying by it keeps the
// compiler from fusing products into FMAs, so the GPU rounds like the CPU
// reference in src/ops/boxes.rs.

const MAXV: u32 = 12u;  // clip buffer slots (a clip of 8 vertices yields at most 9 entries; slack)

// Corners counter-clockwise: (l/2, w/2), (-l/2, w/2), (-l/2, -w/2), (l/2, -w/2) rotated by yaw.
struct Rect {
    c: array<vec2<f32>, 4>,
    area: f32,
}

fn rect(x: f32, y: f32, l: f32, w: f32, yaw: f32) -> Rect {
    let cs = cos(yaw);
    let sn = sin(yaw);
    var r: Rect;
    let hx = array<f32, 4>(0.5 * l, -0.5 * l, -0.5 * l, 0.5 * l);
    let hy = array<f32, 4>(0.5 * w, 0.5 * w, -0.5 * w, -0.5 * w);
    for (var k = 0u; k < 4u; k = k + 1u) {
        r.c[k] = vec2<f32>(x + ((hx[k] * cs) * p.one - (hy[k] * sn) * p.one), y + ((hx[k] * sn) * p.one + (hy[k] * cs) * p.one));
    }
    // Invalid (a size not positive, a value not finite): area 0, IoU 0.
    let finite = is_finite(x) & is_finite(y) & is_finite(yaw) & is_finite(l) & is_finite(w);
    r.area = select(0.0, l * w, finite & (l > 0.0) & (w > 0.0));
    return r;
}

fn cross2(a: vec2<f32>, b: vec2<f32>) -> f32 {
    return (a.x * b.y) * p.one - (a.y * b.x) * p.one;
}

var<private> poly: array<vec2<f32>, MAXV>;
var<private> tmp: array<vec2<f32>, MAXV>;

// Area of a ∩ b: a clipped by the four edges of b (inside = left of the
// edge, inclusive). Its loops run at most LOOPS_PER_CLIP iterations (4 + 4
// edges x (8 vertices + 9 copies) + 8): NMS budgets them against llvmpipe's
// loop limiter. (A loop-free version with runtime slot indices made NMS of
// 4096 boxes 3x slower on llvmpipe: 318 against 97 ms.)
fn intersection_area(a: Rect, b: Rect) -> f32 {
    if ((a.area <= 0.0) | (b.area <= 0.0)) { return 0.0; }
    var n = 4u;
    for (var k = 0u; k < 4u; k = k + 1u) { poly[k] = a.c[k]; }
    for (var e = 0u; e < 4u; e = e + 1u) {
        let e0 = b.c[e];
        let e1 = b.c[(e + 1u) % 4u];
        let dir = e1 - e0;
        var m = 0u;
        for (var k = 0u; k < n; k = k + 1u) {
            let cur = poly[k];
            let nxt = poly[(k + 1u) % n];
            let sc = cross2(dir, cur - e0);
            let sn = cross2(dir, nxt - e0);
            if (sc >= 0.0) {
                tmp[min(m, MAXV - 1u)] = cur;
                m = m + 1u;
            }
            if ((sc >= 0.0) != (sn >= 0.0)) {
                let t = sc / (sc - sn);
                tmp[min(m, MAXV - 1u)] = cur + (nxt - cur) * t;
                m = m + 1u;
            }
        }
        n = min(m, 8u);
        for (var k = 0u; k < n; k = k + 1u) { poly[k] = tmp[k]; }
        if (n == 0u) { return 0.0; }
    }
    // Eight terms (0 past the last vertex) in a fixed order, as the CPU reference.
    var t = array<f32, 8>(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for (var k = 0u; k < n; k = k + 1u) {
        t[min(k, 7u)] = cross2(poly[k], poly[(k + 1u) % n]);
    }
    let s = ((((t[0] + t[1]) + t[2]) + t[3]) + ((t[4] + t[5]) + t[6])) + t[7];
    return abs(0.5 * s);
}

fn iou_of(inter: f32, area_a: f32, area_b: f32) -> f32 {
    let uni = area_a + area_b - inter;
    return select(0.0, inter / uni, uni > 0.0);
}

