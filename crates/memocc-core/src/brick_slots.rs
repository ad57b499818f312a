//! Where the semantic layers live: a pool of brick slots over the semantic grid's
//! bricks (`cpu::active_bricks` tiles the grid by 8^3 bricks), so memory, confidence,
//! labels and the per-frame buffers take room only for bricks some frame saw.
//!
//! - **Voxel ids.** Every semantic buffer is slot-major, as the TSDF layers are: voxel
//!   `local` (brick order, `(lx * 8 + ly) * 8 + lz`) of slot `s` is id `s * 512 + local`,
//!   and a buffer of C planes holds `C x N` values with `N = capacity * 512`
//!   (`PassParams::voxel_count`). A cut brick on the grid's far faces keeps its unused
//!   ids; nothing reads them.
//! - **Table.** The grid is bounded, so the index is direct: one word per brick of the
//!   grid (`(bx * nby + by) * nbz + bz`) holds its slot or [`NO_SLOT`], and one word per
//!   slot holds its brick as a packed list entry (`active_bricks::pack_brick`): slot to
//!   position without a search. The GPU keeps both in the lists buffer
//!   (`active_bricks::lists`) with the slot counter and the refused count.
//! - **Allocation** (`allocate` in active_bricks.wgsl, [`SlotTable::allocate`]): each
//!   frame the dilated bricks (the seen ones and their neighbours) that have no slot
//!   take the next ones, **in brick order**, so the GPU and its twin hand out the same
//!   slots and their buffers compare element for element. A brick never gives its slot
//!   back. When the pool is full a brick gets none: that frame's work on it is dropped
//!   and counted in [`SlotTable::refused`] (the mappers report it); its neighbours read
//!   it as the gates read the grid's border, zero.
//! - **Capacity** ([`crate::MapperConfig::pool_bricks`]): by default every brick of the
//!   grid when every per-voxel buffer then fits the mapper's limit (the device's largest
//!   storage binding: 128 MiB on lavapipe and in WebGPU's defaults; 2 GiB for the CPU
//!   twins), else as many as fit. Modes that touch voxels a frame does not see, a warm start and
//!   `load_state` need every brick and are refused when the pool cannot hold them.
//!   Allocated from empty in one frame, every brick's slot is its brick index, so a full
//!   pool is the dense grid in brick order (the bank's pool and upsample rely on it).

use crate::bricks::{local_coords, BRICK_SIDE, BRICK_VOXELS, NO_SLOT};
use crate::cpu::active_bricks::{brick_count, brick_dims, pack_brick, unpack_brick};
use crate::GridSpec;

/// An empty [`SlotTable::voxel_cached`] cache.
pub const NO_CACHE: (usize, u32) = (usize::MAX, NO_SLOT);

/// An id that names no voxel (`NO_VOXEL` in prelude.wgsl).
pub const NO_VOXEL: u32 = u32::MAX;

#[derive(Clone, Debug, PartialEq)]
pub struct SlotTable {
    grid: GridSpec,
    /// Bricks per axis of the grid.
    bricks: [u32; 3],
    /// Per brick of the grid: its slot, or NO_SLOT.
    pub slot_of: Vec<u32>,
    /// Per slot: its brick as a packed entry (only the first `count` are set).
    pub brick_of: Vec<u32>,
    /// Slots handed out.
    pub count: u32,
    /// Brick allocations refused because the pool was full, over all frames.
    pub refused: u32,
}

impl SlotTable {
    pub fn new(grid: GridSpec, capacity: u32) -> Self {
        SlotTable { grid, bricks: brick_dims(&grid), slot_of: vec![NO_SLOT; brick_count(&grid)], brick_of: vec![0; capacity as usize], count: 0, refused: 0 }
    }

    pub fn grid(&self) -> &GridSpec {
        &self.grid
    }

    pub fn capacity(&self) -> u32 {
        self.brick_of.len() as u32
    }

    /// N, the plane length of every semantic buffer.
    pub fn voxels(&self) -> usize {
        self.brick_of.len() * BRICK_VOXELS
    }

    #[inline]
    fn brick_index(&self, b: [u32; 3]) -> usize {
        let nb = self.bricks;
        ((b[0] * nb[1] + b[1]) * nb[2] + b[2]) as usize
    }

    /// The id of the voxel at grid coordinates `c`, None when its brick has no slot.
    /// Mirrors `voxel_id` in prelude.wgsl.
    #[inline]
    pub fn voxel(&self, c: [u32; 3]) -> Option<usize> {
        let slot = self.slot_of[self.brick_index(c.map(|x| x / BRICK_SIDE))];
        (slot != NO_SLOT).then(|| slot as usize * BRICK_VOXELS + local_index(c))
    }

    /// [`voxel`](Self::voxel) through `cache`, the last (brick index, slot) looked up
    /// (start from [`NO_CACHE`]): a pass whose lookups mostly fall in one brick saves the
    /// table read. Mirrors `semantic_voxel` in tsdf_surface.wgsl.
    #[inline]
    pub fn voxel_cached(&self, c: [u32; 3], cache: &mut (usize, u32)) -> Option<usize> {
        let brick = self.brick_index(c.map(|x| x / BRICK_SIDE));
        if cache.0 != brick {
            *cache = (brick, self.slot_of[brick]);
        }
        (cache.1 != NO_SLOT).then(|| cache.1 as usize * BRICK_VOXELS + local_index(c))
    }

    /// The grid coordinates of voxel `id` (of an allocated slot; beyond the grid on a
    /// cut brick's far side).
    #[inline]
    pub fn coords(&self, id: usize) -> [u32; 3] {
        let b = unpack_brick(self.brick_of[id / BRICK_VOXELS]);
        let l = local_coords(id % BRICK_VOXELS);
        [BRICK_SIDE * b[0] + l[0], BRICK_SIDE * b[1] + l[1], BRICK_SIDE * b[2] + l[2]]
    }

    /// The voxels of a brick (a packed entry) inside the grid, id and coordinates, in
    /// brick order; none when the brick has no slot. Mirrors `brick_voxel` in prelude.wgsl.
    pub fn brick_voxels(&self, entry: u32) -> impl Iterator<Item = (usize, [u32; 3])> + '_ {
        let b = unpack_brick(entry);
        let slot = self.slot_of[self.brick_index(b)];
        let locals = if slot == NO_SLOT { 0..0 } else { 0..BRICK_VOXELS };
        locals.filter_map(move |l| {
            let lc = local_coords(l);
            let c = [BRICK_SIDE * b[0] + lc[0], BRICK_SIDE * b[1] + lc[1], BRICK_SIDE * b[2] + lc[2]];
            (c[0] < self.grid.dims[0] && c[1] < self.grid.dims[1] && c[2] < self.grid.dims[2]).then_some((slot as usize * BRICK_VOXELS + l, c))
        })
    }

    /// The ids of brick `entry`'s voxels and of the voxels one step around it (a
    /// 10^3 block), for the 3x3x3 walks of the gates: one table lookup per voxel of the
    /// block instead of 27 per voxel of the brick. gates.wgsl keeps the 27 slots around
    /// the brick in workgroup memory instead (`near_slots`); both give the same ids.
    pub fn halo(&self, entry: u32) -> Halo {
        let first = unpack_brick(entry).map(|x| BRICK_SIDE * x);
        let mut ids = [NO_VOXEL; HALO * HALO * HALO];
        for (i, id) in ids.iter_mut().enumerate() {
            let h = [i / (HALO * HALO), (i / HALO) % HALO, i % HALO];
            let c = [0, 1, 2].map(|a| (first[a] + h[a] as u32).wrapping_sub(1));
            if (0..3).all(|a| c[a] < self.grid.dims[a]) {
                *id = self.voxel(c).map_or(NO_VOXEL, |v| v as u32);
            }
        }
        Halo { first, ids }
    }

    /// The voxels of every allocated brick inside the grid, slot after slot.
    pub fn allocated_voxels(&self) -> impl Iterator<Item = (usize, [u32; 3])> + '_ {
        self.brick_of[..self.count as usize].iter().flat_map(|&entry| self.brick_voxels(entry))
    }

    /// Slots for the bricks of `wanted` (packed entries in brick order, the dilated
    /// list) that have none, in that order, while the pool lasts. Mirrors `allocate` in
    /// active_bricks.wgsl.
    pub fn allocate(&mut self, wanted: &[u32]) {
        for &entry in wanted {
            let at = self.brick_index(unpack_brick(entry));
            if self.slot_of[at] != NO_SLOT {
                continue;
            }
            if self.count < self.capacity() {
                self.slot_of[at] = self.count;
                self.brick_of[self.count as usize] = entry;
                self.count += 1;
            } else {
                self.refused += 1;
            }
        }
    }

    /// Every brick of the grid a slot (a replaced state, a warm start), in brick order;
    /// false when the pool cannot hold them all.
    pub fn allocate_all(&mut self) -> bool {
        let nb = brick_dims(&self.grid);
        let mut every = Vec::with_capacity(self.slot_of.len());
        for x in 0..nb[0] {
            for y in 0..nb[1] {
                for z in 0..nb[2] {
                    every.push(pack_brick([x, y, z]));
                }
            }
        }
        let before = self.refused;
        self.allocate(&every);
        self.refused == before
    }

    /// Plane `plane` of a slot-major buffer in dense grid order (`GridSpec::voxel_index`),
    /// `fill` where no slot holds the voxel.
    pub fn gather<T: Copy>(&self, buffer: &[T], plane: usize, fill: T) -> Vec<T> {
        let n = self.voxels();
        self.gather_from(&buffer[plane * n..(plane + 1) * n], 1, fill)
    }

    /// `planes` planes of a slot-major buffer in dense order, plane after plane.
    pub fn gather_planes<T: Copy>(&self, buffer: &[T], planes: usize, fill: T) -> Vec<T> {
        self.gather_from(buffer, planes, fill)
    }

    /// The (id, dense index) pairs are walked once for all planes.
    fn gather_from<T: Copy>(&self, buffer: &[T], planes: usize, fill: T) -> Vec<T> {
        let (n, nd) = (self.voxels(), self.grid.voxel_count());
        let mut dense = vec![fill; planes * nd];
        for (id, c) in self.allocated_voxels() {
            let at = self.grid.voxel_index(c[0], c[1], c[2]);
            for k in 0..planes {
                dense[k * nd + at] = buffer[k * n + id];
            }
        }
        dense
    }

    /// The inverse of [`gather_planes`](Self::gather_planes) over the allocated bricks:
    /// dense planes into a slot-major buffer (zero elsewhere).
    pub fn scatter_planes<T: Copy + Default>(&self, dense: &[T], planes: usize) -> Vec<T> {
        let (n, nd) = (self.voxels(), self.grid.voxel_count());
        let mut buffer = vec![T::default(); planes * n];
        for (id, c) in self.allocated_voxels() {
            let at = self.grid.voxel_index(c[0], c[1], c[2]);
            for k in 0..planes {
                buffer[k * n + id] = dense[k * nd + at];
            }
        }
        buffer
    }

    /// The GPU's words of the table (`active_bricks::lists`, from `SLOT_TABLE`): the slot
    /// of every brick, then the brick of every slot.
    pub fn words(&self) -> Vec<u32> {
        self.slot_of.iter().chain(&self.brick_of).copied().collect()
    }

    /// The table from those words and the header's counts (a GPU readback).
    pub fn from_words(grid: GridSpec, capacity: u32, words: &[u32], count: u32, refused: u32) -> Self {
        let bricks = brick_count(&grid);
        SlotTable { grid, bricks: brick_dims(&grid), slot_of: words[..bricks].to_vec(), brick_of: words[bricks..bricks + capacity as usize].to_vec(), count, refused }
    }
}

/// Voxels per axis of a [`Halo`]: a brick and one voxel on each side.
const HALO: usize = BRICK_SIDE as usize + 2;

/// The voxel ids of one brick and its one-voxel border ([`SlotTable::halo`]).
pub struct Halo {
    /// The brick's first voxel.
    first: [u32; 3],
    /// NO_VOXEL past the grid or where a brick has no slot.
    ids: [u32; HALO * HALO * HALO],
}

impl Halo {
    /// The id of the voxel at `c` (at most one voxel beyond the brick, wrapped below 0:
    /// then past the grid), None past the grid or where its brick has no slot.
    #[inline]
    pub fn voxel(&self, c: [u32; 3]) -> Option<usize> {
        let h = [0, 1, 2].map(|a| (c[a] + 1).wrapping_sub(self.first[a]) as usize);
        if h.iter().any(|&x| x >= HALO) {
            return None;
        }
        let id = self.ids[(h[0] * HALO + h[1]) * HALO + h[2]];
        (id != NO_VOXEL).then_some(id as usize)
    }
}

/// A voxel's place in its brick: `(lx * 8 + ly) * 8 + lz`.
#[inline]
pub fn local_index(c: [u32; 3]) -> usize {
    (((c[0] % BRICK_SIDE) * BRICK_SIDE + c[1] % BRICK_SIDE) * BRICK_SIDE + c[2] % BRICK_SIDE) as usize
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slots_go_to_new_bricks_in_brick_order_and_a_full_pool_refuses_and_counts() {
        let grid = GridSpec { min: [0.0; 3], voxel: 0.1, dims: [20, 9, 8] }; // 3 x 2 x 1 bricks
        let mut t = SlotTable::new(grid, 3);
        t.allocate(&[pack_brick([0, 1, 0]), pack_brick([2, 0, 0])]);
        assert_eq!((t.count, t.refused), (2, 0));
        assert_eq!(t.voxel([3, 9 - 1, 2]), Some(local_index([3, 8, 2])));
        assert_eq!(t.voxel([17, 1, 0]), Some(BRICK_VOXELS + local_index([17, 1, 0])));
        assert_eq!(t.voxel([9, 0, 0]), None);
        assert_eq!(t.coords(BRICK_VOXELS + local_index([17, 1, 0])), [17, 1, 0]);
        // (2,0,0) is kept; (1,0,0) takes the last slot; (1,1,0) is refused.
        t.allocate(&[pack_brick([1, 0, 0]), pack_brick([1, 1, 0]), pack_brick([2, 0, 0])]);
        assert_eq!((t.count, t.refused), (3, 1));
        assert_eq!(t.voxel([8, 0, 0]), Some(2 * BRICK_VOXELS));
        assert_eq!(t.voxel([8, 8, 0]), None);
        // A cut brick lists its voxels inside the grid only.
        assert_eq!(t.brick_voxels(pack_brick([2, 0, 0])).count(), 4 * 8 * 8);
        assert_eq!(t.brick_voxels(pack_brick([0, 1, 0])).count(), 8 * 1 * 8);
        assert_eq!(t.brick_voxels(pack_brick([1, 1, 0])).count(), 0);
        assert!(!t.allocate_all());
        // Dense round trip over the allocated bricks; the rest reads as the fill.
        let buffer: Vec<u32> = (0..2 * t.voxels() as u32).collect();
        let dense = t.gather_planes(&buffer, 2, u32::MAX);
        let back = t.scatter_planes(&dense, 2);
        for (id, _) in t.allocated_voxels() {
            assert_eq!((back[id], back[t.voxels() + id]), (buffer[id], buffer[t.voxels() + id]));
        }
        assert_eq!(dense[grid.voxel_index(8, 8, 0)], u32::MAX);
        assert_eq!(SlotTable::from_words(grid, 3, &t.words(), t.count, t.refused), t);
    }

    #[test]
    fn a_halo_gives_the_ids_the_table_gives_around_its_brick() {
        let grid = GridSpec { min: [0.0; 3], voxel: 0.1, dims: [20, 9, 8] };
        let mut t = SlotTable::new(grid, 4);
        t.allocate(&[pack_brick([1, 1, 0]), pack_brick([0, 0, 0]), pack_brick([2, 0, 0]), pack_brick([1, 0, 0])]);
        for entry in [pack_brick([1, 0, 0]), pack_brick([0, 1, 0]), pack_brick([2, 1, 0])] {
            let b = unpack_brick(entry);
            let halo = t.halo(entry);
            let mut some = 0;
            for x in (8 * b[0]).saturating_sub(1)..8 * b[0] + 9 {
                for y in (8 * b[1]).saturating_sub(1)..8 * b[1] + 9 {
                    for z in 0..9 {
                        let inside = x < grid.dims[0] && y < grid.dims[1] && z < grid.dims[2];
                        let want = if inside { t.voxel([x, y, z]) } else { None };
                        assert_eq!(halo.voxel([x, y, z]), want, "brick {b:?}, voxel ({x}, {y}, {z})");
                        some += want.is_some() as usize;
                    }
                }
            }
            assert!(some > 0);
            // Below 0 wraps to past the grid.
            assert_eq!(halo.voxel([8 * b[0], 8 * b[1], u32::MAX]), None);
        }
    }

    #[test]
    fn a_pool_filled_from_empty_at_once_is_the_grid_in_brick_order() {
        let grid = GridSpec { min: [0.0; 3], voxel: 0.1, dims: [20, 9, 8] };
        let mut t = SlotTable::new(grid, brick_count(&grid) as u32);
        assert!(t.allocate_all());
        let nb = brick_dims(&grid);
        for (i, &slot) in t.slot_of.iter().enumerate() {
            assert_eq!(slot as usize, i);
            let b = unpack_brick(t.brick_of[i]);
            assert_eq!(((b[0] * nb[1] + b[1]) * nb[2] + b[2]) as usize, i);
        }
    }
}
