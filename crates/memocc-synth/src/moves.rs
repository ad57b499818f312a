//! Objects that move between visits: at one frame of the walk, a few pieces of furniture
//! are carried to another free spot on the floor, so that a map has to forget where they
//! stood and learn where they stand now.
//!
//! What moves is a *group*: a piece standing on the floor together with whatever touches
//! it (the pillows on a bed, the tv on its cabinet, a box on a shelf board), translated
//! as one (no turning). Pieces of different units keep 3 cm apart, so touching picks out
//! exactly what rests on what. The new spot obeys the layout's rules ([`crate::layout`]):
//! 3 cm from every other piece, inside the walls, out of the door's swing, and 0.45 m
//! clear of the camera loop, and its footprint does not overlap the old one.
//!
//! A move must be observable, so candidates are judged on small previews of the walk
//! (64 x 48 renders, independent of the output size): the group is seen before the move
//! frame, its old place is seen again after it, and its new place is seen after it.
//! Choices come from the seed's own stream, so the same options move the same groups.

use memocc_core::{GridSpec, Pose};
use serde_json::{json, Value};

use crate::geometry::Aabb;
use crate::layout;
use crate::path::LoopPath;
use crate::render::{render, scannet_intrinsics};
use crate::rng::{stream, Rng};
use crate::room::{Object, Role, Room};
use crate::scene::short;
use crate::truth::occupancy_dense;

/// Preview size for the visibility checks.
const PREVIEW: (u32, u32) = (64, 48);
/// Pixels of a preview (of 3072) that count as "seen".
const MIN_PIXELS: usize = 12;
/// Random spots tried per group, and how many of those that fit get a visibility check.
const SPOT_TRIES: usize = 300;
const VIEW_CHECKS: usize = 12;
/// Closer than this counts as touching (pieces of different units keep 3 cm apart).
const TOUCH: f32 = -0.01;

/// How the ground truth changed between two states, in voxels.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct VoxelChanges {
    /// Occupied before, empty after.
    pub vacated: usize,
    /// Empty before, occupied after.
    pub occupied: usize,
    /// Occupied in both, with another label.
    pub relabelled: usize,
}

impl VoxelChanges {
    pub fn between(before: &[u16], after: &[u16]) -> VoxelChanges {
        let mut c = VoxelChanges::default();
        for (&b, &a) in before.iter().zip(after) {
            match (b != 0, a != 0) {
                (true, false) => c.vacated += 1,
                (false, true) => c.occupied += 1,
                (true, true) if a != b => c.relabelled += 1,
                _ => {}
            }
        }
        c
    }
}

/// One moved group.
#[derive(Clone, Debug)]
pub struct Move {
    /// Indices in `Room::objects` (the same in both states): the floor-standing piece
    /// first, then what it carries.
    pub objects: Vec<usize>,
    pub name: &'static str,
    pub class: u32,
    /// Bounds of the whole group before and after.
    pub old: Aabb,
    pub new: Aabb,
    /// This move's own change of the ground truth (the state after the earlier moves
    /// against the state after this one).
    pub changes: VoxelChanges,
}

/// The room after the moves, and what moved.
#[derive(Clone, Debug)]
pub struct Moves {
    /// First frame that sees the moved room.
    pub frame: usize,
    pub requested: usize,
    pub moves: Vec<Move>,
    pub after: Room,
}

/// Groups of furniture that touch one another, each sorted, the lowest piece first.
fn groups(room: &Room) -> Vec<Vec<usize>> {
    let furniture: Vec<usize> = (0..room.objects.len()).filter(|&i| room.objects[i].role == Role::Furniture).collect();
    let touch = |a: &Object, b: &Object| a.shapes.iter().any(|s| b.shapes.iter().any(|t| s.penetration(t) > TOUCH));
    let mut group_of: Vec<Option<usize>> = vec![None; room.objects.len()];
    let mut out: Vec<Vec<usize>> = Vec::new();
    for &seed in &furniture {
        if group_of[seed].is_some() {
            continue;
        }
        let g = out.len();
        let (mut members, mut todo) = (vec![seed], vec![seed]);
        group_of[seed] = Some(g);
        while let Some(i) = todo.pop() {
            for &j in &furniture {
                if group_of[j].is_none() && touch(&room.objects[i], &room.objects[j]) {
                    group_of[j] = Some(g);
                    members.push(j);
                    todo.push(j);
                }
            }
        }
        members.sort_by(|&a, &b| room.objects[a].bounds.min[2].total_cmp(&room.objects[b].bounds.min[2]).then(a.cmp(&b)));
        out.push(members);
    }
    out
}

fn bounds_of(room: &Room, group: &[usize]) -> Aabb {
    group.iter().map(|&i| room.objects[i].bounds).reduce(|a, b| a.union(&b)).expect("a group has members")
}

/// Per pose, the preview's pixel count of every object (index as in `Room::objects`).
fn object_pixels(room: &Room, pose: &Pose) -> Vec<usize> {
    let (w, h) = PREVIEW;
    let mut counts = vec![0; room.objects.len() + 1];
    for &o in &render(room, pose, &scannet_intrinsics(w, h), w, h).objects {
        counts[o as usize] += 1;
    }
    counts.remove(0);
    counts
}

fn seen(pixels: &[usize], group: &[usize]) -> bool {
    group.iter().map(|&i| pixels[i]).sum::<usize>() >= MIN_PIXELS
}

/// A spot for `group` (translation only) that fits the layout's rules and is seen from
/// `after` (the poses from the move on); None when no try succeeds.
fn new_spot(room: &Room, group: &[usize], after: &[Pose], door: &Aabb, path: &LoopPath, rng: &mut Rng) -> Option<Vec<Object>> {
    let old = bounds_of(room, group);
    let (lo, hi) = (room.inner_min, room.inner_max);
    let size = [old.max[0] - old.min[0], old.max[1] - old.min[1]];
    if size[0] + 0.02 >= hi[0] - lo[0] || size[1] + 0.02 >= hi[1] - lo[1] {
        return None;
    }
    // The room without the group, to test the new spot against.
    let mut rest = room.clone();
    rest.objects = room.objects.iter().enumerate().filter(|(i, _)| !group.contains(i)).map(|(_, o)| o.clone()).collect();
    let mut checks = 0;
    for _ in 0..SPOT_TRIES {
        let x = rng.range(lo[0] + 0.01, hi[0] - 0.01 - size[0]);
        let y = rng.range(lo[1] + 0.01, hi[1] - 0.01 - size[1]);
        let offset = [x - old.min[0], y - old.min[1], 0.0];
        let moved: Vec<Object> = group
            .iter()
            .map(|&i| {
                let o = &room.objects[i];
                Object::new(o.name, o.class, o.role, o.shapes.iter().map(|s| s.placed(0, offset)).collect())
            })
            .collect();
        let new = moved.iter().map(|o| o.bounds).reduce(|a, b| a.union(&b)).expect("a group has members");
        let apart = old.footprint_gap(&new) > 0.0;
        if !(apart && layout::loop_clearance(path, &moved) >= layout::LOOP_OBSTACLE && layout::fits(&rest, &moved, std::slice::from_ref(door))) {
            continue;
        }
        let mut candidate = room.clone();
        for (&i, o) in group.iter().zip(&moved) {
            candidate.objects[i] = o.clone();
        }
        if after.iter().any(|p| seen(&object_pixels(&candidate, p), group)) {
            return Some(moved);
        }
        checks += 1;
        if checks == VIEW_CHECKS {
            return None;
        }
    }
    None
}

/// Move up to `count` groups at `frame` (see the module docs). Groups are drawn in a
/// seeded order; one that finds no spot is passed over for the next, so fewer than
/// `count` move only when the candidates run out.
pub fn plan(room: &Room, poses: &[Pose], count: usize, frame: usize, seed: u64, grid: &GridSpec) -> Moves {
    let frame = frame.min(poses.len());
    let after = &poses[frame..];
    let mut rng = Rng::keyed(&[seed, stream::MOVES]);
    let pixels: Vec<Vec<usize>> = poses.iter().map(|p| object_pixels(room, p)).collect();
    let (seen_before, seen_after) = pixels.split_at(frame);
    let mut candidates: Vec<Vec<usize>> = groups(room)
        .into_iter()
        .filter(|g| seen_before.iter().any(|p| seen(p, g)) && seen_after.iter().any(|p| seen(p, g)))
        .collect();
    rng.shuffle(&mut candidates);
    let door = room.door_zone();
    let path = LoopPath::new(&room.camera_loop, layout::PER_SEGMENT);
    let mut state = room.clone();
    let mut dense = occupancy_dense(&state, grid);
    let mut moves = Vec::new();
    for group in candidates {
        if moves.len() == count {
            break;
        }
        let Some(moved) = new_spot(&state, &group, after, &door, &path, &mut rng) else { continue };
        let old = bounds_of(&state, &group);
        for (&i, o) in group.iter().zip(moved) {
            state.objects[i] = o;
        }
        let next = occupancy_dense(&state, grid);
        let changes = VoxelChanges::between(&dense, &next);
        dense = next;
        let base = &state.objects[group[0]];
        moves.push(Move { name: base.name, class: base.class, new: bounds_of(&state, &group), old, changes, objects: group });
    }
    Moves { frame, requested: count, moves, after: state }
}

/// A box in moves.json: centre and bounds, metres.
fn box_json(b: &Aabb) -> Value {
    json!({ "centre": b.centre().map(short), "min": b.min.map(short), "max": b.max.map(short) })
}

fn changes_json(c: &VoxelChanges) -> Value {
    json!({ "vacated": c.vacated, "occupied": c.occupied, "relabelled": c.relabelled })
}

impl Moves {
    /// `gt/moves.json`; `total` is gt/occupancy_before.npy against gt/occupancy.npy.
    pub fn record(&self, total: VoxelChanges) -> Value {
        let objects: Vec<Value> = self
            .moves
            .iter()
            .map(|m| {
                let carried: Vec<Value> = m.objects[1..].iter().map(|&i| &self.after.objects[i]).map(|o| json!({ "name": o.name, "class": o.class })).collect();
                json!({
                    "name": m.name,
                    "class": m.class,
                    "carried": carried,
                    "old": box_json(&m.old),
                    "new": box_json(&m.new),
                    "voxels": changes_json(&m.changes),
                })
            })
            .collect();
        json!({
            "move_frame": self.frame,
            "requested": self.requested,
            "moved": self.moves.len(),
            "voxels": changes_json(&total),
            "objects": objects,
        })
    }
}
