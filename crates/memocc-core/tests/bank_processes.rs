//! The bank file under real processes: a writer killed in the middle of a save leaves
//! the previous bank loadable and unchanged, and two writers updating one bank in a
//! loop lose none of each other's entries.
//!
//! The writers are this test binary itself, started again with `MEMOCC_BANK_CHILD` set
//! and told to run only [`child`], which does nothing in a normal run.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use memocc_core::bank::file::update;
use memocc_core::bank::keys::normalized;
use memocc_core::bank::{Bank, BankConfig, BankLayout};
use memocc_core::GridSpec;

const CHILD: &str = "MEMOCC_BANK_CHILD";

/// Big enough that a save takes a while (a 64 x 64 x 32 grid, C = 4, tokens pooled by 2:
/// 256 KiB each), so a kill at a random moment mostly lands inside one.
fn layout() -> BankLayout {
    let grid = GridSpec { min: [0.0; 3], voxel: 0.1, dims: [64, 64, 32] };
    BankLayout::new(grid, 4, &BankConfig { key_dim: 32, token_factor: [2, 2, 2], ..Default::default() }).unwrap()
}

/// Entry `tag-i`: a key and a token that can only come from that name.
fn entry(layout: &BankLayout, tag: &str, i: usize) -> (Vec<f32>, Vec<f32>) {
    let seed = tag.bytes().fold(i as u64 * 1000 + 1, |h, b| h.wrapping_mul(31).wrapping_add(b as u64));
    let key = normalized((0..layout.key_dim).map(|j| ((seed + j as u64 * 7919) % 1013) as f32 - 506.0).collect()).unwrap();
    (key, vec![seed as f32; layout.token_len()])
}

fn check_entries(bank: &Bank, expect: &[String]) {
    let layout = bank.layout().clone();
    let mut ids: Vec<&str> = (0..bank.len()).map(|i| bank.scene_id(i)).collect();
    ids.sort();
    let mut want: Vec<&str> = expect.iter().map(String::as_str).collect();
    want.sort();
    assert_eq!(ids, want);
    for i in 0..bank.len() {
        let (tag, n) = bank.scene_id(i).rsplit_once('-').unwrap();
        let (key, token) = entry(&layout, tag, n.parse().unwrap());
        assert_eq!(bank.key(i), &key[..], "entry {i} ({}) key", bank.scene_id(i));
        assert_eq!(bank.token(i).unwrap(), token, "entry {i} ({}) token", bank.scene_id(i));
    }
}

/// Add entries `tag-start..tag-end` one update (lock, load, insert, save) at a time,
/// printing `saved N` after each completed save.
fn add_entries(path: &Path, tag: &str, start: usize, end: usize) {
    let layout = layout();
    for i in start..end {
        let (key, token) = entry(&layout, tag, i);
        update(path, &layout, 10_000, |b| b.insert(&key, token, &format!("{tag}-{i}")).map(|_| ())).unwrap();
        println!("saved {}", i + 1);
    }
}

/// The child side: does nothing unless this process was started by a test below.
#[test]
fn child() {
    let Ok(task) = std::env::var(CHILD) else { return };
    let parts: Vec<&str> = task.split('|').collect();
    let (path, tag, start, end) = (Path::new(parts[0]), parts[1], parts[2].parse().unwrap(), parts[3].parse().unwrap());
    add_entries(path, tag, start, end);
}

fn spawn(path: &Path, tag: &str, start: usize, end: usize) -> std::process::Child {
    Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "child", "--nocapture", "--test-threads", "1"])
        .env(CHILD, format!("{}|{tag}|{start}|{end}", path.display()))
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap()
}

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("memocc-bankproc-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn temporaries(dir: &Path) -> usize {
    std::fs::read_dir(dir).unwrap().flatten().filter(|e| e.file_name().to_string_lossy().contains(".tmp-")).count()
}

#[test]
fn a_writer_killed_mid_save_leaves_the_previous_bank_loadable_and_unchanged() {
    let dir = temp("crash");
    let path = dir.join("bank.safetensors");
    add_entries(&path, "base", 0, 40); // ~10 MiB of tokens before the first kill
    let mut expect: Vec<String> = (0..40).map(|i| format!("base-{i}")).collect();
    let (mut kills, mut mid_save) = (0, 0);
    let mut delay_rng = 0x2545F4914F6CDD1Du64;
    while kills < 12 && (kills < 6 || mid_save < 3) {
        let before = std::fs::read(&path).unwrap();
        let tag = format!("kill{kills}");
        let mut writer = spawn(&path, &tag, 0, 1_000);
        let stdout = writer.stdout.take().unwrap();
        // The highest `saved N` (libtest may print its own text before the first one).
        let lines = std::thread::spawn(move || {
            BufReader::new(stdout).lines().map_while(Result::ok).filter_map(|l| l.split("saved ").nth(1).and_then(|n| n.trim().parse::<usize>().ok())).max().unwrap_or(0)
        });
        delay_rng ^= delay_rng << 13;
        delay_rng ^= delay_rng >> 7;
        delay_rng ^= delay_rng << 17;
        std::thread::sleep(Duration::from_millis(150 + delay_rng % 900));
        writer.kill().unwrap();
        writer.wait().unwrap();
        let saved = lines.join().unwrap();
        kills += 1;
        mid_save += (temporaries(&dir) > 0) as usize;

        // The bank is whole: every completed save is in, the save the kill interrupted
        // either fully in (its rename happened before the kill, after the last line
        // was printed) or not at all; every key and token is the one written.
        let bank = Bank::load(&path).unwrap_or_else(|e| panic!("after kill {kills}: {e}"));
        expect.extend((0..saved).map(|i| format!("{tag}-{i}")));
        // The kill may land after a save's rename but before its "saved" line.
        let extra = bank.len() == expect.len() + 1;
        if extra {
            expect.push(format!("{tag}-{saved}"));
        }
        check_entries(&bank, &expect);
        if saved == 0 && !extra && std::fs::read(&path).unwrap() != before {
            panic!("after kill {kills}: no save completed, yet the bank changed");
        }
    }
    eprintln!("{kills} kills, {mid_save} inside a save; the bank ends with {} entries, all as written", expect.len());
    assert!(mid_save >= 3, "only {mid_save} of {kills} kills landed inside a save (left a temporary); the test proves nothing");
    // The next update removes what the killed writers left behind.
    add_entries(&path, "after", 0, 1);
    assert_eq!(temporaries(&dir), 0);
    expect.push("after-0".into());
    check_entries(&Bank::load(&path).unwrap(), &expect);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn two_processes_updating_one_bank_keep_every_entry() {
    let dir = temp("concurrent");
    let path = dir.join("bank.safetensors");
    let n = 25;
    let start = Instant::now();
    let mut writers: Vec<_> = ["a", "b"].iter().map(|tag| spawn(&path, tag, 0, n)).collect();
    for w in &mut writers {
        assert!(w.wait().unwrap().success());
    }
    let bank = Bank::load(&path).unwrap();
    let expect: Vec<String> = ["a", "b"].iter().flat_map(|t| (0..n).map(move |i| format!("{t}-{i}"))).collect();
    check_entries(&bank, &expect);
    // Stamps are distinct: one logical clock advanced under one lock at a time.
    let mut stamps = bank.stamps().to_vec();
    stamps.sort();
    stamps.dedup();
    assert_eq!(stamps.len(), 2 * n, "stamps repeat: {:?}", bank.stamps());
    eprintln!("{} locked updates by two processes in {:.1} s", 2 * n, start.elapsed().as_secs_f64());
    std::fs::remove_dir_all(&dir).unwrap();
}
