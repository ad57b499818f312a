//! The furniture palette: each piece built from boxes and vertical cylinders in a local
//! frame (footprint centred on the origin, back against the wall at -y, front facing +y,
//! standing on z = 0), with sizes drawn around real-world dimensions.
//!
//! Each [`Part`] has one class, so a whole part can be "seen as another class" by the
//! segmentation noise. Composite units (a desk with its chair and monitor, a bed with
//! pillows, a table with chairs and a box under it) keep their parts separate objects:
//! they touch but never share volume, and they hide one another from the camera, which is
//! what the occlusion-reappearance cycles of the trajectory are for.
//!
//! **Heights on the grid.** Surfaces that carry something (a mattress under pillows, a
//! cabinet under a tv, a table top, shelf boards) and the tops of most pieces are put at
//! whole voxels above the floor. The floor's top lies 1 cm below a voxel boundary (see
//! [`crate::room`]), so these surfaces do too: a top and what stands on it fall in
//! different voxel layers, and the ground truth's majority vote (which cannot give one
//! voxel two classes) labels each where the camera sees it. [`Heights`] does the rounding;
//! for voxels outside 2-25 cm it leaves heights as drawn.

use std::sync::OnceLock;

use memocc_core::ClassList;

use crate::geometry::{cuboid, cylinder, Shape};
use crate::rng::Rng;

/// EmbodiedScan class id by name. Panics on a typo: names are constants of this crate.
pub fn class_id(name: &str) -> u32 {
    static CLASSES: OnceLock<ClassList> = OnceLock::new();
    CLASSES.get_or_init(ClassList::embodiedscan).id(name).unwrap_or_else(|| panic!("{name:?} is not an EmbodiedScan class"))
}

/// One single-class object of a unit, in the unit's local frame.
#[derive(Clone, Debug)]
pub struct Part {
    pub name: &'static str,
    pub class: u32,
    pub shapes: Vec<Shape>,
}

/// A unit to place: its parts and the half extents of its footprint (x, y).
#[derive(Clone, Debug)]
pub struct Unit {
    pub kind: Kind,
    pub parts: Vec<Part>,
    pub half: [f32; 2],
}

/// What can be placed. Wall units stand with their back to a wall; the others anywhere.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    Bed,
    Couch,
    Cabinet,
    TvCabinet,
    Shelf,
    Desk,
    Wardrobe,
    Toilet,
    Sink,
    TableGroup,
    Lamp,
    Plant,
    /// A box (class `box`; the variant is not called `Box` so as not to shadow std's).
    Crate,
    Stool,
    Bin,
}

impl Kind {
    pub const WALL_UNITS: [Kind; 9] =
        [Kind::Bed, Kind::Couch, Kind::Cabinet, Kind::TvCabinet, Kind::Shelf, Kind::Desk, Kind::Wardrobe, Kind::Toilet, Kind::Sink];
    pub const SMALL_ITEMS: [Kind; 5] = [Kind::Lamp, Kind::Plant, Kind::Crate, Kind::Stool, Kind::Bin];
}

fn part(name: &'static str, shapes: Vec<Shape>) -> Part {
    Part { name, class: class_id(name), shapes }
}

/// Rounds heights to whole voxels above the floor (see the module docs).
#[derive(Clone, Copy, Debug)]
pub struct Heights {
    voxel: f32,
}

impl Heights {
    pub fn new(voxel: f32) -> Heights {
        Heights { voxel: if (0.02..=0.25).contains(&voxel) { voxel } else { 0.0 } }
    }

    /// `h` rounded to a whole number (at least one) of voxels.
    pub fn q(&self, h: f32) -> f32 {
        if self.voxel == 0.0 {
            h
        } else {
            (h / self.voxel).round().max(1.0) * self.voxel
        }
    }
}

/// A plain chair facing +y (seat centre at the origin, back at -y).
fn chair(q: Heights) -> Part {
    let (s, leg) = (0.21, 0.03);
    let (seat, top) = (q.q(0.45), q.q(0.92));
    let mut shapes = vec![cuboid([-s, -s, seat - 0.04], [s, s, seat]), cuboid([-s, -s, seat], [s, -s + 0.03, top])];
    for (x, y) in [(-s, -s), (s - leg, -s), (-s, s - leg), (s - leg, s - leg)] {
        shapes.push(cuboid([x, y, 0.0], [x + leg, y + leg, seat - 0.04]));
    }
    part("chair", shapes)
}

/// A screen on a foot (tv or monitor) standing at the back of a surface at height `z`.
fn screen(name: &'static str, width: f32, height: f32, back: f32, z: f32) -> Part {
    part(
        name,
        vec![
            cuboid([-0.14, back + 0.02, z], [0.14, back + 0.2, z + 0.02]),
            cuboid([-0.03, back + 0.05, z + 0.02], [0.03, back + 0.09, z + 0.08]),
            cuboid([-width / 2.0, back + 0.03, z + 0.08], [width / 2.0, back + 0.08, z + 0.08 + height]),
        ],
    )
}

fn place_part(p: Part, turns: u32, offset: [f32; 3]) -> Part {
    Part { shapes: p.shapes.iter().map(|s| s.placed(turns, offset)).collect(), ..p }
}

/// Build a unit. `shrink` (0 = full) asks for a smaller variant after a failed placement:
/// smaller footprint, fewer satellites. `q` rounds heights to the grid.
pub fn build(kind: Kind, rng: &mut Rng, shrink: u32, q: Heights) -> Unit {
    let f = 1.0 - 0.12 * shrink.min(4) as f32;
    let (parts, half) = match kind {
        Kind::Bed => {
            // Long axis along the wall (x), headboard at one end: fits a corner.
            let (l, w) = (rng.range(1.95, 2.1), rng.range(0.9, 1.45) * f.max(0.8));
            let (hl, hw) = (l / 2.0, w / 2.0);
            let mut bed = vec![
                cuboid([-hl, -hw, 0.0], [-hl + 0.06, hw, q.q(0.95)]),
                cuboid([-hl + 0.06, -hw, 0.0], [hl, hw, q.q(0.3)]),
                cuboid([-hl + 0.08, -hw + 0.02, q.q(0.3)], [hl - 0.02, hw - 0.02, q.q(0.5)]),
            ];
            let top = q.q(0.5);
            // Pillows a voxel's width (17 cm) from the headboard, so that the two do not
            // share voxels and outvote each other.
            let n = if w > 1.2 { 2 } else { 1 };
            let span = (w - 0.14) / n as f32;
            let mut parts = Vec::new();
            for k in 0..n {
                let y0 = -hw + 0.07 + span * k as f32;
                parts.push(part("pillow", vec![cuboid([-hl + 0.23, y0 + 0.03, top], [-hl + 0.58, y0 + span - 0.03, top + 0.12])]));
            }
            let mirror = rng.chance(0.5);
            if mirror {
                bed = bed.iter().map(Shape::mirrored_x).collect();
                for p in &mut parts {
                    p.shapes = p.shapes.iter().map(Shape::mirrored_x).collect();
                }
            }
            parts.insert(0, part("bed", bed));
            (parts, [hl, hw])
        }
        Kind::Couch => {
            let (w, d) = (rng.range(1.5, 2.2) * f, rng.range(0.8, 0.92));
            let (hw, hd, arm) = (w / 2.0, d / 2.0, 0.15);
            let couch = vec![
                cuboid([-hw + arm, -hd, 0.0], [hw - arm, hd, q.q(0.42)]),
                cuboid([-hw + arm, -hd, q.q(0.42)], [hw - arm, -hd + 0.2, q.q(0.85)]),
                cuboid([-hw, -hd, 0.0], [-hw + arm, hd, q.q(0.62)]),
                cuboid([hw - arm, -hd, 0.0], [hw, hd, q.q(0.62)]),
            ];
            (vec![part("couch", couch)], [hw, hd])
        }
        Kind::Cabinet | Kind::TvCabinet => {
            let tv = kind == Kind::TvCabinet;
            let (w, d, h) = (rng.range(if tv { 1.0 } else { 0.6 }, 1.3) * f, rng.range(0.4, 0.5), q.q(rng.range(0.55, 0.95)));
            let (hw, hd) = (w / 2.0, d / 2.0);
            let mut parts = vec![part("cabinet", vec![cuboid([-hw, -hd, 0.0], [hw, hd, h])])];
            if tv {
                let h_tv = if h > 0.8 { 0.45 } else { 0.6 };
                parts.push(screen("tv", (w - 0.15).min(1.2), h_tv, -hd, h));
            }
            (parts, [hw, hd])
        }
        Kind::Shelf => {
            // Boards a whole number of voxels apart, their tops on the grid.
            let pitch = q.q(0.34).max(0.25);
            let levels = (rng.range(1.4, 1.9) / pitch).round().max(2.0) as usize;
            let (w, d, h) = (rng.range(0.6, 1.0) * f, rng.range(0.3, 0.38), pitch * levels as f32);
            let (hw, hd, t) = (w / 2.0, d / 2.0, 0.02);
            let mut shelf = vec![
                cuboid([-hw, -hd, 0.0], [-hw + t, hd, h]),
                cuboid([hw - t, -hd, 0.0], [hw, hd, h]),
                cuboid([-hw + t, -hd, 0.0], [hw - t, -hd + t, h]),
            ];
            shelf.push(cuboid([-hw + t, -hd + t, 0.0], [hw - t, hd, t]));
            for k in 1..=levels {
                let z = pitch * k as f32;
                shelf.push(cuboid([-hw + t, -hd + t, z - t], [hw - t, hd, z]));
            }
            let mut parts = vec![part("shelf", shelf)];
            let bw = rng.range(0.2, 0.3).min(w - 2.0 * t - 0.06);
            if rng.chance(0.6) && bw >= 0.12 {
                // A box on one of the lower boards, hidden by the side panels from most angles.
                let k = 1 + rng.below(levels.min(3) - 1);
                let z = pitch * k as f32;
                let bh = rng.range(0.12, (pitch - t - 0.06).min(0.24));
                let x = rng.range(-hw + t + 0.03, hw - t - 0.03 - bw);
                parts.push(part("box", vec![cuboid([x, -hd + t + 0.02, z], [x + bw, hd - 0.03, z + bh])]));
            }
            (parts, [hw, hd])
        }
        Kind::Desk => {
            let (w, d, h) = (rng.range(1.0, 1.4) * f.max(0.9), rng.range(0.6, 0.7), q.q(rng.range(0.72, 0.76)));
            let (hw, hd, leg) = (w / 2.0, d / 2.0, 0.04);
            let mut desk = vec![cuboid([-hw, -hd, h - 0.03], [hw, hd, h])];
            for (x, y) in [(-hw + 0.02, -hd + 0.02), (hw - 0.02 - leg, -hd + 0.02), (-hw + 0.02, hd - 0.02 - leg), (hw - 0.02 - leg, hd - 0.02 - leg)] {
                desk.push(cuboid([x, y, 0.0], [x + leg, y + leg, h - 0.03]));
            }
            let mut parts = vec![part("desk", desk), screen("monitor", rng.range(0.45, 0.6), 0.32, -hd, h)];
            let mut depth = hd;
            if shrink < 2 {
                // The chair faces the desk, seat partly under the top.
                let cx = rng.range(-0.15, 0.15);
                parts.push(place_part(chair(q), 2, [cx, hd + 0.08, 0.0]));
                depth = hd + 0.08 + 0.21;
            }
            if rng.chance(0.5) {
                let x = if rng.chance(0.5) { hw - 0.25 } else { -hw + 0.25 };
                parts.push(part("bin", vec![cylinder(x, -hd + 0.2, 0.12, 0.0, q.q(0.32))]));
            }
            // Re-centre so that the footprint is symmetric about the origin in y.
            let shift = (depth - hd) / 2.0;
            let parts = parts.into_iter().map(|p| place_part(p, 0, [0.0, -shift, 0.0])).collect();
            (parts, [hw, (hd + depth) / 2.0])
        }
        Kind::Wardrobe => {
            let (w, d, h) = (rng.range(0.8, 1.2) * f, rng.range(0.55, 0.62), q.q(rng.range(1.85, 2.05)));
            (vec![part("wardrobe", vec![cuboid([-w / 2.0, -d / 2.0, 0.0], [w / 2.0, d / 2.0, h])])], [w / 2.0, d / 2.0])
        }
        Kind::Toilet => {
            let (hd, bowl) = (0.33, q.q(0.42));
            let toilet = vec![
                cuboid([-0.2, -hd, bowl], [0.2, -hd + 0.2, q.q(0.8)]),
                cuboid([-0.16, -hd, 0.0], [0.16, -hd + 0.3, bowl]),
                cylinder(0.0, hd - 0.2, 0.2, 0.0, bowl),
            ];
            (vec![part("toilet", toilet)], [0.2, hd])
        }
        Kind::Sink => {
            let (w, d) = (rng.range(0.5, 0.65), 0.46);
            let (hw, hd) = (w / 2.0, d / 2.0);
            let (basin, top) = (q.q(0.8), q.q(0.92).max(q.q(0.8) + 0.1));
            let sink = vec![cylinder(0.0, -hd + 0.14, 0.09, 0.0, basin), cuboid([-hw, -hd, basin], [hw, hd, top])];
            (vec![part("sink", sink)], [hw, hd])
        }
        Kind::TableGroup => table_group(rng, shrink, q),
        Kind::Lamp => {
            let r = rng.range(0.17, 0.22);
            let (shade, top) = (q.q(1.3), q.q(1.3) + q.q(0.3));
            let lamp = vec![cylinder(0.0, 0.0, 0.14, 0.0, 0.03), cylinder(0.0, 0.0, 0.015, 0.03, shade), cylinder(0.0, 0.0, r, shade, top)];
            (vec![part("lamp", lamp)], [r, r])
        }
        Kind::Plant => {
            let (rp, rf) = (rng.range(0.13, 0.18), rng.range(0.22, 0.3));
            let (pot, top) = (q.q(0.3), q.q(rng.range(0.7, 1.2)));
            (vec![part("plant", vec![cylinder(0.0, 0.0, rp, 0.0, pot), cylinder(0.0, 0.0, rf, pot, top)])], [rf, rf])
        }
        Kind::Crate => {
            let (w, d, h) = (rng.range(0.3, 0.6), rng.range(0.3, 0.5), q.q(rng.range(0.25, 0.5)));
            let mut parts = vec![part("box", vec![cuboid([-w / 2.0, -d / 2.0, 0.0], [w / 2.0, d / 2.0, h])])];
            if rng.chance(0.4) {
                // A smaller box stacked on top.
                let (w2, d2, h2) = (w * rng.range(0.5, 0.8), d * rng.range(0.5, 0.8), q.q(rng.range(0.15, 0.3)));
                parts.push(part("box", vec![cuboid([-w2 / 2.0, -d2 / 2.0, h], [w2 / 2.0, d2 / 2.0, h + h2])]));
            }
            (parts, [w / 2.0, d / 2.0])
        }
        Kind::Stool => {
            let r = rng.range(0.16, 0.2);
            let h = q.q(rng.range(0.45, 0.65));
            let stool = vec![cylinder(0.0, 0.0, 0.15, 0.0, 0.03), cylinder(0.0, 0.0, 0.025, 0.03, h - 0.04), cylinder(0.0, 0.0, r, h - 0.04, h)];
            (vec![part("stool", stool)], [r, r])
        }
        Kind::Bin => {
            let r = rng.range(0.12, 0.17);
            (vec![part("bin", vec![cylinder(0.0, 0.0, r, 0.0, q.q(rng.range(0.3, 0.45)))])], [r, r])
        }
    };
    Unit { kind, parts, half }
}

/// A table with chairs around it and a box under it: the occluders of the room's middle.
/// Chairs whose legs would meet the table's legs are left out.
fn table_group(rng: &mut Rng, shrink: u32, q: Heights) -> (Vec<Part>, [f32; 2]) {
    let f = 1.0 - 0.15 * shrink.min(3) as f32;
    let (w, d, h) = (rng.range(1.0, 1.6) * f, rng.range(0.7, 0.9) * f.max(0.8), q.q(rng.range(0.72, 0.76)));
    let (hw, hd) = (w / 2.0, d / 2.0);
    let mut table = vec![cuboid([-hw, -hd, h - 0.04], [hw, hd, h])];
    for (x, y) in [(-1.0f32, -1.0f32), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
        let (cx, cy) = (x * (hw - 0.07), y * (hd - 0.07));
        table.push(cuboid([cx - 0.025, cy - 0.025, 0.0], [cx + 0.025, cy + 0.025, h - 0.04]));
    }
    let table = part("table", table);
    let mut parts = vec![];
    let mut half = [hw, hd];
    if shrink < 3 {
        let per_side = if w >= 1.3 && shrink < 2 { 2 } else { 1 };
        let mut spots: Vec<(f32, f32, u32)> = Vec::new();
        for side in [-1.0f32, 1.0] {
            for k in 0..per_side {
                let x = if per_side == 1 { rng.range(-0.1, 0.1) } else { (k as f32 - 0.5) * hw };
                // A chair facing the table: turned 180 degrees on the +y side.
                spots.push((x, side * (hd + 0.1), if side > 0.0 { 2 } else { 0 }));
            }
            if shrink == 0 && rng.chance(0.5) {
                spots.push((side * (hw + 0.1), rng.range(-0.05, 0.05), if side > 0.0 { 1 } else { 3 }));
            }
        }
        for (x, y, turns) in spots {
            let c = place_part(chair(q), turns, [x, y, 0.0]);
            let clash = c.shapes.iter().any(|a| {
                table.shapes.iter().chain(parts.iter().flat_map(|p: &Part| p.shapes.iter())).any(|b| a.penetration(b) > -0.01)
            });
            if !clash && rng.chance(0.9) {
                half[0] = half[0].max(x.abs() + 0.21);
                half[1] = half[1].max(y.abs() + 0.21);
                parts.push(c);
            }
        }
    }
    // The box under the table: low enough to clear the top, and 12 cm clear of legs
    // (thin legs have many surface samples for their size and would take the box's voxels).
    for _ in 0..12 {
        let (bw, bd, bh) = (rng.range(0.25, 0.45), rng.range(0.2, 0.4), q.q(rng.range(0.2, 0.38)).min(h - 0.12));
        let (x, y) = (rng.range(-hw + 0.2, hw - 0.2), rng.range(-hd + 0.15, hd - 0.15));
        let b = part("box", vec![cuboid([x - bw / 2.0, y - bd / 2.0, 0.0], [x + bw / 2.0, y + bd / 2.0, bh])]);
        let clear = |p: &Part| {
            p.shapes.iter().all(|a| b.shapes.iter().all(|s| a.penetration(s) < -0.02 && (a.bounds().min[2] > bh || a.footprint_gap(s) >= 0.12)))
        };
        if clear(&table) && parts.iter().all(clear) {
            parts.push(b);
            break;
        }
    }
    parts.insert(0, table);
    (parts, half)
}
