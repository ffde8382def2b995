//! Host tensors: a dtype, a shape and a flat row-major buffer.
//!
//! On the GPU every tensor lives in a storage buffer of 32-bit words; f16 values
//! are packed two per word (element 2i in the low half), so kernels that move
//! f16 data need no SHADER_F16 support.

use crate::{Error, Result, shape_err};
use half::f16;
use std::fmt;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum DType {
    F32,
    F16,
    U32,
    I32,
}

impl DType {
    pub const ALL: [DType; 4] = [DType::F32, DType::F16, DType::U32, DType::I32];

    /// Bytes per element.
    pub fn size(self) -> usize {
        match self {
            DType::F16 => 2,
            _ => 4,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            DType::F32 => "f32",
            DType::F16 => "f16",
            DType::U32 => "u32",
            DType::I32 => "i32",
        }
    }
    pub fn parse(s: &str) -> Result<DType> {
        DType::ALL
            .into_iter()
            .find(|d| d.name() == s)
            .ok_or_else(|| Error::Attr(format!("unknown dtype '{s}' (expected f32, f16, u32 or i32)")))
    }
    pub fn is_float(self) -> bool {
        matches!(self, DType::F32 | DType::F16)
    }
}

impl fmt::Display for DType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Dimensions of a tensor, outermost first. Rank 0 is a scalar with one element.
#[derive(Clone, Debug, PartialEq, Eq, Hash, Default)]
pub struct Shape(pub Vec<usize>);

impl Shape {
    pub fn new(dims: impl Into<Vec<usize>>) -> Shape {
        Shape(dims.into())
    }
    pub fn scalar() -> Shape {
        Shape(Vec::new())
    }
    pub fn dims(&self) -> &[usize] {
        &self.0
    }
    pub fn rank(&self) -> usize {
        self.0.len()
    }
    pub fn numel(&self) -> usize {
        self.0.iter().product()
    }
    /// Row-major strides in elements.
    pub fn strides(&self) -> Vec<usize> {
        let mut s = vec![1; self.rank()];
        for i in (0..self.rank().saturating_sub(1)).rev() {
            s[i] = s[i + 1] * self.0[i + 1];
        }
        s
    }
    /// Resolves a possibly negative axis (-1 = last) against this rank.
    pub fn axis(&self, axis: i64, what: &str) -> Result<usize> {
        let r = self.rank() as i64;
        let a = if axis < 0 { axis + r } else { axis };
        if a < 0 || a >= r {
            return Err(shape_err!("{what}: axis {axis} is out of range for shape {self} (rank {r})"));
        }
        Ok(a as usize)
    }
}

impl fmt::Display for Shape {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "[")?;
        for (i, d) in self.0.iter().enumerate() {
            if i > 0 {
                write!(f, ", ")?;
            }
            write!(f, "{d}")?;
        }
        write!(f, "]")
    }
}

impl From<Vec<usize>> for Shape {
    fn from(v: Vec<usize>) -> Shape {
        Shape(v)
    }
}
impl From<&[usize]> for Shape {
    fn from(v: &[usize]) -> Shape {
        Shape(v.to_vec())
    }
}
impl<const N: usize> From<[usize; N]> for Shape {
    fn from(v: [usize; N]) -> Shape {
        Shape(v.to_vec())
    }
}

/// What a graph knows of a value before it runs: its dtype and shape.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct TensorInfo {
    pub dtype: DType,
    pub shape: Shape,
}

impl TensorInfo {
    pub fn new(dtype: DType, shape: impl Into<Shape>) -> TensorInfo {
        TensorInfo { dtype, shape: shape.into() }
    }
    pub fn numel(&self) -> usize {
        self.shape.numel()
    }
    /// Bytes of the storage buffer that holds this value on the GPU: whole
    /// 32-bit words, at least four (wgpu refuses zero-sized bindings, and a
    /// kernel may view an empty tensor as an array of vec4).
    pub fn gpu_bytes(&self) -> u64 {
        let bytes = (self.numel() * self.dtype.size()) as u64;
        bytes.div_ceil(4).max(4) * 4
    }
}

impl fmt::Display for TensorInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}{}", self.dtype, self.shape)
    }
}

/// The elements of a tensor, typed.
#[derive(Clone, Debug, PartialEq)]
pub enum Data {
    F32(Vec<f32>),
    F16(Vec<f16>),
    U32(Vec<u32>),
    I32(Vec<i32>),
}

impl Data {
    pub fn dtype(&self) -> DType {
        match self {
            Data::F32(_) => DType::F32,
            Data::F16(_) => DType::F16,
            Data::U32(_) => DType::U32,
            Data::I32(_) => DType::I32,
        }
    }
    pub fn len(&self) -> usize {
        match self {
            Data::F32(v) => v.len(),
            Data::F16(v) => v.len(),
            Data::U32(v) => v.len(),
            Data::I32(v) => v.len(),
        }
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The elements at `idx`, in that order.
    pub fn gather(&self, idx: &[usize]) -> Data {
        match self {
            Data::F32(v) => Data::F32(idx.iter().map(|&i| v[i]).collect()),
            Data::F16(v) => Data::F16(idx.iter().map(|&i| v[i]).collect()),
            Data::U32(v) => Data::U32(idx.iter().map(|&i| v[i]).collect()),
            Data::I32(v) => Data::I32(idx.iter().map(|&i| v[i]).collect()),
        }
    }

    /// All parts one after another; every part must have the dtype of the first.
    pub fn concat(parts: &[&Data]) -> Option<Data> {
        let first = parts.first()?;
        let mut out = Data::zeros(first.dtype(), 0);
        for p in parts {
            match (&mut out, p) {
                (Data::F32(o), Data::F32(v)) => o.extend_from_slice(v),
                (Data::F16(o), Data::F16(v)) => o.extend_from_slice(v),
                (Data::U32(o), Data::U32(v)) => o.extend_from_slice(v),
                (Data::I32(o), Data::I32(v)) => o.extend_from_slice(v),
                _ => return None,
            }
        }
        Some(out)
    }

    pub fn zeros(dtype: DType, n: usize) -> Data {
        match dtype {
            DType::F32 => Data::F32(vec![0.0; n]),
            DType::F16 => Data::F16(vec![f16::ZERO; n]),
            DType::U32 => Data::U32(vec![0; n]),
            DType::I32 => Data::I32(vec![0; n]),
        }
    }
}

/// A host tensor. Row-major, contiguous, owned.
#[derive(Clone, Debug, PartialEq)]
pub struct Tensor {
    shape: Shape,
    data: Data,
}

impl Tensor {
    pub fn new(shape: impl Into<Shape>, data: Data) -> Result<Tensor> {
        let shape = shape.into();
        if shape.numel() != data.len() {
            return Err(shape_err!("tensor of shape {shape} needs {} elements, got {}", shape.numel(), data.len()));
        }
        Ok(Tensor { shape, data })
    }
    pub fn from_f32(shape: impl Into<Shape>, v: Vec<f32>) -> Result<Tensor> {
        Tensor::new(shape, Data::F32(v))
    }
    pub fn from_f16(shape: impl Into<Shape>, v: Vec<f16>) -> Result<Tensor> {
        Tensor::new(shape, Data::F16(v))
    }
    pub fn from_u32(shape: impl Into<Shape>, v: Vec<u32>) -> Result<Tensor> {
        Tensor::new(shape, Data::U32(v))
    }
    pub fn from_i32(shape: impl Into<Shape>, v: Vec<i32>) -> Result<Tensor> {
        Tensor::new(shape, Data::I32(v))
    }
    pub fn scalar_f32(v: f32) -> Tensor {
        Tensor { shape: Shape::scalar(), data: Data::F32(vec![v]) }
    }
    pub fn zeros(dtype: DType, shape: impl Into<Shape>) -> Tensor {
        let shape = shape.into();
        let n = shape.numel();
        Tensor { shape, data: Data::zeros(dtype, n) }
    }

    pub fn dtype(&self) -> DType {
        self.data.dtype()
    }
    pub fn shape(&self) -> &Shape {
        &self.shape
    }
    pub fn dims(&self) -> &[usize] {
        self.shape.dims()
    }
    pub fn numel(&self) -> usize {
        self.data.len()
    }
    pub fn info(&self) -> TensorInfo {
        TensorInfo { dtype: self.dtype(), shape: self.shape.clone() }
    }
    pub fn data(&self) -> &Data {
        &self.data
    }
    pub fn into_data(self) -> Data {
        self.data
    }

    /// The same elements under another shape with as many elements.
    pub fn reshape(self, shape: impl Into<Shape>) -> Result<Tensor> {
        Tensor::new(shape, self.data)
    }

    fn wrong_dtype(&self, want: DType) -> Error {
        shape_err!("expected a {want} tensor, got {}{}", self.dtype(), self.shape)
    }
    pub fn as_f32(&self) -> Result<&[f32]> {
        match &self.data {
            Data::F32(v) => Ok(v),
            _ => Err(self.wrong_dtype(DType::F32)),
        }
    }
    pub fn as_f16(&self) -> Result<&[f16]> {
        match &self.data {
            Data::F16(v) => Ok(v),
            _ => Err(self.wrong_dtype(DType::F16)),
        }
    }
    pub fn as_u32(&self) -> Result<&[u32]> {
        match &self.data {
            Data::U32(v) => Ok(v),
            _ => Err(self.wrong_dtype(DType::U32)),
        }
    }
    pub fn as_i32(&self) -> Result<&[i32]> {
        match &self.data {
            Data::I32(v) => Ok(v),
            _ => Err(self.wrong_dtype(DType::I32)),
        }
    }

    /// Every element widened to f64 (exact for all four dtypes); for comparisons and printing.
    pub fn to_f64_vec(&self) -> Vec<f64> {
        match &self.data {
            Data::F32(v) => v.iter().map(|&x| x as f64).collect(),
            Data::F16(v) => v.iter().map(|&x| x.to_f64()).collect(),
            Data::U32(v) => v.iter().map(|&x| x as f64).collect(),
            Data::I32(v) => v.iter().map(|&x| x as f64).collect(),
        }
    }

    /// The element `i` reinterpreted as its 32-bit (or 16-bit) pattern, for exact comparisons.
    pub fn bits(&self, i: usize) -> u32 {
        match &self.data {
            Data::F32(v) => v[i].to_bits(),
            Data::F16(v) => v[i].to_bits() as u32,
            Data::U32(v) => v[i],
            Data::I32(v) => v[i] as u32,
        }
    }

    /// Little-endian bytes as they lie in a GPU storage buffer (see `TensorInfo::gpu_bytes`).
    pub fn to_gpu_bytes(&self) -> Vec<u8> {
        let mut out: Vec<u8> = match &self.data {
            Data::F32(v) => bytemuck::cast_slice(v).to_vec(),
            Data::F16(v) => bytemuck::cast_slice(v).to_vec(),
            Data::U32(v) => bytemuck::cast_slice(v).to_vec(),
            Data::I32(v) => bytemuck::cast_slice(v).to_vec(),
        };
        out.resize(self.info().gpu_bytes() as usize, 0);
        out
    }

    /// The inverse of `to_gpu_bytes`; `bytes` may be longer than the tensor (padding).
    pub fn from_gpu_bytes(info: &TensorInfo, bytes: &[u8]) -> Result<Tensor> {
        let n = info.numel();
        let need = n * info.dtype.size();
        if bytes.len() < need {
            return Err(Error::Device(format!("read back {} bytes for {info}, need {need}", bytes.len())));
        }
        let b = &bytes[..need];
        let data = match info.dtype {
            // pod_collect_to_vec copies, so the byte slice need not be aligned.
            DType::F32 => Data::F32(bytemuck::pod_collect_to_vec(b)),
            DType::U32 => Data::U32(bytemuck::pod_collect_to_vec(b)),
            DType::I32 => Data::I32(bytemuck::pod_collect_to_vec(b)),
            DType::F16 => Data::F16(bytemuck::pod_collect_to_vec(b)),
        };
        Tensor::new(info.shape.clone(), data)
    }
}

/// f32 -> IEEE binary16 bits: round to nearest even, overflow to infinity,
/// NaN stays NaN. The same integer algorithm as `f32_to_f16_bits` in
/// shaders/common.wgsl, so CPU and GPU casts agree bit for bit.
pub fn f32_to_f16_bits(x: f32) -> u16 {
    let b = x.to_bits();
    let sign = (b >> 16) & 0x8000;
    let e = (b >> 23) & 0xff;
    let m = b & 0x7f_ffff;
    if e == 0xff {
        let nan_bit = if m != 0 { 0x200 } else { 0 };
        return (sign | 0x7c00 | nan_bit | (m >> 13)) as u16;
    }
    let he = e as i32 - 127 + 15;
    if he >= 31 {
        return (sign | 0x7c00) as u16;
    }
    if he <= 0 {
        if 14 - he > 24 {
            return sign as u16;
        }
        let mm = m | 0x80_0000;
        let shift = (14 - he) as u32;
        let mut hm = mm >> shift;
        let round_bit = 1u32 << (shift - 1);
        if mm & round_bit != 0 && mm & (3 * round_bit - 1) != 0 {
            hm += 1;
        }
        return (sign | hm) as u16;
    }
    let base = sign | ((he as u32) << 10) | (m >> 13);
    if m & 0x1000 != 0 && m & 0x2fff != 0 { (base + 1) as u16 } else { base as u16 }
}
