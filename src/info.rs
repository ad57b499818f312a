//! `memocc info`.

use anyhow::Result;

pub fn run() -> Result<()> {
    let adapters = pollster::block_on(memocc_gpu::adapters());
    println!("adapters wgpu sees:");
    if adapters.is_empty() {
        println!("  none");
    }
    for a in &adapters {
        let i = a.get_info();
        println!("  {} ({:?}, {:?}, driver {} {})", i.name, i.backend, i.device_type, i.driver, i.driver_info);
    }
    let ctx = match memocc_gpu::Context::headless() {
        Ok(ctx) => ctx,
        Err(e) => {
            println!("memocc would use: nothing ({e}); the CPU backend still works");
            return Ok(());
        }
    };
    let info = ctx.adapter_info.clone().expect("headless contexts know their adapter");
    let limits = ctx.device.limits();
    let mib = |b: u64| b as f64 / (1024.0 * 1024.0);
    println!("memocc uses: {}", info.name);
    println!("  backend:                     {:?}", info.backend);
    println!("  device type:                 {:?}", info.device_type);
    println!("  software:                    {}", if ctx.is_software() { "yes (CPU emulation: expect CPU-like speed)" } else { "no" });
    println!("  max storage binding:         {:.0} MiB", mib(limits.max_storage_buffer_binding_size));
    println!("  max buffer:                  {:.0} MiB", mib(limits.max_buffer_size));
    println!("  storage buffers per stage:   {}", limits.max_storage_buffers_per_shader_stage);
    println!("  storage textures per stage:  {}", limits.max_storage_textures_per_shader_stage);
    println!("  workgroups per dimension:    {}", limits.max_compute_workgroups_per_dimension);
    println!("  invocations per workgroup:   {}", limits.max_compute_invocations_per_workgroup);
    println!("  workgroup memory:            {} KiB", limits.max_compute_workgroup_storage_size / 1024);
    println!("  subgroup size:               {}..{}", info.subgroup_min_size, info.subgroup_max_size);
    // The grid memocc can hold densely: the largest per-voxel buffer is C planes of f32.
    let c = 82u64;
    println!("  largest dense grid at C = {c}: {:.1} M voxels", limits.max_storage_buffer_binding_size as f64 / (4 * c) as f64 / 1e6);
    Ok(())
}
