//! CPU twin of shaders/tsdf_surface.wgsl: which voxels of the semantic grid the fused
//! TSDF's zero level set passes through, over the bricks a frame touched.
//!
//! For every voxel of the `active` bricks and each of its three forward edges (+x, +y,
//! +z; the far end in the next brick through the hash), where both ends are observed
//! (weight > 0) and the sign changes (`tsdf < 0` on one side only, marching cubes'
//! rule), the crossing point `a + s (b - a)` with `s = f_a / (f_a - f_b)` is where the
//! mesh has its vertex; the semantic voxel that contains it counts one crossing. And
//! a TSDF voxel that touches a semantic voxel's centre ([`TOUCH`]), when observed with
//! `tsdf < 0`, says that centre lies behind the surface: the voxel gets
//! [`CENTRE_INSIDE`]. The mapper's lattice is anchored at its grid's corner
//! (`MapperConfig::tsdf_config`), so TSDF voxels nest in semantic voxels and a centre
//! lies on a corner of eight of them; any of the eight may flag it. One u32 per
//! semantic voxel: the crossings on x-, y- and z-edges in [`CROSSING_BITS`] bits each
//! (x lowest) | CENTRE_INSIDE.
//!
//! The lift calls a voxel a surface ([`is_surface`]) when its centre is inside, when it
//! holds at least `PassParams::geometry[1]` crossings (half of the (voxel / TSDF
//! voxel)^2 a plane through it makes), or when along its main axis (the one with the
//! most crossings, the surface's normal) it holds more crossings than both neighbours
//! on that axis. The count alone keeps single crossings from depth noise near a voxel's
//! face, where walls and floors often lie, from making the neighbour a surface, and
//! lets thin structures that cross the voxel count; the neighbour test gives the voxel
//! a surface back when only part of it is seen (a wall above a couch, the rim of a sink):
//! the crossings of a surface's column are split between the two voxels of a face, and
//! the one with more holds the surface. The bricks of the frame are enough: the lift
//! asks only about voxels this frame sees near its depth, and those surfaces lie in
//! bricks the frame's truncation band touched.

use std::sync::atomic::{AtomicU32, Ordering};

use rayon::prelude::*;

use crate::brick_slots::{SlotTable, NO_CACHE};
use crate::bricks::{find_slot, local_coords, pack_key, BRICK_VOXELS, NO_SLOT};
use crate::params::{PassParams, HIT_UNIT};
use crate::tsdf::TsdfParams;

/// A TSDF voxel touches a point within TOUCH of its edge from its centre on each axis:
/// half the edge, and room for rounding, since on a lattice anchored at the grid's
/// corner (`TsdfConfig::lattice_origin`) a semantic voxel's centre lies on a face or
/// corner of TSDF voxels, where which side holds it is up to rounding. Every voxel
/// touching it counts. The shader's `TOUCH` (build.rs checks they agree).
pub const TOUCH: f32 = 0.5005;

/// The flag of a voxel whose centre the TSDF puts behind the surface.
pub const CENTRE_INSIDE: u32 = 1 << 31;

/// The flag of a voxel the frame sees a crossing of: its class evidence this frame is
/// the crossings' (`tsdf_surface` with a frame), and splat leaves it out.
pub const SEEN_CROSSING: u32 = 1 << 30;

/// Bits of a surface word per axis's crossing count. A voxel r TSDF voxels wide holds
/// at most (ceil(r) + 1) ceil(r)^2 crossings on one axis, so r <= [`MAX_TSDF_PER_VOXEL`]
/// fits.
pub const CROSSING_BITS: u32 = 10;

/// The most TSDF voxels per semantic voxel edge whose counts fit [`CROSSING_BITS`].
pub const MAX_TSDF_PER_VOXEL: f32 = 9.0;

/// The crossings on x-, y- and z-edges of a surface word.
pub fn crossings(word: u32) -> [u32; 3] {
    [0, 1, 2].map(|axis| (word >> (CROSSING_BITS * axis)) & ((1 << CROSSING_BITS) - 1))
}

/// Whether voxel `voxel` (an id, at grid coordinates `at`) is a surface (module docs):
/// centre inside, at least `min_crossings` crossings, or more crossings along its main
/// axis than both neighbours on that axis (none beyond the grid's border or in a brick
/// without a slot).
pub fn is_surface(surface: &[u32], slots: &SlotTable, voxel: usize, at: [u32; 3], min_crossings: u32) -> bool {
    let grid = slots.grid();
    let word = surface[voxel];
    let counts = crossings(word);
    if word & CENTRE_INSIDE != 0 || counts.iter().sum::<u32>() >= min_crossings {
        return true;
    }
    let axis = (0..3).fold(0, |best, a| if counts[a] > counts[best] { a } else { best });
    let most = counts[axis];
    most > 0
        && [-1i64, 1].iter().all(|&step| {
            let mut n = at.map(i64::from);
            n[axis] += step;
            if n[axis] < 0 || n[axis] >= grid.dims[axis] as i64 {
                return true;
            }
            slots.voxel(n.map(|x| x as u32)).is_none_or(|v| crossings(surface[v])[axis] < most)
        })
}

/// The frame whose semantics [`tsdf_surface`] reads at the crossings: sanitised depth,
/// label ids and per-pixel values (as splat reads them), and the splat counters
/// ((C + 1) x N, zeroed by `active_bricks::reset`) it adds to.
pub struct CrossingFrame<'a> {
    pub depth: &'a [f32],
    pub labels: &'a [u32],
    pub values: &'a [f32],
    pub hits: &'a mut [u32],
}

struct Evidence<'a> {
    depth: &'a [f32],
    labels: &'a [u32],
    values: &'a [f32],
    hits: &'a [AtomicU32],
    n: usize,
}

impl<'a> Evidence<'a> {
    fn new(f: CrossingFrame<'a>, n: usize) -> Self {
        // Safety: AtomicU32 has u32's size and alignment, and `hits` is borrowed exclusively.
        let hits: &[AtomicU32] = unsafe { std::slice::from_raw_parts(f.hits.as_mut_ptr() as *const AtomicU32, f.hits.len()) };
        Evidence { depth: f.depth, labels: f.labels, values: f.values, hits, n }
    }

    /// The evidence of the pixel the crossing at `point` (in semantic voxel `id`) lands
    /// on, where the frame sees it (a valid depth within `band` of its depth): whether
    /// it does.
    fn add(&self, p: &PassParams, point: [f32; 3], id: usize, band: f32) -> bool {
        let (Some(pixel), z) = super::project_point(p, point, false) else { return false };
        let d = self.depth[pixel];
        if !(d > 0.0 && (d - z).abs() <= band) {
            return false;
        }
        let add = |channel: usize, units: u32| {
            self.hits[channel * self.n + id].fetch_add(units, Ordering::Relaxed);
        };
        super::pixel_evidence(p, self.labels, self.values, pixel, add);
        // Plane C (the observation's weight w) keeps counting depth points (splat); a
        // mean of features needs the crossings' own count.
        if p.image[2] == super::SEM_FEATURES {
            add(p.channels(), HIT_UNIT);
        }
        true
    }
}

/// The slot of the brick one step along `axis` from `b` (NO_SLOT: not allocated or
/// beyond the key range). Mirrors `next_brick_slot` in the shader.
fn next_brick_slot(tp: &TsdfParams, table: &[u32], b: [i32; 4], axis: usize) -> u32 {
    let mut n = [b[0], b[1], b[2]];
    n[axis] += 1;
    match pack_key(n, [tp.origin[0], tp.origin[1], tp.origin[2]]) {
        Some(key) => find_slot(table, key),
        None => NO_SLOT,
    }
}

/// The surface word of every semantic voxel of `p`'s grid from the TSDF (`tsdf`,
/// `weight` slot-major) in the bricks of the `active` table entries, by voxel id
/// (`slots`; a voxel whose brick has no slot gets none). TSDF bricks run in parallel
/// (rayon) with atomic adds and ors, as on the GPU: the words come out the same in any
/// order.
///
/// With `frame`, each crossing the frame sees (its depth there within one TSDF voxel
/// of the crossing's) also adds that pixel's evidence to the semantic voxel's counters
/// in `hits`, as splat adds a depth point's (`cpu::pixel_evidence`; plane C, the
/// weight, still counts the depth points, except for features, whose mean needs the
/// crossings' count), and sets the voxel's [`SEEN_CROSSING`], so that splat adds no
/// class evidence there: the class evidence of a surface seen this frame is sampled on the surface at
/// the TSDF's resolution, at even density per area as the ground truth samples it,
/// instead of at pixel density, which favours faces seen head-on (module docs). Voxels
/// with no crossing in view keep their depth points' evidence.
#[allow(clippy::too_many_arguments)]
pub fn tsdf_surface(tp: &TsdfParams, p: &PassParams, slots: &SlotTable, table: &[u32], coords: &[[i32; 4]], tsdf: &[f32], weight: &[f32], active: &[u32], frame: Option<CrossingFrame<'_>>) -> Vec<u32> {
    let evidence = frame.map(|f| Evidence::new(f, p.voxel_count()));
    let grid = p.grid();
    let surface: Vec<AtomicU32> = (0..p.voxel_count()).map(|_| AtomicU32::new(0)).collect();
    let voxel = tp.voxel[0];
    active.par_iter().for_each(|&entry| {
        let slot = table[2 * entry as usize + 1] as usize;
        let b = coords[slot];
        let next = [0, 1, 2].map(|axis| next_brick_slot(tp, table, b, axis));
        let base = tp.brick_corner(b);
        let mut cache = NO_CACHE;
        for local in 0..BRICK_VOXELS {
            let v = slot * BRICK_VOXELS + local;
            if !(weight[v] > 0.0) {
                continue;
            }
            let l = local_coords(local);
            let fa = tsdf[v];
            let centre = [0, 1, 2].map(|a| base[a] + (l[a] as f32 + 0.5) * voxel);
            if fa < 0.0 {
                // Does this voxel touch the centre of the semantic voxel it lies in?
                if let Some(c) = grid.voxel_of_point(centre) {
                    let semantic_centre = grid.voxel_centre(c);
                    if (0..3).all(|a| (semantic_centre[a] - centre[a]).abs() <= TOUCH * voxel) {
                        if let Some(id) = slots.voxel_cached(c, &mut cache) {
                            surface[id].fetch_or(CENTRE_INSIDE, Ordering::Relaxed);
                        }
                    }
                }
            }
            for axis in 0..3 {
                let mut m = l;
                m[axis] += 1;
                let far_slot = if m[axis] == 8 {
                    m[axis] = 0;
                    next[axis]
                } else {
                    slot as u32
                };
                if far_slot == NO_SLOT {
                    continue;
                }
                let w = far_slot as usize * BRICK_VOXELS + ((m[0] * 8 + m[1]) * 8 + m[2]) as usize;
                let fb = tsdf[w];
                if !(weight[w] > 0.0) || (fa < 0.0) == (fb < 0.0) {
                    continue;
                }
                let s = fa / (fa - fb);
                let mut point = centre;
                point[axis] += s * voxel;
                if let Some(id) = grid.voxel_of_point(point).and_then(|c| slots.voxel_cached(c, &mut cache)) {
                    surface[id].fetch_add(1 << (CROSSING_BITS * axis as u32), Ordering::Relaxed);
                    if evidence.as_ref().is_some_and(|e| e.add(p, point, id, voxel)) {
                        surface[id].fetch_or(SEEN_CROSSING, Ordering::Relaxed);
                    }
                }
            }
        }
    });
    surface.into_iter().map(AtomicU32::into_inner).collect()
}
