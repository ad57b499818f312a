//! The segmentation-noise model: wrong on the requested share of labelled pixels, through
//! its three mechanisms, and exact at strength 0.

// Pixel and matrix loops read best with indices.
#![allow(clippy::needless_range_loop)]

use memocc_core::GridSpec;
use memocc_synth::noise::{confusion_partners, segmentation};
use memocc_synth::{render, scannet_intrinsics, trajectory, Rendered, Role, Room};

fn frames(seed: u64, n: usize) -> (Room, Vec<Rendered>) {
    let room = Room::generate(seed, &GridSpec::EMBODIEDSCAN);
    let k = scannet_intrinsics(320, 240);
    let r = trajectory(&room, n, seed).iter().map(|p| render(&room, p, &k, 320, 240)).collect();
    (room, r)
}

#[test]
fn disagreement_matches_the_requested_strength() {
    for seed in [2u64, 6] {
        let (room, rendered) = frames(seed, 10);
        for s in [0.1f32, 0.3] {
            let (mut wrong, mut labelled) = (0u64, 0u64);
            for (f, r) in rendered.iter().enumerate() {
                let pred = segmentation(r, &room, s, 9, f as u64);
                for (t, p) in r.labels.iter().zip(&pred) {
                    if *t == 0 {
                        assert_eq!(*p, 0, "unlabelled pixels stay unlabelled");
                        continue;
                    }
                    assert!((1..=80).contains(p), "predicted label {p} is not a class");
                    labelled += 1;
                    wrong += (t != p) as u64;
                }
            }
            let share = wrong as f64 / labelled as f64;
            println!("seed {seed}, strength {s}: measured {share:.4}");
            assert!((share / s as f64 - 1.0).abs() <= 0.25, "seed {seed}: strength {s} gave {share}");
        }
        for (f, r) in rendered.iter().enumerate() {
            assert_eq!(segmentation(r, &room, 0.0, 9, f as u64), r.labels, "strength 0 must be the truth");
        }
    }
}

#[test]
fn every_mechanism_contributes() {
    let (room, rendered) = frames(4, 12);
    let (w, h) = (320usize, 240usize);
    let (mut flipped_objects, mut boundary, mut interior_confusions, mut wrong) = (0, 0u64, 0u64, 0u64);
    for (f, r) in rendered.iter().enumerate() {
        let pred = segmentation(r, &room, 0.3, 9, f as u64);
        // Flips: a whole piece of furniture (at least 200 px) seen as one other class.
        let mut per_object: std::collections::HashMap<u32, (usize, usize, std::collections::BTreeSet<u16>)> = Default::default();
        for i in 0..r.labels.len() {
            let o = r.objects[i];
            if o > 0 && room.objects[o as usize - 1].role == Role::Furniture {
                let e = per_object.entry(o).or_default();
                e.0 += 1;
                e.1 += (pred[i] != r.labels[i]) as usize;
                e.2.insert(pred[i]);
            }
        }
        flipped_objects += per_object.values().filter(|(n, bad, _)| *n >= 200 && *bad as f64 >= 0.9 * *n as f64).count();
        // Distance (in pixels, up to 12) to the nearest true label boundary.
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                if r.labels[i] == 0 || pred[i] == r.labels[i] {
                    continue;
                }
                wrong += 1;
                let near_boundary = (1..=3i64).any(|d| {
                    [(d, 0), (-d, 0), (0, d), (0, -d)].iter().any(|&(dx, dy)| {
                        let (xx, yy) = (x as i64 + dx, y as i64 + dy);
                        xx >= 0 && yy >= 0 && (xx as usize) < w && (yy as usize) < h && {
                            let j = yy as usize * w + xx as usize;
                            r.labels[j] != 0 && r.labels[j] != r.labels[i] && pred[i] == r.labels[j]
                        }
                    })
                });
                let far = (-12i64..=12).all(|dy| {
                    (-12i64..=12).all(|dx| {
                        let (xx, yy) = (x as i64 + dx, y as i64 + dy);
                        !(xx >= 0 && yy >= 0 && (xx as usize) < w && (yy as usize) < h) || r.labels[yy as usize * w + xx as usize] == r.labels[i]
                    })
                });
                if near_boundary {
                    boundary += 1;
                }
                if far && confusion_partners(r.labels[i] as u32).contains(&(pred[i] as u32)) {
                    interior_confusions += 1;
                }
            }
        }
    }
    println!("{flipped_objects} flipped objects; of {wrong} wrong pixels {boundary} take the label across a nearby boundary, {interior_confusions} are confusions far from any boundary");
    assert!(flipped_objects >= 3, "per-frame flips: {flipped_objects}");
    assert!(boundary as f64 > 0.15 * wrong as f64, "boundary errors: {boundary} of {wrong}");
    assert!(interior_confusions as f64 > 0.15 * wrong as f64, "blob confusions: {interior_confusions} of {wrong}");
}
