// The drawn voxels as cubes: 36 vertices per instance of render_visible.wgsl's list
// (drawn indirectly from the count it left), six faces of two triangles each; a face
// whose neighbour is drawn gets a degenerate position and costs no fragment. Colour:
// the label's palette entry (or the height ramp) times the face's brightness, darker
// along its edges (memocc_core::render). CPU reference: memocc_core::cpu::render_voxels
// (a ray cast of the same cubes).

@group(0) @binding(1) var<storage, read> render: RenderParams;
@group(0) @binding(2) var<storage, read> labels: array<u32>;
@group(0) @binding(3) var<storage, read> lists: array<u32>;
@group(0) @binding(4) var<storage, read> instances: array<vec2<u32>>;
@group(0) @binding(6) var<storage, read> palette: array<u32>;

struct Corner {
    @builtin(position) position: vec4<f32>,
    @location(0) @interpolate(flat) colour: vec3<f32>,
    @location(1) @interpolate(flat) face: u32,
    @location(2) uv: vec2<f32>,
}

@vertex
fn vs_main(@builtin(vertex_index) vertex: u32, @builtin(instance_index) instance: u32) -> Corner {
    var out: Corner;
    // Outside the clip volume: nothing is drawn for this corner's triangle.
    out.position = vec4<f32>(0.0, 0.0, -2.0, 1.0);
    out.colour = vec3<f32>(0.0);
    out.face = 0u;
    out.uv = vec2<f32>(0.0);
    if (instance >= arrayLength(&instances)) {
        return out;
    }
    let item = instances[instance];
    let face = vertex / 6u;
    if ((item.y & (1u << face)) == 0u) {
        return out;
    }
    let id = item.x;
    let c = brick_cell(lists[slot_bricks_start() + id / BRICK_VOXELS], id % BRICK_VOXELS);
    // Two triangles over the face's (u, v) square.
    let corners = array<vec2<f32>, 6>(vec2<f32>(0.0, 0.0), vec2<f32>(1.0, 0.0), vec2<f32>(1.0, 1.0), vec2<f32>(0.0, 0.0), vec2<f32>(1.0, 1.0), vec2<f32>(0.0, 1.0));
    let uv = corners[vertex % 6u];
    let axis = face / 2u;
    var local = vec3<f32>(0.0);
    local[axis] = f32(face % 2u);
    local[(axis + 1u) % 3u] = uv.x;
    local[(axis + 2u) % 3u] = uv.y;
    let world = params.grid_min.xyz + (vec3<f32>(c) + local) * params.grid_min.w;
    out.position = render.view_proj * vec4<f32>(world, 1.0);
    let label = packed_label(labels[id / 4u], id);
    out.colour = palette_colour(palette[label], voxel_centre(c).z, render);
    out.face = face;
    out.uv = uv;
    return out;
}

// memocc_core::render::face_brightness.
fn face_brightness(face: u32, uv: vec2<f32>) -> f32 {
    let edge = min(min(uv.x, 1.0 - uv.x), min(uv.y, 1.0 - uv.y));
    return face_shade(face) * select(1.0, OUTLINE_SHADE, edge < OUTLINE_WIDTH);
}

@fragment
fn fs_main(in: Corner) -> @location(0) vec4<f32> {
    return target_colour(in.colour * face_brightness(in.face, in.uv), render);
}
