//! Hand-run probe of what a storage access costs on the adapter (not a test, not a
//! benchmark of memocc): the measurements behind docs/ARCHITECTURE.md section 10.
//!   cargo run --release --example storage_probe
//! Each kernel runs 262,144 invocations of 8 read-modify-writes (three of three arrays
//! of 1 Mi floats, cache-resident; most taken) and prints the best of six submissions:
//! storage buffers against r32float read-write storage textures, a branch that no lane
//! takes against one most lanes take, and a sampled texture's `textureLoad` against a
//! read-only storage texture's.

use std::time::Instant;

use memocc_gpu::Context;

const BODY: &str = "
    let i = g.x;
    var j = i & 262143u;
    for (var k = 0u; k < 8u; k++) {
        if (GUARD) {
            UPDATE
        }
        j = (j + 2368u) & 262143u;
    }";

const BUFFERS: &str = "
@group(0) @binding(0) var<storage, read_write> a: array<f32>;
@group(0) @binding(1) var<storage, read_write> b: array<f32>;
@group(0) @binding(2) var<storage, read_write> c: array<f32>;
@group(0) @binding(3) var<storage, read> flag: array<u32>;";

const BUFFER_UPDATE: &str = "let w = b[j];
            a[j] = (w * a[j] + 0.5) / (w + 1.0);
            b[j] = w + 1.0;
            c[j] = c[j] + 1.0;";

const TEXTURES: &str = "
@group(0) @binding(0) var a: texture_storage_2d<r32float, read_write>;
@group(0) @binding(1) var b: texture_storage_2d<r32float, read_write>;
@group(0) @binding(2) var c: texture_storage_2d<r32float, read_write>;
@group(0) @binding(3) var<storage, read> flag: array<u32>;";

const TEXTURE_UPDATE: &str = "let p = vec2<u32>(j & 2047u, j >> 11u);
            let w = textureLoad(b, p).x;
            textureStore(a, p, vec4<f32>((w * textureLoad(a, p).x + 0.5) / (w + 1.0)));
            textureStore(b, p, vec4<f32>(w + 1.0));
            textureStore(c, p, vec4<f32>(textureLoad(c, p).x + 1.0));";

// Loads only, into a buffer: sampled against read-only storage textures.
const SAMPLED: &str = "
@group(0) @binding(0) var<storage, read_write> a: array<f32>;
@group(0) @binding(1) var b: texture_2d<f32>;
@group(0) @binding(3) var<storage, read> flag: array<u32>;";

const SAMPLED_UPDATE: &str = "a[j] = textureLoad(b, vec2<u32>(j & 2047u, j >> 11u), 0).x + 1.0;";

const READ_ONLY: &str = "
@group(0) @binding(0) var<storage, read_write> a: array<f32>;
@group(0) @binding(1) var b: texture_storage_2d<r32float, read>;
@group(0) @binding(3) var<storage, read> flag: array<u32>;";

const READ_ONLY_UPDATE: &str = "a[j] = textureLoad(b, vec2<u32>(j & 2047u, j >> 11u)).x + 1.0;";

fn numbered(resources: Vec<wgpu::BindingResource<'_>>) -> Vec<(u32, wgpu::BindingResource<'_>)> {
    resources.into_iter().enumerate().map(|(i, r)| (i as u32, r)).collect()
}

fn kernel(bindings: &str, guard: &str, update: &str) -> String {
    let body = BODY.replace("GUARD", guard).replace("UPDATE", update);
    format!("{bindings}\n@compute @workgroup_size(64)\nfn main(@builtin(global_invocation_id) g: vec3<u32>) {{\n    let f = flag[0];{body}\n}}")
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let ctx = Context::headless()?;
    println!("device: {}", ctx.describe());
    let d = &ctx.device;
    let words = 1u64 << 20;
    let buffer = || d.create_buffer(&wgpu::BufferDescriptor { label: None, size: words * 4, usage: wgpu::BufferUsages::STORAGE, mapped_at_creation: false });
    let usage = wgpu::TextureUsages::STORAGE_BINDING | wgpu::TextureUsages::TEXTURE_BINDING;
    let size = wgpu::Extent3d { width: 2048, height: 512, depth_or_array_layers: 1 };
    let texture = || {
        let desc = wgpu::TextureDescriptor { label: None, size, mip_level_count: 1, sample_count: 1, dimension: wgpu::TextureDimension::D2, format: wgpu::TextureFormat::R32Float, usage, view_formats: &[] };
        d.create_texture(&desc).create_view(&Default::default())
    };
    let (buffers, views, flag) = ([buffer(), buffer(), buffer()], [texture(), texture(), texture()], buffer());
    let time = |source: &str, resources: Vec<(u32, wgpu::BindingResource<'_>)>| -> f64 {
        let module = d.create_shader_module(wgpu::ShaderModuleDescriptor { label: None, source: wgpu::ShaderSource::Wgsl(source.into()) });
        let pipeline = d.create_compute_pipeline(&wgpu::ComputePipelineDescriptor { label: None, layout: None, module: &module, entry_point: Some("main"), compilation_options: Default::default(), cache: None });
        let entries: Vec<_> = resources.into_iter().map(|(binding, resource)| wgpu::BindGroupEntry { binding, resource }).collect();
        let group = d.create_bind_group(&wgpu::BindGroupDescriptor { label: None, layout: &pipeline.get_bind_group_layout(0), entries: &entries });
        (0..6)
            .map(|_| {
                let start = Instant::now();
                let mut encoder = d.create_command_encoder(&Default::default());
                {
                    let mut pass = encoder.begin_compute_pass(&Default::default());
                    pass.set_pipeline(&pipeline);
                    pass.set_bind_group(0, &group, &[]);
                    pass.dispatch_workgroups(4096, 1, 1);
                }
                ctx.queue.submit([encoder.finish()]);
                d.poll(wgpu::PollType::wait_indefinitely()).expect("the device waits");
                start.elapsed().as_secs_f64() * 1e3
            })
            .fold(f64::INFINITY, f64::min)
    };
    let all_buffers = || numbered(buffers.iter().chain([&flag]).map(|b| b.as_entire_binding()).collect());
    let all_textures = || numbered(views.iter().map(wgpu::BindingResource::TextureView).chain([flag.as_entire_binding()]).collect());
    let one_texture = || vec![(0, buffers[0].as_entire_binding()), (1, wgpu::BindingResource::TextureView(&views[1])), (3, flag.as_entire_binding())];
    let taken = "((j ^ k) & 3u) != 0u";
    let never = "j == f + 1000000u"; // never true (flag is 0), which the compiler cannot know
    let rows = [
        ("storage buffers, 3/4 of the branches taken", time(&kernel(BUFFERS, taken, BUFFER_UPDATE), all_buffers())),
        ("storage buffers, no branch taken", time(&kernel(BUFFERS, never, BUFFER_UPDATE), all_buffers())),
        ("read-write storage textures, 3/4 taken", time(&kernel(TEXTURES, taken, TEXTURE_UPDATE), all_textures())),
        ("sampled texture loads, all taken", time(&kernel(SAMPLED, "true", SAMPLED_UPDATE), one_texture())),
        ("read-only storage texture loads, all taken", time(&kernel(READ_ONLY, "true", READ_ONLY_UPDATE), one_texture())),
    ];
    for (what, ms) in rows {
        println!("{what:46} {ms:7.2} ms");
    }
    // What a dispatch costs with nearly nothing in it: one workgroup writing a word, 40
    // times in one submission, as one compute pass each (a mapper's frame records ~20).
    let tiny = "@group(0) @binding(0) var<storage, read_write> a: array<f32>;\n@compute @workgroup_size(64)\nfn main(@builtin(global_invocation_id) g: vec3<u32>) { a[g.x] = 1.0; }";
    let module = d.create_shader_module(wgpu::ShaderModuleDescriptor { label: None, source: wgpu::ShaderSource::Wgsl(tiny.into()) });
    let pipeline = d.create_compute_pipeline(&wgpu::ComputePipelineDescriptor { label: None, layout: None, module: &module, entry_point: Some("main"), compilation_options: Default::default(), cache: None });
    let group = d.create_bind_group(&wgpu::BindGroupDescriptor { label: None, layout: &pipeline.get_bind_group_layout(0), entries: &[wgpu::BindGroupEntry { binding: 0, resource: buffers[0].as_entire_binding() }] });
    for (what, passes) in [("a nearly empty dispatch, one pass each", true), ("a nearly empty dispatch, all in one pass", false)] {
        let per_dispatch = (0..6)
            .map(|_| {
                let start = Instant::now();
                let mut encoder = d.create_command_encoder(&Default::default());
                let dispatch = |p: &mut wgpu::ComputePass<'_>| {
                    p.set_pipeline(&pipeline);
                    p.set_bind_group(0, &group, &[]);
                    p.dispatch_workgroups(1, 1, 1);
                };
                if passes {
                    for _ in 0..40 {
                        dispatch(&mut encoder.begin_compute_pass(&Default::default()));
                    }
                } else {
                    let mut pass = encoder.begin_compute_pass(&Default::default());
                    (0..40).for_each(|_| dispatch(&mut pass));
                }
                ctx.queue.submit([encoder.finish()]);
                d.poll(wgpu::PollType::wait_indefinitely()).expect("the device waits");
                start.elapsed().as_secs_f64() * 1e3 / 40.0
            })
            .fold(f64::INFINITY, f64::min);
        println!("{what:46} {per_dispatch:7.3} ms");
    }
    Ok(())
}
