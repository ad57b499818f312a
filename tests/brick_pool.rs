//! The semantic layers on a pool of brick slots (memocc_core::brick_slots): bricks no
//! frame sees take no memory, a full pool drops and counts what it cannot hold, and what
//! needs every brick is refused when the pool cannot hold them all, on both backends.

mod support;

use memocc_core::cpu::active_bricks::brick_count;
use memocc_core::cpu::fuse::MemoryState;
use memocc_core::{FusionMode, GridSpec, MapperConfig, Weights};
use support::*;

const C: usize = ROOM_CLASSES as usize + 2;

fn config(grid: GridSpec, pool_bricks: Option<u32>) -> MapperConfig {
    MapperConfig { pool_bricks, ..MapperConfig::new(grid, ROOM_CLASSES, Weights::prior(C)) }
}

fn frames(count: usize) -> Vec<memocc_core::Frame> {
    let mut rng = Rng(4);
    orbit(count).into_iter().map(|pose| render(&Room::new(), pose, &RenderOptions { depth_sigma: 0.005, ..Default::default() }, &mut rng)).collect()
}

#[test]
fn bricks_no_frame_sees_take_no_slot() {
    // 5 cm voxels over the room: 80 x 80 x 48 voxels, 600 bricks. Frames close to a wall:
    // the bricks the frustum holds and their neighbours (for the gates) take slots, 64;
    // without the side-plane test for bricks the camera plane cuts, the whole slab of
    // them counted as seen (180).
    let grid = GridSpec { min: [-2.0, -2.0, -0.2], voxel: 0.05, dims: [80, 80, 48] };
    let corner = look_at([-1.4, 0.0, 1.0], [-1.9, 0.0, 1.0]);
    let mut rng = Rng(9);
    for mut mapper in both_mappers(&config(grid, None)) {
        for _ in 0..3 {
            mapper.integrate(&render(&Room::new(), corner, &RenderOptions::default(), &mut rng)).unwrap();
        }
        let pool = mapper.brick_pool().unwrap();
        assert_eq!(pool.capacity() as usize, brick_count(&grid), "the default pool holds the whole grid when it fits");
        assert!(pool.count > 0 && (pool.count as usize) < brick_count(&grid) / 8, "{}: {} of {} bricks took a slot", mapper.backend(), pool.count, brick_count(&grid));
        assert_eq!(pool.refused, 0);
        // A voxel of a brick without a slot reads as never observed.
        let labels = mapper.read_labels().unwrap();
        for (i, &label) in labels.iter().enumerate() {
            if pool.voxel(grid.voxel_coords(i)).is_none() {
                assert_eq!(label, 255, "{}: voxel {i} has no slot but a label", mapper.backend());
            }
        }
        assert!(labels.iter().any(|&l| (1..=ROOM_CLASSES as u8).contains(&l)));
    }
}

#[test]
fn a_full_pool_drops_and_counts_what_it_cannot_hold_and_both_backends_drop_the_same() {
    // The room grid has 3 x 3 x 2 = 18 bricks; a pool of 5 cannot hold what an orbit sees.
    let config = config(Room::grid(), Some(5));
    let mut results = Vec::new();
    for mut mapper in both_mappers(&config) {
        for frame in frames(6) {
            mapper.integrate(&frame).unwrap();
        }
        let pool = mapper.brick_pool().unwrap();
        assert_eq!(pool.count, 5, "{}", mapper.backend());
        assert!(pool.refused > 0, "{}: nothing was refused", mapper.backend());
        let labels = mapper.read_labels().unwrap();
        let held = labels.iter().filter(|&&l| l != 255).count();
        assert!(held > 0, "{}: the bricks that have slots are mapped", mapper.backend());
        results.push((pool, labels));
    }
    if let [(cpu_pool, cpu_labels), (gpu_pool, gpu_labels)] = &results[..] {
        assert_eq!(cpu_pool, gpu_pool, "the GPU hands out the twin's slots and refuses what it refuses");
        let same = cpu_labels.iter().zip(gpu_labels).filter(|(a, b)| a == b).count();
        assert!(same as f64 >= 0.999 * cpu_labels.len() as f64, "labels agree on {same} of {}", cpu_labels.len());
    }
}

#[test]
fn what_needs_every_brick_is_refused_when_the_pool_cannot_hold_them() {
    let small = config(Room::grid(), Some(4));
    let dense_state = MemoryState::empty(Room::grid().voxel_count(), C, 0, false);
    for mut mapper in both_mappers(&small) {
        let e = mapper.load_state(dense_state.clone()).unwrap_err().to_string();
        assert!(e.contains("a state to load needs a slot for each of the grid's 18 bricks; the pool holds 4"), "{}: {e}", mapper.backend());
        // Nothing was taken: the mapper still maps.
        assert_eq!(mapper.brick_pool().unwrap().count, 0);
        mapper.integrate(&frames(1)[0]).unwrap();
    }
    let window = MapperConfig { fusion: FusionMode::Window(3), ..small };
    assert!(window.validate().unwrap_err().to_string().contains("needs a slot for each of the grid's 18 bricks"));
    // With room for all, a loaded state comes back as it went in.
    let mut state = MemoryState::empty(Room::grid().voxel_count(), C, 0, false);
    let mut rng = Rng(2);
    state.memory.iter_mut().for_each(|h| *h = if rng.uniform() < 0.3 { rng.uniform() } else { 0.0 });
    state.confidence.iter_mut().for_each(|c| *c = rng.range(0.0, 4.0));
    for mut mapper in both_mappers(&config(Room::grid(), None)) {
        mapper.integrate(&frames(1)[0]).unwrap();
        mapper.load_state(state.clone()).unwrap();
        let back = mapper.read_state().unwrap();
        assert_eq!((back.memory, back.confidence), (state.memory.clone(), state.confidence.clone()), "{}", mapper.backend());
        assert_eq!(mapper.brick_pool().unwrap().count as usize, brick_count(&Room::grid()));
    }
}

#[test]
fn a_voxel_whose_brick_leaves_the_view_shows_its_memory_on_both_backends() {
    // A camera turning in place: each view sees a part of the 5 cm grid, so bricks one
    // frame saw are not listed by the next. A voxel the frame before saw showed its
    // readout's label; once no frame sees it, its memory's (decode.settle on the GPU for
    // the bricks the frame does not list, decode for the ones it does), as the twin
    // decodes it. Noisy labels, so readout and memory often decode differently.
    let grid = GridSpec { min: [-2.0, -2.0, -0.2], voxel: 0.05, dims: [80, 80, 48] };
    let mut rng = Rng(5);
    let opts = RenderOptions { depth_sigma: 0.005, label_noise: 0.4, class_flip: 0.3, ..Default::default() };
    let frames: Vec<_> = (0..10)
        .map(|i| {
            let a = i as f32 * 0.7;
            render(&Room::new(), look_at([0.0, 0.0, 1.2], [a.cos(), a.sin(), 0.8]), &opts, &mut rng)
        })
        .collect();
    // A write gate that lets little in (alpha = sigmoid(-2 - 4 rho)): the memory keeps
    // older views, the readout (beta about 0.05) is mostly this frame's.
    let mut weights = Weights::prior(C);
    weights.write_gate.b2 = -2.0;
    let config = MapperConfig { weights, ..config(grid, None) };
    let mut runs = Vec::new();
    for mut mapper in both_mappers(&config) {
        let labels: Vec<Vec<u8>> = frames.iter().map(|f| mapper.integrate(f).and_then(|_| mapper.read_labels()).unwrap()).collect();
        runs.push(labels);
    }
    if let [cpu, gpu] = &runs[..] {
        for (t, (a, b)) in cpu.iter().zip(gpu).enumerate() {
            let differ = a.iter().zip(b).filter(|(x, y)| x != y).count();
            // 0 on lavapipe; a few allowed for rounding ties. Skipping either half of the
            // settling made 110 and 205 differ at frame 2.
            assert!(differ <= 20, "frame {t}: {differ} of {} labels differ between the backends", a.len());
        }
    }
}
