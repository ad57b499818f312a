//! The weights file: round trips, the shipped prior, PyTorch-style files, and every
//! refusal. Raw files are written here with `safetensors::serialize` (what a PyTorch
//! export amounts to), independently of `Weights::to_bytes`.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use safetensors::tensor::TensorView;
use safetensors::Dtype;
use memocc_core::weights::*;
use memocc_core::Error;

const ASSET: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/weights/prior-embodiedscan80.safetensors");

/// Small LCG, so the "random" weights are the same on every run.
fn lcg(seed: u64) -> impl FnMut() -> f32 {
    let mut state = seed;
    move || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((state >> 40) as f32 / (1u64 << 24) as f32) * 4.0 - 2.0
    }
}

fn random_weights(c: usize, h: usize, rows: usize, seed: u64) -> Weights {
    let mut r = lcg(seed);
    let mut v = |n: usize| (0..n).map(|_| r()).collect::<Vec<f32>>();
    let mut gate = || GateWeights { w1: v(h * (2 * c + 2)), b1: v(h), w2: v(h * 27), b2: v(1)[0] };
    let (write_gate, read_gate) = (gate(), gate());
    let head = Some(Head { w: v(rows * c), b: v(rows) });
    Weights {
        channels: c,
        hidden: h,
        write_gate,
        read_gate,
        head,
        key: Some(KeyWeights { w: v(3 * 7), b: v(3) }),
        meta: WeightsMeta {
            tau: 0.1,
            c_max: 1234.5678,
            class_space: "test-\"quoted\" ünïcode".to_string(),
            feature_source: "clip".to_string(),
            kind: WeightsKind::Trained,
            description: "line one\nline two".to_string(),
        },
    }
}

type Raw = Vec<(String, Dtype, Vec<usize>, Vec<u8>)>;

fn le(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// The tensors of `w` as PyTorch's `state_dict` names and shapes them (from the spec, not
/// from weights.rs).
fn raw(w: &Weights) -> Raw {
    let (c, h) = (w.channels, w.hidden);
    let mut out = Raw::new();
    for (p, g) in [("smec.write_gate", &w.write_gate), ("smec.read_gate", &w.read_gate)] {
        out.push((format!("{p}.0.weight"), Dtype::F32, vec![h, 2 * c + 2, 1, 1, 1], le(&g.w1)));
        out.push((format!("{p}.0.bias"), Dtype::F32, vec![h], le(&g.b1)));
        out.push((format!("{p}.2.weight"), Dtype::F32, vec![1, h, 3, 3, 3], le(&g.w2)));
        out.push((format!("{p}.2.bias"), Dtype::F32, vec![1], le(&[g.b2])));
    }
    if let Some(head) = &w.head {
        out.push(("head.weight".into(), Dtype::F32, vec![head.b.len(), c, 1, 1, 1], le(&head.w)));
        out.push(("head.bias".into(), Dtype::F32, vec![head.b.len()], le(&head.b)));
    }
    if let Some(key) = &w.key {
        // nn.Linear(Din, Dk): weight [Dk, Din], bias [Dk].
        out.push(("lmeb.key.weight".into(), Dtype::F32, vec![key.b.len(), key.w.len() / key.b.len()], le(&key.w)));
        out.push(("lmeb.key.bias".into(), Dtype::F32, vec![key.b.len()], le(&key.b)));
    }
    out
}

fn write_raw(tensors: &Raw, meta: Option<&[(&str, &str)]>) -> Vec<u8> {
    let views: Vec<(String, TensorView)> = tensors
        .iter()
        .map(|(n, d, s, b)| (n.clone(), TensorView::new(*d, s.clone(), b).expect("consistent test tensor")))
        .collect();
    let meta = meta.map(|m| m.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect::<HashMap<_, _>>());
    safetensors::serialize(views, meta).unwrap()
}

fn find<'a>(raw: &'a mut Raw, name: &str) -> &'a mut (String, Dtype, Vec<usize>, Vec<u8>) {
    raw.iter_mut().find(|t| t.0 == name).unwrap()
}

/// The `Error::Weights` message for `bytes`, checking that it names the origin.
fn refusal(bytes: &[u8]) -> String {
    match Weights::from_bytes(bytes, "test-origin") {
        Ok(_) => panic!("loaded a file that should be refused"),
        Err(e @ Error::Weights { .. }) => {
            let msg = e.to_string();
            assert!(msg.contains("test-origin"), "{msg}");
            msg
        }
        Err(e) => panic!("expected Error::Weights, got {e:?}"),
    }
}

fn assert_has(msg: &str, parts: &[&str]) {
    for p in parts {
        assert!(msg.contains(p), "message {msg:?} lacks {p:?}");
    }
}

fn bits(w: &Weights) -> Vec<u32> {
    let head = w.head.as_ref().map(|h| h.texels()).unwrap_or_default();
    w.packed().iter().chain(&head).map(|v| v.to_bits()).collect()
}

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("weights-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn entries(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> =
        std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    v.sort();
    v
}

#[test]
fn round_trip_bytes() {
    for w in [Weights::prior(82), Weights::prior(3), random_weights(6, 16, 4, 1), random_weights(1, 1, 1, 2)] {
        let bytes = w.to_bytes();
        assert_eq!(bytes, w.to_bytes(), "to_bytes must be deterministic");
        let back = Weights::from_bytes(&bytes, "mem").unwrap();
        assert_eq!(back, w);
        assert_eq!(bits(&back), bits(&w));
        // Any reader sees the same tensors: the plain safetensors parser agrees.
        let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
        let mut expected: Vec<String> = raw(&w).into_iter().map(|t| t.0).collect();
        let mut names: Vec<String> = st.names().into_iter().map(String::from).collect();
        expected.sort();
        names.sort();
        assert_eq!(names, expected);
        for (name, dtype, shape, data) in raw(&w) {
            let t = st.tensor(&name).unwrap();
            assert_eq!((t.dtype(), t.shape(), t.data()), (dtype, &shape[..], &data[..]), "{name}");
        }
    }
}

#[test]
fn round_trip_save_load() {
    let dir = scratch("roundtrip");
    for (i, w) in [Weights::prior(82), random_weights(5, 7, 3, 9)].into_iter().enumerate() {
        let path = dir.join(format!("w{i}.safetensors"));
        w.save(&path).unwrap();
        let back = Weights::load(&path).unwrap();
        assert_eq!(back, w);
        assert_eq!(bits(&back), bits(&w));
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn unaligned_bytes_load() {
    let w = random_weights(4, 3, 2, 5);
    for shift in 1..4 {
        let mut buf = vec![0u8; shift];
        buf.extend(w.to_bytes());
        assert_eq!(Weights::from_bytes(&buf[shift..], "shifted").unwrap(), w);
    }
}

#[test]
fn shipped_asset_is_the_prior() {
    let w = Weights::load(Path::new(ASSET)).unwrap();
    assert_eq!(w, Weights::prior(82));
    assert_eq!(w.meta.kind, WeightsKind::Prior);
    assert_eq!((w.channels, w.hidden, w.head.is_none()), (82, 8, true));
    assert_eq!(w.meta.class_space, "embodiedscan-80");
    assert_eq!(
        std::fs::read(ASSET).unwrap(),
        Weights::prior(82).to_bytes(),
        "the shipped prior is stale: regenerate it with `cargo run --release -- weights prior --classes 80 --out assets/weights/prior-embodiedscan80.safetensors`"
    );
}

#[test]
fn prior_values() {
    let w = Weights::prior(4);
    let rho = 2 * 4 + 1;
    assert_eq!((w.channels, w.hidden, w.meta.tau, w.meta.c_max), (4, 8, 8.0, 64.0));
    assert_eq!(w.meta.class_space, "generic");
    assert_eq!(w.meta.feature_source, "labels");
    assert!(w.meta.description.contains("not trained"), "{}", w.meta.description);
    for (g, tap, b2) in [(&w.write_gate, -4.0, 2.0), (&w.read_gate, 5.0, -3.0)] {
        let mut w1 = vec![0.0; 8 * 10];
        w1[rho] = 1.0;
        let mut w2 = vec![0.0; 8 * 27];
        w2[13] = tap;
        assert_eq!(g, &GateWeights { w1, b1: vec![0.0; 8], w2, b2 });
    }
}

#[test]
fn pytorch_file_without_metadata_loads() {
    let mut w = random_weights(7, 5, 3, 3);
    let bytes = write_raw(&raw(&w), None);
    let back = Weights::from_bytes(&bytes, "torch").unwrap();
    assert_eq!((back.channels, back.hidden), (7, 5));
    assert_eq!(
        back.meta,
        WeightsMeta {
            tau: 8.0,
            c_max: 64.0,
            class_space: "unknown".into(),
            feature_source: "unknown".into(),
            kind: WeightsKind::Trained,
            description: String::new(),
        }
    );
    w.meta = back.meta.clone();
    assert_eq!(back, w);
    // And without a head.
    w.head = None;
    let back = Weights::from_bytes(&write_raw(&raw(&w), None), "torch").unwrap();
    assert_eq!(back, w);
}

#[test]
fn missing_tensor_is_named() {
    let w = random_weights(3, 2, 2, 4);
    let all = raw(&w);
    for name in all.iter().map(|t| t.0.clone()).filter(|n| n.starts_with("smec.")) {
        let fewer: Raw = all.iter().filter(|t| t.0 != name).cloned().collect();
        assert_has(&refusal(&write_raw(&fewer, None)), &["missing", &name]);
    }
}

#[test]
fn wrong_shape_names_both_shapes() {
    let w = random_weights(3, 2, 2, 6);
    let mut r = raw(&w);
    find(&mut r, "smec.read_gate.2.weight").2 = vec![1, 2, 27];
    assert_has(&refusal(&write_raw(&r, None)), &["smec.read_gate.2.weight", "[1, 2, 27]", "[1, 2, 3, 3, 3]"]);

    // Read gate built for another C than the write gate.
    let mut r = raw(&w);
    find(&mut r, "smec.read_gate.0.weight").2 = vec![1, 8, 2, 1, 1];
    assert_has(&refusal(&write_raw(&r, None)), &["smec.read_gate.0.weight", "[1, 8, 2, 1, 1]", "[2, 8, 1, 1, 1]"]);

    let mut r = raw(&w);
    let t = find(&mut r, "head.bias");
    t.2 = vec![1];
    t.3.truncate(4);
    assert_has(&refusal(&write_raw(&r, None)), &["head.bias", "[1]", "[2]"]);

    // The first layer's shape cannot give a C.
    for shape in [vec![2, 8, 1, 1], vec![2, 7, 1, 1, 1], vec![2, 2, 1, 1, 1], vec![1, 8, 1, 1, 2]] {
        let mut r = raw(&random_weights(3, 2, 2, 6));
        let n: usize = shape.iter().product();
        let t = find(&mut r, "smec.write_gate.0.weight");
        t.3 = le(&vec![0.5; n]);
        t.2 = shape.clone();
        assert_has(&refusal(&write_raw(&r, None)), &["smec.write_gate.0.weight", &format!("{shape:?}")]);
    }
}

#[test]
fn wrong_dtype_refused() {
    let w = random_weights(3, 2, 2, 7);
    let mut r = raw(&w);
    let t = find(&mut r, "smec.read_gate.0.bias");
    t.1 = Dtype::F64;
    t.3 = w.read_gate.b1.iter().flat_map(|v| (*v as f64).to_le_bytes()).collect();
    assert_has(&refusal(&write_raw(&r, None)), &["smec.read_gate.0.bias", "F64", "F32"]);

    let mut r = raw(&w);
    let t = find(&mut r, "smec.write_gate.0.weight");
    t.1 = Dtype::F16;
    t.3.truncate(t.3.len() / 2);
    assert_has(&refusal(&write_raw(&r, None)), &["smec.write_gate.0.weight", "F16", "F32"]);
}

#[test]
fn non_finite_value_refused() {
    let w = random_weights(3, 2, 2, 8);
    for (name, index, value, shown) in [
        ("smec.read_gate.2.weight", 3, f32::NAN, "NaN"),
        ("head.bias", 1, f32::INFINITY, "inf"),
        ("smec.write_gate.2.bias", 0, f32::NEG_INFINITY, "-inf"),
    ] {
        let mut r = raw(&w);
        find(&mut r, name).3[4 * index..4 * index + 4].copy_from_slice(&value.to_le_bytes());
        assert_has(&refusal(&write_raw(&r, None)), &[name, shown, &format!("index {index}")]);
    }
}

#[test]
fn truncated_or_padded_file_refused() {
    let bytes = random_weights(3, 2, 2, 10).to_bytes();
    let header_end = 8 + u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    for cut in
        [0, 3, 7, 8, 9, header_end / 2, header_end - 1, header_end, header_end + 5, bytes.len() - 4, bytes.len() - 1]
    {
        assert_has(&refusal(&bytes[..cut]), &["safetensors"]);
    }
    let mut longer = bytes.clone();
    longer.extend([0u8; 4]);
    refusal(&longer);
    refusal(b"not a safetensors file at all, just some text");
}

#[test]
fn metadata_disagreeing_with_tensors_refused() {
    let r = raw(&random_weights(3, 2, 2, 11));
    let msg = refusal(&write_raw(&r, Some(&[("channels", "9")])));
    assert_has(&msg, &["channels", "9", "3"]);
    let msg = refusal(&write_raw(&r, Some(&[("hidden", "7")])));
    assert_has(&msg, &["hidden", "7", "2"]);
    assert_has(&refusal(&write_raw(&r, Some(&[("channels", "three")]))), &["channels", "three"]);
    // Agreeing metadata is fine.
    let ok = write_raw(&r, Some(&[("channels", "3"), ("hidden", "2"), ("format", FORMAT), ("version", "1")]));
    Weights::from_bytes(&ok, "ok").unwrap();
}

#[test]
fn bad_metadata_values_refused() {
    let r = raw(&random_weights(3, 2, 2, 12));
    for (key, value) in [
        ("tau", "0"),
        ("tau", "-1"),
        ("tau", "NaN"),
        ("c_max", "inf"),
        ("c_max", "0"),
        ("tau", "eight"),
        ("format", "onnx"),
        ("version", "2"),
        ("kind", "learned"),
    ] {
        assert_has(&refusal(&write_raw(&r, Some(&[(key, value)]))), &[key, value]);
    }
    let w = Weights::from_bytes(&write_raw(&r, Some(&[("kind", "prior"), ("tau", "2.5")])), "m").unwrap();
    assert_eq!((w.meta.kind, w.meta.tau), (WeightsKind::Prior, 2.5));
    // Hugging Face's `save_pretrained` tags plain PyTorch files "pt".
    let w = Weights::from_bytes(&write_raw(&r, Some(&[("format", "pt")])), "hf").unwrap();
    assert_eq!(w.meta.kind, WeightsKind::Trained);
}

#[test]
fn unknown_tensor_refused() {
    let mut r = raw(&random_weights(3, 2, 2, 13));
    r.push(("smec.write_gate.0.wieght".into(), Dtype::F32, vec![1], le(&[1.0])));
    assert_has(&refusal(&write_raw(&r, None)), &["unknown", "smec.write_gate.0.wieght"]);
}

#[test]
fn half_a_head_refused() {
    for drop in ["head.weight", "head.bias"] {
        let r: Raw = raw(&random_weights(3, 2, 2, 14)).into_iter().filter(|t| t.0 != drop).collect();
        assert_has(&refusal(&write_raw(&r, None)), &[drop, "both"]);
    }
}

#[test]
fn a_learned_key_layer_needs_both_tensors_and_a_matrix_shape() {
    for drop in ["lmeb.key.weight", "lmeb.key.bias"] {
        let r: Raw = raw(&random_weights(3, 2, 2, 15)).into_iter().filter(|t| t.0 != drop).collect();
        assert_has(&refusal(&write_raw(&r, None)), &[drop, "both"]);
    }
    let mut r = raw(&random_weights(3, 2, 2, 16));
    find(&mut r, "lmeb.key.weight").2 = vec![3, 7, 1];
    assert_has(&refusal(&write_raw(&r, None)), &["lmeb.key.weight", "[3, 7, 1]", "[Dk, Din]"]);
    let mut r = raw(&random_weights(3, 2, 2, 17));
    let t = find(&mut r, "lmeb.key.bias");
    t.2 = vec![2];
    t.3.truncate(8);
    assert_has(&refusal(&write_raw(&r, None)), &["lmeb.key.bias", "[2]", "[3]"]);
}

#[test]
fn hidden_width_out_of_range_refused() {
    for h in [0, MAX_HIDDEN + 1] {
        let mut w = random_weights(3, 1, 2, 15);
        let (c, mut r) = (3, lcg(1));
        let gate = GateWeights {
            w1: (0..h * (2 * c + 2)).map(|_| r()).collect(),
            b1: vec![0.0; h],
            w2: vec![0.5; h * 27],
            b2: 0.0,
        };
        (w.hidden, w.write_gate, w.read_gate) = (h, gate.clone(), gate);
        assert_has(&refusal(&write_raw(&raw(&w), None)), &["H", &h.to_string(), &MAX_HIDDEN.to_string()]);
    }
    // MAX_HIDDEN itself is fine.
    let w = random_weights(2, MAX_HIDDEN, 1, 16);
    assert_eq!(Weights::from_bytes(&w.to_bytes(), "max").unwrap(), w);
}

#[test]
fn check_fits_channels_and_classes() {
    let prior = Weights::prior(82);
    prior.check_fits(82, 80).unwrap();
    prior.check_fits(82, 3).unwrap(); // no head: the class count is not the weights' business
    match prior.check_fits(20, 18) {
        Err(e @ Error::WeightsMismatch { .. }) => assert_has(&e.to_string(), &["82", "20"]),
        other => panic!("expected WeightsMismatch, got {other:?}"),
    }
    let w = random_weights(6, 3, 5, 17); // head rows K+1 = 5, so K = 4
    w.check_fits(6, 4).unwrap();
    for k in [3, 5] {
        match w.check_fits(6, k) {
            Err(e @ Error::WeightsMismatch { .. }) => assert_has(&e.to_string(), &["5", &(k + 1).to_string()]),
            other => panic!("expected WeightsMismatch, got {other:?}"),
        }
    }
}

#[test]
fn save_replaces_atomically() {
    let dir = scratch("atomic");
    let path = dir.join("w.safetensors");
    Weights::prior(82).save(&path).unwrap();
    let new = random_weights(4, 3, 2, 18);
    new.save(&path).unwrap();
    assert_eq!(entries(&dir), vec!["w.safetensors".to_string()]);
    assert_eq!(Weights::load(&path).unwrap(), new);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn save_into_missing_folder_fails_cleanly() {
    let dir = scratch("missing");
    let path = dir.join("no-such-folder").join("w.safetensors");
    match Weights::prior(5).save(&path) {
        Err(e @ Error::Io { .. }) => assert_has(&e.to_string(), &[&path.display().to_string()]),
        other => panic!("expected Error::Io, got {other:?}"),
    }
    assert!(entries(&dir).is_empty(), "{:?}", entries(&dir));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn failed_save_leaves_no_temp_file() {
    // Renaming a file over a folder fails after the temp file is written.
    let dir = scratch("overdir");
    let target = dir.join("w.safetensors");
    std::fs::create_dir(&target).unwrap();
    match Weights::prior(5).save(&target) {
        Err(e @ Error::Io { .. }) => assert_has(&e.to_string(), &[&target.display().to_string()]),
        other => panic!("expected Error::Io, got {other:?}"),
    }
    assert_eq!(entries(&dir), vec!["w.safetensors".to_string()]);
    assert!(target.is_dir());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn save_refuses_what_load_would_refuse() {
    let dir = scratch("refuse");
    let path = dir.join("w.safetensors");
    Weights::prior(3).save(&path).unwrap();
    let mut w = random_weights(3, 2, 2, 19);
    w.read_gate.w2[5] = f32::NAN;
    assert_has(&w.save(&path).unwrap_err().to_string(), &["smec.read_gate.2.weight", "NaN", "index 5"]);
    let mut w = random_weights(3, 2, 2, 19);
    w.write_gate.b1.pop();
    assert_has(&w.save(&path).unwrap_err().to_string(), &["smec.write_gate.0.bias"]);
    assert_eq!(entries(&dir), vec!["w.safetensors".to_string()]);
    assert_eq!(Weights::load(&path).unwrap(), Weights::prior(3), "the old file must survive");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn load_missing_file_names_path() {
    let path = scratch("nofile").join("absent.safetensors");
    match Weights::load(&path) {
        Err(e @ Error::Io { .. }) => assert_has(&e.to_string(), &[&path.display().to_string()]),
        other => panic!("expected Error::Io, got {other:?}"),
    }
}

#[test]
fn packed_layout() {
    // Hidden units in vec4 groups: per gate w1 as [input][P], b1 [P], w2 as [tap][P],
    // b2 and three zeros; P = H rounded up to 4.
    let (c, h) = (82, 8);
    let w = Weights::prior(c);
    let inputs = 2 * c + 2;
    let stride = inputs * h + h + 27 * h + 4;
    assert_eq!((w.padded_hidden(), w.gate_stride()), (8, stride));
    let p = w.packed();
    assert_eq!(p.len(), 2 * stride);
    let w2 = inputs * h + h; // start of w2 within a gate
    // The prior's non-zero weights (unit 0): w1 at input 2C+1 (rho), the centre tap, b2.
    assert_eq!((p[(2 * c + 1) * h], p[w2 + 13 * h], p[stride - 4]), (1.0, -4.0, 2.0));
    assert_eq!((p[stride + (2 * c + 1) * h], p[stride + w2 + 13 * h], p[2 * stride - 4]), (1.0, 5.0, -3.0));
    assert_eq!(p.iter().filter(|v| **v != 0.0).count(), 6);

    let w = random_weights(5, 3, 4, 20);
    let c = 5;
    let stride = w.gate_stride();
    assert_eq!((w.padded_hidden(), stride), (4, 12 * 4 + 4 + 27 * 4 + 4));
    let p = w.packed();
    assert_eq!(p.len(), 2 * stride);
    let g = &w.read_gate;
    assert_eq!(p[stride + 7 * 4 + 2], g.w1[2 * 12 + 7]); // unit 2, input 7
    assert_eq!(p[stride + 12 * 4 + 1], g.b1[1]);
    assert_eq!(p[stride + 12 * 4 + 4 + 4 * 4 + 1], g.w2[27 + 4]); // unit 1, tap 4
    assert_eq!(p[stride + 7 * 4 + 3], 0.0, "unit 3 is padding");
    assert_eq!(p[2 * stride - 4], g.b2);
    assert_eq!(p[stride - 4], w.write_gate.b2);
    // The head as decode.wgsl's rgba32float image: texel (ch, q) holds channel ch's
    // weights of labels 4q..4q+3, texel (C, q) their biases, zeros past label K (six
    // labels: the second row half padding).
    let w = random_weights(c, 3, 6, 21);
    let head = w.head.as_ref().unwrap();
    let labels = head.b.len();
    let (width, height) = head.texel_size();
    assert_eq!((width as usize, height as usize), (c + 1, labels.div_ceil(4)));
    let t = head.texels();
    assert_eq!(t.len(), 4 * (c + 1) * labels.div_ceil(4));
    let texel = |ch: usize, q: usize| &t[4 * (q * (c + 1) + ch)..][..4];
    assert_eq!((texel(2, 0)[3], texel(4, 1)[1]), (head.w[3 * c + 2], head.w[5 * c + 4]));
    assert_eq!((texel(c, 0)[3], texel(c, 1)[2]), (head.b[3], 0.0));
    for label in 0..labels.div_ceil(4) * 4 {
        let (q, j) = (label / 4, label % 4);
        for ch in 0..c {
            assert_eq!(texel(ch, q)[j], if label < labels { head.w[label * c + ch] } else { 0.0 }, "label {label}, channel {ch}");
        }
        assert_eq!(texel(c, q)[j], if label < labels { head.b[label] } else { 0.0 });
    }
}

