//! The room and its furniture: solid, apart, snapped to the grid, with openings and a
//! palette of EmbodiedScan classes.

use memocc_core::GridSpec;
use memocc_synth::furniture::class_id;
use memocc_synth::{OpeningKind, Role, Room};

#[test]
fn no_two_objects_share_volume_and_nothing_cuts_the_shell() {
    for seed in 0..12u64 {
        let room = Room::generate(seed, &GridSpec::EMBODIEDSCAN);
        let objs = &room.objects;
        for i in 0..objs.len() {
            for j in i + 1..objs.len() {
                for a in &objs[i].shapes {
                    for b in &objs[j].shapes {
                        let p = a.penetration(b);
                        assert!(p <= 1e-4, "seed {seed}: {} and {} interpenetrate by {p} m ({a:?} / {b:?})", objs[i].name, objs[j].name);
                    }
                }
            }
        }
        // (The window frame is a fixture inside the wall's opening; the pairwise test above
        // covers it.)
        for o in room.objects.iter().filter(|o| o.role != Role::Shell && o.name != "window") {
            let b = &o.bounds;
            assert!(b.min[0] >= room.inner_min[0] && b.max[0] <= room.inner_max[0], "seed {seed}: {} pokes through a wall", o.name);
            assert!(b.min[1] >= room.inner_min[1] && b.max[1] <= room.inner_max[1], "seed {seed}: {} pokes through a wall", o.name);
            assert!(b.min[2] >= room.floor_z - 1e-5 && b.max[2] <= room.ceiling_z, "seed {seed}: {} pierces floor or ceiling", o.name);
        }
        // Furniture stands on something: the floor or another object's top.
        for o in room.furniture() {
            let z = o.bounds.min[2];
            let supported = (z - room.floor_z).abs() < 1e-4
                || room.objects.iter().any(|s| (s.bounds.max[2] - z).abs() < 1e-4 || s.shapes.iter().any(|sh| (sh.bounds().max[2] - z).abs() < 1e-4));
            assert!(supported, "seed {seed}: {} floats at {z}", o.name);
        }
    }
}

#[test]
fn palette_openings_and_object_counts() {
    let mut classes = std::collections::BTreeSet::new();
    let mut counts = Vec::new();
    let mut box_under_table = false;
    for seed in 0..8u64 {
        let room = Room::generate(seed, &GridSpec::EMBODIEDSCAN);
        classes.extend(room.furniture().map(|o| o.class));
        counts.push(room.furniture().count());
        let doors = room.openings.iter().filter(|o| o.kind == OpeningKind::Door).count();
        let windows = room.openings.iter().filter(|o| o.kind == OpeningKind::Window).count();
        assert!(doors >= 1 && windows >= 1, "seed {seed}: {doors} doors, {windows} windows");
        assert!(room.objects.iter().any(|o| o.class == class_id("door")), "seed {seed}: no door panel");
        assert!(room.objects.iter().any(|o| o.class == class_id("windowsill")), "seed {seed}: no windowsill");
        assert!(room.objects.iter().any(|o| o.class == class_id("window")), "seed {seed}: no window frame");
        // Openings really are holes: a window's middle is not inside any wall solid.
        for op in &room.openings {
            let (face, sign, along, normal) = room.wall_frame(op.wall);
            let mut p = [0.0f32; 3];
            p[along] = 0.5 * (op.along[0] + op.along[1]) + 0.2;
            p[normal] = face - sign * 0.05;
            p[2] = 0.5 * (op.z[0] + op.z[1]);
            let inside = room.objects.iter().filter(|o| o.name == "wall").flat_map(|o| &o.shapes).any(|s| s.bounds().distance(p) == 0.0);
            assert!(!inside, "seed {seed}: {:?} opening is walled up", op.kind);
        }
        // The occluder the layout promises: a box under a table.
        for t in room.furniture().filter(|o| o.name == "table") {
            box_under_table |= room.furniture().any(|b| {
                b.name == "box" && b.bounds.max[2] < t.bounds.max[2] - 0.1 && b.bounds.min[0] > t.bounds.min[0] && b.bounds.max[0] < t.bounds.max[0] && b.bounds.min[1] > t.bounds.min[1] && b.bounds.max[1] < t.bounds.max[1]
            });
        }
        let side = [room.inner_max[0] - room.inner_min[0], room.inner_max[1] - room.inner_min[1]];
        assert!(side.iter().all(|s| (3.95..=6.05).contains(s)), "seed {seed}: room {side:?}");
        assert!((room.ceiling_z - room.floor_z - 2.5).abs() < 1e-5);
    }
    let list = memocc_core::ClassList::embodiedscan();
    let names: Vec<&str> = classes.iter().map(|&c| list.name(c)).collect();
    println!("furniture classes over 8 rooms: {names:?}; objects per room {counts:?}");
    assert!(classes.len() >= 12, "palette: {names:?}");
    let mean = counts.iter().sum::<usize>() as f64 / counts.len() as f64;
    assert!((10.0..=20.0).contains(&mean) && counts.iter().all(|&c| (6..=26).contains(&c)), "objects per room {counts:?}");
    assert!(box_under_table, "no room hides a box under its table");
}

#[test]
fn floor_and_walls_sit_one_centimetre_inside_voxel_layers() {
    for grid in [GridSpec::EMBODIEDSCAN, GridSpec { min: [-4.0, -3.95, -1.0], voxel: 0.1, dims: [80, 80, 30] }] {
        for seed in 0..4u64 {
            let room = Room::generate(seed, &grid);
            // Position of a plane relative to the voxel boundaries of one axis, in (-v/2, v/2].
            let offset = |x: f32, a: usize| {
                let f = (x - grid.min[a]) / grid.voxel;
                (f - f.round()) * grid.voxel
            };
            assert!((offset(room.floor_z, 2) + 0.01).abs() < 1e-4, "floor top {} on {grid:?}", room.floor_z);
            assert!((room.floor_z + 0.70).abs() <= grid.voxel / 2.0 + 1e-4);
            assert!((offset(room.inner_max[0], 0) - 0.01).abs() < 1e-4 && (offset(room.inner_max[1], 1) - 0.01).abs() < 1e-4);
            assert!((offset(room.inner_min[0], 0) + 0.01).abs() < 1e-4 && (offset(room.inner_min[1], 1) + 0.01).abs() < 1e-4);
            // Roughly centred on the origin.
            let c = room.centre();
            assert!(c[0].abs() <= grid.voxel && c[1].abs() <= grid.voxel, "centre {c:?}");
        }
    }
}
