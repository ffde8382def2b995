//! Typed uniform blocks: one `#[repr(C)]` Pod struct per WGSL uniform
//! struct, declared with `uniform_block!` in the file named after its shader
//! (the blocks of the generated conv family are in conv.rs). A dispatch takes one
//! (`Dispatch::uniforms`); tests/uniforms.rs checks every struct in `BLOCKS`
//! against the WGSL that naga parses, and that every uniform struct of every
//! shader is here.
//!
//! Kernels whose uniform block is an `array<vec4<u32>, N>` of a size that
//! depends on the kernel (the fused chains of fused.rs, the strided copies
//! and slice gradients generated in layout.rs) fill it word by word with
//! `kernel::UniformWords` instead.

mod adaptive_pool;
mod anchors;
mod attentive_pool;
mod bench;
mod block;
mod boxes;
mod conv;
mod conv_direct;
mod dog;
mod elementwise;
mod fill;
mod gather;
mod geometry;
mod layout;
mod linear;
mod matmul;
mod norm;
mod normals;
mod optim;
mod pillars;
mod points;
mod pool;
mod random;
mod reduce;
mod resample;
mod se;
mod softmax;
mod sort;
mod spatial_grid;
mod symmetric_kp_loss;
mod vae;
mod xyz_maps;

pub use adaptive_pool::AdaptivePoolParams;
pub use anchors::AnchorParams;
pub use attentive_pool::AttentivePoolParams;
pub use bench::BenchParams;
pub use block::{UniformBlock, UniformField, UniformLayout, WgslType, vec4, vec4x2, wgsl_struct};
pub use boxes::BoxParams;
pub use conv::{
    ConvBiasParams, ConvDilateParams, ConvFlipParams, ConvGradParams, ConvGradScalarParams, ConvPadParams, ConvParams,
    ConvShiftParams, ConvShuffleParams, ConvV4Params,
};
pub use conv_direct::{ChunkSumParams, DirectConvParams};
pub use dog::DogParams;
pub use elementwise::{BinaryGridParams, CastParams, ElementwiseParams};
pub use fill::FillParams;
pub use gather::GatherParams;
pub use geometry::{FitParams, MeanShiftParams, PoseParams, UnprojectParams};
pub use layout::{GridCopyParams, StridedCopyParams};
pub use linear::LinearParams;
pub use matmul::{MatmulParams, SplitKSumParams, TransposeParams};
pub use norm::BatchNormParams;
pub use normals::NormalParams;
pub use optim::OptimParams;
pub use pillars::{PillarParams, PillarScatterParams};
pub use points::PointKernelParams;
pub use pool::PoolParams;
pub use random::RandomParams;
pub use reduce::{ArgScatterParams, ReduceParams, SumToParams};
pub use resample::ResampleParams;
pub use se::SeParams;
pub use softmax::SoftmaxParams;
pub use sort::{RadixParams, SegmentParams, SortPrepParams};
pub use spatial_grid::SpatialGridParams;
pub use symmetric_kp_loss::SymKpLossParams;
pub use vae::VaeKernelParams;
pub use xyz_maps::XyzMapParams;

/// Every uniform block (the shader test walks this list).
pub const BLOCKS: &[UniformLayout] = &[
    AdaptivePoolParams::LAYOUT,
    AnchorParams::LAYOUT,
    AttentivePoolParams::LAYOUT,
    BenchParams::LAYOUT,
    BoxParams::LAYOUT,
    ConvParams::LAYOUT,
    ConvV4Params::LAYOUT,
    ConvGradParams::LAYOUT,
    ConvGradScalarParams::LAYOUT,
    ConvDilateParams::LAYOUT,
    ConvFlipParams::LAYOUT,
    ConvShiftParams::LAYOUT,
    ConvPadParams::LAYOUT,
    ConvShuffleParams::LAYOUT,
    ConvBiasParams::LAYOUT,
    ChunkSumParams::LAYOUT,
    DirectConvParams::LAYOUT,
    DogParams::LAYOUT,
    ElementwiseParams::LAYOUT,
    CastParams::LAYOUT,
    BinaryGridParams::LAYOUT,
    FillParams::LAYOUT,
    GatherParams::LAYOUT,
    MeanShiftParams::LAYOUT,
    FitParams::LAYOUT,
    PoseParams::LAYOUT,
    UnprojectParams::LAYOUT,
    StridedCopyParams::LAYOUT,
    GridCopyParams::LAYOUT,
    LinearParams::LAYOUT,
    MatmulParams::LAYOUT,
    SplitKSumParams::LAYOUT,
    TransposeParams::LAYOUT,
    BatchNormParams::LAYOUT,
    NormalParams::LAYOUT,
    OptimParams::LAYOUT,
    PillarParams::LAYOUT,
    PillarScatterParams::LAYOUT,
    PointKernelParams::LAYOUT,
    PoolParams::LAYOUT,
    RandomParams::LAYOUT,
    ReduceParams::LAYOUT,
    ArgScatterParams::LAYOUT,
    SumToParams::LAYOUT,
    ResampleParams::LAYOUT,
    SeParams::LAYOUT,
    SoftmaxParams::LAYOUT,
    RadixParams::LAYOUT,
    SortPrepParams::LAYOUT,
    SegmentParams::LAYOUT,
    SpatialGridParams::LAYOUT,
    SymKpLossParams::LAYOUT,
    VaeKernelParams::LAYOUT,
    XyzMapParams::LAYOUT,
];
