//! Sensor and network models applied to a noiseless [`Rendered`] frame.
//!
//! Every random draw is keyed by (seed, stream, frame, pixel or item), so results do not
//! depend on threading.

use std::sync::OnceLock;

use rayon::prelude::*;

use crate::furniture::class_id;
use crate::render::Rendered;
use crate::rng::{hash, stream, unit, value_noise3, Rng};
use crate::room::{Role, Room};

/// Kinect-like range limit, metres: farther readings become 0.
pub const MAX_RANGE: f32 = 6.0;
/// Angle of incidence (degrees) above which readings start to drop out.
pub const GRAZING_START_DEG: f32 = 70.0;
/// Depth step between 4-neighbours that makes a pixel a depth edge, metres.
pub const EDGE_STEP: f32 = 0.1;
/// Chance that a depth-edge pixel drops out.
pub const EDGE_DROP: f32 = 0.5;

/// Axial noise sigma of a Kinect-style sensor at depth `z` (metres), after Nguyen,
/// Izadi and Lovell (2012): 0.0012 + 0.0019 (z - 0.4)^2.
pub fn depth_sigma(z: f32) -> f32 {
    0.0012 + 0.0019 * (z - 0.4) * (z - 0.4)
}

/// Noisy depth in metres, quantised to millimetres, 0 = no reading:
/// - zero-mean Gaussian axial noise of [`depth_sigma`], then rounding to 1 mm;
/// - dropouts at grazing angles: above 70 degrees between ray and normal, with a
///   probability rising linearly to 1 at 90 degrees;
/// - dropouts at depth edges: a pixel whose true depth differs from a 4-neighbour's by
///   more than 0.1 m (or whose neighbour sees nothing) drops with probability 0.5;
/// - 2 to 5 elliptical holes per frame (radii 2-7 px at 640 wide), as specular or dark
///   patches give on a real sensor;
/// - nothing beyond [`MAX_RANGE`].
pub fn kinect_depth(r: &Rendered, seed: u64, frame: u64) -> Vec<f32> {
    let (w, h) = (r.width as usize, r.height as usize);
    let scale = (r.width as f32 / 640.0).max(0.25);
    let mut rng = Rng::keyed(&[seed, stream::HOLES, frame]);
    let holes: Vec<[f32; 4]> = (0..2 + rng.below(4))
        .map(|_| [rng.range(0.0, w as f32), rng.range(0.0, h as f32), rng.range(2.0, 7.0) * scale, rng.range(2.0, 7.0) * scale])
        .collect();
    let cos_start = GRAZING_START_DEG.to_radians().cos();
    (0..w * h)
        .into_par_iter()
        .map(|i| {
            let z = r.depth[i];
            if z <= 0.0 {
                return 0.0;
            }
            let (x, y) = (i % w, i / w);
            let mut rng = Rng::keyed(&[seed, stream::DEPTH, frame, i as u64]);
            let c = r.cos_incidence[i];
            if c < cos_start {
                let angle = c.clamp(0.0, 1.0).acos().to_degrees();
                if rng.f32() < (angle - GRAZING_START_DEG) / (90.0 - GRAZING_START_DEG) {
                    return 0.0;
                }
            }
            let neighbours = [(x > 0).then(|| i - 1), (x + 1 < w).then(|| i + 1), (y > 0).then(|| i - w), (y + 1 < h).then(|| i + w)];
            if neighbours.into_iter().flatten().any(|j| (r.depth[j] - z).abs() > EDGE_STEP) && rng.f32() < EDGE_DROP {
                return 0.0;
            }
            if holes.iter().any(|b| ((x as f32 - b[0]) / b[2]).powi(2) + ((y as f32 - b[1]) / b[3]).powi(2) <= 1.0) {
                return 0.0;
            }
            let noisy = z + depth_sigma(z) * rng.gaussian();
            let mm = (noisy * 1000.0).round();
            if !(mm >= 1.0 && noisy <= MAX_RANGE) {
                return 0.0;
            }
            mm / 1000.0
        })
        .collect()
}

/// Depth in metres to the 16-bit millimetre values of a ScanNet depth PNG.
pub fn depth_to_millimetres(depth: &[f32]) -> Vec<u16> {
    depth.iter().map(|&z| (z * 1000.0).round().clamp(0.0, 65534.0) as u16).collect()
}

/// Plausible confusions of a 2D segmentation network, by class: the classes a
/// prediction drifts to. Shapes alike (chair / couch / stool, table / desk, cabinet /
/// shelf / wardrobe, tv / monitor), contexts alike (toilet / sink), or the textures of
/// the shell (floor / carpet, wall / partition).
const CONFUSIONS: &[(&str, &[&str])] = &[
    ("floor", &["carpet", "mat"]),
    ("wall", &["partition", "column"]),
    ("chair", &["couch", "stool"]),
    ("couch", &["chair", "bed"]),
    ("stool", &["chair"]),
    ("table", &["desk"]),
    ("desk", &["table"]),
    ("cabinet", &["shelf", "wardrobe"]),
    ("shelf", &["cabinet", "wardrobe"]),
    ("wardrobe", &["cabinet"]),
    ("bed", &["couch"]),
    ("pillow", &["cushion"]),
    ("box", &["cabinet", "bin"]),
    ("bin", &["box"]),
    ("toilet", &["sink"]),
    ("sink", &["toilet", "counter"]),
    ("lamp", &["stand"]),
    ("plant", &["decoration"]),
    ("tv", &["monitor"]),
    ("monitor", &["tv"]),
    ("door", &["doorframe"]),
    ("window", &["window frame"]),
    ("windowsill", &["window frame"]),
    ("picture", &["tv"]),
];

/// The confusion partners of a class id (empty for none).
pub fn confusion_partners(class: u32) -> &'static [u32] {
    static TABLE: OnceLock<Vec<Vec<u32>>> = OnceLock::new();
    let table = TABLE.get_or_init(|| {
        let mut t = vec![Vec::new(); 256];
        for (name, partners) in CONFUSIONS {
            t[class_id(name) as usize] = partners.iter().map(|p| class_id(p)).collect();
        }
        t
    });
    table.get(class as usize).map_or(&[], |v| v.as_slice())
}

/// Share of the wrong pixels each mechanism is budgeted (the rest goes to blobs).
const FLIP_SHARE: f32 = 0.3;
const BOUNDARY_SHARE: f32 = 0.35;

/// Predicted labels from a mimic of a 2D segmentation network. `strength` s is the
/// share of labelled pixels (truth != 0) to get wrong; unlabelled pixels stay 0. Three
/// mechanisms, budgeted so the frame's wrong share comes out at s:
/// 1. per-frame flips (up to 30 % of the budget): whole pieces of furniture seen as a
///    confusion partner in this frame only;
/// 2. boundary errors (35 %): pixels within a few pixels of a boundary between two
///    classes take the class across it. For each pair of classes one side bleeds into
///    the other (fixed per scene); the band's width wobbles along the boundary with
///    value noise; its overall width is solved for to meet the budget;
/// 3. confused blobs (the rest): irregular blobs in which a class turns into a
///    confusion partner (radii 14-48 px at 640 wide), added until the frame's budget is
///    met (the last one shrunk).
pub fn segmentation(r: &Rendered, room: &Room, strength: f32, seed: u64, frame: u64) -> Vec<u16> {
    let truth = &r.labels;
    let mut pred = truth.clone();
    let labelled = truth.iter().filter(|&&t| t != 0).count();
    let target = (strength.clamp(0.0, 1.0) as f64 * labelled as f64).round() as i64;
    if target == 0 {
        return pred;
    }
    flips(r, room, &mut pred, (FLIP_SHARE * target as f32) as i64, seed, frame);
    boundaries(r, &mut pred, (BOUNDARY_SHARE * target as f32) as i64, seed, frame);
    let remaining = target - wrong(truth, &pred);
    blobs(r, &mut pred, remaining, seed, frame);
    pred
}

fn wrong(truth: &[u16], pred: &[u16]) -> i64 {
    truth.iter().zip(pred).filter(|(t, p)| t != p).count() as i64
}

fn flips(r: &Rendered, room: &Room, pred: &mut [u16], budget: i64, seed: u64, frame: u64) {
    let mut counts = vec![0i64; room.objects.len() + 1];
    for &o in &r.objects {
        counts[o as usize] += 1;
    }
    let mut order: Vec<usize> = (1..counts.len()).filter(|&o| counts[o] >= 20).collect();
    order.sort_by_key(|&o| hash(&[seed, stream::SEGMENT, frame, o as u64]));
    let mut to = vec![0u16; counts.len()];
    let mut left = budget;
    for o in order {
        let obj = &room.objects[o - 1];
        let partners = confusion_partners(obj.class);
        let h = hash(&[seed, stream::SEGMENT, frame, o as u64, 1]);
        if obj.role != Role::Furniture || partners.is_empty() || counts[o] > left || unit(h) >= 0.6 {
            continue;
        }
        to[o] = partners[(h % partners.len() as u64) as usize] as u16;
        left -= counts[o];
    }
    for (p, &o) in pred.iter_mut().zip(&r.objects) {
        if to[o as usize] != 0 {
            *p = to[o as usize];
        }
    }
}

fn boundaries(r: &Rendered, pred: &mut [u16], budget: i64, seed: u64, frame: u64) {
    if budget <= 0 {
        return;
    }
    let (w, h) = (r.width as usize, r.height as usize);
    let scale = r.width as f32 / 640.0;
    let reach = (6.0 * scale).round().max(2.0) as u8;
    let truth = &r.labels;
    // Multi-source BFS inside each region from its boundary pixels: distance (1 = on
    // the boundary) and the label across the nearest boundary.
    let mut dist = vec![0u8; w * h];
    let mut other = vec![0u16; w * h];
    let mut queue = std::collections::VecDeque::new();
    let neighbours = |i: usize| {
        let (x, y) = (i % w, i / w);
        [(x > 0).then(|| i - 1), (x + 1 < w).then(|| i + 1), (y > 0).then(|| i - w), (y + 1 < h).then(|| i + w)]
    };
    for i in 0..w * h {
        if pred[i] == 0 {
            continue;
        }
        if let Some(j) = neighbours(i).into_iter().flatten().find(|&j| pred[j] != 0 && pred[j] != pred[i]) {
            dist[i] = 1;
            other[i] = pred[j];
            queue.push_back(i);
        }
    }
    while let Some(i) = queue.pop_front() {
        if dist[i] >= reach {
            continue;
        }
        for j in neighbours(i).into_iter().flatten() {
            if dist[j] == 0 && pred[j] == pred[i] {
                dist[j] = dist[i] + 1;
                other[j] = other[i];
                queue.push_back(j);
            }
        }
    }
    // For each class pair, which side bleeds into the other is fixed for the scene.
    let bleeds = |own: u16, across: u16| {
        let (a, b) = (own.min(across), own.max(across));
        let winner = if hash(&[seed, stream::SEGMENT, a as u64, b as u64]) & 1 == 0 { a } else { b };
        winner == across
    };
    let key = hash(&[seed, stream::SEGMENT, 2]);
    // (pixel, threshold-free distance = dist / wobble, net effect on the wrong count)
    let mut band: Vec<(usize, f32, i64)> = (0..w * h)
        .filter(|&i| dist[i] > 0 && bleeds(pred[i], other[i]))
        .map(|i| {
            let wobble = 0.5 + value_noise3(key, [(i % w) as f32 / (14.0 * scale), (i / w) as f32 / (14.0 * scale), frame as f32 * 0.37]);
            let effect = (other[i] != truth[i]) as i64 - (pred[i] != truth[i]) as i64;
            (i, dist[i] as f32 / wobble, effect)
        })
        .collect();
    band.sort_by(|a, b| a.1.total_cmp(&b.1));
    // Widen the band in order of scaled distance until the budget is met.
    let mut net = 0;
    for &(i, _, effect) in &band {
        if net + effect > budget {
            break;
        }
        net += effect;
        pred[i] = other[i];
    }
}

fn blobs(r: &Rendered, pred: &mut [u16], mut remaining: i64, seed: u64, frame: u64) {
    let (w, h) = (r.width as i64, r.height as i64);
    let scale = r.width as f32 / 640.0;
    let truth = &r.labels;
    let tolerance = 3.max(remaining / 200);
    let mut rng = Rng::keyed(&[seed, stream::SEGMENT, frame, 3]);
    let key = hash(&[seed, stream::SEGMENT, 4]);
    for _ in 0..600 {
        if remaining <= tolerance {
            break;
        }
        let c = rng.below((w * h) as usize);
        let class = truth[c];
        let partners = confusion_partners(class as u32);
        if class == 0 || partners.is_empty() || pred[c] != class {
            continue;
        }
        let to = partners[rng.below(partners.len())] as u16;
        let (cx, cy) = ((c as i64 % w) as f32, (c as i64 / w) as f32);
        let radius = rng.range(14.0, 48.0) * scale.max(0.2);
        let aspect = rng.range(0.6, 1.6);
        // Pixels the blob would turn, for a radius factor f (irregular edge from noise).
        let members = |f: f32, pred: &[u16]| -> Vec<usize> {
            let (rx, ry) = (radius * aspect * f, radius / aspect * f);
            let mut out = Vec::new();
            for y in ((cy - ry * 1.3).floor() as i64).max(0)..=((cy + ry * 1.3).ceil() as i64).min(h - 1) {
                for x in ((cx - rx * 1.3).floor() as i64).max(0)..=((cx + rx * 1.3).ceil() as i64).min(w - 1) {
                    let i = (y * w + x) as usize;
                    let edge = 0.7 + 0.6 * value_noise3(key, [x as f32 / 5.0, y as f32 / 5.0, frame as f32]);
                    let e = ((x as f32 - cx) / rx.max(1e-3)).powi(2) + ((y as f32 - cy) / ry.max(1e-3)).powi(2);
                    if e <= edge * edge && truth[i] == class && pred[i] == class {
                        out.push(i);
                    }
                }
            }
            out
        };
        let mut pixels = members(1.0, pred);
        if pixels.len() as i64 > remaining {
            let (mut lo, mut hi) = (0.0f32, 1.0f32);
            for _ in 0..14 {
                let mid = 0.5 * (lo + hi);
                if members(mid, pred).len() as i64 > remaining { hi = mid } else { lo = mid }
            }
            pixels = members(lo, pred);
        }
        remaining -= pixels.len() as i64;
        for i in pixels {
            pred[i] = to;
        }
    }
}
