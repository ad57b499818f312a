//! Validates every shaders/*.wgsl (with the shared prelude prepended, exactly as the
//! engine loads it) with naga, so an invalid shader fails `cargo build`, not a run.

use std::path::Path;

fn main() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shaders");
    println!("cargo:rerun-if-changed={}", dir.display());
    let prelude = std::fs::read_to_string(dir.join("prelude.wgsl")).expect("shaders/prelude.wgsl");
    let mut entries: Vec<_> = std::fs::read_dir(&dir).expect("shaders/").map(|e| e.unwrap().path()).collect();
    entries.sort();
    for path in entries {
        if path.extension().is_none_or(|e| e != "wgsl") || path.file_stem().unwrap() == "prelude" {
            continue;
        }
        println!("cargo:rerun-if-changed={}", path.display());
        let source = format!("{prelude}\n{}", std::fs::read_to_string(&path).unwrap());
        let module = naga::front::wgsl::parse_str(&source).unwrap_or_else(|e| fail(&path, e.emit_to_string(&source)));
        naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::empty())
            .validate(&module)
            .unwrap_or_else(|e| fail(&path, e.emit_to_string(&source)));
    }
}

/// Line numbers in the message count from the top of prelude.wgsl.
fn fail(path: &Path, message: String) -> ! {
    eprintln!("invalid shader {} (prelude.wgsl prepended):\n{message}", path.display());
    std::process::exit(1);
}
