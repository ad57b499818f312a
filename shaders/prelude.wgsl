// Shared by every pass: prepended to each shaders/NAME.wgsl when it is compiled
// (crates/memocc-gpu/build.rs validates the pair; passes.rs builds the pipelines).

// Twin of memocc_core::params::PassParams (crates/memocc-core/src/params.rs); the
// build checks that size and offsets agree. Every field is a 16-byte row.
struct Params {
    grid_min: vec4<f32>,                   // xyz corner, w voxel size
    grid_dims: vec4<u32>,                  // nx, ny, nz, N
    scene_from_camera: array<vec4<f32>, 3>,
    camera_from_scene: array<vec4<f32>, 3>,
    intrinsics: vec4<f32>,                 // fx, fy, cx, cy
    image: vec4<u32>,                      // width, height, semantics (SEM_*), lift mode (1 = ray)
    depth: vec4<f32>,                      // depth_min, depth_max, mu, fixed beta
    channels: vec4<u32>,                   // C, K, H, fusion mode
    memory: vec4<f32>,                     // tau, c_max, has_head, -
    window: vec4<u32>,                     // window length, ring slot, frame index, -
    inv_voxel: vec4<f32>,                  // x: 1 / voxel size
    geometry: vec4<u32>,                   // geometry code (GEOMETRY_*), min crossings, -, -
    flags: vec4<u32>,                      // every brick, sparse supports, x on its support, -
}

// A uniform, as WebGPU's default limits allow (fuse binds 8 storage buffers). On a
// software adapter the engine binds it as read-only storage instead (passes.rs,
// `PARAMS_DECLARATION`): lavapipe (Mesa 22.3) JIT-compiles a new copy of a pass that
// branches on uniforms each time it is bound, and keeps them all.
@group(0) @binding(0) var<uniform> params: Params;

// The uniform of the bank's pool and upsample passes. Twin of
// memocc_core::cpu::pool::ResampleParams; build.rs checks size and offsets.
struct ResampleParams {
    fine: vec4<u32>,    // nx, ny, nz, N
    coarse: vec4<u32>,  // ox, oy, oz, M
    planes: vec4<u32>,  // C, weight plane (NO_WEIGHT: none), first output float, blend flag
    scale: vec4<f32>,   // o/n per axis, tau_ret
    order: vec4<u32>,   // 1: planes brick-major (ResampleParams::brick_major), 0: C-order; -
}

// Where fine voxel c is in a plane (ResampleParams::fine_index): C-order, or
// brick-major (brick index * 512 + local) over a pool with every brick.
fn fine_index(r: ResampleParams, c: vec3<u32>) -> u32 {
    if (r.order.x == 0u) {
        return (c.x * r.fine.y + c.y) * r.fine.z + c.z;
    }
    let nb = (r.fine.xyz + vec3<u32>(7u)) / 8u;
    let b = c / 8u;
    let l = c & vec3<u32>(7u);
    return ((b.x * nb.y + b.y) * nb.z + b.z) * 512u + (l.x * 8u + l.y) * 8u + l.z;
}

// The fine voxel at plane index i, x = 0xFFFFFFFF past the grid (ResampleParams::fine_coords).
fn fine_coords(r: ResampleParams, i: u32) -> vec3<u32> {
    var c: vec3<u32>;
    if (r.order.x == 0u) {
        c = vec3<u32>(i / (r.fine.y * r.fine.z), (i / r.fine.z) % r.fine.y, i % r.fine.z);
    } else {
        let nb = (r.fine.xyz + vec3<u32>(7u)) / 8u;
        let b = i / 512u;
        let l = i % 512u;
        c = 8u * vec3<u32>(b / (nb.y * nb.z), (b / nb.z) % nb.y, b % nb.z) + vec3<u32>(l >> 6u, (l >> 3u) & 7u, l & 7u);
    }
    if (any(c >= r.fine.xyz)) {
        return vec3<u32>(0xFFFFFFFFu);
    }
    return c;
}

// Fusion mode codes: memocc_core::params::mode.
const MODE_SMEC: u32 = 0u;
const MODE_NO_MEMORY: u32 = 1u;
const MODE_NO_CONFIDENCE: u32 = 2u;
const MODE_WRITE_ONLY: u32 = 3u;
const MODE_FIXED_BETA: u32 = 4u;
const MODE_MEAN: u32 = 5u;
const MODE_WINDOW: u32 = 6u;
const MODE_LAST: u32 = 7u;
const MODE_VOTE: u32 = 8u;
const MODE_BAYES: u32 = 9u;
const MODE_LOGODDS: u32 = 10u;

const WG: u32 = 64u; // memocc_core::params::WORKGROUP_SIZE

// Pipeline-overridable settings (passes.rs, `Specialisation`): a mapper builds each
// pass for its fusion mode, semantics and head, so the compiler drops the paths that
// setting never takes; lavapipe otherwise runs both sides of every branch for every
// lane. ANY, the default (standalone passes, tests), reads the setting from Params.
const ANY: u32 = 0xFFFFFFFFu;
override FUSION_MODE: u32 = ANY; // MODE_*
override SEMANTICS: u32 = ANY; // SEM_*, 0 none
override HEAD: u32 = ANY; // 1 with a decode head, 0 without
override RAY_LIFT: u32 = ANY; // 1 when lift projects voxel centres (ray mode), 0 depth mode

fn fusion_mode() -> u32 { return select(params.channels.w, FUSION_MODE, FUSION_MODE != ANY); }
fn semantics_kind() -> u32 { return select(params.image.z, SEMANTICS, SEMANTICS != ANY); }
fn has_head() -> bool { return select(params.memory.z != 0.0, HEAD != 0u, HEAD != ANY); }
fn ray_lift() -> bool { return select(params.image.w != 0u, RAY_LIFT != 0u, RAY_LIFT != ANY); }

// memocc_core::cpu::fuse::skips_unseen: modes that leave an unseen voxel alone.
fn skips_unseen(mode: u32) -> bool {
    return mode != MODE_NO_MEMORY && mode != MODE_WINDOW;
}

// Geometry codes: memocc_core::Geometry::code.
const GEOMETRY_HITS: u32 = 0u;
const GEOMETRY_TSDF: u32 = 1u;
// tsdf_surface.wgsl's flag of a voxel whose centre lies behind the surface
// (memocc_core::cpu::tsdf_surface::CENTRE_INSIDE); below it the word counts crossings
// on x-, y- and z-edges in CROSSING_BITS each, x lowest.
const CENTRE_INSIDE: u32 = 0x80000000u;
// The frame sees a crossing of the voxel: its class evidence is the crossings'
// (memocc_core::cpu::tsdf_surface::SEEN_CROSSING).
const SEEN_CROSSING: u32 = 0x40000000u;
const CROSSING_BITS: u32 = 10u;

// Semantics codes: memocc_core::Semantics::code.
const SEM_LABELS: u32 = 1u;
const SEM_PROBS: u32 = 2u;
const SEM_FEATURES: u32 = 3u;
// Splat counters count 1/256 of a point (memocc_core::params::HIT_UNIT, FEATURE_LIMIT).
const HIT_UNIT: u32 = 256u;
const FEATURE_LIMIT: f32 = 65536.0;

// memocc_core::cpu::quantise_prob.
fn quantise_prob(p: f32) -> u32 {
    return u32(floor(clamp(p, 0.0, 1.0) * f32(HIT_UNIT) + 0.5));
}

// memocc_core::cpu::quantise_feature: signed units in a u32 (two's complement adds wrap right).
fn quantise_feature(f: f32) -> u32 {
    return bitcast<u32>(i32(floor(clamp(f, -FEATURE_LIMIT, FEATURE_LIMIT) * f32(HIT_UNIT) + 0.5)));
}
const UNOBSERVED: u32 = 255u;
// Labels are bytes, packed four to a u32 (memocc_core::params::LABELS_PER_WORD).
const LABELS_PER_WORD: u32 = 4u;

// 1-D thread id over a 2-D dispatch (the host splits past 65535 workgroups).
fn thread_index(wg: vec3<u32>, num_wg: vec3<u32>, local: u32) -> u32 {
    return (wg.y * num_wg.x + wg.x) * WG + local;
}

fn voxel_count() -> u32 { return params.grid_dims.w; }
fn channel_count() -> u32 { return params.channels.x; }
// Words of a voxel's channel support (memocc_core::cpu::fuse::support_words): bit k % 32
// of word k / 32 for channel k, planes of N words.
fn support_words() -> u32 { return (channel_count() + 31u) / 32u; }
// One buffer holds both supports (the storage-buffer bindings per stage are few: 8 in
// WebGPU's defaults): the memory's planes, then lift's planes of this frame's x.
fn support_at(w: u32, voxel: u32) -> u32 { return w * voxel_count() + voxel; }
fn xsupport_at(w: u32, voxel: u32) -> u32 { return (support_words() + w) * voxel_count() + voxel; }
// The next channel of word w of a support, whose bits are cleared as they are taken
// (the walks of gates, fuse and decode; memocc_core::cpu::fuse::support_channels).
fn next_channel(bits: ptr<function, u32>, w: u32) -> u32 {
    let k = 32u * w + countTrailingZeros(*bits);
    *bits &= *bits - 1u;
    return k;
}
// confidence holds the log-odds of `logodds` after its N values, for the same reason.
fn log_odds_at(voxel: u32) -> u32 { return voxel_count() + voxel; }

// Layout of Weights::packed(), in vec4 groups of hidden units (P = H rounded up to 4,
// units past H zero): per gate [w1 ((2C+2) x P), b1 (P), w2 (27 x P), b2, 0, 0, 0],
// write gate, read gate, then the optional head.
fn gate_inputs() -> u32 { return 2u * channel_count() + 2u; }
fn hidden_count() -> u32 { return params.channels.z; }
fn hidden_groups() -> u32 { return (hidden_count() + 3u) / 4u; }
fn gate_stride() -> u32 {
    let p = 4u * hidden_groups();
    return gate_inputs() * p + p + 27u * p + 4u;
}

fn voxel_centre(c: vec3<u32>) -> vec3<f32> {
    return params.grid_min.xyz + (vec3<f32>(c) + 0.5) * params.grid_min.w;
}

// Coordinates of the voxel containing a scene point, x = -1 outside the grid
// (GridSpec::voxel_of_point).
fn voxel_cell_of_point(p: vec3<f32>) -> vec3<i32> {
    // A multiply rounds the same on every device; a division may not (2.5 ulp in Vulkan).
    let f = floor((p - params.grid_min.xyz) * params.inv_voxel.x);
    if (!(all(f >= vec3<f32>(0.0)) && all(f < vec3<f32>(params.grid_dims.xyz)))) {
        return vec3<i32>(-1);
    }
    return vec3<i32>(f);
}

// Pixel (px, py) at depth d to the camera frame; k = fx, fy, cx, cy. The one
// back-projection of the shaders (memocc_core::camera::back_project, same order).
fn back_project(k: vec4<f32>, px: f32, py: f32, d: f32) -> vec3<f32> {
    return vec3<f32>((px - k.z) / k.x * d, (py - k.w) / k.y * d, d);
}

// r0*x + r1*y + r2*z + t, left to right: the order Pose::apply_rows uses.
fn apply_rows(r: array<vec4<f32>, 3>, p: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(
        r[0].x * p.x + r[0].y * p.y + r[0].z * p.z + r[0].w,
        r[1].x * p.x + r[1].y * p.y + r[1].z * p.z + r[1].w,
        r[2].x * p.x + r[2].y * p.y + r[2].z * p.z + r[2].w,
    );
}

// The texel (x, y) of row-major pixel index `pixel`.
fn pixel_texel(pixel: u32) -> vec2<u32> {
    return vec2<u32>(pixel % params.image.x, pixel / params.image.x);
}

// memocc_core::cpu::label_channel: 1..K are classes, anything else "class unknown" (K+1).
fn label_channel(label: u32) -> u32 {
    let classes = params.channels.y;
    if (params.image.z == SEM_LABELS && label >= 1u && label <= classes) {
        return label;
    }
    return classes + 1u;
}

fn sigmoid(x: f32) -> f32 {
    return 1.0 / (1.0 + exp(-x));
}

fn sigmoid4(x: vec4<f32>) -> vec4<f32> {
    return vec4<f32>(1.0) / (vec4<f32>(1.0) + exp(-x));
}

struct Projection {
    pixel: i32, // -1: not in the image (or too near / too far)
    z: f32,
}

// memocc_core::cpu::project_voxel: where the centre of the voxel at grid coordinates
// `at` lands in the image.
fn project_cell(at: vec3<u32>, limit_far: bool) -> Projection {
    return project_point(voxel_centre(at), limit_far);
}

// memocc_core::cpu::project_point: project_cell for any scene point.
fn project_point(scene: vec3<f32>, limit_far: bool) -> Projection {
    let c = apply_rows(params.camera_from_scene, scene);
    let z = c.z;
    if (!(z >= params.depth.x) || (limit_far && z > params.depth.y)) {
        return Projection(-1, z);
    }
    let k = params.intrinsics;
    let u = k.x * c.x / z + k.z;
    let v = k.y * c.y / z + k.w;
    let px = floor(u + 0.5);
    let py = floor(v + 0.5);
    if (!(px >= 0.0 && px < f32(params.image.x) && py >= 0.0 && py < f32(params.image.y))) {
        return Projection(-1, z);
    }
    return Projection(i32(u32(py) * params.image.x + u32(px)), z);
}

// ---- Sparse bricks (docs/ARCHITECTURE.md section 3; memocc_core::bricks, memocc_core::tsdf) ----

// Twin of memocc_core::tsdf::TsdfParams: the uniform of the TSDF passes (build.rs
// checks size and offsets). Every field is a 16-byte row.
struct TsdfParams {
    voxel: vec4<f32>,                       // voxel, 1 / voxel, brick edge, 1 / brick edge
    tsdf: vec4<f32>,                        // trunc, depth_min, depth_max, weight cap
    depth_intrinsics: vec4<f32>,            // fx, fy, cx, cy
    color_intrinsics: vec4<f32>,
    camera_from_scene: array<vec4<f32>, 3>,
    scene_from_camera: array<vec4<f32>, 3>,
    color_from_depth: array<vec4<f32>, 3>,
    image: vec4<u32>,                       // depth w, h, colour w, h (0 x 0: none)
    table: vec4<u32>,                       // hash capacity, pool capacity, stamp, max probes
    origin: vec4<i32>,                      // origin brick xyz, allocation filter tag
    sampling: vec4<u32>,                    // allocation stride, samples per row, sample rows, colour registered
    lattice: vec4<f32>,                     // xyz: scene-frame corner of TSDF voxel (0, 0, 0)
}

const BRICK_VOXELS: u32 = 512u;             // memocc_core::bricks::BRICK_VOXELS
// Per-voxel images (memocc_gpu::buffers::VoxelImage: the TSDF layers, the gates' hidden
// units, the readout) are 2-D textures of LAYER_WIDTH texels a row, element i at texel
// (i % LAYER_WIDTH, i / LAYER_WIDTH), so an image read row by row is the twin's array (a
// TSDF layer's voxel v = slot * BRICK_VOXELS + local: eight bricks a row).
const LAYER_WIDTH: u32 = 4096u;
fn layer_texel(v: u32) -> vec2<u32> {
    return vec2<u32>(v & (LAYER_WIDTH - 1u), v >> 12u);
}
// Voxel v of a float layer, and voxels v..v + 3 (v % 4 == 0, so one row).
fn layer(image: texture_storage_2d<r32float, read>, v: u32) -> f32 {
    return textureLoad(image, layer_texel(v)).x;
}
fn layer4(image: texture_storage_2d<r32float, read>, v: u32) -> vec4<f32> {
    let t = layer_texel(v);
    return vec4<f32>(textureLoad(image, t).x, textureLoad(image, t + vec2<u32>(1u, 0u)).x,
                     textureLoad(image, t + vec2<u32>(2u, 0u)).x, textureLoad(image, t + vec2<u32>(3u, 0u)).x);
}
const EMPTY_KEY: u32 = 0xFFFFFFFFu;         // memocc_core::bricks::EMPTY_KEY
const NO_SLOT: u32 = 0xFFFFFFFFu;           // memocc_core::bricks::NO_SLOT
const KEY_LIMIT: i32 = 511;                 // memocc_core::bricks::KEY_LIMIT
const FLAG_TABLE_FULL: u32 = 1u;
const FLAG_POOL_FULL: u32 = 2u;
const FLAG_OUT_OF_RANGE: u32 = 4u;
// Words of the TSDF state buffer (memocc_gpu::tsdf::state): slot counter (kept across
// frames), flags, active count, "a refused brick is recorded", the refused brick xyz.
const STATE_COUNT: u32 = 0u;
const STATE_FLAGS: u32 = 1u;
const STATE_ACTIVE: u32 = 2u;
const STATE_REFUSED: u32 = 3u;

// memocc_core::bricks::unpack_color: mean (r, g, b) in levels and the sample count.
fn unpack_color(word: u32) -> vec4<f32> {
    return vec4<f32>(vec4<u32>(word & 0xFFu, (word >> 8u) & 0xFFu, (word >> 16u) & 0xFFu, word >> 24u));
}

// memocc_core::bricks::hash_key (lowbias32).
fn hash_brick_key(key: u32) -> u32 {
    var x = key;
    x ^= x >> 16u;
    x *= 0x7feb352du;
    x ^= x >> 15u;
    x *= 0x846ca68bu;
    x ^= x >> 16u;
    return x;
}

// memocc_core::bricks::pack_key: EMPTY_KEY when b lies beyond KEY_LIMIT of the origin.
fn pack_brick_key(b: vec3<i32>, origin: vec3<i32>) -> u32 {
    let r = b - origin;
    if (any(r < vec3<i32>(-KEY_LIMIT)) || any(r > vec3<i32>(KEY_LIMIT))) {
        return EMPTY_KEY;
    }
    let u = vec3<u32>(r + vec3<i32>(512));
    return (u.x << 20u) | (u.y << 10u) | u.z;
}

// memocc_core::bricks::unpack_key.
fn unpack_brick_key(key: u32, origin: vec3<i32>) -> vec3<i32> {
    let f = vec3<i32>(vec3<u32>(key >> 20u, key >> 10u, key) & vec3<u32>(0x3FFu)) - vec3<i32>(512);
    return origin + f;
}

// ---- Brick lists of the semantic grid (active_bricks.wgsl; memocc_core::cpu::active_bricks) ----

// Words of the lists buffer (memocc_core::cpu::active_bricks::lists): indirect dispatch
// arguments of the active and the dilated list, their counts, then both lists of packed
// brick entries (active from LISTS_HEADER, dilated after one per brick of the grid).
const LISTS_ACTIVE_ARGS: u32 = 0u;
const LISTS_DILATED_ARGS: u32 = 4u;
const LISTS_ACTIVE_COUNT: u32 = 8u;
const LISTS_DILATED_COUNT: u32 = 9u;
const LISTS_SLOT_COUNT: u32 = 10u;
const LISTS_REFUSED: u32 = 11u;
const LISTS_PREVIOUS_ACTIVE_COUNT: u32 = 12u;
const LISTS_ACTIVE_COLUMN_ARGS: u32 = 13u; // x, y, z for COLUMN_VOXELS voxels an invocation
// Voxels of a brick column an invocation of gates.conv and decode.settle takes
// (memocc_core::cpu::active_bricks::COLUMN_VOXELS): neighbours along z share their taps.
const COLUMN_VOXELS: u32 = 4u;
// Voxels of a brick column an invocation of gates.hidden takes (memocc_core::cpu::
// active_bricks::HIDDEN_VOXELS; LISTS_DILATED_ARGS dispatch that many fewer).
const HIDDEN_VOXELS: u32 = 16u;
const LISTS_HEADER: u32 = 16u;
const NO_VOXEL: u32 = 0xFFFFFFFFu;

// ---- The brick pool of the semantic layers (memocc_core::brick_slots) ----
// Every semantic buffer is slot-major: voxel `local` of slot s is id s * 512 + local,
// N = params.grid_dims.w ids. The lists buffer holds, after both lists, the slot of each
// brick of the grid (NO_SLOT: none) and then the packed brick of each slot. Shaders
// read it as `lists[slot_entry(c)]`, so the prelude names no buffer.

fn brick_count() -> u32 {
    let nb = brick_dims();
    return nb.x * nb.y * nb.z;
}

// The twin's brick index: (bx * nby + by) * nbz + bz.
fn brick_index(b: vec3<u32>) -> u32 {
    let nb = brick_dims();
    return (b.x * nb.y + b.y) * nb.z + b.z;
}

fn slot_table_start() -> u32 { return dilated_list_start() + brick_count(); }
fn slot_bricks_start() -> u32 { return slot_table_start() + brick_count(); }
// The pool's capacity in slots.
fn pool_slots() -> u32 { return voxel_count() / BRICK_VOXELS; }

// Where the lists buffer holds the slot of the brick of grid cell c, or of a packed entry.
fn slot_entry(c: vec3<u32>) -> u32 { return slot_table_start() + brick_index(c / 8u); }
fn entry_slot_entry(entry: u32) -> u32 { return slot_table_start() + brick_index(unpack_brick(entry)); }

// memocc_core::brick_slots::local_index: a voxel's place in its brick.
fn local_index(c: vec3<u32>) -> u32 {
    let l = c & vec3<u32>(7u);
    return (l.x * 8u + l.y) * 8u + l.z;
}

// The id of the voxel at grid cell c in `slot` (its brick's, as read from the table),
// NO_VOXEL when the brick has none (SlotTable::voxel).
fn voxel_id(c: vec3<u32>, slot: u32) -> u32 {
    if (slot == NO_SLOT) {
        return NO_VOXEL;
    }
    return slot * BRICK_VOXELS + local_index(c);
}

// Voxel `local` (brick order) of a packed brick entry whose slot is `slot`, as an id;
// NO_VOXEL beyond the grid or without a slot (SlotTable::brick_voxels). A per-voxel pass
// over a list runs BRICK_VOXELS invocations per entry: entry t / BRICK_VOXELS, voxel
// t % BRICK_VOXELS.
fn brick_voxel(entry: u32, slot: u32, local: u32) -> u32 {
    let c = brick_cell(entry, local);
    if (slot == NO_SLOT || any(c >= params.grid_dims.xyz)) {
        return NO_VOXEL;
    }
    return slot * BRICK_VOXELS + local;
}

// Bricks per axis of the semantic grid (memocc_core::cpu::active_bricks::brick_dims).
fn brick_dims() -> vec3<u32> {
    return (params.grid_dims.xyz + vec3<u32>(7u)) / 8u;
}

// Where the dilated list starts: after a slot per brick of the grid for the active one.
fn dilated_list_start() -> u32 {
    let nb = brick_dims();
    return LISTS_HEADER + nb.x * nb.y * nb.z;
}

// A brick as a list entry, 10 bits per axis (memocc_core::cpu::active_bricks::pack_brick;
// brick_cell unpacks it).
fn pack_brick(b: vec3<u32>) -> u32 {
    return (b.x << 20u) | (b.y << 10u) | b.z;
}

// memocc_core::cpu::active_bricks::unpack_brick.
fn unpack_brick(entry: u32) -> vec3<u32> {
    return vec3<u32>(entry >> 20u, (entry >> 10u) & 0x3FFu, entry & 0x3FFu);
}

// The grid coordinates of that voxel (beyond the grid on a cut brick's far side).
fn brick_cell(entry: u32, local: u32) -> vec3<u32> {
    return 8u * unpack_brick(entry) + vec3<u32>(local >> 6u, (local >> 3u) & 7u, local & 7u);
}

// Bits 0..3 set where v is true (four voxels of a TSDF column as four bits).
fn lane_bits(v: vec4<bool>) -> u32 {
    let b = select(vec4<u32>(0u), vec4<u32>(1u, 2u, 4u, 8u), v);
    return b.x | b.y | b.z | b.w;
}

// A workgroup per brick over a 1-D list split in 2-D past 65535 workgroups.
fn group_index(wg: vec3<u32>, num_wg: vec3<u32>) -> u32 {
    return wg.y * num_wg.x + wg.x;
}

// ---- Drawing (render_*.wgsl; memocc_core::render) ----

// Twin of memocc_core::render::RenderParams.
struct RenderParams {
    view_proj: mat4x4<f32>,
    eye: vec4<f32>,                        // xyz camera centre
    heights: vec4<f32>,                    // height ramp bottom, top; clip z; -
    options: vec4<u32>,                    // sRGB target, mesh colours (1 labels), -, -
    line_colour: vec4<f32>,
}

const OUTLINE_WIDTH: f32 = 0.06;           // memocc_core::render::OUTLINE_WIDTH
const OUTLINE_SHADE: f32 = 0.7;            // memocc_core::render::OUTLINE_SHADE

// A voxel's byte of a label buffer packed four to a word (Element::LabelU8Packed).
fn packed_label(word: u32, id: u32) -> u32 {
    return (word >> (8u * (id % 4u))) & 0xFFu;
}

// memocc_core::render::FACE_SHADE: -x, +x, -y, +y, -z, +z.
fn face_shade(face: u32) -> f32 {
    switch face {
        case 0u: { return 0.70; }
        case 1u: { return 0.80; }
        case 2u: { return 0.62; }
        case 3u: { return 0.90; }
        case 4u: { return 0.45; }
        default: { return 1.0; }
    }
}

// memocc_core::render::height_colour.
fn height_colour(z: f32, low: f32, high: f32) -> vec3<f32> {
    let t = clamp((z - low) / max(high - low, 1e-6), 0.0, 1.0) * 3.0;
    let i = min(u32(floor(t)), 2u);
    let f = t - f32(i);
    var a = vec3<f32>(0.19, 0.30, 0.80);
    var b = vec3<f32>(0.15, 0.70, 0.60);
    if (i == 1u) {
        a = vec3<f32>(0.15, 0.70, 0.60);
        b = vec3<f32>(0.95, 0.80, 0.20);
    } else if (i == 2u) {
        a = vec3<f32>(0.95, 0.80, 0.20);
        b = vec3<f32>(0.85, 0.25, 0.15);
    }
    return a + (b - a) * f;
}

// memocc_core::render::srgb_to_linear, per channel.
fn srgb_to_linear(c: vec3<f32>) -> vec3<f32> {
    let low = c / 12.92;
    let high = pow((c + vec3<f32>(0.055)) / 1.055, vec3<f32>(2.4));
    return select(high, low, c <= vec3<f32>(0.04045));
}

// A palette entry (RGBA bytes in a word) as sRGB 0..1; alpha 0 asks for the height ramp.
fn palette_colour(word: u32, z: f32, r: RenderParams) -> vec3<f32> {
    if ((word >> 24u) == 0u) {
        return height_colour(z, r.heights.x, r.heights.y);
    }
    return vec3<f32>(f32(word & 0xFFu), f32((word >> 8u) & 0xFFu), f32((word >> 16u) & 0xFFu)) / 255.0;
}

// What the fragment writes: sRGB colours converted for targets that encode on write.
fn target_colour(srgb: vec3<f32>, r: RenderParams) -> vec4<f32> {
    if (r.options.x == 1u) {
        return vec4<f32>(srgb_to_linear(srgb), 1.0);
    }
    return vec4<f32>(srgb, 1.0);
}
