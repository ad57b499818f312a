//! `memocc train` on tiny synthetic rooms it renders itself: the validation loss falls,
//! a run is deterministic for a seed, a resumed run ends where an uninterrupted one
//! does, and a corrupt or mismatched checkpoint is refused with the file named.

use std::path::{Path, PathBuf};
use std::process::Command;

use memocc_core::Weights;

fn memocc(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_memocc")).args(args).env("XDG_RUNTIME_DIR", std::env::temp_dir()).output().unwrap()
}

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("memocc-train-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Train on rooms 7 and 8, validate on room 9 (20 frames each, sequences of 10), with the
/// rendered rooms in `data` shared between runs.
fn train(dir: &Path, data: &Path, epochs: u32, extra: &[&str]) -> std::process::Output {
    let out = dir.join("w.safetensors");
    let work = dir.join("work");
    std::fs::create_dir_all(&work).unwrap();
    let link = work.join("data");
    if !link.exists() {
        std::os::unix::fs::symlink(data, &link).unwrap();
    }
    let epochs = epochs.to_string();
    let mut args = vec!["train", "--out", out.to_str().unwrap(), "--work", work.to_str().unwrap(), "--synth-train", "7..9", "--synth-val", "9..10", "--frames", "20", "--seq", "10", "--epochs", &epochs, "--lr", "0.02", "--seed", "3"];
    args.extend_from_slice(extra);
    memocc(&args)
}

fn tensors(path: &Path) -> Vec<f32> {
    let w = Weights::load(path).unwrap();
    [&w.write_gate, &w.read_gate].iter().flat_map(|g| g.w1.iter().chain(&g.b1).chain(&g.w2).chain(std::iter::once(&g.b2))).copied().collect()
}

fn ok(o: &std::process::Output) -> String {
    assert!(o.status.success(), "memocc train failed:\n{}\n{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn training_lowers_the_validation_loss_deterministically_and_resumes_exactly() {
    let data = temp("data");
    let a = temp("a");
    ok(&train(&a, &data, 2, &[]));
    let record: serde_json::Value = serde_json::from_slice(&std::fs::read(a.join("work/training.json")).unwrap()).unwrap();
    let history = record["history"].as_array().unwrap();
    assert_eq!(history.len(), 3, "the starting weights and two epochs: {history:?}");
    let (before, after) = (history[0]["val_loss"].as_f64().unwrap(), history[2]["val_loss"].as_f64().unwrap());
    assert!(after < before, "validation loss {before} -> {after}");
    let w = Weights::load(&a.join("w.safetensors")).unwrap();
    assert_eq!(w.meta.kind, memocc_core::WeightsKind::Trained);
    assert!(w.meta.description.contains("--synth-train 7..9"), "the weights say how they were made: {}", w.meta.description);
    assert!(a.join("work/loss.png").exists() && a.join("work/checkpoint-002.safetensors").exists());

    // The same seed again: the same weights.
    let b = temp("b");
    ok(&train(&b, &data, 2, &[]));
    assert_eq!(tensors(&a.join("w.safetensors")), tensors(&b.join("w.safetensors")));

    // One epoch, then resumed to two: the same weights as two straight.
    let c = temp("c");
    ok(&train(&c, &data, 1, &[]));
    let checkpoint = c.join("work/checkpoint-001.safetensors");
    ok(&train(&c, &data, 2, &["--resume", checkpoint.to_str().unwrap()]));
    assert_eq!(tensors(&a.join("w.safetensors")), tensors(&c.join("w.safetensors")));

    // A resume with other settings, and a truncated checkpoint, are refused by name.
    let o = train(&c, &data, 2, &["--resume", checkpoint.to_str().unwrap(), "--head"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("checkpoint-001") && err.contains("head = false"), "{err}");
    let bytes = std::fs::read(&checkpoint).unwrap();
    let cut = c.join("cut.safetensors");
    std::fs::write(&cut, &bytes[..bytes.len() - 100]).unwrap();
    let o = train(&c, &data, 2, &["--resume", cut.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("cut.safetensors") && err.contains("corrupt"), "{err}");
}

/// The shipped default: trained with the bank, saying how, with a head and a key layer; on a room no training used
/// (seed 31, noisy labels) it maps better than the hand-set prior.
#[test]
fn the_shipped_trained_weights_beat_the_prior_on_a_held_out_room() {
    let shipped = Weights::load(Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/assets/weights/trained-embodiedscan80.safetensors"))).unwrap();
    assert_eq!(shipped.meta.kind, memocc_core::WeightsKind::Trained);
    assert!(shipped.meta.description.contains("memocc train") && shipped.meta.description.contains("synth_seeds"), "{}", shipped.meta.description);
    assert!(shipped.head.is_some() && shipped.key.is_some(), "a head and a learned key layer");
    assert!(shipped.meta.description.contains("--bank"), "{}", shipped.meta.description);
    let dir = temp("held-out");
    let room = dir.join("room");
    let o = memocc(&["synth", "--seed", "31", "--frames", "30", "--seg-noise", "0.3", "--out", room.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let table = dir.join("table");
    let o = memocc(&["compare", room.to_str().unwrap(), "--fusion", "smec", "--weights", "prior,trained", "--backend", "cpu", "--out", table.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(table.with_extension("json")).unwrap()).unwrap();
    let rows = json["tables"][0]["rows"].as_array().unwrap();
    let miou = |w: &str| rows.iter().find(|r| r["weights"] == w).unwrap()["miou"].as_f64().unwrap();
    assert!(miou("trained") > miou("prior") + 0.02, "trained {} vs prior {}", miou("trained"), miou("prior"));
}

/// `--bank` adds each room's warm-started re-entry to the sequences and fits a learned
/// key layer, which `memocc run --bank` then uses for a new bank's keys (named in the file).
#[test]
fn training_with_the_bank_writes_a_key_layer_that_runs_use() {
    let data = temp("bank-data");
    let dir = temp("bank");
    let out = ok(&train(&dir, &data, 1, &["--bank", "--key-steps", "20"]));
    assert!(out.contains("keys before training") && out.contains("keys after training"), "{out}");
    let w = Weights::load(&dir.join("w.safetensors")).unwrap();
    let key = w.key.as_ref().expect("a learned key layer");
    assert_eq!((key.inputs(), key.outputs()), (w.channels * 32, 256), "Din = C x 4 x 4 x 2 cells, Dk = 256");
    let record: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("work/training.json")).unwrap()).unwrap();
    assert!(record["history"].as_array().unwrap().iter().any(|h| h.get("key_layer").is_some()), "{record}");
    // Two sequences of 10 per 20-frame room, plus the re-entry.
    assert!(out.contains("training smec on 6 sequences of 2 rooms"), "{out}");

    let bank = dir.join("bank.safetensors");
    let room = data.join("room-9");
    let o = memocc(&["run", room.to_str().unwrap(), "--out", dir.join("run").to_str().unwrap(), "--weights", dir.join("w.safetensors").to_str().unwrap(), "--bank", bank.to_str().unwrap(), "--backend", "cpu"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = memocc(&["bank", "show", bank.to_str().unwrap()]);
    let listing = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success() && listing.contains("learned lmeb.key projection"), "{listing}");
    // The prior has no key layer: the bank refuses it.
    let o = memocc(&["run", room.to_str().unwrap(), "--out", dir.join("run2").to_str().unwrap(), "--weights", "prior", "--bank", bank.to_str().unwrap(), "--backend", "cpu"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("lmeb.key"), "{err}");
}
