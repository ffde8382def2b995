//! NumPy `.npy` files: the exchange format of `percept op`, `--dump` and tests.
//!
//! Read: format versions 1-3, little- or big-endian `f4 f2 u4 i4`, and the
//! integer types NumPy makes by default (`i8`/`u8`, i.e. int64/uint64), which are
//! narrowed to i32/u32 only when every value fits. C or Fortran order. Anything
//! else (float64, bool, structured dtypes, truncated or overlong data) is refused
//! with a message that names the file and says what to do.
//! Write: format 1.0, C order, atomically (temp file, then rename).

use crate::tensor::{DType, Data, Shape, Tensor};
use crate::{Error, Result};
use half::f16;
use std::path::Path;

const MAGIC: &[u8; 6] = b"\x93NUMPY";

/// Reads a tensor from a `.npy` file.
pub fn read(path: impl AsRef<Path>) -> Result<Tensor> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    decode(&bytes).map_err(|msg| Error::file(path, msg))
}

/// Writes a tensor to a `.npy` file; the file appears whole or not at all.
pub fn write(path: impl AsRef<Path>, t: &Tensor) -> Result<()> {
    crate::fsutil::write_atomic(path.as_ref(), &encode(t))
}

/// The bytes of a `.npy` file holding `t`.
pub fn encode(t: &Tensor) -> Vec<u8> {
    let descr = match t.dtype() {
        DType::F32 => "<f4",
        DType::F16 => "<f2",
        DType::U32 => "<u4",
        DType::I32 => "<i4",
    };
    let dims = t.dims();
    let shape = match dims.len() {
        0 => "()".to_string(),
        1 => format!("({},)", dims[0]),
        _ => format!("({})", dims.iter().map(|d| d.to_string()).collect::<Vec<_>>().join(", ")),
    };
    let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    // Pad with spaces so that magic + version + length + header + '\n' is a multiple of 64.
    let unpadded = MAGIC.len() + 2 + 2 + header.len() + 1;
    header.push_str(&" ".repeat(unpadded.next_multiple_of(64) - unpadded));
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + t.numel() * t.dtype().size());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&[1, 0]);
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    let mut data = t.to_gpu_bytes();
    data.truncate(t.numel() * t.dtype().size());
    out.extend_from_slice(&data);
    out
}

/// Parses the bytes of a `.npy` file; the error is a message without the path.
pub fn decode(bytes: &[u8]) -> Result<Tensor, String> {
    if bytes.len() < 10 || &bytes[..6] != MAGIC {
        return Err("not a .npy file (missing the \\x93NUMPY magic)".into());
    }
    let (major, minor) = (bytes[6], bytes[7]);
    let (header_len, header_start) = match major {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10usize),
        2 | 3 => {
            if bytes.len() < 12 {
                return Err("truncated .npy header".into());
            }
            (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12)
        }
        _ => return Err(format!("unsupported .npy format version {major}.{minor} (1.0-3.0 are read)")),
    };
    let data_start =
        header_start.checked_add(header_len).filter(|&e| e <= bytes.len()).ok_or("truncated .npy header")?;
    let header = std::str::from_utf8(&bytes[header_start..data_start]).map_err(|_| "the .npy header is not text")?;
    let h = parse_header(header)?;
    let numel = h.shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d)).ok_or("shape too large")?;
    let item = h.kind.item_size();
    let body = &bytes[data_start..];
    let need = numel.checked_mul(item).ok_or("shape too large")?;
    if body.len() != need {
        return Err(format!(
            "shape {} of {} needs {need} data bytes, the file has {}",
            Shape::new(h.shape.clone()),
            h.descr,
            body.len()
        ));
    }
    let data = h.kind.decode(body, h.big_endian)?;
    let t = Tensor::new(h.shape.clone(), data).map_err(|e| e.to_string())?;
    if h.fortran_order && h.shape.len() > 1 { Ok(fortran_to_c(&t)) } else { Ok(t) }
}

/// The element types a file may hold.
#[derive(Clone, Copy)]
enum Kind {
    F32,
    F16,
    U32,
    I32,
    I64,
    U64,
}

impl Kind {
    fn item_size(self) -> usize {
        match self {
            Kind::F16 => 2,
            Kind::F32 | Kind::U32 | Kind::I32 => 4,
            Kind::I64 | Kind::U64 => 8,
        }
    }

    fn decode(self, body: &[u8], big_endian: bool) -> Result<Data, String> {
        let n = self.item_size();
        let word = |c: &[u8]| -> [u8; 8] {
            let mut w = [0u8; 8];
            w[..n].copy_from_slice(c);
            if big_endian {
                w[..n].reverse();
            }
            w
        };
        let words = body.chunks_exact(n).map(word);
        Ok(match self {
            Kind::F32 => Data::F32(words.map(|w| f32::from_le_bytes([w[0], w[1], w[2], w[3]])).collect()),
            Kind::F16 => Data::F16(words.map(|w| f16::from_le_bytes([w[0], w[1]])).collect()),
            Kind::U32 => Data::U32(words.map(|w| u32::from_le_bytes([w[0], w[1], w[2], w[3]])).collect()),
            Kind::I32 => Data::I32(words.map(|w| i32::from_le_bytes([w[0], w[1], w[2], w[3]])).collect()),
            Kind::I64 => Data::I32(
                words
                    .map(|w| {
                        let v = i64::from_le_bytes(w);
                        i32::try_from(v).map_err(|_| format!("int64 value {v} does not fit in int32"))
                    })
                    .collect::<Result<_, _>>()?,
            ),
            Kind::U64 => Data::U32(
                words
                    .map(|w| {
                        let v = u64::from_le_bytes(w);
                        u32::try_from(v).map_err(|_| format!("uint64 value {v} does not fit in uint32"))
                    })
                    .collect::<Result<_, _>>()?,
            ),
        })
    }
}

struct Header {
    descr: String,
    kind: Kind,
    big_endian: bool,
    fortran_order: bool,
    shape: Vec<usize>,
}

/// Parses the Python dict literal of a `.npy` header.
fn parse_header(text: &str) -> Result<Header, String> {
    let mut p = Lexer { s: text.trim_end_matches(['\n', ' ', '\0']).as_bytes(), i: 0 };
    let (mut descr, mut fortran, mut shape) = (None, None, None);
    p.expect(b'{')?;
    loop {
        p.skip_ws();
        if p.eat(b'}') {
            break;
        }
        let key = p.string()?;
        p.expect(b':')?;
        match key.as_str() {
            "descr" => {
                descr =
                    Some(p.string().map_err(|_| "only simple dtypes are supported, not structured ones".to_string())?)
            }
            "fortran_order" => fortran = Some(p.boolean()?),
            "shape" => shape = Some(p.int_tuple()?),
            other => return Err(format!("unexpected key '{other}' in the .npy header")),
        }
        p.skip_ws();
        if !p.eat(b',') {
            p.expect(b'}')?;
            break;
        }
    }
    let descr = descr.ok_or("the .npy header has no 'descr'")?;
    let fortran_order = fortran.ok_or("the .npy header has no 'fortran_order'")?;
    let shape = shape.ok_or("the .npy header has no 'shape'")?;
    // By characters: the header is text, and its first character need not be ASCII.
    let order = descr.chars().next().unwrap_or(' ');
    let code = &descr[order.len_utf8().min(descr.len())..];
    let big_endian = match order {
        '<' | '|' | '=' => false,
        '>' => true,
        _ => return Err(format!("cannot read dtype '{descr}'")),
    };
    let kind = match code {
        "f4" => Kind::F32,
        "f2" => Kind::F16,
        "u4" => Kind::U32,
        "i4" => Kind::I32,
        "i8" => Kind::I64,
        "u8" => Kind::U64,
        "f8" => return Err("dtype float64 is not supported: save it as float32 (x.astype(np.float32))".into()),
        _ => return Err(format!("dtype '{descr}' is not supported (float32, float16, uint32, int32 are)")),
    };
    Ok(Header { descr, kind, big_endian, fortran_order, shape })
}

struct Lexer<'a> {
    s: &'a [u8],
    i: usize,
}

impl Lexer<'_> {
    fn skip_ws(&mut self) {
        while self.i < self.s.len() && self.s[self.i].is_ascii_whitespace() {
            self.i += 1;
        }
    }
    fn eat(&mut self, c: u8) -> bool {
        self.skip_ws();
        if self.s.get(self.i) == Some(&c) {
            self.i += 1;
            true
        } else {
            false
        }
    }
    fn expect(&mut self, c: u8) -> Result<(), String> {
        if self.eat(c) {
            Ok(())
        } else {
            Err(format!("malformed .npy header: expected '{}' at byte {}", c as char, self.i))
        }
    }
    fn string(&mut self) -> Result<String, String> {
        self.skip_ws();
        let q = *self.s.get(self.i).ok_or("malformed .npy header: unexpected end")?;
        if q != b'\'' && q != b'"' {
            return Err(format!("malformed .npy header: expected a string at byte {}", self.i));
        }
        let start = self.i + 1;
        let end =
            self.s[start..].iter().position(|&c| c == q).ok_or("malformed .npy header: unterminated string")? + start;
        self.i = end + 1;
        Ok(String::from_utf8_lossy(&self.s[start..end]).into_owned())
    }
    fn boolean(&mut self) -> Result<bool, String> {
        self.skip_ws();
        for (word, v) in [("True", true), ("False", false)] {
            if self.s[self.i..].starts_with(word.as_bytes()) {
                self.i += word.len();
                return Ok(v);
            }
        }
        Err("malformed .npy header: fortran_order is not True or False".into())
    }
    fn int_tuple(&mut self) -> Result<Vec<usize>, String> {
        self.expect(b'(')?;
        let mut dims = Vec::new();
        loop {
            self.skip_ws();
            if self.eat(b')') {
                return Ok(dims);
            }
            let start = self.i;
            while self.i < self.s.len() && self.s[self.i].is_ascii_digit() {
                self.i += 1;
            }
            let digits = std::str::from_utf8(&self.s[start..self.i]).unwrap_or("");
            let d =
                digits.parse::<usize>().map_err(|_| format!("malformed .npy header: bad dimension at byte {start}"))?;
            dims.push(d);
            if !self.eat(b',') {
                self.expect(b')')?;
                return Ok(dims);
            }
        }
    }
}

/// Reorders a Fortran-order (column-major) tensor into C order.
fn fortran_to_c(t: &Tensor) -> Tensor {
    let dims = t.dims().to_vec();
    let n = t.numel();
    // Element at C multi-index (i0..ik) sits at Fortran offset sum(i_j * fstride_j).
    let mut fstride = vec![1usize; dims.len()];
    for j in 1..dims.len() {
        fstride[j] = fstride[j - 1] * dims[j - 1];
    }
    let cstride = t.shape().strides();
    let src = |c: usize| -> usize { (0..dims.len()).map(|j| (c / cstride[j]) % dims[j] * fstride[j]).sum() };
    let data = match t.data() {
        Data::F32(v) => Data::F32((0..n).map(|c| v[src(c)]).collect()),
        Data::F16(v) => Data::F16((0..n).map(|c| v[src(c)]).collect()),
        Data::U32(v) => Data::U32((0..n).map(|c| v[src(c)]).collect()),
        Data::I32(v) => Data::I32((0..n).map(|c| v[src(c)]).collect()),
    };
    Tensor::new(dims, data).expect("same element count")
}
