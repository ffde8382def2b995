//! `models/keypoints_sift.json`: SIFT-FPS keypoints in the schema of
//! `models/keypoints.json` (object id -> "name", "keypoints" (8 points,
//! mm), "center" (mm, the bounding-box centre)) plus "detections" (how many
//! surface points FPS chose from). `synth-rgbd` writes it beside
//! keypoints.json; `percept keypoints --data DIR` adds it to an existing
//! BOP copy from its models/obj_*.ply (mm; vertex colours are the texture,
//! a PLY without them renders grey and keeps only its shape's features).

use super::{SiftFps, sift_fps_keypoints};
use crate::data::mesh::{Mesh, read_ply};
use crate::data::ycb_objects::KEYPOINTS;
use crate::{Error, Result};
use serde_json::json;
use std::path::Path;

/// The file's text for (object id, name, result in mm) in id order.
pub fn keypoints_sift_json(objects: &[(u32, String, SiftFps)]) -> Result<String> {
    let mut map = serde_json::Map::new();
    for (id, name, s) in objects {
        map.insert(
            id.to_string(),
            json!({"name": name, "keypoints": s.keypoints, "center": s.centre, "detections": s.detections}),
        );
    }
    serde_json::to_string_pretty(&serde_json::Value::Object(map)).map_err(|e| Error::Invalid(e.to_string()))
}

/// SIFT-FPS of several meshes (mm) on up to two threads, in input order (each result depends on its mesh only).
pub fn sift_fps_all(meshes: &[(u32, String, Mesh)]) -> Result<Vec<(u32, String, SiftFps)>> {
    let half = meshes.len().div_ceil(2);
    let run = |part: &[(u32, String, Mesh)]| -> Result<Vec<(u32, String, SiftFps)>> {
        part.iter()
            .map(|(id, name, m)| {
                let s = sift_fps_keypoints(m, KEYPOINTS)
                    .map_err(|e| Error::Invalid(format!("object {id} ({name}): {e}")))?;
                Ok((*id, name.clone(), s))
            })
            .collect()
    };
    let (a, b) = std::thread::scope(|sc| {
        let second = sc.spawn(|| run(&meshes[half..]));
        let first = run(&meshes[..half]);
        (first, second.join().unwrap_or_else(|_| Err(Error::Invalid("sift-fps: a worker thread panicked".into()))))
    });
    let mut out = a?;
    out.extend(b?);
    Ok(out)
}

/// The object id of a BOP model file name (obj_000005.ply -> 5).
fn model_id(name: &str) -> Option<u32> {
    let digits = name.strip_prefix("obj_")?.strip_suffix(".ply")?;
    (digits.len() == 6 && digits.bytes().all(|b| b.is_ascii_digit())).then(|| digits.parse().ok())?
}

/// Object names from an existing keypoints.json, where it has them.
fn names_of(models: &Path) -> Result<serde_json::Value> {
    let p = models.join("keypoints.json");
    if !p.exists() {
        return Ok(serde_json::Value::Null);
    }
    let text = std::fs::read_to_string(&p).map_err(|e| Error::io(&p, e))?;
    serde_json::from_str(&text).map_err(|e| Error::file(&p, format!("is not valid JSON: {e}")))
}

/// Computes SIFT-FPS keypoints for every models/obj_*.ply of the BOP copy
/// `dir` and writes models/keypoints_sift.json atomically (nothing is
/// written when any model fails). Returns the results (mm), in id order.
pub fn write_dataset_keypoints(dir: &Path) -> Result<Vec<(u32, String, SiftFps)>> {
    let models = dir.join("models");
    let entries = std::fs::read_dir(&models).map_err(|e| Error::io(&models, e))?;
    let mut ids = Vec::new();
    for e in entries {
        let e = e.map_err(|e| Error::io(&models, e))?;
        if let Some(id) = model_id(&e.file_name().to_string_lossy()) {
            ids.push(id);
        }
    }
    ids.sort_unstable();
    if ids.is_empty() {
        return Err(Error::file(&models, "has no model files obj_NNNNNN.ply"));
    }
    let names = names_of(&models)?;
    let mut meshes = Vec::with_capacity(ids.len());
    for id in ids {
        let ply = models.join(format!("obj_{id:06}.ply"));
        let name = names
            .get(id.to_string())
            .and_then(|e| e.get("name"))
            .and_then(|n| n.as_str())
            .map_or_else(|| format!("obj_{id:06}"), str::to_string);
        meshes.push((id, name, read_ply(&ply)?));
    }
    let results = sift_fps_all(&meshes)?;
    let text = keypoints_sift_json(&results)?;
    crate::fsutil::write_atomic(&models.join("keypoints_sift.json"), text.as_bytes())?;
    Ok(results)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn model_file_names_give_ids() {
        assert_eq!(model_id("obj_000005.ply"), Some(5));
        assert_eq!(model_id("obj_000022.ply"), Some(22));
        for bad in ["obj_5.ply", "obj_00000a.ply", "models_info.json", "obj_000005.ply.tmp"] {
            assert_eq!(model_id(bad), None, "{bad}");
        }
    }
}
