//! Reflects every shaders/NAME.wgsl (with shaders/prelude.wgsl prepended, exactly as the
//! engine loads it) into `$OUT_DIR/shaders.rs` through memocc-reflect: naga validates
//! each module (an invalid shader fails `cargo build`), and the generated Rust carries
//! each entry point's bindings, workgroup size and the constant and struct checks below
//! (a Rust twin that drifts from its WGSL fails `cargo build`, not a run).

use std::path::Path;

/// WGSL structs that Rust uploads as bytes, and their Rust twins.
const STRUCTS: &[(&str, &str)] = &[("Params", "memocc_core::params::PassParams"), ("ResampleParams", "memocc_core::cpu::pool::ResampleParams"),
    ("TsdfParams", "memocc_core::tsdf::TsdfParams"),
    ("RenderParams", "memocc_core::render::RenderParams"),
];

/// WGSL constants that the CPU twins and the host use too.
const CONSTANTS: &[(&str, &str)] = &[
    ("WG", "memocc_core::params::WORKGROUP_SIZE"),
    ("HIT_UNIT", "memocc_core::params::HIT_UNIT"),
    ("FEATURE_LIMIT", "memocc_core::params::FEATURE_LIMIT"),
    ("UNOBSERVED", "(memocc_core::params::UNOBSERVED as u32)"),
    ("LABELS_PER_WORD", "memocc_core::params::LABELS_PER_WORD"),
    ("SEM_LABELS", "memocc_core::cpu::SEM_LABELS"),
    ("SEM_PROBS", "memocc_core::cpu::SEM_PROBS"),
    ("SEM_FEATURES", "memocc_core::cpu::SEM_FEATURES"),
    ("GEOMETRY_HITS", "memocc_core::cpu::GEOMETRY_HITS"),
    ("GEOMETRY_TSDF", "memocc_core::cpu::GEOMETRY_TSDF"),
    ("CENTRE_INSIDE", "memocc_core::cpu::tsdf_surface::CENTRE_INSIDE"),
    ("SEEN_CROSSING", "memocc_core::cpu::tsdf_surface::SEEN_CROSSING"),
    ("CROSSING_BITS", "memocc_core::cpu::tsdf_surface::CROSSING_BITS"),
    ("NO_WEIGHT", "memocc_core::cpu::pool::NO_WEIGHT"),
    ("MODE_SMEC", "memocc_core::params::mode::SMEC"),
    ("MODE_NO_MEMORY", "memocc_core::params::mode::NO_MEMORY"),
    ("MODE_NO_CONFIDENCE", "memocc_core::params::mode::NO_CONFIDENCE"),
    ("MODE_WRITE_ONLY", "memocc_core::params::mode::WRITE_ONLY"),
    ("MODE_FIXED_BETA", "memocc_core::params::mode::FIXED_BETA"),
    ("MODE_MEAN", "memocc_core::params::mode::MEAN"),
    ("MODE_WINDOW", "memocc_core::params::mode::WINDOW"),
    ("MODE_LAST", "memocc_core::params::mode::LAST"),
    ("MODE_VOTE", "memocc_core::params::mode::VOTE"),
    ("MODE_BAYES", "memocc_core::params::mode::BAYES"),
    ("MODE_LOGODDS", "memocc_core::params::mode::LOGODDS"),
    ("BRICK_VOXELS", "(memocc_core::bricks::BRICK_VOXELS as u32)"),
    ("EMPTY_KEY", "memocc_core::bricks::EMPTY_KEY"),
    ("NO_SLOT", "memocc_core::bricks::NO_SLOT"),
    ("KEY_LIMIT", "memocc_core::bricks::KEY_LIMIT"),
    ("FLAG_TABLE_FULL", "memocc_core::bricks::FLAG_TABLE_FULL"),
    ("FLAG_POOL_FULL", "memocc_core::bricks::FLAG_POOL_FULL"),
    ("FLAG_OUT_OF_RANGE", "memocc_core::bricks::FLAG_OUT_OF_RANGE"),
    ("LISTS_ACTIVE_ARGS", "memocc_core::cpu::active_bricks::lists::ACTIVE_ARGS"),
    ("LISTS_DILATED_ARGS", "memocc_core::cpu::active_bricks::lists::DILATED_ARGS"),
    ("LISTS_ACTIVE_COUNT", "memocc_core::cpu::active_bricks::lists::ACTIVE_COUNT"),
    ("LISTS_DILATED_COUNT", "memocc_core::cpu::active_bricks::lists::DILATED_COUNT"),
    ("LISTS_HEADER", "memocc_core::cpu::active_bricks::lists::HEADER"),
    ("LISTS_PREVIOUS_ACTIVE_COUNT", "memocc_core::cpu::active_bricks::lists::PREVIOUS_ACTIVE_COUNT"),
    ("LISTS_ACTIVE_COLUMN_ARGS", "memocc_core::cpu::active_bricks::lists::ACTIVE_COLUMN_ARGS"),
    ("COLUMN_VOXELS", "memocc_core::cpu::active_bricks::COLUMN_VOXELS"),
    ("HIDDEN_VOXELS", "memocc_core::cpu::active_bricks::HIDDEN_VOXELS"),
    ("TOUCH", "memocc_core::cpu::tsdf_surface::TOUCH"),
    ("OUTLINE_WIDTH", "memocc_core::render::OUTLINE_WIDTH"),
    ("OUTLINE_SHADE", "memocc_core::render::OUTLINE_SHADE"),
    ("SPLAT_PIXELS", "(memocc_core::cpu::splat::SPLAT_PIXELS as u32)"),
    ("STATE_COUNT", "crate::tsdf::state::COUNT"),
    ("STATE_FLAGS", "crate::tsdf::state::FLAGS"),
    ("STATE_ACTIVE", "crate::tsdf::state::ACTIVE"),
    ("STATE_REFUSED", "crate::tsdf::state::REFUSED"),
];

fn main() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shaders");
    println!("cargo:rerun-if-changed={}", dir.display());
    let prelude = std::fs::read_to_string(dir.join("prelude.wgsl")).expect("shaders/prelude.wgsl");
    let mut paths: Vec<_> = std::fs::read_dir(&dir).expect("shaders/").map(|e| e.unwrap().path()).collect();
    paths.sort();
    let mut sources = Vec::new();
    for path in paths {
        if path.extension().is_none_or(|e| e != "wgsl") || path.file_stem().unwrap() == "prelude" {
            continue;
        }
        println!("cargo:rerun-if-changed={}", path.display());
        let name = path.file_stem().unwrap().to_string_lossy().into_owned();
        sources.push((name, format!("{prelude}\n{}", std::fs::read_to_string(&path).unwrap())));
    }
    let shaders: Vec<_> = sources.iter().map(|(name, source)| memocc_reflect::Shader { name, source }).collect();
    let twins = memocc_reflect::Twins { structs: STRUCTS, constants: CONSTANTS };
    match memocc_reflect::generate(&shaders, &twins) {
        // Line numbers in a message count from the top of prelude.wgsl.
        Err(message) => {
            eprintln!("{message}\n(prelude.wgsl is prepended to every shader)");
            std::process::exit(1);
        }
        Ok(code) => std::fs::write(Path::new(&std::env::var("OUT_DIR").unwrap()).join("shaders.rs"), code).unwrap(),
    }
}
