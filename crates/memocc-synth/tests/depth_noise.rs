//! The Kinect-like depth model, measured: axial noise on a flat wall seen head-on, and
//! the dropout rules on hand-made frames.

// Pixel and matrix loops read best with indices.
#![allow(clippy::needless_range_loop)]

use memocc_core::GridSpec;
use memocc_synth::noise::kinect_depth;
use memocc_synth::{look_at, render, scannet_intrinsics, Rendered, Role, Room};

/// The model as specified (Nguyen et al. 2012), written out here so that a change to the
/// crate's own formula shows up as a failure.
fn model_sigma(z: f32) -> f64 {
    0.0012 + 0.0019 * (z as f64 - 0.4).powi(2)
}

#[test]
fn axial_noise_is_zero_mean_with_the_model_sigma() {
    let mut room = Room::generate(3, &GridSpec::EMBODIEDSCAN);
    room.objects.retain(|o| o.role == Role::Shell);
    let (w, h) = (320, 240);
    let k = scannet_intrinsics(w, h);
    let wall_x = room.inner_max[0];
    let y = room.centre()[1];
    let z = room.floor_z + 1.3;
    for d in [1.0f32, 2.0, 3.0, 4.0] {
        let eye = [(wall_x - d) as f64, y as f64, z as f64];
        let pose = look_at(eye, [eye[0] + 1.0, eye[1], eye[2]]);
        let (mut n, mut s, mut s2, mut dropped, mut flat) = (0u64, 0f64, 0f64, 0u64, 0u64);
        for frame in 0..4u64 {
            let r = render(&room, &pose, &k, w, h);
            let noisy = kinect_depth(&r, 11, frame);
            for i in 0..r.depth.len() {
                // The wall itself, head-on: true depth d everywhere on it.
                if (r.depth[i] - d).abs() > 1e-4 {
                    continue;
                }
                flat += 1;
                if noisy[i] == 0.0 {
                    dropped += 1;
                    continue;
                }
                let e = (noisy[i] - r.depth[i]) as f64;
                n += 1;
                s += e;
                s2 += e * e;
            }
        }
        assert!(flat > 50_000, "at {d} m only {flat} wall pixels");
        let mean = s / n as f64;
        let std = (s2 / n as f64 - mean * mean).sqrt();
        let sigma = model_sigma(d);
        // Rounding to millimetres adds a uniform error of variance 1 mm^2 / 12.
        let expected = (sigma * sigma + 1e-6 / 12.0).sqrt();
        println!("{d} m: mean {:.3} mm, std {:.3} mm, model {:.3} mm, dropped {:.2} %", mean * 1e3, std * 1e3, sigma * 1e3, 100.0 * dropped as f64 / flat as f64);
        assert!(mean.abs() < 0.05 * sigma, "{d} m: mean error {mean} is not ~0 (sigma {sigma})");
        assert!((std / expected - 1.0).abs() < 0.1, "{d} m: std {std} vs sigma {expected}");
        assert!((std / sigma - 1.0).abs() < 0.15, "{d} m: std {std} vs sigma {sigma}");
        assert!((dropped as f64) < 0.03 * flat as f64, "{d} m: head-on wall lost {dropped} of {flat} readings");
    }
}

/// A hand-made frame: column bands of given depth and incidence.
fn frame(w: u32, h: u32, band: impl Fn(u32) -> (f32, f32)) -> Rendered {
    let n = (w * h) as usize;
    let (mut depth, mut cos) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for _ in 0..h {
        for x in 0..w {
            let (d, c) = band(x);
            depth.push(d);
            cos.push(c);
        }
    }
    Rendered {
        width: w,
        height: h,
        depth,
        labels: vec![2; n],
        normals: vec![[0.0, 0.0, -1.0]; n],
        points: vec![[0.0; 3]; n],
        objects: vec![1; n],
        cos_incidence: cos,
    }
}

#[test]
fn dropouts_at_grazing_angles_depth_edges_and_beyond_range() {
    let (w, h) = (400, 300);
    // Columns: [0,100) head-on at 2 m; [100,200) at 80 degrees; [200,260) at 89 degrees;
    // [260,300) head-on at 2 m, [300,350) at 2.5 m (an edge between 299 and 300),
    // [350,400) beyond the range.
    let r = frame(w, h, |x| match x {
        0..=99 | 260..=299 => (2.0, 1.0),
        100..=199 => (2.0, 80f32.to_radians().cos()),
        200..=259 => (2.0, 89f32.to_radians().cos()),
        300..=349 => (2.5, 1.0),
        _ => (6.5, 1.0),
    });
    let (mut zero, mut total) = ([0u32; 6], [0u32; 6]);
    for frame in 0..6u64 {
        let d = kinect_depth(&r, 5, frame);
        for y in 1..h - 1 {
            for x in 1..w - 1 {
                let class = match x {
                    2..=97 => 0,
                    102..=197 => 1,
                    202..=257 => 2,
                    299 | 300 => 3,
                    302..=347 => 4,
                    352.. => 5,
                    _ => continue,
                };
                total[class] += 1;
                zero[class] += (d[(y * w + x) as usize] == 0.0) as u32;
            }
        }
    }
    let rate: Vec<f64> = zero.iter().zip(&total).map(|(&z, &t)| z as f64 / t as f64).collect();
    println!("dropout rates: head-on {:.3}, 80 deg {:.3}, 89 deg {:.3}, edge {:.3}, 2.5 m {:.3}, beyond range {:.3}", rate[0], rate[1], rate[2], rate[3], rate[4], rate[5]);
    assert!(rate[0] < 0.02, "head-on readings should survive: {}", rate[0]);
    assert!((rate[1] - 0.5).abs() < 0.04, "80 degrees should drop half: {}", rate[1]);
    assert!(rate[2] > 0.9, "89 degrees should drop nearly all: {}", rate[2]);
    assert!((rate[3] - 0.5).abs() < 0.06, "depth-edge pixels should drop half: {}", rate[3]);
    assert!(rate[4] < 0.02, "{}", rate[4]);
    assert_eq!(rate[5], 1.0, "nothing beyond 6 m");
    // Valid readings are whole millimetres.
    let d = kinect_depth(&r, 5, 0);
    assert!(d.iter().all(|&z| z == 0.0 || ((z * 1000.0).round() - z * 1000.0).abs() < 1e-3));
}
