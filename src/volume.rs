//! `memocc export-volume`: the seed pipeline's input and target for a 3D U-Net
//! (docs/ARCHITECTURE.md section 4b). The TSDF of the scene; O = the mesh sampled into the dense grid over
//! the allocated bricks (the TSDF's origin and voxel size); R, G, B = the TSDF's mean
//! colour; labels = fusion mode `project-vote` over that grid.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use anyhow::Result;
use memocc_core::{FusionMode, MapperConfig, Semantics};
use memocc_io::npy::write_npy;
use memocc_io::{FrameFolder, FrameSource};

use crate::engine::Backend;
use crate::frames::{for_each_frame, scene_grid_file, LabelArgs};
use crate::geometry::mesh_occupancy;
use crate::summary::{write_summary, LabelPass};
use crate::tsdf::{integrate_scene, print_tsdf_summary, Integrated};

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub tsdf: crate::tsdf::Args,
    #[command(flatten)]
    pub labels: LabelArgs,
}

/// (R, G, B, O) x (nx, ny, nz), channel-first as PyTorch's Conv3d takes it (the
/// channel order export-volume has always written).
fn volume(done: &Integrated) -> Vec<f32> {
    let mut v = done.bricks.dense_colour(&done.grid);
    v.extend(mesh_occupancy(&done.mesh, &done.grid));
    v
}

/// The project-vote pass over the TSDF's grid: labels (nx, ny, nz) u8, or why there are
/// none.
fn label_pass(args: &Args, done: &Integrated) -> Result<(Option<Vec<u8>>, LabelPass, String)> {
    let started = Instant::now();
    let Ok(fusion) = "project-vote".parse::<FusionMode>() else {
        let why = "none: labels.npy needs fusion mode project-vote, which this build does not have yet".to_string();
        eprintln!("notice: {why}; volume.npy, mesh.ply and grid.json are written without it");
        return Ok((None, LabelPass { labels: why, fusion: "project-vote".into(), backend: "none".into(), frames: None, seconds: 0.0 }, "geometry".into()));
    };
    let scene = &args.tsdf.scene;
    let grid_file = scene_grid_file(scene)?;
    let labelling = crate::run::labelling(scene, &args.labels, args.tsdf.input.layout()?, grid_file.as_ref())?;
    let source = FrameFolder::open(scene, &labelling.options)?;
    let classes = labelling.classes.classes();
    let mut config = MapperConfig::new(done.grid, classes, crate::weights::prior(classes));
    config.fusion = fusion;
    config.scene_from_world = done.scene_from_world;
    // The seed keeps a vote where |depth - z| <= trunc: the TSDF's truncation.
    config.truncation = args.tsdf.trunc;
    config.depth_max = args.tsdf.depth_max;
    let backend = Backend::pick(args.tsdf.backend.as_deref())?;
    let mut mapper = backend.mapper(&config)?;
    let geometry_only = labelling.options.labels.is_none() && labelling.options.values.is_none();
    let source: Arc<dyn FrameSource> = Arc::new(source);
    let frames = for_each_frame(source, &done.order, &args.tsdf.input, scene, "labelling", |_, mut frame| {
        if geometry_only {
            frame.semantics = Semantics::Labels(vec![1; frame.pixel_count()]);
        }
        Ok(mapper.integrate(&frame)?)
    })?;
    let labels = mapper.read_labels()?;
    let pass = LabelPass {
        labels: labelling.description,
        fusion: config.fusion.to_string(),
        backend: backend.describe(),
        frames: Some(frames.counts()),
        seconds: started.elapsed().as_secs_f64(),
    };
    Ok((Some(labels), pass, labelling.label_space))
}

pub fn run(args: Args) -> Result<()> {
    let started = Instant::now();
    let done = integrate_scene(&args.tsdf)?;
    let (labels, pass, label_space) = label_pass(&args, &done)?;
    let out = &args.tsdf.out;
    let t = Instant::now();
    let mut outputs: Vec<PathBuf> = done.write_mesh_and_grid(out, "memocc export-volume", &label_space)?;
    let d = done.grid.dims.map(|d| d as u64);
    let path = out.join("volume.npy");
    write_npy(&path, &[4, d[0], d[1], d[2]], &volume(&done))?;
    outputs.push(path);
    if let Some(labels) = &labels {
        let path = out.join("labels.npy");
        write_npy(&path, &d, labels)?;
        outputs.push(path);
    }
    let summary = done.summary(started, t.elapsed(), Some(pass), outputs);
    write_summary(&out.join("summary.json"), &summary)?;
    print_tsdf_summary(&summary);
    Ok(())
}
