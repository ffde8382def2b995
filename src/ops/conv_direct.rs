//! Direct convolution kernels, generated per structure (kernel size,
//! stride, tile, weight layout): the conv family's kernels for the small
//! channel counts and small images of FusionVAE and the detection heads.
//!
//! Why: the vec4 kernels of conv.rs read shifted, padded copies of the input
//! (kw copies per convolution) and tile one image at a time. At 8-32
//! channels on 4x4 to 32x32 images the copies cost more than the
//! convolution, and most lanes idle on small images (a FusionVAE training
//! step spent 270 of 1250 ms in shift copies and 230 ms in 1x1-tile kernels).
//! These kernels read the input in place with bounds checks, fold the batch
//! into the pixel grid, and keep R output channels x P pixels per lane.
//!
//! - Forward (and every stride-1 transposed convolution, the input gradient
//!   of a stride-1 conv2d included): lanes run over groups of P consecutive
//!   output pixels of one row, batch and rows folded into one index; a
//!   workgroup's R output channels share every weight load (the address is
//!   the same on all lanes). Weights are addressed through strides, so the
//!   transposed, flipped weight of a conv_transpose2d is read in place.
//! - Weight gradient: lanes run over input channels, all lanes walk the
//!   same pixels (so the output gradient's loads are shared), each lane
//!   keeps R output channels x kh kw taps; the pixels are split into chunks
//!   over the grid's z and a second pass sums the chunks in a fixed order.
//!   Depthwise convolutions (one channel per group) put groups on the lanes.
//!
//! Every tile size and the structure live here once: the dispatch code and
//! the WGSL generator read the same `Tile`.

use super::fused::{Epilogue, division_magic};
use super::kernel::{Caps, Dispatch, LOOP_BUDGET, Slot, u32_of};
use super::uniforms::{ChunkSumParams, DirectConvParams, UniformBlock, wgsl_struct};
use crate::{Result, shape_err};
use std::fmt::Write;
use std::sync::Arc;

/// An "effective" convolution as the direct kernel computes it: input
/// [n, c_in, h, w], output [n, c_out, h_out, w_out], groups, and where the
/// weight of (output channel, input channel, tap) sits.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Direct {
    pub n: usize,
    pub c_in: usize,
    pub h: usize,
    pub w: usize,
    pub c_out: usize,
    pub h_out: usize,
    pub w_out: usize,
    pub kh: usize,
    pub kw: usize,
    pub stride: [usize; 2],
    pub pad: [usize; 2],
    pub groups: usize,
    /// Weight offset = group s_g + out_local s_out + in_local s_in + tap,
    /// with the taps reversed when `flip` (transposed convolutions).
    pub s_out: usize,
    pub s_in: usize,
    pub s_g: usize,
    pub flip: bool,
    /// Input dilation: the kernel reads the input as if s - 1 zeros sat
    /// between its pixels (a strided transposed convolution is the
    /// convolution of its zero-inserted input), with no zero-inserted copy.
    pub dilate: [usize; 2],
}

impl Direct {
    /// conv2d's own weight [O, C/g, kh, kw].
    #[allow(clippy::too_many_arguments)]
    pub fn conv(
        n: usize,
        c: usize,
        h: usize,
        w: usize,
        o: usize,
        kh: usize,
        kw: usize,
        ho: usize,
        wo: usize,
        stride: [usize; 2],
        pad: [usize; 2],
        groups: usize,
    ) -> Direct {
        let (cg, og, t) = (c / groups, o / groups, kh * kw);
        Direct {
            n,
            c_in: c,
            h,
            w,
            c_out: o,
            h_out: ho,
            w_out: wo,
            kh,
            kw,
            stride,
            pad,
            groups,
            s_out: cg * t,
            s_in: t,
            s_g: og * cg * t,
            flip: false,
            dilate: [1, 1],
        }
    }

    /// A transposed convolution of x [n, cin, h, w] with weight [cin,
    /// cout/g, kh, kw], stride s and padding p: the convolution of x, dilated
    /// by s and padded by k - 1 - p, with the flipped weight, input and
    /// output channels swapped (out[o] = sum_k w[k - 1 - j] V[o + j - (k - 1 - p)]
    /// with V[t] = x[t / s] where s divides t).
    #[allow(clippy::too_many_arguments)]
    pub fn transposed(
        n: usize,
        cin: usize,
        h: usize,
        w: usize,
        cout: usize,
        kh: usize,
        kw: usize,
        ho: usize,
        wo: usize,
        stride: [usize; 2],
        pad: [usize; 2],
        groups: usize,
    ) -> Option<Direct> {
        let (cig, cog, t) = (cin / groups, cout / groups, kh * kw);
        let py = (kh - 1).checked_sub(pad[0])?;
        let px = (kw - 1).checked_sub(pad[1])?;
        Some(Direct {
            n,
            c_in: cin,
            h,
            w,
            c_out: cout,
            h_out: ho,
            w_out: wo,
            kh,
            kw,
            stride: [1, 1],
            pad: [py, px],
            groups,
            s_out: t,
            s_in: cog * t,
            s_g: cig * cog * t,
            flip: true,
            dilate: stride,
        })
    }

    fn cin_g(&self) -> usize {
        self.c_in / self.groups
    }
    fn cout_g(&self) -> usize {
        self.c_out / self.groups
    }

    /// Whether the direct kernels take this convolution: sizes in range, and
    /// the loops within llvmpipe's loop budget.
    pub fn supported(&self) -> bool {
        let in_range = |v: [usize; 2]| v.iter().all(|s| (1..=4).contains(s));
        let ok_k =
            (1..=7).contains(&self.kh) && (1..=7).contains(&self.kw) && in_range(self.stride) && in_range(self.dilate);
        let sizes = [self.n * self.c_in * self.h * self.w, self.n * self.c_out * self.h_out * self.w_out];
        ok_k && self.cin_g() <= LOOP_BUDGET
            && sizes.iter().all(|&s| s > 0 && s < u32::MAX as usize)
            && self.c_in.is_multiple_of(self.groups)
            && self.c_out.is_multiple_of(self.groups)
    }
}

/// One kernel's compile-time structure.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Tile {
    /// Output channels per workgroup (forward) or per lane (weight gradient).
    pub rows: usize,
    /// Consecutive output pixels per lane along a row.
    pub cols: usize,
    /// Lanes per workgroup (the forward kernel; the weight gradient's are fixed).
    pub wg: usize,
    /// Output rows per lane: the input rows the taps of neighbouring output
    /// rows share are loaded once (a 3x3 window over two rows reads 4 input
    /// rows instead of 6).
    pub orows: usize,
    pub kh: usize,
    pub kw: usize,
    pub sy: usize,
    pub sx: usize,
    /// Input dilation (`Direct::dilate`): 1 reads the input as it is.
    pub dy: usize,
    pub dx: usize,
    pub flip: bool,
    pub bias: bool,
    /// Lanes sharing loads by `subgroupBroadcast` (8), or 0: every lane
    /// loads for itself. On llvmpipe a load costs the same whether or not
    /// its address differs between lanes (each is a gather), while a
    /// broadcast is nearly free: 8 lanes loading 8 weights at once and
    /// broadcasting them made a probe of 32 FMAs per 8 weights 3x faster.
    pub share: usize,
}

/// Lanes per workgroup of the forward kernel, at most: fewer (down to one
/// SIMD row of 8) where a channel block has fewer pixel groups, so that no
/// lane idles through the whole loop on small images.
const FWD_WG: usize = 64;

/// The forward kernel's workgroup size for `lanes` pixel groups.
fn forward_wg(lanes: usize) -> usize {
    lanes.next_power_of_two().clamp(8, FWD_WG)
}
/// Lanes per workgroup of the weight-gradient kernel (one SIMD row on llvmpipe).
const WGRAD_WG: usize = 8;

fn tap(t: &Tile, ky: usize, kx: usize) -> usize {
    if t.flip { (t.kh - 1 - ky) * t.kw + (t.kw - 1 - kx) } else { ky * t.kw + kx }
}

fn subgroup_arg(t: &Tile) -> &'static str {
    if t.share > 0 { ", @builtin(subgroup_invocation_id) sid: u32" } else { "" }
}

/// Input columns a lane reads per row: P pixels at stride sx, kw taps.
fn span(t: &Tile) -> usize {
    (t.cols - 1) * t.sx + t.kw
}

/// Input rows a lane reads: its output rows at stride sy, kh taps.
fn span_y(t: &Tile) -> usize {
    (t.orows - 1) * t.sy + t.kh
}

/// The uniform block of the generated kernels, `q`: its WGSL struct is
/// rendered from `DirectConvParams` (src/ops/uniforms/conv_direct.rs).
fn params_struct(s: &mut String) {
    s.push_str(&wgsl_struct(&DirectConvParams::LAYOUT));
    s.push_str("@group(0) @binding(0) var<uniform> q: DirectParams;\n");
}

/// The uniforms both kernels share.
fn params(d: &Direct, t: &Tile, chunk: usize) -> Result<DirectConvParams> {
    let groups_x = d.w_out.div_ceil(t.cols);
    let row_groups = d.h_out.div_ceil(t.orows);
    let n_groups = d.n * row_groups * groups_x;
    let u = |v: usize, what: &str| u32_of(v, what);
    Ok(DirectConvParams {
        c_in: u(d.c_in, "channels")?,
        h: u(d.h, "height")?,
        w: u(d.w, "width")?,
        c_out: u(d.c_out, "channels")?,
        h_out: u(d.h_out, "height")?,
        w_out: u(d.w_out, "width")?,
        cin_g: u(d.cin_g(), "channels")?,
        cout_g: u(d.cout_g(), "channels")?,
        pad_y: u(d.pad[0], "padding")?,
        pad_x: u(d.pad[1], "padding")?,
        groups_x: u(groups_x, "pixel groups")?,
        n_groups: u(n_groups, "pixel groups")?,
        s_out: u(d.s_out, "weight stride")?,
        s_in: u(d.s_in, "weight stride")?,
        s_g: u(d.s_g, "weight stride")?,
        chunk: u(chunk, "chunk")?,
        div_gx: division_magic(groups_x as u32),
        div_hg: division_magic(row_groups as u32),
    })
}

/// Per-lane pixel coordinates and the row/column bounds of its input window.
fn window(s: &mut String, t: &Tile, gi: &str) {
    writeln!(
        s,
        "    let tq = udiv({gi}, q.div_gx);\n    let gx = {gi} - tq * q.groups_x;\n    let n = udiv(tq, \
        q.div_hg);\n    let oy = (tq - n * q.div_hg.x) * {}u;",
        t.orows
    )
    .ok();
    writeln!(
        s,
        "    let ox0 = gx * {}u;\n    let iy0 = i32(oy * {}u) - i32(q.pad_y);\n    let ix0 = i32(ox0 * {}u) - \
        i32(q.pad_x);",
        t.cols, t.sy, t.sx
    )
    .ok();
    for j in 0..span(t) {
        if t.dx == 1 {
            writeln!(
                s,
                "    let cx{j} = ix0 + {j};\n    let okx{j} = (cx{j} >= 0) & (cx{j} < i32(q.w));\n    let \
                xj{j} = u32(clamp(cx{j}, 0, i32(q.w) - 1));"
            )
            .ok();
        } else {
            // A dilated input: column c holds x[c / d] where d divides c, zero elsewhere.
            let d = t.dx;
            writeln!(
                s,
                "    let cx{j} = ix0 + {j};\n    let ux{j} = u32(max(cx{j}, 0));\n    let okx{j} = (cx{j} >= \
                0) & (ux{j} % {d}u == 0u) & (ux{j} / {d}u < q.w);\n    let xj{j} = min(ux{j} / {d}u, q.w - 1u);"
            )
            .ok();
        }
    }
    for jy in 0..span_y(t) {
        if t.dy == 1 {
            writeln!(
                s,
                "    let cy{jy} = iy0 + {jy};\n    let oky{jy} = (cy{jy} >= 0) & (cy{jy} < i32(q.h));\n    let \
                yo{jy} = u32(clamp(cy{jy}, 0, i32(q.h) - 1)) * q.w;"
            )
            .ok();
        } else {
            let d = t.dy;
            writeln!(s, "    let cy{jy} = iy0 + {jy};\n    let uy{jy} = u32(max(cy{jy}, 0));").ok();
            writeln!(s, "    let oky{jy} = (cy{jy} >= 0) & (uy{jy} % {d}u == 0u) & (uy{jy} / {d}u < q.h);").ok();
            writeln!(s, "    let yo{jy} = min(uy{jy} / {d}u, q.h - 1u) * q.w;").ok();
        }
    }
}

/// Loads input row `jy` of the window at plane offset `plane` as v{jy}_{j}.
fn load_row(s: &mut String, t: &Tile, jy: usize, plane: &str) {
    for j in 0..span(t) {
        writeln!(s, "        let v{jy}_{j} = select(0.0, x[{plane} + yo{jy} + xj{j}], oky{jy} & okx{j});").ok();
    }
}

/// `count` values named {prefix}{e}: loaded by every lane (`one(e)` is the
/// load of element e), or with `share` lanes each loading one element per
/// round (`lane_load(expr)` loads the element whose index is expr, clamped
/// to the last) and `subgroupBroadcast` handing each to every lane.
fn shared_loads(
    s: &mut String,
    share: usize,
    count: usize,
    prefix: &str,
    one: impl Fn(usize) -> String,
    lane_load: impl Fn(&str) -> String,
) {
    if share == 0 {
        for e in 0..count {
            writeln!(s, "        let {prefix}{e} = {};", one(e)).ok();
        }
        return;
    }
    for round in 0..count.div_ceil(share) {
        let idx = format!("min({}u + sid, {}u)", round * share, count - 1);
        writeln!(s, "        let {prefix}l{round} = {};", lane_load(&idx)).ok();
        for k in 0..share.min(count - round * share) {
            writeln!(s, "        let {prefix}{} = subgroupBroadcast({prefix}l{round}, {k}u);", round * share + k).ok();
        }
    }
}

/// The shared start of the forward and upsampling kernels: the uniforms and
/// the bindings x, weight, (bias,) y, then an epilogue's (with the
/// elementwise functions it calls).
fn input_weight_output_header(t: &Tile, epilogue: Option<&Epilogue>) -> Result<String> {
    let mut s = crate::shaders::source(if epilogue.is_some() { "fused" } else { "common" })?;
    params_struct(&mut s);
    s.push_str(
        "@group(0) @binding(1) var<storage, read> x: array<f32>;\n@group(0) @binding(2) var<storage, read> wt: \
        array<f32>;\n",
    );
    let out_binding = if t.bias {
        s.push_str("@group(0) @binding(3) var<storage, read> bias: array<f32>;\n");
        4
    } else {
        3
    };
    writeln!(s, "@group(0) @binding({out_binding}) var<storage, read_write> y: array<f32>;\n").ok();
    if let Some(ep) = epilogue {
        s.push_str(&ep.source(out_binding + 1)?);
    }
    Ok(s)
}

/// The bindings of `input_weight_output_header`, in its order.
fn bind_header(
    d: Dispatch,
    x: Slot,
    weight: Slot,
    bias: Option<Slot>,
    out: Slot,
    epilogue: Option<&Epilogue>,
) -> Dispatch {
    let mut d = d.read(x).read(weight);
    if let Some(b) = bias {
        d = d.read(b);
    }
    d = d.write(out);
    for &slot in epilogue.map_or(&[][..], |e| e.slots) {
        d = d.read(slot);
    }
    d
}

/// What a kernel stores for `value` at output index `at`: the value, or the
/// epilogue of it (with the channel operands loaded under `prefix`).
fn stored(epilogue: Option<&Epilogue>, value: String, prefix: &str, at: &str) -> String {
    match epilogue {
        Some(ep) => ep.call(&value, prefix, at),
        None => value,
    }
}

/// The forward kernel's WGSL, with the epilogue applied to each stored value if given.
pub fn forward_source(t: &Tile, epilogue: Option<&Epilogue>) -> Result<String> {
    let mut s = input_weight_output_header(t, epilogue)?;
    let wg = t.wg;
    writeln!(
        s,
        "@compute @workgroup_size({wg})\nfn main(@builtin(workgroup_id) wid: vec3<u32>, \
        @builtin(local_invocation_id) lid: vec3<u32>{}) {{",
        subgroup_arg(t)
    )
    .ok();
    writeln!(
        s,
        "    let lane = wid.x * {wg}u + lid.x;\n    let live = lane < q.n_groups;\n    let gi = min(lane, \
        q.n_groups - 1u);"
    )
    .ok();
    window(&mut s, t, "gi");
    writeln!(s, "    let o0 = wid.y * {}u;\n    let grp = o0 / q.cout_g;", t.rows).ok();
    writeln!(
        s,
        "    let plane = q.h * q.w;\n    let xbase = (n * q.c_in + grp * q.cin_g) * plane;\n    let wbase = \
        grp * q.s_g + (o0 - grp * q.cout_g) * q.s_out;"
    )
    .ok();
    for r in 0..t.rows {
        for py in 0..t.orows {
            for p in 0..t.cols {
                writeln!(s, "    var a{r}_{py}_{p} = 0.0;").ok();
            }
        }
    }
    s.push_str(
        "    for (var c = 0u; c < q.cin_g; c = c + 1u) \
        {\n        let xp = xbase + c * plane;\n        let wc = wbase + c * q.s_in;\n",
    );
    // This channel's weights, R x kh kw of them: element e = r T + tap (in
    // the window's order; `tap` maps it to memory, flipped or not).
    let taps = t.kh * t.kw;
    shared_loads(
        &mut s,
        t.share,
        t.rows * taps,
        "w",
        |e| {
            let (r, k) = (e / taps, e % taps);
            format!("wt[wc + {r}u * q.s_out + {}u]", tap(t, k / t.kw, k % t.kw))
        },
        |lane| {
            // The lane's element: runtime row and tap (the divisions are by constants).
            let tap = if t.flip { format!("{}u - {lane} % {taps}u", taps - 1) } else { format!("{lane} % {taps}u") };
            format!("wt[wc + ({lane} / {taps}u) * q.s_out + {tap}]")
        },
    );
    // Input rows one by one; each feeds every (output row, kernel row) pair that reads it.
    for jy in 0..span_y(t) {
        load_row(&mut s, t, jy, "xp");
        for py in 0..t.orows {
            let Some(ky) = (jy).checked_sub(py * t.sy).filter(|&ky| ky < t.kh) else { continue };
            for kx in 0..t.kw {
                for r in 0..t.rows {
                    let w = r * taps + ky * t.kw + kx;
                    for p in 0..t.cols {
                        writeln!(s, "        a{r}_{py}_{p} = fma(w{w}, v{jy}_{}, a{r}_{py}_{p});", p * t.sx + kx).ok();
                    }
                }
            }
        }
    }
    s.push_str("    }\n    if (live) {\n        let hw = q.h_out * q.w_out;\n");
    s.push_str("        let ob = ((n * q.c_out + o0) * q.h_out + oy) * q.w_out + ox0;\n");
    for r in 0..t.rows {
        let b = if t.bias { format!(" + bias[o0 + {r}u]") } else { String::new() };
        let prefix = format!("e{r}_");
        if let Some(ep) = epilogue {
            s.push_str(&ep.channel_loads(&format!("o0 + {r}u"), &prefix));
        }
        for py in 0..t.orows {
            for p in 0..t.cols {
                let at = format!("ob + {r}u * hw + {py}u * q.w_out + {p}u");
                let value = format!("a{r}_{py}_{p}{b}");
                let value = stored(epilogue, value, &prefix, &at);
                writeln!(s, "        if ((oy + {py}u < q.h_out) & (ox0 + {p}u < q.w_out)) {{ y[{at}] = {value}; }}")
                    .ok();
            }
        }
    }
    s.push_str("    }\n}\n");
    Ok(s)
}

/// Output channels per workgroup and pixels per lane for a forward convolution.
pub fn forward_tile(d: &Direct, bias: bool, share: usize) -> Tile {
    let og = d.cout_g();
    let rows = [16, 8, 4, 2, 1].into_iter().find(|r| og.is_multiple_of(*r)).unwrap_or(1);
    // One channel per group (depthwise): more pixels per lane instead.
    let cols = if rows == 1 && d.w_out >= 8 { 8 } else { 4 };
    let orows = if d.h_out >= 4 && d.kh > d.stride[0] {
        if rows == 1 { if d.h_out >= 16 { 8 } else { 4 } } else { 2 }
    } else {
        1
    };
    let wg = forward_wg(d.n * d.h_out.div_ceil(orows) * d.w_out.div_ceil(cols));
    Tile {
        rows,
        cols,
        orows,
        wg,
        kh: d.kh,
        kw: d.kw,
        sy: d.stride[0],
        sx: d.stride[1],
        dy: d.dilate[0],
        dx: d.dilate[1],
        flip: d.flip,
        bias,
        share,
    }
}

/// The forward dispatch: x (input), weight, optional bias, output, and an
/// optional epilogue applied to each output value before it is stored.
pub fn encode_forward(
    d: &Direct,
    x: Slot,
    weight: Slot,
    bias: Option<Slot>,
    out: Slot,
    caps: Caps,
    epilogue: Option<&Epilogue>,
) -> Result<Vec<Dispatch>> {
    let max_dim = caps.max_workgroups_per_dim;
    let t = forward_tile(d, bias.is_some(), caps.broadcast_lanes());
    let p = params(d, &t, 0)?;
    let groups_x = d.w_out.div_ceil(t.cols);
    let lanes = d.n * d.h_out.div_ceil(t.orows) * groups_x;
    let gx = lanes.div_ceil(t.wg);
    let gy = d.c_out / t.rows;
    if gx > max_dim as usize || gy > max_dim as usize {
        return Err(shape_err!("conv2d: {lanes} pixel groups x {gy} channel blocks exceed the dispatch grid"));
    }
    let src: Arc<str> = Arc::from(forward_source(&t, epilogue)?);
    Ok(vec![
        bind_header(Dispatch::generated("conv", src, "main").uniforms(p), x, weight, bias, out, epilogue)
            .groups([gx as u32, gy as u32, 1]),
    ])
}

// ------------------------------------------------------ weight gradient --

/// Whether lanes run over groups (depthwise) rather than input channels.
fn wgrad_depthwise(d: &Direct) -> bool {
    d.cin_g() == 1 && d.cout_g() == 1
}

/// Output channels per lane of the weight gradient.
pub fn wgrad_tile(d: &Direct, share: usize) -> Tile {
    let og = d.cout_g();
    let taps = d.kh * d.kw;
    // R x taps accumulators per lane: at most ~80 (spilling beyond that cost more than it saved).
    let rows = [8, 4, 2, 1].into_iter().find(|&r| og.is_multiple_of(r) && r * taps <= 80).unwrap_or(1);
    let orows = if d.h_out >= 4 && d.kh > d.stride[0] { 2 } else { 1 };
    Tile {
        rows,
        cols: 4,
        orows,
        wg: WGRAD_WG,
        kh: d.kh,
        kw: d.kw,
        sy: d.stride[0],
        sx: d.stride[1],
        dy: 1,
        dx: 1,
        flip: false,
        bias: false,
        share,
    }
}

/// Pixel groups per chunk and the number of chunks (the grid's z).
fn wgrad_chunks(d: &Direct, t: &Tile, lanes_xy: usize) -> (usize, usize) {
    let n_groups = d.n * d.h_out.div_ceil(t.orows) * d.w_out.div_ceil(t.cols);
    // Enough workgroups for both cores and balance, chunks of at least 256
    // pixel groups (a second pass costs more than it saves below that), each
    // under the loop budget.
    let want = (64 / lanes_xy.max(1)).clamp(1, 64).min(n_groups / 256).max(1);
    let chunks = want.max(n_groups.div_ceil(LOOP_BUDGET / 2)).min(n_groups.max(1));
    let per = n_groups.div_ceil(chunks);
    (per, n_groups.div_ceil(per.max(1)).max(1))
}

/// Elements of the partial sums the first pass writes (0: written straight
/// to the outputs): per chunk, dW and (with `bias`) the bias gradient.
pub fn wgrad_scratch(d: &Direct, bias: bool) -> usize {
    // The tile's rows (hence the chunking) do not depend on sharing.
    let t = wgrad_tile(d, 0);
    let (lanes, blocks) = wgrad_grid(d, &t);
    let (_, chunks) = wgrad_chunks(d, &t, lanes * blocks);
    let block = d.c_out * d.cin_g() * d.kh * d.kw + if bias { d.c_out } else { 0 };
    if chunks == 1 { 0 } else { chunks * block }
}

/// (lane workgroups along x, channel blocks along y).
fn wgrad_grid(d: &Direct, t: &Tile) -> (usize, usize) {
    if wgrad_depthwise(d) { (d.groups.div_ceil(WGRAD_WG), 1) } else { (d.cin_g().div_ceil(WGRAD_WG), d.c_out / t.rows) }
}

/// The weight-gradient kernel's WGSL: writes dW as [O, C/g, kh, kw] and,
/// with `t.bias`, the bias gradient [O] after it (into one partial block per
/// chunk when `chunked`, else into the two outputs).
pub fn wgrad_source(t: &Tile, depthwise: bool, chunked: bool) -> Result<String> {
    let mut s = crate::shaders::source("common")?;
    params_struct(&mut s);
    s.push_str(
        "@group(0) @binding(1) var<storage, read> x: array<f32>;\n@group(0) @binding(2) var<storage, read> dy: \
        array<f32>;\n@group(0) @binding(3) var<storage, read_write> dw: array<f32>;\n",
    );
    if t.bias && !chunked {
        s.push_str("@group(0) @binding(4) var<storage, read_write> dbias: array<f32>;\n");
    }
    s.push('\n');
    writeln!(
        s,
        "@compute @workgroup_size({WGRAD_WG})\nfn main(@builtin(workgroup_id) wid: vec3<u32>, \
        @builtin(local_invocation_id) lid: vec3<u32>{}) {{",
        subgroup_arg(t)
    )
    .ok();
    let taps = t.kh * t.kw;
    if depthwise {
        // Lanes over groups: channel = group, one output channel each.
        writeln!(
            s,
            "    let lane = wid.x * {WGRAD_WG}u + lid.x;\n    let live = lane < q.c_out;\n    let o0 = \
            min(lane, q.c_out - 1u);\n    let cl = 0u;\n    let cin = o0;"
        )
        .ok();
    } else {
        writeln!(
            s,
            "    let lane = wid.x * {WGRAD_WG}u + lid.x;\n    let live = lane < q.cin_g;\n    let cl = \
            min(lane, q.cin_g - 1u);"
        )
        .ok();
        writeln!(
            s,
            "    let o0 = wid.y * {}u;\n    let grp = o0 / q.cout_g;\n    let cin = grp * q.cin_g + cl;",
            t.rows
        )
        .ok();
    }
    for r in 0..t.rows {
        for k in 0..taps {
            writeln!(s, "    var a{r}_{k} = 0.0;").ok();
        }
        if t.bias {
            writeln!(s, "    var b{r} = 0.0;").ok();
        }
    }
    s.push_str("    let plane = q.h * q.w;\n    let hw_out = q.h_out * q.w_out;\n");
    s.push_str("    let first = wid.z * q.chunk;\n    let last = min(first + q.chunk, q.n_groups);\n");
    s.push_str("    for (var gi = first; gi < last; gi = gi + 1u) {\n");
    // The window, inside the loop (indented one level more).
    let mut w = String::new();
    window(&mut w, t, "gi");
    for line in w.lines() {
        writeln!(s, "    {line}").ok();
    }
    s.push_str(
        "        let xp = (n * q.c_in + cin) * plane;\n        let db = (n * q.c_out + o0) * hw_out + oy * \
        q.w_out + ox0;\n",
    );
    // R x PY x P output-gradient values, element e = (r PY + py) P + p, the
    // same on every lane (except for depthwise kernels, whose lanes are
    // channels). Pixels past the image's edge read its last row / column
    // and then count 0.
    let (cols, orows) = (t.cols, t.orows);
    let share = if depthwise { 0 } else { t.share };
    let at = |r: String, py: String, p: String| {
        format!("dy[db + {r} * hw_out + min({py}, q.h_out - 1u - oy) * q.w_out + min({p}, q.w_out - 1u - ox0)]")
    };
    shared_loads(
        &mut s,
        share,
        t.rows * orows * cols,
        "dl",
        |e| at(format!("{}u", e / (orows * cols)), format!("{}u", e / cols % orows), format!("{}u", e % cols)),
        |lane| {
            at(
                format!("({lane} / {}u)", orows * cols),
                format!("({lane} / {cols}u % {orows}u)"),
                format!("({lane} % {cols}u)"),
            )
        },
    );
    for r in 0..t.rows {
        for py in 0..orows {
            for p in 0..cols {
                writeln!(
                    s,
                    "        let d{r}_{py}_{p} = select(0.0, dl{}, (oy + {py}u < q.h_out) & (ox0 + {p}u < q.w_out));",
                    (r * orows + py) * cols + p
                )
                .ok();
                if t.bias {
                    writeln!(s, "        b{r} = b{r} + d{r}_{py}_{p};").ok();
                }
            }
        }
    }
    for jy in 0..span_y(t) {
        load_row(&mut s, t, jy, "xp");
        for py in 0..orows {
            let Some(ky) = jy.checked_sub(py * t.sy).filter(|&ky| ky < t.kh) else { continue };
            for kx in 0..t.kw {
                let k = ky * t.kw + kx;
                for r in 0..t.rows {
                    for p in 0..cols {
                        writeln!(s, "        a{r}_{k} = fma(d{r}_{py}_{p}, v{jy}_{}, a{r}_{k});", p * t.sx + kx).ok();
                    }
                }
            }
        }
    }
    s.push_str("    }\n    if (live) {\n");
    // dW [O, C/g, taps], then [O] of bias gradient; chunk z's block at z * block.
    let bias_words = if t.bias { "q.c_out" } else { "0u" };
    writeln!(s, "        let mw = q.c_out * q.cin_g * {taps}u;\n        let zb = wid.z * (mw + {bias_words});").ok();
    writeln!(s, "        let ob = zb + (o0 * q.cin_g + cl) * {taps}u;").ok();
    for r in 0..t.rows {
        for k in 0..taps {
            writeln!(s, "        dw[ob + {r}u * q.cin_g * {taps}u + {k}u] = a{r}_{k};").ok();
        }
    }
    if t.bias {
        // Every lane summed the same output gradients; one lane per output channel writes.
        let writer = if depthwise { "true" } else { "lane == 0u" };
        let (buf, at) = if chunked { ("dw", "zb + mw + o0") } else { ("dbias", "o0") };
        writeln!(s, "        if ({writer}) {{").ok();
        for r in 0..t.rows {
            writeln!(s, "            {buf}[{at} + {r}u] = b{r};").ok();
        }
        s.push_str("        }\n");
    }
    s.push_str("    }\n}\n");
    Ok(s)
}

/// The weight-gradient dispatches: x, dy -> dW [O, C/g, kh, kw] (and the
/// bias gradient into `bias` when given), through `partial` (scratch of
/// `wgrad_scratch` elements) when the pixels are chunked.
pub fn encode_wgrad(
    d: &Direct,
    x: Slot,
    dy: Slot,
    out: Slot,
    bias: Option<Slot>,
    partial: Slot,
    caps: Caps,
) -> Result<Vec<Dispatch>> {
    let max_dim = caps.max_workgroups_per_dim;
    let t = Tile { bias: bias.is_some(), ..wgrad_tile(d, caps.broadcast_lanes()) };
    let depthwise = wgrad_depthwise(d);
    let (gx, gy) = wgrad_grid(d, &t);
    let (per, chunks) = wgrad_chunks(d, &t, gx * gy);
    if gx > max_dim as usize || gy > max_dim as usize || chunks > max_dim as usize {
        return Err(shape_err!("conv2d_weight_grad: {gx} x {gy} x {chunks} workgroups exceed the dispatch grid"));
    }
    let p = params(d, &t, per)?;
    let chunked = chunks > 1;
    let src: Arc<str> = Arc::from(wgrad_source(&t, depthwise, chunked)?);
    let mut first = Dispatch::generated("conv", src, "main").uniforms(p).read(x).read(dy).write(if chunked {
        partial
    } else {
        out
    });
    if let (Some(b), false) = (bias, chunked) {
        first = first.write(b);
    }
    let mut v = vec![first.groups([gx as u32, gy as u32, chunks as u32])];
    if chunked {
        let mw = d.c_out * d.cin_g() * d.kh * d.kw;
        let m = mw + if bias.is_some() { d.c_out } else { 0 };
        let p = ChunkSumParams {
            m: u32_of(m, "weight elements")?,
            chunks: chunks as u32,
            m_w: u32_of(mw, "weight elements")?,
        };
        let second = Dispatch::new("conv_direct", if bias.is_some() { "sum_chunks_bias" } else { "sum_chunks" })
            .uniforms(p)
            .read(partial)
            .write(out);
        let second = match bias {
            Some(b) => second.write(b),
            None => second,
        };
        v.push(second.groups(super::kernel::grid_1d(m, 64, max_dim)));
    }
    Ok(v)
}

// ------------------------------------------ stride = kernel transposed --

/// A transposed convolution whose kernel equals its stride (k x k, stride
/// k, no padding, one group: PillarFlowNet's and FusionVAE's upsampling):
/// every output pixel takes exactly one tap, y[n, o, iy k + ty, ix k + tx]
/// = b[o] + sum_c x[n, c, iy, ix] W[c, o, ty, tx]. Lanes run over P input
/// pixels of a row (batch folded in), a workgroup over R output channels;
/// each lane writes its pixels' k x k output blocks. One load of x per
/// input channel feeds R k^2 P FMAs, and the weights of (c, R channels) are
/// one contiguous run, loaded once per 8 lanes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Upsample {
    pub n: usize,
    pub c_in: usize,
    pub h: usize,
    pub w: usize,
    pub c_out: usize,
    pub k: usize,
}

impl Upsample {
    fn direct(&self) -> Direct {
        let k = self.k;
        Direct {
            n: self.n,
            c_in: self.c_in,
            h: self.h,
            w: self.w,
            c_out: self.c_out,
            h_out: self.h,
            w_out: self.w,
            kh: k,
            kw: k,
            stride: [k, k],
            pad: [0, 0],
            groups: 1,
            s_out: k * k,
            s_in: self.c_out * k * k,
            s_g: 0,
            flip: false,
            dilate: [1, 1],
        }
    }

    /// Whether the kernel takes it (sizes in range, loops within the budget).
    pub fn supported(&self) -> bool {
        (1..=4).contains(&self.k)
            && self.c_in <= LOOP_BUDGET
            && self.n * self.c_in * self.h * self.w > 0
            && self.n * self.c_out * self.h * self.w * self.k * self.k < u32::MAX as usize
    }

    fn tile(&self, bias: bool, share: usize) -> Tile {
        let kk = self.k * self.k;
        // R k^2 P accumulators per lane: about 128.
        let rows = [16, 8, 4, 2, 1].into_iter().find(|&r| self.c_out.is_multiple_of(r) && r * kk <= 64).unwrap_or(1);
        let cols = if rows * kk * 4 <= 128 { 4 } else { 2 };
        let wg = forward_wg(self.n * self.h * self.w.div_ceil(cols));
        Tile {
            rows,
            cols,
            orows: 1,
            wg,
            kh: self.k,
            kw: self.k,
            sy: self.k,
            sx: self.k,
            dy: 1,
            dx: 1,
            flip: false,
            bias,
            share,
        }
    }
}

/// The upsampling kernel's WGSL, with the epilogue applied to each stored value if given.
pub fn upsample_source(t: &Tile, epilogue: Option<&Epilogue>) -> Result<String> {
    let mut s = input_weight_output_header(t, epilogue)?;
    let (wg, k, kk) = (t.wg, t.kh, t.kh * t.kw);
    writeln!(
        s,
        "@compute @workgroup_size({wg})\nfn main(@builtin(workgroup_id) wid: vec3<u32>, \
        @builtin(local_invocation_id) lid: vec3<u32>{}) {{",
        subgroup_arg(t)
    )
    .ok();
    writeln!(
        s,
        "    let lane = wid.x * {wg}u + lid.x;\n    let live = lane < q.n_groups;\n    let gi = min(lane, \
        q.n_groups - 1u);"
    )
    .ok();
    writeln!(
        s,
        "    let tq = udiv(gi, q.div_gx);\n    let gx = gi - tq * q.groups_x;\n    let n = udiv(tq, \
        q.div_hg);\n    let iy = tq - n * q.div_hg.x;\n    let ix0 = gx * {}u;",
        t.cols
    )
    .ok();
    writeln!(
        s,
        "    let o0 = wid.y * {}u;\n    let plane = q.h * q.w;\n    let xrow = n * q.c_in * plane + iy * \
        q.w;\n    let wbase = o0 * {kk}u;",
        t.rows
    )
    .ok();
    for p in 0..t.cols {
        writeln!(s, "    let okx{p} = ix0 + {p}u < q.w;\n    let xj{p} = min(ix0 + {p}u, q.w - 1u);").ok();
    }
    for e in 0..t.rows * kk * t.cols {
        writeln!(s, "    var a{e} = 0.0;").ok();
    }
    s.push_str(
        "    for (var c = 0u; c < q.c_in; c = c + 1u) \
        {\n        let xp = xrow + c * plane;\n        let wc = wbase + c * q.s_in;\n",
    );
    for p in 0..t.cols {
        writeln!(s, "        let v{p} = select(0.0, x[xp + xj{p}], okx{p});").ok();
    }
    // The R k^2 weights of channel c: one contiguous run (element e = r k^2 + tap).
    let count = t.rows * kk;
    shared_loads(&mut s, t.share, count, "w", |e| format!("wt[wc + {e}u]"), |lane| format!("wt[wc + {lane}]"));
    for r in 0..t.rows {
        for tap in 0..kk {
            for p in 0..t.cols {
                let a = (r * kk + tap) * t.cols + p;
                writeln!(s, "        a{a} = fma(w{}, v{p}, a{a});", r * kk + tap).ok();
            }
        }
    }
    s.push_str("    }\n    if (live) {\n        let hw = q.h_out * q.w_out;\n");
    writeln!(s, "        let ob = (n * q.c_out + o0) * hw + iy * {k}u * q.w_out + ix0 * {k}u;").ok();
    for r in 0..t.rows {
        let b = if t.bias { format!(" + bias[o0 + {r}u]") } else { String::new() };
        let prefix = format!("e{r}_");
        if let Some(ep) = epilogue {
            s.push_str(&ep.channel_loads(&format!("o0 + {r}u"), &prefix));
        }
        for tap in 0..kk {
            let (ty, tx) = (tap / k, tap % k);
            for p in 0..t.cols {
                let a = (r * kk + tap) * t.cols + p;
                let at = format!("ob + {r}u * hw + {ty}u * q.w_out + {}u", p * k + tx);
                let value = format!("a{a}{b}");
                let value = stored(epilogue, value, &prefix, &at);
                writeln!(s, "        if (okx{p}) {{ y[{at}] = {value}; }}").ok();
            }
        }
    }
    s.push_str("    }\n}\n");
    Ok(s)
}

/// The upsampling dispatch: x, weight [Cin, Cout, k, k], optional bias,
/// output, and an optional epilogue applied to each value before it is stored.
pub fn encode_upsample(
    u: &Upsample,
    x: Slot,
    weight: Slot,
    bias: Option<Slot>,
    out: Slot,
    caps: Caps,
    epilogue: Option<&Epilogue>,
) -> Result<Vec<Dispatch>> {
    let t = u.tile(bias.is_some(), caps.broadcast_lanes());
    // The pixel decomposition runs over the input pixels; the output sizes
    // (h_out, w_out) are k times larger.
    let mut p = params(&u.direct(), &t, 0)?;
    p.h_out = u32_of(u.h * u.k, "height")?;
    p.w_out = u32_of(u.w * u.k, "width")?;
    let lanes = u.n * u.h * u.w.div_ceil(t.cols);
    let (gx, gy) = (lanes.div_ceil(t.wg), u.c_out / t.rows);
    let max = caps.max_workgroups_per_dim as usize;
    if gx > max || gy > max {
        return Err(shape_err!(
            "conv_transpose2d: {lanes} pixel groups x {gy} channel blocks exceed the dispatch grid"
        ));
    }
    let src: Arc<str> = Arc::from(upsample_source(&t, epilogue)?);
    Ok(vec![
        bind_header(Dispatch::generated("conv", src, "main").uniforms(p), x, weight, bias, out, epilogue)
            .groups([gx as u32, gy as u32, 1]),
    ])
}
