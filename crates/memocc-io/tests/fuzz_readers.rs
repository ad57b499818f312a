//! The fuzz harness CI runs: every reader of outside data (`memocc_io::fuzzing`, the
//! entry points the cargo-fuzz targets in `fuzz/` run too) gets a bounded number of
//! inputs, mutated deterministically from seeds: a few real files of each kind from
//! ../shared/data and small fixtures written here. No input may panic, and each must be
//! done within a time bound; a refusal must name the input. The inputs that once broke
//! a reader live in `tests/fuzz_regressions/<target>-<what>`.
//!
//! `MEMOCC_FUZZ_INPUTS=n` sets the inputs per target (default: each target's own count,
//! a tenth of it in a debug build).
//! `MEMOCC_FUZZ_CORPUS=DIR` also writes each target's seeds to `DIR/<target>/seed-<i>`:
//! `fuzz/run.sh` seeds `fuzz/corpus/`, where `cargo fuzz run <target>` starts from.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use memocc_core::bank::{Bank, BankConfig, BankLayout};
use memocc_core::train::{Adam, Checkpoint, Net};
use memocc_core::{GridSpec, KeyWeights, Pose, Weights};
use memocc_io::fuzzing::{self, folder_bytes, ORIGIN};
use memocc_io::grid_file::GridFile;

/// Each input must be done within this (a release build on one core).
const TIME_BOUND: Duration = Duration::from_secs(if cfg!(debug_assertions) { 20 } else { 2 });

fn shared_data() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data");
    if dir.exists() {
        return Some(dir);
    }
    if std::env::var("CI").is_ok_and(|v| v == "true" || v == "1") {
        panic!("CI needs the real data at {}", dir.display());
    }
    eprintln!("fuzz seeds: {} is absent, seeding from fixtures only", dir.display());
    None
}

/// Real files from ../shared/data, or none where it is absent.
fn real(files: &[&str]) -> Vec<Vec<u8>> {
    let Some(dir) = shared_data() else { return Vec::new() };
    files.iter().map(|f| std::fs::read(dir.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"))).collect()
}

fn png16(w: u32, h: u32, f: impl Fn(u32, u32) -> u16) -> Vec<u8> {
    encode(image::DynamicImage::ImageLuma16(image::ImageBuffer::from_fn(w, h, |x, y| image::Luma([f(x, y)]))), image::ImageFormat::Png)
}

fn encode(image: image::DynamicImage, format: image::ImageFormat) -> Vec<u8> {
    let mut out = std::io::Cursor::new(Vec::new());
    image.write_to(&mut out, format).unwrap();
    out.into_inner()
}

fn rgb(w: u32, h: u32) -> image::DynamicImage {
    image::DynamicImage::ImageRgb8(image::ImageBuffer::from_fn(w, h, |x, y| image::Rgb([(x * 16) as u8, (y * 20) as u8, 90])))
}

fn npy<T: npyz::AutoSerialize + Copy>(shape: &[u64], data: &[T]) -> Vec<u8> {
    use npyz::WriterBuilder;
    let mut out = Vec::new();
    let mut w = npyz::WriteOptions::new().default_dtype().shape(shape).writer(&mut out).begin_nd().unwrap();
    w.extend(data.iter().copied()).unwrap();
    w.finish().unwrap();
    out
}

fn matrix_text(m: &[[f64; 4]; 4]) -> Vec<u8> {
    m.iter().map(|r| format!("{} {} {} {}\n", r[0], r[1], r[2], r[3])).collect::<String>().into_bytes()
}

const K_16X12: &[u8] = b"14.6 0 7.5\n0 14.6 5.5\n0 0 1\n";

fn weights_with_head_and_key() -> Weights {
    let mut w = Weights::prior(3);
    w.head = Some(memocc_core::Head { w: vec![0.5; 4 * 3], b: vec![0.1; 4] });
    w.key = Some(KeyWeights { w: vec![0.25; 2 * 6], b: vec![0.0; 2] });
    w
}

fn small_bank() -> Bank {
    let config = BankConfig { key_cells: [2, 2, 1], key_dim: 4, token_factor: [4, 4, 4], ..BankConfig::default() };
    let layout = BankLayout::new(GridSpec { min: [0.0; 3], voxel: 0.2, dims: [8, 8, 4] }, 2, &config).unwrap();
    let mut bank = Bank::new(layout.clone(), 4);
    for (i, key) in [[1.0, 0.0, 0.0, 0.0], [0.0, 0.6, 0.8, 0.0]].iter().enumerate() {
        bank.insert(key, vec![0.5 + i as f32; layout.token_len()], &format!("scene{i:04}_00")).unwrap();
    }
    bank
}

/// Folder records by file name.
fn files<'a>(entries: &[(&str, &'a [u8])]) -> Vec<(usize, &'a [u8])> {
    entries.iter().map(|(name, content)| (fuzzing::FOLDER_FILES.iter().position(|f| f == name).unwrap(), *content)).collect()
}

/// Small well-formed frame folders of each layout, as `fuzzing::folder` reads them.
fn folders() -> Vec<Vec<u8>> {
    let depth = png16(16, 12, |x, y| 800 + (x * 10 + y * 5) as u16);
    let color = encode(rgb(16, 12), image::ImageFormat::Jpeg);
    let color_png = encode(rgb(16, 12), image::ImageFormat::Png);
    let pose = matrix_text(&Pose::IDENTITY.0);
    let labels = png16(16, 12, |x, _| (x % 2) as u16);
    let values = npy(&[12, 16, 3], &[0.25f32; 12 * 16 * 3]);
    let traj: Vec<u8> = String::from_utf8(pose.clone()).unwrap().split_whitespace().collect::<Vec<_>>().join(" ").into_bytes();
    let params = br#"{"camera": {"w": 16, "h": 12, "fx": 14.6, "fy": 14.6, "cx": 7.5, "cy": 5.5, "scale": 6553.5}}"#;
    let scannet = files(&[
        ("depth/0.png", &depth),
        ("pose/0.txt", &pose),
        ("color/0.jpg", &color),
        ("intrinsic/intrinsic_depth.txt", K_16X12),
        ("scene0000_00.txt", b"colorWidth = 16\ncolorHeight = 12\naxisAlignment = 1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1\n"),
        ("labels/0.png", &labels),
        ("values/0.npy", &values),
    ]);
    let seven = files(&[
        ("frame-000000.depth.png", &depth),
        ("frame-000000.pose.txt", &pose),
        ("frame-000000.color.png", &color_png),
        ("camera-intrinsics.txt", K_16X12),
        ("gravity-direction.txt", b"0.1 0.9 -0.2\n"),
        ("labels/frame-000000.label.png", &labels),
    ]);
    let replica = files(&[("results/depth000000.png", &depth), ("results/frame000000.jpg", &color), ("traj.txt", &traj), ("cam_params.json", params)]);
    vec![folder_bytes(0, &scannet), folder_bytes(1, &scannet), folder_bytes(2, &scannet), folder_bytes(1, &seven), folder_bytes(0, &replica)]
}

/// Seeds of a target: real files where ../shared/data has them, and fixtures. Every
/// seed is a file memocc reads without complaint.
fn seeds(target: &str) -> Vec<Vec<u8>> {
    let redkitchen = |f: &str| format!("7scenes-redkitchen/{f}");
    let mut s = match target {
        "npy" => vec![
            npy(&[4, 5, 3], &(0..60).map(|i| i as f32 / 60.0).collect::<Vec<_>>()),
            npy(&[3, 4, 5], &[0.5f32; 60]),
            npy(&[3, 4], &[1i64, 2, 3, 4, 0, 0, 0, 1, 39, 39, 15, 80]),
            npy(&[2, 4, 4, 2], &[true, false].repeat(32)),
            npy(&[4, 4, 2], &(0..32).map(|i| i as u8).collect::<Vec<_>>()),
        ],
        "depth_png" => [real(&[&redkitchen("frame-000000.depth.png"), "nvblox-testdata/3dmatch/seq-01/frame-000000.depth.png"]), vec![png16(16, 12, |x, y| (x * 300 + y) as u16)]].concat(),
        "label_png" => vec![
            png16(16, 12, |x, y| ((x + y) % 2) as u16),
            encode(image::DynamicImage::ImageLuma8(image::ImageBuffer::from_fn(32, 24, |x, _| image::Luma([(x % 2) as u8]))), image::ImageFormat::Png),
        ],
        "color_image" => [
            real(&[&redkitchen("frame-000000.color.jpg"), "nvblox-testdata/3dmatch/seq-01/frame-000000.color.png", "nvblox-testdata/replica/office0/results/frame000000.jpg"]),
            vec![encode(rgb(16, 12), image::ImageFormat::Jpeg), encode(rgb(16, 12), image::ImageFormat::Png)],
        ]
        .concat(),
        "pose_text" => [
            real(&[&redkitchen("frame-000000.pose.txt"), "nvblox-testdata/3dmatch/seq-01/frame-000116.pose.txt"]),
            real(&["nvblox-testdata/replica/office0/traj.txt"]).into_iter().map(|t| t.split(|&b| b == b'\n').take(5).collect::<Vec<_>>().join(&b'\n')).collect(),
            vec![matrix_text(&Pose::IDENTITY.0)],
        ]
        .concat(),
        "intrinsics" => [
            real(&[&redkitchen("camera-intrinsics.txt"), &redkitchen("gravity-direction.txt"), "nvblox-testdata/replica/cam_params.json"]),
            vec![
                K_16X12.to_vec(),
                matrix_text(&Pose::IDENTITY.0),
                b"colorWidth = 1296\ncolorHeight = 968\naxisAlignment = 0 -1 0 0 1 0 0 0 0 0 1 0 0 0 0 1\n".to_vec(),
            ],
        ]
        .concat(),
        "trajectory" => vec![
            b"# timestamp tx ty tz qx qy qz qw\n1305031102.175304 1.3405 0.6266 1.6575 0.6574 0.6126 -0.2949 -0.3248\n1305031102.211214 1.3303 0.6256 1.6464 0.6579 0.6161 -0.2932 -0.3189\n1305031102.243211 1.3160 0.6254 1.6302 0.6609 0.6199 -0.2893 -0.3086\n1305031102.275326 1.3139 0.6285 1.6156 0.6612 0.6223 -0.2888 -0.3039\n".to_vec(),
            b"0,0,0,0,0,0,0,1\n1,0.1,0,0,0,0,0.1,1\n2,0.2,0.1,0,0,0.05,0.2,1\n3,0.3,0.1,0.1,0.1,0,0.3,1\n".to_vec(),
        ],
        "grid_json" => {
            let mut file = GridFile::new(&GridSpec::EMBODIEDSCAN, &Pose::IDENTITY, "embodiedscan-80", 7);
            file.generator = Some(serde_json::json!({ "name": "fuzz seed", "seed": 3 }));
            vec![serde_json::to_vec_pretty(&file).unwrap()]
        }
        "label_tsv" => {
            let tsv = real(&["scannet-meta/scannetv2-labels.combined.tsv"]);
            let head: Vec<Vec<u8>> = tsv.iter().map(|t| t.split(|&b| b == b'\n').take(6).collect::<Vec<_>>().join(&b'\n')).collect();
            [tsv, head, vec![b"id\traw_category\tcategory\tnyu40id\tnyu40class\n1\twall\twall\t1\twall\n2\tchair\tchair\t5\tchair\n".to_vec()]].concat()
        }
        "weights" => vec![
            std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/weights/prior-embodiedscan80.safetensors")).unwrap(),
            Weights::prior(3).to_bytes(),
            weights_with_head_and_key().to_bytes(),
        ],
        "checkpoint" => {
            let weights = weights_with_head_and_key();
            let parameters = Net::<f32>::from_weights(&weights).flat().len();
            let mut adam = Adam::new(parameters, 1e-3);
            adam.t = 12;
            let history = vec![serde_json::json!({ "epoch": 1, "loss": 0.5 })];
            let settings = serde_json::json!({ "seeds": [1, 2], "variant": "smec" });
            vec![Checkpoint { weights, adam, epoch: 1, settings, history }.to_bytes()]
        }
        "bank" => vec![small_bank().to_bytes()],
        "folder" => folders(),
        other => panic!("no seeds for {other}"),
    };
    s.retain(|seed| !seed.is_empty());
    s
}

/// xorshift64*: the same inputs on every run.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
    /// A position, half the time in the first 256 bytes, where the headers are.
    fn position(&mut self, len: usize) -> usize {
        if self.next() & 1 == 0 { self.below(len.min(256)) } else { self.below(len) }
    }
}

const TOKENS: &[&[u8]] = &[
    b"-inf", b"nan", b"1e309", b"-0", b"99999999999999999999", b"4294967296", b"\n", b"\t", b",", b" ", b"\"", b"{", b"[", b"]", b"=", b"#",
    b"\xff\xd9", b"\xff\xda", b"IEND", b"IDAT", b"(4294967295, 4294967295, 3)", b"'<f4'", b"\"shape\":[4294967295,4294967295]", b"\xff\xff\xff\xff",
];

/// One to four mutations of `seed`: bit flips, byte sets, insertions (random bytes or
/// tokens that parsers care about), deletions, truncations, duplications, splices with
/// `other`, and large integers written over a header field.
fn mutate(seed: &[u8], other: &[u8], rng: &mut Rng) -> Vec<u8> {
    let mut d = seed.to_vec();
    for _ in 0..1 + rng.below(4) {
        let len = d.len().max(1);
        match rng.below(9) {
            0 if !d.is_empty() => {
                let at = rng.position(len);
                d[at] ^= 1 << rng.below(8);
            }
            1 if !d.is_empty() => {
                let at = rng.position(len);
                d[at] = [0, 0xFF, 0x7F, 0x80, b'0', b'9', b'-', b'.'][rng.below(8)];
            }
            2 => {
                let at = rng.position(len).min(d.len());
                let bytes: Vec<u8> = if rng.below(2) == 0 { TOKENS[rng.below(TOKENS.len())].to_vec() } else { (0..1 + rng.below(16)).map(|_| rng.next() as u8).collect() };
                d.splice(at..at, bytes);
            }
            3 if !d.is_empty() => {
                let at = rng.position(len).min(d.len() - 1);
                let n = 1 + rng.below((d.len() - at).min(64));
                d.drain(at..at + n);
            }
            4 => d.truncate(rng.below(len)),
            5 if !d.is_empty() => {
                let at = rng.below(len);
                let chunk = d[at..(at + 1 + rng.below(64)).min(d.len())].to_vec();
                let to = rng.position(len).min(d.len());
                d.splice(to..to, chunk);
            }
            6 if !other.is_empty() => {
                let (cut, from) = (rng.below(len).min(d.len()), rng.below(other.len()));
                d.truncate(cut);
                d.extend_from_slice(&other[from..]);
            }
            7 if d.len() >= 8 => {
                let at = rng.position(len - 7);
                let v: u64 = [0, 1, u32::MAX as u64, u64::MAX, 1 << 31, 1 << 40, 0x7FFF_FFFF_FFFF_FFFF][rng.below(7)];
                let width = [2, 4, 8][rng.below(3)];
                d[at..at + width].copy_from_slice(&v.to_le_bytes()[..width]);
            }
            _ => d.truncate(d.len() * (1 + rng.below(3)) / 4),
        }
    }
    d
}

/// Mutations that keep a format's framing, so that they reach past it: a safetensors
/// or `.npy` file's header or data (its length field rewritten to fit), a PNG (its
/// chunk CRCs recomputed), one file of a generated folder. A quarter of the inputs are
/// mutated raw, framing and all.
fn mutate_framed(target: &str, seed: &[u8], other: &[u8], rng: &mut Rng) -> Vec<u8> {
    if rng.below(4) == 0 {
        return mutate(seed, other, rng);
    }
    if target == "folder" {
        let ((options, mut files), (_, others)) = (fuzzing::folder_records(seed), fuzzing::folder_records(other));
        if files.is_empty() {
            return mutate(seed, other, rng);
        }
        let i = rng.below(files.len());
        let other_content = others.get(rng.below(others.len())).map_or(&[][..], |f| f.1);
        let mut content = mutate_framed(fuzzing::FOLDER_FILES[files[i].0], files[i].1, other_content, rng);
        content.truncate(u16::MAX as usize);
        files[i].1 = &content;
        return folder_bytes(options, &files);
    }
    let split = |d: &[u8]| -> Option<usize> {
        if d.starts_with(b"\x93NUMPY\x01\x00") && d.len() >= 10 {
            Some(10 + u16::from_le_bytes([d[8], d[9]]) as usize).filter(|&end| end <= d.len())
        } else if ["weights", "checkpoint", "bank"].contains(&target) && d.len() >= 8 {
            usize::try_from(u64::from_le_bytes(d[..8].try_into().unwrap())).ok().and_then(|n| n.checked_add(8)).filter(|&end| end <= d.len())
        } else {
            None
        }
    };
    if let Some(end) = split(seed) {
        let start = if seed[0] == 0x93 { 10 } else { 8 };
        let other_end = split(other).unwrap_or(other.len());
        let (mut header, mut data) = (seed[start..end].to_vec(), seed[end..].to_vec());
        if rng.below(2) == 0 {
            header = mutate(&header, &other[start.min(other_end)..other_end], rng);
        } else {
            data = mutate(&data, &other[other_end..], rng);
        }
        let mut out = seed[..start - if start == 10 { 2 } else { 8 }].to_vec();
        if start == 10 {
            out.extend_from_slice(&(header.len().min(u16::MAX as usize) as u16).to_le_bytes());
        } else {
            out.extend_from_slice(&(header.len() as u64).to_le_bytes());
        }
        return [out, header, data].concat();
    }
    let mut out = mutate(seed, other, rng);
    if seed.starts_with(b"\x89PNG") {
        fix_png_crcs(&mut out);
    }
    out
}

/// Recompute the CRC of every whole chunk, so that a mutation reaches the decoder.
fn fix_png_crcs(png: &mut [u8]) {
    let mut at = 8;
    while at + 12 <= png.len() {
        let len = u32::from_be_bytes(png[at..at + 4].try_into().unwrap()) as usize;
        let Some(end) = (at + 8).checked_add(len).filter(|&e| e + 4 <= png.len()) else { break };
        let crc = crc32(&png[at + 4..end]);
        png[end..end + 4].copy_from_slice(&crc.to_be_bytes());
        at = end + 4;
    }
}

fn crc32(bytes: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &b in bytes {
        crc ^= b as u32;
        for _ in 0..8 {
            crc = if crc & 1 != 0 { (crc >> 1) ^ 0xEDB8_8320 } else { crc >> 1 };
        }
    }
    !crc
}

/// Runs one input; on a panic, a refusal that does not name the input or a time past
/// the bound, says what happened, where the input is saved and how it begins.
fn check(target: &str, input: &[u8], what: &str) -> Result<Duration, String> {
    let run = fuzzing::target(target);
    let start = Instant::now();
    let outcome = catch_unwind(AssertUnwindSafe(|| run(input)));
    let took = start.elapsed();
    let problem = match &outcome {
        Err(panic) => {
            let message = panic.downcast_ref::<String>().map(String::as_str).or(panic.downcast_ref::<&str>().copied()).unwrap_or("?");
            Some(format!("panicked: {}", message.chars().take(300).collect::<String>()))
        }
        Ok(Err(e)) if !e.contains(ORIGIN) => Some(format!("refused without naming the input: {e}")),
        _ if took > TIME_BOUND => Some(format!("took {took:?}, more than {TIME_BOUND:?}")),
        _ => None,
    };
    let Some(problem) = problem else { return Ok(took) };
    let dir = std::env::temp_dir().join("memocc-fuzz-failures");
    std::fs::create_dir_all(&dir).unwrap();
    let saved = dir.join(format!("{target}-{what}"));
    std::fs::write(&saved, input).unwrap();
    let head: String = input.iter().take(48).map(|b| format!("{b:02x}")).collect();
    Err(format!("{target} {what} ({} bytes, saved as {}, begins {head}): {problem}", input.len(), saved.display()))
}

/// Each seed (which must be accepted), then `count` mutants of them.
fn fuzz(target: &str, count: usize) {
    // A debug build decodes images about twenty times slower: a tenth of the inputs.
    let count = if cfg!(debug_assertions) { count / 10 } else { count };
    let count = std::env::var("MEMOCC_FUZZ_INPUTS").ok().and_then(|n| n.parse().ok()).unwrap_or(count);
    let seeds = seeds(target);
    if let Some(corpus) = std::env::var_os("MEMOCC_FUZZ_CORPUS") {
        let dir = Path::new(&corpus).join(target);
        std::fs::create_dir_all(&dir).unwrap();
        for (i, seed) in seeds.iter().enumerate() {
            std::fs::write(dir.join(format!("seed-{i}")), seed).unwrap();
        }
    }
    let started = Instant::now();
    let mut failures = Vec::new();
    for (i, seed) in seeds.iter().enumerate() {
        assert_eq!(fuzzing::target(target)(seed), Ok(()), "{target}: seed {i} is refused");
    }
    // Seeded by the name (FNV-1a): each target its own sequence, the same on every run.
    let mut rng = Rng(target.bytes().fold(0xCBF2_9CE4_8422_2325, |h, b| (h ^ b as u64).wrapping_mul(0x100_0000_01B3)));
    let mut slowest = (Duration::ZERO, 0);
    for n in 0..count {
        let (seed, other) = (&seeds[n % seeds.len()], &seeds[rng.below(seeds.len())]);
        let input = mutate_framed(target, seed, other, &mut rng);
        match check(target, &input, &format!("input-{n}")) {
            Ok(took) => slowest = slowest.max((took, n)),
            Err(failure) => failures.push(failure),
        }
    }
    let (took, n) = slowest;
    eprintln!("fuzz {target}: {} seeds, {count} inputs in {:.1?}, slowest {took:.1?} (input {n}), {} failures", seeds.len(), started.elapsed(), failures.len());
    assert!(failures.is_empty(), "{} of {count} inputs failed:\n{}", failures.len(), failures.join("\n"));
}

#[test]
fn fuzz_npy() {
    fuzz("npy", 40000);
}

#[test]
fn fuzz_depth_png() {
    fuzz("depth_png", 8000);
}

#[test]
fn fuzz_label_png() {
    fuzz("label_png", 40000);
}

#[test]
fn fuzz_color_image() {
    fuzz("color_image", 5000);
}

#[test]
fn fuzz_pose_text() {
    fuzz("pose_text", 40000);
}

#[test]
fn fuzz_intrinsics() {
    fuzz("intrinsics", 40000);
}

#[test]
fn fuzz_trajectory() {
    fuzz("trajectory", 40000);
}

#[test]
fn fuzz_grid_json() {
    fuzz("grid_json", 40000);
}

#[test]
fn fuzz_label_tsv() {
    fuzz("label_tsv", 10000);
}

#[test]
fn fuzz_weights() {
    fuzz("weights", 30000);
}

#[test]
fn fuzz_checkpoint() {
    fuzz("checkpoint", 30000);
}

#[test]
fn fuzz_bank() {
    fuzz("bank", 30000);
}

#[test]
fn fuzz_folder() {
    fuzz("folder", 5000);
}

/// Headers that claim more than the file holds are refused from the header, before a
/// decoder allocates for the claim (so quickly, whatever the claim).
#[test]
fn huge_claims_are_refused_before_allocating() {
    let npy_claiming = |shape: &str| {
        let header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape}, }}\n");
        [&b"\x93NUMPY\x01\x00"[..], &(header.len() as u16).to_le_bytes(), header.as_bytes(), &[0; 12]].concat()
    };
    let mut png_huge = png16(16, 12, |_, _| 1000);
    png_huge[16..24].copy_from_slice(&[&100_000u32.to_be_bytes()[..], &100_000u32.to_be_bytes()].concat());
    fix_png_crcs(&mut png_huge);
    let mut jpeg_huge = encode(rgb(16, 12), image::ImageFormat::Jpeg);
    let sof = jpeg_huge.windows(2).position(|w| w == [0xFF, 0xC0]).unwrap();
    jpeg_huge[sof + 5..sof + 9].copy_from_slice(&[0xFF, 0xF0, 0xFF, 0xF0]);
    let st = |tensor: &str| {
        let json = format!(r#"{{"smec.write_gate.0.weight":{{"dtype":"F32","shape":{tensor},"data_offsets":[0,16]}}}}"#);
        [&(json.len() as u64).to_le_bytes()[..], json.as_bytes(), &[0; 16]].concat()
    };
    for (target, input, needle) in [
        ("npy", npy_claiming("(1000000, 1000000)"), "needs 4000000000000 bytes of data, the file holds 12"),
        ("npy", npy_claiming("(4294967296, 4294967296, 3)"), "product fits in 64 bits"),
        ("depth_png", png_huge.clone(), "limit"),
        ("label_png", png_huge, "limit"),
        ("color_image", jpeg_huge, "limit"),
        ("weights", st("[1099511627776]"), "safetensors"),
        ("weights", st("[4294967296, 4294967296, 4294967296]"), "safetensors"),
    ] {
        let start = Instant::now();
        let e = fuzzing::target(target)(&input).expect_err(target);
        assert!(e.contains(needle) && e.contains(ORIGIN), "{target}: {e}");
        assert!(start.elapsed() < Duration::from_millis(200), "{target} took {:?}", start.elapsed());
    }
}

/// Every input that once broke a reader, named `<target>-<what>`.
#[test]
fn fuzz_regressions_stay_fixed() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fuzz_regressions");
    let mut failures = Vec::new();
    let mut entries: Vec<PathBuf> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).collect();
    entries.sort();
    for path in &entries {
        let name = path.file_name().unwrap().to_str().unwrap();
        let target = fuzzing::TARGETS.iter().map(|t| t.0).filter(|t| name.starts_with(&format!("{t}-"))).max_by_key(|t| t.len());
        let target = target.unwrap_or_else(|| panic!("{name}: not named after a target"));
        if let Err(failure) = check(target, &std::fs::read(path).unwrap(), name) {
            failures.push(failure);
        }
    }
    assert!(!entries.is_empty());
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
