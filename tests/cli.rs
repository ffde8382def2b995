//! The `percept` command line, run as a user would.

mod common;

use common::assert_clean_failure;
use percept::ops::testdata::normal;
use percept::{Tensor, npy};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn percept(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_percept")).args(args).output().expect("the binary runs")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("percept-cli-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn op_list_names_every_engine_core_op() {
    let out = percept(&["op", "--list"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    let ops: Vec<&str> =
        text.lines().filter(|l| !l.starts_with(' ')).filter_map(|l| l.split_whitespace().next()).collect();
    for want in [
        "add",
        "sub",
        "mul",
        "div",
        "max",
        "min",
        "neg",
        "exp",
        "log",
        "sqrt",
        "abs",
        "relu",
        "sigmoid",
        "tanh",
        "swish",
        "silu",
        "softplus",
        "cast",
        "fill",
        "arange",
        "matmul",
        "sum",
        "mean",
        "reduce_max",
        "reduce_min",
        "argmax",
        "argmin",
        "softmax",
        "log_softmax",
        "concat",
        "slice",
        "permute",
        "transpose",
        "reshape",
        "gather",
        "scatter",
        "random_uniform",
        "random_normal",
    ] {
        assert!(ops.contains(&want), "{want} missing from op --list");
    }
    assert!(text.contains("--attr transpose_a"), "attributes are listed");
}

fn write(dir: &Path, name: &str, t: &Tensor) -> String {
    let p = dir.join(name);
    npy::write(&p, t).unwrap();
    p.to_string_lossy().into_owned()
}

#[test]
fn op_runs_matmul_on_npy_files_on_both_backends() {
    let dir = tmp("matmul");
    let a = write(&dir, "a.npy", &normal([2, 3, 4], 1));
    let b = write(&dir, "b.npy", &normal([5, 4], 2));
    let mut results = Vec::new();
    for backend in ["cpu", "gpu"] {
        if backend == "gpu" && common::device().is_none() {
            continue;
        }
        let out_dir = dir.join(backend);
        let o = out_dir.to_string_lossy().into_owned();
        let out = percept(&[
            "op",
            "matmul",
            "--in",
            &a,
            "--in",
            &b,
            "--attr",
            "transpose_b=true",
            "--out",
            &o,
            "--backend",
            backend,
        ]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let t = npy::read(out_dir.join("out0.npy")).unwrap();
        assert_eq!(t.dims(), &[2, 3, 5]);
        results.push(t);
    }
    if results.len() == 2 {
        let (c, g) = (results[0].as_f32().unwrap(), results[1].as_f32().unwrap());
        assert!(c.iter().zip(g).all(|(x, y)| (x - y).abs() < 1e-5));
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn op_with_attribute_lists_and_several_outputs_of_inputs() {
    let dir = tmp("concat");
    let x = write(&dir, "x.npy", &normal([2, 3], 1));
    let y = write(&dir, "y.npy", &normal([2, 1], 2));
    let o = dir.join("o").to_string_lossy().into_owned();
    let out = percept(&["op", "concat", "--in", &x, "--in", &y, "--attr", "axis=-1", "--out", &o, "--backend", "cpu"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(npy::read(dir.join("o/out0.npy")).unwrap().dims(), &[2, 4]);
    let out = percept(&[
        "op",
        "slice",
        "--in",
        &x,
        "--attr",
        "starts=0,1",
        "--attr",
        "ends=2,3",
        "--out",
        &o,
        "--backend",
        "cpu",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(npy::read(dir.join("o/out0.npy")).unwrap().dims(), &[2, 2]);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn op_outputs_are_written_all_or_none() {
    let dir = tmp("outset");
    let q = write(&dir, "q.npy", &normal([1, 5, 3], 1));
    let p = write(&dir, "p.npy", &normal([1, 50, 3], 2));
    let res = dir.join("res");
    let r = res.to_string_lossy().into_owned();
    // An earlier result, and a directory where the second output must go.
    std::fs::create_dir_all(res.join("out1.npy")).unwrap();
    std::fs::write(res.join("out0.npy"), "earlier").unwrap();
    assert_clean_failure(
        &percept(&["op", "knn", "--in", &q, "--in", &p, "--attr", "k=4", "--out", &r, "--backend", "cpu"]),
        "out1.npy: is a directory",
    );
    assert_eq!(
        std::fs::read_to_string(res.join("out0.npy")).unwrap(),
        "earlier",
        "out0.npy is not replaced without out1.npy"
    );
    std::fs::remove_dir(res.join("out1.npy")).unwrap();
    let out = percept(&["op", "knn", "--in", &q, "--in", &p, "--attr", "k=4", "--out", &r, "--backend", "cpu"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(npy::read(res.join("out0.npy")).unwrap().dims(), &[1, 5, 4]);
    assert_eq!(npy::read(res.join("out1.npy")).unwrap().dims(), &[1, 5, 4]);
    assert_eq!(std::fs::read_dir(&res).unwrap().count(), 2, "no staging directory left behind");
    // --out naming a file.
    assert_clean_failure(
        &percept(&["op", "knn", "--in", &q, "--in", &p, "--attr", "k=4", "--out", &q, "--backend", "cpu"]),
        "q.npy: exists and is not a directory",
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn work_is_bounded_by_documented_limits() {
    let dir = tmp("limits");
    let p = write(&dir, "p.npy", &normal([1, 50, 3], 3));
    let o = dir.join("o").to_string_lossy().into_owned();
    // Refused before anything is allocated, in one line each.
    assert_clean_failure(
        &percept(&[
            "op",
            "mean_shift",
            "--in",
            &p,
            "--attr",
            "bandwidth=0.1",
            "--attr",
            "max_iter=1000000000",
            "--out",
            &o,
        ]),
        "max_iter 1..10000",
    );
    assert_clean_failure(
        &percept(&["op", "fps", "--in", &p, "--attr", "m=2000000", "--out", &o]),
        "m must be 1..1048576",
    );
    assert_clean_failure(
        &percept(&["op", "random_sample", "--attr", "n=1000000000", "--attr", "m=4", "--out", &o]),
        "n and m must be 1..67108864",
    );
    assert_clean_failure(
        &percept(&["op", "knn", "--in", &p, "--in", &p, "--attr", "k=65", "--out", &o]),
        "k must be 1..64",
    );
    assert_clean_failure(
        &percept(&[
            "fuse",
            "--weights",
            "weights/fusionvae-fusion-mnist.safetensors",
            "--samples",
            "100000",
            "--out",
            &dir.join("f.png").to_string_lossy(),
        ]),
        "--samples must be 1..256",
    );
    let grid = dir.join("f.png").to_string_lossy().into_owned();
    let fuse = |weights: &str, t: &str| percept(&["fuse", "--weights", weights, "--temperature", t, "--out", &grid]);
    assert_clean_failure(&fuse("weights/fusionvae-fusion-mnist.safetensors", "0"), "--temperature must be in (0, 2]");
    assert_clean_failure(&fuse("weights/fusionvae-fusion-mnist.safetensors", "NaN"), "--temperature must be in");
    assert_clean_failure(&fuse("weights/fcn-fusion-mnist.safetensors", "0.7"), "--temperature does not apply");
    assert_clean_failure(&percept(&["eval", "fusionvae", "--samples", "1000000"]), "--samples is at most 10000");
    assert_clean_failure(
        &percept(&["eval", "pillarflownet", "--data", &dir.to_string_lossy(), "--max-pairs", "0"]),
        "--max-pairs must be positive",
    );
    assert!(!dir.join("o").exists(), "nothing written");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn messages_say_what_is_wrong_without_debug_formatting_and_in_place_ops_run() {
    let dir = tmp("messages");
    let x = write(&dir, "x.npy", &normal([2, 3, 4, 4], 1));
    let w = write(&dir, "w.npy", &normal([4, 3, 3, 3], 2));
    let c = write(&dir, "c.npy", &normal([3], 3));
    let o = dir.join("o").to_string_lossy().into_owned();
    let out = percept(&["op", "conv2d", "--in", &x, "--in", &w, "--attr", "stride=0", "--out", &o, "--backend", "cpu"]);
    assert_clean_failure(&out, "got stride=0,0 padding=0,0 dilation=1,1 groups=1");
    let fv = "weights/fusionvae-fusion-mnist.safetensors";
    assert_clean_failure(
        &percept(&["eval", "digits-mlp", "--weights", fv, "--backend", "cpu"]),
        "its model is 'fusionvae'",
    );
    assert_clean_failure(
        &percept(&[
            "train",
            "digits-mlp",
            "--batch",
            "100000",
            "--out",
            &dir.join("d.safetensors").to_string_lossy(),
            "--backend",
            "cpu",
        ]),
        "--batch 100000 is larger than the 1437 training digits",
    );
    let env =
        Command::new(env!("CARGO_BIN_EXE_percept")).args(["info"]).env("PERCEPT_BACKEND", "cpu").output().unwrap();
    assert_clean_failure(&env, "give --backend cpu");
    for out in [&out, &env] {
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !err.contains("Some(") && !err.contains("None") && !err.contains(" { ") && !err.contains("Backends("),
            "{err}"
        );
    }
    // An op that updates inputs in place (batch_norm2d's running statistics) runs from the shell.
    let v = write(&dir, "v.npy", &Tensor::from_f32([3], vec![1.0; 3]).unwrap());
    let out = percept(&[
        "op",
        "batch_norm2d",
        "--in",
        &x,
        "--in",
        &c,
        "--in",
        &c,
        "--in",
        &c,
        "--in",
        &v,
        "--attr",
        "training=true",
        "--out",
        &o,
        "--backend",
        "cpu",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(npy::read(dir.join("o/out4.npy")).unwrap().dims(), &[3]);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_input_gives_one_line_and_exit_code_one() {
    let dir = tmp("bad");
    let good = write(&dir, "good.npy", &normal([2, 2], 1));
    let ints = write(&dir, "ints.npy", &Tensor::from_i32([2, 2], vec![1, 2, 3, 4]).unwrap());
    let garbage = dir.join("garbage.npy");
    std::fs::write(&garbage, b"definitely not numpy").unwrap();
    let garbage = garbage.to_string_lossy().into_owned();
    let o = dir.join("o").to_string_lossy().into_owned();
    let cpu = ["--backend", "cpu", "--out", o.as_str()];
    let with = |args: &[&str]| percept(&[args, &cpu[..]].concat());
    assert_clean_failure(&with(&["op", "matmul", "--in", &garbage, "--in", &good]), "magic");
    assert_clean_failure(&with(&["op", "matmul", "--in", "/no/such/file.npy", "--in", &good]), "/no/such/file.npy");
    assert_clean_failure(&with(&["op", "matmul", "--in", &good]), "takes inputs (a, b), got 1");
    assert_clean_failure(
        &with(&["op", "matmul", "--in", &good, "--in", &good, "--attr", "transpose_c=true"]),
        "unknown attribute 'transpose_c'",
    );
    assert_clean_failure(
        &with(&["op", "matmul", "--in", &good, "--in", &good, "--attr", "transpose_a=maybe"]),
        "true or false",
    );
    assert_clean_failure(&with(&["op", "matmul", "--in", &ints, "--in", &good]), "must be f32");
    assert_clean_failure(&with(&["op", "nosuchop", "--in", &good]), "unknown op 'nosuchop'");
    assert_clean_failure(&with(&["op", "sum", "--in", &good, "--attr", "axis"]), "not NAME=VALUE");
    assert_clean_failure(&with(&["op", "sum", "--in", &good, "--attr", "axis=5"]), "out of range");
    assert_clean_failure(&percept(&["op", "sum", "--in", &good, "--out", &o, "--backend", "tpu"]), "--backend tpu");
    // Nothing was written for any of these.
    assert!(!dir.join("o").join("out0.npy").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn info_names_the_adapter() {
    if common::device().is_none() {
        return;
    }
    let out = percept(&["info"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.starts_with("adapter") && text.contains("max_storage_buffer_binding_size"), "{text}");
    let json = percept(&["info", "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&json.stdout).unwrap();
    assert!(v["adapter"].as_str().is_some_and(|s| !s.is_empty()));
}

#[test]
fn conformance_command_filters_and_reports() {
    if common::device().is_none() {
        return;
    }
    let out = percept(&["conformance", "--filter", "softmax"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("log_softmax") && text.contains("pass") && !text.contains("matmul"), "{text}");
    let out = percept(&["conformance", "--filter", "zzz_nothing"]);
    assert_clean_failure(&out, "no conformance sample matches");
}

#[test]
fn train_then_eval_digits_mlp_and_refuse_bad_checkpoints() {
    let dir = tmp("train");
    let ck = dir.join("d.safetensors").to_string_lossy().into_owned();
    let metrics = dir.join("m.jsonl").to_string_lossy().into_owned();
    let backend = if common::device().is_some() { "gpu" } else { "cpu" };
    let out = percept(&[
        "train",
        "digits-mlp",
        "--epochs",
        "3",
        "--hidden",
        "32",
        "--out",
        &ck,
        "--metrics",
        &metrics,
        "--backend",
        backend,
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("epoch   3/3") && text.contains("test accuracy"), "{text}");
    let out = percept(&["eval", "digits-mlp", "--weights", &ck, "--backend", backend]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("confusion matrix"));
    // Resuming a complete run trains nothing, says so with the real accuracy,
    // and gives another --out a copy.
    let acc = |text: &str| {
        text.lines()
            .find_map(|l| l.strip_prefix("test accuracy ").map(|r| r.split('%').next().unwrap().to_string()))
            .unwrap()
    };
    let trained = acc(&text);
    let copy = dir.join("copy.safetensors").to_string_lossy().into_owned();
    let out = percept(&[
        "train",
        "digits-mlp",
        "--epochs",
        "3",
        "--hidden",
        "32",
        "--out",
        &copy,
        "--resume",
        &ck,
        "--backend",
        backend,
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let resumed = String::from_utf8_lossy(&out.stdout);
    assert!(resumed.contains("already complete: epoch 3 of 3"), "{resumed}");
    assert_eq!(acc(&resumed), trained, "{resumed}");
    assert_eq!(std::fs::read(&copy).unwrap(), std::fs::read(&ck).unwrap());
    // Bad checkpoints.
    let bad = dir.join("bad.safetensors");
    std::fs::write(&bad, b"junk").unwrap();
    let bad = bad.to_string_lossy().into_owned();
    assert_clean_failure(
        &percept(&["eval", "digits-mlp", "--weights", &bad, "--backend", "cpu"]),
        "not a valid safetensors file",
    );
    assert_clean_failure(
        &percept(&["eval", "digits-mlp", "--weights", "/no/such.safetensors", "--backend", "cpu"]),
        "/no/such.safetensors",
    );
    assert_clean_failure(
        &percept(&[
            "train",
            "digits-mlp",
            "--epochs",
            "4",
            "--hidden",
            "64",
            "--resume",
            &ck,
            "--out",
            &ck,
            "--backend",
            "cpu",
        ]),
        "cannot resume a different run",
    );
    assert_clean_failure(&percept(&["train", "no-such-model"]), "unknown model 'no-such-model'");
    // --out naming a directory is refused before any training.
    assert_clean_failure(
        &percept(&["train", "digits-mlp", "--epochs", "1", "--out", &dir.to_string_lossy(), "--backend", "cpu"]),
        "is a directory; the checkpoint (--out) is a file",
    );
    // Without --out a run writes under runs/ of the working directory, never over weights/.
    let cwd = tmp("train-cwd");
    let out = Command::new(env!("CARGO_BIN_EXE_percept"))
        .args(["train", "digits-mlp", "--epochs", "1", "--hidden", "8", "--backend", "cpu"])
        .current_dir(&cwd)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(cwd.join("runs/digits-mlp.safetensors").is_file() && !cwd.join("weights").exists());
    std::fs::remove_dir_all(&cwd).unwrap();
    assert_clean_failure(&percept(&["train", "digits-mlp", "--lr=-1", "--backend", "cpu"]), "--lr > 0");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn op_conv2d_takes_the_documented_attributes() {
    let dir = tmp("conv");
    let x = write(&dir, "x.npy", &normal([1, 4, 9, 8], 1));
    let w = write(&dir, "w.npy", &normal([6, 2, 3, 3], 2));
    let b = write(&dir, "b.npy", &normal([6], 3));
    let o = dir.join("o").to_string_lossy().into_owned();
    let mut outs = Vec::new();
    for backend in ["cpu", "gpu"] {
        if backend == "gpu" && common::device().is_none() {
            continue;
        }
        let out = percept(&[
            "op",
            "conv2d",
            "--in",
            &x,
            "--in",
            &w,
            "--in",
            &b,
            "--attr",
            "stride=2,1",
            "--attr",
            "padding=1,1",
            "--attr",
            "dilation=1,2",
            "--attr",
            "groups=2",
            "--out",
            &o,
            "--backend",
            backend,
        ]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let t = npy::read(dir.join("o/out0.npy")).unwrap();
        assert_eq!(t.dims(), &[1, 6, 5, 6]);
        outs.push(t);
    }
    if outs.len() == 2 {
        assert!(outs[0].as_f32().unwrap().iter().zip(outs[1].as_f32().unwrap()).all(|(a, b)| (a - b).abs() < 1e-4));
    }
    assert_clean_failure(
        &percept(&["op", "conv2d", "--in", &x, "--in", &w, "--attr", "groups=3", "--out", &o, "--backend", "cpu"]),
        "groups = 3",
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn point_ops_are_listed_and_run_with_their_documented_attributes() {
    let out = percept(&["op", "--list"]);
    let text = String::from_utf8_lossy(&out.stdout);
    let ops: Vec<&str> =
        text.lines().filter(|l| !l.starts_with(' ')).filter_map(|l| l.split_whitespace().next()).collect();
    for want in [
        "fps",
        "knn",
        "ball_query",
        "group_points",
        "three_nn",
        "three_interpolate",
        "random_sample",
        "pillarize",
        "pillar_scatter_max",
        "mean_shift",
        "kabsch",
        "pose_distance",
        "bev_iou_rotated",
        "iou3d_rotated",
        "nms_rotated",
        "unproject_depth",
    ] {
        assert!(ops.contains(&want), "{want} missing from op --list");
    }
    let dir = tmp("points");
    let cloud = write(&dir, "cloud.npy", &normal([1, 300, 3], 1));
    let sweep = write(&dir, "sweep.npy", &percept::ops::pillars::synthetic_sweep(500, 2));
    let o = dir.join("o").to_string_lossy().into_owned();
    let runs: [(&[&str], &[usize]); 4] = [
        (&["op", "knn", "--in", &cloud, "--in", &cloud, "--attr", "k=8"], &[1, 300, 8]),
        (
            &["op", "ball_query", "--in", &cloud, "--in", &cloud, "--attr", "radius=0.5", "--attr", "k=16"],
            &[1, 300, 16],
        ),
        (&["op", "fps", "--in", &cloud, "--attr", "m=40"], &[1, 40]),
        (
            &[
                "op",
                "pillarize",
                "--in",
                &sweep,
                "--attr",
                "range=0,-4,-3,10,4,1",
                "--attr",
                "pillar_size=0.5,0.5",
                "--attr",
                "max_points=8",
                "--attr",
                "seed=3",
            ],
            &[500, 9],
        ),
    ];
    for (args, dims) in runs {
        for backend in ["cpu", "gpu"] {
            if backend == "gpu" && common::device().is_none() {
                continue;
            }
            let mut a = args.to_vec();
            a.extend(["--out", &o, "--backend", backend]);
            let out = percept(&a);
            assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
            assert_eq!(npy::read(dir.join("o/out0.npy")).unwrap().dims(), dims);
        }
    }
    assert_clean_failure(
        &percept(&["op", "knn", "--in", &cloud, "--in", &cloud, "--attr", "k=65", "--out", &o, "--backend", "cpu"]),
        "k must be 1..64",
    );
    assert_clean_failure(
        &percept(&[
            "op",
            "pillarize",
            "--in",
            &sweep,
            "--attr",
            "range=0,0,0",
            "--attr",
            "pillar_size=1,1",
            "--out",
            &o,
            "--backend",
            "cpu",
        ]),
        "range needs 6 numbers",
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn fusionvae_train_eval_fuse_and_refuse_bad_input() {
    let dir = tmp("fusionvae");
    let ck = dir.join("tiny.safetensors");
    let ck_s = ck.to_str().unwrap();
    let out = percept(&["train", "fusionvae", "--config", "tiny", "--steps", "4", "--batch", "4", "--out", ck_s]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("training FusionVAE (tiny"));
    let out = percept(&["eval", "fusionvae", "--weights", ck_s, "--images", "4", "--samples", "2", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let again = percept(&["eval", "fusionvae", "--weights", ck_s, "--images", "4", "--samples", "2", "--json"]);
    assert!(again.stdout == out.stdout, "eval --json differs between two runs");
    assert_eq!(v["rows"][0]["model"], "FusionVAE");
    assert_eq!(v["rows"][0]["mse_min"].as_array().unwrap().len(), 5);
    // Two checkpoints of one architecture: a row and a picture each, named after their files.
    let other = dir.join("other.safetensors");
    std::fs::copy(&ck, &other).unwrap();
    let pic = dir.join("p.png");
    let args = ["--images", "2", "--samples", "1", "--json", "--picture", pic.to_str().unwrap()];
    let out =
        percept(&[&["eval", "fusionvae", "--weights", ck_s, "--weights", other.to_str().unwrap()], &args[..]].concat());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        (v["rows"][0]["model"].as_str(), v["rows"][1]["model"].as_str()),
        (Some("FusionVAE (tiny)"), Some("FusionVAE (other)"))
    );
    assert!(dir.join("p-tiny.png").exists() && dir.join("p-other.png").exists() && !pic.exists());
    // fuse: a user's PNG of any size and colour type.
    let png = dir.join("view.png");
    let img = image::RgbImage::from_fn(57, 41, |x, y| image::Rgb([(x * 4) as u8, (y * 6) as u8, 200]));
    img.save(&png).unwrap();
    let grid = dir.join("grid.png");
    let out = percept(&[
        "fuse",
        "--weights",
        ck_s,
        "--in",
        png.to_str().unwrap(),
        "--samples",
        "3",
        "--out",
        grid.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let g = image::open(&grid).unwrap();
    assert!(g.width() > 3 * 96 && g.height() > 2 * 96);
    // Bad input: one line, exit code 1, nothing written.
    let junk = dir.join("junk.png");
    std::fs::write(&junk, b"not an image").unwrap();
    let none = dir.join("none.png");
    let out = percept(&["fuse", "--weights", ck_s, "--in", junk.to_str().unwrap(), "--out", none.to_str().unwrap()]);
    assert_clean_failure(&out, "not a readable image");
    assert!(!none.exists());
    let four: Vec<&str> = ["--in", png.to_str().unwrap()].repeat(4);
    let mut args = vec!["fuse", "--weights", ck_s, "--out", none.to_str().unwrap()];
    args.extend(four);
    assert_clean_failure(&percept(&args), "at most 3");
    assert_clean_failure(
        &percept(&["train", "fusionvae", "--arch", "resnet", "--out", none.to_str().unwrap()]),
        "unknown architecture 'resnet'",
    );
    assert_clean_failure(
        &percept(&["train", "fusionvae", "--dataset", "cifar", "--out", none.to_str().unwrap()]),
        "unknown dataset 'cifar'",
    );
    assert_clean_failure(&percept(&["eval", "fusionvae", "--weights", junk.to_str().unwrap()]), "junk.png");
    let digits = dir.join("digits.safetensors");
    let out = percept(&["train", "digits-mlp", "--epochs", "1", "--out", digits.to_str().unwrap()]);
    assert!(out.status.success());
    assert_clean_failure(
        &percept(&["eval", "fusionvae", "--weights", digits.to_str().unwrap()]),
        "not a fusionvae checkpoint",
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn pillarflownet_synth_train_eval_infer_and_bad_sweeps() {
    let dir = tmp("pfn");
    let data = dir.join("data");
    let d = data.to_string_lossy().into_owned();
    let out = percept(&["synth-lidar", "--out", &d, "--sequences", "1", "--frames", "2", "--seed", "4"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let w = dir.join("w.safetensors").to_string_lossy().into_owned();
    let out = percept(&["train", "pillarflownet", "--data", &d, "--epochs", "1", "--out", &w]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let out = percept(&["eval", "pillarflownet", "--weights", &w, "--data", &d, "--json", "--no-baselines"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    assert_eq!(report["pairs"], 1);
    assert!(report["methods"][0]["flow"]["dynamic"]["aee"].is_number());
    let t0 = data.join("velodyne/0000/000000.bin").to_string_lossy().into_owned();
    let t1 = data.join("velodyne/0000/000001.bin").to_string_lossy().into_owned();
    let gt = data.join("label_02/0000.txt").to_string_lossy().into_owned();
    let res = dir.join("res");
    let r = res.to_string_lossy().into_owned();
    let out =
        percept(&["infer", "pillarflownet", "--weights", &w, "--frame", &t0, "--frame", &t1, "--out", &r, "--gt", &gt]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let flow = npy::read(res.join("flow.npy")).unwrap();
    let rows = std::fs::metadata(&t0).unwrap().len() as usize / 16;
    assert_eq!(flow.dims(), &[rows, 3]);
    assert!(image::open(res.join("bev.png")).unwrap().width() > 1000, "truth and prediction side by side");
    assert!(res.join("boxes.txt").is_file());
    // Same inputs and weights: the same bytes, run after run (outputs and the JSON report).
    let again = dir.join("again");
    let out = percept(&[
        "infer",
        "pillarflownet",
        "--weights",
        &w,
        "--frame",
        &t0,
        "--frame",
        &t1,
        "--out",
        &again.to_string_lossy(),
        "--gt",
        &gt,
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for f in ["boxes.txt", "flow.npy", "bev.png"] {
        assert!(
            std::fs::read(res.join(f)).unwrap() == std::fs::read(again.join(f)).unwrap(),
            "{f} differs between two runs"
        );
    }
    let eval_twice = percept(&["eval", "pillarflownet", "--weights", &w, "--data", &d, "--json", "--no-baselines"]);
    assert!(eval_twice.status.success());
    assert!(
        eval_twice.stdout
            == percept(&["eval", "pillarflownet", "--weights", &w, "--data", &d, "--json", "--no-baselines"]).stdout,
        "eval --json differs between two runs"
    );
    // A run that fails before its set is complete leaves the earlier set whole
    // (here bev.png cannot be replaced: a directory took its name).
    std::fs::write(res.join("boxes.txt"), "earlier").unwrap();
    std::fs::remove_file(res.join("bev.png")).unwrap();
    std::fs::create_dir(res.join("bev.png")).unwrap();
    assert_clean_failure(
        &percept(&["infer", "pillarflownet", "--weights", &w, "--frame", &t0, "--frame", &t1, "--out", &r]),
        "is a directory",
    );
    assert_eq!(std::fs::read_to_string(res.join("boxes.txt")).unwrap(), "earlier");
    assert_eq!(std::fs::read_dir(&res).unwrap().count(), 3, "no staging directory left behind");
    // A truncated sweep, a text file and a missing one: one line each, nothing written.
    let bad = dir.join("bad.bin");
    std::fs::write(&bad, [0u8; 21]).unwrap();
    let nowhere = dir.join("none");
    let n = nowhere.to_string_lossy().into_owned();
    let b = bad.to_string_lossy().into_owned();
    assert_clean_failure(
        &percept(&["infer", "pillarflownet", "--weights", &w, "--frame", &b, "--frame", &t1, "--out", &n]),
        "16-byte records",
    );
    assert_clean_failure(
        &percept(&["infer", "pillarflownet", "--weights", &w, "--frame", &t0, "--out", &n]),
        "two sweeps",
    );
    assert_clean_failure(
        &percept(&["infer", "pillarflownet", "--weights", &w, "--frame", &t0, "--frame", "missing.bin", "--out", &n]),
        "missing.bin",
    );
    assert!(!nowhere.exists(), "nothing written for bad input");
    assert_clean_failure(
        &percept(&["train", "pillarflownet", "--data", &d, "--mode", "both", "--out", &n]),
        "unknown --mode",
    );
    for bad in ["-1", "9", "NaN"] {
        assert_clean_failure(
            &percept(&["train", "pillarflownet", "--data", &d, &format!("--ego-augment={bad}"), "--out", &n]),
            "--ego-augment",
        );
    }
    assert_clean_failure(
        &percept(&["train", "pillarflownet", "--data", &d, "--ego-augment", "1", "--no-augment", "--out", &n]),
        "cannot go with --no-augment",
    );
    assert_clean_failure(&percept(&["eval", "pillarflownet", "--weights", &t0, "--data", &d]), "");
}

/// MV6D as a user runs it: synth-rgbd, train (one epoch on two scenes), eval
/// with the baselines, pose with its BOP CSV and overlays, and bad input.
#[test]
fn mv6d_synth_train_eval_pose_and_bad_input() {
    let d = tmp("mv6d");
    let data = d.join("fixcam");
    let _ = std::fs::remove_dir_all(&data);
    let out = percept(&[
        "synth-rgbd",
        "--out",
        data.to_str().unwrap(),
        "--preset",
        "fixcam",
        "--scenes",
        "4",
        "--size",
        "160x120",
        "--seed",
        "4",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("3 train, 1 test"));
    let w = d.join("mv6d.safetensors");
    let out =
        percept(&["train", "mv6d", "--data", data.to_str().unwrap(), "--epochs", "1", "--out", w.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("trained 3 steps"),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    // Fine-tuning from those weights with view counts 2 and 3 taking turns: a step of 2 scenes x 2 views, then 1 x 3.
    let tuned = d.join("tuned.safetensors");
    let refused = d.join("bad.safetensors");
    let out = percept(&[
        "train",
        "mv6d",
        "--data",
        data.to_str().unwrap(),
        "--epochs",
        "1",
        "--views",
        "2,3",
        "--init",
        w.to_str().unwrap(),
        "--out",
        tuned.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("2 or 3 views")
            && String::from_utf8_lossy(&out.stdout).contains("2 steps per epoch of 2 x 2 or 1 x 3"),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    let ck = percept::train::Checkpoint::load(&tuned).unwrap();
    assert_eq!(
        (ck.metadata["views"].as_str(), ck.metadata["step"].as_str()),
        ("2,3", "2"),
        "a fresh optimizer: its own step count"
    );
    for (args, says) in [
        (vec!["--views", "0"], "distinct positive"),
        (vec!["--views", "3,3"], "distinct positive"),
        (vec!["--views", "4"], "fewer than --views 4"),
        (vec!["--views", "1,3"], "deals 4 scenes per round of steps, but the split has 3"),
        (vec!["--init", data.join("camera.json").to_str().unwrap()], "camera.json"),
    ] {
        let mut a = vec![
            "train",
            "mv6d",
            "--data",
            data.to_str().unwrap(),
            "--epochs",
            "1",
            "--out",
            refused.to_str().unwrap(),
        ];
        a.extend(args);
        assert_clean_failure(&percept(&a), says);
    }
    // Continuing a run and starting from other weights exclude each other (clap's usage error).
    let out = percept(&[
        "train",
        "mv6d",
        "--data",
        data.to_str().unwrap(),
        "--epochs",
        "1",
        "--init",
        w.to_str().unwrap(),
        "--resume",
        w.to_str().unwrap(),
    ]);
    assert!(out.status.code() == Some(2) && String::from_utf8_lossy(&out.stderr).contains("cannot be used with"));
    let out = percept(&[
        "eval",
        "mv6d",
        "--weights",
        w.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--views",
        "1,3",
        "--json",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let rows = report["rows"].as_array().unwrap();
    let methods: Vec<&str> = rows.iter().map(|r| r["method"].as_str().unwrap()).collect();
    assert_eq!(methods, vec!["MV6D", "single view (PVN3D)", "late fusion, known cameras (CosyPose-like)", "MV6D"]);
    for r in rows {
        let auc = r["add_s_auc"].as_f64().unwrap();
        assert!((0.0..=100.0).contains(&auc));
    }
    // The baselines from separately trained single-view weights.
    let out = percept(&[
        "eval",
        "mv6d",
        "--weights",
        w.to_str().unwrap(),
        "--baseline-weights",
        tuned.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--views",
        "2",
        "--json",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["baseline_weights"].as_str(), tuned.to_str());
    assert_eq!(report["rows"].as_array().unwrap().len(), 3);
    let scene = data.join("test/000003");
    let res = d.join("pose");
    let out = percept(&[
        "pose",
        "--weights",
        w.to_str().unwrap(),
        "--scene",
        scene.to_str().unwrap(),
        "--views",
        "2,0",
        "--out",
        res.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let csv = std::fs::read_to_string(res.join("results.csv")).unwrap();
    assert!(csv.starts_with("scene_id,im_id,obj_id,score,R,t,time\n"));
    for line in csv.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!((f.len(), f[0], f[1]), (7, "3", "2"), "{line}");
        assert_eq!(f[4].split(' ').count(), 9);
        assert_eq!(f[5].split(' ').count(), 3);
    }
    assert!(res.join("overlay_000002.png").exists() && res.join("overlay_000000.png").exists());
    // Bad input: one line each, and nothing half-written.
    let bad = d.join("pose-bad");
    assert_clean_failure(
        &percept(&[
            "pose",
            "--weights",
            w.to_str().unwrap(),
            "--scene",
            scene.to_str().unwrap(),
            "--views",
            "0,5",
            "--out",
            bad.to_str().unwrap(),
        ]),
        "not 5",
    );
    assert!(!bad.exists());
    assert_clean_failure(
        &percept(&[
            "pose",
            "--weights",
            w.to_str().unwrap(),
            "--scene",
            d.to_str().unwrap(),
            "--out",
            bad.to_str().unwrap(),
        ]),
        "6 digits",
    );
    assert_clean_failure(
        &percept(&["eval", "mv6d", "--weights", w.to_str().unwrap(), "--data", data.to_str().unwrap(), "--views", "4"]),
        "--views 4",
    );
    assert_clean_failure(
        &percept(&["synth-rgbd", "--out", bad.to_str().unwrap(), "--preset", "tablecam"]),
        "unknown --preset",
    );
    assert_clean_failure(&percept(&["synth-rgbd", "--out", bad.to_str().unwrap(), "--size", "160by120"]), "--size");
    assert_clean_failure(
        &percept(&[
            "eval",
            "mv6d",
            "--weights",
            data.join("camera.json").to_str().unwrap(),
            "--data",
            data.to_str().unwrap(),
        ]),
        "camera.json",
    );
    std::fs::remove_dir_all(d).unwrap();
}

/// Output piped into a reader that has gone (`percept op --list | head`)
/// ends the program quietly, never with a panic on the broken pipe. (On
/// Windows a closed pipe gives a different error; the test is for Unix.)
#[test]
#[cfg(unix)]
fn a_closed_stdout_ends_quietly() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_percept"))
        .args(["op", "--list"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("the binary runs");
    // Close the read end before the first line is written.
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    // 141: the shell's code for a SIGPIPE death (128 + 13), with nothing on stderr.
    assert!(out.status.code() == Some(141) && err.is_empty(), "{:?}: {err}", out.status);
}

/// SyMFM6D as a user runs it: synth-rgbd (symmovcam, with SIFT-FPS
/// keypoints), train with and without the symmetry loss (one epoch on three
/// scenes, one view), eval with the plain network beside and Fig. 4.10's
/// picture, pose with --model, and bad input.
#[test]
fn symfm6d_synth_train_eval_pose_and_bad_input() {
    let d = tmp("symfm6d");
    let data = d.join("symmovcam");
    let _ = std::fs::remove_dir_all(&data);
    let s = |p: &std::path::Path| p.to_str().unwrap().to_string();
    // 160x120 images: a training step at 640x480 takes about 20 s on llvmpipe, six times longer.
    let out = percept(&[
        "synth-rgbd",
        "--out",
        &s(&data),
        "--preset",
        "symmovcam",
        "--scenes",
        "4",
        "--size",
        "160x120",
        "--seed",
        "5",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(data.join("models/keypoints_sift.json").exists());
    let (w, plain) = (d.join("sym.safetensors"), d.join("plain.safetensors"));
    for (out_path, extra) in [(&w, None), (&plain, Some("--no-symmetry-loss"))] {
        let mut args =
            vec!["train", "symfm6d", "--data", data.to_str().unwrap(), "--epochs", "1", "--views", "1", "--out"];
        args.push(out_path.to_str().unwrap());
        args.extend(extra);
        let out = percept(&args);
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        assert!(stdout.contains("trained 3 steps"), "{stdout}");
        let want = if extra.is_some() { "plain (the identity alone)" } else { "symmetry-aware (eq. 4.5" };
        assert!(stdout.contains(want), "{stdout}");
    }
    let ck = percept::train::Checkpoint::load(&plain).unwrap();
    assert_eq!(ck.metadata["symmetric_loss"], "false");
    let pic = d.join("fig.png");
    let out = percept(&[
        "eval",
        "symfm6d",
        "--weights",
        &s(&w),
        "--plain-weights",
        &s(&plain),
        "--data",
        &s(&data),
        "--views",
        "2",
        "--picture",
        &s(&pic),
    ]);
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for want in ["FFB6D-like", "SyMFM6D, no sym. loss", "symmetric objects only", "ADD(-S) < 2 cm", "*"] {
        assert!(table.contains(want), "'{want}' missing: {table}");
    }
    assert!(pic.exists());
    let scene = data.join("test/000003");
    let poses = d.join("poses");
    let out = percept(&[
        "pose",
        "--model",
        "symfm6d",
        "--weights",
        &s(&w),
        "--scene",
        &s(&scene),
        "--views",
        "0,1",
        "--out",
        &s(&poses),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(poses.join("results.csv").exists() && poses.join("overlays.png").exists());
    // Bad input: one line each, nothing left behind.
    assert_clean_failure(
        &percept(&["pose", "--model", "mv6d", "--weights", &s(&w), "--scene", &s(&scene), "--out", &s(&d.join("p2"))]),
        "is a 'symfm6d' checkpoint, not mv6d",
    );
    assert!(!d.join("p2").exists());
    assert_clean_failure(
        &percept(&["eval", "symfm6d", "--weights", &s(&w), "--plain-weights", &s(&w), "--data", &s(&data)]),
        "was trained with the symmetry loss",
    );
    assert_clean_failure(
        &percept(&["eval", "symfm6d", "--weights", &s(&w), "--data", &s(&data), "--views", "1,2"]),
        "one multi-view count",
    );
    assert_clean_failure(
        &percept(&["train", "symfm6d", "--data", &s(&data), "--epochs", "1", "--init", &s(&w), "--out", &s(&plain)]),
        "--init is not supported",
    );
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn export_drops_the_optimizer_state_and_keeps_every_weight_bit_for_bit() {
    use percept::train::Checkpoint;
    let d = tmp("export");
    let s = |p: &Path| p.to_string_lossy().into_owned();
    // The shipped digits MLP is a full training checkpoint: Adam's moments and step included.
    let full = d.join("full.safetensors");
    std::fs::copy("weights/digits-mlp.safetensors", &full).unwrap();
    let before = std::fs::read(&full).unwrap();
    let out = d.join("inference.safetensors");
    let run = percept(&["export", "--weights", &s(&full), "--out", &s(&out)]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let said = String::from_utf8_lossy(&run.stdout);
    assert!(
        said.contains("4 tensors of the digits-mlp model") && said.contains("dropped 9 optimizer tensors"),
        "{said}"
    );
    let (a, b) = (Checkpoint::load(&full).unwrap(), Checkpoint::load(&out).unwrap());
    assert!(a.tensors.keys().any(|n| n.starts_with("optimizer.")));
    assert!(b.tensors.keys().all(|n| !n.starts_with("optimizer.")));
    assert_eq!(b.metadata, a.metadata);
    assert_eq!(b.tensors.len(), 4);
    for (name, t) in &b.tensors {
        assert_eq!(t.to_gpu_bytes(), a.tensors[name].to_gpu_bytes(), "{name}");
    }
    // The exported file evaluates exactly as the checkpoint does.
    let eval = |w: &Path| {
        let out = percept(&["eval", "digits-mlp", "--weights", &s(w), "--backend", "cpu"]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8_lossy(&out.stdout).replace(&s(w), "WEIGHTS")
    };
    assert_eq!(eval(&out), eval(&full));
    // The checkpoint itself is never written over, whatever the path says.
    let same = d.join(".").join("full.safetensors");
    assert_clean_failure(
        &percept(&["export", "--weights", &s(&full), "--out", &s(&same)]),
        "writing over it would lose its optimizer state",
    );
    assert_eq!(std::fs::read(&full).unwrap(), before);
    let stray = d.join("stray.safetensors");
    assert_clean_failure(
        &percept(&["export", "--weights", &s(&d.join("missing.safetensors")), "--out", &s(&stray)]),
        "missing.safetensors",
    );
    let mut anonymous = Checkpoint::new();
    anonymous.tensors.insert("w".into(), Tensor::from_f32([2], vec![1.0, 2.0]).unwrap());
    anonymous.save(d.join("anonymous.safetensors")).unwrap();
    assert_clean_failure(
        &percept(&["export", "--weights", &s(&d.join("anonymous.safetensors")), "--out", &s(&stray)]),
        "names no 'model'",
    );
    assert!(!stray.exists(), "nothing written on failure");
    std::fs::remove_dir_all(&d).unwrap();
}

/// `percept curves` from a metrics log: a PNG with every run, and a text
/// that would be cut off is refused before anything is written.
#[test]
fn curves_draw_a_png_and_refuse_a_title_that_would_be_cut_off() {
    let d = tmp("curves");
    let log = d.join("run.metrics.jsonl");
    let lines = [
        r#"{"kind":"step","step":1,"loss":2.0}"#,
        r#"{"kind":"epoch","step":50,"samples":800,"eval_mse_min":0.031,"eval_ref":0.02}"#,
        r#"{"kind":"epoch","step":100,"samples":1600,"eval_mse_min":0.027,"eval_ref":0.02}"#,
    ];
    std::fs::write(&log, lines.join("\n") + "\n").unwrap();
    let run = format!("run a={}", log.display());
    let png = d.join("curve.png");
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let out =
        percept(&["curves", "--run", &run, "--y", "eval_mse_min", "--reference", "ref=eval_ref", "--out", &s(&png)]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("run a") && stdout.contains("2 points"), "{stdout}");
    assert_eq!(image::open(&png).unwrap().to_rgb8().dimensions(), (960, 560));
    let long = d.join("long.png");
    let title = "t".repeat(59);
    assert_clean_failure(
        &percept(&["curves", "--run", &run, "--y", "eval_mse_min", "--title", &title, "--out", &s(&long)]),
        "--title 'ttt",
    );
    assert_clean_failure(
        &percept(&["curves", "--run", &run, "--y", "eval_nll", "--out", &s(&long)]),
        "has no epoch line with 'eval_nll'",
    );
    assert!(!long.exists(), "nothing written on failure");
    std::fs::remove_dir_all(&d).unwrap();
}
