//! The machinery of typed uniform blocks: the `uniform_block!` macro, the
//! layout description it records, and the WGSL text of a block for kernels
//! generated at run time.
//!
//! Rust's `#[repr(C)]` aligns `[u32; 4]` to 4 bytes where WGSL's uniform
//! layout aligns `vec4<u32>` (and arrays of it) to 16, so a struct spells out
//! every padding word; tests/uniforms.rs checks each struct's field names,
//! types and offsets (and its size) against the WGSL struct naga parses.

/// A uniform block: a plain struct whose bytes are the shader's uniforms.
pub trait UniformBlock: bytemuck::Pod {
    /// Where the block lives and what its fields are.
    const LAYOUT: UniformLayout;
}

/// The description of one uniform block, as the WGSL declares it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct UniformLayout {
    /// The Rust struct's name.
    pub rust_name: &'static str,
    /// The WGSL struct's name.
    pub wgsl_name: &'static str,
    /// The shader families whose dispatches fill this block: the stems of
    /// shaders/*.wgsl that declare the struct, or, when `generated`, the
    /// family of the run-time kernels whose WGSL is rendered from this layout
    /// (`wgsl_struct`).
    pub shaders: &'static [&'static str],
    pub generated: bool,
    /// Bytes of the struct (the WGSL struct's size: a multiple of its alignment).
    pub size: usize,
    pub fields: &'static [UniformField],
}

/// One member of a uniform block.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct UniformField {
    pub name: &'static str,
    /// The WGSL type, spelled as naga prints it ("u32", "vec4<f32>", "array<vec4<u32>, 2>").
    pub wgsl: &'static str,
    /// Byte offset from the start of the block.
    pub offset: usize,
}

/// Rust field types with a WGSL uniform counterpart of the same size.
pub trait WgslType {
    const WGSL: &'static str;
}

macro_rules! wgsl_types {
    ($($ty:ty => $wgsl:literal),* $(,)?) => {
        $(impl WgslType for $ty {
            const WGSL: &'static str = $wgsl;
        })*
    };
}

wgsl_types! {
    u32 => "u32",
    i32 => "i32",
    f32 => "f32",
    [u32; 4] => "vec4<u32>",
    [i32; 4] => "vec4<i32>",
    [f32; 4] => "vec4<f32>",
    [[u32; 4]; 2] => "array<vec4<u32>, 2>",
    [[i32; 4]; 2] => "array<vec4<i32>, 2>",
}

/// Declares a uniform block: a `#[repr(C)]` Pod struct (all fields public,
/// `Default` zero) and its `UniformBlock` layout.
///
/// ```ignore
/// uniform_block! {
///     /// softmax.wgsl `Params`.
///     pub struct SoftmaxParams: "Params" in "softmax" {
///         len: u32,
///         inner: u32,
///         n_rows: u32,
///         _pad: u32,
///     }
/// }
/// ```
///
/// `in "a", "b"` names the shaders that declare the WGSL struct; `generated
/// for "family"` a block whose WGSL text is rendered from the layout
/// (`wgsl_struct`) into kernels generated at run time.
#[macro_export]
macro_rules! uniform_block {
    (
        $(#[$meta:meta])*
        pub struct $name:ident: $wgsl:literal in $($shader:literal),+ {
            $($(#[$fmeta:meta])* $field:ident: $ty:ty),* $(,)?
        }
    ) => {
        $crate::uniform_block!(@struct [$(#[$meta])*] $name $wgsl [$($shader),+] false
            [$($(#[$fmeta])* $field: $ty),*]);
    };
    (
        $(#[$meta:meta])*
        pub struct $name:ident: $wgsl:literal generated for $shader:literal {
            $($(#[$fmeta:meta])* $field:ident: $ty:ty),* $(,)?
        }
    ) => {
        $crate::uniform_block!(@struct [$(#[$meta])*] $name $wgsl [$shader] true
            [$($(#[$fmeta])* $field: $ty),*]);
    };
    (@struct [$($meta:tt)*] $name:ident $wgsl:literal [$($shader:literal),+] $generated:literal
        [$($(#[$fmeta:meta])* $field:ident: $ty:ty),*]) => {
        $($meta)*
        #[repr(C)]
        #[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
        pub struct $name {
            $($(#[$fmeta])* pub $field: $ty),*
        }
        impl $crate::ops::uniforms::UniformBlock for $name {
            const LAYOUT: $crate::ops::uniforms::UniformLayout = $crate::ops::uniforms::UniformLayout {
                rust_name: stringify!($name),
                wgsl_name: $wgsl,
                shaders: &[$($shader),+],
                generated: $generated,
                size: ::core::mem::size_of::<$name>(),
                fields: &[$($crate::ops::uniforms::UniformField {
                    name: stringify!($field),
                    wgsl: <$ty as $crate::ops::uniforms::WgslType>::WGSL,
                    offset: ::core::mem::offset_of!($name, $field),
                }),*],
            };
        }
    };
}

/// The WGSL declaration of a block (one member per line), for kernels
/// generated at run time: the Rust struct is the one source of the layout.
pub fn wgsl_struct(layout: &UniformLayout) -> String {
    let mut s = format!("struct {} {{\n", layout.wgsl_name);
    for f in layout.fields {
        s.push_str(&format!("    {}: {},\n", f.name, f.wgsl));
    }
    s.push_str("}\n");
    s
}

/// The first 8 entries of `v`, zero-filled, as the `array<vec4<T>, 2>` of a
/// block (dims and strides of up to `MAX_RANK` dimensions).
pub fn vec4x2<T: Copy + Default>(v: &[T]) -> [[T; 4]; 2] {
    std::array::from_fn(|q| std::array::from_fn(|k| v.get(4 * q + k).copied().unwrap_or_default()))
}

/// The first 4 entries of `v`, zero-filled, as a `vec4<T>`.
pub fn vec4<T: Copy + Default>(v: &[T]) -> [T; 4] {
    std::array::from_fn(|k| v.get(k).copied().unwrap_or_default())
}
