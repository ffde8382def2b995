//! `percept symmetries`: estimates the symmetries of a BOP dataset's models
//! (models/obj_*.ply, millimetres, vertex colours) and writes them as a
//! models_info.json-shaped file, by default models/models_info_estimated.json
//! (atomically; the dataset's own models_info.json only when --out names it).
//! Prints a table per object: the axes, their order or continuity, the
//! ADD-S, and, where the dataset's models_info.json lists the object, the
//! angle to its axes and whether the two sets match.

use super::{Axis, Estimated, Order, SearchOptions, compare, estimate_symmetries_on, symmetry_axes};
use crate::data::bop::{self, ModelInfo};
use crate::data::mesh::{Mesh, read_ply};
use crate::{Device, Error, Result};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Meshes with at most this many vertices get BOP's exact diameter (all
/// vertex pairs); larger ones keep the diameter of the surface samples.
const EXACT_DIAMETER_VERTICES: usize = 20_000;

pub struct SymmetriesArgs {
    /// The dataset directory (holds models/).
    pub data: PathBuf,
    /// Default DATA/models/models_info_estimated.json.
    pub out: Option<PathBuf>,
    /// Only these object ids (default all models found).
    pub objects: Vec<u32>,
    pub options: SearchOptions,
}

/// The object ids of `models/obj_NNNNNN.ply` files, sorted.
fn model_ids(models: &Path) -> Result<Vec<u32>> {
    let rd = std::fs::read_dir(models).map_err(|e| {
        Error::file(models, format!("cannot be read ({e}); a BOP dataset keeps its models in DATASET/models/"))
    })?;
    let mut ids: Vec<u32> = rd
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let name = e.file_name().to_str()?.to_string();
            let id = name.strip_prefix("obj_")?.strip_suffix(".ply")?;
            (id.len() == 6 && id.bytes().all(|b| b.is_ascii_digit())).then(|| id.parse().ok()).flatten()
        })
        .collect();
    ids.sort();
    if ids.is_empty() {
        return Err(Error::file(models, "holds no models (BOP names them obj_000001.ply, ...)"));
    }
    Ok(ids)
}

fn model_path(models: &Path, id: u32) -> PathBuf {
    models.join(format!("obj_{id:06}.ply"))
}

pub fn symmetries(args: &SymmetriesArgs, device: Option<Arc<Device>>) -> Result<()> {
    args.options.validate()?;
    let models = args.data.join("models");
    let available = model_ids(&models)?;
    let ids = if args.objects.is_empty() {
        available
    } else {
        if let Some(id) = args.objects.iter().find(|id| !available.contains(id)) {
            return Err(Error::file(model_path(&models, *id), format!("does not exist: object {id} has no model")));
        }
        let mut ids = args.objects.clone();
        ids.sort();
        ids.dedup();
        ids
    };
    let info_path = models.join("models_info.json");
    let known = if info_path.exists() { bop::read_models_info(&info_path)? } else { BTreeMap::new() };
    let out = args.out.clone().unwrap_or_else(|| models.join("models_info_estimated.json"));
    crate::fsutil::check_writable_file(&out, "the estimate")?;

    let bar = crate::progress::bar(ids.len(), "symmetries");
    let mut infos = BTreeMap::new();
    let mut reports = Vec::new();
    for &id in &ids {
        bar.set_message(format!("obj {id}"));
        let mesh = read_ply(&model_path(&models, id))?;
        let est = estimate_symmetries_on(&mesh, &args.options, device.as_ref())
            .map_err(|e| e.context(format_args!("object {id}")))?;
        let mut info = est.model_info(&mesh);
        info.diameter = match known.get(&id) {
            Some(k) => k.diameter,
            None if mesh.vertices.len() <= EXACT_DIAMETER_VERTICES => mesh.diameter() as f64,
            None => est.diameter,
        };
        reports.push(report(id, &mesh, &est, &info, known.get(&id), &args.options));
        infos.insert(id, info);
        bar.inc(1);
    }
    bar.finish_and_clear();
    bop::write_models_info(&out, &infos)?;
    for r in reports {
        print!("{r}");
    }
    println!("wrote {} ({} objects)", out.display(), infos.len());
    Ok(())
}

fn fmt_axis(a: [f64; 3]) -> String {
    format!("({:6.3}, {:6.3}, {:6.3})", a[0], a[1], a[2])
}

fn fmt_order(o: Order) -> String {
    match o {
        Order::Continuous => "continuous".into(),
        Order::Discrete(n) => format!("order {n}"),
    }
}

/// The table rows of one object.
fn report(
    id: u32,
    mesh: &Mesh,
    est: &Estimated,
    info: &ModelInfo,
    known: Option<&ModelInfo>,
    opts: &SearchOptions,
) -> String {
    let tol = opts.merge_degrees;
    let cont: Vec<[f64; 3]> = est.continuous.iter().map(|c| c.0).collect();
    let axes = symmetry_axes(&est.discrete, &cont, tol);
    let mm = est.diameter;
    let mut s = format!(
        "obj {id:6}  {} vertices, diameter {:.1} mm: {} discrete, {} continuous{}\n",
        mesh.vertices.len(),
        info.diameter,
        est.discrete.len(),
        est.continuous.len(),
        if est.closed { "" } else { " (the found rotations form no finite group: listed as found)" }
    );
    let known_axes: Option<Vec<Axis>> = known.map(|k| {
        let kc: Vec<[f64; 3]> = k.symmetries_continuous.iter().map(|c| c.0).collect();
        symmetry_axes(&k.symmetries_discrete, &kc, tol)
    });
    let cmp = known_axes.as_ref().map(|k| compare(k, &axes, tol));
    for &(axis, order) in &axes {
        let found = est.axes.iter().find(|f| f.order == order && super::axis_angle_deg(f.axis, axis) < tol);
        let fit = match found {
            Some(f) => {
                let worst = f.fits.iter().map(|x| x.add_s).fold(0.0, f64::max);
                format!("ADD-S {:6.2} mm, excess {:5.2} mm", worst * mm, f.worst_excess() * mm)
            }
            None => format!("{:<31}", "composed of the others"),
        };
        let vs = match &cmp {
            None => String::new(),
            Some(c) => match c.axes.iter().find(|m| m.estimated.is_some_and(|e| e.0 == axis)) {
                Some(m) => format!("  known {}: {:.2} deg", fmt_order(m.known.1), m.estimated.map_or(0.0, |e| e.1)),
                None => "  not known".into(),
            },
        };
        s += &format!("    {}  {:<10}  {fit}{vs}\n", fmt_axis(axis), fmt_order(order));
    }
    if axes.is_empty() {
        s += "    no symmetry\n";
    }
    match (&cmp, known_axes) {
        (Some(c), Some(k)) => {
            for m in c.axes.iter().filter(|m| m.estimated.is_none()) {
                s += &format!("    {}  {:<10}  missing (known)\n", fmt_axis(m.known.0), fmt_order(m.known.1));
            }
            let verdict = if c.matches() { "match" } else { "mismatch" };
            let err = c.worst_error_deg().map_or(String::new(), |e| format!(", largest axis error {e:.2} deg"));
            s += &format!("    {verdict} with models_info.json ({} known axes{err})\n", k.len());
        }
        _ => s += "    models_info.json does not list this object\n",
    }
    s
}
