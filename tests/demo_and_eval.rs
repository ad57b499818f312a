//! The first-user path end to end on synthetic scenes: `demo`, `synth` + `run` (the
//! scene's grid by default), `eval` (grid check, continuous metrics, plot) and
//! `compare`.

mod support;

use std::path::{Path, PathBuf};
use std::process::Command;

fn memocc(args: &[&str]) -> std::process::Output {
    let o = Command::new(env!("CARGO_BIN_EXE_memocc")).args(args).env("XDG_RUNTIME_DIR", std::env::temp_dir()).output().unwrap();
    o
}

fn ok(args: &[&str]) -> String {
    let o = memocc(args);
    assert!(o.status.success(), "memocc {args:?} failed:\n{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("memocc-e2e-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

/// The CPU backend keeps these fast; the GPU engine is checked against it elsewhere.
const CPU: [&str; 2] = ["--backend", "cpu"];

#[test]
fn demo_writes_both_scores_and_the_pictures() {
    let out = temp("demo");
    let stdout = ok(&["demo", "--out", out.to_str().unwrap(), "--frames", "12", "--cpu"]);
    assert!(stdout.contains("smec") && stdout.contains("mean") && stdout.contains("mIoU"), "{stdout}");
    let summary = json(&out.join("summary.json"));
    for fusion in ["smec", "mean"] {
        let miou = summary["fusion"][fusion]["miou"].as_f64().unwrap();
        assert!(miou > 0.05 && miou <= 1.0, "{fusion} mIoU {miou}");
    }
    for f in ["occupancy.npy", "semantic.npy", "confidence.npy", "map.ply", "topdown.png", "slices.png", "topdown-truth.png", "render.png", "grid.json", "scene/gt/grid.json"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn run_uses_the_scene_grid_and_eval_scores_it_continuously() {
    let dir = temp("run-eval");
    let scene = dir.join("scene");
    ok(&["synth", "--seed", "3", "--frames", "10", "--out", scene.to_str().unwrap(), "--seg-noise", "0.2"]);
    let out = dir.join("run");
    let mut args = vec!["run", scene.to_str().unwrap(), "--out", out.to_str().unwrap(), "--labels", "label-pred", "--record-steps"];
    args.extend(CPU);
    ok(&args);
    let summary = json(&out.join("summary.json"));
    let grid = json(&scene.join("gt/grid.json"));
    assert_eq!(summary["grid"]["dims"], grid["dims"], "run must default to the scene's grid");
    let run_miou = summary["metrics"]["miou"].as_f64().unwrap();
    assert_eq!(summary["geometry"], "tsdf");
    // mesh.ply: the TSDF's mesh, its vertices in the class colours of their voxels.
    let ply = std::fs::read(out.join("mesh.ply")).unwrap();
    let end = ply.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
    let header = std::str::from_utf8(&ply[..end]).unwrap();
    let vertices: usize = header.lines().find_map(|l| l.strip_prefix("element vertex ")).unwrap().parse().unwrap();
    let colours: Vec<[u8; 3]> = ply[end..end + 27 * vertices].chunks_exact(27).map(|v| [v[24], v[25], v[26]]).collect();
    for class in [1, 2] {
        let n = colours.iter().filter(|&&c| c == memocc_core::class_colour(class)).count();
        assert!(n * 20 > vertices, "only {n} of {vertices} vertices in the colour of class {class}");
    }

    // render.png: the labelled voxels in perspective, mostly in the map's class colours.
    let picture = image::open(out.join("render.png")).unwrap().to_rgb8();
    assert!(picture.width() >= 960 && picture.height() >= 720, "{}x{}", picture.width(), picture.height());
    let drawn = picture.pixels().filter(|p| p.0 != [255, 255, 255]).count();
    assert!(drawn > 50_000, "only {drawn} pixels drawn");
    let in_class = |class| picture.pixels().filter(|p| p.0 == memocc_core::class_colour(class)).count();
    assert!(in_class(1) > 1000 && in_class(2) > 1000, "floor {} and wall {} pixels at full brightness", in_class(1), in_class(2));
    assert_render_cli(&out, &dir);

    let plot = dir.join("steps.png");
    let stdout = ok(&["eval", out.to_str().unwrap(), scene.to_str().unwrap(), "--plot", plot.to_str().unwrap()]);
    assert!(stdout.contains("mean (macro)") && stdout.contains("error propagation rate"), "{stdout}");
    let eval = json(&out.join("eval.json"));
    assert!((eval["miou"].as_f64().unwrap() - run_miou).abs() < 1e-12, "eval and run disagree");
    let steps = eval["continuous"][0]["miou_per_step"].as_array().unwrap();
    assert_eq!(steps.len(), 10);
    assert!((steps.last().unwrap().as_f64().unwrap() - run_miou).abs() < 1e-12, "the last step is the final map");
    assert!(image::open(&plot).unwrap().width() > 100);

    // A prediction on another grid is refused.
    let other = dir.join("other");
    let mut args = vec!["run", scene.to_str().unwrap(), "--out", other.to_str().unwrap(), "--labels", "label-pred", "--grid=-3.2,-3.2,-0.78,0.32,20,20,8"];
    args.extend(CPU);
    ok(&args);
    let o = memocc(&["eval", other.to_str().unwrap(), scene.to_str().unwrap()]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("grid"), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `memocc render` redraws a run: voxels from a given eye, the mesh, and refuses bad
/// settings and folders with the problem named.
fn assert_render_cli(run: &Path, dir: &Path) {
    let (r, v) = (run.to_str().unwrap(), dir.join("view.png"));
    let stdout = ok(&["render", r, "--out", v.to_str().unwrap(), "--size", "320x200", "--view", "3,-4,5,0,0,0.5", "--clip-z", "1.0"]);
    assert!(stdout.contains("320x200"), "{stdout}");
    let view = image::open(&v).unwrap().to_rgb8();
    assert!(view.height() >= 200 && view.pixels().filter(|p| p.0 != [255, 255, 255]).count() > 5000);
    let m = dir.join("mesh.png");
    ok(&["render", r, "--out", m.to_str().unwrap(), "--mode", "mesh", "--size", "320x200"]);
    let mesh = image::open(&m).unwrap().to_rgb8();
    assert!(mesh.pixels().filter(|p| p.0 != [255, 255, 255]).count() > 5000, "the mesh draws");
    for (args, says) in [
        (vec!["--size", "3x3"], "--size 3x3"),
        (vec!["--view", "1,2,3"], "EX,EY,EZ,TX,TY,TZ"),
        (vec!["--mode", "points"], "expected voxels or mesh"),
    ] {
        let mut all = vec!["render", r, "--out", m.to_str().unwrap()];
        all.extend(args);
        let o = memocc(&all);
        assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains(says), "{all:?}: {}", String::from_utf8_lossy(&o.stderr));
    }
    let o = memocc(&["render", dir.to_str().unwrap(), "--out", m.to_str().unwrap()]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("grid.json"), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn compare_prints_one_table_per_input() {
    let dir = temp("compare");
    for seed in [5, 6] {
        ok(&["synth", "--seed", &seed.to_string(), "--frames", "6", "--out", dir.join(format!("s{seed}")).to_str().unwrap()]);
    }
    std::fs::write(dir.join("scenes.txt"), "s5\ns6\n").unwrap();
    let out = dir.join("table");
    let (list, single) = (dir.join("scenes.txt"), dir.join("s5"));
    let mut args = vec!["compare", list.to_str().unwrap(), single.to_str().unwrap(), "--fusion", "smec,mean,window:3,vote,logodds", "--out", out.to_str().unwrap()];
    args.extend(CPU);
    let stdout = ok(&args);
    assert_eq!(stdout.matches("geom IoU").count(), 2, "{stdout}");
    let tables = json(&out.with_extension("json"));
    assert_eq!(tables["tables"].as_array().unwrap().len(), 2);
    assert_eq!(tables["tables"][0]["scenes"].as_array().unwrap().len(), 2);
    for row in tables["tables"][0]["rows"].as_array().unwrap() {
        for key in ["miou", "geometric_iou", "error_propagation_rate", "flicker", "ms_per_frame"] {
            assert!(row[key].as_f64().is_some_and(f64::is_finite), "{key} in {row}");
        }
    }
    let md = std::fs::read_to_string(out.with_extension("md")).unwrap();
    assert!(md.contains("| smec |") && md.contains("| logodds |"), "{md}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The TSDF geometry against the old hits rule on one synthetic room with the true
/// labels: one table, a row per (geometry, mode), surfaces no longer two voxels thick.
#[test]
fn compare_puts_both_geometries_in_one_table_and_the_tsdf_wins() {
    let dir = temp("compare-geometry");
    let scene = dir.join("s9");
    ok(&["synth", "--seed", "9", "--frames", "30", "--out", scene.to_str().unwrap()]);
    let out = dir.join("table");
    let mut args = vec!["compare", scene.to_str().unwrap(), "--geometry", "tsdf,hits", "--fusion", "smec,mean", "--labels", "label-filt", "--out", out.to_str().unwrap()];
    args.extend(CPU);
    let stdout = ok(&args);
    assert!(stdout.contains("geometry"), "{stdout}");
    let tables = json(&out.with_extension("json"));
    let rows = tables["tables"][0]["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 4);
    let iou = |geometry: &str, fusion: &str| {
        let row = rows.iter().find(|r| r["geometry"] == geometry && r["fusion"] == fusion).unwrap();
        (row["geometric_iou"].as_f64().unwrap(), row["miou"].as_f64().unwrap())
    };
    for fusion in ["smec", "mean"] {
        let ((tsdf, tsdf_miou), (hits, hits_miou)) = (iou("tsdf", fusion), iou("hits", fusion));
        println!("{fusion}: geometric IoU tsdf {tsdf:.3} hits {hits:.3}, mIoU {tsdf_miou:.3} {hits_miou:.3}");
        assert!(tsdf >= 0.85 && tsdf > hits + 0.2, "{fusion}: geometric IoU tsdf {tsdf} vs hits {hits}");
        assert!(tsdf_miou > hits_miou, "{fusion}: mIoU tsdf {tsdf_miou} vs hits {hits_miou}");
    }
    let md = std::fs::read_to_string(out.with_extension("md")).unwrap();
    assert!(md.contains("| tsdf | smec |") && md.contains("| hits | mean |"), "{md}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Pipelines are built once per device and setting: ten modes over two scenes on the
/// GPU build each per-frame pass once per fusion mode it reads, and nothing per scene.
#[test]
fn compare_builds_each_gpu_pipeline_once_over_modes_and_scenes() {
    if support::gpu().is_none() {
        return;
    }
    let dir = temp("compare-gpu");
    for seed in [7, 8] {
        ok(&["synth", "--seed", &seed.to_string(), "--frames", "4", "--out", dir.join(format!("s{seed}")).to_str().unwrap()]);
    }
    std::fs::write(dir.join("scenes.txt"), "s7\ns8\n").unwrap();
    let out = dir.join("table");
    ok(&["compare", dir.join("scenes.txt").to_str().unwrap(), "--backend", "gpu", "--out", out.to_str().unwrap()]);
    let tables = json(&out.with_extension("json"));
    assert_eq!(tables["tables"][0]["rows"].as_array().unwrap().len(), 10, "the default compares ten modes");
    // Once: active_bricks' reset, tiles_of_depth, mark, list, allocate and finish, splat,
    // lift; with the TSDF geometry tsdf_allocate, its finish and rebuild_coords (the pool
    // grows), tsdf_integrate and tsdf_surface (13). Per mode (10): fuse, decode and
    // decode.settle; per gated mode (smec and three ablations): gates.hidden, gates.conv.
    assert_eq!(tables["pipelines_built"], 13 + 3 * 10 + 2 * 4, "each per-frame pass built once per mode it reads: {tables}");
    std::fs::remove_dir_all(&dir).unwrap();
}
