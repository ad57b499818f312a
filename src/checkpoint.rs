//! Resumable runs: `memocc run --checkpoint-every N` saves, every N frames of the
//! order (fused or skipped), `OUT/checkpoint.safetensors`: the mapper's snapshot
//! (`memocc_core::snapshot`: every layer, raw, and the bank session), the frame loop's
//! progress (position, fused and skipped frames, waits), the trajectory and the steps
//! recorded so far, and the run's settings. It is written under a temporary name,
//! fsynced and renamed (`memocc_core::atomic`), so a kill at any moment leaves the
//! previous checkpoint or the new one, never a torn file. `--resume` continues from it
//! when it is there (and starts afresh when it is not), refusing a checkpoint made with
//! other settings (and one of another memocc build, whose configuration digest differs);
//! the outputs are those an uninterrupted run writes. The checkpoint is removed once the
//! scene's outputs are all written.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{bail, Context as _, Result};
use memocc_core::snapshot::{Array, Snapshot};
use memocc_gpu::Mapper;
use serde_json::Value;

use crate::frames::FrameLoop;

pub const FILE: &str = "checkpoint.safetensors";

/// Test hook: pause this many milliseconds halfway through writing each checkpoint's
/// temporary file, after saying so on stderr (the kill test stops the run there).
const PAUSE_ENV: &str = "MEMOCC_TEST_CHECKPOINT_PAUSE_MS";

/// What a run carries from one frame to the next besides the mapper and the frame loop.
#[derive(Default)]
pub struct RunProgress {
    pub trajectory: Vec<[f32; 3]>,
    pub steps: Vec<u8>,
    pub fusing: Duration,
}

pub struct Checkpoints {
    pub path: PathBuf,
    /// Positions of the order between checkpoints; None: resume only.
    every: Option<usize>,
    /// What the run was started with; a resume must match it.
    settings: Value,
}

impl Checkpoints {
    pub fn new(out: &Path, every: Option<usize>, settings: Value) -> Result<Checkpoints> {
        if every == Some(0) {
            bail!("--checkpoint-every 0: give a number of frames of at least 1");
        }
        Ok(Checkpoints { path: out.join(FILE), every, settings })
    }

    /// After `frames.done` positions: save when one is due (not after the last
    /// position: the outputs follow at once). A save that fails (a full disk) is said
    /// on stderr and the run goes on; the previous checkpoint stays as it was.
    pub fn after_frame(&self, mapper: &mut dyn Mapper, frames: &FrameLoop, progress: &mut RunProgress) {
        match self.every {
            Some(every) if frames.done.is_multiple_of(every) && frames.done < frames.read => {
                if let Err(e) = self.save(mapper, frames, progress) {
                    eprintln!("warning: checkpoint after {} frames not saved: {e:#}", frames.done);
                }
            }
            _ => {}
        }
    }

    fn save(&self, mapper: &mut dyn Mapper, frames: &FrameLoop, progress: &mut RunProgress) -> Result<()> {
        // Requested label snapshots first: the mapper's snapshot refuses pending ones.
        while let Some(labels) = mapper.next_labels(true)? {
            progress.steps.extend(labels);
        }
        let mut s = mapper.snapshot()?;
        s.set("run.settings", &self.settings);
        s.set("run.frames", frames);
        s.set("run.fusing", progress.fusing);
        s.put("run.trajectory", Array::F32(progress.trajectory.concat()));
        s.put("run.steps", Array::U8(progress.steps.clone()));
        let bytes = s.to_bytes();
        if let Some(dir) = self.path.parent() {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        let pause = std::env::var(PAUSE_ENV).ok().and_then(|ms| ms.parse().ok()).map(Duration::from_millis);
        memocc_core::atomic::replace_file(&self.path, |tmp| {
            use std::io::Write;
            let mut f = std::fs::File::create(tmp)?;
            let (head, tail) = bytes.split_at(bytes.len() / 2);
            f.write_all(head)?;
            if let Some(pause) = pause {
                f.flush()?;
                eprintln!("checkpoint write paused ({PAUSE_ENV})");
                std::thread::sleep(pause);
            }
            f.write_all(tail)?;
            f.sync_all()
        })?;
        Ok(())
    }

    /// The checkpoint to resume from, put back into `mapper` (made for the same scene
    /// and settings, its bank attached): the progress it holds. None when there is none.
    /// Temporary files of a write that was cut short are removed.
    pub fn resume(&self, mapper: &mut dyn Mapper) -> Result<Option<(FrameLoop, RunProgress)>> {
        self.remove_torn_writes()?;
        if !self.path.exists() {
            return Ok(None);
        }
        let mut s = Snapshot::load(&self.path)?;
        let origin = self.path.display().to_string();
        let had: Value = s.get("run.settings")?;
        if let Some(key) = first_difference(&had, &self.settings) {
            bail!("checkpoint {origin}: made with {key} = {}, this run has {key} = {}; resume with the same settings, or remove the checkpoint to start afresh", had[&key], self.settings[&key]);
        }
        let frames: FrameLoop = s.get("run.frames")?;
        let fusing: Duration = s.get("run.fusing")?;
        let trajectory = s.take_f32("run.trajectory", Some(3 * frames.fused()))?.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect();
        let steps = s.take_u8("run.steps", None)?;
        if frames.done > frames.read || frames.fused() + frames.skipped.len() != frames.done {
            bail!("checkpoint {origin}: {} frames done of {} ({} fused, {} skipped) do not add up", frames.done, frames.read, frames.fused(), frames.skipped.len());
        }
        mapper.restore(s).with_context(|| format!("resuming from {origin}"))?;
        Ok(Some((frames, RunProgress { trajectory, steps, fusing })))
    }

    /// The scene is finished and its outputs written.
    pub fn finish(&self) -> Result<()> {
        match std::fs::remove_file(&self.path) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(e).with_context(|| format!("removing {}", self.path.display())),
            _ => Ok(()),
        }
    }

    /// `checkpoint.safetensors.tmp-*` left by a write that was killed.
    fn remove_torn_writes(&self) -> Result<()> {
        let (Some(dir), Some(name)) = (self.path.parent(), self.path.file_name()) else { return Ok(()) };
        let prefix = format!("{}.tmp-", name.to_string_lossy());
        let Ok(entries) = std::fs::read_dir(dir) else { return Ok(()) };
        for entry in entries.flatten() {
            if entry.file_name().to_string_lossy().starts_with(&prefix) {
                std::fs::remove_file(entry.path()).with_context(|| format!("removing {}", entry.path().display()))?;
            }
        }
        Ok(())
    }
}

/// The first key whose value differs between two JSON objects.
fn first_difference(had: &Value, now: &Value) -> Option<String> {
    let (Some(had), Some(now)) = (had.as_object(), now.as_object()) else {
        return (had != now).then(|| "settings".to_string());
    };
    had.keys().chain(now.keys()).find(|k| had.get(*k) != now.get(*k)).cloned()
}
