//! The voxel grid (docs/ARCHITECTURE.md section 3). One voxel order everywhere, on the GPU, in the
//! CPU twins and in files: `index = (ix * ny + iy) * nz + iz`, numpy C-order for shape
//! (nx, ny, nz). Multi-channel grids are channel-major planes: channel k of voxel i
//! lives at `k * N + i`.

use crate::{Error, Result};

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridSpec {
    /// Scene-frame corner of voxel (0, 0, 0), metres.
    pub min: [f32; 3],
    /// Edge length of a voxel, metres.
    pub voxel: f32,
    pub dims: [u32; 3],
}

impl GridSpec {
    /// The EmbodiedScan occupancy grid: 40 x 40 x 16 voxels of 0.16 m over
    /// x, y in [-3.2, 3.2] m and z in [-0.78, 1.78] m of the z-up scene frame.
    pub const EMBODIEDSCAN: GridSpec =
        GridSpec { min: [-3.2, -3.2, -0.78], voxel: 0.16, dims: [40, 40, 16] };

    /// The most voxels of a grid: its dense outputs (`occupancy.npy`, ...) are allocated whole.
    pub const MAX_DENSE_VOXELS: usize = 1 << 30;

    /// Saturating: a grid too large to count (2^96 voxels, or 2^32 on wasm32) counts as
    /// `usize::MAX`, which `validate` refuses, instead of wrapping to a small number.
    pub fn voxel_count(&self) -> usize {
        self.dims.iter().fold(1usize, |n, &d| n.saturating_mul(d as usize))
    }

    pub fn validate(&self) -> Result<()> {
        if !(self.voxel.is_finite() && self.voxel > 0.0) || self.min.iter().any(|m| !m.is_finite()) {
            return Err(Error::Config(format!("grid {self:?}: voxel size and corner must be finite, voxel > 0")));
        }
        if self.dims.contains(&0) {
            return Err(Error::Config(format!("grid {self:?}: every dimension must be at least 1")));
        }
        // The semantic layers are sparse (`brick_slots`); the dense outputs are not.
        if self.voxel_count() > Self::MAX_DENSE_VOXELS {
            return Err(Error::Config(format!("grid {self:?}: {} voxels is more than the dense outputs hold (2^30)", self.voxel_count())));
        }
        Ok(())
    }

    /// Linear index of voxel (ix, iy, iz) in the dense outputs (numpy C-order). The
    /// semantic layers themselves are stored by voxel id on a brick pool
    /// (`brick_slots::SlotTable::voxel`).
    #[inline]
    pub fn voxel_index(&self, ix: u32, iy: u32, iz: u32) -> usize {
        ((ix * self.dims[1] + iy) * self.dims[2] + iz) as usize
    }

    /// Inverse of [`voxel_index`](Self::voxel_index).
    #[inline]
    pub fn voxel_coords(&self, index: usize) -> [u32; 3] {
        let i = index as u32;
        let nz = self.dims[2];
        let ny = self.dims[1];
        [i / (ny * nz), (i / nz) % ny, i % nz]
    }

    /// Scene-frame centre of a voxel: `min + (i + 0.5) * voxel`.
    #[inline]
    pub fn voxel_centre(&self, [ix, iy, iz]: [u32; 3]) -> [f32; 3] {
        [
            self.min[0] + (ix as f32 + 0.5) * self.voxel,
            self.min[1] + (iy as f32 + 0.5) * self.voxel,
            self.min[2] + (iz as f32 + 0.5) * self.voxel,
        ]
    }

    /// The voxel that contains a scene-frame point, or None outside the grid.
    /// Mirrors `voxel_cell_of_point` in prelude.wgsl (same operations, same order): it
    /// multiplies by `1 / voxel`, which rounds the same on every device.
    #[inline]
    pub fn voxel_of_point(&self, p: [f32; 3]) -> Option<[u32; 3]> {
        let inv_voxel = 1.0 / self.voxel;
        let mut out = [0u32; 3];
        for a in 0..3 {
            let f = ((p[a] - self.min[a]) * inv_voxel).floor();
            if !(f >= 0.0 && f < self.dims[a] as f32) {
                return None;
            }
            out[a] = f as u32;
        }
        Some(out)
    }

    /// Half the voxel diagonal: the default truncation `mu` of the depth lift.
    pub fn half_diagonal(&self) -> f32 {
        0.5 * 3f32.sqrt() * self.voxel
    }
}

impl std::str::FromStr for GridSpec {
    type Err = Error;

    /// `embodiedscan`, or `MINX,MINY,MINZ,VOXEL,NX,NY,NZ` (metres, whole dims).
    fn from_str(text: &str) -> Result<GridSpec> {
        if text == "embodiedscan" {
            return Ok(GridSpec::EMBODIEDSCAN);
        }
        let bad = || Error::Config(format!("grid '{text}': expected `embodiedscan` or MINX,MINY,MINZ,VOXEL,NX,NY,NZ"));
        let v: Vec<f64> = text.split(',').map(|t| t.trim().parse::<f64>()).collect::<Result<_, _>>().map_err(|_| bad())?;
        if v.len() != 7 || v[4..].iter().any(|d| d.fract() != 0.0 || *d < 1.0 || *d > u32::MAX as f64) {
            return Err(bad());
        }
        let grid = GridSpec { min: [v[0] as f32, v[1] as f32, v[2] as f32], voxel: v[3] as f32, dims: [v[4] as u32, v[5] as u32, v[6] as u32] };
        grid.validate()?;
        Ok(grid)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_grid_too_large_to_count_is_refused_not_wrapped() {
        // 2^32 x 2^32 x 2^32 - 1 wraps a u64 product to a small number.
        let huge = GridSpec { min: [0.0; 3], voxel: 0.05, dims: [u32::MAX, 65537, 65537] };
        assert_eq!(huge.voxel_count(), usize::MAX);
        assert!(huge.validate().unwrap_err().to_string().contains("more than the dense outputs hold"));
        assert_eq!(GridSpec { dims: [40, 40, 16], ..huge }.voxel_count(), 25600);
    }
}
