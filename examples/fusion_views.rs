//! Writes a FusionMNIST task as PNG files, to try `percept fuse` on:
//!
//!     cargo run --release --example fusion_views -- DIR [TEST_INDEX]
//!     percept fuse --weights weights/fusionvae-fusion-mnist.safetensors \
//!         --in DIR/view1.png --in DIR/view2.png --samples 8 --out DIR/fused.png
//!
//! DIR/target.png is the uncorrupted test digit; view1..3.png its masked,
//! noisy views (sec. 5.4.1).

use percept::data::fusion::{FusionKind, FusionSource};
use percept::data::mnist::{SIDE, Split};
use std::path::PathBuf;

fn save(path: &std::path::Path, im: &[f32]) -> percept::Result<()> {
    let img = image::GrayImage::from_fn(SIDE as u32, SIDE as u32, |x, y| {
        image::Luma([(im[y as usize * SIDE + x as usize] * 255.0).round() as u8])
    });
    let rgb = image::DynamicImage::ImageLuma8(img).to_rgb8();
    percept::viz::save_png(&rgb, path)
}

fn main() -> percept::Result<()> {
    let mut args = std::env::args().skip(1);
    let dir = PathBuf::from(args.next().unwrap_or_else(|| "target/fusion-views".into()));
    let index: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(123);
    std::fs::create_dir_all(&dir).map_err(|e| percept::Error::io(&dir, e))?;
    let src = FusionSource::load(FusionKind::Mnist, Split::Test)?;
    let task =
        src.task(percept::models::fusionvae::eval::EVAL_TASK_SEED, index as u64, Some(index % src.target_count()));
    save(&dir.join("target.png"), &task.target)?;
    for (v, view) in task.views.iter().enumerate() {
        save(&dir.join(format!("view{}.png", v + 1)), view)?;
    }
    println!("wrote {}/target.png and view1..3.png (test digit {index})", dir.display());
    Ok(())
}
