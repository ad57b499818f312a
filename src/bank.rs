//! The long-term memory bank in the CLI: the `--bank` options of `memocc run` and the
//! `memocc bank` commands (list, show, remove, compact, bench, table7).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context as _, Result};
use memocc_core::bank::keys;
use memocc_core::bank::{file, Bank, BankConfig, BankLayout, BankSession, RecallOptions};
use memocc_core::{GridSpec, MapperConfig};

use crate::engine::Mapper;

/// `memocc run` options of the bank (docs/ARCHITECTURE.md section 5).
#[derive(clap::Args, Clone, Debug)]
pub struct RunBankArgs {
    /// A long-term memory bank (safetensors): each scene's first frame retrieves from it
    /// and warm-starts on a hit; each scene is written back when it ends. Created if
    /// absent; updated under a file lock, so parallel runs may share it.
    #[arg(long)]
    pub bank: Option<PathBuf>,
    /// Retrieve and warm-start, but leave the bank file as it is (no write-back, no
    /// refreshed stamp).
    #[arg(long, requires = "bank")]
    pub no_bank_write: bool,
    /// tau_ret of the warm start h_init = (1 - tau) x_0 + tau F_D(m).
    #[arg(long, default_value_t = memocc_core::bank::DEFAULT_TAU_RET, requires = "bank")]
    pub tgi_tau: f32,
    /// delta: retrieval hits when the best cosine similarity is at least this.
    #[arg(long, default_value_t = memocc_core::bank::DEFAULT_THRESHOLD, requires = "bank")]
    pub bank_threshold: f32,
    /// Entries kept (least recently used overwritten past it). Default: the bank's own,
    /// 300 for a new bank; a smaller value evicts at the next write-back.
    #[arg(long, requires = "bank")]
    pub bank_capacity: Option<usize>,
    /// Key cells `X,Y,Z` of a new bank (default 4,4,2); an existing bank keeps its own.
    #[arg(long, requires = "bank")]
    pub bank_key_cells: Option<String>,
    /// Token pooling `X,Y,Z` voxels per cell of a new bank (default 4,4,4).
    #[arg(long, requires = "bank")]
    pub bank_token_factor: Option<String>,
}

pub fn triple(text: &str, what: &str) -> Result<[u32; 3]> {
    let v: Vec<u32> = text.split(',').map(|t| t.trim().parse()).collect::<Result<_, _>>().with_context(|| format!("{what} '{text}': expected X,Y,Z"))?;
    v.try_into().map_err(|_| anyhow::anyhow!("{what} '{text}': expected three numbers X,Y,Z"))
}

/// One scene's use of the bank: a snapshot to retrieve from, and where to write back.
pub struct SceneBank {
    path: PathBuf,
    snapshot: Arc<Bank>,
    layout: BankLayout,
    capacity: Option<usize>,
    options: RecallOptions,
    learned_key: Option<memocc_core::weights::KeyWeights>,
    write: bool,
}

impl SceneBank {
    /// The bank of `args` for a mapper with `config`, or None without `--bank`.
    pub fn open(args: &RunBankArgs, config: &MapperConfig) -> Result<Option<SceneBank>> {
        let Some(path) = &args.bank else { return Ok(None) };
        // The mode first: its refusal says more than a key projection's would.
        memocc_core::bank::check_mode(config.fusion)?;
        let existing = if path.exists() { Some(Bank::load(path)?) } else { None };
        // A new bank takes the weights' learned key layer when they carry one; an existing
        // bank keeps the keys it was made with (and refuses weights without its layer).
        let learned_key = config.weights.key.clone();
        let mut bank_config = BankConfig { threshold: args.bank_threshold, tau_ret: args.tgi_tau, ..Default::default() }.with_learned_key(learned_key.as_ref());
        if let Some(b) = &existing {
            let l = b.layout();
            (bank_config.key_cells, bank_config.key_dim, bank_config.key_source, bank_config.token_factor) = (l.key_cells, l.key_dim, l.key_source, l.token_factor);
        }
        if let Some(t) = &args.bank_key_cells {
            bank_config.key_cells = triple(t, "--bank-key-cells")?;
        }
        if let Some(t) = &args.bank_token_factor {
            bank_config.token_factor = triple(t, "--bank-token-factor")?;
        }
        if let Some(c) = args.bank_capacity {
            bank_config.capacity = c;
        }
        let layout = BankLayout::new(config.grid, config.channels(), &bank_config)?;
        let snapshot = match existing {
            Some(b) => {
                b.layout().check_same(&layout, &path.display().to_string())?;
                b
            }
            None => Bank::new(layout.clone(), bank_config.capacity),
        };
        let options = RecallOptions::from_config(&bank_config);
        Ok(Some(SceneBank { path: path.clone(), snapshot: Arc::new(snapshot), layout, capacity: args.bank_capacity, options, learned_key, write: !args.no_bank_write }))
    }

    pub fn session(&self) -> Result<BankSession> {
        Ok(BankSession::new(self.snapshot.clone(), &self.layout, self.options, self.learned_key.as_ref())?)
    }

    /// End of the scene: write it back (unless --no-bank-write) and say what happened,
    /// for summary.json.
    pub fn finish(self, mapper: &mut dyn Mapper, scene_id: &str) -> Result<BankSummary> {
        let recall = mapper.bank_recall().cloned();
        let memory = mapper.finish_scene()?;
        let mut out = BankSummary {
            file: self.path.clone(),
            entries_at_start: self.snapshot.len(),
            threshold: self.options.threshold,
            tau_ret: self.options.tau_ret,
            nearest: recall.as_ref().and_then(|r| r.nearest.as_ref()).map(|h| NearestEntry { entry: h.entry, scene: self.snapshot.scene_id(h.entry).to_string(), similarity: h.similarity }),
            warm_started_from: recall.as_ref().and_then(|r| r.used_scene.clone()),
            written: None,
        };
        let (Some(mut memory), true) = (memory, self.write) else { return Ok(out) };
        memory.scene_id = scene_id.to_string();
        let capacity = self.capacity.unwrap_or(self.snapshot.capacity());
        let written = file::update(&self.path, &self.layout, capacity, |bank| memory.apply_with_capacity(bank, self.capacity))?;
        out.written = Some(WrittenBack { entry: written.entry, replaced: written.replaced, refreshed: written.refreshed, entries: written.entries, frames_in_key: memory.frames });
        Ok(out)
    }
}

/// The `bank` object of summary.json.
#[derive(serde::Serialize)]
pub struct BankSummary {
    pub file: PathBuf,
    pub entries_at_start: usize,
    pub threshold: f32,
    pub tau_ret: f32,
    /// None: an empty bank, or a first frame that saw nothing.
    pub nearest: Option<NearestEntry>,
    pub warm_started_from: Option<String>,
    /// None: --no-bank-write, or a scene that left nothing to write.
    pub written: Option<WrittenBack>,
}

#[derive(serde::Serialize)]
pub struct NearestEntry {
    pub entry: usize,
    pub scene: String,
    pub similarity: f32,
}

#[derive(serde::Serialize)]
pub struct WrittenBack {
    pub entry: usize,
    pub replaced: Option<String>,
    pub refreshed: Option<usize>,
    pub entries: usize,
    pub frames_in_key: usize,
}

#[derive(clap::Subcommand)]
pub enum BankCommand {
    /// One line per entry: index, scene id, last-use stamp, LRU rank.
    List { file: PathBuf },
    /// The bank's layout and size; with --entry, one entry's key and token statistics.
    Show {
        file: PathBuf,
        #[arg(long)]
        entry: Option<usize>,
    },
    /// Remove entries by index or by scene id (under the lock).
    Remove {
        file: PathBuf,
        #[arg(long = "entry")]
        entries: Vec<usize>,
        #[arg(long = "scene")]
        scenes: Vec<String>,
    },
    /// Rewrite the bank: read and check every token, drop entries whose token is not
    /// finite, renumber the stamps 1..M in LRU order, optionally change the capacity
    /// (evicting the least recently used entries past it).
    Compact {
        file: PathBuf,
        #[arg(long)]
        capacity: Option<usize>,
    },
    /// Time one lookup (nearest of Dk = 256 keys) in banks of the given sizes.
    Bench {
        #[arg(long, default_value = "300,10000,1000000")]
        sizes: String,
        #[arg(long, default_value_t = 30)]
        lookups: usize,
        /// Also save each bank to this folder and time loading it back.
        #[arg(long)]
        dir: Option<PathBuf>,
    },
    /// The paper's Table VII on synthetic rooms: mIoU over the first frames of a
    /// re-entry with TGI, without it, and with a mismatched token (Neg-TGI).
    Table7(crate::table7::Args),
}

pub fn run(command: BankCommand) -> Result<()> {
    match command {
        BankCommand::List { file } => list(&file),
        BankCommand::Show { file, entry } => show(&file, entry),
        BankCommand::Remove { file, entries, scenes } => {
            if entries.is_empty() && scenes.is_empty() {
                bail!("give --entry INDEX or --scene ID (repeatable)");
            }
            let removed = file::update_existing(&file, |bank| {
                let mut gone = entries.clone();
                gone.extend((0..bank.len()).filter(|&i| scenes.iter().any(|s| s == bank.scene_id(i))));
                gone.sort_unstable();
                gone.dedup();
                bank.remove(&gone)?;
                Ok((gone.len(), bank.len()))
            })?;
            println!("removed {} entries from {}; {} remain", removed.0, file.display(), removed.1);
            Ok(())
        }
        BankCommand::Compact { file, capacity } => {
            let report = file::update_existing(&file, |bank| {
                let bad: Vec<usize> = (0..bank.len()).filter(|&i| bank.token(i).is_err()).collect();
                bank.remove(&bad)?;
                let evicted = match capacity {
                    Some(c) => bank.set_capacity(c)?,
                    None => Vec::new(),
                };
                bank.renumber_stamps();
                Ok((bad.len(), evicted, bank.len(), bank.capacity()))
            })?;
            println!(
                "compacted {}: dropped {} entries with bad tokens, evicted {} past the capacity, {} entries of {} kept",
                file.display(),
                report.0,
                report.1.len(),
                report.2,
                report.3
            );
            Ok(())
        }
        BankCommand::Bench { sizes, lookups, dir } => bench(&sizes, lookups, dir.as_deref()),
        BankCommand::Table7(args) => crate::table7::run(args),
    }
}

fn list(path: &Path) -> Result<()> {
    let bank = Bank::load(path)?;
    let mut order: Vec<usize> = (0..bank.len()).collect();
    order.sort_by_key(|&i| (bank.stamp(i), i));
    let mut rank = vec![0; bank.len()];
    for (r, &i) in order.iter().enumerate() {
        rank[i] = r;
    }
    println!("{:>7} {:>10} {:>9}  scene", "entry", "stamp", "LRU rank");
    for (i, r) in rank.iter().enumerate() {
        println!("{i:>7} {:>10} {r:>9}  {}", bank.stamp(i), bank.scene_id(i));
    }
    println!("{} of {} entries (LRU rank 0 is overwritten first when full)", bank.len(), bank.capacity());
    Ok(())
}

fn show(path: &Path, entry: Option<usize>) -> Result<()> {
    let bank = Bank::load(path)?;
    let l = bank.layout();
    if let Some(i) = entry {
        if i >= bank.len() {
            bail!("no entry {i}: {} has {} entries", path.display(), bank.len());
        }
        let t = bank.token(i)?;
        let (min, max) = t.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
        let mean = t.iter().map(|&v| v as f64).sum::<f64>() / t.len() as f64;
        println!("entry {i}: scene {}, stamp {}", bank.scene_id(i), bank.stamp(i));
        println!("  key: {} values, norm {:.6}, first {:?}", l.key_dim, keys::dot(bank.key(i), bank.key(i)).sqrt(), &bank.key(i)[..4.min(l.key_dim)]);
        println!("  token: {} values (C {} x {:?} cells), min {min:.4}, max {max:.4}, mean {mean:.4}", t.len(), l.channels, l.token_dims());
        return Ok(());
    }
    let g = l.grid;
    let bytes = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    println!("{}: memocc bank, format version {}", path.display(), file::FORMAT_VERSION);
    println!("  entries: {} of capacity {}", bank.len(), bank.capacity());
    println!("  grid: min {:?}, voxel {} m, dims {:?}; C = {} channels", g.min, g.voxel, g.dims, l.channels);
    println!("  keys: Dk = {}, observation pooled over {:?} cells, {}", l.key_dim, l.key_cells, l.key_source);
    println!("  tokens: Dm = {} (memory pooled by {:?} to {:?} cells)", l.token_len(), l.token_factor, l.token_dims());
    println!("  file: {:.1} MB; keys in memory {:.1} MB", bytes as f64 / 1e6, (bank.len() * (l.key_dim * 5 + 8)) as f64 / 1e6);
    Ok(())
}

/// Unit keys from a seeded generator, on all cores.
fn random_keys(count: usize, dim: usize, seed: u64) -> Vec<f32> {
    use rayon::prelude::*;
    let mut keys = vec![0.0f32; count * dim];
    keys.par_chunks_mut(dim).enumerate().for_each(|(i, k)| {
        let mut s = seed ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        for v in k.iter_mut() {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            *v = (s >> 40) as f32 / (1u64 << 24) as f32 - 0.5;
        }
        let norm = keys::dot(k, k).sqrt();
        k.iter_mut().for_each(|v| *v /= norm);
    });
    keys
}

fn avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    return std::arch::is_x86_feature_detected!("avx2");
    #[cfg(not(target_arch = "x86_64"))]
    false
}

fn bench(sizes: &str, lookups: usize, dir: Option<&Path>) -> Result<()> {
    anyhow::ensure!(lookups > 0, "--lookups must be at least 1");
    let sizes: Vec<usize> = sizes.split(',').map(|s| s.trim().parse()).collect::<Result<_, _>>().context("--sizes: expected N,N,...")?;
    // Tokens do not take part in a lookup: the smallest layout keeps the bench about keys.
    let grid = GridSpec { min: [0.0; 3], voxel: 1.0, dims: [4, 4, 2] };
    let layout = BankLayout::new(grid, 1, &BankConfig::default())?;
    println!("memocc bank bench: Dk = {}, {} lookups per size, {} threads", layout.key_dim, lookups, rayon::current_num_threads());
    println!("{:>9} {:>10} {:>11} {:>11} {:>11} {:>10}", "entries", "keys MB", "lookup min", "median", "max", "load");
    for &m in &sizes {
        let keys = random_keys(m, layout.key_dim, 1);
        let mut bank = Bank::new(layout.clone(), m);
        for (i, k) in keys.chunks_exact(layout.key_dim).enumerate() {
            bank.insert(k, vec![0.0], &format!("e{i}"))?;
        }
        drop(keys);
        let mut load = String::from("-");
        if let Some(dir) = dir {
            let path = dir.join(format!("bench-{m}.safetensors"));
            bank.save(&path)?;
            let start = Instant::now();
            bank = Bank::load(&path)?;
            load = format!("{:.2} s", start.elapsed().as_secs_f64());
        }
        let queries = random_keys(lookups + 2, layout.key_dim, 99);
        let mut times: Vec<Duration> = Vec::new();
        for (q, query) in queries.chunks_exact(layout.key_dim).enumerate() {
            let start = Instant::now();
            let hit = bank.nearest(query);
            let t = start.elapsed();
            std::hint::black_box(hit);
            if q >= 2 {
                times.push(t); // the first two warm the caches and the thread pool
            }
        }
        times.sort();
        let ms = |d: Duration| d.as_secs_f64() * 1e3;
        println!(
            "{m:>9} {:>10.1} {:>8.3} ms {:>8.3} ms {:>8.3} ms {load:>10}",
            (m * (layout.key_dim * 5 + 8)) as f64 / 1e6,
            ms(times[0]),
            ms(times[times.len() / 2]),
            ms(times[times.len() - 1])
        );
    }
    println!("(keys MB: f32 keys plus their 8-bit scan copy; a lookup is the exact f32 argmax; AVX2: {})", avx2());
    Ok(())
}
