//! Ground truth against what the camera sees: noiseless depth points land in occupied
//! voxels of their own label, and the visibility masks mean what they say.

mod common;

use memocc_core::{GridSpec, Pose};
use memocc_synth::geometry::cuboid;
use memocc_synth::truth::{occupancy_dense, visibility};
use memocc_synth::{render, scannet_intrinsics, trajectory, Object, Role, Room};

#[test]
fn noiseless_depth_points_fall_in_occupied_voxels_of_their_label() {
    let grid = GridSpec::EMBODIEDSCAN;
    let (w, h) = (320, 240);
    let (mut all_ok, mut all) = (0u64, 0u64);
    for seed in [0u64, 1, 2, 3] {
        let room = Room::generate(seed, &grid);
        let dense = occupancy_dense(&room, &grid);
        let (ok, total) = common::points_in_their_label(&room, &trajectory(&room, 16, seed), &dense, &grid, (w, h));
        let share = ok as f64 / total as f64;
        println!("seed {seed}: {:.2} % of {total} depth points in a voxel of their label", 100.0 * share);
        assert!(total > 500_000, "seed {seed}: only {total} points");
        assert!(share >= 0.99, "seed {seed}: {share}");
        all_ok += ok;
        all += total;
    }
    assert!(all_ok as f64 / all as f64 >= 0.99);
}

#[test]
fn occupancy_is_the_majority_class_of_surface_samples() {
    let grid = GridSpec { min: [0.0; 3], voxel: 0.1, dims: [20, 20, 20] };
    let mut room = Room::generate(0, &GridSpec::EMBODIEDSCAN);
    // A hollow cube (class 3); in its corner voxel (0, 0, 0) a small plate of class 7
    // with fewer samples than the cube's three faces there. In voxel (8, 8, 8) two equal
    // plates of classes 7 and 3: a tie, which goes to the lower id.
    let plate = |x: f32, y: f32, z: f32| cuboid([x, y, z], [x + 0.03, y + 0.03, z + 0.001]);
    room.objects = vec![
        Object::new("couch", 7, Role::Furniture, vec![cuboid([0.07, 0.07, 0.0], [0.09, 0.09, 0.001]), plate(0.81, 0.81, 0.85)]),
        Object::new("chair", 3, Role::Furniture, vec![cuboid([0.01, 0.01, 0.01], [0.55, 0.55, 0.55]), plate(0.86, 0.81, 0.85)]),
        Object::new("ceiling", 0, Role::Shell, vec![cuboid([1.0, 1.0, 1.0], [1.5, 1.5, 1.1])]),
    ];
    let dense = occupancy_dense(&room, &grid);
    let at = |x: u32, y: u32, z: u32| dense[grid.voxel_index(x, y, z)];
    assert_eq!(at(0, 0, 0), 3, "the cube's corner outvotes the plate");
    assert_eq!(at(2, 2, 0), 3, "bottom face");
    assert_eq!(at(2, 2, 2), 0, "points come from surfaces: the inside stays empty");
    assert_eq!(at(5, 5, 5), 3, "far corner");
    assert_eq!(at(8, 8, 8), 3, "a tie goes to the lower class id");
    assert_eq!(at(6, 6, 6), 0);
    assert!((10..15).all(|i| at(i, i, 10) == 0), "the ceiling (class 0) is left out");
    assert!(dense.iter().all(|&l| l == 0 || l == 3), "class 7 wins no voxel");
}

#[test]
fn visibility_covers_seen_space_and_not_what_lies_behind_surfaces() {
    let grid = GridSpec::EMBODIEDSCAN;
    let room = Room::generate(5, &grid);
    let (w, h) = (160, 120);
    let k = scannet_intrinsics(w, h);
    let pose = trajectory(&room, 8, 5)[3];
    let r = render(&room, &pose, &k, w, h);
    let vis = visibility(&r, &pose, &k, &grid);
    assert_eq!(vis.len(), grid.voxel_count());
    // Every voxel a depth point falls in is visible.
    for i in 0..r.depth.len() {
        if r.depth[i] > 0.0 {
            if let Some([x, y, z]) = grid.voxel_of_point(r.points[i]) {
                assert!(vis[grid.voxel_index(x, y, z)]);
            }
        }
    }
    let inv = pose.rigid_inverse().rows_f32();
    let mu = grid.half_diagonal();
    let (mut behind_camera, mut in_front, mut occluded) = (0, 0, 0);
    for (i, &v) in vis.iter().enumerate() {
        let c = grid.voxel_centre(grid.voxel_coords(i));
        let q = Pose::apply_rows(&inv, c);
        if q[2] < 0.1 {
            behind_camera += 1;
            assert!(!v || grid.voxel_of_point(c).is_some(), "unreachable");
            continue;
        }
        let (u, vv) = ((k.fx * q[0] / q[2] + k.cx + 0.5).floor(), (k.fy * q[1] / q[2] + k.cy + 0.5).floor());
        if u < 0.0 || vv < 0.0 || u >= w as f32 || vv >= h as f32 {
            continue;
        }
        let d = r.depth[(vv as u32 * w + u as u32) as usize];
        if d > 0.0 && q[2] < d - mu {
            in_front += 1;
            assert!(v, "free space in front of the surface must be visible");
        }
        if d > 0.0 && q[2] > d + mu {
            occluded += 1;
        }
    }
    // Voxels behind the camera are visible only when a depth point lands in them, which
    // cannot happen (z >= 0.1 for every hit); occluded ones only when one lands there.
    let behind_visible = vis.iter().enumerate().filter(|&(i, &v)| v && Pose::apply_rows(&inv, grid.voxel_centre(grid.voxel_coords(i)))[2] < 0.0).count();
    assert_eq!(behind_visible, 0);
    assert!(behind_camera > 1000 && in_front > 500 && occluded > 500, "{behind_camera} {in_front} {occluded}");
    let visible = vis.iter().filter(|&&v| v).count();
    assert!(visible > in_front && visible < grid.voxel_count() / 2, "{visible}");
}
