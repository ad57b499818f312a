// Pass 2, per voxel of the active bricks (CPU twin: memocc_core::cpu::lift): the
// observation x (C channels), visibility v and weight w (depth points behind a surface
// observation, else 1 where seen), written as (C + 2) x N planes: x, then v, then w, at
// the voxels the frame sees and nothing elsewhere (active_bricks.wgsl's reset zeroed v
// where the previous frame saw; x and w are read only where v is set), and the support
// of x (its channels that are not zero); with params.flags.z x goes on that support
// only, the other channels keep what an earlier frame left (every reader walks it).
// Depth mode: hits make a surface observation (even where the centre projects off the
// image): each channel's share, or the mean feature. Else the centre is projected: free
// (one-hot free; zero features) when more than mu in front of the measured depth,
// unseen otherwise. With the TSDF geometry (params.geometry.x), `surface` marks the
// voxels the fused TSDF's zero level set passes through (tsdf_surface.wgsl; is_surface
// says which): a marked voxel is a surface observation from its hits, else from the pixel
// its centre projects to when the depth there is within mu of it; an unmarked one is
// never a surface, and free wherever its centre is in front of the depth.
// Ray mode: the frustum sees its pixel's labels, probs or features.

@group(0) @binding(1) var depth_image: texture_storage_2d<r32float, read>; // sanitised depth
@group(0) @binding(2) var label_image: texture_storage_2d<r32uint, read>; // label ids
@group(0) @binding(3) var<storage, read> values: array<f32>;
@group(0) @binding(4) var<storage, read> hits: array<u32>;
@group(0) @binding(5) var<storage, read_write> obs: array<f32>;
@group(0) @binding(6) var<storage, read> surface: array<u32>;
@group(0) @binding(7) var<storage, read> lists: array<u32>;
// The channels of each seen voxel's x that are not zero (support planes).
@group(0) @binding(8) var<storage, read_write> supports: array<u32>; // writes lift's half

fn depth_at(pixel: u32) -> f32 {
    return textureLoad(depth_image, pixel_texel(pixel)).x;
}

fn label_at(pixel: u32) -> u32 {
    return textureLoad(label_image, pixel_texel(pixel)).x;
}

// x[ch] of a seen voxel, and its bit in the support (cleared by `seen_x` first); a zero
// is not written when x goes on its support only (params.flags.z: every reader walks it).
fn put_x(voxel: u32, ch: u32, x: f32) {
    if (x != 0.0 || params.flags.z == 0u) {
        obs[ch * voxel_count() + voxel] = x;
    }
    if (x != 0.0) {
        let i = xsupport_at(ch / 32u, voxel);
        supports[i] = supports[i] | (1u << (ch % 32u));
    }
}

// Every channel of x zero, unless x goes on its support only.
fn zero_x(voxel: u32) {
    if (params.flags.z == 0u) {
        for (var ch = 0u; ch < channel_count(); ch++) {
            obs[ch * voxel_count() + voxel] = 0.0;
        }
    }
}

fn seen_x(voxel: u32) {
    for (var w = 0u; w < support_words(); w++) {
        supports[xsupport_at(w, voxel)] = 0u;
    }
}

// The pixel's labels, probabilities or features as the observation of `voxel`, every
// channel.
fn pixel_evidence(voxel: u32, pixel: u32) {
    let n = voxel_count();
    let c = channel_count();
    let kind = semantics_kind();
    seen_x(voxel);
    if (kind == SEM_PROBS) {
        let classes = params.channels.y;
        put_x(voxel, 0u, 0.0);
        for (var class_index = 0u; class_index < classes; class_index++) {
            put_x(voxel, 1u + class_index, values[pixel * classes + class_index]);
        }
        put_x(voxel, classes + 1u, 0.0);
    } else if (kind == SEM_FEATURES) {
        for (var ch = 0u; ch < c; ch++) {
            put_x(voxel, ch, values[pixel * c + ch]);
        }
    } else {
        zero_x(voxel);
        put_x(voxel, label_channel(label_at(pixel)), 1.0);
    }
}

// The crossings on x-, y- and z-edges of a surface word.
fn crossings(word: u32) -> vec3<u32> {
    return (vec3<u32>(word) >> (CROSSING_BITS * vec3<u32>(0u, 1u, 2u))) & vec3<u32>((1u << CROSSING_BITS) - 1u);
}

// memocc_core::cpu::tsdf_surface::is_surface: centre inside, params.geometry.y
// crossings, or more crossings along its main axis than both neighbours on that axis.
fn is_surface(voxel: u32, at: vec3<u32>) -> bool {
    let word = surface[voxel];
    let counts = crossings(word);
    if ((word & CENTRE_INSIDE) != 0u || counts.x + counts.y + counts.z >= params.geometry.y) {
        return true;
    }
    var axis = 0u;
    if (counts.y > counts.x) {
        axis = 1u;
    }
    if (counts.z > counts[axis]) {
        axis = 2u;
    }
    let most = counts[axis];
    var below = at;
    var above = at;
    below[axis] -= 1u; // wraps past 0: then beyond the border like `above`
    above[axis] += 1u;
    return most > 0u && fewer_crossings(below, axis, most) && fewer_crossings(above, axis, most);
}

// Whether the voxel at `at` (beyond the grid or without a slot: none) has fewer than
// `most` crossings on `axis`.
fn fewer_crossings(at: vec3<u32>, axis: u32, most: u32) -> bool {
    if (at[axis] >= params.grid_dims[axis]) {
        return true;
    }
    let voxel = voxel_id(at, lists[slot_entry(at)]);
    return voxel == NO_VOXEL || crossings(surface[voxel])[axis] < most;
}

fn seen(voxel: u32, w: f32) {
    let n = voxel_count();
    obs[channel_count() * n + voxel] = 1.0;
    obs[(channel_count() + 1u) * n + voxel] = w;
}

@compute @workgroup_size(WG)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
        @builtin(local_invocation_index) local: u32) {
    let t = thread_index(wg, num_wg, local);
    if (t / BRICK_VOXELS >= lists[LISTS_ACTIVE_COUNT]) {
        return;
    }
    let entry = lists[LISTS_HEADER + t / BRICK_VOXELS];
    let voxel = brick_voxel(entry, lists[entry_slot_entry(entry)], t % BRICK_VOXELS);
    if (voxel == NO_VOXEL) {
        return;
    }
    let at = brick_cell(entry, t % BRICK_VOXELS);
    let n = voxel_count();
    let c = channel_count();
    let kind = semantics_kind();
    if (ray_lift()) {
        let proj = project_cell(at, true);
        if (proj.pixel >= 0) {
            pixel_evidence(voxel, u32(proj.pixel));
            seen(voxel, 1.0);
        }
        return;
    }
    let tsdf = params.geometry.x == GEOMETRY_TSDF;
    let marked = tsdf && is_surface(voxel, at);
    let points = hits[c * n + voxel];
    // With the TSDF a seen crossing holds class evidence though no point fell in.
    let crossed = tsdf && (surface[voxel] & SEEN_CROSSING) != 0u;
    if ((points > 0u || crossed) && (marked || !tsdf)) {
        seen_x(voxel);
        if (kind == SEM_FEATURES) {
            for (var ch = 0u; ch < c; ch++) {
                put_x(voxel, ch, f32(bitcast<i32>(hits[ch * n + voxel])) / f32(points));
            }
        } else {
            var total = 0u;
            for (var ch = 0u; ch < c; ch++) {
                total += hits[ch * n + voxel];
            }
            for (var ch = 0u; ch < c; ch++) {
                put_x(voxel, ch, f32(hits[ch * n + voxel]) / f32(total));
            }
        }
        seen(voxel, f32(max(points, HIT_UNIT)) / f32(HIT_UNIT));
        return;
    }
    let proj = project_cell(at, false);
    if (proj.pixel >= 0) {
        let d = depth_at(u32(proj.pixel));
        if (marked) {
            if (d > 0.0 && abs(d - proj.z) <= params.depth.z) {
                pixel_evidence(voxel, u32(proj.pixel));
                seen(voxel, 1.0);
            }
            return;
        }
        // Free: more than mu in front of the depth; with the TSDF, anywhere in front.
        let margin = select(params.depth.z, 0.0, tsdf);
        if (d > 0.0 && d - proj.z > margin) {
            // one-hot(free); features see zeros
            seen_x(voxel);
            zero_x(voxel);
            if (kind != SEM_FEATURES) {
                put_x(voxel, 0u, 1.0);
            }
            seen(voxel, 1.0);
        }
    }
}
