//! The generated code is what keeps Rust and WGSL in step: these tests compile it, with
//! a Rust side that uses it, through plain `rustc`, and prove that a shader changed
//! without its Rust side no longer builds.

use std::path::PathBuf;
use std::process::Command;

use memocc_reflect::{generate, Shader, Twins};

const PASS: &str = "
struct Params { grid_min: vec4<f32>, grid_dims: vec4<u32> }
@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> depth: array<f32>;
@group(0) @binding(2) var<storage, read_write> hits: array<atomic<u32>>;
@group(0) @binding(3) var<storage, read> unused_here: array<f32>;
const WG: u32 = 64u;
const LIMIT: f32 = 2.5;
override SCALE: u32 = 1u;
override NOT_READ_BY_MAIN: u32 = 0u;
fn scale() -> u32 { return SCALE; }
@compute @workgroup_size(WG)
fn main(@builtin(global_invocation_id) id: vec3<u32>) {
    atomicAdd(&hits[id.x], u32(depth[id.x] * params.grid_min.w) + params.grid_dims.x * scale());
}
";

/// The Rust side of the pass, as memocc-gpu writes it: fills the bindings by name and
/// declares the uniform's twin.
const RUST_SIDE: &str = r#"
#[repr(C)]
pub struct Params { pub grid_min: [f32; 4], pub grid_dims: [u32; 4] }
pub const WORKGROUP: u32 = 64;
fn main() {
    let b = shaders::pass::main::Bindings { params: "params", depth: "depth", hits: "hits" };
    assert_eq!(b.in_order(), ["params", "depth", "hits"]);
    assert_eq!(shaders::pass::main::WORKGROUP_SIZE, [64, 1, 1]);
    let layout = shaders::pass::main::LAYOUT;
    assert_eq!(layout.len(), 3, "binding 3 is not used by main and must not be in its layout");
    assert_eq!(layout[2].access, shaders::Access::ReadWrite);
    assert_eq!(layout[1].access, shaders::Access::Read);
    assert_eq!(layout[0].access, shaders::Access::Uniform);
    assert_eq!(shaders::pass::main::OVERRIDES, ["SCALE"], "the overrides main reaches, through the functions it calls");
}
"#;

const TWINS: Twins = Twins { structs: &[("Params", "crate::Params")], constants: &[("WG", "crate::WORKGROUP")] };

/// Generate for `wgsl`, compile with `rust`, run; Err carries rustc's message.
fn build_and_run(tag: &str, wgsl: &str, rust: &str) -> Result<(), String> {
    let generated = generate(&[Shader { name: "pass", source: wgsl }], &TWINS)?;
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("reflect-{tag}"));
    std::fs::create_dir_all(&dir).unwrap();
    let main = dir.join("main.rs");
    std::fs::write(dir.join("shaders.rs"), generated).unwrap();
    std::fs::write(&main, format!("#![allow(dead_code)]\nmod shaders {{ include!(\"shaders.rs\"); }}\n{rust}")).unwrap();
    let rustc = std::env::var("RUSTC").unwrap_or_else(|_| "rustc".into());
    let exe = dir.join("main");
    let out = Command::new(rustc).args(["--edition", "2021", "-o"]).arg(&exe).arg(&main).output().expect("rustc runs");
    if !out.status.success() {
        return Err(String::from_utf8_lossy(&out.stderr).into_owned());
    }
    let run = Command::new(&exe).output().unwrap();
    assert!(run.status.success(), "{tag}: the generated code runs wrong: {}", String::from_utf8_lossy(&run.stderr));
    Ok(())
}

#[test]
fn reflect_generated_bindings_compile_when_rust_and_wgsl_agree() {
    build_and_run("agree", PASS, RUST_SIDE).unwrap();
}

#[test]
fn reflect_renamed_binding_fails_to_compile() {
    let err = build_and_run("renamed", &PASS.replace("depth", "depth_m"), RUST_SIDE).unwrap_err();
    assert!(err.contains("depth_m") && err.contains("E0560"), "expected an unknown-field error naming depth_m:\n{err}");
}

#[test]
fn reflect_added_binding_fails_to_compile() {
    let wgsl = PASS.replace("hits[id.x], ", "hits[id.x], u32(unused_here[0]) + ");
    let err = build_and_run("added", &wgsl, RUST_SIDE).unwrap_err();
    assert!(err.contains("unused_here"), "expected a missing-field error naming unused_here:\n{err}");
}

#[test]
fn reflect_struct_that_drifts_from_its_twin_fails_to_compile() {
    let err = build_and_run("struct", &PASS.replace("grid_dims: vec4<u32> }", "grid_dims: vec4<u32>, extra: vec4<f32> }"), RUST_SIDE).unwrap_err();
    assert!(err.contains("WGSL struct Params is 48 bytes"), "expected the size check to fail:\n{err}");
    let swapped = RUST_SIDE.replace("pub grid_min: [f32; 4], pub grid_dims: [u32; 4]", "pub grid_dims: [u32; 4], pub grid_min: [f32; 4]");
    let err = build_and_run("order", PASS, &swapped).unwrap_err();
    assert!(err.contains("Params.grid_min is at byte 0"), "expected the offset check to fail:\n{err}");
}

#[test]
fn reflect_constant_that_drifts_from_its_twin_fails_to_compile() {
    let err = build_and_run("constant", &PASS.replace("WG: u32 = 64u", "WG: u32 = 128u"), RUST_SIDE).unwrap_err();
    assert!(err.contains("WGSL constant WG differs from crate::WORKGROUP"), "{err}");
}

#[test]
fn reflect_invalid_shader_is_refused_with_its_name() {
    let err = generate(&[Shader { name: "broken", source: "fn main( {" }], &Twins::default()).unwrap_err();
    assert!(err.contains("invalid shader broken"), "{err}");
}

#[test]
fn reflect_storage_textures_get_their_format_and_access_and_other_handles_are_refused() {
    let wgsl = "
struct Params { grid_min: vec4<f32>, grid_dims: vec4<u32> }
const WG: u32 = 64u;
@group(0) @binding(0) var depth_image: texture_storage_2d<r32float, read>;
@group(0) @binding(1) var labels: texture_storage_2d<r32uint, read_write>;
@group(0) @binding(2) var units: texture_storage_2d<rgba32float, write>;
@group(0) @binding(3) var<storage, read_write> out: array<f32>;
@compute @workgroup_size(8)
fn main(@builtin(global_invocation_id) id: vec3<u32>) {
    out[id.x] = textureLoad(depth_image, id.xy).x + f32(textureLoad(labels, id.xy).x);
    textureStore(labels, id.xy, vec4<u32>(1u));
    textureStore(units, id.xy, vec4<f32>(0.0));
}
";
    let rust = r#"
#[repr(C)]
pub struct Params { pub grid_min: [f32; 4], pub grid_dims: [u32; 4] }
pub const WORKGROUP: u32 = 64;
fn main() {
    use shaders::{Access, TexelFormat, TextureAccess};
    let layout = shaders::pass::main::LAYOUT;
    assert_eq!(layout[0].access, Access::StorageTexture { format: TexelFormat::R32Float, access: TextureAccess::ReadOnly });
    assert_eq!(layout[1].access, Access::StorageTexture { format: TexelFormat::R32Uint, access: TextureAccess::ReadWrite });
    assert_eq!(layout[2].access, Access::StorageTexture { format: TexelFormat::Rgba32Float, access: TextureAccess::WriteOnly });
    assert_eq!(shaders::pass::main::Bindings { depth_image: 0, labels: 1, units: 2, out: 3 }.in_order(), [0, 1, 2, 3]);
}
"#;
    build_and_run("textures", wgsl, rust).unwrap();
    // A sampled texture (whose textureLoad lavapipe makes slow) and a sampler are refused.
    let sampled = "
@group(0) @binding(0) var t: texture_2d<f32>;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;
@compute @workgroup_size(8)
fn main(@builtin(global_invocation_id) id: vec3<u32>) {
    out[id.x] = textureLoad(t, id.xy, 0).x;
}
";
    let err = generate(&[Shader { name: "sampled", source: sampled }], &Twins::default()).unwrap_err();
    assert!(err.contains("binding 0") && err.contains("texture_storage_2d<FORMAT, read>"), "{err}");
    let sampler = "
@group(0) @binding(0) var s: sampler;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;
@group(0) @binding(2) var t: texture_storage_2d<r32float, read>;
@compute @workgroup_size(8)
fn main(@builtin(global_invocation_id) id: vec3<u32>) {
    out[id.x] = textureLoad(t, id.xy).x;
    let unused = s;
}
";
    let err = generate(&[Shader { name: "with_sampler", source: sampler }], &Twins::default()).unwrap_err();
    assert!(err.contains("binding 0") && err.contains("memocc binds buffers and 2-D storage textures"), "{err}");
}
