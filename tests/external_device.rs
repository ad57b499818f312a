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

    // The host copies the accessor's buffers with its own encoder and maps them: the
    // labels by voxel id, and the brick pool's slot table that gives the ids.
    let (labels, layout) = mapper.labels_buffer();
    assert_eq!((layout.grid, layout.channels, layout.element), (Room::grid(), 1, Element::LabelU8Packed));
    // One byte per voxel id, four to a u32 word.
    let size = layout.voxels.div_ceil(4) as u64 * 4;
    assert_eq!(labels.size(), size);
    let host_view = host_read(&device, &queue, labels, 0, size);
    let (lists, table_start) = mapper.slot_table_buffer();
    let g = layout.grid;
    let nb = g.dims.map(|d| d.div_ceil(8));
    let table = host_read(&device, &queue, lists, table_start, 4 * (nb[0] * nb[1] * nb[2]) as u64);

    // Voxel (x, y, z): slot of its brick, id slot * 512 + (lx * 8 + ly) * 8 + lz; id i is
    // byte i % 4 of word i / 4, least significant first; no slot: never observed.
    let mut host_labels = vec![0u8; g.voxel_count()];
    for x in 0..g.dims[0] {
        for y in 0..g.dims[1] {
            for z in 0..g.dims[2] {
                let slot = table[(((x / 8) * nb[1] + y / 8) * nb[2] + z / 8) as usize];
                let id = (slot as usize) * 512 + (((x % 8) * 8 + y % 8) * 8 + z % 8) as usize;
                host_labels[g.voxel_index(x, y, z)] = if slot == u32::MAX { 255 } else { (host_view[id / 4] >> (8 * (id % 4))) as u8 };
            }
        }
    }
    assert!(table.contains(&u32::MAX) || table.iter().all(|&s| (s as usize) < layout.voxels / 512), "slots index the pool");
    assert_eq!(host_labels, mapper.read_labels().unwrap(), "accessor buffer and read_labels disagree");
    let same = host_labels.iter().zip(reference.read_labels()).filter(|(a, b)| **a == *b).count();
    assert!(same as f64 >= 0.999 * host_labels.len() as f64, "GPU on the host's device vs CPU: {same} of {} agree", host_labels.len());
    assert!(host_labels.iter().any(|&l| (1..=ROOM_CLASSES as u8).contains(&l)), "the map must hold some classes");
    let (confidence, layout) = mapper.confidence_buffer();
    // N f32 from the start of the buffer (the log-odds of `logodds` follow them).
    assert!(confidence.size() >= layout.voxels as u64 * 4 && layout.element == Element::F32);
}

/// `size` bytes of `buffer` from `offset`, copied and mapped by the host's own calls.
fn host_read(device: &wgpu::Device, queue: &wgpu::Queue, buffer: &wgpu::Buffer, offset: u64, size: u64) -> Vec<u32> {
    let staging = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("host staging"),
        size,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut encoder = device.create_command_encoder(&Default::default());
    encoder.copy_buffer_to_buffer(buffer, offset, &staging, 0, size);
    queue.submit([encoder.finish()]);
    staging.slice(..).map_async(wgpu::MapMode::Read, |r| r.unwrap());
    device.poll(wgpu::PollType::wait_indefinitely()).unwrap();
    let words = bytemuck::cast_slice(&staging.slice(..).get_mapped_range().unwrap()).to_vec();
    words
}
