//! `memocc bank table7`: the paper's Table VII experiment (TGI, w/o TGI, Neg-TGI) on
//! memocc-synth rooms.
//!
//! Each room is one `memocc_synth::generate` scene (its seed picks the room, the walk
//! and the noise; labels are `label-pred/`, the segmentation-noise images). The walk
//! goes about 1.3 times round the room, so its last frames come back to where it
//! started: frames `0..revisit` are the first visit, mapped and written into one bank
//! shared by all rooms; frames `revisit..revisit + first` are the re-entry, mapped
//! three ways on the same decoded frames:
//! - w/o TGI: a fresh start;
//! - TGI: retrieve at the first re-entry frame, warm-start on a hit (delta, tau_ret);
//! - Neg-TGI: warm-start from the least similar entry, always: another room's token.
//!
//! The score after each re-entry frame t is the EmbodiedScan occupancy mIoU (geometry
//! entry included) over the union of the visibility masks of the re-entry frames so
//! far, counts summed over the rooms; the table shows each step and their mean. With
//! several `--seeds` (each a new set of rooms, walks and noise) it shows the mean over
//! seeds, their standard deviation, and the margins between the settings per seed.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{bail, Context as _, Result};
use memocc_core::bank::{Bank, BankConfig, BankLayout, BankSession, RecallMode, RecallOptions};
use memocc_core::metrics::OccupancyCounts;
use memocc_core::{ClassList, FusionMode, MapperConfig};
use memocc_io::grid_file::GridFile;
use memocc_io::ground_truth::GroundTruth;
use memocc_io::{FrameFolder, SourceOptions};
use serde_json::json;

use crate::engine::{decode_frames, Backend};
use crate::progress::bar;

#[derive(clap::Args)]
pub struct Args {
    #[arg(long, default_value_t = 8)]
    rooms: usize,
    /// Frames of each room's walk.
    #[arg(long, default_value_t = 40)]
    frames: usize,
    /// First frame of the re-entry (default: 4/5 of the walk, back near its start).
    #[arg(long)]
    revisit: Option<usize>,
    /// Re-entry frames scored.
    #[arg(long, default_value_t = 4)]
    first: usize,
    #[arg(long, default_value = "smec")]
    fusion: String,
    /// A weights file, or `prior`; default: the shipped trained weights (their learned
    /// key layer, if any, makes the bank's keys).
    #[arg(long)]
    weights: Option<String>,
    #[arg(long, default_value_t = memocc_core::bank::DEFAULT_TAU_RET)]
    tgi_tau: f32,
    #[arg(long, default_value_t = memocc_core::bank::DEFAULT_THRESHOLD)]
    bank_threshold: f32,
    /// Token pooling X,Y,Z (voxels per token cell).
    #[arg(long, default_value = "4,4,4")]
    token_factor: String,
    /// Share of labelled pixels the label-pred/ images get wrong.
    #[arg(long, default_value_t = 0.25)]
    seg_noise: f32,
    /// Room r of seed s is memocc-synth seed `s * 100 + r`; one experiment per seed,
    /// `A,B,...` or `FIRST..END`.
    #[arg(long, default_value = "1")]
    seeds: String,
    #[arg(long, default_value_t = 320)]
    width: u32,
    #[arg(long, default_value_t = 240)]
    height: u32,
    #[arg(long)]
    backend: Option<String>,
    /// Keep the generated rooms in this folder, as seed-S/room-R (default: a temporary
    /// one, removed).
    #[arg(long)]
    keep: Option<PathBuf>,
    /// Also write the table as FILE.md and FILE.json.
    #[arg(long)]
    out: Option<PathBuf>,
}

const SETTINGS: [&str; 3] = ["w/o TGI (fresh start)", "TGI (retrieved token)", "Neg-TGI (mismatched token)"];

struct Scene {
    frames: Vec<memocc_core::Frame>,
    truth: GroundTruth,
    config: MapperConfig,
}

fn make_room(args: &Args, seed: u64, r: usize, dir: &std::path::Path, classes: &ClassList) -> Result<Scene> {
    let opts = memocc_synth::SynthOptions { seed: seed * 100 + r as u64, frames: args.frames, seg_noise: args.seg_noise, width: args.width, height: args.height, ..Default::default() };
    memocc_synth::generate(&opts, dir, &|_, _| {})?;
    let grid_file = GridFile::read(&dir.join("gt/grid.json"))?;
    let folder = FrameFolder::open(dir, &SourceOptions { labels: Some("label-pred".into()), ..Default::default() })?;
    let fusion = args.fusion.parse::<FusionMode>()?;
    let mut config = grid_file.mapper_config(classes.classes(), crate::weights::choose(args.weights.as_deref(), fusion, classes.classes(), false)?);
    config.fusion = fusion;
    Ok(Scene { frames: decode_frames(&folder)?, truth: GroundTruth::read(dir)?, config })
}

/// One seed's experiment: mIoU per setting and step, and what retrieval found.
struct Outcome {
    miou: Vec<Vec<f64>>,
    hits: usize,
    /// Hits on the right room.
    correct: usize,
    /// Re-entries whose nearest entry is the right room (hit or not).
    nearest_right: usize,
    similarities: Vec<f32>,
}

fn parse_seeds(text: &str) -> Result<Vec<u64>> {
    let seeds: Option<Vec<u64>> = match text.split_once("..") {
        Some((a, b)) => a.trim().parse().ok().zip(b.trim().parse().ok()).map(|(a, b): (u64, u64)| (a..b).collect()),
        None => text.split(',').map(|t| t.trim().parse().ok()).collect(),
    };
    seeds.filter(|s| !s.is_empty()).with_context(|| format!("--seeds '{text}': expected A,B,... or FIRST..END"))
}

fn run_seed(args: &Args, seed: u64, root: &std::path::Path, revisit: usize, backend: &Backend, classes: &ClassList) -> Result<Outcome> {
    let work = root.join(format!("seed-{seed}"));
    let progress = bar(args.rooms, &format!("seed {seed}: generating rooms"));
    let scenes: Vec<Scene> = (0..args.rooms)
        .map(|r| {
            let s = make_room(args, seed, r, &work.join(format!("room-{r}")), classes).with_context(|| format!("seed {seed}, room {r}"));
            progress.inc(1);
            s
        })
        .collect::<Result<_>>()?;
    progress.finish_and_clear();
    if args.keep.is_none() {
        let _ = std::fs::remove_dir_all(&work);
    }
    let config0 = &scenes.first().context("--rooms must be at least 1")?.config;
    let token_factor = crate::bank::triple(&args.token_factor, "--token-factor")?;
    let learned_key = config0.weights.key.as_ref();
    let bank_config = BankConfig { threshold: args.bank_threshold, tau_ret: args.tgi_tau, token_factor, ..Default::default() }.with_learned_key(learned_key);
    let layout = BankLayout::new(config0.grid, config0.channels(), &bank_config)?;
    let recall = |mode| RecallOptions { mode, ..RecallOptions::from_config(&bank_config) };

    // First visits, written into one bank (each from an empty snapshot: no warm start).
    let mut bank = Bank::new(layout.clone(), bank_config.capacity);
    let empty = Arc::new(Bank::new(layout.clone(), bank_config.capacity));
    let progress = bar(args.rooms * (revisit + 3 * args.first), &format!("seed {seed}: mapping"));
    for (r, scene) in scenes.iter().enumerate() {
        let mut mapper = backend.mapper(&scene.config)?;
        mapper.attach_bank(BankSession::new(empty.clone(), &layout, recall(RecallMode::Nearest), learned_key)?)?;
        for frame in &scene.frames[..revisit] {
            mapper.integrate(frame)?;
            progress.inc(1);
        }
        let mut memory = mapper.finish_scene()?.with_context(|| format!("room {r}: the first visit saw nothing"))?;
        memory.scene_id = format!("room-{r}");
        memory.apply(&mut bank)?;
    }
    let bank = Arc::new(bank);

    // Re-entries, three ways each.
    let steps = args.first;
    let mut counts: Vec<Vec<OccupancyCounts>> = (0..3).map(|_| (0..steps).map(|_| OccupancyCounts::new(classes.classes())).collect()).collect();
    let mut out = Outcome { miou: Vec::new(), hits: 0, correct: 0, nearest_right: 0, similarities: Vec::new() };
    for (r, scene) in scenes.iter().enumerate() {
        let own = format!("room-{r}");
        for (s, setting) in [None, Some(RecallMode::Nearest), Some(RecallMode::Mismatched)].into_iter().enumerate() {
            let mut mapper = backend.mapper(&scene.config)?;
            if let Some(mode) = setting {
                mapper.attach_bank(BankSession::new(bank.clone(), &layout, recall(mode), learned_key)?)?;
            }
            for t in 0..steps {
                mapper.integrate(&scene.frames[revisit + t])?;
                progress.inc(1);
                if t == 0 && setting == Some(RecallMode::Nearest) {
                    let rec = mapper.bank_recall().context("retrieval runs at the first frame")?;
                    out.similarities.push(rec.nearest.as_ref().map_or(f32::NAN, |h| h.similarity));
                    out.nearest_right += rec.nearest.as_ref().is_some_and(|h| bank.scene_id(h.entry) == own) as usize;
                    out.hits += rec.used.is_some() as usize;
                    out.correct += (rec.used_scene.as_deref() == Some(own.as_str())) as usize;
                }
                mapper.request_labels(); // read back while the next steps run
            }
            for (t, step_counts) in counts[s].iter_mut().enumerate() {
                let labels = mapper.next_labels(true)?.context("one label readback per step")?;
                let seen: Vec<usize> = (revisit..=revisit + t).collect();
                step_counts.add(&scene.truth.masked(Some(&seen)), &labels)?;
            }
        }
    }
    progress.finish_and_clear();
    out.miou = counts.iter().map(|per_step| per_step.iter().map(|c| c.mean_iou()).collect()).collect();
    Ok(out)
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// Sample standard deviation (0 for one value).
fn spread(v: &[f64]) -> f64 {
    if v.len() < 2 {
        return 0.0;
    }
    let m = mean(v);
    (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
}

pub fn run(args: Args) -> Result<()> {
    let revisit = args.revisit.unwrap_or(args.frames * 4 / 5);
    if revisit == 0 || revisit + args.first > args.frames || args.first == 0 {
        bail!("--revisit {revisit} + --first {} must fit in --frames {} after at least one first-visit frame", args.first, args.frames);
    }
    let seeds = parse_seeds(&args.seeds)?;
    let backend = Backend::pick(args.backend.as_deref())?;
    let classes = ClassList::embodiedscan();
    let root = args.keep.clone().unwrap_or_else(|| std::env::temp_dir().join(format!("memocc-table7-{}", std::process::id())));
    let outcomes: Result<Vec<Outcome>> = seeds.iter().map(|&seed| run_seed(&args, seed, &root, revisit, &backend, &classes)).collect();
    if args.keep.is_none() {
        let _ = std::fs::remove_dir_all(&root);
    }
    let outcomes = outcomes?;

    let steps = args.first;
    // Per setting: the mean over steps, one value per seed (in 0..100).
    let per_seed: Vec<Vec<f64>> = (0..3).map(|s| outcomes.iter().map(|o| 100.0 * mean(&o.miou[s])).collect()).collect();
    let step_means: Vec<Vec<f64>> = (0..3).map(|s| (0..steps).map(|t| 100.0 * mean(&outcomes.iter().map(|o| o.miou[s][t]).collect::<Vec<_>>())).collect()).collect();
    let fusion: FusionMode = args.fusion.parse()?;
    let seed_text = if seeds.len() == 1 { format!("seed {}", seeds[0]) } else { format!("{} seeds ({})", seeds.len(), args.seeds) };
    let title = format!(
        "Table VII (memocc-synth): {} rooms x {seed_text}, re-entered at frame {revisit} of {}, mIoU over the first {steps} frames ({fusion}, tau_ret {}, delta {}, tokens pooled by {}, label-pred at seg noise {}, {})",
        args.rooms, args.frames, args.tgi_tau, args.bank_threshold, args.token_factor, args.seg_noise, backend.describe()
    );
    let heads: String = (1..=steps).map(|t| format!(" step {t} |")).collect();
    let mut md = format!("{title}\n\n| setting | mIoU (mean of steps 1..{steps}) | sd over seeds |{heads}\n|---|---|---|{}\n", "---|".repeat(steps));
    for (s, name) in SETTINGS.iter().enumerate() {
        let cells: String = step_means[s].iter().map(|m| format!(" {m:.2} |")).collect();
        md += &format!("| {name} | {:.2} | {:.2} |{cells}\n", mean(&per_seed[s]), spread(&per_seed[s]));
    }
    if seeds.len() > 1 {
        for (name, a, b) in [("TGI - w/o TGI", 1, 0), ("w/o TGI - Neg-TGI", 0, 2)] {
            let margins: Vec<f64> = per_seed[a].iter().zip(&per_seed[b]).map(|(x, y)| x - y).collect();
            md += &format!("\n{name}: {:+.2} (sd {:.2} over seeds; per seed {})", mean(&margins), spread(&margins), margins.iter().map(|m| format!("{m:+.2}")).collect::<Vec<_>>().join(", "));
        }
        md += "\n";
    }
    let total = |f: fn(&Outcome) -> usize| outcomes.iter().map(f).sum::<usize>();
    let sims: Vec<f32> = outcomes.iter().flat_map(|o| o.similarities.iter().copied()).collect();
    let finite: Vec<f32> = sims.iter().copied().filter(|s| s.is_finite()).collect();
    md += &format!(
        "\nTGI retrieval at the first re-entry frame: the right room nearest for {} of {} re-entries, {} hits (similarity >= {}), {} of them the right room; nearest similarity min {:.3}, mean {:.3}\n",
        total(|o| o.nearest_right),
        sims.len(),
        total(|o| o.hits),
        args.bank_threshold,
        total(|o| o.correct),
        finite.iter().copied().fold(f32::INFINITY, f32::min),
        finite.iter().sum::<f32>() / finite.len().max(1) as f32
    );
    println!("{md}");
    if let Some(out) = &args.out {
        memocc_io::write_bytes(&out.with_extension("md"), md.as_bytes())?;
        let rows: Vec<_> = SETTINGS.iter().enumerate().map(|(s, name)| json!({ "setting": name, "miou_mean": mean(&per_seed[s]) / 100.0, "miou_sd_over_seeds": spread(&per_seed[s]) / 100.0, "miou_per_seed": per_seed[s].iter().map(|m| m / 100.0).collect::<Vec<_>>(), "miou_per_step": step_means[s].iter().map(|m| m / 100.0).collect::<Vec<_>>() })).collect();
        let retrieval = json!({ "nearest_right": total(|o| o.nearest_right), "hits": total(|o| o.hits), "correct_room": total(|o| o.correct), "similarities": sims });
        let summary = json!({ "title": title, "seeds": seeds, "rows": rows, "retrieval": retrieval });
        memocc_io::write_bytes(&out.with_extension("json"), serde_json::to_string_pretty(&summary)?.as_bytes())?;
    }
    Ok(())
}
