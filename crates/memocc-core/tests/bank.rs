//! The long-term memory bank in memory and on disk (docs/ARCHITECTURE.md section 5): retrieval
//! against the threshold, LRU replacement and hit refresh, unit keys after write-back
//! (eq. 7), F_D(F_E(h)) of a constant, PyTorch's trilinear alignment, exact fast
//! search, and refusal of corrupt or mismatching bank files.

use std::path::PathBuf;
use std::sync::Arc;

use memocc_core::bank::file::{self, lock_path};
use memocc_core::bank::keys::{dot, normalized, Projection};
use memocc_core::bank::{search, Bank, BankConfig, BankLayout, BankSession, RecallMode, RecallOptions};
use memocc_core::cpu::{pool, upsample};
use memocc_core::{Error, GridSpec};

struct Rng(u64);
impl Rng {
    fn uniform(&mut self) -> f32 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (self.0 >> 40) as f32 / (1u64 << 24) as f32
    }
    fn unit(&mut self, dim: usize) -> Vec<f32> {
        normalized((0..dim).map(|_| self.uniform() - 0.5).collect()).unwrap()
    }
}

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("memocc-bank-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A small layout: 8 x 8 x 4 grid, C = 3, keys over 4 x 4 x 2 cells, Dk = 16,
/// tokens of 2 x 2 x 1 cells.
fn small_layout(key_dim: usize) -> BankLayout {
    let grid = GridSpec { min: [0.0; 3], voxel: 0.5, dims: [8, 8, 4] };
    BankLayout::new(grid, 3, &BankConfig { key_dim, ..Default::default() }).unwrap()
}

fn token(layout: &BankLayout, value: f32) -> Vec<f32> {
    vec![value; layout.token_len()]
}

#[test]
fn retrieval_returns_the_nearest_entry_at_or_above_the_threshold() {
    let layout = small_layout(4);
    let mut bank = Bank::new(layout.clone(), 10);
    let keys = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.6, 0.8, 0.0, 0.0]];
    for (i, k) in keys.iter().enumerate() {
        bank.insert(k, token(&layout, i as f32), &format!("scene{i}")).unwrap();
    }
    // Nearest to [0.8, 0.6]: entry 2 (0.96) before entry 0 (0.8) and entry 1 (0.6).
    let q = [0.8, 0.6, 0.0, 0.0];
    let hit = bank.retrieve(&q, 0.72).expect("0.96 >= 0.72 is a hit");
    assert_eq!(hit.entry, 2);
    assert!((hit.similarity - 0.96).abs() < 1e-6, "{}", hit.similarity);
    // At the threshold exactly: a hit; just above the best similarity: a miss.
    assert_eq!(bank.retrieve(&q, hit.similarity).map(|h| h.entry), Some(2));
    assert_eq!(bank.retrieve(&q, hit.similarity + 1e-6), None);
    // Far from every key: the default threshold misses even though a nearest exists.
    let far = [0.0, 0.0, 1.0, 0.0];
    assert!(bank.nearest(&far).is_some());
    assert_eq!(bank.retrieve(&far, 0.72), None);
    // An empty bank never hits.
    assert_eq!(Bank::new(layout, 10).retrieve(&q, -1.0), None);
}

#[test]
fn at_capacity_the_least_recently_used_entry_is_overwritten_and_a_hit_refreshes() {
    let layout = small_layout(4);
    let mut bank = Bank::new(layout.clone(), 3);
    let e = |i: usize| {
        let mut k = [0.0f32; 4];
        k[i % 4] = 1.0;
        k
    };
    for i in 0..3 {
        assert_eq!(bank.insert(&e(i), token(&layout, i as f32), &format!("s{i}")).unwrap(), (i, None));
    }
    // A hit on s0 refreshes it, so s1 is now the least recently used.
    let hit = bank.retrieve(&e(0), 0.72).unwrap();
    bank.touch(hit.entry);
    assert_eq!(bank.least_recently_used(), Some(1));
    assert_eq!(bank.insert(&e(3), token(&layout, 3.0), "s3").unwrap(), (1, Some("s1".into())));
    assert_eq!(bank.insert(&e(4), token(&layout, 4.0), "s4").unwrap(), (2, Some("s2".into())));
    assert_eq!(bank.insert(&e(5), token(&layout, 5.0), "s5").unwrap(), (0, Some("s0".into())));
    assert_eq!(bank.len(), 3);
    assert_eq!(bank.token(0).unwrap()[0], 5.0);
    assert_eq!((0..3).map(|i| bank.scene_id(i).to_string()).collect::<Vec<_>>(), ["s5", "s3", "s4"]);

    // The same through a scene: its first frame hits s3, the write-back refreshes s3's
    // stamp before inserting, so the LRU entry that goes is s4, not s3.
    let projection = layout.projection(None).unwrap();
    let pooled: Vec<f32> = (0..layout.pooled_len()).map(|i| (i % 7) as f32 / 7.0).collect();
    let scene_key = projection.key(&pooled).unwrap();
    let mut bank = Bank::new(layout.clone(), 3);
    bank.insert(&scene_key, token(&layout, 1.0), "s3").unwrap();
    bank.insert(&e(1), token(&layout, 2.0), "s4").unwrap();
    bank.insert(&e(2), token(&layout, 3.0), "s5").unwrap();
    let mut session = BankSession::new(Arc::new(bank.clone()), &layout, RecallOptions { threshold: 0.72, tau_ret: 0.5, mode: RecallMode::Nearest }, None).unwrap();
    assert_eq!(session.frame(&pooled).unwrap().unwrap(), token(&layout, 1.0), "the hit's token comes back for the warm start");
    assert_eq!(session.recall().unwrap().used.as_ref().unwrap().entry, 0);
    let mut memory = session.finish(token(&layout, 9.0)).unwrap();
    memory.scene_id = "s6".into();
    let written = memory.apply(&mut bank.clone()).unwrap();
    assert_eq!((written.entry, written.replaced.as_deref(), written.refreshed), (1, Some("s4"), Some(0)));

    // Shrinking the capacity at that write-back (`--bank-capacity 2`) evicts by age
    // after the refresh: s3, the oldest entry but the one just retrieved, stays.
    let written = memory.apply_with_capacity(&mut bank, Some(2)).unwrap();
    let ids: Vec<&str> = (0..bank.len()).map(|i| bank.scene_id(i)).collect();
    assert_eq!((bank.capacity(), ids.len()), (2, 2));
    assert!(ids.contains(&"s3") && ids.contains(&"s6"), "{ids:?}");
    assert_eq!(written.refreshed.map(|i| bank.scene_id(i)), Some("s3"));
}

#[test]
fn keys_are_unit_norm_after_write_back() {
    let layout = small_layout(256);
    let mut rng = Rng(3);
    let mut session = BankSession::new(Arc::new(Bank::new(layout.clone(), 300)), &layout, RecallOptions::from_config(&BankConfig::default()), None).unwrap();
    // A frame that sees nothing has no key and does not count (x = 0 has no direction).
    assert_eq!(session.frame(&vec![0.0; layout.pooled_len()]).unwrap(), None);
    let frames: Vec<Vec<f32>> = (0..7).map(|_| (0..layout.pooled_len()).map(|_| rng.uniform()).collect()).collect();
    for f in &frames {
        assert_eq!(session.frame(f).unwrap(), None, "an empty bank never warm-starts");
    }
    let memory = session.finish(token(&layout, 0.25)).unwrap();
    assert_eq!(memory.frames, 7);
    let norm = dot(&memory.key, &memory.key).sqrt();
    assert!((norm - 1.0).abs() < 1e-6, "key norm {norm}");
    // Eq. 7 by hand: the normalised mean of the normalised frame keys.
    let p = layout.projection(None).unwrap();
    let keys: Vec<Vec<f32>> = frames.iter().map(|f| p.key(f).unwrap()).collect();
    let mean = normalized((0..256).map(|j| keys.iter().map(|k| k[j]).sum::<f32>() / 7.0).collect()).unwrap();
    assert!(dot(&mean, &memory.key) > 1.0 - 1e-5);
    // Still unit norm after a save and a load.
    let dir = temp("unit");
    let path = dir.join("bank.safetensors");
    let mut bank = Bank::new(layout.clone(), 300);
    memory.apply(&mut bank).unwrap();
    bank.save(&path).unwrap();
    let loaded = Bank::load(&path).unwrap();
    assert!((dot(loaded.key(0), loaded.key(0)).sqrt() - 1.0).abs() < 1e-6);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn projection_is_a_fixed_seeded_standard_normal() {
    let a = Projection::gaussian(96, 256, 7);
    assert_eq!(a, Projection::gaussian(96, 256, 7), "same seed, same matrix");
    assert_ne!(a.matrix, Projection::gaussian(96, 256, 8).matrix);
    let n = a.matrix.len() as f64;
    let mean = a.matrix.iter().map(|&v| v as f64).sum::<f64>() / n;
    let var = a.matrix.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n;
    assert!(mean.abs() < 0.02 && (var - 1.0).abs() < 0.03, "mean {mean}, variance {var}");
}

#[test]
fn decoding_an_encoded_constant_grid_gives_the_constant() {
    for (dims, factor) in [([8u32, 8, 4], [4u32, 4, 4]), ([20, 20, 12], [4, 4, 4]), ([10, 7, 5], [4, 4, 4]), ([9, 3, 6], [2, 3, 4])] {
        let grid = GridSpec { min: [0.0; 3], voxel: 0.2, dims };
        let layout = BankLayout::new(grid, 3, &BankConfig { token_factor: factor, key_cells: [1, 1, 1], ..Default::default() }).unwrap();
        // The mappers' planes: brick-major over a pool with every brick (brick_slots).
        let up = layout.upsample_params(None);
        let n = up.voxels();
        let inside: Vec<usize> = (0..n).filter(|&v| up.fine_coords(v).is_some()).collect();
        assert_eq!(inside.len(), grid.voxel_count());
        let values = [0.5f32, 0.3, -1.75];
        let memory: Vec<f32> = values.iter().flat_map(|&v| (0..n).map(move |i| if up.fine_coords(i).is_some() { v } else { f32::NAN })).collect();
        let token = pool::pool(&layout.token_pool_params(), &memory);
        assert_eq!(token.len(), layout.token_len());
        let decoded = upsample::upsample(&up, &token, None);
        for (k, &v) in values.iter().enumerate() {
            assert!(decoded[k * n..(k + 1) * n].iter().enumerate().all(|(i, &d)| inside.contains(&i) || d == 0.0), "ids past the grid are 0");
            for &d in inside.iter().map(|&i| &decoded[k * n + i]) {
                // 0.5 and -1.75 sum exactly, so they come back exactly; 0.3 to rounding.
                let tol = if v == 0.3 { 1e-6 } else { 0.0 };
                assert!((d - v).abs() <= tol, "{dims:?} by {factor:?}: channel {k} decodes {d}, expected {v}");
            }
        }
    }
}

#[test]
fn pooling_masks_by_visibility_and_upsampling_aligns_like_pytorch() {
    // One channel (x) and its visibility plane over a 4 x 1 x 1 grid, pooled to 2 cells.
    let mut p = pool::ResampleParams::new([4, 1, 1], [2, 1, 1], 1);
    p.planes[1] = 1;
    let pooled = pool::pool(&p, &[1.0, 3.0, 5.0, 7.0, /* v */ 1.0, 0.0, 0.0, 0.0]);
    assert_eq!(pooled, [1.0, 0.0], "cell 0 averages only its visible voxel; cell 1 sees none");
    // torch.nn.functional.interpolate(torch.tensor([[[[[2.0]], [[6.0]]]]]).transpose(2, 4)...)
    // in 1-D: 2 cells to 4 voxels with align_corners=False gives [c0, .75 c0 + .25 c1,
    // .25 c0 + .75 c1, c1].
    let up = pool::ResampleParams::new([4, 1, 1], [2, 1, 1], 1);
    assert_eq!(upsample::upsample(&up, &[2.0, 6.0], None), [2.0, 3.0, 5.0, 6.0]);
    // 3 cells to 7 voxels: s = (i + 0.5) 3/7 - 0.5, clamped to [0, 2].
    let up = pool::ResampleParams::new([1, 7, 1], [1, 3, 1], 1);
    let got = upsample::upsample(&up, &[0.0, 1.0, 4.0], None);
    let want: Vec<f32> = (0..7)
        .map(|i| {
            let s = ((i as f32 + 0.5) * 3.0 / 7.0 - 0.5).max(0.0);
            let lo = (s.floor() as usize).min(2);
            let hi = (lo + 1).min(2);
            let c = [0.0f32, 1.0, 4.0];
            c[lo] + (s - lo as f32) * (c[hi] - c[lo])
        })
        .collect();
    assert_eq!(got, want);
    // The warm-start blend: (1 - tau) x + tau F_D(m).
    let mut blend = pool::ResampleParams::new([4, 1, 1], [2, 1, 1], 1);
    blend.planes[3] = 1;
    blend.scale[3] = 0.25;
    let x = [4.0, 0.0, 0.0, 8.0, 1.0, 1.0, 1.0, 1.0];
    assert_eq!(upsample::upsample(&blend, &[2.0, 6.0], Some(&x)), [3.5, 0.75, 1.25, 7.5]);
}

#[test]
fn fast_search_is_exactly_the_brute_force_argmax() {
    let dim = 256;
    let mut rng = Rng(11);
    let mut keys: Vec<f32> = (0..5000).flat_map(|_| rng.unit(dim)).collect();
    // Near-ties that the i16 scan cannot tell apart: copies of one key nudged by 1e-5.
    let base = rng.unit(dim);
    for j in 0..20 {
        let mut k = base.clone();
        k[j] += 1e-5;
        keys.extend(normalized(k).unwrap());
    }
    let index = search::Index::from_keys(&keys, dim);
    for trial in 0..200 {
        let q = if trial % 4 == 0 { base.clone() } else if trial % 4 == 1 { keys[(trial * 37 % 5000) * dim..][..dim].to_vec() } else { rng.unit(dim) };
        let fast = search::nearest(&keys, &index, &q);
        assert!(search::candidates(&index, &q) < 100, "trial {trial}: the bound lets {} entries through", search::candidates(&index, &q));
        let slow = search::nearest_brute_force(&keys, dim, &q);
        assert_eq!(fast, slow, "trial {trial}");
    }
    assert_eq!(search::nearest(&[], &search::Index::new(dim), &base), None);
}

#[test]
fn a_bank_file_round_trips_and_tokens_are_read_on_demand() {
    let dir = temp("roundtrip");
    let path = dir.join("bank.safetensors");
    let layout = small_layout(16);
    let mut rng = Rng(5);
    // Empty banks save and load too.
    Bank::new(layout.clone(), 5).save(&path).unwrap();
    assert!(Bank::load(&path).unwrap().is_empty());
    let mut bank = Bank::new(layout.clone(), 5);
    for i in 0..7 {
        let t: Vec<f32> = (0..layout.token_len()).map(|j| (i * 1000 + j) as f32).collect();
        bank.insert(&rng.unit(16), t, &format!("scene-{i}")).unwrap();
    }
    bank.save(&path).unwrap();
    let loaded = Bank::load(&path).unwrap();
    assert_eq!((loaded.len(), loaded.capacity(), loaded.layout()), (5, 5, &layout));
    for i in 0..5 {
        assert_eq!(loaded.key(i), bank.key(i));
        assert_eq!(loaded.stamp(i), bank.stamp(i));
        assert_eq!(loaded.scene_id(i), bank.scene_id(i));
        assert_eq!(loaded.token(i).unwrap(), bank.token(i).unwrap());
    }
    // Saving a loaded bank over its own file (tokens copied from the map) keeps them.
    let mut again = loaded.clone();
    again.insert(&rng.unit(16), token(&layout, -1.0), "scene-7").unwrap();
    again.save(&path).unwrap();
    let reloaded = Bank::load(&path).unwrap();
    for i in 0..5 {
        assert_eq!(reloaded.token(i).unwrap(), again.token(i).unwrap(), "entry {i}");
    }
    // Bytes, as a browser has them: the file a save writes, and back.
    let bytes = std::fs::read(&path).unwrap();
    assert_eq!(reloaded.to_bytes(), bytes);
    let in_memory = Bank::from_bytes(bytes, "fetched").unwrap();
    for i in 0..again.len() {
        assert_eq!((in_memory.key(i), in_memory.token(i).unwrap()), (again.key(i), again.token(i).unwrap()), "entry {i}");
    }
    assert!(Bank::from_bytes(vec![0; 4], "fetched").unwrap_err().to_string().contains("too short"));
    // update() adds under the lock, and leaves a lock sidecar but no temporary behind.
    file::update(&path, &layout, 5, |b| b.set_capacity(8).map(|_| ())).unwrap();
    assert_eq!(Bank::load(&path).unwrap().capacity(), 8);
    assert!(lock_path(&path).exists());
    let leftovers: Vec<_> = std::fs::read_dir(&dir).unwrap().flatten().filter(|e| e.file_name().to_string_lossy().contains(".tmp-")).collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    // Remove, compaction's renumbering, and the LRU order they keep.
    let mut b = Bank::load(&path).unwrap();
    b.remove(&[0, 2]).unwrap();
    assert_eq!(b.len(), 3);
    b.renumber_stamps();
    let mut stamps = b.stamps().to_vec();
    stamps.sort();
    assert_eq!(stamps, [1, 2, 3]);
    assert!(matches!(b.remove(&[9]), Err(Error::Config(_))));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Raw safetensors bytes with the bank's metadata and arbitrary tensors.
/// Two symbolic links to one bank (one absolute, one relative through another folder):
/// both take the target's lock, a save through either replaces the target, the links
/// stay links and the file keeps its permissions.
#[cfg(unix)]
#[test]
fn a_bank_behind_symbolic_links_is_locked_and_saved_as_its_target() {
    use std::os::unix::fs::{symlink, PermissionsExt};
    use std::time::{Duration, Instant};
    let dir = temp("links");
    let layout = small_layout(16);
    let mut rng = Rng(11);
    std::fs::create_dir_all(dir.join("store")).unwrap();
    std::fs::create_dir_all(dir.join("work")).unwrap();
    let target = dir.join("store/bank.safetensors");
    let mut bank = Bank::new(layout.clone(), 10);
    bank.insert(&rng.unit(16), token(&layout, 1.0), "first").unwrap();
    bank.save(&target).unwrap();
    std::fs::set_permissions(&target, std::fs::Permissions::from_mode(0o640)).unwrap();
    let (absolute, relative) = (dir.join("work/a.safetensors"), dir.join("work/b.safetensors"));
    symlink(&target, &absolute).unwrap();
    symlink("../store/bank.safetensors", &relative).unwrap();
    assert_eq!(std::fs::canonicalize(lock_path(&absolute).parent().unwrap()).unwrap(), std::fs::canonicalize(dir.join("store")).unwrap());
    assert_eq!(lock_path(&absolute).file_name(), lock_path(&relative).file_name());

    for (link, scene) in [(&absolute, "through-a"), (&relative, "through-b")] {
        let key = rng.unit(16);
        file::update(link, &layout, 10, |b| b.insert(&key, token(&layout, 2.0), scene).map(|_| ())).unwrap();
        assert!(std::fs::symlink_metadata(link).unwrap().file_type().is_symlink(), "{} is still a link", link.display());
        assert_eq!(std::fs::metadata(&target).unwrap().permissions().mode() & 0o777, 0o640);
    }
    let saved = Bank::load(&target).unwrap();
    assert_eq!((0..saved.len()).map(|i| saved.scene_id(i)).collect::<Vec<_>>(), ["first", "through-a", "through-b"]);
    let stray: Vec<_> = std::fs::read_dir(dir.join("work")).unwrap().flatten().map(|e| e.file_name()).filter(|n| n.to_string_lossy().contains("lock")).collect();
    assert!(stray.is_empty(), "no lock beside the links: {stray:?}");

    // One lock: while it is held through one link, an update through the other waits.
    let held = file::BankLock::acquire(&absolute).unwrap();
    let (relative2, layout2) = (relative.clone(), layout.clone());
    let key = rng.unit(16);
    let writer = std::thread::spawn(move || {
        let start = Instant::now();
        file::update(&relative2, &layout2, 10, |b| b.insert(&key, token(&layout2, 3.0), "waited").map(|_| ())).unwrap();
        start.elapsed()
    });
    std::thread::sleep(Duration::from_millis(400));
    drop(held);
    assert!(writer.join().unwrap() >= Duration::from_millis(300), "the second link's update did not wait for the lock");
    assert_eq!(Bank::load(&relative).unwrap().len(), 4);
}

/// Tokens are read from the file when asked, under a shared lock: a writer holding the
/// exclusive one (another process: flock(1) here) makes the read wait, a replace by
/// rename leaves the loaded bank reading its own file, and a file cut short in place
/// under it gives that token an error, not a fault (as a memory map would).
#[cfg(unix)]
#[test]
fn tokens_are_read_under_a_shared_lock_and_a_cut_file_is_an_error() {
    use std::time::{Duration, Instant};
    let dir = temp("shared-read");
    let path = dir.join("bank.safetensors");
    let layout = small_layout(16);
    let mut rng = Rng(3);
    let mut bank = Bank::new(layout.clone(), 4);
    bank.insert(&rng.unit(16), token(&layout, 7.0), "a").unwrap();
    bank.insert(&rng.unit(16), token(&layout, 8.0), "b").unwrap();
    bank.save(&path).unwrap();
    let loaded = Bank::load(&path).unwrap();

    let mut holder = std::process::Command::new("flock").arg(lock_path(&path)).args(["sleep", "1"]).spawn().expect("flock(1) from util-linux");
    std::thread::sleep(Duration::from_millis(200));
    let start = Instant::now();
    assert_eq!(loaded.token(0).unwrap(), token(&layout, 7.0));
    assert!(start.elapsed() >= Duration::from_millis(500), "the read did not wait for the writer's lock ({:?})", start.elapsed());
    holder.wait().unwrap();

    // Another writer replaces the file (rename over it): the loaded bank reads its own.
    let mut other = Bank::new(layout.clone(), 4);
    other.insert(&rng.unit(16), token(&layout, -1.0), "c").unwrap();
    other.save(&path).unwrap();
    assert_eq!(loaded.token(1).unwrap(), token(&layout, 8.0));

    // A foreign program cuts a loaded bank's file in place: an error naming it.
    let loaded = Bank::load(&path).unwrap();
    std::fs::OpenOptions::new().write(true).open(&path).unwrap().set_len(64).unwrap();
    let e = loaded.token(0).unwrap_err().to_string();
    assert!(e.contains("bank.safetensors"), "{e}");
}

fn raw_bank(meta: &serde_json::Value, tensors: &[(&str, &str, Vec<usize>, Vec<u8>)]) -> Vec<u8> {
    let mut header = serde_json::Map::new();
    header.insert("__metadata__".into(), meta.clone());
    let mut offset = 0;
    for (name, dtype, shape, data) in tensors {
        header.insert(name.to_string(), serde_json::json!({ "dtype": dtype, "shape": shape, "data_offsets": [offset, offset + data.len()] }));
        offset += data.len();
    }
    let json = serde_json::to_vec(&header).unwrap();
    let mut out = (json.len() as u64).to_le_bytes().to_vec();
    out.extend(json);
    for t in tensors {
        out.extend(&t.3);
    }
    out
}

#[test]
fn a_corrupt_bank_is_refused_with_a_clear_message_and_left_untouched() {
    let dir = temp("corrupt");
    let layout = small_layout(16);
    let mut rng = Rng(9);
    let mut bank = Bank::new(layout.clone(), 10);
    for i in 0..3 {
        bank.insert(&rng.unit(16), token(&layout, i as f32), &format!("s{i}")).unwrap();
    }
    let good = dir.join("good.safetensors");
    bank.save(&good).unwrap();
    let bytes = std::fs::read(&good).unwrap();
    let header_len = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + header_len]).unwrap();
    let meta = header["__metadata__"].clone();
    let data = &bytes[8 + header_len..];
    let (keys, rest) = data.split_at(3 * 16 * 4);
    let (stamps, tokens) = rest.split_at(3 * 8);

    let mut nan_keys = keys.to_vec();
    nan_keys[4 * 17..4 * 18].copy_from_slice(&f32::NAN.to_le_bytes()); // entry 1, value 1
    let mut newer = meta.clone();
    newer["version"] = "2".into();
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        ("bad-header", { let mut b = bytes.clone(); b[8..16].copy_from_slice(b"garbage!"); b }, "not a readable safetensors file"),
        ("truncated", bytes[..bytes.len() - 10].to_vec(), "not a readable safetensors file"),
        ("tiny", b"abc".to_vec(), "too short"),
        (
            "wrong-token-shape",
            raw_bank(&meta, &[("keys", "F32", vec![3, 16], keys.to_vec()), ("stamps", "U64", vec![3], stamps.to_vec()), ("tokens", "F32", vec![3, 6], tokens[..3 * 6 * 4].to_vec())]),
            "tensor tokens has shape [3, 6], expected [3, 12]",
        ),
        (
            "wrong-key-dtype",
            raw_bank(&meta, &[("keys", "F16", vec![3, 32], keys.to_vec()), ("stamps", "U64", vec![3], stamps.to_vec()), ("tokens", "F32", vec![3, 12], tokens.to_vec())]),
            "tensor keys has dtype F16, expected F32",
        ),
        (
            "missing-stamps",
            raw_bank(&meta, &[("keys", "F32", vec![3, 16], keys.to_vec()), ("tokens", "F32", vec![3, 12], tokens.to_vec())]),
            "a bank holds exactly",
        ),
        (
            "nan-key",
            raw_bank(&meta, &[("keys", "F32", vec![3, 16], nan_keys), ("stamps", "U64", vec![3], stamps.to_vec()), ("tokens", "F32", vec![3, 12], tokens.to_vec())]),
            "entry 1 (s1): key value 1 is NaN",
        ),
        (
            "newer-version",
            raw_bank(&newer, &[("keys", "F32", vec![3, 16], keys.to_vec()), ("stamps", "U64", vec![3], stamps.to_vec()), ("tokens", "F32", vec![3, 12], tokens.to_vec())]),
            "this build reads version 1",
        ),
    ];
    for (name, content, expected) in cases {
        let path = dir.join(format!("{name}.safetensors"));
        std::fs::write(&path, &content).unwrap();
        let message = match Bank::load(&path) {
            Err(e @ Error::Bank { .. }) => e.to_string(),
            other => panic!("{name}: expected a bank error, got {other:?}"),
        };
        assert!(message.contains(expected) && message.contains(&path.display().to_string()), "{name}: {message}");
        // A write-back onto it is refused as well, and the file stays byte for byte.
        let err = file::update(&path, &layout, 10, |b| b.insert(&rng.unit(16), token(&layout, 0.0), "new").map(|_| ())).unwrap_err();
        assert!(err.to_string().contains(expected), "{name} update: {err}");
        assert_eq!(std::fs::read(&path).unwrap(), content, "{name}: the refused bank was modified");
    }
    // A token that went bad after loading is refused when it is read, naming the entry.
    let mut nan_tokens = tokens.to_vec();
    nan_tokens[4 * 12..4 * 13].copy_from_slice(&f32::INFINITY.to_le_bytes());
    let path = dir.join("bad-token.safetensors");
    std::fs::write(&path, raw_bank(&meta, &[("keys", "F32", vec![3, 16], keys.to_vec()), ("stamps", "U64", vec![3], stamps.to_vec()), ("tokens", "F32", vec![3, 12], nan_tokens)])).unwrap();
    let b = Bank::load(&path).unwrap();
    assert!(b.token(0).is_ok());
    let e = b.token(1).unwrap_err().to_string();
    assert!(e.contains("entry 1 (s1): token value 0 is inf"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_bank_for_another_grid_or_channel_count_is_refused() {
    let dir = temp("mismatch");
    let path = dir.join("bank.safetensors");
    let layout = small_layout(16);
    Bank::new(layout.clone(), 4).save(&path).unwrap();
    let other_grid = BankLayout { grid: GridSpec { dims: [8, 8, 8], ..layout.grid }, ..layout.clone() };
    let other_c = BankLayout { channels: 5, ..layout.clone() };
    for (other, words) in [(other_grid, "grid"), (other_c, "C = 3 channels vs the mapper's 5")] {
        let e = Bank::open_or_new(&path, &other, 4).unwrap_err();
        assert!(matches!(e, Error::BankMismatch { .. }) && e.to_string().contains(words), "{e}");
        let e = BankSession::new(Arc::new(Bank::load(&path).unwrap()), &other, RecallOptions::from_config(&BankConfig::default()), None).unwrap_err();
        assert!(e.to_string().contains(words), "{e}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A bank whose keys come from a learned layer records its fingerprint, keeps it through
/// the file, and refuses a mapper whose weights lack that layer or carry another.
#[test]
fn learned_keys_are_named_in_the_file_and_a_mapper_without_them_is_refused() {
    use memocc_core::bank::keys::KeySource;
    use memocc_core::KeyWeights;
    let dir = temp("learned-keys");
    let path = dir.join("bank.safetensors");
    let plain = small_layout(16);
    let din = plain.pooled_len();
    let key = KeyWeights { w: (0..16 * din).map(|i| ((i * 7919) % 13) as f32 / 13.0 - 0.5).collect(), b: vec![0.1; 16] };
    let layout = BankLayout::new(plain.grid, plain.channels, &BankConfig { key_dim: 16, key_source: KeySource::for_weights(Some(&key)), ..Default::default() }).unwrap();
    assert!(matches!(layout.key_source, KeySource::Learned { .. }));
    Bank::new(layout.clone(), 4).save(&path).unwrap();
    let loaded = Bank::load(&path).unwrap();
    assert_eq!(loaded.layout(), &layout, "the fingerprint survives the file");
    let options = RecallOptions::from_config(&BankConfig::default());
    let bank = Arc::new(loaded);
    assert!(BankSession::new(bank.clone(), &layout, options, Some(&key)).is_ok());
    let mut other = key.clone();
    other.w[0] += 1.0;
    for (learned, words) in [(None, "carry no lmeb.key layer"), (Some(&other), "learned lmeb.key projection")] {
        let e = BankSession::new(bank.clone(), &layout, options, learned).unwrap_err();
        assert!(matches!(e, Error::BankMismatch { .. }) && e.to_string().contains(words), "{e}");
    }
    // A gaussian bank and a learned mapper (or the reverse) differ in the layout itself.
    let e = BankSession::new(bank, &plain, options, None).unwrap_err();
    assert!(e.to_string().contains("learned lmeb.key projection") && e.to_string().contains("gaussian projection seed"), "{e}");
    // The learned layer's keys are its own: the layer as loaded gives them.
    let projection = layout.projection(Some(&key)).unwrap();
    let pooled: Vec<f32> = (0..din).map(|i| (i % 5) as f32 * 0.2).collect();
    assert_ne!(projection.key(&pooled), plain.projection(None).unwrap().key(&pooled));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn configuration_is_checked() {
    let grid = GridSpec { min: [0.0; 3], voxel: 0.5, dims: [8, 8, 4] };
    for (config, words) in [
        (BankConfig { capacity: 0, ..Default::default() }, "capacity"),
        (BankConfig { threshold: 1.5, ..Default::default() }, "threshold"),
        (BankConfig { tau_ret: -0.1, ..Default::default() }, "tau_ret"),
        (BankConfig { key_dim: 0, ..Default::default() }, "key dimension"),
        (BankConfig { key_cells: [4, 4, 8], ..Default::default() }, "key cells"),
        (BankConfig { token_factor: [0, 4, 4], ..Default::default() }, "token factor"),
    ] {
        let e = BankLayout::new(grid, 3, &config).unwrap_err().to_string();
        assert!(e.contains(words), "{e}");
    }
    let d = BankConfig::default();
    assert_eq!((d.capacity, d.threshold, d.tau_ret, d.key_cells, d.key_dim, d.token_factor), (300, 0.72, 0.5, [4, 4, 2], 256, [4, 4, 4]));
}

#[test]
fn the_same_scene_written_twice_is_one_entry() {
    // A resumed run killed after its write-back writes the same entry again: same scene
    // id, same key bit for bit. That rewrites the entry; another scene with that key, or
    // the same scene with another key, is a new entry.
    let layout = small_layout(4);
    let mut bank = Bank::new(layout.clone(), 8);
    let key = [0.5f32, 0.5, 0.5, 0.5];
    assert_eq!(bank.insert(&key, token(&layout, 1.0), "scene0000_00").unwrap(), (0, None));
    assert_eq!(bank.insert(&[1.0, 0.0, 0.0, 0.0], token(&layout, 2.0), "other").unwrap(), (1, None));
    assert_eq!(bank.insert(&key, token(&layout, 3.0), "scene0000_00").unwrap(), (0, None));
    assert_eq!((bank.len(), bank.token(0).unwrap()[0]), (2, 3.0));
    assert_eq!(bank.least_recently_used(), Some(1), "the rewritten entry takes the newest stamp");
    assert_eq!(bank.insert(&key, token(&layout, 4.0), "scene0001_00").unwrap(), (2, None));
    assert_eq!(bank.insert(&[0.0, 1.0, 0.0, 0.0], token(&layout, 5.0), "scene0000_00").unwrap(), (3, None));
    assert_eq!(bank.len(), 4);
}
