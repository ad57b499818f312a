//! cpu::tsdf_surface on a hand-built TSDF: a plane just past a brick border, so its
//! crossings lie on edges that reach into the next brick through the hash.

use memocc_core::bricks::{local_coords, pack_key, BrickIndex, TsdfLayers, BRICK_VOXELS, EMPTY_KEY};
use memocc_core::brick_slots::SlotTable;
use memocc_core::cpu::active_bricks::brick_count;
use memocc_core::cpu::tsdf_surface::{crossings, is_surface, tsdf_surface, CENTRE_INSIDE, CROSSING_BITS};
use memocc_core::params::PassParams;
use memocc_core::tsdf::{TsdfConfig, TsdfParams};
use memocc_core::{Frame, Geometry, GridSpec, Intrinsics, MapperConfig, Pose, Semantics, Weights};

const TSDF_VOXEL: f32 = 0.04;
const PLANE_X: f32 = 0.33; // bricks are 0.32 m: the plane is 1 cm into brick x = 1

/// Semantic voxels of 0.16 m over x in [0, 0.64] (two bricks), y and z in [0, 0.32].
fn pass_params() -> PassParams {
    let grid = GridSpec { min: [0.0; 3], voxel: 0.16, dims: [4, 2, 2] };
    let mut config = MapperConfig::new(grid, 1, Weights::prior(3));
    config.geometry = Geometry::tsdf_for(grid.voxel);
    let k = Intrinsics { fx: 100.0, fy: 100.0, cx: 2.0, cy: 2.0 };
    let frame = Frame { width: 4, height: 4, intrinsics: k, camera_to_world: Pose::IDENTITY, depth: Some(vec![1.0; 16]), semantics: Semantics::None, color: None };
    PassParams::new(&config, &frame, 0)
}

/// The TSDF of the plane (positive at x < PLANE_X) in the given bricks, observed where
/// `observed(brick)`.
fn plane_tsdf(bricks: &[[i32; 3]], observed: impl Fn([i32; 3]) -> bool) -> (TsdfConfig, BrickIndex, TsdfLayers) {
    let config = TsdfConfig { voxel: TSDF_VOXEL, trunc: 0.16, ..Default::default() };
    let mut index = BrickIndex::new([0; 3], 64, 8).unwrap();
    let mut layers = TsdfLayers::new(8);
    for &b in bricks {
        let slot = index.insert(b).unwrap() as usize;
        layers.grow(index.pool_capacity);
        for local in 0..BRICK_VOXELS {
            let l = local_coords(local);
            let x = (8 * b[0] as u32 + l[0]) as f32 * TSDF_VOXEL + 0.5 * TSDF_VOXEL;
            let v = slot * BRICK_VOXELS + local;
            layers.tsdf[v] = ((PLANE_X - x) / config.trunc).clamp(-1.0, 1.0);
            layers.weight[v] = if observed(b) { 3.0 } else { 0.0 };
        }
    }
    (config, index, layers)
}

fn entries(index: &BrickIndex, bricks: &[[i32; 3]]) -> Vec<u32> {
    let keys: Vec<u32> = bricks.iter().map(|&b| pack_key(b, index.origin).unwrap()).collect();
    (0..index.capacity()).filter(|&e| index.table[2 * e as usize] != EMPTY_KEY && keys.contains(&index.table[2 * e as usize])).collect()
}

/// A brick pool with a slot for every brick of `grid`.
fn every_slot(grid: GridSpec) -> SlotTable {
    let mut slots = SlotTable::new(grid, brick_count(&grid) as u32);
    assert!(slots.allocate_all());
    slots
}

/// The surface words in grid order.
fn surface(bricks: &[[i32; 3]], active: &[[i32; 3]], observed: impl Fn([i32; 3]) -> bool) -> Vec<u32> {
    let p = pass_params();
    let (config, index, layers) = plane_tsdf(bricks, observed);
    let tp = TsdfParams::for_mesh(&config, &index);
    let slots = every_slot(p.grid());
    let words = tsdf_surface(&tp, &p, &slots, &index.table, &index.coords, &layers.tsdf, &layers.weight, &entries(&index, active), None);
    slots.gather(&words, 0, 0)
}

/// Word of semantic voxel (x, y, z) of the 4 x 2 x 2 grid.
fn at(words: &[u32], x: usize, y: usize, z: usize) -> u32 {
    words[(x * 2 + y) * 2 + z]
}

/// `is_surface` over words in grid order.
fn is_surface_dense(words: &[u32], grid: GridSpec, at: [u32; 3], min: u32) -> bool {
    let slots = every_slot(grid);
    is_surface(&slots.scatter_planes(words, 1), &slots, slots.voxel(at).unwrap(), at, min)
}

#[test]
fn tsdf_surface_counts_crossings_across_a_brick_border_and_flags_centres_behind() {
    let both = [[0, 0, 0], [1, 0, 0]];
    let words = surface(&both, &both, |_| true);
    let min = Geometry::tsdf_for(0.16).min_crossings(0.16);
    assert_eq!(min, 8, "half of the 16 crossings a plane makes through a voxel");
    for y in 0..2 {
        for z in 0..2 {
            // Every x-edge crossing lies at x = 0.33, in semantic voxel 2: a 4 x 4 patch.
            assert_eq!(crossings(at(&words, 2, y, z)), [16, 0, 0], "voxel (2, {y}, {z})");
            // Centres at x = 0.40 and 0.56 are behind the plane; 0.08 and 0.24 in front.
            assert_ne!(at(&words, 2, y, z) & CENTRE_INSIDE, 0);
            assert_eq!(at(&words, 3, y, z), CENTRE_INSIDE);
            assert_eq!(at(&words, 0, y, z), 0);
            assert_eq!(at(&words, 1, y, z), 0);
            let grid = pass_params().grid();
            assert!(is_surface_dense(&words, grid, [2, y as u32, z as u32], min) && is_surface_dense(&words, grid, [3, y as u32, z as u32], min));
            assert!(!is_surface_dense(&words, grid, [1, y as u32, z as u32], min));
        }
    }
}

#[test]
fn tsdf_surface_sees_no_crossing_into_a_missing_or_unobserved_brick() {
    // The crossing edges start in brick 0 and end in brick 1.
    let missing = surface(&[[0, 0, 0]], &[[0, 0, 0]], |_| true);
    assert!(missing.iter().all(|&w| w == 0), "{missing:?}");
    let unobserved = surface(&[[0, 0, 0], [1, 0, 0]], &[[0, 0, 0], [1, 0, 0]], |b| b[0] == 0);
    assert!(unobserved.iter().all(|&w| w == 0), "{unobserved:?}");
    // Only brick 1 active: its own voxels flag the centres behind, the border edges
    // (owned by brick 0's voxels) are not walked.
    let second = surface(&[[0, 0, 0], [1, 0, 0]], &[[1, 0, 0]], |_| true);
    assert_eq!(at(&second, 2, 0, 0), CENTRE_INSIDE);
    assert_eq!(at(&second, 3, 1, 1), CENTRE_INSIDE);
}

#[test]
fn tsdf_surface_ignores_crossings_outside_the_grid() {
    // A grid that ends at x = 0.32 holds no crossing (they are at x = 0.33).
    let mut p = pass_params();
    p.grid_dims = [2, 2, 2, BRICK_VOXELS as u32];
    let both = [[0, 0, 0], [1, 0, 0]];
    let (config, index, layers) = plane_tsdf(&both, |_| true);
    let tp = TsdfParams::for_mesh(&config, &index);
    let words = tsdf_surface(&tp, &p, &every_slot(p.grid()), &index.table, &index.coords, &layers.tsdf, &layers.weight, &entries(&index, &both), None);
    assert!(words.iter().all(|&w| w == 0), "{words:?}");
}

/// A surface word with `n` crossings on `axis`.
fn word(axis: u32, n: u32) -> u32 {
    n << (CROSSING_BITS * axis)
}

#[test]
fn is_surface_gives_a_partly_seen_surface_to_the_voxel_with_more_of_its_crossings() {
    // A row of 5 voxels along x in a 5 x 1 x 1 grid; min crossings 8.
    let grid = GridSpec { min: [0.0; 3], voxel: 0.16, dims: [5, 1, 1] };
    let surface = |words: [u32; 5], x: u32| is_surface_dense(&words, grid, [x, 0, 0], 8);
    // A wall seen above a couch: 6 of its 16 crossings in voxel 1, 2 across the face in
    // voxel 2 (depth noise). Voxel 1 holds it, voxel 2 does not.
    let wall = [0, word(0, 6), word(0, 2), 0, 0];
    assert!(surface(wall, 1));
    assert!(!surface(wall, 2) && !surface(wall, 0) && !surface(wall, 3));
    // A tie holds neither (the centre-inside flag decides such a face).
    let tie = [0, word(0, 5), word(0, 5), 0, 0];
    assert!(!surface(tie, 1) && !surface(tie, 2));
    assert!(surface([0, word(0, 5) | CENTRE_INSIDE, word(0, 5), 0, 0], 1));
    // Enough crossings make a surface whatever the neighbours hold.
    assert!(surface([0, word(0, 9), word(0, 8), 0, 0], 2));
    // Beyond the border counts as none: one crossing in the last voxel.
    assert!(surface([0, 0, 0, 0, word(0, 1)], 4));
    // The main axis decides: 3 crossings on y (no y neighbours in this grid) beat the
    // x neighbour's 2 x-crossings against this voxel's 1.
    assert!(surface([0, word(0, 2), word(0, 1) | word(1, 3), 0, 0], 2));
    assert!(!surface([0, word(0, 2), word(0, 1), 0, 0], 2));
}

/// The surface words (grid order) of a 4 x 2 x 2 grid of 0.16 m voxels with its corner
/// at `grid_min`, from the TSDF of the plane x = PLANE_X on a lattice anchored at
/// `lattice`, observed where the TSDF voxel's extent overlaps z in `seen_z`.
fn strip_surface(grid_min: [f32; 3], lattice: [f32; 3], seen_z: [f32; 2]) -> Vec<u32> {
    let mut p = pass_params();
    p.grid_min = [grid_min[0], grid_min[1], grid_min[2], 0.16];
    let config = TsdfConfig { voxel: TSDF_VOXEL, trunc: 0.16, lattice_origin: lattice, ..Default::default() };
    let mut index = BrickIndex::new([0; 3], 64, 8).unwrap();
    let mut layers = TsdfLayers::new(8);
    let bricks: Vec<[i32; 3]> = (0..3).flat_map(|x| (0..2).flat_map(move |y| (0..2).map(move |z| [x, y, z]))).collect();
    let tp = TsdfParams::for_mesh(&config, &index);
    for &b in &bricks {
        let slot = index.insert(b).unwrap() as usize;
        layers.grow(index.pool_capacity);
        let corner = tp.brick_corner([b[0], b[1], b[2], 0]);
        for local in 0..BRICK_VOXELS {
            let l = local_coords(local);
            let centre: [f32; 3] = std::array::from_fn(|a| corner[a] + (l[a] as f32 + 0.5) * TSDF_VOXEL);
            let v = slot * BRICK_VOXELS + local;
            layers.tsdf[v] = ((PLANE_X - centre[0]) / config.trunc).clamp(-1.0, 1.0);
            let (lo, hi) = (centre[2] - 0.5 * TSDF_VOXEL, centre[2] + 0.5 * TSDF_VOXEL);
            layers.weight[v] = if lo < seen_z[1] && hi > seen_z[0] { 3.0 } else { 0.0 };
        }
    }
    let tp = TsdfParams::for_mesh(&config, &index);
    let slots = every_slot(p.grid());
    let words = tsdf_surface(&tp, &p, &slots, &index.table, &index.coords, &layers.tsdf, &layers.weight, &entries(&index, &bricks), None);
    slots.gather(&words, 0, 0)
}

#[test]
fn a_lattice_on_the_grid_corner_counts_a_strip_along_a_face_in_the_voxel_that_holds_it() {
    // The wall is seen only in z 0.165..0.175 (above a couch, say), near the top of the
    // semantic voxels z = 0 (z 0.02..0.18).
    let grid_min = [0.0, 0.0, 0.02];
    let seen = [0.165, 0.175];
    let anchored = strip_surface(grid_min, grid_min, seen);
    for y in 0..2 {
        // One row of TSDF voxels (z 0.14..0.18), four x-edge crossings, all in z = 0.
        assert_eq!(crossings(at(&anchored, 2, y, 0)), [4, 0, 0], "y {y}");
        assert_eq!(crossings(at(&anchored, 2, y, 1)), [0, 0, 0], "y {y}");
    }
    // On a lattice at the scene origin the row that sees the strip is centred on the
    // face (z 0.16..0.20) and its crossings go to the voxel above, which holds none of it.
    let origin = strip_surface(grid_min, [0.0; 3], seen);
    assert_eq!(crossings(at(&origin, 2, 0, 0)), [0, 0, 0]);
    assert_eq!(crossings(at(&origin, 2, 0, 1)), [4, 0, 0]);
}

#[test]
fn a_centre_on_a_corner_of_tsdf_voxels_is_inside_when_a_voxel_touching_it_is_behind() {
    // Grid and lattice at the origin: the centre of semantic voxel (2, 0, 0) is at
    // (0.40, 0.08, 0.08), a corner of eight TSDF voxels. Seen only in z 0.08..0.12, the
    // four above it; they lie behind the plane and flag it, whichever side rounding
    // puts the centre on.
    let words = strip_surface([0.0; 3], [0.0; 3], [0.09, 0.11]);
    assert_ne!(at(&words, 2, 0, 0) & CENTRE_INSIDE, 0);
    let below = strip_surface([0.0; 3], [0.0; 3], [0.05, 0.07]);
    assert_ne!(at(&below, 2, 0, 0) & CENTRE_INSIDE, 0);
    // Seen only away from the centre (z 0.13..0.15): not flagged.
    let away = strip_surface([0.0; 3], [0.0; 3], [0.13, 0.15]);
    assert_eq!(at(&away, 2, 0, 0) & CENTRE_INSIDE, 0);
}
