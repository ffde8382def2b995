// The preamble of the fused elementwise kernels. src/ops/fused.rs generates
// one kernel per chain structure: this file, then the bindings, the index
// arithmetic (`udiv` of common.wgsl) and one call of an elementwise_math
// function per fused node.
//!include common
//!include elementwise_math
