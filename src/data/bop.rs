//! The BOP dataset layout (Hodaň et al., the BOP toolkit's
//! docs/bop_datasets_format.md), read and written:
//!
//! ```text
//! DATASET/camera.json                 default intrinsics
//! DATASET/models/models_info.json     per obj_id: diameter, min_x.., size_x..,
//!                                     symmetries_discrete (4x4 row-major, mm),
//!                                     symmetries_continuous (axis, offset mm)
//! DATASET/models/obj_000001.ply       models in mm
//! DATASET/SPLIT/SCENE(6 digits)/scene_camera.json   per im_id: cam_K, depth_scale, cam_R_w2c, cam_t_w2c (mm)
//!                              scene_gt.json       per im_id: [obj_id, cam_R_m2c, cam_t_m2c (mm)]
//!                              scene_gt_info.json  per im_id: [bbox_obj, bbox_visib, px_count_*, visib_fract]
//!                              rgb/IM.png  depth/IM.png (u16, depth * depth_scale = mm)
//!                              mask/IM_GT.png  mask_visib/IM_GT.png
//! ```
//!
//! Matrices are row-major; translations are millimetres on disk and metres
//! in the structs below (`t_m`), converted here once. A malformed file gives
//! one error naming the file, the image id and the field.

use crate::{Error, Result};
use serde_json::{Map, Value, json};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One image's camera (scene_camera.json).
#[derive(Clone, Debug, PartialEq)]
pub struct CameraInfo {
    /// Intrinsics, row-major 3x3, pixels.
    pub k: [f64; 9],
    /// World to camera; None when the dataset gives no extrinsics.
    pub r_w2c: Option<[f64; 9]>,
    /// World to camera translation, metres.
    pub t_w2c_m: Option<[f64; 3]>,
    /// depth PNG value * depth_scale = mm.
    pub depth_scale: f64,
}

/// One object instance in one image (scene_gt.json).
#[derive(Clone, Debug, PartialEq)]
pub struct GtObject {
    pub obj_id: u32,
    pub r_m2c: [f64; 9],
    /// Model to camera translation, metres.
    pub t_m2c_m: [f64; 3],
}

/// Visibility of one instance (scene_gt_info.json); boxes are [x, y, w, h], [-1; 4] when not visible.
#[derive(Clone, Debug, PartialEq)]
pub struct GtInfo {
    pub bbox_obj: [i64; 4],
    pub bbox_visib: [i64; 4],
    pub px_count_all: u64,
    pub px_count_valid: u64,
    pub px_count_visib: u64,
    pub visib_fract: f64,
}

/// One model's entry of models_info.json (lengths in mm, as on disk).
#[derive(Clone, Debug, PartialEq)]
pub struct ModelInfo {
    pub diameter: f64,
    pub min: [f64; 3],
    pub size: [f64; 3],
    /// 4x4 row-major, translation in mm.
    pub symmetries_discrete: Vec<[f64; 16]>,
    /// (axis, offset in mm).
    pub symmetries_continuous: Vec<([f64; 3], [f64; 3])>,
}

fn read_json(path: &Path) -> Result<Map<String, Value>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    match serde_json::from_str::<Value>(&text) {
        Ok(Value::Object(m)) => Ok(m),
        Ok(_) => Err(Error::file(path, "is not a JSON object keyed by id")),
        Err(e) => Err(Error::file(path, format!("is not valid JSON: {e}"))),
    }
}

fn write_json(path: &Path, v: &Value) -> Result<()> {
    let text = serde_json::to_string_pretty(v).map_err(|e| Error::file(path, e.to_string()))?;
    crate::fsutil::write_atomic(path, text.as_bytes())
}

/// Reads fields of one entry, so every error names the file, the id and the field.
struct Entry<'a> {
    path: &'a Path,
    id: &'a str,
    obj: &'a Map<String, Value>,
}

impl<'a> Entry<'a> {
    fn new(path: &'a Path, id: &'a str, v: &'a Value) -> Result<Entry<'a>> {
        let obj = v.as_object().ok_or_else(|| Error::file(path, format!("entry '{id}' is not an object")))?;
        Ok(Entry { path, id, obj })
    }
    fn err(&self, field: &str, msg: &str) -> Error {
        Error::file(self.path, format!("entry '{}': field '{field}' {msg}", self.id))
    }
    fn has(&self, field: &str) -> bool {
        self.obj.contains_key(field)
    }
    fn num(&self, field: &str) -> Result<f64> {
        let v = self.obj.get(field).ok_or_else(|| self.err(field, "is missing"))?;
        v.as_f64().filter(|x| x.is_finite()).ok_or_else(|| self.err(field, "is not a finite number"))
    }
    fn nums<const N: usize>(&self, field: &str) -> Result<[f64; N]> {
        let v = self.obj.get(field).ok_or_else(|| self.err(field, "is missing"))?;
        nums_of(v).ok_or_else(|| self.err(field, &format!("must be a list of {N} finite numbers")))
    }
}

fn nums_of<const N: usize>(v: &Value) -> Option<[f64; N]> {
    let a = v.as_array().filter(|a| a.len() == N)?;
    let mut out = [0.0; N];
    for (o, x) in out.iter_mut().zip(a) {
        *o = x.as_f64().filter(|x| x.is_finite())?;
    }
    Some(out)
}

fn image_id(path: &Path, key: &str) -> Result<u32> {
    key.parse().map_err(|_| Error::file(path, format!("key '{key}' is not an image id (a non-negative integer)")))
}

pub fn read_scene_camera(path: &Path) -> Result<BTreeMap<u32, CameraInfo>> {
    let mut out = BTreeMap::new();
    for (key, v) in read_json(path)? {
        let e = Entry::new(path, &key, &v)?;
        let r_w2c = if e.has("cam_R_w2c") { Some(e.nums::<9>("cam_R_w2c")?) } else { None };
        let t_w2c_m = if e.has("cam_t_w2c") { Some(e.nums::<3>("cam_t_w2c")?.map(|x| x / 1000.0)) } else { None };
        if r_w2c.is_some() != t_w2c_m.is_some() {
            return Err(e.err(
                if r_w2c.is_some() { "cam_t_w2c" } else { "cam_R_w2c" },
                "is missing (extrinsics need both cam_R_w2c and cam_t_w2c)",
            ));
        }
        let depth_scale = if e.has("depth_scale") { e.num("depth_scale")? } else { 1.0 };
        if depth_scale <= 0.0 {
            return Err(e.err("depth_scale", "must be positive"));
        }
        out.insert(image_id(path, &key)?, CameraInfo { k: e.nums::<9>("cam_K")?, r_w2c, t_w2c_m, depth_scale });
    }
    Ok(out)
}

pub fn write_scene_camera(path: &Path, cams: &BTreeMap<u32, CameraInfo>) -> Result<()> {
    let mut m = Map::new();
    for (id, c) in cams {
        let mut e = json!({"cam_K": c.k, "depth_scale": c.depth_scale});
        if let (Some(r), Some(t)) = (c.r_w2c, c.t_w2c_m) {
            e["cam_R_w2c"] = json!(r);
            e["cam_t_w2c"] = json!(t.map(|x| x * 1000.0));
        }
        m.insert(id.to_string(), e);
    }
    write_json(path, &Value::Object(m))
}

fn list<'a>(path: &Path, key: &str, v: &'a Value) -> Result<&'a Vec<Value>> {
    v.as_array().ok_or_else(|| Error::file(path, format!("entry '{key}' is not a list of instances")))
}

pub fn read_scene_gt(path: &Path) -> Result<BTreeMap<u32, Vec<GtObject>>> {
    let mut out = BTreeMap::new();
    for (key, v) in read_json(path)? {
        let mut objs = Vec::new();
        for (i, o) in list(path, &key, &v)?.iter().enumerate() {
            let id = format!("{key}/{i}");
            let e = Entry::new(path, &id, o)?;
            let obj_id = e.num("obj_id")?;
            if obj_id < 1.0 || obj_id.fract() != 0.0 || obj_id > u32::MAX as f64 {
                return Err(e.err("obj_id", "must be a positive integer"));
            }
            objs.push(GtObject {
                obj_id: obj_id as u32,
                r_m2c: e.nums::<9>("cam_R_m2c")?,
                t_m2c_m: e.nums::<3>("cam_t_m2c")?.map(|x| x / 1000.0),
            });
        }
        out.insert(image_id(path, &key)?, objs);
    }
    Ok(out)
}

pub fn write_scene_gt(path: &Path, gt: &BTreeMap<u32, Vec<GtObject>>) -> Result<()> {
    let mut m = Map::new();
    for (id, objs) in gt {
        let v: Vec<Value> = objs
            .iter()
            .map(|o| json!({"cam_R_m2c": o.r_m2c, "cam_t_m2c": o.t_m2c_m.map(|x| x * 1000.0), "obj_id": o.obj_id}))
            .collect();
        m.insert(id.to_string(), Value::Array(v));
    }
    write_json(path, &Value::Object(m))
}

pub fn read_scene_gt_info(path: &Path) -> Result<BTreeMap<u32, Vec<GtInfo>>> {
    let mut out = BTreeMap::new();
    for (key, v) in read_json(path)? {
        let mut infos = Vec::new();
        for (i, o) in list(path, &key, &v)?.iter().enumerate() {
            let id = format!("{key}/{i}");
            let e = Entry::new(path, &id, o)?;
            let count = |f: &str| -> Result<u64> {
                let x = e.num(f)?;
                if x < 0.0 || x.fract() != 0.0 {
                    return Err(e.err(f, "must be a non-negative integer"));
                }
                Ok(x as u64)
            };
            infos.push(GtInfo {
                bbox_obj: e.nums::<4>("bbox_obj")?.map(|x| x as i64),
                bbox_visib: e.nums::<4>("bbox_visib")?.map(|x| x as i64),
                px_count_all: count("px_count_all")?,
                px_count_valid: count("px_count_valid")?,
                px_count_visib: count("px_count_visib")?,
                visib_fract: e.num("visib_fract")?,
            });
        }
        out.insert(image_id(path, &key)?, infos);
    }
    Ok(out)
}

pub fn write_scene_gt_info(path: &Path, info: &BTreeMap<u32, Vec<GtInfo>>) -> Result<()> {
    let mut m = Map::new();
    for (id, infos) in info {
        let v: Vec<Value> = infos
            .iter()
            .map(|g| {
                json!({"bbox_obj": g.bbox_obj, "bbox_visib": g.bbox_visib, "px_count_all": g.px_count_all,
                    "px_count_valid": g.px_count_valid,
                       "px_count_visib": g.px_count_visib, "visib_fract": g.visib_fract})
            })
            .collect();
        m.insert(id.to_string(), Value::Array(v));
    }
    write_json(path, &Value::Object(m))
}

pub fn read_models_info(path: &Path) -> Result<BTreeMap<u32, ModelInfo>> {
    let mut out = BTreeMap::new();
    for (key, v) in read_json(path)? {
        let id: u32 = key.parse().map_err(|_| Error::file(path, format!("key '{key}' is not an object id")))?;
        let e = Entry::new(path, &key, &v)?;
        let mut discrete = Vec::new();
        if let Some(d) = e.obj.get("symmetries_discrete") {
            let a = d.as_array().ok_or_else(|| e.err("symmetries_discrete", "is not a list"))?;
            for m in a {
                discrete
                    .push(nums_of::<16>(m).ok_or_else(|| {
                        e.err("symmetries_discrete", "must hold 4x4 matrices as lists of 16 numbers")
                    })?);
            }
        }
        let mut continuous = Vec::new();
        if let Some(c) = e.obj.get("symmetries_continuous") {
            let a = c.as_array().ok_or_else(|| e.err("symmetries_continuous", "is not a list"))?;
            for s in a {
                let axis = s.get("axis").and_then(nums_of::<3>);
                let offset = s.get("offset").and_then(nums_of::<3>);
                let (Some(axis), Some(offset)) = (axis, offset) else {
                    return Err(e.err("symmetries_continuous", "entries need 'axis' and 'offset' as 3 numbers each"));
                };
                if axis.iter().all(|&x| x == 0.0) {
                    return Err(e.err("symmetries_continuous", "has a zero axis"));
                }
                continuous.push((axis, offset));
            }
        }
        let diameter = e.num("diameter")?;
        if diameter <= 0.0 {
            return Err(e.err("diameter", "must be positive"));
        }
        let info = ModelInfo {
            diameter,
            min: [e.num("min_x")?, e.num("min_y")?, e.num("min_z")?],
            size: [e.num("size_x")?, e.num("size_y")?, e.num("size_z")?],
            symmetries_discrete: discrete,
            symmetries_continuous: continuous,
        };
        out.insert(id, info);
    }
    Ok(out)
}

pub fn write_models_info(path: &Path, models: &BTreeMap<u32, ModelInfo>) -> Result<()> {
    let mut m = Map::new();
    for (id, i) in models {
        let mut e = json!({"diameter": i.diameter, "min_x": i.min[0], "min_y": i.min[1], "min_z": i.min[2],
            "size_x": i.size[0], "size_y": i.size[1], "size_z": i.size[2]});
        if !i.symmetries_discrete.is_empty() {
            e["symmetries_discrete"] = json!(i.symmetries_discrete);
        }
        if !i.symmetries_continuous.is_empty() {
            e["symmetries_continuous"] =
                Value::Array(i.symmetries_continuous.iter().map(|(a, o)| json!({"axis": a, "offset": o})).collect());
        }
        m.insert(id.to_string(), e);
    }
    write_json(path, &Value::Object(m))
}

// ------------------------------------------------------------------ images

/// An 8-bit RGB image, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Rgb8 {
    pub width: usize,
    pub height: usize,
    pub data: Vec<u8>,
}

fn encode_png(path: &Path, w: usize, h: usize, color: image::ExtendedColorType, bytes: &[u8]) -> Result<()> {
    let mut buf = Vec::new();
    let enc = image::codecs::png::PngEncoder::new(&mut buf);
    image::ImageEncoder::write_image(enc, bytes, w as u32, h as u32, color)
        .map_err(|e| Error::file(path, format!("cannot encode PNG: {e}")))?;
    crate::fsutil::write_atomic(path, &buf)
}

fn open_image(path: &Path) -> Result<image::DynamicImage> {
    image::ImageReader::open(path)
        .map_err(|e| Error::io(path, e))?
        .with_guessed_format()
        .map_err(|e| Error::io(path, e))?
        .decode()
        .map_err(|e| Error::file(path, format!("cannot decode image: {e}")))
}

pub fn write_rgb(path: &Path, img: &Rgb8) -> Result<()> {
    encode_png(path, img.width, img.height, image::ExtendedColorType::Rgb8, &img.data)
}

pub fn read_rgb(path: &Path) -> Result<Rgb8> {
    let img = open_image(path)?.to_rgb8();
    Ok(Rgb8 { width: img.width() as usize, height: img.height() as usize, data: img.into_raw() })
}

/// A 16-bit depth PNG (value * depth_scale = mm; 0 = no depth).
pub fn write_depth(path: &Path, w: usize, h: usize, depth: &[u16]) -> Result<()> {
    // The encoder takes 16-bit samples in native byte order (PNG stores them big-endian).
    let bytes: Vec<u8> = depth.iter().flat_map(|d| d.to_ne_bytes()).collect();
    encode_png(path, w, h, image::ExtendedColorType::L16, &bytes)
}

pub fn read_depth(path: &Path) -> Result<(usize, usize, Vec<u16>)> {
    match open_image(path)? {
        image::DynamicImage::ImageLuma16(img) => Ok((img.width() as usize, img.height() as usize, img.into_raw())),
        other => Err(Error::file(
            path,
            format!("depth must be a 16-bit single-channel PNG, this one is {:?}", other.color()),
        )),
    }
}

/// A 0/255 mask PNG.
pub fn write_mask(path: &Path, w: usize, h: usize, mask: &[bool]) -> Result<()> {
    let bytes: Vec<u8> = mask.iter().map(|&m| if m { 255 } else { 0 }).collect();
    encode_png(path, w, h, image::ExtendedColorType::L8, &bytes)
}

pub fn read_mask(path: &Path) -> Result<(usize, usize, Vec<bool>)> {
    let img = open_image(path)?.to_luma8();
    Ok((img.width() as usize, img.height() as usize, img.pixels().map(|p| p.0[0] > 127).collect()))
}

// ------------------------------------------------------------------ scenes

/// One scene directory: its cameras and annotations, images read on demand.
#[derive(Clone, Debug)]
pub struct Scene {
    pub dir: PathBuf,
    pub id: u32,
    pub cameras: BTreeMap<u32, CameraInfo>,
    pub gt: BTreeMap<u32, Vec<GtObject>>,
    /// Absent when the scene has no scene_gt_info.json.
    pub gt_info: Option<BTreeMap<u32, Vec<GtInfo>>>,
}

/// One image of a scene, depth in metres (0 where missing).
#[derive(Clone, Debug)]
pub struct View {
    pub im_id: u32,
    pub rgb: Rgb8,
    pub depth_m: Vec<f32>,
    pub camera: CameraInfo,
    pub gt: Vec<GtObject>,
}

pub fn image_name(im_id: u32) -> String {
    format!("{im_id:06}.png")
}

pub fn mask_name(im_id: u32, gt_index: usize) -> String {
    format!("{im_id:06}_{gt_index:06}.png")
}

impl Scene {
    pub fn load(dir: &Path) -> Result<Scene> {
        if !dir.is_dir() {
            return Err(Error::file(
                dir,
                "is not a scene directory (BOP: SPLIT/000000/ with scene_camera.json and scene_gt.json)",
            ));
        }
        let id = dir
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.parse().ok())
            .ok_or_else(|| Error::file(dir, "a scene directory's name must be its id (6 digits)"))?;
        let cameras = read_scene_camera(&dir.join("scene_camera.json"))?;
        let gt = read_scene_gt(&dir.join("scene_gt.json"))?;
        let info_path = dir.join("scene_gt_info.json");
        let gt_info = if info_path.exists() { Some(read_scene_gt_info(&info_path)?) } else { None };
        for im in gt.keys() {
            if !cameras.contains_key(im) {
                return Err(Error::file(
                    dir.join("scene_gt.json"),
                    format!("image {im} has no entry in scene_camera.json"),
                ));
            }
        }
        Ok(Scene { dir: dir.to_path_buf(), id, cameras, gt, gt_info })
    }

    pub fn image_ids(&self) -> Vec<u32> {
        self.cameras.keys().copied().collect()
    }

    /// Reads image `im_id` (RGB, depth) with its camera and ground truth.
    pub fn view(&self, im_id: u32) -> Result<View> {
        let camera = self.cameras.get(&im_id).cloned().ok_or_else(|| {
            Error::file(&self.dir, format!("has no view {im_id} (its views are {:?})", self.image_ids()))
        })?;
        let rgb = read_rgb(&self.dir.join("rgb").join(image_name(im_id)))?;
        let dpath = self.dir.join("depth").join(image_name(im_id));
        let (w, h, raw) = read_depth(&dpath)?;
        if (w, h) != (rgb.width, rgb.height) {
            return Err(Error::file(&dpath, format!("is {w}x{h} but the RGB image is {}x{}", rgb.width, rgb.height)));
        }
        let scale = (camera.depth_scale / 1000.0) as f32;
        let depth_m = raw.iter().map(|&d| d as f32 * scale).collect();
        Ok(View { im_id, rgb, depth_m, gt: self.gt.get(&im_id).cloned().unwrap_or_default(), camera })
    }
}

/// The scene directories of a split directory, sorted by id.
pub fn scene_dirs(split: &Path) -> Result<Vec<PathBuf>> {
    let rd = std::fs::read_dir(split).map_err(|e| Error::io(split, e))?;
    let mut dirs: Vec<PathBuf> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_dir()
                && p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.len() == 6 && n.bytes().all(|b| b.is_ascii_digit()))
        })
        .collect();
    dirs.sort();
    if dirs.is_empty() {
        return Err(Error::file(split, "holds no scene directories (6-digit names, as BOP's 000000/)"));
    }
    Ok(dirs)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("percept-bop-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// Files exactly as the BOP toolkit documents them (ycbv test scene 48, image 1, trimmed).
    const SCENE_CAMERA: &str = r#"{"1": {"cam_K": [1066.778, 0.0, 312.9869, 0.0, 1067.487, 241.3109, 0.0, 0.0, 1.0],
        "depth_scale": 0.1,
        "cam_R_w2c": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], "cam_t_w2c": [0.0, 0.0, 0.0]}}"#;
    const SCENE_GT: &str = r#"{"1": [{"cam_R_m2c": [0.0, 1.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0],
        "cam_t_m2c": [-80.5, 21.3, 750.0], "obj_id": 2},
        {"cam_R_m2c": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], "cam_t_m2c": [10.0, -5.0, 800.0],
        "obj_id": 12}]}"#;
    const SCENE_GT_INFO: &str = r#"{"1": [{"bbox_obj": [219, 165, 107, 84], "bbox_visib": [219, 165, 107, 84],
        "px_count_all": 6231, "px_count_valid": 6231, "px_count_visib": 6231, "visib_fract": 1.0},
        {"bbox_obj": [-1, -1, -1, -1], "bbox_visib": [-1, -1, -1, -1], "px_count_all": 0, "px_count_valid": 0,
        "px_count_visib": 0, "visib_fract": 0.0}]}"#;
    const MODELS_INFO: &str = r#"{"1": {"diameter": 172.063, "min_x": -51.0, "min_y": -51.0, "min_z": -70.0,
        "size_x": 102.0, "size_y": 102.0, "size_z": 140.0,
        "symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]},
        "16": {"diameter": 231.2, "min_x": -42.5, "min_y": -42.5, "min_z": -100.0, "size_x": 85.0, "size_y": 85.0,
        "size_z": 200.0,
        "symmetries_discrete": [[-1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]]}}"#;

    #[test]
    fn documented_files_read_and_round_trip() {
        let d = scratch("rt");
        for (name, text) in [
            ("scene_camera.json", SCENE_CAMERA),
            ("scene_gt.json", SCENE_GT),
            ("scene_gt_info.json", SCENE_GT_INFO),
            ("models_info.json", MODELS_INFO),
        ] {
            std::fs::write(d.join(name), text).unwrap();
        }
        let cams = read_scene_camera(&d.join("scene_camera.json")).unwrap();
        assert_eq!(cams[&1].k[2], 312.9869);
        assert_eq!(cams[&1].depth_scale, 0.1);
        let gt = read_scene_gt(&d.join("scene_gt.json")).unwrap();
        assert_eq!(gt[&1][0].obj_id, 2);
        assert!((gt[&1][0].t_m2c_m[2] - 0.75).abs() < 1e-12, "mm on disk, metres in memory");
        let info = read_scene_gt_info(&d.join("scene_gt_info.json")).unwrap();
        assert_eq!(info[&1][1].bbox_visib, [-1; 4]);
        let models = read_models_info(&d.join("models_info.json")).unwrap();
        assert_eq!(models[&1].symmetries_continuous, vec![([0.0, 0.0, 1.0], [0.0; 3])]);
        assert_eq!(models[&16].symmetries_discrete[0][0], -1.0);
        assert!(models[&16].symmetries_continuous.is_empty());
        // Written back and read again: the same values.
        write_scene_camera(&d.join("c2.json"), &cams).unwrap();
        write_scene_gt(&d.join("g2.json"), &gt).unwrap();
        write_scene_gt_info(&d.join("i2.json"), &info).unwrap();
        write_models_info(&d.join("m2.json"), &models).unwrap();
        assert_eq!(read_scene_camera(&d.join("c2.json")).unwrap(), cams);
        assert_eq!(read_scene_gt_info(&d.join("i2.json")).unwrap(), info);
        assert_eq!(read_models_info(&d.join("m2.json")).unwrap(), models);
        let gt2 = read_scene_gt(&d.join("g2.json")).unwrap();
        assert_eq!(gt2[&1][1].obj_id, 12);
        assert!((gt2[&1][0].t_m2c_m[0] - gt[&1][0].t_m2c_m[0]).abs() < 1e-15);
        std::fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn malformed_files_name_the_file_entry_and_field() {
        let d = scratch("bad");
        let p = d.join("scene_camera.json");
        for (text, want) in [
            ("[1, 2]", "not a JSON object"),
            ("{\"0\": {\"cam_K\": [1, 2]}}", "entry '0': field 'cam_K' must be a list of 9"),
            (
                "{\"0\": {\"cam_K\": [1,0,0,0,1,0,0,0,1], \"cam_R_w2c\": [1,0,0,0,1,0,0,0,1]}}",
                "field 'cam_t_w2c' is missing",
            ),
            ("{\"x\": {\"cam_K\": [1,0,0,0,1,0,0,0,1]}}", "key 'x' is not an image id"),
            ("{\"0\": {\"cam_K\": [1,0,0,0,1,0,0,0,1], \"depth_scale\": 0}}", "'depth_scale' must be positive"),
            ("{\"0\": ", "is not valid JSON"),
        ] {
            std::fs::write(&p, text).unwrap();
            let e = read_scene_camera(&p).unwrap_err().to_string();
            assert!(e.contains(want) && e.contains("scene_camera.json"), "{e}");
        }
        let p = d.join("scene_gt.json");
        std::fs::write(&p, r#"{"0": [{"obj_id": 0, "cam_R_m2c": [1,0,0,0,1,0,0,0,1], "cam_t_m2c": [0,0,1]}]}"#)
            .unwrap();
        assert!(
            read_scene_gt(&p)
                .unwrap_err()
                .to_string()
                .contains("entry '0/0': field 'obj_id' must be a positive integer")
        );
        let p = d.join("models_info.json");
        std::fs::write(
            &p,
            r#"{"3": {"diameter": 10, "min_x": 0, "min_y": 0, "min_z": 0, "size_x": 1, "size_y": 1,
            "size_z": 1, "symmetries_discrete": [[1, 0]]}}"#,
        )
        .unwrap();
        assert!(
            read_models_info(&p)
                .unwrap_err()
                .to_string()
                .contains("entry '3': field 'symmetries_discrete' must hold 4x4")
        );
        std::fs::remove_dir_all(d).unwrap();
    }

    #[test]
    fn images_round_trip_and_depth_must_be_16_bit() {
        let d = scratch("img");
        let rgb = Rgb8 { width: 3, height: 2, data: (0..18).map(|i| i as u8 * 10).collect() };
        write_rgb(&d.join("a.png"), &rgb).unwrap();
        assert_eq!(read_rgb(&d.join("a.png")).unwrap(), rgb);
        let depth = vec![0u16, 1, 65535, 7000, 300, 12];
        write_depth(&d.join("d.png"), 3, 2, &depth).unwrap();
        assert_eq!(read_depth(&d.join("d.png")).unwrap(), (3, 2, depth));
        let mask = vec![true, false, false, true, true, false];
        write_mask(&d.join("m.png"), 3, 2, &mask).unwrap();
        assert_eq!(read_mask(&d.join("m.png")).unwrap(), (3, 2, mask));
        let e = read_depth(&d.join("a.png")).unwrap_err().to_string();
        assert!(e.contains("16-bit single-channel") && e.contains("a.png"), "{e}");
        std::fs::remove_dir_all(d).unwrap();
    }
}
