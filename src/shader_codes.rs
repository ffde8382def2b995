//! Op codes shared by Rust and WGSL: the values a kernel switches on (the
//! unary or binary op, the reduction, a dtype, a sort key's kind), each
//! family one Rust enum declared with `shader_codes!`. `shaders::source`
//! prepends the family's values as named WGSL constants
//! (`const BINARY_MAX: u32 = 4u;`) to the shaders that switch on it, so the
//! shaders say `case BINARY_MAX:` and Rust passes `BinaryOp::Max`: no number
//! is written on either side. tests/shader_codes.rs checks that every value
//! is used and no shader of a family matches a bare number.

use crate::ops::codes::{DTypeCode, UnaryCode};
use crate::ops::elementwise::BinaryOp;
use crate::ops::reduce::ReduceOp;
use crate::ops::sort::KeyKind;

/// One family of codes: its values by WGSL name, and the shaders that use them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CodeFamily {
    /// The Rust enum's name.
    pub rust_name: &'static str,
    /// Stems of the shaders that get the constants.
    pub shaders: &'static [&'static str],
    /// (WGSL constant name, value) per variant.
    pub codes: &'static [(&'static str, u32)],
}

/// An enum whose variants are codes a shader switches on.
pub trait ShaderCode: Copy {
    const FAMILY: CodeFamily;
    fn code(self) -> u32;
}

/// Declares a code family: a fieldless enum with explicit discriminants, each
/// variant naming its WGSL constant, and the shaders that switch on it.
///
/// ```ignore
/// shader_codes! {
///     #[derive(Clone, Copy, Debug, PartialEq, Eq)]
///     pub enum KeyKind in "sort" {
///         U32 = 0 => "KEY_U32",
///         I32 = 1 => "KEY_I32",
///     }
/// }
/// ```
#[macro_export]
macro_rules! shader_codes {
    (
        $(#[$meta:meta])*
        pub enum $name:ident in $($shader:literal),+ {
            $($(#[$vmeta:meta])* $variant:ident = $value:literal => $wgsl:literal),+ $(,)?
        }
    ) => {
        $(#[$meta])*
        pub enum $name {
            $($(#[$vmeta])* $variant = $value),+
        }
        impl $crate::shader_codes::ShaderCode for $name {
            const FAMILY: $crate::shader_codes::CodeFamily = $crate::shader_codes::CodeFamily {
                rust_name: stringify!($name),
                shaders: &[$($shader),+],
                codes: &[$(($wgsl, $value)),+],
            };
            fn code(self) -> u32 {
                self as u32
            }
        }
    };
}

/// Every code family.
pub const FAMILIES: &[CodeFamily] =
    &[UnaryCode::FAMILY, BinaryOp::FAMILY, ReduceOp::FAMILY, DTypeCode::FAMILY, KeyKind::FAMILY];

/// The WGSL constants of the families shaders/STEM.wgsl switches on (empty
/// for the other shaders), one `const NAME: u32 = Vu;` line per code.
pub fn wgsl_constants(stem: &str) -> String {
    let mut s = String::new();
    for f in FAMILIES.iter().filter(|f| f.shaders.contains(&stem)) {
        s.push_str(&format!("// {} codes (src/shader_codes.rs)\n", f.rust_name));
        for (name, value) in f.codes {
            s.push_str(&format!("const {name}: u32 = {value}u;\n"));
        }
    }
    s
}
