//! `memocc synth --moves N [--move-frame F]`: the moving scene's records, and the
//! refusals of a move frame the walk does not have.

use std::path::PathBuf;
use std::process::Command;

fn memocc(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_memocc")).args(args).env("XDG_RUNTIME_DIR", std::env::temp_dir()).output().unwrap()
}

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("memocc-synth-moves-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn json(path: &std::path::Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

#[test]
fn synth_moves_records_the_move_and_refuses_frames_outside_the_walk() {
    let dir = temp("cli");
    let scene = dir.join("scene");
    let o = memocc(&["synth", "--seed", "3", "--frames", "8", "--moves", "1", "--move-frame", "3", "--out", scene.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("moved 1 of 1") && stdout.contains("at frame 3"), "{stdout}");
    let moves = json(&scene.join("gt/moves.json"));
    assert_eq!((moves["move_frame"].as_u64(), moves["moved"].as_u64()), (Some(3), Some(1)));
    assert!(moves["objects"][0]["name"].is_string() && moves["objects"][0]["old"]["centre"].is_array());
    let generator = &json(&scene.join("gt/grid.json"))["generator"];
    assert_eq!((generator["moves"].as_u64(), generator["move_frame"].as_u64()), (Some(1), Some(3)));
    assert!(scene.join("gt/occupancy_before.npy").is_file());

    for (args, says) in [
        (vec!["--moves", "1", "--move-frame", "8"], "--move-frame 8 is outside 1..8"),
        (vec!["--moves", "1", "--move-frame", "0"], "--move-frame 0 is outside 1..8"),
        (vec!["--move-frame", "3"], "--move-frame needs --moves"),
    ] {
        let out = dir.join("refused");
        let mut all = vec!["synth", "--seed", "3", "--frames", "8", "--out", out.to_str().unwrap()];
        all.extend(args);
        let o = memocc(&all);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && stderr.contains(says), "{all:?}: {stderr}");
        assert!(!out.exists(), "{all:?}: a refused run wrote {}", out.display());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// `memocc compare` on a scene whose objects move scores the voxels the moves changed:
/// `last` follows the scene, `vote` keeps the majority of the views before the move.
#[test]
fn compare_scores_the_voxels_a_move_changed() {
    let dir = temp("compare");
    let scene = dir.join("scene");
    let o = memocc(&["synth", "--seed", "3", "--frames", "16", "--moves", "2", "--out", scene.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let table = dir.join("table");
    let o = memocc(&["compare", scene.to_str().unwrap(), "--fusion", "last,vote", "--backend", "cpu", "--out", table.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows = json(&table.with_extension("json"))["tables"][0]["rows"].as_array().unwrap().clone();
    let moved = |fusion: &str| rows.iter().find(|r| r["fusion"] == fusion).unwrap()["moved_voxels_right"].as_f64().unwrap();
    assert!(moved("last") > moved("vote") + 0.2 && moved("last") <= 1.0 && moved("vote") >= 0.0, "last {} vs vote {}", moved("last"), moved("vote"));
    assert!(std::fs::read_to_string(table.with_extension("md")).unwrap().contains("moved voxels right"));
    let _ = std::fs::remove_dir_all(&dir);
}
