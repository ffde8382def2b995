//! .npy round trips and malformed files.

use half::f16;
use percept::{Data, Tensor, npy};

fn header(descr: &str, fortran: bool, shape: &str) -> Vec<u8> {
    let mut h = format!(
        "{{'descr': '{descr}', 'fortran_order': {}, 'shape': {shape}, }}",
        if fortran { "True" } else { "False" }
    );
    let pad = (10 + h.len() + 1).next_multiple_of(64) - (10 + h.len() + 1);
    h.push_str(&" ".repeat(pad));
    h.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(h.len() as u16).to_le_bytes());
    out.extend_from_slice(h.as_bytes());
    out
}

#[test]
fn round_trips_every_dtype_and_rank() {
    let cases = [
        Tensor::from_f32([2, 3], vec![1.0, -2.5, f32::NAN, f32::INFINITY, 0.0, -0.0]).unwrap(),
        Tensor::from_f16([3], vec![f16::from_f32(1.5), f16::MAX, f16::from_f32(-0.25)]).unwrap(),
        Tensor::from_u32([1, 1, 2], vec![0, u32::MAX]).unwrap(),
        Tensor::from_i32([4], vec![i32::MIN, -1, 0, i32::MAX]).unwrap(),
        Tensor::scalar_f32(3.25),
        Tensor::zeros(percept::DType::F32, [0, 5]),
    ];
    let dir = std::env::temp_dir().join(format!("percept-npy-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (i, t) in cases.iter().enumerate() {
        let bytes = npy::encode(t);
        assert_eq!(bytes.len() % 64, (t.numel() * t.dtype().size()) % 64, "header padded to 64 bytes");
        let back = npy::decode(&bytes).unwrap();
        assert_eq!(back.info(), t.info());
        assert!((0..t.numel()).all(|k| back.bits(k) == t.bits(k)), "case {i} bits");
        let path = dir.join(format!("t{i}.npy"));
        npy::write(&path, t).unwrap();
        assert_eq!(npy::read(&path).unwrap().info(), t.info());
    }
    // No temporary files are left behind by the atomic writes.
    let leftovers: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn reads_what_numpy_writes() {
    // Big-endian float32.
    let mut b = header(">f4", false, "(2,)");
    b.extend_from_slice(&1.5f32.to_be_bytes());
    b.extend_from_slice(&(-2.0f32).to_be_bytes());
    assert_eq!(npy::decode(&b).unwrap().as_f32().unwrap(), &[1.5, -2.0]);
    // NumPy's default int64 narrows to i32 when it fits...
    let mut b = header("<i8", false, "(3,)");
    for v in [-5i64, 0, 7] {
        b.extend_from_slice(&v.to_le_bytes());
    }
    assert_eq!(npy::decode(&b).unwrap().data(), &Data::I32(vec![-5, 0, 7]));
    // ...and is refused when it does not.
    let mut b = header("<i8", false, "(1,)");
    b.extend_from_slice(&(1i64 << 40).to_le_bytes());
    assert!(npy::decode(&b).unwrap_err().contains("does not fit"));
    // Fortran order is reordered to C order.
    let mut b = header("<f4", true, "(2, 3)");
    for v in [1.0f32, 4.0, 2.0, 5.0, 3.0, 6.0] {
        b.extend_from_slice(&v.to_le_bytes());
    }
    assert_eq!(npy::decode(&b).unwrap().as_f32().unwrap(), &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    // A scalar.
    let mut b = header("<f4", false, "()");
    b.extend_from_slice(&9.0f32.to_le_bytes());
    let t = npy::decode(&b).unwrap();
    assert_eq!((t.dims().len(), t.as_f32().unwrap()[0]), (0, 9.0));
}

#[test]
fn malformed_files_are_refused_with_a_reason() {
    let good = npy::encode(&Tensor::from_f32([4], vec![1.0; 4]).unwrap());
    let cases: Vec<(Vec<u8>, &str)> = vec![
        (b"not a numpy file at all".to_vec(), "magic"),
        (good[..8].to_vec(), "magic"),
        (good[..20].to_vec(), "truncated"),
        (good[..good.len() - 1].to_vec(), "data bytes"),
        ([good.clone(), vec![0]].concat(), "data bytes"),
        (
            {
                let mut b = good.clone();
                b[6] = 9;
                b
            },
            "version",
        ),
        ([header("<f8", false, "(1,)"), vec![0; 8]].concat(), "float64"),
        ([header("|b1", false, "(1,)"), vec![0; 1]].concat(), "not supported"),
        ([header("<f4", false, "(2, x)"), vec![0; 8]].concat(), "malformed"),
        (header("<f4", false, "(4294967296, 4294967296, 4294967296)"), "too large"),
    ];
    for (bytes, want) in cases {
        let err = npy::decode(&bytes).expect_err(want);
        assert!(err.contains(want), "expected '{want}' in: {err}");
    }
    let structured =
        b"\x93NUMPY\x01\x00\x40\x00{'descr': [('a', '<f4')], 'fortran_order': False, 'shape': (1,), }          \n";
    assert!(npy::decode(structured).is_err());
    // Reading a missing file names it.
    let e = npy::read("/nonexistent/x.npy").unwrap_err().to_string();
    assert!(e.contains("/nonexistent/x.npy"), "{e}");
}

#[test]
fn a_dtype_starting_with_a_multibyte_character_is_refused_not_a_panic() {
    // Found by tests/fuzz.rs: the header's descr began with U+061D.
    let mut bytes = percept::npy::encode(&percept::Tensor::from_f32([2], vec![1.0, 2.0]).unwrap());
    let at = bytes.windows(3).position(|w| w == b"<f4").unwrap();
    bytes.splice(at..at, "\u{61d}".bytes());
    // Keep the header length consistent with the longer text.
    let len = u16::from_le_bytes([bytes[8], bytes[9]]) + 2;
    bytes[8..10].copy_from_slice(&len.to_le_bytes());
    let err = percept::npy::decode(&bytes).unwrap_err();
    assert!(err.contains("cannot read dtype"), "{err}");
}
