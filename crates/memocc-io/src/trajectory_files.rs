//! Trajectories on disk, for `memocc eval-traj`: pose folders (ScanNet's `pose/N.txt`,
//! 7-Scenes' `frame-NNNNNN.pose.txt`: one 4x4 row-major camera-to-world matrix each) and
//! TUM RGB-D benchmark trajectory files (`timestamp tx ty tz qx qy qz qw` per line),
//! and their association, following TUM's `associate.py`.
//!
//! Each pose carries a key: the frame number of a pose file, the timestamp of a TUM line.
//! Keys are kept as text so that a timestamp compares exactly as written.

use std::collections::BTreeMap;
use std::path::Path;

use memocc_core::trajectory::pose_from_quaternion;
use memocc_core::Pose;

use crate::source::{matrix, read_numbers};
use crate::{Error, Result};

/// The poses of a pose folder or a TUM trajectory file, in order (frame number or file
/// order), each with its key.
///
/// A folder holds `N.txt` (ScanNet) or `frame-NNNNNN.pose.txt` (7-Scenes, 3DMatch)
/// files; a ScanNet scene folder (with a `pose/` subfolder) is read through that
/// subfolder. The key is the frame number without leading zeros, so a ScanNet and a
/// 7-Scenes folder of the same frames associate. Non-finite matrices (ScanNet writes
/// `-inf` for lost tracking) are returned as read: the caller drops them and says so.
///
/// A file is a TUM trajectory: blank lines and `#` comments are skipped, fields are
/// separated by spaces, tabs or commas (as `associate.py` accepts), the quaternion is
/// Hamilton, scalar last, normalised on reading. Errors name the file and the line.
pub fn read_trajectory(path: &Path) -> Result<Vec<(String, Pose)>> {
    if path.is_dir() {
        read_pose_folder(path)
    } else {
        read_tum(path)
    }
}

/// The frame number of a pose file name, if it is one.
fn frame_number(name: &str) -> Option<u64> {
    let digits = match name.strip_prefix("frame-").and_then(|n| n.strip_suffix(".pose.txt")) {
        Some(d) => d,
        None => name.strip_suffix(".txt")?,
    };
    (!digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit())).then(|| digits.parse().ok()).flatten()
}

fn read_pose_folder(dir: &Path) -> Result<Vec<(String, Pose)>> {
    let entries = std::fs::read_dir(dir).map_err(|source| Error::Io { path: dir.into(), source })?;
    let mut files: BTreeMap<u64, String> = BTreeMap::new();
    for entry in entries {
        let entry = entry.map_err(|source| Error::Io { path: dir.into(), source })?;
        let Ok(name) = entry.file_name().into_string() else { continue };
        let Some(n) = frame_number(&name) else { continue };
        if let Some(other) = files.insert(n, name.clone()) {
            return Err(Error::invalid(dir, format!("frame {n} has two pose files: {other} and {name}")));
        }
    }
    if files.is_empty() {
        if dir.join("pose").is_dir() {
            return read_pose_folder(&dir.join("pose"));
        }
        return Err(Error::invalid(dir, "holds no pose files (ScanNet N.txt or 7-Scenes frame-NNNNNN.pose.txt)"));
    }
    files.into_iter().map(|(n, name)| Ok((n.to_string(), matrix(&read_numbers(&dir.join(name), 16)?)))).collect()
}

fn read_tum(path: &Path) -> Result<Vec<(String, Pose)>> {
    let text = std::fs::read_to_string(path).map_err(|source| Error::Io { path: path.into(), source })?;
    parse_tum(&text, path)
}

/// A TUM trajectory file's text (as [`read_trajectory`] reads a file); `path` names it in errors.
pub fn parse_tum(text: &str, path: &Path) -> Result<Vec<(String, Pose)>> {
    let mut poses = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let at = |problem: String| Error::invalid(path, format!("line {}: {problem}", i + 1));
        let fields: Vec<&str> = line.split(|c: char| c.is_whitespace() || c == ',').filter(|f| !f.is_empty()).collect();
        if fields.len() != 8 {
            return Err(at(format!("expected 8 fields (timestamp tx ty tz qx qy qz qw), found {}", fields.len())));
        }
        let v = fields
            .iter()
            .map(|f| f.parse::<f64>().map_err(|_| at(format!("'{f}' is not a number"))))
            .collect::<Result<Vec<f64>>>()?;
        if !v[0].is_finite() {
            return Err(at(format!("timestamp '{}' is not finite", fields[0])));
        }
        let pose = pose_from_quaternion([v[1], v[2], v[3]], [v[4], v[5], v[6], v[7]]).map_err(|e| match e {
            memocc_core::Error::Config(problem) => at(problem),
            other => at(other.to_string()),
        })?;
        poses.push((fields[0].to_string(), pose));
    }
    if poses.is_empty() {
        return Err(Error::invalid(path, "holds no poses (expected lines 'timestamp tx ty tz qx qy qz qw')"));
    }
    Ok(poses)
}

fn is_frame_number(key: &str) -> bool {
    !key.is_empty() && key.bytes().all(|b| b.is_ascii_digit())
}

/// Pairs `(estimate, ground truth)` of the same instant, in the estimate's time order.
///
/// When every key on both sides is a frame number (pose folders), poses pair by equal
/// number. Otherwise keys are timestamps and pair as TUM's `associate.py` does: every
/// pair closer than `max_dt` seconds is a candidate, candidates are taken closest first
/// and each pose of either side is used at most once (no time offset; keys that are not
/// numbers never pair). A TUM file with integer timestamps thus pairs by equal
/// timestamp, which is what nearest-within-`max_dt` gives whenever `max_dt` is below 1.
pub fn associate(est: &[(String, Pose)], gt: &[(String, Pose)], max_dt: f64) -> Vec<(Pose, Pose)> {
    if est.iter().chain(gt).all(|(k, _)| is_frame_number(k)) {
        let key = |k: &str| k.parse::<u128>().ok();
        let mut by_number: BTreeMap<u128, &Pose> = gt.iter().filter_map(|(k, p)| Some((key(k)?, p))).collect();
        let mut order: Vec<(u128, &Pose)> = est.iter().filter_map(|(k, p)| Some((key(k)?, p))).collect();
        order.sort_by_key(|(k, _)| *k);
        return order.into_iter().filter_map(|(k, e)| Some((*e, *by_number.remove(&k)?))).collect();
    }
    let stamps = |poses: &[(String, Pose)]| -> Vec<(f64, usize)> {
        let mut s: Vec<(f64, usize)> =
            poses.iter().enumerate().filter_map(|(i, (k, _))| k.parse::<f64>().ok().filter(|t| t.is_finite()).map(|t| (t, i))).collect();
        s.sort_by(|a, b| a.0.total_cmp(&b.0));
        s
    };
    let (est_t, gt_t) = (stamps(est), stamps(gt));
    // Candidates per estimate by binary search in the sorted ground truth: the same set
    // as associate.py's all-pairs list, without its quadratic memory.
    let mut candidates: Vec<(f64, f64, f64, usize, usize)> = Vec::new();
    for &(a, ia) in &est_t {
        let start = gt_t.partition_point(|&(b, _)| b <= a - max_dt);
        for &(b, ib) in gt_t[start..].iter().take_while(|&&(b, _)| b < a + max_dt) {
            let dt = (a - b).abs();
            if dt < max_dt {
                candidates.push((dt, a, b, ia, ib));
            }
        }
    }
    // associate.py sorts (difference, a, b) tuples: ties go to the earlier stamps.
    candidates.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.total_cmp(&y.1)).then(x.2.total_cmp(&y.2)));
    let (mut est_used, mut gt_used) = (vec![false; est.len()], vec![false; gt.len()]);
    let mut matches: Vec<(f64, f64, usize, usize)> = Vec::new();
    for (_, a, b, ia, ib) in candidates {
        if !est_used[ia] && !gt_used[ib] {
            est_used[ia] = true;
            gt_used[ib] = true;
            matches.push((a, b, ia, ib));
        }
    }
    matches.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.total_cmp(&y.1)));
    matches.into_iter().map(|(_, _, ia, ib)| (est[ia].1, gt[ib].1)).collect()
}
