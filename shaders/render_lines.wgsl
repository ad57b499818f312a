// The camera trajectory: a line strip through the camera centres, in one colour, drawn
// over the map with the depth test on (a path behind a wall stays hidden). CPU twin:
// memocc_core::cpu::render_lines.

@group(0) @binding(1) var<storage, read> render: RenderParams;
@group(0) @binding(11) var<storage, read> path: array<f32>;

@vertex
fn vs_main(@builtin(vertex_index) vertex: u32) -> @builtin(position) vec4<f32> {
    let p = vec3<f32>(path[3u * vertex], path[3u * vertex + 1u], path[3u * vertex + 2u]);
    return render.view_proj * vec4<f32>(p, 1.0);
}

@fragment
fn fs_main() -> @location(0) vec4<f32> {
    return render.line_colour;
}
