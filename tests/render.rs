//! The render pass (memocc_gpu::render) on lavapipe: cubes against the CPU ray cast of
//! the same map, the visible-voxel list against its twin on a mapper's sparse pool, the
//! TSDF mesh of a plane where the plane is, and a draw into a texture of the host's own
//! device from the mapper's buffers.

mod support;

use glam::Vec3;
use memocc_core::brick_slots::SlotTable;
use memocc_core::cpu::render_lines::render_lines;
use memocc_core::cpu::render_mesh::render_mesh;
use memocc_core::cpu::render_visible::render_visible;
use memocc_core::cpu::render_voxels::{render_voxels, Picture};
use memocc_core::render::{grid_bounds, MeshColours, Palette, RenderStyle, ViewCamera, BACKGROUND};
use memocc_core::tsdf::TsdfConfig;
use memocc_core::{GridSpec, MapperConfig, Pose, Weights};
use memocc_gpu::render::{MapRenderer, Offscreen, RenderTarget, Scene, Trajectory, UploadedMap, DEPTH_FORMAT, OFFSCREEN_FORMAT};
use memocc_gpu::{Context, GpuMapper, GpuTsdf};
use support::*;

const SIZE: (u32, u32) = (160, 120);

/// A 24 x 20 x 10 map at 0.1 m with every kind of voxel: a floor (1), a wall (2), a box
/// (5), a column of "occupied, class unknown" (K+1 = 7), a voxel floating above the
/// rest, free air, and a never-observed block.
fn known_map() -> (GridSpec, Vec<u8>) {
    let grid = GridSpec { min: [-1.2, -1.0, 0.0], voxel: 0.1, dims: [24, 20, 10] };
    let mut labels = vec![0u8; grid.voxel_count()];
    for x in 0..24 {
        for y in 0..20 {
            for z in 0..10 {
                let label = match (x, y, z) {
                    (20.., _, _) => 255,
                    (_, _, 0) => 1,
                    (_, 19, ..8) => 2,
                    (8..12, 6..10, 1..4) => 5,
                    (3, 3, 1..6) => 7,
                    (15, 8, 7) => 3,
                    _ => 0,
                };
                labels[grid.voxel_index(x, y, z)] = label;
            }
        }
    }
    (grid, labels)
}

/// Pixels whose colour matches within 2 per channel, and the largest difference in
/// view depth (metres) among pixels both draw.
fn compare(camera: &ViewCamera, gpu: &Picture, cpu: &Picture) -> (f64, f32) {
    let mut same = 0;
    let mut depth_error = 0.0f32;
    for i in 0..gpu.rgba.len() {
        let close = (0..4).all(|c| (gpu.rgba[i][c] as i32 - cpu.rgba[i][c] as i32).abs() <= 2);
        same += close as usize;
        if close && gpu.depth[i] < 1.0 && cpu.depth[i] < 1.0 {
            depth_error = depth_error.max((camera.linear_depth(gpu.depth[i]) - camera.linear_depth(cpu.depth[i])).abs());
        }
    }
    (same as f64 / gpu.rgba.len() as f64, depth_error)
}

/// With MEMOCC_TEST_PICTURES=DIR, the test's pictures as PNG, to look at.
fn keep(name: &str, p: &Picture) {
    if let Ok(dir) = std::env::var("MEMOCC_TEST_PICTURES") {
        let bytes: Vec<u8> = p.rgba.iter().flatten().copied().collect();
        image::RgbaImage::from_raw(p.size.0, p.size.1, bytes).unwrap().save(std::path::Path::new(&dir).join(format!("{name}.png"))).unwrap();
    }
}

fn drawn_pixels(p: &Picture) -> usize {
    p.rgba.iter().filter(|&&c| c != BACKGROUND).count()
}

#[test]
fn cubes_match_the_cpu_ray_cast_of_the_same_map() {
    let Some(ctx) = gpu() else { return };
    let (grid, labels) = known_map();
    let map = UploadedMap::new(&ctx, grid, &labels).unwrap();
    let mut renderer = MapRenderer::new(&ctx, OFFSCREEN_FORMAT, 6).unwrap();
    let palette = Palette::classes(6);
    let offscreen = Offscreen::new(&ctx, SIZE);
    let (min, max) = grid_bounds(&grid);
    let aspect = SIZE.0 as f32 / SIZE.1 as f32;
    let cameras = [
        ViewCamera::overview(min, max, aspect),
        ViewCamera::look_at(Vec3::new(1.9, 1.6, 0.55), Vec3::new(-0.2, 0.0, 0.2), 50.0, aspect, 0.1, 8.0),
        // Straight down: the camera's up becomes +y.
        ViewCamera::look_at(Vec3::new(0.0, 0.0, 3.0), Vec3::new(0.0, 0.0, 0.0), 50.0, aspect, 0.5, 5.0),
    ];
    let mut cut = RenderStyle::for_grid(&grid);
    cut.clip_z = 0.5; // hides the floating voxel and the column's top
    for (i, camera) in cameras.iter().enumerate() {
        for style in [RenderStyle::for_grid(&grid), cut] {
            let scene = Scene { voxels: Some(map.source()), ..Default::default() };
            let gpu = offscreen.draw(&mut renderer, camera, &style, &scene).unwrap();
            let cpu = render_voxels(&grid, &labels, &palette, &style, camera, SIZE, BACKGROUND);
            keep(&format!("cubes-{i}-clip{}-gpu", style.clip_z), &gpu);
            keep(&format!("cubes-{i}-clip{}-cpu", style.clip_z), &cpu);
            let (same, depth_error) = compare(camera, &gpu, &cpu);
            assert!(drawn_pixels(&cpu) > SIZE.0 as usize * SIZE.1 as usize / 5, "camera {i} sees too little of the map");
            assert!(same >= 0.99, "camera {i}, clip {}: {:.2} % of pixels match the ray cast", style.clip_z, 100.0 * same);
            assert!(depth_error < 2e-3, "camera {i}: depth differs by {depth_error} m");
        }
    }
    // The cut is visible: the floating voxel's class is drawn without it, not with it.
    let class3 = |p: &Picture| p.rgba.iter().filter(|c| c[..3] == palette.colours[3][..3]).count();
    let scene = Scene { voxels: Some(map.source()), ..Default::default() };
    let top = ViewCamera::look_at(Vec3::new(0.3, -0.2, 3.0), Vec3::new(0.3, -0.2, 0.0), 50.0, aspect, 0.5, 5.0);
    let whole = offscreen.draw(&mut renderer, &top, &RenderStyle::for_grid(&grid), &scene).unwrap();
    let clipped = offscreen.draw(&mut renderer, &top, &cut, &scene).unwrap();
    assert!(class3(&whole) > 20 && class3(&clipped) == 0, "{} / {} pixels of class 3", class3(&whole), class3(&clipped));
}

/// Frames of the test room, mapped on the GPU into a pool whose slots follow the order
/// the bricks were first seen in.
fn mapped_room(ctx: &Context) -> GpuMapper {
    let config = MapperConfig::new(room_grid(), ROOM_CLASSES, Weights::prior(ROOM_CLASSES as usize + 2));
    let mut mapper = GpuMapper::new(ctx, config).unwrap();
    let (room, mut rng) = (Room::new(), Rng(5));
    // A first view of one wall only: later bricks take slots out of brick order.
    let corner = look_at([-1.4, 0.0, 1.0], [-1.9, 0.0, 1.0]);
    for pose in std::iter::once(corner).chain(orbit(5)) {
        mapper.integrate(&render(&room, pose, &RenderOptions { depth_sigma: 0.005, ..Default::default() }, &mut rng)).unwrap();
    }
    mapper
}

/// The test room at 5 cm: 10 x 10 x 6 bricks.
fn room_grid() -> GridSpec {
    GridSpec { min: [-2.0, -2.0, -0.2], voxel: 0.05, dims: [80, 80, 48] }
}

/// Labels by voxel id (slot-major) from the grid-order labels and the table.
fn labels_by_id(slots: &SlotTable, dense: &[u8]) -> Vec<u8> {
    let grid = *slots.grid();
    let mut by_id = vec![255u8; slots.voxels()];
    for (id, c) in slots.allocated_voxels() {
        by_id[id] = dense[grid.voxel_index(c[0], c[1], c[2])];
    }
    by_id
}

#[test]
fn visible_list_matches_its_twin_on_a_sparse_pool() {
    let Some(ctx) = gpu() else { return };
    let mapper = mapped_room(&ctx);
    let slots = mapper.read_slots().unwrap();
    let full = memocc_core::cpu::active_bricks::brick_count(&room_grid()) as u32;
    assert!(slots.count < full || slots.slot_of.iter().enumerate().any(|(b, &s)| s != b as u32), "the pool should be sparse or out of brick order");
    let by_id = labels_by_id(&slots, &mapper.read_labels().unwrap());
    let mut renderer = MapRenderer::new(&ctx, OFFSCREEN_FORMAT, ROOM_CLASSES).unwrap();
    for clip_z in [f32::INFINITY, 0.9] {
        let style = RenderStyle { clip_z, ..RenderStyle::for_grid(&room_grid()) };
        let gpu = renderer.visible_voxels(&mapper.voxel_source(), &style).unwrap();
        let cpu = render_visible(&slots, &by_id, clip_z);
        assert!(cpu.len() > 100, "{} visible voxels", cpu.len());
        assert_eq!(gpu, cpu, "clip {clip_z}");
    }
}

#[test]
fn mapper_buffers_draw_into_the_hosts_own_texture() {
    let Some(_) = gpu() else { return };
    // The host's device, target texture (sRGB, as a window's swapchain) and encoder.
    let (device, queue) = pollster::block_on(async {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let adapter = instance.request_adapter(&wgpu::RequestAdapterOptions::default()).await.unwrap();
        adapter.request_device(&wgpu::DeviceDescriptor { label: Some("host renderer"), ..Default::default() }).await.unwrap()
    });
    let ctx = Context::from_device(device.clone(), queue.clone());
    let mapper = mapped_room(&ctx);
    let format = wgpu::TextureFormat::Rgba8UnormSrgb;
    let texture = |format, label| {
        device.create_texture(&wgpu::TextureDescriptor {
            label: Some(label),
            size: wgpu::Extent3d { width: SIZE.0, height: SIZE.1, depth_or_array_layers: 1 },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
            view_formats: &[],
        })
    };
    let (color, depth) = (texture(format, "host colour"), texture(DEPTH_FORMAT, "host depth"));
    let (color_view, depth_view) = (color.create_view(&Default::default()), depth.create_view(&Default::default()));
    let mut renderer = MapRenderer::new(&ctx, format, ROOM_CLASSES).unwrap();
    let grid = room_grid();
    let (min, max) = grid_bounds(&grid);
    let camera = ViewCamera::overview(min, max, SIZE.0 as f32 / SIZE.1 as f32);
    let style = RenderStyle { clip_z: 1.0, ..RenderStyle::for_grid(&grid) }; // walls cut to look in
    let mut encoder = device.create_command_encoder(&Default::default());
    let target = RenderTarget { color: &color_view, depth: &depth_view, clear: Some(wgpu::Color::WHITE) };
    renderer.draw(&mut encoder, &target, &camera, &style, &Scene { voxels: Some(mapper.voxel_source()), ..Default::default() }).unwrap();
    queue.submit([encoder.finish()]);

    // The host reads its texture (sRGB bytes) with its own copy.
    let pitch = (4 * SIZE.0).div_ceil(256) * 256;
    let buffer = device.create_buffer(&wgpu::BufferDescriptor {
        label: None,
        size: (pitch * SIZE.1) as u64,
        usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
        mapped_at_creation: false,
    });
    let mut encoder = device.create_command_encoder(&Default::default());
    encoder.copy_texture_to_buffer(
        color.as_image_copy(),
        wgpu::TexelCopyBufferInfo { buffer: &buffer, layout: wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(pitch), rows_per_image: None } },
        wgpu::Extent3d { width: SIZE.0, height: SIZE.1, depth_or_array_layers: 1 },
    );
    queue.submit([encoder.finish()]);
    buffer.slice(..).map_async(wgpu::MapMode::Read, |r| r.unwrap());
    device.poll(wgpu::PollType::wait_indefinitely()).unwrap();
    let bytes = buffer.slice(..).get_mapped_range().unwrap().to_vec();
    let rgba: Vec<[u8; 4]> = bytes.chunks(pitch as usize).flat_map(|row| row[..4 * SIZE.0 as usize].chunks(4).map(|c| [c[0], c[1], c[2], c[3]]).collect::<Vec<_>>()).collect();

    // The same view from the labels read back afterwards, by the CPU reference: the
    // sRGB texture holds the reference's bytes (within rounding of the encode).
    let labels = mapper.read_labels().unwrap();
    let cpu = render_voxels(&grid, &labels, &Palette::classes(ROOM_CLASSES), &style, &camera, SIZE, BACKGROUND);
    let same = rgba.iter().zip(&cpu.rgba).filter(|(a, b)| (0..3).all(|c| (a[c] as i32 - b[c] as i32).abs() <= 3)).count();
    let drawn = cpu.rgba.iter().filter(|&&c| c != BACKGROUND).count();
    assert!(drawn > 2000, "{drawn} pixels of map");
    assert!(same as f64 >= 0.99 * rgba.len() as f64, "{same} of {} pixels match", rgba.len());
}

/// A floor at z = 0 seen from four cameras above it, fused into a TSDF on the device.
fn plane_tsdf(ctx: &Context) -> GpuTsdf {
    let room = Room { boxes: vec![SceneBox { min: [-1.0, -1.0, -0.3], max: [1.0, 1.0, 0.0], label: 1 }] };
    let mut tsdf = GpuTsdf::new(ctx, TsdfConfig { voxel: 0.04, trunc: 0.12, ..TsdfConfig::default() }).unwrap();
    let mut rng = Rng(1);
    for eye in [[0.0, -0.3, 1.4], [0.4, 0.2, 1.2], [-0.4, 0.3, 1.3], [0.1, 0.4, 1.5]] {
        let mut frame = render(&room, look_at(eye, [0.0, 0.0, 0.0]), &RenderOptions { width: 160, height: 120, ..Default::default() }, &mut rng);
        // Colour registered to depth: a gradient, so the mesh's fused colours vary.
        let rgb = (0..160 * 120).flat_map(|i| [(i % 160) as u8 + 60, (i / 160) as u8 + 80, 150]).collect();
        frame.color = Some(memocc_core::ColorImage { width: 160, height: 120, intrinsics: frame.intrinsics, color_from_depth: Pose::IDENTITY, rgb });
        tsdf.integrate(&frame, &Pose::IDENTITY).unwrap();
    }
    tsdf
}

fn plane_camera() -> ViewCamera {
    ViewCamera::look_at(Vec3::new(0.3, -1.6, 1.2), Vec3::ZERO, 50.0, SIZE.0 as f32 / SIZE.1 as f32, 0.1, 6.0)
}

#[test]
fn mesh_mode_draws_a_plane_where_it_is() {
    let Some(ctx) = gpu() else { return };
    // The TSDF's mesh stays on the device.
    let mesh = plane_tsdf(&ctx).device_mesh().unwrap().expect("a mesh");
    let mut renderer = MapRenderer::new(&ctx, OFFSCREEN_FORMAT, 1).unwrap();
    let offscreen = Offscreen::new(&ctx, SIZE);
    let camera = plane_camera();
    let style = RenderStyle { mesh_colours: MeshColours::Fused, ..RenderStyle::for_grid(&Room::grid()) };
    let picture = offscreen.draw(&mut renderer, &camera, &style, &Scene { mesh: Some(&mesh), ..Default::default() }).unwrap();
    keep("mesh-plane", &picture);

    let (mut inside, mut outside) = (0, 0);
    for y in 0..SIZE.1 {
        for x in 0..SIZE.0 {
            let i = (y * SIZE.0 + x) as usize;
            let (o, d) = camera.pixel_ray(x, y, SIZE);
            let t = -o.z / d.z;
            let hit = o + t * d;
            let drawn = picture.depth[i] < 1.0;
            if t > 0.0 && hit.x.abs() < 0.5 && hit.y.abs() < 0.5 {
                // Well inside what the cameras saw: the surface, within a TSDF voxel.
                assert!(drawn, "pixel ({x}, {y}) should show the plane at {hit}");
                let p = camera.eye() + d * (camera.linear_depth(picture.depth[i]) / d.dot(camera.view.inverse().transform_vector3(-Vec3::Z)));
                assert!(p.z.abs() < 0.04, "pixel ({x}, {y}) draws z = {}", p.z);
                inside += 1;
            } else if !(t > 0.0 && hit.x.abs() < 1.3 && hit.y.abs() < 1.3) {
                // Where no plane is, the background.
                assert!(!drawn && picture.rgba[i] == BACKGROUND, "pixel ({x}, {y}) draws where nothing is");
                outside += 1;
            }
        }
    }
    assert!(inside > 2000 && outside > 1000, "{inside} pixels on the plane, {outside} off it");
}

#[test]
fn mesh_and_trajectory_match_their_cpu_references() {
    let Some(ctx) = gpu() else { return };
    let tsdf = plane_tsdf(&ctx);
    let (device_mesh, mesh) = (tsdf.device_mesh().unwrap().expect("a mesh"), tsdf.mesh().unwrap());
    let mut renderer = MapRenderer::new(&ctx, OFFSCREEN_FORMAT, 1).unwrap();
    let offscreen = Offscreen::new(&ctx, SIZE);
    let camera = plane_camera();
    let style = RenderStyle { mesh_colours: MeshColours::Fused, line_colour: [255, 0, 255], ..RenderStyle::for_grid(&Room::grid()) };
    let gpu_mesh = offscreen.draw(&mut renderer, &camera, &style, &Scene { mesh: Some(&device_mesh), ..Default::default() }).unwrap();
    let cpu_mesh = render_mesh(&mesh, &camera, SIZE, BACKGROUND);
    keep("mesh-gpu", &gpu_mesh);
    keep("mesh-cpu", &cpu_mesh);
    let (same, depth_error) = compare(&camera, &gpu_mesh, &cpu_mesh);
    assert!(drawn_pixels(&cpu_mesh) > 2000, "the reference draws the plane");
    assert!(same >= 0.98 && depth_error < 0.01, "mesh: {:.2} % of pixels agree, depth within {depth_error} m", 100.0 * same);

    // A path over the plane that dips below it (that part hidden by the depth test).
    let path = [[-0.6, -0.6, 0.3], [0.6, -0.4, 0.5], [0.4, 0.5, -0.6], [-0.5, 0.5, 0.4]];
    let trajectory = Trajectory::new(&ctx, &path);
    let gpu = offscreen.draw(&mut renderer, &camera, &style, &Scene { mesh: Some(&device_mesh), trajectory: Some(&trajectory), ..Default::default() }).unwrap();
    let mut cpu = cpu_mesh.clone();
    render_lines(&path, style.line_colour, &camera, &mut cpu);
    let mut unhidden = Picture { rgba: vec![BACKGROUND; cpu.rgba.len()], depth: vec![1.0; cpu.depth.len()], ..cpu.clone() };
    render_lines(&path, style.line_colour, &camera, &mut unhidden);
    keep("lines-gpu", &gpu);
    keep("lines-cpu", &cpu);
    let line = |p: &Picture, x: i64, y: i64| x >= 0 && y >= 0 && x < SIZE.0 as i64 && y < SIZE.1 as i64 && p.rgba[(y * SIZE.0 as i64 + x) as usize] == [255, 0, 255, 255];
    let near = |p: &Picture, x: i64, y: i64| (-1..=1).any(|dy| (-1..=1).any(|dx| line(p, x + dx, y + dy)));
    let (mut drawn, mut unmatched) = ([0usize; 2], [0usize; 2]);
    for y in 0..SIZE.1 as i64 {
        for x in 0..SIZE.0 as i64 {
            for (k, (a, b)) in [(&gpu, &cpu), (&cpu, &gpu)].into_iter().enumerate() {
                if line(a, x, y) {
                    drawn[k] += 1;
                    unmatched[k] += !near(b, x, y) as usize;
                }
            }
        }
    }
    let hidden = (0..cpu.rgba.len()).filter(|&i| unhidden.rgba[i] != BACKGROUND && cpu.rgba[i] != [255, 0, 255, 255]).count();
    assert!(drawn[1] > 100 && hidden > 20, "{} line pixels, {hidden} hidden by the plane", drawn[1]);
    for k in 0..2 {
        assert!(unmatched[k] * 50 <= drawn[k], "{} of {} line pixels have none of the other's within a pixel", unmatched[k], drawn[k]);
    }
}
