//! cpu::tsdf_surface on a hand-built TSDF: a plane just past a brick border, so its
//! crossings lie on edges that reach into the next brick through the hash.

use memocc_core::bricks::{local_coords, pack_key, BrickIndex, TsdfLayers, BRICK_VOXELS, EMPTY_KEY};
use memocc_core::cpu::tsdf_surface::{is_surface, tsdf_surface, CENTRE_INSIDE};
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

fn surface(bricks: &[[i32; 3]], active: &[[i32; 3]], observed: impl Fn([i32; 3]) -> bool) -> Vec<u32> {
    let p = pass_params();
    let (config, index, layers) = plane_tsdf(bricks, observed);
    let tp = TsdfParams::for_mesh(&config, &index);
    tsdf_surface(&tp, &p, &index.table, &index.coords, &layers.tsdf, &layers.weight, &entries(&index, active))
}

/// Word of semantic voxel (x, y, z) of the 4 x 2 x 2 grid.
fn at(words: &[u32], x: usize, y: usize, z: usize) -> u32 {
    words[(x * 2 + y) * 2 + z]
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
            assert_eq!(at(&words, 2, y, z) & !CENTRE_INSIDE, 16, "voxel (2, {y}, {z})");
            // Centres at x = 0.40 and 0.56 are behind the plane; 0.08 and 0.24 in front.
            assert_ne!(at(&words, 2, y, z) & CENTRE_INSIDE, 0);
            assert_eq!(at(&words, 3, y, z), CENTRE_INSIDE);
            assert_eq!(at(&words, 0, y, z), 0);
            assert_eq!(at(&words, 1, y, z), 0);
            assert!(is_surface(at(&words, 2, y, z), min) && is_surface(at(&words, 3, y, z), min));
            assert!(!is_surface(at(&words, 1, y, z), min));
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
    p.grid_dims = [2, 2, 2, 8];
    let both = [[0, 0, 0], [1, 0, 0]];
    let (config, index, layers) = plane_tsdf(&both, |_| true);
    let tp = TsdfParams::for_mesh(&config, &index);
    let words = tsdf_surface(&tp, &p, &index.table, &index.coords, &layers.tsdf, &layers.weight, &entries(&index, &both));
    assert!(words.iter().all(|&w| w == 0), "{words:?}");
}
