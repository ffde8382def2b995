// Stable LSD radix sort of u32 keys with u32 payloads, 8-bit digits, in
// blocks of 256 elements: per block a digit histogram (workgroup atomics:
// counts, so the result does not depend on scheduling), one exclusive scan
// over all (digit, block) counts in digit-major order, then a scatter in
// which each element's rank among equal digits of its block is counted in
// element order. No float atomics, no order dependence: deterministic.

struct Params {
    n: u32,          // elements
    shift: u32,      // bit position of this pass's digit
    n_blocks: u32,
    first: u32,      // 1 on the first pass: payloads are the element indices
}
@group(0) @binding(0) var<uniform> p: Params;

const BLOCK: u32 = 256u;
const DIGITS: u32 = 256u;

var<workgroup> hist: array<atomic<u32>, DIGITS>;
var<workgroup> block_digits: array<u32, BLOCK>;
var<workgroup> packed: array<u32, 64>;

// 0x80 in every byte of v that is zero, 0 elsewhere (exact, no borrows).
fn zero_bytes(v: u32) -> u32 {
    return ~(((v & 0x7f7f7f7fu) + 0x7f7f7f7fu) | v | 0x7f7f7f7fu);
}

fn digit(k: u32) -> u32 {
    return (k >> p.shift) & 0xffu;
}

// counts[d * n_blocks + b] = elements of block b whose digit is d.
@group(0) @binding(1) var<storage, read> c_keys: array<u32>;
@group(0) @binding(2) var<storage, read_write> counts: array<u32>;

@compute @workgroup_size(256)
fn radix_count(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let b = wid.x + wid.y * nwg.x;
    let t = lid.x;
    atomicStore(&hist[t], 0u);
    workgroupBarrier();
    let i = b * BLOCK + t;
    if ((i < p.n) & (b < p.n_blocks)) {
        atomicAdd(&hist[digit(c_keys[i])], 1u);
    }
    workgroupBarrier();
    if (b < p.n_blocks) {
        counts[t * p.n_blocks + b] = atomicLoad(&hist[t]);
    }
}

// In-place exclusive scan of counts (256 * n_blocks values), one workgroup:
// each lane scans a contiguous chunk, a tree combines the chunk totals.
@group(0) @binding(1) var<storage, read_write> scan_data: array<u32>;
var<workgroup> chunk_sum: array<u32, 256>;

@compute @workgroup_size(256)
fn radix_scan(@builtin(local_invocation_id) lid: vec3<u32>) {
    let t = lid.x;
    let total = DIGITS * p.n_blocks;
    let len = (total + 255u) / 256u;
    let start = min(t * len, total);
    let end = min(start + len, total);
    var s = 0u;
    for (var i = start; i < end; i = i + 1u) {
        s = s + scan_data[i];
    }
    chunk_sum[t] = s;
    workgroupBarrier();
    // Inclusive Hillis-Steele scan of the 256 chunk totals.
    for (var d = 1u; d < 256u; d = d * 2u) {
        var v = chunk_sum[t];
        if (t >= d) { v = v + chunk_sum[t - d]; }
        workgroupBarrier();
        chunk_sum[t] = v;
        workgroupBarrier();
    }
    var run = select(0u, chunk_sum[max(t, 1u) - 1u], t > 0u);
    for (var i = start; i < end; i = i + 1u) {
        let c = scan_data[i];
        scan_data[i] = run;
        run = run + c;
    }
}

// dest = offsets[digit * n_blocks + block] + (earlier elements of the block with the same digit).
@group(0) @binding(1) var<storage, read> s_keys: array<u32>;
@group(0) @binding(2) var<storage, read> s_vals: array<u32>;
@group(0) @binding(3) var<storage, read> offsets: array<u32>;
@group(0) @binding(4) var<storage, read_write> o_keys: array<u32>;
@group(0) @binding(5) var<storage, read_write> o_vals: array<u32>;

// An element's rank among the equal digits before it in its block, in two
// parts: the earlier 16-lane groups' counts of its digit (a byte-per-digit
// histogram per group, built with workgroup atomics: counts only, so no
// order dependence), and the earlier lanes of its own group (the packed
// digits, four per word). On llvmpipe this is ~3x less work per element
// than counting every earlier lane of the block.
const GROUP: u32 = 16u;
var<workgroup> group_hist: array<atomic<u32>, 1024>; // [16 groups][256 digits / 4], a byte per digit

@compute @workgroup_size(256)
fn radix_scatter(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let b = wid.x + wid.y * nwg.x;
    let t = lid.x;
    let i = b * BLOCK + t;
    let valid = (i < p.n) & (b < p.n_blocks);
    var key = 0u;
    if (valid) { key = s_keys[i]; }
    let d = digit(key);
    for (var w = t; w < 1024u; w = w + BLOCK) {
        atomicStore(&group_hist[w], 0u);
    }
    // Out-of-range lanes come after every valid one, so their digits never count.
    block_digits[t] = d;
    workgroupBarrier();
    if (t < BLOCK / 4u) {
        let o = 4u * t;
        packed[t] = block_digits[o] | (block_digits[o + 1u] << 8u) | (block_digits[o + 2u] << 16u) | (block_digits[o + 3u] << 24u);
    }
    let g = t / GROUP;
    atomicAdd(&group_hist[g * 64u + d / 4u], 1u << (8u * (d % 4u)));
    workgroupBarrier();
    var rank = 0u;
    for (var e = 0u; e < g; e = e + 1u) {
        rank = rank + ((atomicLoad(&group_hist[e * 64u + d / 4u]) >> (8u * (d % 4u))) & 0xffu);
    }
    // Earlier lanes of the group: whole words, then the lanes before t in t's word.
    let pattern = d * 0x01010101u;
    let first_word = g * (GROUP / 4u);
    for (var w = first_word; w < t / 4u; w = w + 1u) {
        rank = rank + countOneBits(zero_bytes(packed[w] ^ pattern));
    }
    let rest = t % 4u;
    let last = zero_bytes(packed[t / 4u] ^ pattern) & ((1u << (8u * rest)) - 1u);
    rank = rank + select(0u, countOneBits(last), rest > 0u);
    if (valid) {
        let dest = offsets[d * p.n_blocks + b] + rank;
        o_keys[dest] = key;
        o_vals[dest] = select(s_vals[i], i, p.first == 1u);
    }
}

// ---- key preparation and finishing (one element per invocation) ----
struct PrepParams {
    n: u32,
    kind: u32,        // 0 u32, 1 i32, 2 f32
    descending: u32,
    row_len: u32,     // elements per sorted row
}
@group(0) @binding(0) var<uniform> pq: PrepParams;
@group(0) @binding(1) var<storage, read> prep_in: array<u32>;
@group(0) @binding(2) var<storage, read_write> prep_out: array<u32>;

// Keys whose unsigned order is the wanted order: i32 with the sign bit flipped,
// f32 with negatives' bits inverted (so -0 < +0 and NaN sorts above +inf),
// all inverted for descending order (stability keeps equal keys in index order).
@compute @workgroup_size(256)
fn sort_prepare(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 256u;
    if (i >= pq.n) { return; }
    var k = prep_in[i];
    switch pq.kind {
        case 1u: { k = k ^ 0x80000000u; }
        case 2u: {
            // Every NaN becomes the canonical quiet NaN first, so all NaNs are equal.
            if ((k & 0x7fffffffu) > 0x7f800000u) { k = 0x7fc00000u; }
            k = select(k | 0x80000000u, ~k, (k & 0x80000000u) != 0u);
        }
        default: {}
    }
    prep_out[i] = select(k, ~k, pq.descending == 1u);
}

// The row of each element (its payload / row_len), as the key of the row passes.
@compute @workgroup_size(256)
fn sort_rekey(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 256u;
    if (i >= pq.n) { return; }
    prep_out[i] = prep_in[i] / pq.row_len;
}

// Payloads (global indices) to indices within their row.
@compute @workgroup_size(256)
fn sort_finish(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 256u;
    if (i >= pq.n) { return; }
    prep_out[i] = prep_in[i] % pq.row_len;
}

// ---- segments of sorted keys: start[k] .. end[k] are the sorted positions holding key k ----
struct SegParams {
    n: u32,        // sorted elements
    n_keys: u32,   // keys 0..n_keys (larger keys have no segment)
    _p0: u32,
    _p1: u32,
}
@group(0) @binding(0) var<uniform> sg: SegParams;
@group(0) @binding(1) var<storage, read> seg_keys: array<u32>;
@group(0) @binding(2) var<storage, read_write> seg_start: array<u32>;
@group(0) @binding(3) var<storage, read_write> seg_end: array<u32>;
@group(0) @binding(1) var<storage, read_write> seg_clear: array<u32>;

// Empty segments: start = end = 0 (cleared first, both arrays in one buffer pair).
@compute @workgroup_size(256)
fn segments_clear(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 256u;
    if (i < arrayLength(&seg_clear)) { seg_clear[i] = 0u; }
}

@compute @workgroup_size(256)
fn segments_mark(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 256u;
    if (i >= sg.n) { return; }
    let k = seg_keys[i];
    if (k >= sg.n_keys) { return; }
    if ((i == 0u) || (seg_keys[max(i, 1u) - 1u] != k)) { seg_start[k] = i; }
    if ((i + 1u == sg.n) || (seg_keys[min(i + 1u, sg.n - 1u)] != k)) { seg_end[k] = i + 1u; }
}
