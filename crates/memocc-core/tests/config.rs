//! Configurations and frames that cannot work are refused before anything runs.

use memocc_core::{CpuMapper, Frame, FusionMode, Geometry, GridSpec, Intrinsics, LiftMode, MapperConfig, Pose, Semantics, Weights};

fn config() -> MapperConfig {
    MapperConfig::new(GridSpec { min: [0.0; 3], voxel: 0.5, dims: [4, 4, 4] }, 3, Weights::prior(5))
}

fn refused(config: MapperConfig, says: &str) {
    let err = CpuMapper::new(config).err().expect("must be refused").to_string();
    assert!(err.contains(says), "'{err}' should mention '{says}'");
}

#[test]
fn bad_configurations_are_refused() {
    let mut c = config();
    c.weights.hidden = 17; // past the shaders' accumulator array
    refused(c, "hidden width");
    let mut c = config();
    c.weights.meta.tau = 0.0;
    refused(c, "tau");
    let mut c = config();
    c.weights.write_gate.w1[0] = f32::NAN;
    refused(c, "non-finite");
    let mut c = MapperConfig::new(config().grid, 254, Weights::prior(256));
    c.classes = 254; // K + 1 = 255 would collide with "unobserved"
    refused(c, "1..=253");
    let mut c = config();
    c.fixed_beta = 1.5;
    refused(c, "fixed beta");
    let mut c = config();
    c.grid.dims = [0, 4, 4];
    refused(c, "at least 1");
    refused(MapperConfig::new(config().grid, 3, Weights::prior(6)), "C = 6");
    CpuMapper::new(config()).unwrap();
}

#[test]
fn tsdf_geometries_that_cannot_work_are_refused() {
    let tsdf = |c: &mut MapperConfig| c.geometry = Geometry::tsdf_for(c.grid.voxel);
    let mut c = config();
    tsdf(&mut c);
    c.lift = LiftMode::Ray;
    refused(c, "ray lift");
    let mut c = config();
    tsdf(&mut c);
    c.fusion = FusionMode::ProjectVote;
    refused(c, "project-vote");
    let mut c = config();
    c.geometry = Geometry::Tsdf { voxel: 0.6, trunc: 2.0 };
    refused(c, "TSDF voxel 0.6");
    // Finer than a ninth of the 0.5 m voxel: the per-axis crossing counts could overflow.
    let mut c = config();
    c.geometry = Geometry::tsdf_of(0.05);
    refused(c, "a ninth");
    let mut c = config();
    c.geometry = Geometry::tsdf_of(0.5 / 9.0);
    CpuMapper::new(c).unwrap();
    let mut c = config();
    c.geometry = Geometry::Tsdf { voxel: 0.1, trunc: 0.01 };
    refused(c, "trunc");
    let mut c = config();
    tsdf(&mut c);
    assert_eq!(c.geometry, Geometry::Tsdf { voxel: 0.125, trunc: 0.5 });
    CpuMapper::new(c).unwrap();
}

#[test]
fn the_brick_pool_holds_the_grid_when_it_fits_and_is_refused_where_every_brick_is_needed() {
    // 4^3 voxels: one brick, whatever the size of its buffers.
    assert_eq!(config().pool_bricks(), 1);
    // 1024 x 1024 x 256 voxels at K = 80 (C = 82, observations of 84 floats a voxel):
    // 524288 bricks would be 22 GiB a buffer; the default is what fits 128 MiB.
    let big = MapperConfig::new(GridSpec { min: [0.0; 3], voxel: 0.01, dims: [1024, 1024, 256] }, 80, Weights::prior(82));
    let fit = (128 << 20) / (4 * 84 * 512);
    assert_eq!(big.pool_bricks(), fit);
    assert_eq!(big.largest_bytes_per_voxel(), 4 * 84);
    big.validate().unwrap();
    // Modes that change voxels a frame does not see work on every brick every frame.
    let window = MapperConfig { fusion: FusionMode::Window(3), ..big.clone() };
    let e = window.validate().unwrap_err().to_string();
    assert!(e.contains("needs a slot for each of the grid's 524288 bricks"), "{e}");
    let dense = MapperConfig { dense_passes: true, ..big };
    assert!(dense.validate().unwrap_err().to_string().contains("with dense passes"));
    let mut c = config();
    c.pool_bricks = Some(2);
    refused(c, "a pool of 2 brick slots: expected 1..=1");
    let mut c = config();
    c.pool_bricks = Some(0);
    refused(c, "a pool of 0 brick slots");
}

#[test]
fn frames_the_lift_cannot_use_are_refused() {
    let frame = Frame {
        width: 2,
        height: 2,
        intrinsics: Intrinsics { fx: 1.0, fy: 1.0, cx: 0.5, cy: 0.5 },
        camera_to_world: Pose::IDENTITY,
        depth: None,
        semantics: Semantics::None,
        color: None,
    };
    let mut mapper = CpuMapper::new(config()).unwrap();
    assert!(mapper.integrate(&frame).unwrap_err().to_string().contains("needs a depth image"));
    let mut c = config();
    c.lift = LiftMode::Ray;
    let mut ray = CpuMapper::new(c).unwrap();
    assert!(ray.integrate(&frame).unwrap_err().to_string().contains("needs labels"));
    let labelled = Frame { semantics: Semantics::Labels(vec![1, 2, 3, 0]), ..frame };
    ray.integrate(&labelled).unwrap();
    assert_eq!(ray.frames_integrated(), 1);
    assert_eq!(mapper.frames_integrated(), 0);
}
