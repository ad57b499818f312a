//! Furnishing a room, in the order that keeps a camera corridor open:
//!
//! 1. wall units (bed, couch, cabinets, shelf, desk with chair, wardrobe, toilet, sink),
//!    backs 3 cm off a wall, never in front of the door;
//! 2. the camera loop: 16 waypoints on rays from a hub (the free floor point nearest the
//!    centroid of the free floor), each the outermost point on its ray with 0.6 m to
//!    every footprint and 0.65 m to the walls, smoothed and
//!    then pulled inwards until the whole spline keeps 0.45 m / 0.5 m (the trajectory's
//!    promise is 0.3 m / 0.4 m; the margin absorbs height and chord effects). A loop that
//!    cannot be planned drops the last wall unit and tries again;
//! 3. a table group inside the loop, 0.6 m clear of it (smaller variants, then 0.45 m,
//!    until one fits);
//! 4. small items (lamp, plant, box, stool, bin) anywhere clear of the loop;
//! 5. pictures on free wall stretches.
//!
//! Every placement is checked solid against solid: pieces keep 3 cm from one another
//! (touching is allowed only inside a unit, e.g. a pillow on its bed) and may touch the
//! floor but never cut the shell.

use crate::furniture::{build, class_id, Heights, Kind, Part, Unit};
use crate::geometry::{Aabb, Shape};
use crate::path::LoopPath;
use crate::rng::Rng;
use crate::room::{Object, Role, Room};

/// Gap kept between separately placed pieces, metres.
const GAP: f32 = 0.03;
/// Planned clearance of the camera loop from footprints / walls (floor plane).
pub(crate) const LOOP_OBSTACLE: f32 = 0.45;
const LOOP_WALL: f32 = 0.5;
/// The table group keeps farther from the loop when it can, so the camera sees it whole
/// rather than from straight above.
const LOOP_CENTRE: f32 = 0.6;
pub(crate) const PER_SEGMENT: usize = 40;

fn to_objects(parts: &[Part], turns: u32, offset: [f32; 3]) -> Vec<Object> {
    parts.iter().map(|p| Object::new(p.name, p.class, Role::Furniture, p.shapes.iter().map(|s| s.placed(turns, offset)).collect())).collect()
}

fn footprints_overlap(a: &Aabb, b: &Aabb) -> bool {
    a.min[0] < b.max[0] && b.min[0] < a.max[0] && a.min[1] < b.max[1] && b.min[1] < a.max[1]
}

/// Can these new objects stand in the room as it is?
pub(crate) fn fits(room: &Room, new: &[Object], reserved: &[Aabb]) -> bool {
    new.iter().all(|o| {
        let b = &o.bounds;
        let inside = b.min[0] >= room.inner_min[0] + 0.005
            && b.max[0] <= room.inner_max[0] - 0.005
            && b.min[1] >= room.inner_min[1] + 0.005
            && b.max[1] <= room.inner_max[1] - 0.005
            && b.max[2] <= room.ceiling_z - 0.05;
        inside
            && !reserved.iter().any(|r| footprints_overlap(r, b))
            && room.objects.iter().all(|e| {
                let gap = if e.role == Role::Shell { 0.0 } else { GAP };
                e.bounds.overlap(b) <= -gap || o.shapes.iter().all(|s| e.shapes.iter().all(|t| s.penetration(t) <= -gap + 1e-6))
            })
    })
}

/// Footprint of a wall unit placed against wall `w` centred at `along`.
fn wall_offset(room: &Room, w: usize, unit: &Unit, along: f32) -> [f32; 3] {
    let (face, sign, a, _) = room.wall_frame(w);
    let n = face + sign * (GAP + unit.half[1]);
    if a == 0 { [along, n, room.floor_z] } else { [n, along, room.floor_z] }
}

fn place_wall_unit(room: &mut Room, rng: &mut Rng, kind: Kind, reserved: &[Aabb], heights: Heights) -> bool {
    for shrink in 0..4 {
        for _ in 0..25 {
            let unit = build(kind, rng, shrink, heights);
            let w = rng.below(4);
            let [lo, hi] = room.wall_span(w);
            let along = rng.range(lo + unit.half[0] + 0.03, hi - unit.half[0] - 0.03);
            let objects = to_objects(&unit.parts, w as u32, wall_offset(room, w, &unit, along));
            if fits(room, &objects, reserved) {
                room.objects.extend(objects);
                return true;
            }
        }
    }
    false
}

/// Floor-plane clearances of a point: to the walls, and to every non-shell footprint.
fn clearances(room: &Room, p: [f32; 2]) -> (f32, f32) {
    let wall = (p[0] - room.inner_min[0]).min(room.inner_max[0] - p[0]).min(p[1] - room.inner_min[1]).min(room.inner_max[1] - p[1]);
    let obstacle = room.objects.iter().filter(|o| o.role != Role::Shell).map(|o| o.bounds.footprint_distance(p)).fold(f32::INFINITY, f32::min);
    (wall, obstacle)
}

/// Plan the camera loop around what stands in the room now (see the module docs).
fn plan_loop(room: &Room) -> Option<Vec<[f32; 2]>> {
    const K: usize = 16;
    // The loop's hub: the free floor point nearest the centroid of the free floor (the
    // room's centre may lie next to a large piece along one wall).
    let free = |p: [f32; 2]| {
        let (wall, obstacle) = clearances(room, p);
        wall >= LOOP_WALL + 0.15 && obstacle >= LOOP_OBSTACLE + 0.15
    };
    let cells: Vec<[f32; 2]> = (0..=60)
        .flat_map(|i| (0..=60).map(move |j| (i, j)))
        .map(|(i, j)| {
            let (fx, fy) = (i as f32 / 60.0, j as f32 / 60.0);
            [room.inner_min[0] + fx * (room.inner_max[0] - room.inner_min[0]), room.inner_min[1] + fy * (room.inner_max[1] - room.inner_min[1])]
        })
        .filter(|&p| free(p))
        .collect();
    if cells.is_empty() {
        return None;
    }
    let mean = cells.iter().fold([0.0, 0.0], |a, p| [a[0] + p[0], a[1] + p[1]]).map(|v| v / cells.len() as f32);
    let c = *cells.iter().min_by(|a, b| {
        let d = |p: &[f32; 2]| (p[0] - mean[0]).powi(2) + (p[1] - mean[1]).powi(2);
        d(a).total_cmp(&d(b))
    })?;
    let dirs: Vec<[f32; 2]> = (0..K).map(|k| std::f32::consts::TAU * (k as f32 + 0.5) / K as f32).map(|a| [a.cos(), a.sin()]).collect();
    let point = |k: usize, r: f32| [c[0] + r * dirs[k][0], c[1] + r * dirs[k][1]];
    let mut r = vec![0.0f32; K];
    for k in 0..K {
        let d = dirs[k];
        let reach = (0..2)
            .map(|a| if d[a] > 0.0 { (room.inner_max[a] - c[a]) / d[a] } else { (room.inner_min[a] - c[a]) / d[a] })
            .fold(f32::INFINITY, f32::min);
        let mut t = reach;
        while !free(point(k, t)) {
            t -= 0.02;
            if t < 0.3 {
                return None;
            }
        }
        r[k] = t;
    }
    // No sharp bulges: a waypoint may stand out at most 0.15 m beyond its neighbours'
    // mean (only ever pulled inwards, which the clearances above allow).
    for _ in 0..4 {
        let prev = r.clone();
        for k in 0..K {
            r[k] = r[k].min(0.5 * (prev[(k + K - 1) % K] + prev[(k + 1) % K]) + 0.15);
        }
    }
    for _ in 0..120 {
        let waypoints: Vec<[f32; 2]> = (0..K).map(|k| point(k, r[k])).collect();
        let path = LoopPath::new(&waypoints, PER_SEGMENT);
        let bad = path.points.iter().position(|&p| {
            let (wall, obstacle) = clearances(room, p);
            wall < LOOP_WALL || obstacle < LOOP_OBSTACLE
        });
        match bad {
            None => return Some(waypoints),
            Some(i) => {
                let seg = i / PER_SEGMENT;
                for k in [seg, (seg + 1) % K] {
                    r[k] -= 0.04;
                    if r[k] < 0.3 {
                        return None;
                    }
                }
            }
        }
    }
    None
}

/// Minimum floor-plane distance from the loop to a set of objects' footprints.
pub(crate) fn loop_clearance(path: &LoopPath, objects: &[Object]) -> f32 {
    path.points.iter().flat_map(|&p| objects.iter().map(move |o| o.bounds.footprint_distance(p))).fold(f32::INFINITY, f32::min)
}

/// Where a free-standing piece may go.
#[derive(Clone, Copy)]
struct FreeSpot<'a> {
    path: &'a LoopPath,
    reserved: &'a [Aabb],
    /// Wholly inside the camera loop (the table group), or anywhere clear of it.
    inside_loop: bool,
    /// Floor-plane clearance from the loop.
    clearance: f32,
    /// Smaller variants to try, and random positions per variant.
    shrinks: u32,
    tries: usize,
    heights: Heights,
}

fn place_free(room: &mut Room, rng: &mut Rng, kind: Kind, spot: &FreeSpot) -> bool {
    let FreeSpot { path, reserved, inside_loop, clearance, shrinks, tries, heights } = *spot;
    let (lo, hi) = (room.inner_min, room.inner_max);
    for shrink in 0..shrinks {
        for _ in 0..tries {
            let unit = build(kind, rng, shrink, heights);
            let turns = rng.below(4) as u32;
            let (x, y) = (rng.range(lo[0] + 0.3, hi[0] - 0.3), rng.range(lo[1] + 0.3, hi[1] - 0.3));
            let objects = to_objects(&unit.parts, turns, [x, y, room.floor_z]);
            let in_place = !inside_loop
                || objects.iter().all(|o| {
                    let b = &o.bounds;
                    [[b.min[0], b.min[1]], [b.max[0], b.min[1]], [b.min[0], b.max[1]], [b.max[0], b.max[1]]].iter().all(|&q| path.contains(q))
                });
            if in_place && loop_clearance(path, &objects) >= clearance && fits(room, &objects, reserved) {
                room.objects.extend(objects);
                return true;
            }
        }
    }
    false
}

/// Pictures: thin boards on the walls at eye height, away from openings.
fn place_picture(room: &mut Room, rng: &mut Rng, path: &LoopPath) {
    for _ in 0..20 {
        let w = rng.below(4);
        let [lo, hi] = room.wall_span(w);
        let (width, height) = (rng.range(0.4, 0.8), rng.range(0.3, 0.6));
        let a = rng.range(lo + 0.2, hi - 0.2 - width);
        let z = room.floor_z + rng.range(1.2, 1.5);
        let clear_of_openings = room.openings.iter().all(|o| o.wall != w || a + width < o.along[0] - 0.15 || a > o.along[1] + 0.15);
        let shape: Shape = room.wall_box(w, [a, a + width], [0.0, 0.02], [z, z + height]);
        let obj = vec![Object::new("picture", class_id("picture"), Role::Fixture, vec![shape])];
        if clear_of_openings && loop_clearance(path, &obj) >= LOOP_OBSTACLE && fits(room, &obj, &[]) {
            room.objects.extend(obj);
            return;
        }
    }
}

/// Furnish `room` (see the module docs); `reserved` are footprints kept clear.
pub(crate) fn furnish(room: &mut Room, rng: &mut Rng, reserved: &[Aabb], heights: Heights) {
    let shell_count = room.objects.len();
    let mut kinds = Kind::WALL_UNITS.to_vec();
    rng.shuffle(&mut kinds);
    // Fewer wall units in small rooms, so that the loop leaves room for a table group.
    let perimeter = 2.0 * (room.inner_max[0] - room.inner_min[0] + room.inner_max[1] - room.inner_min[1]);
    let wanted = if perimeter < 19.5 { 3 + rng.below(3) } else { 4 + rng.below(4) };
    // Large pieces first, while the walls are still free.
    let size_rank = |k: &Kind| match k {
        Kind::Bed => 0,
        Kind::Couch => 1,
        Kind::Desk | Kind::Wardrobe => 2,
        _ => 3,
    };
    let mut chosen: Vec<Kind> = kinds.into_iter().take(wanted).collect();
    chosen.sort_by_key(size_rank);
    let mut groups: Vec<usize> = Vec::new();
    for kind in chosen {
        let start = room.objects.len();
        if place_wall_unit(room, rng, kind, reserved, heights) {
            groups.push(start);
        }
    }
    let waypoints = loop {
        if let Some(w) = plan_loop(room) {
            break w;
        }
        // Drop the last wall unit and plan again. Should even the bare shell defeat the
        // planner, a 0.5 m circle round the centre is always clear: the room is at least
        // 4 m across and its fixtures (door panel, sills) stay within 0.9 m of the walls.
        match groups.pop() {
            Some(start) => room.objects.truncate(start),
            None => {
                room.objects.truncate(shell_count);
                let c = room.centre();
                break (0..16).map(|k| std::f32::consts::TAU * k as f32 / 16.0).map(|a| [c[0] + 0.5 * a.cos(), c[1] + 0.5 * a.sin()]).collect();
            }
        }
    };
    let path = LoopPath::new(&waypoints, PER_SEGMENT);
    room.camera_loop = waypoints;

    let centre = FreeSpot { path: &path, reserved, inside_loop: true, clearance: LOOP_CENTRE, shrinks: 3, tries: 30, heights };
    if !place_free(room, rng, Kind::TableGroup, &centre) {
        place_free(room, rng, Kind::TableGroup, &FreeSpot { clearance: LOOP_OBSTACLE, shrinks: 5, ..centre });
    }
    let anywhere = FreeSpot { inside_loop: false, clearance: LOOP_OBSTACLE, shrinks: 1, tries: 40, ..centre };
    let small = 2 + rng.below(3);
    for _ in 0..small {
        let kind = Kind::SMALL_ITEMS[rng.below(Kind::SMALL_ITEMS.len())];
        place_free(room, rng, kind, &anywhere);
    }
    for _ in 0..1 + rng.below(2) {
        place_picture(room, rng, &path);
    }
}
