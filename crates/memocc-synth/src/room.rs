//! The room: a z-up box of floor, four walls with door and window openings, a ceiling,
//! and the furniture ([`crate::layout`] places it). Scene frame = world frame.
//!
//! **Snapping to the grid.** A 0.16 m voxel where two surfaces of different classes meet
//! cannot hold both; EmbodiedScan's majority vote gives it to whichever has more points.
//! The walls' inner faces and the floor's top are therefore put 1 cm inside a voxel layer
//! on the material side (a wall face 1 cm past a voxel boundary, the floor top 1 cm below
//! one). The floor's voxel layer then holds only a 1 cm strip of wall and the wall's
//! column only a 1 cm strip of floor, so the surface points of each fall in voxels of
//! their own class: the ground truth agrees with what the camera sees. The room size is
//! drawn first and then moved to the nearest snapped positions (within half a voxel), so
//! it may sit up to half a voxel off the origin on grids that are not symmetric.

use memocc_core::GridSpec;

use crate::furniture::{class_id, Heights};
use crate::geometry::{cuboid, Aabb, Shape};
use crate::rng::{stream, Rng};

/// Wall thickness, metres.
pub const WALL_THICKNESS: f32 = 0.1;
/// Floor to ceiling, metres.
pub const ROOM_HEIGHT: f32 = 2.5;
/// Where the floor's top would be without snapping.
pub const FLOOR_TOP: f32 = -0.70;
/// How far inside a voxel layer a snapped surface lies.
const SNAP_INSET: f32 = 0.01;

/// What an object is to the room.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// Floor, walls, ceiling.
    Shell,
    /// Fixed to the shell: door panel, window frame, windowsill, pictures.
    Fixture,
    /// Free-standing or against a wall; the segmentation noise may flip it as a whole.
    Furniture,
}

/// One single-class object: its solids and their bounding box.
#[derive(Clone, Debug)]
pub struct Object {
    pub name: &'static str,
    /// EmbodiedScan class id (0 for the ceiling, which EmbodiedScan has no class for).
    pub class: u32,
    pub role: Role,
    pub shapes: Vec<Shape>,
    pub bounds: Aabb,
}

impl Object {
    pub fn new(name: &'static str, class: u32, role: Role, shapes: Vec<Shape>) -> Object {
        let bounds = shapes.iter().map(Shape::bounds).reduce(|a, b| a.union(&b)).expect("an object has shapes");
        Object { name, class, role, shapes, bounds }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OpeningKind {
    Door,
    Window,
}

/// A hole through a wall. `along` is the range on the wall's axis (x for walls 0 and 2,
/// y for walls 1 and 3), `z` the vertical range.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Opening {
    pub kind: OpeningKind,
    pub wall: usize,
    pub along: [f32; 2],
    pub z: [f32; 2],
}

/// A procedural room. Walls are numbered 0 (y = min, facing +y), 1 (x = max, facing -x),
/// 2 (y = max, facing -y), 3 (x = min, facing +x).
#[derive(Clone, Debug)]
pub struct Room {
    pub seed: u64,
    /// Inner faces of the walls: x and y ranges of the free floor.
    pub inner_min: [f32; 2],
    pub inner_max: [f32; 2],
    /// Top of the floor and underside of the ceiling.
    pub floor_z: f32,
    pub ceiling_z: f32,
    pub objects: Vec<Object>,
    pub openings: Vec<Opening>,
    /// Waypoints of the camera's loop on the floor plane (closed, centripetal
    /// Catmull-Rom): the layout keeps furniture clear of it, `trajectory` walks it.
    pub camera_loop: Vec<[f32; 2]>,
}

/// The voxel boundary position nearest to `x` on one axis of the grid, moved 1 cm onto
/// the material side (`material_above`: the solid lies at larger coordinates).
fn snap(x: f32, min: f32, voxel: f32, material_above: bool) -> f32 {
    if !(voxel > 0.0 && voxel <= 1.0) {
        return x;
    }
    let shift = if material_above { SNAP_INSET } else { -SNAP_INSET };
    let k = ((x - shift - min) / voxel).round();
    min + k * voxel + shift
}

/// Snapped (low, high) wall faces on one axis for a size drawn near `half * 2`, kept
/// within 4.0-6.0 m of inner size.
fn snapped_span(half: f32, min: f32, voxel: f32) -> (f32, f32) {
    let (mut lo, mut hi) = (snap(-half, min, voxel, false), snap(half, min, voxel, true));
    let step = if voxel > 0.0 && voxel <= 1.0 { voxel } else { 0.0 };
    for i in 0..8 {
        let size = hi - lo;
        if size > 6.0 + 1e-4 {
            if i % 2 == 0 { hi -= step } else { lo += step }
        } else if size < 4.0 - 1e-4 {
            if i % 2 == 0 { hi += step } else { lo -= step }
        }
    }
    (lo, hi)
}

impl Room {
    /// Generate the room of `seed`, snapped to `grid` (see the module docs).
    pub fn generate(seed: u64, grid: &GridSpec) -> Room {
        let mut rng = Rng::keyed(&[seed, stream::ROOM]);
        let (x0, x1) = snapped_span(rng.range(2.0, 3.0), grid.min[0], grid.voxel);
        let (y0, y1) = snapped_span(rng.range(2.0, 3.0), grid.min[1], grid.voxel);
        let floor_z = snap(FLOOR_TOP, grid.min[2], grid.voxel, false);
        let mut room = Room {
            seed,
            inner_min: [x0, y0],
            inner_max: [x1, y1],
            floor_z,
            ceiling_z: floor_z + ROOM_HEIGHT,
            objects: Vec::new(),
            openings: Vec::new(),
            camera_loop: Vec::new(),
        };
        let reserved = room.build_shell(&mut rng, grid);
        crate::layout::furnish(&mut room, &mut rng, &reserved, Heights::new(grid.voxel));
        room
    }

    /// Wall `i`: (position of its inner face, inward normal sign, along axis, normal axis).
    pub fn wall_frame(&self, i: usize) -> (f32, f32, usize, usize) {
        match i % 4 {
            0 => (self.inner_min[1], 1.0, 0, 1),
            1 => (self.inner_max[0], -1.0, 1, 0),
            2 => (self.inner_max[1], -1.0, 0, 1),
            _ => (self.inner_min[0], 1.0, 1, 0),
        }
    }

    /// Range of wall `i`'s along axis inside the room.
    pub fn wall_span(&self, i: usize) -> [f32; 2] {
        let (_, _, along, _) = self.wall_frame(i);
        [self.inner_min[along], self.inner_max[along]]
    }

    /// A box against wall `i`: `along` range, `inward` range measured from the inner
    /// face into the room (negative = into the wall), `z` range.
    pub fn wall_box(&self, i: usize, along: [f32; 2], inward: [f32; 2], z: [f32; 2]) -> Shape {
        let (face, sign, a, n) = self.wall_frame(i);
        let (mut lo, mut hi) = ([0.0; 3], [0.0; 3]);
        lo[a] = along[0];
        hi[a] = along[1];
        let (p, q) = (face + sign * inward[0], face + sign * inward[1]);
        lo[n] = p.min(q);
        hi[n] = p.max(q);
        lo[2] = z[0];
        hi[2] = z[1];
        cuboid(lo, hi)
    }

    /// Floor, ceiling, walls with one door and one or two windows, the door panel, the
    /// window frames and sills. Returns the floor areas to keep furniture out of (in
    /// front of the door), as footprint boxes.
    fn build_shell(&mut self, rng: &mut Rng, grid: &GridSpec) -> Vec<Aabb> {
        let [x0, y0] = self.inner_min;
        let [x1, y1] = self.inner_max;
        let (fz, cz, t) = (self.floor_z, self.ceiling_z, WALL_THICKNESS);
        self.objects.push(Object::new("floor", class_id("floor"), Role::Shell, vec![cuboid([x0, y0, fz - t], [x1, y1, fz])]));
        self.objects.push(Object::new("ceiling", 0, Role::Shell, vec![cuboid([x0, y0, cz], [x1, y1, cz + t])]));

        // The door: near a corner, hinged on the corner side, standing open at 90 degrees
        // into the room (so the panel lies parallel to the neighbouring wall).
        let door_wall = rng.below(4);
        let [lo, hi] = self.wall_span(door_wall);
        let (width, jamb_gap) = (rng.range(0.85, 0.95), rng.range(0.15, 0.3));
        let hinge_low = rng.chance(0.5);
        let along = if hinge_low { [lo + jamb_gap, lo + jamb_gap + width] } else { [hi - jamb_gap - width, hi - jamb_gap] };
        self.openings.push(Opening { kind: OpeningKind::Door, wall: door_wall, along, z: [fz, fz + 2.05] });
        let panel_along = if hinge_low { [along[0], along[0] + 0.04] } else { [along[1] - 0.04, along[1]] };
        let panel = self.wall_box(door_wall, panel_along, [0.01, 0.01 + width - 0.04], [fz + 0.01, fz + 2.03]);
        self.objects.push(Object::new("door", class_id("door"), Role::Fixture, vec![panel]));
        let zone = self.door_zone();

        // Windows on the other walls: one, sometimes two.
        let mut walls: Vec<usize> = (0..4).filter(|&w| w != door_wall).collect();
        rng.shuffle(&mut walls);
        let windows = if rng.chance(0.35) { 2 } else { 1 };
        for &w in &walls[..windows] {
            let [lo, hi] = self.wall_span(w);
            let width = rng.range(0.9, 1.5).min(hi - lo - 1.0);
            let start = rng.range(lo + 0.5, hi - 0.5 - width);
            let (sill, top) = (fz + rng.range(0.85, 1.0), fz + 2.1);
            // Jambs, sill and head 1 cm inside voxel layers on the wall's side (as the
            // floor and walls are), so the frame inside the opening gets voxels of its own.
            let axis = self.wall_frame(w).2;
            let (a, b) = (snap(start, grid.min[axis], grid.voxel, false), snap(start + width, grid.min[axis], grid.voxel, true));
            let (a, b) = if a >= lo + 0.3 && b <= hi - 0.3 && b - a >= 0.5 { (a, b) } else { (start, start + width) };
            let (sill, top) = (snap(sill, grid.min[2], grid.voxel, false), snap(top, grid.min[2], grid.voxel, true));
            self.openings.push(Opening { kind: OpeningKind::Window, wall: w, along: [a, b], z: [sill, top] });
            let sill_box = self.wall_box(w, [a - 0.06, b + 0.06], [0.0, 0.12], [sill - 0.04, sill]);
            self.objects.push(Object::new("windowsill", class_id("windowsill"), Role::Fixture, vec![sill_box]));
            // Frame and one mullion in the middle of the wall's thickness; no glass (a
            // depth camera mostly sees through it), so rays through the panes hit nothing.
            let (f, depth) = (0.08, [-0.07, -0.03]);
            let m = 0.5 * (a + b);
            let frame = vec![
                self.wall_box(w, [a, b], depth, [sill, sill + f]),
                self.wall_box(w, [a, b], depth, [top - f, top]),
                self.wall_box(w, [a, a + f], depth, [sill + f, top - f]),
                self.wall_box(w, [b - f, b], depth, [sill + f, top - f]),
                self.wall_box(w, [m - f / 2.0, m + f / 2.0], depth, [sill + f, top - f]),
            ];
            self.objects.push(Object::new("window", class_id("window"), Role::Fixture, frame));
        }

        // The walls, cut around their openings. Walls 1 and 3 run past the corners so the
        // shell is closed; walls 0 and 2 stop at the inner faces (touching, not overlapping).
        for w in 0..4 {
            let [lo, hi] = self.wall_span(w);
            let (lo, hi) = if w % 2 == 1 { (lo - t, hi + t) } else { (lo, hi) };
            let full = [fz - t, cz + t];
            let mut holes: Vec<Opening> = self.openings.iter().filter(|o| o.wall == w).copied().collect();
            holes.sort_by(|a, b| a.along[0].total_cmp(&b.along[0]));
            let mut shapes = Vec::new();
            let mut cursor = lo;
            for h in &holes {
                shapes.push(self.wall_box(w, [cursor, h.along[0]], [-t, 0.0], full));
                if h.z[0] > full[0] + 1e-4 {
                    shapes.push(self.wall_box(w, h.along, [-t, 0.0], [full[0], h.z[0]]));
                }
                shapes.push(self.wall_box(w, h.along, [-t, 0.0], [h.z[1], full[1]]));
                cursor = h.along[1];
            }
            shapes.push(self.wall_box(w, [cursor, hi], [-t, 0.0], full));
            self.objects.push(Object::new("wall", class_id("wall"), Role::Shell, shapes));
        }
        vec![zone]
    }

    /// The floor in front of the door, which furniture keeps out of (its swing and the
    /// way in), as a footprint box.
    pub fn door_zone(&self) -> Aabb {
        let door = self.openings.iter().find(|o| o.kind == OpeningKind::Door).expect("every room has a door");
        let fz = self.floor_z;
        self.wall_box(door.wall, [door.along[0] - 0.1, door.along[1] + 0.1], [0.0, 1.05], [fz, fz + 2.0]).bounds()
    }

    /// Signed distance from a point to the nearest shell surface (walls' inner faces,
    /// floor top, ceiling); negative outside the room's interior.
    pub fn wall_distance(&self, p: [f32; 3]) -> f32 {
        [
            p[0] - self.inner_min[0],
            self.inner_max[0] - p[0],
            p[1] - self.inner_min[1],
            self.inner_max[1] - p[1],
            p[2] - self.floor_z,
            self.ceiling_z - p[2],
        ]
        .into_iter()
        .fold(f32::INFINITY, f32::min)
    }

    /// Distance from a point to the nearest bounding box of a fixture or a piece of
    /// furniture (the shell is [`wall_distance`](Self::wall_distance)'s).
    pub fn obstacle_distance(&self, p: [f32; 3]) -> f32 {
        self.objects.iter().filter(|o| o.role != Role::Shell).map(|o| o.bounds.distance(p)).fold(f32::INFINITY, f32::min)
    }

    /// Free space: at least `clearance` from the shell and from every object's box.
    pub fn is_free(&self, p: [f32; 3], clearance: f32) -> bool {
        self.wall_distance(p) >= clearance && self.obstacle_distance(p) >= clearance
    }

    /// The furniture (what the palette placed).
    pub fn furniture(&self) -> impl Iterator<Item = &Object> {
        self.objects.iter().filter(|o| o.role == Role::Furniture)
    }

    /// Sorted, distinct class ids of every object with a class.
    pub fn classes(&self) -> Vec<u32> {
        let mut c: Vec<u32> = self.objects.iter().map(|o| o.class).filter(|&c| c != 0).collect();
        c.sort_unstable();
        c.dedup();
        c
    }

    /// Centre of the floor.
    pub fn centre(&self) -> [f32; 2] {
        [0.5 * (self.inner_min[0] + self.inner_max[0]), 0.5 * (self.inner_min[1] + self.inner_max[1])]
    }
}
