//! The weights files load unchanged into PyTorch (DESIGN.md section 6): the shipped trained
//! weights, the prior, and a file with every optional layer, through
//! `safetensors.torch.load_file` and a strict `load_state_dict` on the modules the names
//! come from (tests/pytorch_state_dict.py). `.ci/run` installs torch for it and names the
//! interpreter in MEMOCC_TORCH_PYTHON.

use std::path::Path;
use std::process::Command;

use memocc_core::{KeyWeights, Weights};

fn python() -> Option<String> {
    let candidates = std::env::var("MEMOCC_TORCH_PYTHON").into_iter().chain(["python3".to_string()]);
    for exe in candidates {
        if Command::new(&exe).args(["-c", "import torch, safetensors"]).output().is_ok_and(|o| o.status.success()) {
            return Some(exe);
        }
    }
    assert!(std::env::var("CI").is_err(), "CI must have python with torch and safetensors (.ci/run installs them)");
    eprintln!("SKIPPED: no python with torch and safetensors (set MEMOCC_TORCH_PYTHON)");
    None
}

fn load_in_pytorch(python: &str, path: &Path) -> String {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/pytorch_state_dict.py");
    let out = Command::new(python).args([script, path.to_str().unwrap()]).output().unwrap();
    assert!(out.status.success(), "{} does not load in PyTorch:\n{}", path.display(), String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
fn weights_files_load_strictly_into_pytorch() {
    let Some(python) = python() else { return };
    let assets = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/assets/weights"));
    let trained = load_in_pytorch(&python, &assets.join("trained-embodiedscan80.safetensors"));
    assert!(trained.contains("C = 82") && trained.contains("head") && trained.contains("lmeb"), "{trained}");
    let prior = load_in_pytorch(&python, &assets.join("prior-embodiedscan80.safetensors"));
    assert!(prior.contains("8 tensors (smec)"), "{prior}");

    // Every optional layer, on other sizes: C = 5, K + 1 = 4, Dk = 6, Din = 5 x 2.
    let mut w = Weights::prior(5);
    w.head = Some(memocc_core::Head { w: vec![0.1; 4 * 5], b: vec![0.0; 4] });
    w.key = Some(KeyWeights { w: (0..6 * 10).map(|i| i as f32 * 0.01).collect(), b: vec![0.5; 6] });
    let path = std::env::temp_dir().join(format!("memocc-pytorch-{}.safetensors", std::process::id()));
    w.save(&path).unwrap();
    let all = load_in_pytorch(&python, &path);
    assert!(all.contains("C = 5, H = 8") && all.contains("12 tensors (head, lmeb, smec)"), "{all}");
    std::fs::remove_file(&path).unwrap();
}
