//! Resumable runs: `memocc run --checkpoint-every 10` killed with SIGKILL at random
//! moments (after a checkpoint, before the first, in the middle of writing one, and a
//! resumed run killed again), resumed with `--resume` each time, ends with the outputs
//! of an uninterrupted run: labels, steps and occupancy identical, confidence within
//! 1e-6, the same mesh.ply byte for byte (written in its canonical order: the GPU hands
//! out TSDF slots in the order its threads arrive), the same frame counts, and no
//! checkpoint or temporary file left behind.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant, SystemTime};

use memocc_io::npy::read_npy;

const FRAMES: &str = "80";

fn memocc() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_memocc"));
    c.env("XDG_RUNTIME_DIR", std::env::temp_dir());
    c
}

/// An empty scratch folder for one test, under the system's temporary folder.
fn fresh_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("memocc-resume-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn ok(args: &[&str]) {
    let o = memocc().args(args).output().unwrap();
    assert!(o.status.success(), "memocc {args:?}:\n{}", String::from_utf8_lossy(&o.stderr));
}

fn run_args<'a>(scene: &'a str, out: &'a str, backend: &'a str) -> Vec<&'a str> {
    vec!["run", scene, "--out", out, "--backend", backend, "--record-steps", "--checkpoint-every", "10", "--resume"]
}

/// A run with its stderr lines coming through a channel.
struct Running {
    child: Child,
    lines: mpsc::Receiver<String>,
}

fn spawn(args: &[&str], pause_ms: Option<u64>) -> Running {
    let mut c = memocc();
    c.args(args).stdout(Stdio::null()).stderr(Stdio::piped());
    if let Some(ms) = pause_ms {
        c.env("MEMOCC_TEST_CHECKPOINT_PAUSE_MS", ms.to_string());
    }
    let mut child = c.spawn().unwrap();
    let (send, lines) = mpsc::channel();
    let stderr = child.stderr.take().unwrap();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            let _ = send.send(line);
        }
    });
    Running { child, lines }
}

/// Kill with SIGKILL and check that it was the kill that ended the run.
fn kill(mut r: Running, when: &str) {
    r.child.kill().unwrap();
    let status = r.child.wait().unwrap();
    let rest: Vec<String> = r.lines.try_iter().collect();
    assert!(!status.success(), "the run ended by itself before the kill {when}: {status}\n{}", rest.join("\n"));
}

fn modified(path: &Path) -> Option<SystemTime> {
    std::fs::metadata(path).and_then(|m| m.modified()).ok()
}

/// Wait until the checkpoint was (re)written after `since`, then `delay` more.
fn after_checkpoint(r: Running, out: &Path, since: SystemTime, delay: Duration, when: &str) {
    let path = out.join("checkpoint.safetensors");
    let deadline = Instant::now() + Duration::from_secs(120);
    while modified(&path).is_none_or(|t| t <= since) {
        assert!(Instant::now() < deadline, "no checkpoint written {when}");
        std::thread::sleep(Duration::from_millis(2));
    }
    std::thread::sleep(delay);
    kill(r, when);
}

/// Wait for the run to say it paused halfway through a checkpoint's temporary file
/// (the test hook), skipping `skip` such pauses first, and kill it there.
fn during_checkpoint_write(r: Running, out: &Path, skip: usize, when: &str) {
    let mut seen = 0;
    loop {
        let line = r.lines.recv_timeout(Duration::from_secs(120)).unwrap_or_else(|_| panic!("no checkpoint write {when}"));
        if line.contains("checkpoint write paused") {
            if seen == skip {
                break;
            }
            seen += 1;
        }
    }
    let torn: Vec<PathBuf> = temporary_files(out);
    assert_eq!(torn.len(), 1, "the paused write's temporary file {when}: {torn:?}");
    kill(r, when);
}

fn temporary_files(out: &Path) -> Vec<PathBuf> {
    std::fs::read_dir(out).map(|d| d.flatten().map(|e| e.path()).filter(|p| p.to_string_lossy().contains(".tmp-")).collect()).unwrap_or_default()
}

fn finish(args: &[&str]) {
    let o = memocc().args(args).output().unwrap();
    assert!(o.status.success(), "resumed run failed:\n{}", String::from_utf8_lossy(&o.stderr));
}

/// A small seeded generator for the kill delays (printed, so a failure can be rerun).
struct Delays(u64);

impl Delays {
    fn next(&mut self, max_ms: u64) -> Duration {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        Duration::from_millis((self.0 >> 33) % max_ms.max(1))
    }
}

fn assert_same_outputs(reference: &Path, resumed: &Path) {
    let what = format!("{} against {}", resumed.display(), reference.display());
    for file in ["semantic.npy", "steps.npy", "occupancy.npy", "map.ply", "mesh.ply"] {
        assert!(std::fs::read(reference.join(file)).unwrap() == std::fs::read(resumed.join(file)).unwrap(), "{file} differs: {what}");
    }
    let (shape, want) = read_npy::<f32>(&reference.join("confidence.npy")).unwrap();
    let (shape2, got) = read_npy::<f32>(&resumed.join("confidence.npy")).unwrap();
    assert_eq!(shape, shape2);
    let worst = want.iter().zip(&got).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    assert!(worst <= 1e-6, "confidence differs by {worst}: {what}");
    let summary = |dir: &Path| serde_json::from_str::<serde_json::Value>(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    let (s0, s1) = (summary(reference), summary(resumed));
    assert_eq!(s0["frames"], s1["frames"], "frame counts: {what}");
    assert!(s1["resumed_after"].as_u64().is_some_and(|n| n > 0 && n < 80), "resumed_after: {}", s1["resumed_after"]);
    assert!(!resumed.join("checkpoint.safetensors").exists(), "checkpoint left: {what}");
    assert!(temporary_files(resumed).is_empty(), "temporary files left: {what}");
}

#[test]
fn killed_runs_resume_to_the_uninterrupted_outputs() {
    let dir = fresh_dir("kills");
    let scene = dir.join("scene");
    ok(&["synth", "--seed", "5", "--frames", FRAMES, "--out", scene.to_str().unwrap()]);
    let seed = SystemTime::now().duration_since(SystemTime::UNIX_EPOCH).unwrap().as_nanos() as u64;
    eprintln!("kill delays seeded with {seed}");
    let mut delays = Delays(seed);
    let scene = scene.to_str().unwrap();
    for backend in ["gpu", "cpu"] {
        let reference = dir.join(format!("reference-{backend}"));
        ok(&["run", scene, "--out", reference.to_str().unwrap(), "--backend", backend, "--record-steps"]);

        // A: killed after the first checkpoint, then a resumed run killed in the middle of
        // writing a checkpoint, then one killed again after its next checkpoint.
        let out = dir.join(format!("a-{backend}"));
        let args = run_args(scene, out.to_str().unwrap(), backend);
        let start = SystemTime::now();
        after_checkpoint(spawn(&args, None), &out, SystemTime::UNIX_EPOCH, delays.next(100), "after the first checkpoint");
        assert!(modified(&out.join("checkpoint.safetensors")).unwrap() > start);
        during_checkpoint_write(spawn(&args, Some(1500)), &out, 1, "during a resumed run's second checkpoint write");
        let since = modified(&out.join("checkpoint.safetensors")).unwrap();
        after_checkpoint(spawn(&args, None), &out, since, delays.next(100), "after a resumed run's checkpoint");
        finish(&args);
        assert_same_outputs(&reference, &out);

        // B: killed in the middle of the first checkpoint write (nothing to resume from
        // but a torn temporary file), then at a random moment of the next run.
        let out = dir.join(format!("b-{backend}"));
        let args = run_args(scene, out.to_str().unwrap(), backend);
        during_checkpoint_write(spawn(&args, Some(1500)), &out, 0, "during the first checkpoint write");
        assert!(!out.join("checkpoint.safetensors").exists());
        after_checkpoint(spawn(&args, None), &out, SystemTime::UNIX_EPOCH, delays.next(150), "at a random moment after a start from scratch");
        finish(&args);
        assert_same_outputs(&reference, &out);

        // Resuming a finished scene does nothing; other settings are refused by name.
        let o = memocc().args(&args).output().unwrap();
        assert!(o.status.success() && String::from_utf8_lossy(&o.stderr).contains("finished earlier"));
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_checkpoint_of_other_settings_is_refused_by_name() {
    let dir = fresh_dir("settings");
    let scene = dir.join("scene");
    ok(&["synth", "--seed", "2", "--frames", "30", "--out", scene.to_str().unwrap()]);
    let (scene, out) = (scene.to_str().unwrap(), dir.join("out"));
    let args = run_args(scene, out.to_str().unwrap(), "cpu");
    after_checkpoint(spawn(&args, None), &out, SystemTime::UNIX_EPOCH, Duration::ZERO, "after the first checkpoint");
    let checkpoint = std::fs::read(out.join("checkpoint.safetensors")).unwrap();
    let o = memocc().args(&args).args(["--fusion", "mean"]).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("fusion") && err.contains("checkpoint"), "{err}");
    let o = memocc().args(run_args(scene, out.to_str().unwrap(), "gpu")).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("backend"), "{}", String::from_utf8_lossy(&o.stderr));
    // Refusals leave the checkpoint as it was; a corrupt one is refused, naming the file.
    assert!(std::fs::read(out.join("checkpoint.safetensors")).unwrap() == checkpoint);
    std::fs::write(out.join("checkpoint.safetensors"), &checkpoint[..checkpoint.len() / 3]).unwrap();
    let o = memocc().args(&args).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("checkpoint.safetensors") && err.contains("truncated"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_run_killed_after_its_bank_write_back_resumes_without_a_second_entry() {
    // The window between the scene's write-back into --bank and the checkpoint's removal:
    // the checkpoint is kept aside while a run finishes, then put back, as a kill there
    // would leave it. The resumed run writes the same entry again: the bank holds one,
    // equal to an uninterrupted run's, and the outputs are the same.
    let dir = fresh_dir("bank");
    let scene = dir.join("scene");
    ok(&["synth", "--seed", "4", "--frames", "40", "--out", scene.to_str().unwrap()]);
    let scene = scene.to_str().unwrap();
    let with_bank = |out: &Path, bank: &Path| {
        let mut a: Vec<String> = run_args(scene, out.to_str().unwrap(), "cpu").into_iter().map(String::from).collect();
        a.extend(["--bank".into(), bank.to_str().unwrap().into()]);
        a
    };
    let (reference, reference_bank) = (dir.join("reference"), dir.join("reference-bank.safetensors"));
    let args = with_bank(&reference, &reference_bank);
    ok(&args.iter().map(String::as_str).collect::<Vec<_>>());
    let (out, bank) = (dir.join("out"), dir.join("bank.safetensors"));
    let args = with_bank(&out, &bank);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let mut run = spawn(&args, None);
    let checkpoint = out.join("checkpoint.safetensors");
    let deadline = Instant::now() + Duration::from_secs(120);
    let mut kept = None;
    loop {
        if let Ok(bytes) = std::fs::read(&checkpoint) {
            if memocc_core::snapshot::Snapshot::from_bytes(&bytes, "copy").is_ok() {
                kept = Some(bytes);
            }
        }
        if let Some(status) = run.child.try_wait().unwrap() {
            assert!(status.success());
            break;
        }
        assert!(Instant::now() < deadline, "the run did not finish");
        std::thread::sleep(Duration::from_millis(20));
    }
    let kept = kept.expect("a checkpoint was seen");
    assert!(!checkpoint.exists() && memocc_core::bank::Bank::load(&bank).unwrap().len() == 1);
    std::fs::write(&checkpoint, kept).unwrap();
    finish(&args);
    let (want, got) = (memocc_core::bank::Bank::load(&reference_bank).unwrap(), memocc_core::bank::Bank::load(&bank).unwrap());
    assert_eq!(got.len(), 1, "the resumed write-back added a second entry");
    assert!(want.key(0) == got.key(0) && want.token(0).unwrap() == got.token(0).unwrap() && got.scene_id(0) == want.scene_id(0));
    for file in ["semantic.npy", "steps.npy"] {
        assert!(std::fs::read(reference.join(file)).unwrap() == std::fs::read(out.join(file)).unwrap(), "{file}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}


#[test]
fn a_requeued_scene_list_skips_the_finished_scenes_and_resumes_the_cut_one() {
    // A SLURM job over two scenes killed in the second: requeued with --resume, the
    // first (summary.json, no checkpoint) is left as it is and the second resumes.
    let dir = fresh_dir("list");
    let (a, b) = (dir.join("alpha"), dir.join("beta"));
    ok(&["synth", "--seed", "6", "--frames", "20", "--out", a.to_str().unwrap()]);
    ok(&["synth", "--seed", "7", "--frames", "60", "--out", b.to_str().unwrap()]);
    let list = dir.join("scenes.txt");
    std::fs::write(&list, format!("{}\n{}\n", a.display(), b.display())).unwrap();
    let out = dir.join("out");
    let args = ["run", "--scenes", list.to_str().unwrap(), "--out", out.to_str().unwrap(), "--backend", "cpu", "--checkpoint-every", "10", "--resume"];
    after_checkpoint(spawn(&args, None), &out.join("beta"), SystemTime::UNIX_EPOCH, Duration::ZERO, "in the second scene");
    let finished = std::fs::read(out.join("alpha/summary.json")).unwrap();
    let o = memocc().args(args).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success() && err.contains("finished earlier") && err.contains("resuming"), "{err}");
    assert!(std::fs::read(out.join("alpha/summary.json")).unwrap() == finished, "the finished scene was run again");
    let summary: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("beta/summary.json")).unwrap()).unwrap();
    assert!(summary["resumed_after"].as_u64().is_some_and(|n| n >= 10) && summary["frames"]["fused"] == 60, "{summary}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_lost_device_stops_the_run_keeps_its_checkpoint_and_a_resume_finishes_it() {
    // The test hook destroys the wgpu device after 25 fused frames, as a driver reset
    // would: the run stops with the reason, writes no output, and its checkpoint after
    // frame 20 stays; --resume on a fresh device ends with an uninterrupted run's outputs.
    if memocc_gpu::Context::headless().is_err() {
        panic!("no GPU adapter: this test needs lavapipe (mesa-vulkan-drivers), as .ci/run installs");
    }
    let dir = fresh_dir("lost");
    let scene = dir.join("scene");
    ok(&["synth", "--seed", "8", "--frames", "50", "--out", scene.to_str().unwrap()]);
    let scene = scene.to_str().unwrap();
    let reference = dir.join("reference");
    ok(&["run", scene, "--out", reference.to_str().unwrap(), "--backend", "gpu", "--record-steps"]);
    let out = dir.join("out");
    let args = run_args(scene, out.to_str().unwrap(), "gpu");
    let o = memocc().args(&args).env("MEMOCC_TEST_LOSE_DEVICE_AFTER", "25").output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("stopped working") && err.contains("--resume"), "{err}");
    let left: Vec<String> = std::fs::read_dir(&out).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    assert_eq!(left, ["checkpoint.safetensors"], "what the stopped run left");
    finish(&args);
    assert_same_outputs(&reference, &out);
    let summary: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["resumed_after"], 20);
    let _ = std::fs::remove_dir_all(&dir);
}
