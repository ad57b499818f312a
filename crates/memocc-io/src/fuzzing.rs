//! One entry point per reader of outside data, taking the file's bytes, for the fuzz
//! harness (`tests/fuzz_readers.rs`) and the cargo-fuzz targets (`fuzz/`), which run the
//! same functions. Each decodes the way memocc's readers do and then uses the result as
//! the pipeline would; it returns the reader's refusal, which must name [`ORIGIN`]
//! (`folder` names its files in the folder so). A panic, a hang or a huge allocation
//! is a bug.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use memocc_core::bank::{Bank, BankConfig, BankLayout};
use memocc_core::train::Checkpoint;
use memocc_core::{GridSpec, Intrinsics, Pose, Weights};

use crate::grid_file::GridFile;
use crate::label_map::{LabelMap, LabelSpace};
use crate::source::{FrameFolder, FrameSource, PixelValues, SourceOptions};
use crate::{image_files, layouts, npy, source, trajectory_files};

/// The name every entry point gives its input: errors must carry it.
pub const ORIGIN: &str = "fuzz-input";

pub type Outcome = Result<(), String>;
pub type Target = fn(&[u8]) -> Outcome;

/// Every target, by the name `cargo fuzz run` and the harness use.
pub const TARGETS: &[(&str, Target)] = &[
    ("npy", npy),
    ("depth_png", depth_png),
    ("label_png", label_png),
    ("color_image", color_image),
    ("pose_text", pose_text),
    ("intrinsics", intrinsics),
    ("trajectory", trajectory),
    ("grid_json", grid_json),
    ("label_tsv", label_tsv),
    ("weights", weights),
    ("checkpoint", checkpoint),
    ("bank", bank),
    ("folder", folder),
];

/// The entry point called `name`.
pub fn target(name: &str) -> Target {
    TARGETS.iter().find(|(n, _)| *n == name).unwrap_or_else(|| panic!("no fuzz target {name}")).1
}

/// What a cargo-fuzz target does with an input: run `name`, and panic (a finding) if
/// it refuses the input without naming it.
pub fn run(name: &str, data: &[u8]) {
    if let Err(e) = target(name)(data) {
        assert!(e.contains(ORIGIN), "{name}: a refusal that does not name the input: {e}");
    }
}

fn origin() -> &'static Path {
    Path::new(ORIGIN)
}

/// Text files are read with `read_to_string`, which refuses invalid UTF-8 up front;
/// the parsers see the lossy text so that mutations reach them.
fn text(data: &[u8]) -> String {
    String::from_utf8_lossy(data).into_owned()
}

/// Several readers of the same bytes: accepted when one of them accepts, else the
/// first refusal. Every refusal must name the input, the ones set aside too.
fn any_accepts(outcomes: impl IntoIterator<Item = Outcome>) -> Outcome {
    let mut first = None;
    for outcome in outcomes {
        match outcome {
            Ok(()) => return Ok(()),
            Err(e) => {
                assert!(e.contains(ORIGIN), "a refusal that does not name the input: {e}");
                first = first.or(Some(e));
            }
        }
    }
    first.map_or(Ok(()), Err)
}

fn refused<T>(r: Result<T, impl std::fmt::Display>) -> Result<T, String> {
    r.map_err(|e| e.to_string())
}

/// Every element type memocc reads `.npy` files as: labels (u8), occupancy rows (i64,
/// then the dense truth), masks (bool), per-pixel probabilities or features (f32).
pub fn npy(data: &[u8]) -> Outcome {
    let rows = refused(npy::parse_npy::<i64>(data, origin())).and_then(|(shape, rows)| {
        if shape.len() != 2 || shape[1] != 4 {
            return Ok(());
        }
        let rows: Vec<[i64; 4]> = rows.chunks_exact(4).map(|r| [r[0], r[1], r[2], r[3]]).collect();
        // As `ground_truth` reads them, naming the file.
        memocc_core::metrics::dense_ground_truth(GridSpec::EMBODIEDSCAN.dims, &rows, None).map(drop).map_err(|e| format!("{ORIGIN}: {e}"))
    });
    let values = refused(source::parse_pixel_values(data, origin())).and_then(|(w, h, d, values)| {
        let half = if w % 2 == 0 && h % 2 == 0 { (w / 2, h / 2) } else { (w, h) };
        refused(source::resample_nearest(origin(), &values, d, (w, h), half)).map(drop)
    });
    any_accepts([
        refused(npy::parse_npy::<u8>(data, origin())).map(drop),
        refused(npy::parse_npy::<bool>(data, origin())).map(drop),
        rows,
        values,
    ])
}

pub fn depth_png(data: &[u8]) -> Outcome {
    refused(image_files::decode_depth_png(data, origin(), 1000.0)).map(drop)
}

/// A label image, resampled to a depth image's size and mapped through a table.
pub fn label_png(data: &[u8]) -> Outcome {
    let (w, h, ids) = refused(image_files::decode_label_png(data, origin()))?;
    let mut ids = refused(source::resample_nearest(origin(), &ids, 1, (w, h), (64, 48)))?;
    let map = LabelMap::parse("id\traw_category\tcategory\tnyu40id\tnyu40class\n1\twall\twall\t1\twall\n", LabelSpace::Nyu40, ORIGIN).expect("fixed table");
    refused(map.apply(&mut ids, origin()))
}

/// A colour image (JPEG or PNG) and the fit of intrinsics to it: those of a 640x480
/// image, given for that size, and those of its own size, given for none.
pub fn color_image(data: &[u8]) -> Outcome {
    let k = Intrinsics { fx: 585.0, fy: 585.0, cx: 319.5, cy: 239.5 };
    let mut color = refused(image_files::decode_color(data, origin(), k, Pose::IDENTITY))?;
    let sized = refused(image_files::fit_color_intrinsics(origin(), &mut color.clone(), Some((640, 480))));
    color.intrinsics = Intrinsics { cx: (color.width as f32 - 1.0) / 2.0, cy: (color.height as f32 - 1.0) / 2.0, ..k };
    any_accepts([sized, refused(image_files::fit_color_intrinsics(origin(), &mut color, None))])
}

/// A pose file (4x4), and the text as a trajectory of 16 numbers per line.
pub fn pose_text(data: &[u8]) -> Outcome {
    let text = text(data);
    any_accepts([
        refused(source::parse_pose(&text, origin())).map(drop),
        refused(source::parse_trajectory_line(&text, 0, origin())).map(drop),
        refused(source::parse_trajectory_line(&text, 3, origin())).map(drop),
    ])
}

/// The text files a folder layout reads besides poses: K matrices, extrinsics, the
/// ScanNet header (`scene*.txt`), `gravity-direction.txt`, `cam_params.json`.
pub fn intrinsics(data: &[u8]) -> Outcome {
    let text = text(data);
    any_accepts([
        refused(layouts::parse_k(&text, origin())).map(drop),
        refused(layouts::parse_extrinsic(&text, origin())).map(drop),
        refused(layouts::parse_color_size(&text, origin())).map(drop),
        refused(layouts::parse_axis_alignment(&text, origin())).map(drop),
        refused(layouts::parse_gravity(&text, origin())).map(drop),
        refused(layouts::parse_cam_params(&text, origin())).map(drop),
    ])
}

/// A TUM trajectory, associated with itself and scored against itself reversed (what
/// `memocc eval-traj` does with two files).
pub fn trajectory(data: &[u8]) -> Outcome {
    let poses = refused(trajectory_files::parse_tum(&text(data), origin()))?;
    let pairs = trajectory_files::associate(&poses, &poses, 0.02);
    let est: Vec<Pose> = pairs.iter().map(|p| p.0).filter(|p| p.is_finite()).collect();
    if est.len() >= 3 {
        let gt: Vec<Pose> = est.iter().rev().copied().collect();
        let _ = memocc_core::trajectory_errors(&est, &gt, 1);
    }
    Ok(())
}

/// `grid.json`; what it accepts it must write back unchanged.
pub fn grid_json(data: &[u8]) -> Outcome {
    let file = refused(GridFile::parse(&text(data), origin()))?;
    let voxels: u128 = file.dims.iter().map(|&d| d as u128).product();
    assert!(voxels <= GridSpec::MAX_DENSE_VOXELS as u128, "accepted a grid of {voxels} voxels");
    file.grid().validate().expect("a grid file's grid is valid");
    let again = serde_json::to_string(&file).expect("a grid file serializes");
    assert_eq!(GridFile::parse(&again, origin()).expect("a grid file it read parses again"), file);
    let _ = file.mapper_config(4, Weights::prior(6));
    Ok(())
}

/// ScanNet's label table, in both label spaces, applied to a few ids.
pub fn label_tsv(data: &[u8]) -> Outcome {
    let text = text(data);
    any_accepts([LabelSpace::Nyu40, LabelSpace::EmbodiedScan].map(|space| {
        let map = refused(LabelMap::parse(&text, space, ORIGIN))?;
        let _ = map.apply(&mut [0, 1, 2, 3, 40, 1000, u16::MAX], origin());
        Ok(())
    }))
}

/// A weights file; what it accepts it must save and load back unchanged.
pub fn weights(data: &[u8]) -> Outcome {
    let w = refused(Weights::from_bytes(data, ORIGIN))?;
    assert_eq!(Weights::from_bytes(&w.to_bytes(), ORIGIN).expect("saved weights load"), w);
    let _ = (w.packed(), w.check_fits(w.channels, w.head.as_ref().map_or(1, |h| h.b.len())));
    Ok(())
}

/// A training checkpoint (its weights file inside); what it accepts it must save and
/// load back unchanged.
pub fn checkpoint(data: &[u8]) -> Outcome {
    let c = refused(Checkpoint::from_bytes(data, ORIGIN))?;
    assert_eq!(Checkpoint::from_bytes(&c.to_bytes(), ORIGIN).expect("a saved checkpoint loads"), c);
    Ok(())
}

/// A bank file: every token decoded, a search, and a save that loads back.
pub fn bank(data: &[u8]) -> Outcome {
    let b = refused(Bank::from_bytes(data.to_vec(), ORIGIN))?;
    for i in 0..b.len() {
        refused(b.token(i))?;
    }
    if !b.is_empty() {
        let _ = b.nearest(b.key(0));
    }
    // A layout the file gives must be one memocc could have made.
    let l = b.layout();
    let config = BankConfig { key_cells: l.key_cells, key_dim: l.key_dim, key_source: l.key_source, token_factor: l.token_factor, ..BankConfig::default() };
    assert_eq!(BankLayout::new(l.grid, l.channels, &config).map_err(|e| e.to_string()).as_ref(), Ok(l));
    let again = Bank::from_bytes(b.to_bytes(), ORIGIN).expect("a saved bank loads");
    assert_eq!((again.len(), again.capacity(), again.layout()), (b.len(), b.capacity(), b.layout()));
    Ok(())
}

/// The files a generated frame folder may hold: ScanNet, 7-Scenes / 3DMatch and
/// Replica layouts, with label images and per-pixel `.npy` files.
pub const FOLDER_FILES: &[&str] = &[
    "depth/0.png",
    "depth/1.png",
    "pose/0.txt",
    "pose/1.txt",
    "color/0.jpg",
    "intrinsic/intrinsic_depth.txt",
    "intrinsic/intrinsic_color.txt",
    "intrinsic/extrinsic_color.txt",
    "intrinsic/extrinsic_depth.txt",
    "scene0000_00.txt",
    "labels/0.png",
    "frame-000000.depth.png",
    "frame-000000.pose.txt",
    "frame-000000.color.jpg",
    "frame-000000.color.png",
    "camera-intrinsics.txt",
    "gravity-direction.txt",
    "seq-01/frame-000000.depth.png",
    "seq-01/frame-000000.pose.txt",
    "labels/frame-000000.label.png",
    "results/depth000000.png",
    "results/frame000000.jpg",
    "traj.txt",
    "cam_params.json",
    "values/0.npy",
    "values/frame-000000.npy",
    "values/000000.npy",
];

/// A folder as `folder` reads it from bytes: a byte of options (bit 0: a `labels/`
/// folder, bit 1: a `values/` folder of probabilities, bit 2: of features), then
/// records of a file index into [`FOLDER_FILES`] (one byte, modulo its length), a
/// content length (u16, little-endian, cut to what is left) and the content.
pub fn folder_bytes(options: u8, files: &[(usize, &[u8])]) -> Vec<u8> {
    let mut out = vec![options];
    for (index, content) in files {
        let len = u16::try_from(content.len()).expect("a folder file under 64 KiB");
        out.push(*index as u8);
        out.extend_from_slice(&len.to_le_bytes());
        out.extend_from_slice(content);
    }
    out
}

/// The options byte and the (file index, content) records of [`folder_bytes`].
pub fn folder_records(data: &[u8]) -> (u8, Vec<(usize, &[u8])>) {
    let Some((&options, mut rest)) = data.split_first() else { return (0, Vec::new()) };
    let mut files = Vec::new();
    while let [index, a, b, tail @ ..] = rest {
        let len = (u16::from_le_bytes([*a, *b]) as usize).min(tail.len());
        files.push((*index as usize % FOLDER_FILES.len(), &tail[..len]));
        rest = &tail[len..];
    }
    (options, files)
}

/// A frame folder written from `data` (see [`folder_bytes`]), opened with its layout
/// detected, and its first frames decoded.
pub fn folder(data: &[u8]) -> Outcome {
    static RUNS: AtomicUsize = AtomicUsize::new(0);
    let dir: PathBuf = std::env::temp_dir().join(format!("memocc-fuzz-folder-{}-{}", std::process::id(), RUNS.fetch_add(1, Ordering::Relaxed)));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp folder");
    let (options, files) = folder_records(data);
    for (index, content) in files {
        let path = dir.join(FOLDER_FILES[index]);
        std::fs::create_dir_all(path.parent().expect("in the folder")).expect("temp folder");
        std::fs::write(path, content).expect("temp file");
    }
    let mut opts = SourceOptions::default();
    if options & 1 != 0 {
        opts.labels = Some("labels".into());
    }
    if options & 6 != 0 {
        opts.values = Some(("values".into(), if options & 2 != 0 { PixelValues::Probs } else { PixelValues::Features }));
    }
    // Refusals name a file in the folder: the folder is the input.
    let named = |e: crate::Error| e.to_string().replace(&*dir.to_string_lossy(), ORIGIN);
    let outcome = FrameFolder::open(&dir, &opts).map_err(named).and_then(|f| any_accepts((0..f.len().min(3)).map(|i| f.load(i).map(drop).map_err(named))));
    let _ = std::fs::remove_dir_all(&dir);
    outcome
}
