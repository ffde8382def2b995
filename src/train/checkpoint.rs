//! Checkpoints as safetensors files: named tensors (PyTorch-style dotted
//! names such as `fc1.weight`, `optimizer.fc1.weight.exp_avg`) plus string
//! metadata. Written by our own small writer so that the bytes are
//! deterministic (keys sorted; the `safetensors` crate serialises metadata
//! from a HashMap), atomically (temp file + rename); read and validated by the
//! `safetensors` crate.

use crate::tensor::{DType, Data, Tensor, TensorInfo};
use crate::{Error, Result};
use half::f16;
use std::collections::BTreeMap;
use std::path::Path;

#[derive(Clone, Debug, Default, PartialEq)]
pub struct Checkpoint {
    pub tensors: BTreeMap<String, Tensor>,
    pub metadata: BTreeMap<String, String>,
}

fn dtype_name(d: DType) -> &'static str {
    match d {
        DType::F32 => "F32",
        DType::F16 => "F16",
        DType::U32 => "U32",
        DType::I32 => "I32",
    }
}

impl Checkpoint {
    pub fn new() -> Checkpoint {
        Checkpoint::default()
    }

    /// The bytes of the safetensors file.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut header = serde_json::Map::new();
        if !self.metadata.is_empty() {
            let m: serde_json::Map<String, serde_json::Value> =
                self.metadata.iter().map(|(k, v)| (k.clone(), serde_json::Value::String(v.clone()))).collect();
            header.insert("__metadata__".into(), serde_json::Value::Object(m));
        }
        let mut data = Vec::new();
        for (name, t) in &self.tensors {
            let mut bytes = t.to_gpu_bytes();
            bytes.truncate(t.numel() * t.dtype().size());
            let begin = data.len();
            data.extend_from_slice(&bytes);
            header.insert(
                name.clone(),
                serde_json::json!({"dtype": dtype_name(t.dtype()), "shape": t.dims(),
                "data_offsets": [begin, data.len()]}),
            );
        }
        // serde_json's map is a BTreeMap here (no preserve_order feature): keys come out sorted.
        let mut h = serde_json::Value::Object(header).to_string().into_bytes();
        h.resize(h.len().next_multiple_of(8), b' ');
        let mut out = Vec::with_capacity(8 + h.len() + data.len());
        out.extend_from_slice(&(h.len() as u64).to_le_bytes());
        out.extend_from_slice(&h);
        out.extend_from_slice(&data);
        out
    }

    /// Writes the file atomically.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        crate::fsutil::write_atomic(path.as_ref(), &self.to_bytes())
    }

    pub fn load(path: impl AsRef<Path>) -> Result<Checkpoint> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        Checkpoint::from_bytes(&bytes).map_err(|m| Error::file(path, m))
    }

    pub fn from_bytes(bytes: &[u8]) -> Result<Checkpoint, String> {
        let st =
            safetensors::SafeTensors::deserialize(bytes).map_err(|e| format!("not a valid safetensors file: {e}"))?;
        let (_, meta) =
            safetensors::SafeTensors::read_metadata(bytes).map_err(|e| format!("not a valid safetensors file: {e}"))?;
        let mut ck = Checkpoint::new();
        if let Some(m) = meta.metadata() {
            ck.metadata = m.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
        }
        let mut bad = Vec::new();
        for (name, view) in st.tensors() {
            let b = view.data();
            let data = match view.dtype() {
                safetensors::Dtype::F32 => Data::F32(bytemuck::pod_collect_to_vec(b)),
                safetensors::Dtype::F16 => Data::F16(bytemuck::pod_collect_to_vec::<u8, f16>(b)),
                safetensors::Dtype::U32 => Data::U32(bytemuck::pod_collect_to_vec(b)),
                safetensors::Dtype::I32 => Data::I32(bytemuck::pod_collect_to_vec(b)),
                other => {
                    bad.push(format!(
                        "{name}: dtype {other:?} is not supported (F32, F16, U32, I32 are; convert it before loading)"
                    ));
                    continue;
                }
            };
            match Tensor::new(view.shape().to_vec(), data) {
                Ok(t) => {
                    ck.tensors.insert(name, t);
                }
                Err(e) => bad.push(format!("{name}: {e}")),
            }
        }
        if !bad.is_empty() {
            bad.sort();
            return Err(bad.join("; "));
        }
        Ok(ck)
    }

    /// Checks that the checkpoint holds exactly `expected` (names, dtypes,
    /// shapes), listing every difference at once.
    pub fn check(&self, expected: &[(String, TensorInfo)]) -> Result<()> {
        let mut problems = Vec::new();
        for (name, info) in expected {
            match self.tensors.get(name) {
                None => problems.push(format!("missing {name} ({info})")),
                Some(t) if t.info() != *info => {
                    problems.push(format!("{name} is {} but the model needs {info}", t.info()))
                }
                Some(_) => {}
            }
        }
        for name in self.tensors.keys() {
            if !expected.iter().any(|(n, _)| n == name) {
                problems.push(format!("unexpected {name}"));
            }
        }
        if problems.is_empty() {
            Ok(())
        } else {
            Err(Error::Invalid(format!("checkpoint does not match the model: {}", problems.join("; "))))
        }
    }
}
