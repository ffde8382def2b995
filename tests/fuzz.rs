//! A bounded mutation fuzzer over every reader of user files: .npy,
//! safetensors checkpoints loaded into a model, KITTI velodyne / label /
//! calib / oxts, IDX (with and without gzip) and the image views of `fuse`.
//! Each target starts from valid files written by the engine's own writers,
//! applies 1-4 random mutations per execution (bit flips, interesting
//! bytes and words, truncation, insertion, deletion, duplication, numeric
//! tokens in text) and calls the reader inside `catch_unwind`: a reader may
//! refuse its input, never panic. Deterministic (fixed seeds and counts);
//! a few seconds in all in a release build. `PERCEPT_FUZZ_SCALE=N` runs N
//! times as many executions; the README's reliability section lists the
//! figures. Crashing inputs are written to target/fuzz-crashes/.

use percept::data::{idx, kitti};
use percept::graph::{CpuExecutor, Plan};
use percept::models::digits_mlp;
use percept::models::fusionvae::picture;
use percept::ops::testdata::normal;
use percept::train::checkpoint::Checkpoint;
use percept::train::trainer::load_for_inference;
use percept::{Tensor, npy};
use std::panic::{AssertUnwindSafe, catch_unwind};

/// xorshift64*: a small, deterministic generator for the mutations.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

const TOKENS: &[&str] = &[
    "nan",
    "inf",
    "-inf",
    "-1e39",
    "1e308",
    "99999999999999999999",
    "-0",
    " ",
    "\n",
    "\t",
    "e",
    "-",
    "0x10",
    "1.5.2",
    "",
];
const WORDS: &[u32] =
    &[0, 1, 0x7f, 0x80, 0xff, 0xffff, 0x7fff_ffff, 0x8000_0000, 0xffff_ffff, 0x0803, 0x0801, 1 << 20, 1 << 30];

fn mutate(rng: &mut Rng, seed: &[u8]) -> Vec<u8> {
    let mut b = seed.to_vec();
    for _ in 0..1 + rng.below(4) {
        let n = b.len();
        match rng.below(8) {
            0 if n > 0 => {
                let i = rng.below(n);
                b[i] ^= 1 << rng.below(8);
            }
            1 if n > 0 => {
                let i = rng.below(n);
                b[i] = [0u8, 0xff, 0x7f, 0x80, 1, b'0', b'9', b'{', b'"'][rng.below(9)];
            }
            2 if n >= 4 => {
                let i = rng.below(n - 3);
                let w = WORDS[rng.below(WORDS.len())];
                let bytes = if rng.below(2) == 0 { w.to_le_bytes() } else { w.to_be_bytes() };
                b[i..i + 4].copy_from_slice(&bytes);
            }
            3 => b.truncate(rng.below(n + 1)),
            4 => {
                let at = rng.below(n + 1);
                let extra: Vec<u8> = (0..1 + rng.below(16)).map(|_| rng.next() as u8).collect();
                b.splice(at..at, extra);
            }
            5 if n > 0 => {
                let at = rng.below(n);
                let len = 1 + rng.below((n - at).min(64));
                b.drain(at..at + len);
            }
            6 if n > 0 => {
                let at = rng.below(n);
                let len = 1 + rng.below((n - at).min(256));
                let chunk = b[at..at + len].to_vec();
                let to = rng.below(n + 1);
                b.splice(to..to, chunk);
            }
            _ => {
                let at = rng.below(n + 1);
                b.splice(at..at, TOKENS[rng.below(TOKENS.len())].bytes());
            }
        }
    }
    b
}

fn scale() -> usize {
    std::env::var("PERCEPT_FUZZ_SCALE").ok().and_then(|s| s.parse().ok()).unwrap_or(1).max(1)
}

/// Runs `execs` mutated inputs through `read`; returns (executions, refusals).
fn fuzz(name: &str, seeds: &[Vec<u8>], execs: usize, mut read: impl FnMut(&[u8]) -> bool) -> (usize, usize) {
    let execs = execs * scale();
    let mut rng =
        Rng(0x9e37_79b9_7f4a_7c15 ^ name.bytes().fold(0u64, |h, c| h.wrapping_mul(31).wrapping_add(c as u64)));
    let (mut refused, mut crashes) = (0, Vec::new());
    for s in seeds {
        assert!(catch_unwind(AssertUnwindSafe(|| read(s))).unwrap_or(false), "{name}: a seed must be accepted");
    }
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    for e in 0..execs {
        let input = mutate(&mut rng, &seeds[e % seeds.len()]);
        match catch_unwind(AssertUnwindSafe(|| read(&input))) {
            Ok(true) => {}
            Ok(false) => refused += 1,
            Err(_) => crashes.push(input),
        }
    }
    std::panic::set_hook(hook);
    if !crashes.is_empty() {
        let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("../fuzz-crashes");
        std::fs::create_dir_all(&dir).unwrap();
        for (k, c) in crashes.iter().enumerate().take(20) {
            std::fs::write(dir.join(format!("{name}-{k}")), c).unwrap();
        }
        panic!("{name}: {} of {execs} inputs panicked; the first ones are in {}", crashes.len(), dir.display());
    }
    println!("fuzz {name:<22} {execs:>7} executions, {refused:>7} refused, 0 crashes");
    (execs, refused)
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

#[test]
fn npy_reader() {
    let seeds = vec![
        npy::encode(&normal([2, 3], 1)),
        npy::encode(&Tensor::from_u32([4], vec![1, 2, 3, 4]).unwrap()),
        npy::encode(&normal([1, 2, 2, 2], 2)),
    ];
    fuzz("npy", &seeds, 400_000, |b| npy::decode(b).is_ok());
}

#[test]
fn safetensors_into_a_model() {
    let cfg = digits_mlp::Config { hidden: 16, ..Default::default() };
    let plan = Plan::new(&digits_mlp::eval_graph(cfg.hidden, 4).unwrap()).unwrap();
    let mut exe = CpuExecutor::new(&plan);
    let mut ck = Checkpoint::new();
    for (name, t) in digits_mlp::init_params(&cfg).unwrap() {
        ck.tensors.insert(name, t);
    }
    ck.metadata.insert("model".into(), "digits-mlp".into());
    let seeds = vec![ck.to_bytes()];
    fuzz("safetensors -> model", &seeds, 200_000, |b| match Checkpoint::from_bytes(b) {
        Ok(ck) => load_for_inference(&mut exe, &ck, false).is_ok(),
        Err(_) => false,
    });
}

#[test]
fn kitti_readers() {
    let dir = std::env::temp_dir().join(format!("percept-fuzz-kitti-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let calib = kitti::default_calib();
    kitti::write_calib(&dir.join("calib.txt"), &calib).unwrap();
    let poses = [kitti::Rigid::from_yaw(0.0, [0.0; 3]), kitti::Rigid::from_yaw(0.1, [1.0, 0.2, 0.0])];
    kitti::write_oxts(&dir.join("oxts.txt"), &kitti::oxts_from_poses(&poses, &calib, 49.0, 8.4)).unwrap();
    let b: percept::data::kitti::Box7 = [10.0, 1.0, -0.8, 4.0, 1.8, 1.5, 0.3];
    let labels = vec![calib.box_to_label(&b, 0, 3, "Car", None), calib.box_to_label(&b, 1, 4, "Pedestrian", Some(0.5))];
    kitti::write_labels(&dir.join("labels.txt"), &labels, true).unwrap();
    let read = |f: &str| std::fs::read(dir.join(f)).unwrap();
    let (calib_b, oxts_b, labels_b) = (read("calib.txt"), read("oxts.txt"), read("labels.txt"));
    std::fs::remove_dir_all(&dir).unwrap();
    let sweep: Vec<u8> = normal([64, 4], 3).as_f32().unwrap().iter().flat_map(|v| v.to_le_bytes()).collect();
    fuzz("kitti velodyne .bin", &[sweep], 300_000, |b| kitti::parse_velodyne(b).is_ok());
    fuzz("kitti labels", &[labels_b], 300_000, |b| kitti::parse_labels(&text(b), "labels.txt").is_ok());
    fuzz("kitti calib", &[calib_b], 300_000, |b| kitti::parse_calib(&text(b), "calib.txt").is_ok());
    fuzz("kitti oxts", &[oxts_b], 300_000, |b| kitti::parse_oxts(&text(b), "oxts.txt").is_ok());
}

#[test]
fn idx_readers() {
    let mut images = vec![0, 0, 8, 3, 0, 0, 0, 3, 0, 0, 0, 4, 0, 0, 0, 4];
    images.extend((0..48).map(|i| (i * 5) as u8));
    let labels = vec![0, 0, 8, 1, 0, 0, 0, 3, 7, 1, 9];
    fuzz("idx images", std::slice::from_ref(&images), 300_000, |b| idx::parse_images(b).is_ok());
    fuzz("idx labels", std::slice::from_ref(&labels), 300_000, |b| idx::parse_labels(b).is_ok());
    // Gzip-compressed IDX as MNIST ships it: the decompressor, then the parser.
    let gz = {
        use std::io::Write;
        let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
        e.write_all(&images).unwrap();
        e.finish().unwrap()
    };
    fuzz("idx images .gz", &[gz], 100_000, |b| {
        use std::io::Read;
        let mut out = Vec::new();
        flate2::read::GzDecoder::new(b).take(1 << 20).read_to_end(&mut out).is_ok() && idx::parse_images(&out).is_ok()
    });
}

#[test]
fn fuse_image_views() {
    let mut seeds = Vec::new();
    for (w, h) in [(32, 32), (7, 40)] {
        let img = image::GrayImage::from_fn(w, h, |x, y| image::Luma([((x * 7 + y * 3) % 256) as u8]));
        let mut png = std::io::Cursor::new(Vec::new());
        img.write_to(&mut png, image::ImageFormat::Png).unwrap();
        seeds.push(png.into_inner());
    }
    fuzz("png view (fuse)", &seeds, 60_000, |b| picture::view_from_bytes(b).is_ok());
}
