// Bank pass, per (channel, cell) (CPU twin: memocc_core::cpu::pool): masked average
// pooling of C voxel planes onto a coarse cell grid, for a frame's key (observation x
// weighted by v over 4x4x2 cells) and for the token F_E(h) (memory by 4 per axis).
// Voxel i of an axis of n belongs to cell floor(i * o / n); sums run in grid order.

// ResampleParams: shaders/prelude.wgsl.

const NO_WEIGHT: u32 = 0xffffffffu; // memocc_core::cpu::pool::NO_WEIGHT

@group(0) @binding(1) var<uniform> rp: ResampleParams;
@group(0) @binding(2) var<storage, read> src: array<f32>;
@group(0) @binding(3) var<storage, read_write> dst: array<f32>;

// First voxel of cell j of o cells over n voxels: ceil(j n / o) (cpu::pool::cell_start).
fn cell_start(j: u32, n: u32, o: u32) -> u32 {
    return (j * n + o - 1u) / o;
}

@compute @workgroup_size(WG)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
        @builtin(local_invocation_index) local: u32) {
    let t = thread_index(wg, num_wg, local);
    let m = rp.coarse.w;
    if (t >= rp.planes.x * m) {
        return;
    }
    let k = t / m;
    let cell = t % m;
    let o = rp.coarse.xyz;
    let fine = rp.fine.xyz;
    let n = rp.fine.w;
    let c = vec3<u32>(cell / (o.y * o.z), (cell / o.z) % o.y, cell % o.z);
    var sum = 0.0;
    var weight = 0.0;
    for (var ix = cell_start(c.x, fine.x, o.x); ix < cell_start(c.x + 1u, fine.x, o.x); ix++) {
        for (var iy = cell_start(c.y, fine.y, o.y); iy < cell_start(c.y + 1u, fine.y, o.y); iy++) {
            for (var iz = cell_start(c.z, fine.z, o.z); iz < cell_start(c.z + 1u, fine.z, o.z); iz++) {
                let voxel = fine_index(rp, vec3<u32>(ix, iy, iz));
                var w = 1.0;
                if (rp.planes.y != NO_WEIGHT) {
                    w = src[rp.planes.y * n + voxel];
                }
                sum += w * src[k * n + voxel];
                weight += w;
            }
        }
    }
    var value = 0.0;
    if (weight > 0.0) {
        value = sum / weight;
    }
    dst[rp.planes.z + t] = value;
}
