//! CPU twin of shaders/lift.wgsl.

use rayon::prelude::*;

use super::fuse::support_words;
use super::tsdf_surface::{is_surface, SEEN_CROSSING};
use super::{label_channel, project_voxel, BrickWrites, GEOMETRY_TSDF, SEM_FEATURES, SEM_LABELS, SEM_PROBS};
use crate::brick_slots::SlotTable;
use crate::params::{PassParams, HIT_UNIT};

/// Per voxel: the observation `x_t` (C channels), visibility `v_t` and the weight of the
/// observation `w_t`, in `obs`, (C + 2) x N channel-major: planes 0..C are x, plane C
/// is v, plane C + 1 is w (the number of depth points behind a surface observation, 1
/// for an observed-free or ray observation, 0 where unseen; the hit-counting baselines
/// use it).
///
/// Depth mode: a voxel with hits this frame is a surface observation (hits are measured
/// points inside it, so they count even where the centre projects off the image): x is
/// the share of each channel (class evidence) or the mean feature. Otherwise its centre
/// is projected, and it is observed free (one-hot free; zero features) when it lies more
/// than `mu` in front of the measured depth, unseen when behind it, off-image, nearer
/// than `depth_min`, or where the depth is invalid.
/// Depth mode with the TSDF geometry (`surface` from `cpu::tsdf_surface`, a word per
/// voxel; empty for the hits geometry): surfaces come from the fused TSDF instead of
/// raw hits. A voxel `is_surface` calls a surface (from its word and its neighbours')
/// is a surface observation when it has hits (x from them as above: with the TSDF the
/// counters hold the evidence at the crossings this frame sees, `cpu::tsdf_surface`, or
/// where it sees none the depth points'), or else when its
/// centre projects onto valid depth within `mu` of it (x: that pixel's label,
/// probabilities or features, w = 1); a marked voxel seen otherwise is unseen (occluded,
/// or this frame's ray passes through it). An unmarked voxel is never a surface (points
/// without a zero crossing are depth noise): observed free when its centre is in front of
/// the measured depth at all (the zero level set does not pass through it, so none of it
/// is behind the surface; the frame's own TSDF band covers the first trunc in front of
/// the depth), unseen otherwise.
/// Ray mode: every voxel in the frustum (depth_min..depth_max) sees its pixel's
/// label, probabilities or features.
///
/// Runs over the voxels of the frame's active bricks (`cpu::active_bricks`), in
/// parallel over bricks (rayon), and writes only the voxels it sees: all C + 2 planes of
/// each, or with `PassParams::x_on_support` x on its support only (every reader walks
/// it); v of the others was zeroed by `active_bricks::reset`, and x and w are read only
/// where v is set.
#[allow(clippy::too_many_arguments)]
///
/// `xsupport` (support planes, `fuse::support_words`) gets the channels of each seen
/// voxel's x that are not zero, which gates and fuse walk instead of all C.
pub fn lift(p: &PassParams, slots: &SlotTable, active: &[u32], depth: &[f32], labels: &[u32], values: &[f32], hits: &[u32], surface: &[u32], obs: &mut [f32], xsupport: &mut [u32]) {
    let n = p.voxel_count();
    let (c, k) = (p.channels(), p.classes());
    let kind = p.image[2];
    let ray_mode = p.image[3] != 0;
    let tsdf = p.geometry[0] == GEOMETRY_TSDF;
    let obs = BrickWrites::new(obs);
    let xsupport = BrickWrites::new(xsupport);
    // A seen voxel's x (every channel, or those not zero with `x_on_support`), its
    // support, v and w.
    let seen = |voxel: usize, x: &[f32], w: f32| {
        for word in 0..support_words(c) {
            let mut bits = 0u32;
            for ch in 32 * word..c.min(32 * word + 32) {
                if x[ch] != 0.0 {
                    bits |= 1 << (ch % 32);
                }
                if x[ch] != 0.0 || !p.x_on_support() {
                    obs.set(ch * n + voxel, x[ch]);
                }
            }
            xsupport.set(word * n + voxel, bits);
        }
        obs.set(c * n + voxel, 1.0);
        obs.set((c + 1) * n + voxel, w);
    };
    // The pixel's evidence as x.
    let pixel_evidence = |x: &mut [f32], pixel: usize| {
        let label = label_channel(labels[pixel], kind == SEM_LABELS, k as u32) as usize;
        for (ch, x) in x.iter_mut().enumerate() {
            *x = match kind {
                SEM_PROBS if (1..=k).contains(&ch) => values[pixel * k + ch - 1],
                SEM_PROBS => 0.0,
                SEM_FEATURES => values[pixel * c + ch],
                _ => (ch == label) as u32 as f32,
            };
        }
    };
    active.par_iter().for_each(|&brick| {
        let mut x = vec![0.0f32; c];
        for (voxel, at) in slots.brick_voxels(brick) {
            if ray_mode {
                if let (Some(pixel), _) = project_voxel(p, at, true) {
                    pixel_evidence(&mut x, pixel);
                    seen(voxel, &x, 1.0);
                }
                continue;
            }
            let marked = tsdf && is_surface(surface, slots, voxel, at, p.geometry[1]);
            let points = hits[c * n + voxel];
            // With the TSDF a seen crossing holds class evidence though no point fell in.
            let crossed = tsdf && surface[voxel] & SEEN_CROSSING != 0;
            if (points > 0 || crossed) && (marked || !tsdf) {
                if kind == SEM_FEATURES {
                    for (ch, x) in x.iter_mut().enumerate() {
                        *x = hits[ch * n + voxel] as i32 as f32 / points as f32;
                    }
                } else {
                    let total: u32 = (0..c).map(|ch| hits[ch * n + voxel]).sum();
                    for (ch, x) in x.iter_mut().enumerate() {
                        *x = hits[ch * n + voxel] as f32 / total as f32;
                    }
                }
                seen(voxel, &x, points.max(HIT_UNIT) as f32 / HIT_UNIT as f32);
                continue;
            }
            if let (Some(pixel), z) = project_voxel(p, at, false) {
                let d = depth[pixel];
                if marked {
                    if d > 0.0 && (d - z).abs() <= p.depth[2] {
                        pixel_evidence(&mut x, pixel);
                        seen(voxel, &x, 1.0);
                    }
                    continue;
                }
                // Free: more than mu in front of the depth; with the TSDF, anywhere in front
                // (the surface does not pass through the voxel, so all of it is in front).
                let margin = if tsdf { 0.0 } else { p.depth[2] };
                if d > 0.0 && d - z > margin {
                    // one-hot(free); features see zeros
                    for (ch, x) in x.iter_mut().enumerate() {
                        *x = (ch == 0 && kind != SEM_FEATURES) as u32 as f32;
                    }
                    seen(voxel, &x, 1.0);
                }
            }
        }
    });
}
