//! One compute pipeline per pass, each from `shaders/prelude.wgsl` + `shaders/NAME.wgsl`
//! (the pair build.rs validates), with an explicit bind group layout.

use memocc_core::params::WORKGROUP_SIZE;

macro_rules! shader_source {
    ($name:literal) => {
        concat!(
            include_str!("../../../shaders/prelude.wgsl"),
            "\n",
            include_str!(concat!("../../../shaders/", $name, ".wgsl"))
        )
    };
}
pub(crate) use shader_source;

/// How a pass uses binding i (binding 0 is always the `Params` uniform).
#[derive(Clone, Copy)]
pub(crate) enum Access {
    Read,
    ReadWrite,
    /// A second uniform of the pass's own (the bank passes' `ResampleParams`).
    Uniform,
}

pub(crate) struct Pass {
    pub layout: wgpu::BindGroupLayout,
    pub pipeline: wgpu::ComputePipeline,
    pub label: &'static str,
}

impl Pass {
    pub(crate) fn new(device: &wgpu::Device, module: &wgpu::ShaderModule, label: &'static str, entry: &str, storage: &[Access]) -> Pass {
        let mut entries = vec![wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer { ty: wgpu::BufferBindingType::Uniform, has_dynamic_offset: false, min_binding_size: None },
            count: None,
        }];
        for (i, access) in storage.iter().enumerate() {
            let ty = match access {
                Access::Uniform => wgpu::BufferBindingType::Uniform,
                _ => wgpu::BufferBindingType::Storage { read_only: matches!(access, Access::Read) },
            };
            entries.push(wgpu::BindGroupLayoutEntry {
                binding: i as u32 + 1,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::Buffer { ty, has_dynamic_offset: false, min_binding_size: None },
                count: None,
            });
        }
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor { label: Some(label), entries: &entries });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some(label),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(label),
            layout: Some(&pipeline_layout),
            module,
            entry_point: Some(entry),
            compilation_options: Default::default(),
            cache: None,
        });
        Pass { layout, pipeline, label }
    }

    /// A bind group over `params` (binding 0) and the storage buffers in binding order.
    pub fn bind(&self, device: &wgpu::Device, params: &wgpu::Buffer, storage: &[&wgpu::Buffer]) -> wgpu::BindGroup {
        let mut entries = vec![wgpu::BindGroupEntry { binding: 0, resource: params.as_entire_binding() }];
        entries.extend(
            storage.iter().enumerate().map(|(i, b)| wgpu::BindGroupEntry { binding: i as u32 + 1, resource: b.as_entire_binding() }),
        );
        device.create_bind_group(&wgpu::BindGroupDescriptor { label: Some(self.label), layout: &self.layout, entries: &entries })
    }

    /// Record one dispatch of `threads` invocations, split over two dimensions past the
    /// 65,535-workgroup limit (shaders rebuild the 1-D id with `thread_index`).
    pub fn dispatch(&self, encoder: &mut wgpu::CommandEncoder, bind_group: &wgpu::BindGroup, threads: usize) {
        let groups = (threads as u32).div_ceil(WORKGROUP_SIZE).max(1);
        let x = groups.min(65_535);
        let y = groups.div_ceil(x);
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some(self.label), timestamp_writes: None });
        pass.set_pipeline(&self.pipeline);
        pass.set_bind_group(0, bind_group, &[]);
        pass.dispatch_workgroups(x, y, 1);
    }
}

pub(crate) struct Pipelines {
    pub splat: Pass,
    pub lift: Pass,
    pub gates_hidden: Pass,
    pub gates_conv: Pass,
    pub fuse: Pass,
    pub decode: Pass,
}

impl Pipelines {
    pub fn new(device: &wgpu::Device) -> Pipelines {
        use Access::{Read as R, ReadWrite as W};
        let module = |label: &'static str, source: &'static str| {
            device.create_shader_module(wgpu::ShaderModuleDescriptor { label: Some(label), source: wgpu::ShaderSource::Wgsl(source.into()) })
        };
        let splat = module("splat", shader_source!("splat"));
        let lift = module("lift", shader_source!("lift"));
        let gates = module("gates", shader_source!("gates"));
        let fuse = module("fuse", shader_source!("fuse"));
        let decode = module("decode", shader_source!("decode"));
        Pipelines {
            // depth, labels, values, hits
            splat: Pass::new(device, &splat, "splat", "main", &[R, R, R, W]),
            // depth, labels, values, hits, obs
            lift: Pass::new(device, &lift, "lift", "main", &[R, R, R, R, W]),
            // weights, obs, memory, confidence, hidden, gates
            gates_hidden: Pass::new(device, &gates, "gates.hidden", "hidden", &[R, R, R, R, W, W]),
            gates_conv: Pass::new(device, &gates, "gates.conv", "conv", &[R, R, R, R, W, W]),
            // obs, gates, memory, confidence, aux, ring, readout
            fuse: Pass::new(device, &fuse, "fuse", "main", &[R, R, W, W, W, W, W]),
            // weights, readout, confidence, aux, labels
            decode: Pass::new(device, &decode, "decode", "main", &[R, R, R, R, W]),
        }
    }
}
