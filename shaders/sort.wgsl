// Stable LSD radix sort of u32 keys with u32 payloads, 8-bit digits, in
// blocks of 1024 elements: per block a digit histogram, one exclusive scan
// over all (digit, block) counts in digit-major order, then a scatter in
// which each element's rank among equal digits of its block is counted in
// element order. Only integer counts, no order dependence: deterministic.
//
// A block is one workgroup of 8 lanes (one SIMD group on llvmpipe, so its
// two barriers switch no coroutines), each lane walking a contiguous chunk
// of 128 elements in order and counting its digits in its own row of
// workgroup memory (16 bits per digit, two digits per word). An element's
// rank is then the earlier lanes' counts of its digit (a prefix over the
// rows) plus the count before it in its own chunk. On llvmpipe this is
// several times faster than one element per lane of a 256-lane workgroup,
// whose ranks needed per-group atomics and barriers across 32 SIMD groups.

struct Params {
    n: u32,          // elements
    shift: u32,      // bit position of this pass's digit
    n_blocks: u32,
    first: u32,      // 1 on the first pass: payloads are the element indices
}
@group(0) @binding(0) var<uniform> p: Params;

const BLOCK: u32 = 1024u;    // sort.rs: BLOCK
const DIGITS: u32 = 256u;
const LANES: u32 = 8u;
const CHUNK: u32 = 128u;     // BLOCK / LANES elements per lane
const ROW: u32 = 128u;       // words per lane row: 256 digits, 16 bits each
const ROW_PER_LANE: u32 = 16u; // ROW / LANES: the words each lane totals

// rows[lane * ROW + d / 2], half d % 2: the lane's count of digit d (<= 128;
// sums over all 8 lanes <= 1024, so packed halves never carry).
var<workgroup> rows: array<u32, 1024>;
// The rank of each element of the block among equal digits of its own chunk.
var<workgroup> chunk_rank: array<u32, BLOCK>;

fn digit(k: u32) -> u32 {
    return (k >> p.shift) & 0xffu;
}

fn block_of(wid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return wid.x + wid.y * nwg.x;
}

fn clear_row(l: u32) {
    for (var w = 0u; w < ROW; w = w + 1u) {
        rows[l * ROW + w] = 0u;
    }
}

fn half_of(w: u32, d: u32) -> u32 {
    return (w >> (16u * (d % 2u))) & 0xffffu;
}

// counts[d * n_blocks + b] = elements of block b whose digit is d.
@group(0) @binding(1) var<storage, read> c_keys: array<u32>;
@group(0) @binding(2) var<storage, read_write> counts: array<u32>;

@compute @workgroup_size(8)
fn radix_count(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let b = block_of(wid, nwg);
    let l = lid.x;
    clear_row(l);
    let base = b * BLOCK + l * CHUNK;
    if (b < p.n_blocks) {
        for (var j = 0u; j < CHUNK; j = j + 1u) {
            let i = base + j;
            if (i < p.n) {
                let d = digit(c_keys[i]);
                let at = l * ROW + d / 2u;
                rows[at] = rows[at] + (1u << (16u * (d % 2u)));
            }
        }
    }
    workgroupBarrier();
    if (b < p.n_blocks) {
        // Lane l totals words 16l .. 16l + 15 (digits 32l .. 32l + 31) over the rows.
        for (var k = 0u; k < ROW_PER_LANE; k = k + 1u) {
            let w = l * ROW_PER_LANE + k;
            var t = 0u;
            for (var m = 0u; m < LANES; m = m + 1u) {
                t = t + rows[m * ROW + w];
            }
            counts[(2u * w) * p.n_blocks + b] = t & 0xffffu;
            counts[(2u * w + 1u) * p.n_blocks + b] = t >> 16u;
        }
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

@compute @workgroup_size(8)
fn radix_scatter(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let b = block_of(wid, nwg);
    let l = lid.x;
    clear_row(l);
    let valid_block = b < p.n_blocks;
    let base = b * BLOCK + l * CHUNK;
    // Each element's rank in its own chunk, counting the chunk's digits.
    if (valid_block) {
        for (var j = 0u; j < CHUNK; j = j + 1u) {
            let i = base + j;
            if (i < p.n) {
                let d = digit(s_keys[i]);
                let at = l * ROW + d / 2u;
                let w = rows[at];
                chunk_rank[l * CHUNK + j] = half_of(w, d);
                rows[at] = w + (1u << (16u * (d % 2u)));
            }
        }
    }
    workgroupBarrier();
    // Rows to exclusive prefixes over the lanes (packed halves, <= 7 x 128: no carries).
    for (var k = 0u; k < ROW_PER_LANE; k = k + 1u) {
        let w = l * ROW_PER_LANE + k;
        var run = 0u;
        for (var m = 0u; m < LANES; m = m + 1u) {
            let v = rows[m * ROW + w];
            rows[m * ROW + w] = run;
            run = run + v;
        }
    }
    workgroupBarrier();
    if (valid_block) {
        for (var j = 0u; j < CHUNK; j = j + 1u) {
            let i = base + j;
            if (i < p.n) {
                let key = s_keys[i];
                let d = digit(key);
                let dest = offsets[d * p.n_blocks + b] + half_of(rows[l * ROW + d / 2u], d) + chunk_rank[l * CHUNK + j];
                o_keys[dest] = key;
                o_vals[dest] = select(s_vals[i], i, p.first == 1u);
            }
        }
    }
}

// ---- key preparation and finishing (one element per invocation) ----
struct PrepParams {
    n: u32,
    kind: u32,        // a KeyKind code (KEY_*, src/shader_codes.rs)
    descending: u32,
    row_len: u32,     // elements per sorted row
    key_limit: u32,   // u32 keys: larger ones become this (0: none)
    _p0: u32,
    _p1: u32,
    _p2: u32,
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
        case KEY_I32: { k = k ^ 0x80000000u; }
        case KEY_F32: {
            // Every NaN becomes the canonical quiet NaN first, so all NaNs are equal.
            if ((k & 0x7fffffffu) > 0x7f800000u) { k = 0x7fc00000u; }
            k = select(k | 0x80000000u, ~k, (k & 0x80000000u) != 0u);
        }
        case KEY_U32, default: {
            if (pq.key_limit != 0u) { k = min(k, pq.key_limit); }
        }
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
