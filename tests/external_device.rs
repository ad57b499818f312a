//! Embedding: a host application creates its own wgpu device, hands it to memocc, and
//! reads the label grid straight from the GPU buffer the accessor gives it.

mod support;

use memocc_core::{MapperConfig, Weights};
use memocc_gpu::{Context, Element, GpuMapper};
use support::*;

/// What a renderer would do: its own instance, adapter and device, no memocc code.
fn host_device() -> Option<(wgpu::Device, wgpu::Queue)> {
    gpu()?; // same skip/fail rule as every GPU test
    pollster::block_on(async {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let adapter = instance.request_adapter(&wgpu::RequestAdapterOptions::default()).await.ok()?;
        adapter.request_device(&wgpu::DeviceDescriptor { label: Some("host renderer"), ..Default::default() }).await.ok()
    })
}

#[test]
fn mapper_runs_on_a_device_the_host_created() {
    let Some((device, queue)) = host_device() else { return };
    let ctx = Context::from_device(device.clone(), queue.clone());
    let config = MapperConfig::new(Room::grid(), ROOM_CLASSES, Weights::prior(ROOM_CLASSES as usize + 2));
    let mut mapper = GpuMapper::new(&ctx, config.clone()).unwrap();
    let mut reference = memocc_core::CpuMapper::new(config).unwrap();
    let room = Room::new();
    let mut rng = Rng(2);
    for pose in orbit(6) {
        // Noisy depth, as sensors give it: noise-free renders of walls that sit exactly on
        // voxel faces put points on cell boundaries, where a GPU that fuses a*b+c (even
        // lavapipe does, at times) may pick the neighbouring voxel.
        let frame = render(&room, pose, &RenderOptions { depth_sigma: 0.005, ..Default::default() }, &mut rng);
        mapper.integrate(&frame).unwrap();
        reference.integrate(&frame).unwrap();
    }

    // The host copies the accessor's buffer with its own encoder and maps it.
    let (labels, layout) = mapper.labels_buffer();
    assert_eq!((layout.grid, layout.channels, layout.element), (Room::grid(), 1, Element::LabelU8Packed));
    // One byte per voxel, four to a u32 word.
    let size = layout.grid.voxel_count().div_ceil(4) as u64 * 4;
    assert_eq!(labels.size(), size);
    let staging = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("host staging"),
        size,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut encoder = device.create_command_encoder(&Default::default());
    encoder.copy_buffer_to_buffer(labels, 0, &staging, 0, size);
    queue.submit([encoder.finish()]);
    staging.slice(..).map_async(wgpu::MapMode::Read, |r| r.unwrap());
    device.poll(wgpu::PollType::wait_indefinitely()).unwrap();
    let host_view: Vec<u32> = bytemuck::cast_slice(&staging.slice(..).get_mapped_range().unwrap()).to_vec();

    // Voxel i is byte i % 4 of word i / 4, least significant first.
    let host_labels: Vec<u8> = (0..layout.grid.voxel_count()).map(|i| (host_view[i / 4] >> (8 * (i % 4))) as u8).collect();
    assert_eq!(host_labels, mapper.read_labels().unwrap(), "accessor buffer and read_labels disagree");
    let same = host_labels.iter().zip(reference.read_labels()).filter(|(a, b)| **a == *b).count();
    assert!(same as f64 >= 0.999 * host_labels.len() as f64, "GPU on the host's device vs CPU: {same} of {} agree", host_labels.len());
    assert!(host_labels.iter().any(|&l| (1..=ROOM_CLASSES as u8).contains(&l)), "the map must hold some classes");
    let (confidence, layout) = mapper.confidence_buffer();
    // N f32 from the start of the buffer (the log-odds of `logodds` follow them).
    assert!(confidence.size() >= layout.grid.voxel_count() as u64 * 4 && layout.element == Element::F32);
}
