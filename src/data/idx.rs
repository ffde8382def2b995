//! IDX files (the format of MNIST and Fashion-MNIST), plain or gzipped:
//! a big-endian header (magic 0x00000803 for u8 images [N, rows, cols],
//! 0x00000801 for u8 labels [N]) followed by the bytes. Readers check the
//! magic number and that the payload has exactly the size the header says.

use crate::{Error, Result};
use std::io::Read;
use std::path::Path;

pub const IMAGES_MAGIC: u32 = 0x0000_0803;
pub const LABELS_MAGIC: u32 = 0x0000_0801;

/// Grey images of one size, row-major, 0..=255.
#[derive(Clone, Debug, PartialEq)]
pub struct Images {
    pub count: usize,
    pub rows: usize,
    pub cols: usize,
    pub pixels: Vec<u8>,
}

impl Images {
    pub fn image(&self, i: usize) -> &[u8] {
        let n = self.rows * self.cols;
        &self.pixels[i * n..(i + 1) * n]
    }
}

/// The bytes of a file, gunzipped when they start with the gzip magic.
pub fn read_maybe_gz(path: &Path) -> Result<Vec<u8>> {
    let raw = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    gunzip_if_needed(&raw).map_err(|msg| Error::file(path, msg))
}

pub fn gunzip_if_needed(raw: &[u8]) -> std::result::Result<Vec<u8>, String> {
    if raw.starts_with(&[0x1f, 0x8b]) {
        let mut out = Vec::new();
        flate2::read::GzDecoder::new(raw).read_to_end(&mut out).map_err(|e| format!("not a valid gzip file: {e}"))?;
        Ok(out)
    } else {
        Ok(raw.to_vec())
    }
}

fn be32(b: &[u8], at: usize) -> u32 {
    u32::from_be_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

/// Parses IDX image bytes; `what` names the source in errors.
pub fn parse_images(b: &[u8]) -> std::result::Result<Images, String> {
    if b.len() < 16 {
        return Err(format!("IDX image file too short ({} bytes; the header alone is 16)", b.len()));
    }
    let magic = be32(b, 0);
    if magic != IMAGES_MAGIC {
        return Err(format!("not an IDX image file: magic number {magic:#010x}, expected {IMAGES_MAGIC:#010x}"));
    }
    let (count, rows, cols) = (be32(b, 4) as usize, be32(b, 8) as usize, be32(b, 12) as usize);
    let want = count.checked_mul(rows).and_then(|v| v.checked_mul(cols)).ok_or("IDX image header sizes overflow")?;
    if b.len() - 16 != want {
        return Err(format!(
            "IDX header says {count} images of {rows}x{cols} ({want} bytes) but the file has {} bytes of pixels",
            b.len() - 16
        ));
    }
    Ok(Images { count, rows, cols, pixels: b[16..].to_vec() })
}

/// Parses IDX label bytes.
pub fn parse_labels(b: &[u8]) -> std::result::Result<Vec<u8>, String> {
    if b.len() < 8 {
        return Err(format!("IDX label file too short ({} bytes; the header alone is 8)", b.len()));
    }
    let magic = be32(b, 0);
    if magic != LABELS_MAGIC {
        return Err(format!("not an IDX label file: magic number {magic:#010x}, expected {LABELS_MAGIC:#010x}"));
    }
    let count = be32(b, 4) as usize;
    if b.len() - 8 != count {
        return Err(format!("IDX header says {count} labels but the file has {}", b.len() - 8));
    }
    Ok(b[8..].to_vec())
}

/// Reads an image file and its label file and checks that they agree.
pub fn read_labelled(images: &Path, labels: &Path) -> Result<(Images, Vec<u8>)> {
    let im = parse_images(&read_maybe_gz(images)?).map_err(|m| Error::file(images, m))?;
    let lb = parse_labels(&read_maybe_gz(labels)?).map_err(|m| Error::file(labels, m))?;
    if lb.len() != im.count {
        return Err(Error::file(
            labels,
            format!("{} labels for {} images in {}", lb.len(), im.count, images.display()),
        ));
    }
    Ok((im, lb))
}
