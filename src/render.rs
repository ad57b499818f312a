//! `render.png` of every run and demo, and `memocc render DIR` that redraws a finished
//! run from its files: a perspective view of the map from above and outside it (or a
//! given eye and target), drawn headless by `memocc_gpu::render` on the run's device (or
//! memocc's own; the CPU ray cast `memocc_core::cpu::render_voxels` where no adapter
//! exists), with the class legend. Labelled maps show their voxels in class colours;
//! a geometry-only map shows its TSDF mesh in the fused colours of the frames, or its
//! voxels by height when it has no mesh.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context as _, Result};
use glam::Vec3;
use image::RgbImage;
use memocc_core::cpu::render_voxels::render_voxels;
use memocc_core::render::{grid_bounds, MeshColours, Palette, RenderStyle, ViewCamera, BACKGROUND};
use memocc_core::tsdf::Mesh;
use memocc_core::{ClassList, GridSpec};
use memocc_gpu::render::{MapRenderer, Offscreen, Scene, Trajectory, UploadedMap, OFFSCREEN_FORMAT};
use memocc_gpu::{Context, DeviceMesh};
use memocc_io::pictures::{framed_view, Legend};

/// The picture's size when none is asked for.
pub const DEFAULT_SIZE: (u32, u32) = (960, 720);

#[derive(clap::Args, Debug)]
pub struct Args {
    /// A `memocc run` (or `memocc demo`) output folder: grid.json, semantic.npy, and
    /// mesh.ply for --mode mesh.
    dir: PathBuf,
    #[arg(long)]
    out: PathBuf,
    /// `EX,EY,EZ,TX,TY,TZ`: the camera's eye and the point it looks at, scene frame,
    /// metres. Default: above and outside the map, looking at its centre.
    #[arg(long)]
    view: Option<String>,
    /// Pixels, `WxH`.
    #[arg(long, default_value = "960x720")]
    size: String,
    /// `voxels` (the labels as cubes) or `mesh` (mesh.ply in its colours).
    #[arg(long, default_value = "voxels")]
    mode: String,
    /// Hide voxels whose centre is above this height (metres, scene frame): a ceiling cut.
    #[arg(long)]
    clip_z: Option<f32>,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Mode {
    Voxels,
    Mesh,
}

/// A finished map, as a run holds it or its files give it back.
pub struct MapView<'a> {
    pub grid: GridSpec,
    pub labels: &'a [u8],
    /// None for a geometry-only map (no classes: height or fused colours).
    pub classes: Option<&'a ClassList>,
    pub mesh: Option<&'a Mesh>,
    /// Camera centres in the scene frame.
    pub trajectory: &'a [[f32; 3]],
    pub title: String,
}

/// What a run draws: labels as voxels, geometry only as its mesh when it has one.
pub fn default_mode(view: &MapView) -> Mode {
    if view.classes.is_none() && view.mesh.is_some() { Mode::Mesh } else { Mode::Voxels }
}

/// Draw `view` into a picture with its title and legend.
pub fn picture(ctx: Option<&Context>, view: &MapView, mode: Mode, eye_target: Option<(Vec3, Vec3)>, size: (u32, u32), clip_z: Option<f32>) -> Result<RgbImage> {
    // The view frames what is drawn, not the whole grid (EmbodiedScan's is 8 x 8 x 3 m).
    let drawn = match (mode, view.mesh) {
        (Mode::Mesh, Some(mesh)) => mesh_bounds(mesh),
        _ => occupied_bounds(&view.grid, view.labels),
    };
    let (min, max) = drawn.unwrap_or(grid_bounds(&view.grid));
    let aspect = size.0 as f32 / size.1 as f32;
    let camera = match eye_target {
        Some((eye, target)) => ViewCamera::looking(eye, target, min, max, aspect),
        None => ViewCamera::overview(min, max, aspect),
    };
    let mut style = RenderStyle::for_grid(&view.grid);
    style.heights = [min.z, max.z];
    style.clip_z = clip_z.unwrap_or(f32::INFINITY);
    style.mesh_colours = MeshColours::Fused; // mesh.ply already carries the label colours
    let palette = match view.classes {
        Some(classes) => Palette::classes(classes.classes()),
        None => Palette::height(),
    };
    let rgba = match ctx {
        Some(ctx) => draw_on_device(ctx, view, mode, &camera, &style, &palette, size)?,
        None if mode == Mode::Voxels => render_voxels(&view.grid, view.labels, &palette, &style, &camera, size, BACKGROUND).rgba,
        None => bail!("drawing the mesh needs a GPU adapter (lavapipe will do: apt-get install mesa-vulkan-drivers)"),
    };
    let bytes: Vec<u8> = rgba.iter().flat_map(|p| [p[0], p[1], p[2]]).collect();
    let image = RgbImage::from_raw(size.0, size.1, bytes).expect("one pixel per RGBA texel");
    let legend = match (view.classes, mode) {
        (_, Mode::Mesh) if view.classes.is_none() => Legend::None,
        (Some(classes), _) => Legend::Classes(view.labels, classes),
        (None, _) => Legend::Height(style.heights[0], style.heights[1]),
    };
    Ok(framed_view(&image, &view.title, legend))
}

fn draw_on_device(ctx: &Context, view: &MapView, mode: Mode, camera: &ViewCamera, style: &RenderStyle, palette: &Palette, size: (u32, u32)) -> Result<Vec<[u8; 4]>> {
    let mut renderer = MapRenderer::new(ctx, OFFSCREEN_FORMAT, 0)?;
    renderer.set_palette(palette);
    let map = UploadedMap::new(ctx, view.grid, view.labels)?;
    let mesh = match (mode, view.mesh) {
        (Mode::Mesh, Some(m)) => Some(DeviceMesh::upload(ctx, m)),
        (Mode::Mesh, None) => bail!("this map has no mesh (run with --geometry tsdf)"),
        (Mode::Voxels, _) => None,
    };
    let trajectory = Trajectory::new(ctx, view.trajectory);
    let scene = Scene { voxels: (mode == Mode::Voxels).then(|| map.source()), mesh: mesh.as_ref(), trajectory: Some(&trajectory) };
    Ok(Offscreen::new(ctx, size).draw(&mut renderer, camera, style, &scene)?.rgba)
}

/// The box around the occupied voxels (labels 1..=254).
fn occupied_bounds(grid: &GridSpec, labels: &[u8]) -> Option<(Vec3, Vec3)> {
    let mut cells = (0..labels.len()).filter(|&i| labels[i] != 0 && labels[i] != 255).map(|i| grid.voxel_coords(i));
    let first = cells.next()?;
    let (lo, hi) = cells.fold((first, first), |(lo, hi), c| ([0, 1, 2].map(|a| lo[a].min(c[a])), [0, 1, 2].map(|a| hi[a].max(c[a]))));
    let corner = |c: [u32; 3]| Vec3::from(grid.min) + Vec3::from(c.map(|x| x as f32)) * grid.voxel;
    Some((corner(lo), corner(hi.map(|x| x + 1))))
}

fn mesh_bounds(mesh: &Mesh) -> Option<(Vec3, Vec3)> {
    let mut points = mesh.positions.iter().map(|&p| Vec3::from(p));
    let first = points.next()?;
    Some(points.fold((first, first), |(lo, hi), p| (lo.min(p), hi.max(p))))
}

/// Write `render.png` into `out` for a map a command has just made; the device is the
/// run's when it mapped on the GPU, else memocc's own if one opens.
pub fn write_render_png(out: &Path, ctx: Option<&Context>, view: &MapView) -> Result<PathBuf> {
    let own;
    let ctx = match ctx {
        Some(c) => Some(c),
        None => {
            own = Context::headless().ok();
            own.as_ref()
        }
    };
    let path = out.join("render.png");
    let image = picture(ctx, view, default_mode(view), None, DEFAULT_SIZE, None)?;
    memocc_io::write_png(&path, &image)?;
    Ok(path)
}

/// The classes of a grid.json label space (`embodiedscan-80`, `nyu40-40`); None for
/// `geometry-1`.
fn classes_of(label_space: &str) -> Result<Option<ClassList>> {
    Ok(match label_space.split('-').next() {
        Some("embodiedscan") => Some(ClassList::embodiedscan()),
        Some("nyu40") => Some(ClassList::nyu40()),
        Some("geometry") => None,
        _ => bail!("label space '{label_space}' is not one memocc knows (embodiedscan, nyu40, geometry)"),
    })
}

fn parse_size(text: &str) -> Result<(u32, u32)> {
    let parsed = text.split_once('x').and_then(|(w, h)| Some((w.trim().parse::<u32>().ok()?, h.trim().parse::<u32>().ok()?)));
    match parsed {
        Some((w, h)) if (16..=8192).contains(&w) && (16..=8192).contains(&h) => Ok((w, h)),
        _ => bail!("--size {text}: expected WxH with each side 16 to 8192 pixels"),
    }
}

fn parse_view(text: &str) -> Result<(Vec3, Vec3)> {
    let v: Vec<f32> = text.split(',').map(|s| s.trim().parse::<f32>()).collect::<Result<_, _>>().with_context(|| format!("--view {text}: not numbers"))?;
    if v.len() != 6 || v.iter().any(|x| !x.is_finite()) {
        bail!("--view {text}: expected EX,EY,EZ,TX,TY,TZ (six finite numbers)");
    }
    let (eye, target) = (Vec3::new(v[0], v[1], v[2]), Vec3::new(v[3], v[4], v[5]));
    if eye.distance(target) < 1e-4 {
        bail!("--view {text}: the eye and the target are the same point");
    }
    Ok((eye, target))
}

pub fn run(args: Args) -> Result<()> {
    let size = parse_size(&args.size)?;
    let eye_target = args.view.as_deref().map(parse_view).transpose()?;
    let mode = match args.mode.as_str() {
        "voxels" => Mode::Voxels,
        "mesh" => Mode::Mesh,
        other => bail!("--mode {other}: expected voxels or mesh"),
    };
    let grid_file = memocc_io::grid_file::GridFile::read(&args.dir.join("grid.json"))?;
    let grid = grid_file.grid();
    let (shape, labels) = memocc_io::npy::read_npy::<u8>(&args.dir.join("semantic.npy"))?;
    if shape != grid.dims.map(|d| d as u64) {
        bail!("{}: shape {shape:?} is not the grid's {:?} (grid.json)", args.dir.join("semantic.npy").display(), grid.dims);
    }
    let classes = classes_of(&grid_file.label_space)?;
    let mesh = match mode {
        Mode::Mesh => Some(memocc_io::mesh_ply::read_mesh_ply(&args.dir.join("mesh.ply"))?),
        Mode::Voxels => None,
    };
    // Named as the run that made it: its folder and grid.json's generator.
    let made_by = grid_file.generator.as_ref().and_then(|g| Some(format!(", {} {}", g["command"].as_str()?, g["fusion"].as_str().unwrap_or(""))));
    let title = format!("{}{}", args.dir.file_name().unwrap_or(args.dir.as_os_str()).to_string_lossy(), made_by.unwrap_or_default().trim_end());
    let view = MapView { grid, labels: &labels, classes: classes.as_ref(), mesh: mesh.as_ref(), trajectory: &[], title };
    let ctx = Context::headless().map_err(|e| eprintln!("notice: {e}; drawing with the CPU ray cast instead")).ok();
    let image = picture(ctx.as_ref(), &view, mode, eye_target, size, args.clip_z)?;
    memocc_io::write_png(&args.out, &image)?;
    println!("wrote {} ({}x{}, {})", args.out.display(), size.0, size.1, ctx.as_ref().map_or("CPU ray cast".into(), |c| c.describe()));
    Ok(())
}
