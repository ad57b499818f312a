//! The sparse brick index (docs/ARCHITECTURE.md section 3, "Sparse bricks") exactly as the GPU
//! buffers hold it, so the CPU twins and the shaders read the same words.
//!
//! - A brick is 8^3 voxels. Brick coordinates are `b = floor(p * inv_brick)` in the scene
//!   frame, with `inv_brick = 1 / (8 * voxel)` computed once on the host: a multiply, not a
//!   divide, because it rounds the same on every device (as `GridSpec::voxel_of_point`).
//!   Inside a brick voxels are ordered `(lx * 8 + ly) * 8 + lz`.
//! - **Key**: the three coordinates relative to the origin brick, each biased by 512 into
//!   10 bits: `key = (x + 512) << 20 | (y + 512) << 10 | (z + 512)`. Only offsets in
//!   [-511, 511] are accepted, so a key is never 0 and never [`EMPTY_KEY`]; anything
//!   farther is refused ([`crate::Error::BrickOutOfRange`]), never wrapped. At 2 cm that
//!   is +-82 m around the origin brick, at 4.8 cm +-196 m.
//! - **Hash table**: `table: array<u32>` of `2 * capacity` words, entry `e` at
//!   `[2e] = key, [2e + 1] = slot`; capacity a power of two; `EMPTY_KEY` marks a free
//!   entry. Hash: Chris Wellons' `lowbias32` integer mix (two multiply-xorshift rounds),
//!   masked by `capacity - 1`; linear probing, at most [`MAX_PROBES`] entries. The GPU
//!   inserts with `atomicCompareExchangeWeak(table[2e], EMPTY_KEY, key)`; the winner takes a
//!   slot from an atomic counter and writes it to `[2e + 1]`. The twin does the same steps
//!   sequentially. A probe run longer than `MAX_PROBES` reports "table full" instead of
//!   scanning on: the host grows the table (rehash into twice the capacity) and reruns the
//!   pass, which is idempotent. The host also keeps the load at or below 1/2 between frames.
//! - **Pool**: slots `0..count` from the counter. A counter that passes the pool capacity
//!   is "pool full": the slots it handed out stay unique, so the host only reallocates
//!   the layers to the larger pool and rebuilds `coords` from the table (Open3D's hash map
//!   instead drops what does not fit; nothing is dropped here).
//! - **Per slot**: `coords: array<vec4<i32>>`, the brick coordinates (w = 0), so a pass can
//!   go from slot to position without inverting the hash.
//! - **Per entry**: `stamps: array<u32>`, the frame stamp that last put the entry in a
//!   frame's active list (an `atomicExchange` on the GPU): the dedupe of the active list.
//!   Stamps are per table entry, not per slot, because the entry index is known the moment
//!   a key is found or inserted, while the slot may still be being written by the thread
//!   that inserted it.
//!
//! Layers ([`TsdfLayers`]) are slot-major: voxel `local` of slot `s` is at `s * 512 + local`.

use std::collections::BTreeMap;

use crate::{Error, Result};

/// Voxels along a brick edge.
pub const BRICK_SIDE: u32 = 8;
/// Voxels per brick.
pub const BRICK_VOXELS: usize = 512;
/// A free hash-table entry (and a missing slot).
pub const EMPTY_KEY: u32 = 0xFFFF_FFFF;
/// A lookup that found nothing.
pub const NO_SLOT: u32 = 0xFFFF_FFFF;
/// Largest brick offset from the origin brick a key holds, per axis.
pub const KEY_LIMIT: i32 = 511;
/// Longest linear-probe run before an insertion reports "table full".
pub const MAX_PROBES: u32 = 64;
/// Largest hash-table capacity (2^28 entries: 2 GiB of table).
pub const MAX_TABLE_CAPACITY: u32 = 1 << 28;

/// Pass flags, OR-ed into one atomic word on the GPU.
pub const FLAG_TABLE_FULL: u32 = 1;
pub const FLAG_POOL_FULL: u32 = 2;
pub const FLAG_OUT_OF_RANGE: u32 = 4;

/// The key of brick `b`, or None when it lies more than [`KEY_LIMIT`] bricks from
/// `origin` on some axis. Mirrors `pack_brick_key` in the shaders.
#[inline]
pub fn pack_key(b: [i32; 3], origin: [i32; 3]) -> Option<u32> {
    let mut key = 0u32;
    for a in 0..3 {
        let r = b[a] as i64 - origin[a] as i64;
        if !(-(KEY_LIMIT as i64)..=KEY_LIMIT as i64).contains(&r) {
            return None;
        }
        key = (key << 10) | (r + 512) as u32;
    }
    Some(key)
}

/// Inverse of [`pack_key`].
#[inline]
pub fn unpack_key(key: u32, origin: [i32; 3]) -> [i32; 3] {
    let field = |shift: u32| ((key >> shift) & 0x3FF) as i32 - 512;
    [origin[0] + field(20), origin[1] + field(10), origin[2] + field(0)]
}

/// `lowbias32` (Wellons): full avalanche in two multiplies, cheap in WGSL (u32
/// multiplication wraps there as `wrapping_mul` does here). Mirrors `hash_brick_key`.
#[inline]
pub fn hash_key(key: u32) -> u32 {
    let mut x = key;
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^= x >> 16;
    x
}

/// The brick a scene point falls in (`inv_brick = 1 / (8 * voxel)`).
#[inline]
pub fn brick_of_point(p: [f32; 3], inv_brick: f32) -> [i32; 3] {
    p.map(|c| (c * inv_brick).floor() as i32)
}

/// `(lx * 8 + ly) * 8 + lz`.
#[inline]
pub fn local_index(l: [u32; 3]) -> usize {
    ((l[0] * 8 + l[1]) * 8 + l[2]) as usize
}

/// Inverse of [`local_index`].
#[inline]
pub fn local_coords(i: usize) -> [u32; 3] {
    let i = i as u32;
    [i >> 6, (i >> 3) & 7, i & 7]
}

/// The slot of `key`, or [`NO_SLOT`]. Probes as insertion does, so a key inserted within
/// `MAX_PROBES` is always found. Mirrors `find_brick` in the shaders.
#[inline]
pub fn find_slot(table: &[u32], key: u32) -> u32 {
    let mask = (table.len() / 2) as u32 - 1;
    let start = hash_key(key) & mask;
    for probe in 0..MAX_PROBES.min(mask + 1) {
        let e = ((start + probe) & mask) as usize;
        let k = table[2 * e];
        if k == key {
            return table[2 * e + 1];
        }
        if k == EMPTY_KEY {
            return NO_SLOT;
        }
    }
    NO_SLOT
}

/// What one insertion did, as a shader's `insert_brick` reports it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Insert {
    /// The key was already there, at this entry.
    Found(u32),
    /// The key was inserted at this entry and given `slot`.
    Inserted { entry: u32, slot: u32 },
    /// No free entry within `MAX_PROBES`.
    TableFull,
}

/// The brick index: hash table, slot counter, per-slot coordinates, per-entry stamps.
#[derive(Clone, Debug)]
pub struct BrickIndex {
    /// The brick keys are relative to.
    pub origin: [i32; 3],
    /// `2 * capacity` words: key, slot per entry.
    pub table: Vec<u32>,
    /// Per entry: the frame stamp that last listed it as active.
    pub stamps: Vec<u32>,
    /// Per slot, `pool_capacity` long: brick x, y, z, 0.
    pub coords: Vec<[i32; 4]>,
    /// Slots handed out. Exceeds `pool_capacity` only between a pool overflow and
    /// [`BrickIndex::grow_pool`].
    pub count: u32,
    pub pool_capacity: u32,
}

impl BrickIndex {
    /// A table of `table_capacity` entries (rounded up to a power of two, at least 16)
    /// and a pool of `pool_capacity` bricks (at least 1).
    pub fn new(origin: [i32; 3], table_capacity: u32, pool_capacity: u32) -> Result<BrickIndex> {
        if table_capacity > MAX_TABLE_CAPACITY {
            return Err(Error::Capacity(format!("hash table of {table_capacity} entries exceeds {MAX_TABLE_CAPACITY}")));
        }
        let capacity = table_capacity.max(16).next_power_of_two();
        let pool = pool_capacity.max(1);
        Ok(BrickIndex {
            origin,
            table: vec![EMPTY_KEY; 2 * capacity as usize],
            stamps: vec![0; capacity as usize],
            coords: vec![[0; 4]; pool as usize],
            count: 0,
            pool_capacity: pool,
        })
    }

    /// Hash-table entries.
    pub fn capacity(&self) -> u32 {
        (self.table.len() / 2) as u32
    }

    /// Bricks with a slot in the pool.
    pub fn allocated(&self) -> u32 {
        self.count.min(self.pool_capacity)
    }

    /// The slot of brick `b`, if it is allocated.
    pub fn lookup(&self, b: [i32; 3]) -> Option<u32> {
        let key = pack_key(b, self.origin)?;
        let slot = find_slot(&self.table, key);
        (slot != NO_SLOT).then_some(slot)
    }

    /// One insertion step of the allocation pass: find `key` or claim the first free
    /// entry of its probe run, take a slot from the counter and record the coordinates
    /// (when the slot is inside the pool; past it the pass raises `FLAG_POOL_FULL`).
    pub fn insert_key(&mut self, key: u32) -> Insert {
        let mask = self.capacity() - 1;
        let start = hash_key(key) & mask;
        for probe in 0..MAX_PROBES.min(mask + 1) {
            let e = (start + probe) & mask;
            let k = self.table[2 * e as usize];
            if k == key {
                return Insert::Found(e);
            }
            if k == EMPTY_KEY {
                // The GPU's compareExchange succeeds here; a loser re-reads and sees `key`.
                self.table[2 * e as usize] = key;
                let slot = self.count;
                self.count += 1;
                self.table[2 * e as usize + 1] = slot;
                if slot < self.pool_capacity {
                    let b = unpack_key(key, self.origin);
                    self.coords[slot as usize] = [b[0], b[1], b[2], 0];
                }
                return Insert::Inserted { entry: e, slot };
            }
        }
        Insert::TableFull
    }

    /// Host-side insertion of brick `b` (tests, loading a map): grows table and pool as
    /// needed and returns the slot.
    pub fn insert(&mut self, b: [i32; 3]) -> Result<u32> {
        let key = pack_key(b, self.origin).ok_or_else(|| self.out_of_range(b, 0.0))?;
        loop {
            match self.insert_key(key) {
                Insert::Found(e) => return Ok(self.table[2 * e as usize + 1]),
                Insert::Inserted { slot, .. } => {
                    if self.count > self.pool_capacity {
                        self.grow_pool(self.count)?;
                    }
                    self.keep_load_low()?;
                    return Ok(slot);
                }
                Insert::TableFull => self.grow_table(self.capacity() * 2)?,
            }
        }
    }

    /// The error for brick `b` beyond the key range (`voxel` only sizes the message).
    pub fn out_of_range(&self, b: [i32; 3], voxel: f32) -> Error {
        Error::BrickOutOfRange { brick: b, origin: self.origin, limit: KEY_LIMIT, span_m: KEY_LIMIT as f32 * 8.0 * voxel }
    }

    /// Rehash every entry into a table of at least `min_capacity` entries (doubling
    /// further if some probe run would still exceed `MAX_PROBES`). Slots do not change,
    /// so the layers stay valid; stamps restart, so a pass rerun after growth rebuilds
    /// its active list from scratch.
    pub fn grow_table(&mut self, min_capacity: u32) -> Result<()> {
        let mut capacity = min_capacity.max(self.capacity()).max(16).next_power_of_two();
        'grow: loop {
            if capacity > MAX_TABLE_CAPACITY {
                return Err(Error::Capacity(format!(
                    "the brick hash table cannot grow past {MAX_TABLE_CAPACITY} entries ({} bricks allocated)",
                    self.count
                )));
            }
            let mask = capacity - 1;
            let mut table = vec![EMPTY_KEY; 2 * capacity as usize];
            for pair in self.table.chunks_exact(2).filter(|p| p[0] != EMPTY_KEY) {
                let start = hash_key(pair[0]) & mask;
                let free = (0..MAX_PROBES.min(capacity))
                    .map(|probe| ((start + probe) & mask) as usize)
                    .find(|&e| table[2 * e] == EMPTY_KEY);
                let Some(e) = free else {
                    capacity *= 2;
                    continue 'grow;
                };
                table[2 * e] = pair[0];
                table[2 * e + 1] = pair[1];
            }
            self.table = table;
            self.stamps = vec![0; capacity as usize];
            return Ok(());
        }
    }

    /// Between frames: double the table while more than half of it is used, so probe
    /// runs stay short and a frame rarely has to be rerun.
    pub fn keep_load_low(&mut self) -> Result<()> {
        if self.count as u64 * 2 > self.capacity() as u64 {
            let target = (self.count as u64 * 2 + 1).next_power_of_two().min(u32::MAX as u64 / 2) as u32;
            self.grow_table(target)?;
        }
        Ok(())
    }

    /// Reallocate the per-slot buffers to hold at least `min_capacity` bricks (doubling)
    /// and rebuild `coords` from the table, since slots handed out past the old capacity
    /// could not record theirs. The caller grows its layers to `pool_capacity` too.
    pub fn grow_pool(&mut self, min_capacity: u32) -> Result<()> {
        let mut capacity = self.pool_capacity.max(1);
        while capacity < min_capacity {
            capacity = capacity.checked_mul(2).ok_or_else(|| Error::Capacity(format!("a pool of {min_capacity} bricks")))?;
        }
        // Layers take 24 bytes per voxel; past 2^26 bricks (over 800 GB) growth is a bug.
        if capacity > 1 << 26 {
            return Err(Error::Capacity(format!("a pool of {capacity} bricks (asked for {min_capacity})")));
        }
        self.pool_capacity = capacity;
        self.coords.resize(capacity as usize, [0; 4]);
        for pair in self.table.chunks_exact(2).filter(|p| p[0] != EMPTY_KEY) {
            let b = unpack_key(pair[0], self.origin);
            self.coords[pair[1] as usize] = [b[0], b[1], b[2], 0];
        }
        Ok(())
    }

    /// Brick coordinates to slots: how a GPU index and its twin are compared, since the
    /// two may hand out slots in different orders.
    pub fn brick_map(&self) -> BTreeMap<[i32; 3], u32> {
        self.table
            .chunks_exact(2)
            .filter(|p| p[0] != EMPTY_KEY)
            .map(|p| (unpack_key(p[0], self.origin), p[1]))
            .collect()
    }
}

/// The TSDF, weight and colour layers over one brick index, slot-major
/// (`slot * 512 + local`), as three GPU storage buffers.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TsdfLayers {
    /// Truncated signed distance in units of the truncation, in [-1, 1]; positive in
    /// front of the surface (free space), as Open3D and nvblox.
    pub tsdf: Vec<f32>,
    /// Observations fused, capped at `weight_max`; 0 = never observed.
    pub weight: Vec<f32>,
    /// One `u32` per voxel, `r | g << 8 | b << 16 | n << 24`: the running mean of the
    /// colour in whole levels and `n`, the samples it averages (capped at
    /// [`color_count_cap`]); see [`blend_color`]. The colour keeps its own count because
    /// a voxel can be observed by depth where the colour image does not reach (or a frame
    /// has none), and the mean must count only the samples it averaged. Eight bits per
    /// channel, as nvblox, voxblox and InfiniTAM store voxel colour: a quarter of the
    /// bytes of four floats, and one storage word per access (colour reads and writes
    /// were 40 % of the integration on lavapipe as `vec4<f32>`).
    pub color: Vec<u32>,
}

impl TsdfLayers {
    pub fn new(pool_capacity: u32) -> TsdfLayers {
        let mut layers = TsdfLayers::default();
        layers.grow(pool_capacity);
        layers
    }

    /// Extend to `pool_capacity` bricks; existing voxels keep their values.
    pub fn grow(&mut self, pool_capacity: u32) {
        let n = pool_capacity as usize * BRICK_VOXELS;
        if n > self.tsdf.len() {
            self.tsdf.resize(n, 0.0);
            self.weight.resize(n, 0.0);
            self.color.resize(n, 0);
        }
    }

    /// GPU bytes per voxel of these layers.
    pub const BYTES_PER_VOXEL: usize = 4 + 4 + 4;
}

/// The most samples a voxel's colour mean counts: `weight_max`, at most 255 (8 bits).
pub fn color_count_cap(weight_max: f32) -> u32 {
    weight_max.clamp(1.0, 255.0) as u32
}

/// A colour word's mean (r, g, b) and sample count.
pub fn unpack_color(word: u32) -> ([u8; 3], u32) {
    ([word as u8, (word >> 8) as u8, (word >> 16) as u8], word >> 24)
}

/// One colour sample into a voxel's colour word (shaders/tsdf_integrate.wgsl
/// `blend_color`): per channel `(n * mean + sample + (n + 1) / 2) / (n + 1)` in integers,
/// the running mean rounded to the nearest level, then `n = min(n + 1, cap)`. Integer
/// arithmetic is exact on every device, so GPU and twin agree bit for bit. Rounding
/// means a sample moves a mean of `n` samples only when it differs by at least
/// `(n + 1) / 2` levels: the colour settles on the average of its first samples.
pub fn blend_color(word: u32, sample: [u32; 3], cap: u32) -> u32 {
    let n = word >> 24;
    let mean = |shift: u32, s: u32| ((n * ((word >> shift) & 0xFF) + s + (n + 1) / 2) / (n + 1)) << shift;
    mean(0, sample[0]) | mean(8, sample[1]) | mean(16, sample[2]) | (n + 1).min(cap) << 24
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colour_mean_rounds_to_levels_counts_and_caps() {
        let mut word = 0;
        for (sample, mean) in [([200, 0, 9], [200, 0, 9]), ([100, 255, 10], [150, 128, 10]), ([0, 0, 0], [100, 85, 7])] {
            word = blend_color(word, sample, 255);
            assert_eq!(unpack_color(word).0, mean, "after {sample:?}");
        }
        assert_eq!(unpack_color(word).1, 3);
        // At the cap the count stays and the mean still moves by (sample - mean) / (cap + 1).
        let capped = blend_color(100 | 2 << 24, [255, 0, 0], 2);
        assert_eq!(unpack_color(capped), ([152, 0, 0], 2));
        // A sample within (n + 1) / 2 levels of a mean of n samples leaves it where it is.
        assert_eq!(unpack_color(blend_color(100 | 9 << 24, [104, 0, 0], 255)).0[0], 100);
        assert_eq!(unpack_color(blend_color(100 | 9 << 24, [105, 0, 0], 255)).0[0], 101);
        assert_eq!(color_count_cap(1000.0), 255);
        assert_eq!(color_count_cap(7.5), 7);
    }

    #[test]
    fn keys_round_trip_and_refuse_the_far() {
        let origin = [3, -7, 100];
        for b in [[3, -7, 100], [3 + 511, -7 - 511, 100], [-508, 504, 611]] {
            let key = pack_key(b, origin).unwrap();
            assert_ne!(key, EMPTY_KEY);
            assert_eq!(unpack_key(key, origin), b);
        }
        assert_eq!(pack_key([3 + 512, 0, 100], origin), None);
        assert_eq!(pack_key([3, -7 - 512, 100], origin), None);
        assert_eq!(pack_key([i32::MIN, 0, 0], origin), None);
    }

    #[test]
    fn local_order_is_x_major() {
        assert_eq!(local_index([1, 0, 0]), 64);
        assert_eq!(local_index([0, 1, 0]), 8);
        for i in 0..BRICK_VOXELS {
            assert_eq!(local_index(local_coords(i)), i);
        }
    }
}
