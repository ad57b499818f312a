// Pass 1, per SPLAT_PIXELS pixels (CPU twin: memocc_core::cpu::splat): back-project each
// valid depth pixel to the scene frame and add its evidence to its voxel's counters, in 1/256 of a
// point: a label adds a point to its channel, probabilities their share to each class
// (none: to "class unknown"), features their signed values; plane C counts points.
// A point whose brick has no slot (the pool was full) is dropped. Counters are zeroed
// by active_bricks.wgsl's reset where the previous frame left points.

@group(0) @binding(1) var depth_image: texture_storage_2d<r32float, read>; // sanitised depth
@group(0) @binding(2) var label_image: texture_storage_2d<r32uint, read>; // label ids

@group(0) @binding(3) var<storage, read> values: array<f32>;
@group(0) @binding(4) var<storage, read_write> hits: array<atomic<u32>>;
@group(0) @binding(5) var<storage, read> lists: array<u32>; // the brick pool's slot table
// tsdf_surface.wgsl's words (zero for the hits geometry): a voxel with SEEN_CROSSING took
// its class evidence from the crossings this frame: its points only count (plane C),
// and with features not even that.
@group(0) @binding(6) var<storage, read> surface: array<u32>;


fn depth_at(pixel: u32) -> f32 {
    return textureLoad(depth_image, pixel_texel(pixel)).x;
}

fn label_at(pixel: u32) -> u32 {
    return textureLoad(label_image, pixel_texel(pixel)).x;
}

fn add(channel: u32, voxel: u32, units: u32) {
    atomicAdd(&hits[channel * voxel_count() + voxel], units);
}

// Pixels per invocation: consecutive pixels of a row mostly fall in one voxel, so a
// label image's points are added as runs of equal (voxel, channel), an atomic pair per
// run instead of per pixel (the sums are integers: exactly the twin's). lavapipe also
// pays a fixed cost per invocation that was most of a pixel's.
const SPLAT_PIXELS: u32 = 16u; // memocc_core::cpu::splat::SPLAT_PIXELS

// The slot of the brick of grid cell c, remembered from the invocation's last lookup:
// its pixels mostly fall in one brick, and lavapipe loads a storage word lane by lane
// for the lanes that need it (a quarter of the pass when every pixel loaded it).
var<private> last_brick: u32 = 0xFFFFFFFFu;
var<private> last_slot: u32;

fn slot_of(c: vec3<u32>) -> u32 {
    let brick = brick_index(c / 8u);
    if (brick != last_brick) {
        last_brick = brick;
        last_slot = lists[slot_table_start() + brick];
    }
    return last_slot;
}

// The voxel id of a pixel's depth point, NO_VOXEL where it has none (invalid depth,
// outside the grid, a brick with no slot).
fn pixel_voxel(pixel: u32) -> u32 {
    let d = depth_at(pixel);
    if (!(d > 0.0)) {
        return NO_VOXEL;
    }
    let width = params.image.x;
    let camera = back_project(params.intrinsics, f32(pixel % width), f32(pixel / width), d);
    let cell = voxel_cell_of_point(apply_rows(params.scene_from_camera, camera));
    if (cell.x < 0) {
        return NO_VOXEL;
    }
    let at = vec3<u32>(cell);
    return voxel_id(at, slot_of(at));
}

// Whether voxel `voxel` (not NO_VOXEL) took this frame's evidence from its crossings.
fn from_crossings(voxel: u32) -> bool {
    return (surface[voxel] & SEEN_CROSSING) != 0u;
}

@compute @workgroup_size(WG)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
        @builtin(local_invocation_index) local: u32) {
    let first = thread_index(wg, num_wg, local) * SPLAT_PIXELS;
    let pixels = params.image.x * params.image.y;
    let kind = semantics_kind();
    if (kind == SEM_PROBS || kind == SEM_FEATURES) {
        for (var i = 0u; i < SPLAT_PIXELS; i++) {
            if (first + i < pixels) {
                splat_values(first + i);
            }
        }
        return;
    }
    // Labels (or none: every point "class unknown"), as runs.
    var run_voxel = NO_VOXEL;
    var run_channel = 0u;
    var run_points = 0u;
    for (var i = 0u; i < SPLAT_PIXELS; i++) {
        var voxel = NO_VOXEL;
        var channel = 0u;
        if (first + i < pixels) {
            voxel = pixel_voxel(first + i);
            channel = label_channel(label_at(first + i));
        }
        if (voxel != run_voxel || channel != run_channel) {
            add_points(run_voxel, run_channel, run_points);
            run_voxel = voxel;
            run_channel = channel;
            run_points = 0u;
        }
        run_points++;
    }
    add_points(run_voxel, run_channel, run_points);
}

// A run of `points` label points of one voxel (none for NO_VOXEL): to their channel
// (not for a voxel whose class evidence came from its crossings) and to the point count.
fn add_points(voxel: u32, channel: u32, points: u32) {
    if (voxel != NO_VOXEL) {
        if (!from_crossings(voxel)) {
            add(channel, voxel, points * HIT_UNIT);
        }
        add(channel_count(), voxel, points * HIT_UNIT);
    }
}

// A pixel of probabilities or features.
fn splat_values(pixel: u32) {
    let voxel = pixel_voxel(pixel);
    if (voxel == NO_VOXEL) {
        return;
    }
    let c = channel_count();
    let classes = params.channels.y;
    let crossed = from_crossings(voxel);
    if (crossed && semantics_kind() == SEM_FEATURES) {
        return;
    }
    if (crossed) {
        // the crossings hold its class evidence; the point still counts
    } else if (semantics_kind() == SEM_PROBS) {
        var any = false;
        for (var class_index = 0u; class_index < classes; class_index++) {
            let q = quantise_prob(values[pixel * classes + class_index]);
            if (q > 0u) {
                add(1u + class_index, voxel, q);
                any = true;
            }
        }
        if (!any) {
            add(classes + 1u, voxel, HIT_UNIT);
        }
    } else {
        for (var ch = 0u; ch < c; ch++) {
            add(ch, voxel, quantise_feature(values[pixel * c + ch]));
        }
    }
    add(c, voxel, HIT_UNIT);
}
