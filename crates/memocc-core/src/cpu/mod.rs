//! The CPU twin of every GPU pass. `cpu::NAME` has the inputs and outputs of
//! `shaders/NAME.wgsl` and the same arithmetic in the same order, written to be read
//! side by side with it. Twins are plain and pure (slices in, vectors out) so that they
//! can also carry training later.

pub mod active_bricks;
pub mod decode;
pub mod fuse;
pub mod gates;
pub mod lift;
pub mod marching_cubes;
pub mod marching_cubes_tables;
pub mod pool;
pub mod project_vote;
pub mod render_lines;
pub mod render_mesh;
pub mod render_visible;
pub mod render_voxels;
pub mod splat;
pub mod tsdf_allocate;
pub mod tsdf_integrate;
pub mod tsdf_surface;
pub mod upsample;

use crate::params::{FEATURE_LIMIT, HIT_UNIT};

/// Semantics codes (`Semantics::code`, `SEM_*` in prelude.wgsl).
pub const SEM_LABELS: u32 = 1;
pub const SEM_PROBS: u32 = 2;
pub const SEM_FEATURES: u32 = 3;

/// Geometry codes (`Geometry::code`, `GEOMETRY_*` in prelude.wgsl).
pub const GEOMETRY_HITS: u32 = 0;
pub const GEOMETRY_TSDF: u32 = 1;

/// A probability as splat units. Mirrors `quantise_prob` in prelude.wgsl.
#[inline]
pub fn quantise_prob(p: f32) -> u32 {
    (p.clamp(0.0, 1.0) * HIT_UNIT as f32 + 0.5).floor() as u32
}

/// A feature value as signed splat units, in a u32 (two's complement adds wrap right).
/// Mirrors `quantise_feature` in prelude.wgsl.
#[inline]
pub fn quantise_feature(f: f32) -> u32 {
    ((f.clamp(-FEATURE_LIMIT, FEATURE_LIMIT) * HIT_UNIT as f32 + 0.5).floor() as i32) as u32
}

/// Evidence channel of a pixel's label: 1..=K are classes; void (0) and ids above K
/// are "occupied, class unknown" (K + 1). Mirrors `label_channel` in prelude.wgsl.
#[inline]
pub fn label_channel(label: u32, has_labels: bool, classes: u32) -> u32 {
    if has_labels && label >= 1 && label <= classes {
        label
    } else {
        classes + 1
    }
}

/// A pixel's evidence as splat counts it, in 1/256 of a point: `add(channel, units)`
/// for each channel it adds to (a label: a point to its channel, or to "class unknown";
/// probabilities: their share to each class, none to "class unknown"; features: their
/// signed values), not the point count (plane C). splat.wgsl (`splat_values`, the label
/// runs) and tsdf_surface.wgsl (`add_crossing_evidence`) add the same.
pub fn pixel_evidence(p: &crate::params::PassParams, labels: &[u32], values: &[f32], pixel: usize, mut add: impl FnMut(usize, u32)) {
    let (c, k) = (p.channels(), p.classes());
    match p.image[2] {
        SEM_PROBS => {
            let mut any = false;
            for class in 0..k {
                let q = quantise_prob(values[pixel * k + class]);
                if q > 0 {
                    add(1 + class, q);
                    any = true;
                }
            }
            if !any {
                add(k + 1, HIT_UNIT);
            }
        }
        SEM_FEATURES => (0..c).for_each(|ch| add(ch, quantise_feature(values[pixel * c + ch]))),
        kind => add(label_channel(labels[pixel], kind == SEM_LABELS, k as u32) as usize, HIT_UNIT),
    }
}

/// Mirrors `sigmoid` in prelude.wgsl.
#[inline]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// Where the centre of the voxel at grid coordinates `at` lands in the image: the pixel
/// index, or None when it is closer than `depth_min`, beyond `depth_max` (`limit_far`),
/// or outside the image. Returns the camera-frame depth z too. Mirrors `project_cell`
/// in prelude.wgsl.
#[inline]
pub fn project_voxel(p: &crate::params::PassParams, at: [u32; 3], limit_far: bool) -> (Option<usize>, f32) {
    project_point(p, p.grid().voxel_centre(at), limit_far)
}

/// [`project_voxel`] for any scene point. Mirrors `project_point` in prelude.wgsl.
#[inline]
pub fn project_point(p: &crate::params::PassParams, scene: [f32; 3], limit_far: bool) -> (Option<usize>, f32) {
    let c = crate::Pose::apply_rows(&p.camera_from_scene, scene);
    let z = c[2];
    if !(z >= p.depth[0]) || (limit_far && z > p.depth[1]) {
        return (None, z);
    }
    let [fx, fy, cx, cy] = p.intrinsics;
    let u = fx * c[0] / z + cx;
    let v = fy * c[1] / z + cy;
    let px = (u + 0.5).floor();
    let py = (v + 0.5).floor();
    if !(px >= 0.0 && px < p.image[0] as f32 && py >= 0.0 && py < p.image[1] as f32) {
        return (None, z);
    }
    (Some(py as usize * p.image[0] as usize + px as usize), z)
}

/// A buffer that the bricks of a parallel twin write at disjoint voxels, as the GPU's
/// invocations write theirs: a brick list names each brick once and a voxel lies in one
/// brick, so no two threads touch one element. Reads of elements another brick writes
/// in the same pass do not happen (each twin says which buffers it reads and writes).
pub(crate) struct BrickWrites<'a, T> {
    ptr: *mut T,
    len: usize,
    _buffer: std::marker::PhantomData<&'a mut [T]>,
}

// Safety: see the type's comment; every pass that shares one writes disjoint elements.
unsafe impl<T: Send> Send for BrickWrites<'_, T> {}
unsafe impl<T: Send> Sync for BrickWrites<'_, T> {}

impl<'a, T: Copy> BrickWrites<'a, T> {
    pub(crate) fn new(buffer: &'a mut [T]) -> Self {
        BrickWrites { ptr: buffer.as_mut_ptr(), len: buffer.len(), _buffer: std::marker::PhantomData }
    }

    #[inline]
    pub(crate) fn get(&self, i: usize) -> T {
        assert!(i < self.len);
        // Safety: in bounds; only the brick that writes element i reads it.
        unsafe { *self.ptr.add(i) }
    }

    #[inline]
    pub(crate) fn set(&self, i: usize, value: T) {
        assert!(i < self.len);
        // Safety: in bounds; element i belongs to one voxel, so to one thread.
        unsafe { *self.ptr.add(i) = value }
    }
}
