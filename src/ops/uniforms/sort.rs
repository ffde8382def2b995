//! The uniform blocks of shaders/sort.wgsl.

use crate::uniform_block;

uniform_block! {
    /// shaders/sort.wgsl `Params`.
    pub struct RadixParams: "Params" in "sort" {
        /// elements
        n: u32,
        /// bit position of this pass's digit
        shift: u32,
        n_blocks: u32,
        /// 1 on the first pass: payloads are the element indices
        first: u32,
    }
}

uniform_block! {
    /// shaders/sort.wgsl `PrepParams`.
    pub struct SortPrepParams: "PrepParams" in "sort" {
        n: u32,
        /// a `KeyKind` code
        kind: u32,
        descending: u32,
        /// elements per sorted row
        row_len: u32,
        /// u32 keys: larger ones become this (0: none), so that the passes over its bits order them all
        key_limit: u32,
        _p0: u32,
        _p1: u32,
        _p2: u32,
    }
}

uniform_block! {
    /// shaders/sort.wgsl `SegParams`.
    pub struct SegmentParams: "SegParams" in "sort" {
        /// sorted elements
        n: u32,
        /// keys 0..n_keys (larger keys have no segment)
        n_keys: u32,
        _p0: u32,
        _p1: u32,
    }
}
