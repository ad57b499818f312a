//! CPU twin of shaders/splat.wgsl.

use std::sync::atomic::{AtomicU32, Ordering};

use rayon::prelude::*;

use super::{label_channel, pixel_evidence, SEM_FEATURES, SEM_LABELS, SEM_PROBS};
use super::tsdf_surface::SEEN_CROSSING;
use crate::brick_slots::SlotTable;
use crate::camera::back_project;
use crate::params::{PassParams, HIT_UNIT};
use crate::Pose;

/// Pixels per invocation of splat.wgsl (and per task here): consecutive pixels of a row
/// mostly fall in one voxel, so a label image's points go in as runs.
pub const SPLAT_PIXELS: usize = 16;

/// Per pixel: back-project the (sanitised) depth to the scene frame and add the pixel's
/// evidence to the counters of the voxel it falls in, in units of 1/256 point:
/// a label adds a whole point to its channel, probabilities add their share to each
/// class (a pixel with none adds to "class unknown"), features add their signed values.
/// Plane C counts the points. Adds to `hits`, (C + 1) x N counters, channel-major,
/// which `active_bricks::reset` zeroed where the previous frame left points. A point
/// whose brick has no slot (the pool was full) is dropped. Pixels run in parallel
/// (rayon) with atomic adds, as on the GPU; integer adds commute, so the counts are
/// exact whatever the order.
///
/// `surface` (the TSDF geometry's words, `cpu::tsdf_surface`; empty for the hits
/// geometry): a voxel with `SEEN_CROSSING` took its class evidence from the crossings and
/// gets only its point count (plane C, the observation's weight; with features
/// nothing, the crossings count themselves).
#[allow(clippy::too_many_arguments)]
pub fn splat(p: &PassParams, slots: &SlotTable, depth: &[f32], labels: &[u32], values: &[f32], surface: &[u32], hits: &mut [u32]) {
    let n = p.voxel_count();
    let (c, k) = (p.channels(), p.classes());
    let grid = p.grid();
    let width = p.image[0] as usize;
    let kind = p.image[2];
    // Safety: AtomicU32 has u32's size and alignment, and `hits` is borrowed exclusively.
    let hits: &[AtomicU32] = unsafe { std::slice::from_raw_parts(hits.as_mut_ptr() as *const AtomicU32, hits.len()) };
    let add = |channel: usize, voxel: usize, units: u32| {
        hits[channel * n + voxel].fetch_add(units, Ordering::Relaxed);
    };
    let from_crossings = |voxel: usize| surface.get(voxel).is_some_and(|w| w & SEEN_CROSSING != 0);
    let pixel_voxel = |pixel: usize| -> Option<usize> {
        let d = depth[pixel];
        if !(d > 0.0) {
            return None;
        }
        let px = (pixel % width) as f32;
        let py = (pixel / width) as f32;
        let scene = Pose::apply_rows(&p.scene_from_camera, back_project(p.intrinsics, px, py, d));
        grid.voxel_of_point(scene).and_then(|c| slots.voxel(c))
    };
    // SPLAT_PIXELS pixels a task, as an invocation of the shader.
    depth.par_chunks(SPLAT_PIXELS).enumerate().for_each(|(chunk, run_pixels)| {
        let first = chunk * SPLAT_PIXELS;
        let pixels = first..first + run_pixels.len();
        if kind == SEM_PROBS || kind == SEM_FEATURES {
            for pixel in pixels {
                let Some(voxel) = pixel_voxel(pixel) else { continue };
                let crossed = from_crossings(voxel);
                if crossed && kind == SEM_FEATURES {
                    continue;
                }
                if !crossed {
                    pixel_evidence(p, labels, values, pixel, |channel, units| add(channel, voxel, units));
                }
                add(c, voxel, HIT_UNIT);
            }
            return;
        }
        // Labels (or none): runs of equal (voxel, channel), one add pair per run.
        let mut run: Option<(usize, usize, u32)> = None;
        let flush = |run: Option<(usize, usize, u32)>| {
            if let Some((voxel, channel, points)) = run {
                if !from_crossings(voxel) {
                    add(channel, voxel, points * HIT_UNIT);
                }
                add(c, voxel, points * HIT_UNIT);
            }
        };
        for pixel in pixels {
            let Some(voxel) = pixel_voxel(pixel) else { continue };
            let channel = label_channel(labels[pixel], kind == SEM_LABELS, k as u32) as usize;
            match &mut run {
                Some((v, ch, points)) if *v == voxel && *ch == channel => *points += 1,
                _ => flush(run.replace((voxel, channel, 1))),
            }
        }
        flush(run);
    });
}
