//! A device that stops working mid-run: the next call says so as an error (no panic,
//! no hang), and `memocc run` writes no output it has not finished.

mod support;

use memocc_core::{MapperConfig, Weights};
use memocc_gpu::{Error, GpuMapper};
use support::*;

#[test]
fn a_lost_device_is_an_error_of_the_next_call() {
    let Some(ctx) = gpu() else { return };
    let config = MapperConfig::new(Room::grid(), ROOM_CLASSES, Weights::prior(ROOM_CLASSES as usize + 2));
    let mut mapper = GpuMapper::new(&ctx, config).unwrap();
    let (room, mut rng) = (Room::new(), Rng(7));
    let frames: Vec<_> = orbit(3).into_iter().map(|pose| render(&room, pose, &RenderOptions::default(), &mut rng)).collect();
    mapper.integrate(&frames[0]).unwrap();
    ctx.check().unwrap();
    // What a driver reset or an unplugged GPU does to a wgpu device.
    ctx.device.destroy();
    let lost = mapper.integrate(&frames[1]).and_then(|()| mapper.integrate(&frames[2])).and_then(|()| mapper.read_labels().map(|_| ()));
    match lost {
        Err(Error::DeviceLost(problem)) => assert!(!problem.is_empty()),
        other => panic!("expected DeviceLost, got {other:?}"),
    }
    assert!(matches!(ctx.check(), Err(Error::DeviceLost(_))));
    assert!(Error::DeviceLost("x".into()).to_string().contains("stopped working"));
}

/// A brick pool whose semantic buffers pass the device's largest storage binding (128 MiB
/// on lavapipe) is refused when the mapper is made, before any frame, with the numbers
/// and the flag that fixes it.
#[test]
fn a_pool_past_the_binding_limit_is_refused_with_the_flag_that_fixes_it() {
    let Some(ctx) = gpu() else { return };
    let limits = ctx.device.limits();
    let limit = (limits.max_storage_buffer_binding_size as u64).min(limits.max_buffer_size);
    // Memory h: C = 82 channels x 512 voxels x 4 bytes per brick slot.
    let per_brick = 82 * 512 * 4u64;
    let slots = (limit / per_brick + 16) as u32;
    let grid = memocc_core::GridSpec { min: [0.0; 3], voxel: 0.1, dims: [8 * 32, 8 * 32, 8 * (slots / 1024 + 1)] };
    let config = MapperConfig { pool_bricks: Some(slots), ..MapperConfig::new(grid, 80, Weights::prior(82)) };
    match GpuMapper::new(&ctx, config) {
        Err(e @ Error::TooLarge { .. }) => {
            let message = e.to_string();
            assert!(message.contains(&limit.to_string()) && message.contains("--pool-bricks"), "{message}");
        }
        // Past 4 GiB the configuration itself is refused, naming the same flag.
        Err(e) => assert!(e.to_string().contains("--pool-bricks"), "{e}"),
        Ok(_) => panic!("{slots} slots x {per_brick} bytes should not fit a {limit}-byte binding"),
    }
}
