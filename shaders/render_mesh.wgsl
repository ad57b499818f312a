// The TSDF's marching-cubes mesh (marching_cubes.wgsl's outputs, read in place): three
// vertices per triangle pulled through its indices, coloured by the fused colour or by
// the label of the semantic voxel the vertex lies in, lit by a headlight (both sides of
// a triangle, as a TSDF mesh has no inside). CPU twin: memocc_core::cpu::render_mesh (a
// ray cast per pixel, fused colours); the mesh test also checks a known plane.

@group(0) @binding(1) var<storage, read> render: RenderParams;
@group(0) @binding(2) var<storage, read> labels: array<u32>;
@group(0) @binding(3) var<storage, read> lists: array<u32>;
@group(0) @binding(6) var<storage, read> palette: array<u32>;
@group(0) @binding(7) var<storage, read> triangles: array<u32>;
@group(0) @binding(8) var<storage, read> positions: array<f32>;
@group(0) @binding(9) var<storage, read> normals: array<f32>;
@group(0) @binding(10) var<storage, read> colors: array<u32>;

struct MeshVertex {
    @builtin(position) position: vec4<f32>,
    @location(0) colour: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) world: vec3<f32>,
}

// The fused colour, or the label's where the vertex's semantic voxel has a class.
fn mesh_colour(p: vec3<f32>, fused: u32) -> vec3<f32> {
    let rgb = vec3<f32>(f32(fused & 0xFFu), f32((fused >> 8u) & 0xFFu), f32((fused >> 16u) & 0xFFu)) / 255.0;
    if (render.options.y == 0u) {
        return rgb;
    }
    let cell = voxel_cell_of_point(p);
    if (cell.x < 0) {
        return rgb;
    }
    let c = vec3<u32>(cell);
    let id = voxel_id(c, lists[slot_entry(c)]);
    if (id == NO_VOXEL) {
        return rgb;
    }
    let label = packed_label(labels[id / 4u], id);
    if (label == 0u || label == UNOBSERVED) {
        return rgb;
    }
    return palette_colour(palette[label], voxel_centre(c).z, render);
}

@vertex
fn vs_main(@builtin(vertex_index) vertex: u32) -> MeshVertex {
    let v = triangles[vertex];
    let p = vec3<f32>(positions[3u * v], positions[3u * v + 1u], positions[3u * v + 2u]);
    var out: MeshVertex;
    out.position = render.view_proj * vec4<f32>(p, 1.0);
    out.colour = mesh_colour(p, colors[v]);
    out.normal = vec3<f32>(normals[3u * v], normals[3u * v + 1u], normals[3u * v + 2u]);
    out.world = p;
    return out;
}

@fragment
fn fs_main(in: MeshVertex) -> @location(0) vec4<f32> {
    let n = normalize(in.normal);
    let towards_eye = normalize(render.eye.xyz - in.world);
    let light = 0.35 + 0.65 * abs(dot(n, towards_eye));
    return target_colour(in.colour * light, render);
}
