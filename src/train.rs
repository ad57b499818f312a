//! `memocc train`: learn the gates (and optionally a head) by backpropagation through
//! time over sequences of frames (DESIGN.md section 8b; `memocc_core::train`).
//!
//! Data: scene folders with EmbodiedScan ground truth (`--scenes`, `--val`), or synthetic
//! rooms the command renders itself from seeds (`--synth-train`, `--synth-val`; each room's
//! label noise drawn from `--seg-noise` by its seed), cached under the work folder. Each
//! room is mapped once on the CPU twins to record every frame's lift output (no trained
//! parameter changes it); its frames are cut into sequences of `--seq` consecutive frames,
//! each starting from an empty memory, as MemOcc trains. Targets: the ground truth on the
//! voxels some frame of the room sees (free or the class); the loss counts the voxels a
//! step sees.

use std::ops::Range;
use std::path::{Path, PathBuf};

use anyhow::{bail, ensure, Context as _, Result};
use memocc_core::bank::{BankConfig, BankLayout};
use memocc_core::train::keys::{KeyModel, KeyRoom};
use memocc_core::train::{self, Adam, Checkpoint, Net, Sequence, Setup, Step, Variant};
use memocc_core::{ClassList, FusionMode, Head, WeightsKind};
use memocc_io::grid_file::GridFile;
use memocc_io::ground_truth::GroundTruth;
use memocc_io::scene_list::read_scene_list;
use memocc_io::{pictures, write_png, FrameFolder, SourceOptions};
use serde_json::json;

use crate::engine::decode_frames;
use crate::progress::bar;

#[derive(clap::Args)]
pub struct Args {
    /// Where the trained weights go (safetensors).
    #[arg(long)]
    out: PathBuf,
    /// Training scenes: a file listing scene folders, one per line.
    #[arg(long, conflicts_with = "synth_train")]
    scenes: Option<PathBuf>,
    /// Validation scenes, as --scenes.
    #[arg(long, conflicts_with = "synth_val")]
    val: Option<PathBuf>,
    /// Synthetic training rooms by seed, `FIRST..END` (END excluded).
    #[arg(long, default_value = "1000..1008")]
    synth_train: String,
    /// Synthetic validation rooms by seed.
    #[arg(long, default_value = "2000..2002")]
    synth_val: String,
    /// Frames per synthetic room.
    #[arg(long, default_value_t = 60)]
    frames: usize,
    /// Range of the synthetic rooms' label noise, `LOW,HIGH` (drawn per room).
    #[arg(long, default_value = "0.1,0.4")]
    seg_noise: String,
    /// Furniture groups each synthetic room moves halfway through its walk
    /// (`memocc synth --moves`): the frames before the move train on the room as it was.
    #[arg(long, default_value_t = 0)]
    synth_moves: usize,
    #[arg(long, default_value_t = 4)]
    epochs: u32,
    /// Frames per training sequence.
    #[arg(long, default_value_t = 10)]
    seq: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[arg(long, default_value_t = 0.01)]
    lr: f32,
    /// Extra loss weight of a voxel whose label the previous step got wrong (the
    /// voxels of the error propagation rate); 0: every seen voxel weighs the same.
    #[arg(long, default_value_t = 0.0)]
    relapse_weight: f32,
    /// The mode whose gates are trained: smec, smec-no-confidence, smec-write-only,
    /// smec-fixed-beta.
    #[arg(long, default_value = "smec")]
    fusion: String,
    /// Also train a classification head (Conv3d(C -> K+1, 1x1x1)), started as a scaled
    /// identity on the free and class channels.
    #[arg(long)]
    head: bool,
    /// Train with the long-term memory bank: each room's re-entry (the walk's last fifth)
    /// also trains warm-started from its first visit's token, as TGI starts it, and a
    /// learned key layer (lmeb.key.*) is fitted after the gates.
    #[arg(long)]
    bank: bool,
    /// Full-batch Adam steps of the key layer (with --bank).
    #[arg(long, default_value_t = 1000)]
    key_steps: u32,
    /// Continue from a checkpoint of this run (same settings).
    #[arg(long)]
    resume: Option<PathBuf>,
    /// Data cache, checkpoints, loss curve: default OUT's folder / OUT-training.
    #[arg(long)]
    work: Option<PathBuf>,
    #[command(flatten)]
    geometry: crate::engine::GeometryArgs,
}

/// Adam's step for the key layer's gains, offsets and bias (they start at 1, 0 and 0).
const KEY_LEARNING_RATE: f32 = 0.05;

fn seeds(text: &str, flag: &str) -> Result<Range<u64>> {
    let parsed = text.split_once("..").and_then(|(a, b)| Some(a.trim().parse().ok()?..b.trim().parse().ok()?));
    match parsed {
        Some(r) if !r.is_empty() => Ok(r),
        _ => bail!("{flag} '{text}': expected FIRST..END with FIRST < END"),
    }
}

/// The room of `seed` under `data`, rendered unless an earlier run left it there.
fn synth_room(data: &Path, seed: u64, frames: usize, noise: (f32, f32), moves: usize) -> Result<PathBuf> {
    let folder = data.join(format!("room-{seed}"));
    // Drawn from the seed alone (the first of `epoch_order`'s seeded shuffle of 0..1000,
    // as a share of the range), so a room's noise does not depend on the other rooms.
    let u = (train::epoch_order(1000, seed, 0)[0] as f32) / 1000.0;
    let seg_noise = noise.0 + (noise.1 - noise.0) * u;
    if let Ok(g) = GridFile::read(&folder.join("gt/grid.json")) {
        let generator = g.generator.unwrap_or_default();
        let same_moves = generator["moves"].as_u64().unwrap_or(0) == moves as u64;
        if same_moves && generator["seed"] == json!(seed) && generator["frames"] == json!(frames) && generator["seg_noise"].as_f64().is_some_and(|s| (s - seg_noise as f64).abs() < 1e-6) {
            return Ok(folder);
        }
    }
    let opts = memocc_synth::SynthOptions { seed, frames, seg_noise, moves, ..Default::default() };
    memocc_synth::generate(&opts, &folder, &|_, _| {}).with_context(|| format!("rendering synthetic room {seed}"))?;
    Ok(folder)
}

/// One scene's frames as the gates see them: every fused frame's lift output, and the
/// targets.
struct RecordedRoom {
    grid: memocc_core::GridSpec,
    channels: usize,
    steps: Vec<Step>,
    target: Vec<u16>,
    /// A scene whose objects move: the steps before the move, and the targets then.
    before: Option<(usize, Vec<u16>)>,
}

impl RecordedRoom {
    /// Steps `range`, from memory `h0`, against the scene as it is at their end.
    fn sequence(&self, range: std::ops::Range<usize>, h0: Vec<f32>) -> Sequence {
        let n = self.target.len();
        let target = match &self.before {
            Some((moved_at, before)) if range.end <= *moved_at => before,
            _ => &self.target,
        };
        Sequence { dims: self.grid.dims.map(|d| d as usize), channels: self.channels, steps: self.steps[range].to_vec(), target: target.clone(), h0, c0: vec![0.0; n] }
    }

    /// Consecutive `seq` frames from an empty memory (a last chunk of under half is dropped).
    fn cold_sequences(&self, seq: usize) -> Vec<Sequence> {
        let zeros = vec![0.0; self.channels * self.target.len()];
        (0..self.steps.len()).step_by(seq).map(|start| start..(start + seq).min(self.steps.len())).filter(|r| r.len() * 2 >= seq).map(|r| self.sequence(r, zeros.clone())).collect()
    }

    /// Where the walk comes back (as `memocc bank table7` re-enters): 4/5 of the way.
    fn revisit(&self) -> usize {
        self.steps.len() * 4 / 5
    }

    /// The re-entry, warm-started from the first visit's token as TGI does (None when the
    /// walk is too short to have both).
    fn warm_sequence(&self, seq: usize, layout: &BankLayout) -> Option<Sequence> {
        let revisit = self.revisit();
        if revisit == 0 || revisit == self.steps.len() {
            return None;
        }
        let h0 = train::warm_start(layout, &self.steps[..revisit], &self.steps[revisit], memocc_core::bank::DEFAULT_TAU_RET);
        Some(self.sequence(revisit..(revisit + seq).min(self.steps.len()), h0))
    }

    /// The room in the key layer's two folds: the first visit's scene key queried by the
    /// re-entry frames, and the walk's last 4/5 queried by its first 1/5.
    fn key_rooms(&self, layout: &BankLayout, model: &KeyModel) -> [KeyRoom; 2] {
        let pooled: Vec<Vec<f32>> = self.steps.iter().map(|s| train::keys::pooled_step(layout, s)).collect();
        let (cut, back) = (self.revisit(), self.steps.len() - self.revisit());
        [model.room(&pooled[..cut], &pooled[cut..]), model.room(&pooled[back..], &pooled[..back])]
    }
}

fn record_room(scene: &Path, args: &Args, classes: u32) -> Result<RecordedRoom> {
    let grid_file = GridFile::read(&scene.join("gt/grid.json")).with_context(|| format!("{}: a training scene needs gt/grid.json", scene.display()))?;
    let folder = FrameFolder::open(scene, &SourceOptions { labels: Some("label-pred".into()), ..Default::default() })?;
    let frames = decode_frames(&folder)?;
    let truth = GroundTruth::read(scene)?;
    ensure!(truth.grid == grid_file.grid(), "{}: the ground truth's grid differs from the scene's grid.json", scene.display());
    let mut config = grid_file.mapper_config(classes, crate::weights::prior(classes));
    args.geometry.apply(&mut config)?;
    let recorded = train::record_steps(&config, &frames)?;
    // Targets on the voxels some frame sees, free or the class.
    let seen = truth.masked(None);
    let target_of = |dense: &[u8]| -> Vec<u16> { dense.iter().zip(&seen).map(|(&t, &s)| if s == memocc_core::metrics::IGNORED { train::IGNORE } else { t as u16 }).collect() };
    let before = truth.before.as_ref().map(|(frame, dense)| (recorded[..(*frame).min(recorded.len())].iter().filter(|s| s.is_ok()).count(), target_of(dense)));
    let steps: Vec<Step> = recorded.into_iter().filter_map(|s| s.ok()).collect();
    Ok(RecordedRoom { grid: config.grid, channels: config.channels() as usize, steps, target: target_of(&truth.dense), before })
}

fn record_rooms(scenes: &[PathBuf], args: &Args, classes: u32, what: &str) -> Result<Vec<RecordedRoom>> {
    let progress = bar(scenes.len(), what);
    let rooms = scenes
        .iter()
        .map(|scene| {
            let room = record_room(scene, args, classes);
            progress.inc(1);
            room
        })
        .collect();
    progress.finish_and_clear();
    rooms
}

/// The rooms' training sequences: cold ones, and with the bank a warm re-entry per room.
fn sequences(rooms: &[RecordedRoom], args: &Args, layout: Option<&BankLayout>) -> Vec<Sequence> {
    let mut out: Vec<Sequence> = rooms.iter().flat_map(|r| r.cold_sequences(args.seq)).collect();
    if let Some(layout) = layout {
        out.extend(rooms.iter().filter_map(|r| r.warm_sequence(args.seq, layout)));
    }
    out
}

fn variant(fusion: FusionMode, fixed_beta: f32) -> Result<Variant> {
    Ok(match fusion {
        FusionMode::Smec => Variant::Smec,
        FusionMode::SmecNoConfidence => Variant::NoConfidence,
        FusionMode::SmecWriteOnly => Variant::WriteOnly,
        FusionMode::SmecFixedBeta => Variant::FixedBeta(fixed_beta),
        other => bail!("--fusion {other}: only the modes with learned gates train (smec, smec-no-confidence, smec-write-only, smec-fixed-beta)"),
    })
}

/// A head that starts as the evidence read as logits: 4 x identity on free and classes.
fn identity_head(channels: usize, classes: usize) -> Head {
    let mut w = vec![0.0; (classes + 1) * channels];
    for o in 0..=classes {
        w[o * channels + o] = 4.0;
    }
    Head { w, b: vec![0.0; classes + 1] }
}

pub fn run(args: Args) -> Result<()> {
    ensure!(args.seq >= 1, "--seq must be at least 1");
    ensure!(args.lr.is_finite() && args.lr > 0.0, "--lr must be positive");
    ensure!(args.relapse_weight.is_finite() && args.relapse_weight >= 0.0, "--relapse-weight must be finite and not negative");
    let noise: Vec<f32> = args.seg_noise.split(',').map(|t| t.trim().parse()).collect::<Result<_, _>>().map_err(|_| anyhow::anyhow!("--seg-noise '{}': expected LOW,HIGH", args.seg_noise))?;
    ensure!(noise.len() == 2 && (0.0..=1.0).contains(&noise[0]) && noise[0] <= noise[1] && noise[1] <= 1.0, "--seg-noise '{}': expected 0 <= LOW <= HIGH <= 1", args.seg_noise);
    let work = args.work.clone().unwrap_or_else(|| {
        let stem = args.out.file_stem().map_or("weights".into(), |s| s.to_string_lossy().into_owned());
        args.out.parent().unwrap_or(Path::new(".")).join(format!("{stem}-training"))
    });
    std::fs::create_dir_all(&work).with_context(|| format!("creating {}", work.display()))?;
    let classes = ClassList::embodiedscan().classes();
    let fusion: FusionMode = args.fusion.parse()?;
    let setup_variant = variant(fusion, memocc_core::MapperConfig::DEFAULT_FIXED_BETA)?;

    let (train_seeds, val_seeds) = (seeds(&args.synth_train, "--synth-train")?, seeds(&args.synth_val, "--synth-val")?);
    let rooms = |list: &Option<PathBuf>, seeds: &Range<u64>| -> Result<Vec<PathBuf>> {
        match list {
            Some(path) => Ok(read_scene_list(path)?),
            None => seeds.clone().map(|s| synth_room(&work.join("data"), s, args.frames, (noise[0], noise[1]), args.synth_moves)).collect(),
        }
    };
    let settings = json!({
        "train": args.scenes.as_ref().map_or(json!({ "synth_seeds": [train_seeds.start, train_seeds.end] }), |p| json!(p)),
        "val": args.val.as_ref().map_or(json!({ "synth_seeds": [val_seeds.start, val_seeds.end] }), |p| json!(p)),
        "frames": args.frames, "seg_noise": noise, "synth_moves": args.synth_moves, "seq": args.seq, "seed": args.seed, "lr": args.lr, "relapse_weight": (args.relapse_weight != 0.0).then_some(args.relapse_weight),
        "fusion": fusion.to_string(), "head": args.head, "bank": args.bank.then_some(args.key_steps), "geometry": args.geometry.geometry, "tsdf_voxel": args.geometry.tsdf_voxel,
        "synth_version": env!("CARGO_PKG_VERSION"),
    });
    eprintln!("preparing data in {}", work.display());
    let (train_scenes, val_scenes) = (rooms(&args.scenes, &train_seeds)?, rooms(&args.val, &val_seeds)?);
    let (train_rooms, val_rooms) = (record_rooms(&train_scenes, &args, classes, "recording train")?, record_rooms(&val_scenes, &args, classes, "recording val")?);
    let layout = match (args.bank, train_rooms.first()) {
        (true, Some(room)) => Some(BankLayout::new(room.grid, room.channels as u32, &BankConfig::default())?),
        _ => None,
    };
    let train_set = sequences(&train_rooms, &args, layout.as_ref());
    let val_set = sequences(&val_rooms, &args, layout.as_ref());
    ensure!(!train_set.is_empty(), "no training sequence of at least {} frames in {} rooms", args.seq.div_ceil(2), train_rooms.len());

    let base = crate::weights::prior(classes);
    let (mut weights, mut adam, first_epoch, mut history) = match &args.resume {
        Some(path) => {
            let ck = Checkpoint::load(path)?;
            ck.check_settings(&settings, &path.display().to_string())?;
            (ck.weights, ck.adam, ck.epoch, ck.history)
        }
        None => {
            let mut w = base.clone();
            if args.head {
                w.head = Some(identity_head(w.channels, classes as usize));
            }
            let parameters = Net::<f32>::from_weights(&w).flat().len();
            (w, Adam::new(parameters, args.lr), 0, Vec::new())
        }
    };
    let setup = Setup { variant: setup_variant, tau: weights.meta.tau, c_max: weights.meta.c_max, relapse_weight: args.relapse_weight };
    let mut net = Net::<f32>::from_weights(&weights);
    println!("training {fusion} on {} sequences of {} rooms ({} validation sequences of {} rooms), {} parameters", train_set.len(), train_rooms.len(), val_set.len(), val_rooms.len(), net.flat().len());
    if first_epoch == 0 {
        // Epoch 0 of the history: the starting weights.
        let validation = if val_set.is_empty() { None } else { Some(train::validate(&net, &setup, &val_set, classes)?) };
        if let Some((loss, miou)) = validation {
            println!("  before training: val loss {loss:.4}, val mIoU {miou:.4}");
        }
        history.push(train::epoch_record(0, None, validation));
    }
    for epoch in first_epoch..args.epochs {
        // The bar shows the last sequence's loss and the last validation's mIoU.
        let last_miou = history.last().and_then(|h| h["val_miou"].as_f64()).map_or(String::new(), |m| format!(", val mIoU {m:.3}"));
        let progress = bar(train_set.len(), &format!("epoch {}/{}", epoch + 1, args.epochs));
        let train_loss = train::train_epoch(&mut net, &mut adam, &setup, &train_set, args.seed, epoch, |done, loss| {
            progress.set_position(done as u64);
            progress.set_message(format!("epoch {}/{} loss {loss:.3}{last_miou}", epoch + 1, args.epochs));
        });
        progress.finish_and_clear();
        let validation = if val_set.is_empty() { None } else { Some(train::validate(&net, &setup, &val_set, classes)?) };
        history.push(train::epoch_record(epoch + 1, Some(train_loss), validation));
        println!("  epoch {}: train loss {train_loss:.4}{}", epoch + 1, validation.map_or(String::new(), |(l, m)| format!(", val loss {l:.4}, val mIoU {m:.4}")));
        weights = net.to_weights(&base);
        let checkpoint = Checkpoint { weights: weights.clone(), adam: adam.clone(), epoch: epoch + 1, settings: settings.clone(), history: history.clone() };
        checkpoint.save(&work.join(format!("checkpoint-{:03}.safetensors", epoch + 1)))?;
        write_loss_curve(&work.join("loss.png"), &history)?;
    }
    if let Some(layout) = &layout {
        weights.key = Some(train_key_layer(layout, &train_rooms, &val_rooms, args.key_steps, &mut history)?);
    }
    weights.meta.kind = WeightsKind::Trained;
    weights.meta.description = format!("trained by `memocc {}`; settings {settings}", std::env::args().skip(1).collect::<Vec<_>>().join(" "));
    weights.save(&args.out)?;
    memocc_io::write_bytes(&work.join("training.json"), serde_json::to_string_pretty(&json!({ "settings": settings, "history": history }))?.as_bytes())?;
    println!("wrote {} (and checkpoints, loss.png, training.json in {})", args.out.display(), work.display());
    Ok(())
}

/// Fit the key layer on the training rooms' two folds, reporting retrieval (right room
/// nearest, and a hit at the default threshold) on the training and validation re-entries
/// before and after; recorded in the history. Returns the kept model's layer.
fn train_key_layer(layout: &BankLayout, train_rooms: &[RecordedRoom], val_rooms: &[RecordedRoom], steps: u32, history: &mut Vec<serde_json::Value>) -> Result<memocc_core::KeyWeights> {
    let mut model = KeyModel::new(layout.projection(None)?, layout.channels as usize);
    let folds = |rooms: &[RecordedRoom]| -> [Vec<KeyRoom>; 2] {
        let both: Vec<[KeyRoom; 2]> = rooms.iter().map(|r| r.key_rooms(layout, &model)).collect();
        [0, 1].map(|f| both.iter().map(|b| b[f].clone()).collect())
    };
    let (train_folds, val_folds) = (folds(train_rooms), folds(val_rooms));
    let threshold = memocc_core::bank::DEFAULT_THRESHOLD as f64;
    let report = |model: &KeyModel, when: &str| {
        let line = |name: &str, rooms: &[KeyRoom]| {
            let (right, hits, queries) = train::keys::retrieval(model, rooms, threshold);
            format!("{name}: {right}/{queries} right room nearest, {hits} hits")
        };
        println!("  keys {when}: {}; {}", line("train re-entries", &train_folds[0]), line("val re-entries", &val_folds[0]));
        serde_json::json!({ "when": when, "train": train::keys::retrieval(model, &train_folds[0], threshold), "val": train::keys::retrieval(model, &val_folds[0], threshold) })
    };
    let before = report(&model, "before training");
    let progress = bar(steps as usize, "key layer");
    // The hinge loss moves in jumps; keep the model that retrieves best on the training
    // re-entries, checked every 25 steps (the first such on a tie).
    let mut best = (train::keys::retrieval(&model, &train_folds[0], threshold).1, 0, model.clone());
    let loss = train::keys::train_keys(&mut model, &train_folds, &train::keys::KeyLoss::default(), steps, KEY_LEARNING_RATE, |i, loss, m| {
        progress.set_position(i as u64);
        progress.set_message(format!("key layer loss {loss:.3}, best {} hits", best.0));
        if i % 25 == 0 {
            let hits = train::keys::retrieval(m, &train_folds[0], threshold).1;
            if hits > best.0 {
                best = (hits, i, m.clone());
            }
        }
    });
    progress.finish_and_clear();
    let (_, best_step, model) = best;
    let after = report(&model, "after training");
    history.push(json!({ "key_layer": { "steps": steps, "last_loss": loss, "kept_step": best_step, "retrieval (right, hits, queries)": [before, after] } }));
    Ok(model.to_weights())
}

/// Losses relative to the largest one (the plot's axis is 0..1), and the validation mIoU,
/// per trained epoch (x = 0 is the first).
fn write_loss_curve(path: &Path, history: &[serde_json::Value]) -> Result<()> {
    let series = |key: &str| -> Vec<f64> { history.iter().filter(|h| h["epoch"].as_u64() > Some(0)).filter_map(|h| h[key].as_f64()).collect() };
    let largest = series("train_loss").into_iter().chain(series("val_loss")).fold(1e-12, f64::max);
    let relative = |key: &str| series(key).into_iter().map(|v| v / largest).collect::<Vec<_>>();
    let lines: Vec<(String, Vec<f64>)> = [("train loss".to_string(), relative("train_loss")), ("validation loss".to_string(), relative("val_loss")), ("validation mIoU".to_string(), series("val_miou"))]
        .into_iter()
        .filter(|(_, v)| !v.is_empty())
        .collect();
    write_png(path, &pictures::line_plot("memocc train, per epoch", "loss / largest loss; mIoU", &lines))?;
    Ok(())
}
