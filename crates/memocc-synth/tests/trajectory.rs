//! The camera's walk: inside the room, clear of furniture everywhere along the path,
//! smooth, at the right height, and back where it started after about a loop.

use memocc_core::{GridSpec, Pose};
use memocc_synth::{render, scannet_intrinsics, trajectory, Role, Room};

fn position(p: &Pose) -> [f32; 3] {
    p.translation().map(|v| v as f32)
}

#[test]
fn trajectories_keep_clear_of_walls_and_furniture() {
    for seed in 0..8u64 {
        let room = Room::generate(seed, &GridSpec::EMBODIEDSCAN);
        let poses = trajectory(&room, 200, seed);
        let (mut min_wall, mut min_obstacle, mut min_footprint) = (f32::INFINITY, f32::INFINITY, f32::INFINITY);
        for pair in poses.windows(2) {
            let (a, b) = (position(&pair[0]), position(&pair[1]));
            for s in 0..=10 {
                let t = s as f32 / 10.0;
                let p: [f32; 3] = std::array::from_fn(|i| a[i] + (b[i] - a[i]) * t);
                let walls = (p[0] - room.inner_min[0]).min(room.inner_max[0] - p[0]).min(p[1] - room.inner_min[1]).min(room.inner_max[1] - p[1]);
                min_wall = min_wall.min(walls);
                min_obstacle = min_obstacle.min(room.obstacle_distance(p));
                let footprint = room.objects.iter().filter(|o| o.role != Role::Shell).map(|o| o.bounds.footprint_distance([p[0], p[1]])).fold(f32::INFINITY, f32::min);
                min_footprint = min_footprint.min(footprint);
                let height = p[2] - room.floor_z;
                assert!((1.1..=1.6).contains(&height), "seed {seed}: camera {height} m above the floor");
                assert!(room.is_free(p, 0.3), "seed {seed}: {p:?} is not free");
            }
        }
        println!("seed {seed}: closest wall {min_wall:.2} m, object box {min_obstacle:.2} m, footprint {min_footprint:.2} m");
        assert!(min_wall >= 0.4, "seed {seed}: {min_wall} m from a wall");
        assert!(min_obstacle >= 0.3, "seed {seed}: {min_obstacle} m from an object's box");
        // Stricter than asked: the path never even passes over a piece of furniture.
        assert!(min_footprint >= 0.3, "seed {seed}: {min_footprint} m from a footprint");
    }
}

fn angle_between(a: &Pose, b: &Pose) -> f64 {
    // Angle of R_a^T R_b.
    let tr: f64 = (0..3).map(|i| (0..3).map(|k| a.0[k][i] * b.0[k][i]).sum::<f64>()).sum();
    ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees()
}

#[test]
fn trajectory_is_smooth_looks_at_the_room_and_comes_back() {
    for seed in 0..6u64 {
        let room = Room::generate(seed, &GridSpec::EMBODIEDSCAN);
        let frames = 60;
        let poses = trajectory(&room, frames, seed);
        assert_eq!(poses.len(), frames);
        let mut length = 0.0;
        for (i, p) in poses.iter().enumerate() {
            // Rigid, OpenCV camera with a horizontal image x axis (no roll).
            let m = &p.0;
            for a in 0..3 {
                for b in 0..3 {
                    let dot: f64 = (0..3).map(|k| m[k][a] * m[k][b]).sum();
                    assert!((dot - if a == b { 1.0 } else { 0.0 }).abs() < 1e-9);
                }
            }
            assert!(m[2][0].abs() < 1e-9, "camera x axis must be horizontal");
            assert!(m[2][1] < 0.0, "image down must point down in the world");
            if i > 0 {
                let (a, b) = (position(&poses[i - 1]), position(p));
                let step = ((0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f32>()).sqrt();
                assert!(step < 0.45, "seed {seed}: frame {i} jumps {step} m");
                length += step;
                let turn = angle_between(&poses[i - 1], p);
                assert!(turn < 25.0, "seed {seed}: frame {i} turns {turn} degrees");
            }
        }
        // About 1.3 loops: the camera passes its first position again about 46 frames in.
        let first = position(&poses[0]);
        let back = (30..frames).map(|i| {
            let p = position(&poses[i]);
            ((p[0] - first[0]).powi(2) + (p[1] - first[1]).powi(2)).sqrt()
        });
        let closest = back.fold(f32::INFINITY, f32::min);
        assert!(closest < 0.3, "seed {seed}: never comes back near the start (closest {closest} m)");
        assert!(length > 5.0, "seed {seed}: only {length} m walked");
        // And it looks at things: furniture in view in nearly every frame.
        let k = scannet_intrinsics(80, 60);
        let seeing = poses
            .iter()
            .filter(|p| {
                let r = render(&room, p, &k, 80, 60);
                r.objects.iter().filter(|&&o| o > 0 && room.objects[o as usize - 1].role == Role::Furniture).count() > 80 * 60 / 20
            })
            .count();
        assert!(seeing >= frames * 9 / 10, "seed {seed}: furniture fills 5 % of the view in only {seeing} of {frames} frames");
    }
}
