//! The geometry layer at map scale on real frames: all 1000 frames of 7-Scenes
//! redkitchen through `memocc tsdf` on the GPU at 2 cm and at 1 cm run to completion,
//! with every frame fused and a mesh written (a dense 1 cm grid of this scene would not
//! fit one storage binding of lavapipe; the bricks do).

mod support;

use std::process::Command;

fn tsdf_all_frames(voxel: &str) {
    let (Some(scene), Some(_)) = (support::shared_data("7scenes-redkitchen"), support::gpu()) else { return };
    let out = std::env::temp_dir().join(format!("memocc-tsdf-redkitchen-{voxel}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let run = Command::new(env!("CARGO_BIN_EXE_memocc"))
        .args(["tsdf", scene.to_str().unwrap(), "--out", out.to_str().unwrap(), "--voxel", voxel, "--backend", "gpu"])
        .env("XDG_RUNTIME_DIR", std::env::temp_dir())
        .output()
        .unwrap();
    assert!(run.status.success(), "memocc tsdf --voxel {voxel}: {}", String::from_utf8_lossy(&run.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["frames"]["fused"], 1000, "every frame fused at {voxel} m: {}", summary["frames"]);
    assert!(summary["mesh_triangles"].as_u64().unwrap() > 100_000, "a room's mesh at {voxel} m: {summary}");
    let ply = std::fs::read(out.join("mesh.ply")).unwrap();
    assert!(ply.starts_with(b"ply\nformat binary_little_endian 1.0\n"));
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn tsdf_gpu_fuses_all_1000_redkitchen_frames_at_2_cm() {
    tsdf_all_frames("0.02");
}

#[test]
fn tsdf_gpu_fuses_all_1000_redkitchen_frames_at_1_cm() {
    tsdf_all_frames("0.01");
}
