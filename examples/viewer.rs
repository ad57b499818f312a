//! A live viewer: maps a scene folder on the GPU while a window shows the map growing.
//! The mapper and the renderer share one wgpu device, so each redraw draws the voxels
//! from the mapper's own buffers (no readback of the map).
//!
//!   cargo run --release -- demo --out /tmp/demo          # or `memocc demo --out /tmp/demo`
//!   cargo run --release --example viewer -- /tmp/demo/scene [--frames N] [--exit-after-frames N]
//!
//! A folder with `gt/grid.json` and `label-pred/` (what `memocc synth` and `memocc demo`
//! write) is mapped on its grid with the EmbodiedScan classes and drawn in class colours;
//! any other folder `memocc run` reads is mapped geometry only on the EmbodiedScan grid
//! (or `--grid`) and coloured by height. Left-drag orbits, the wheel zooms, space pauses
//! mapping, C toggles a ceiling cut, Esc quits; the title counts frames mapped / total.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Context as _, Result};
use clap::Parser;
use glam::Vec3;
use memocc_core::render::grid_bounds;
use memocc_core::{ClassList, GridSpec, MapperConfig, Semantics, Weights};
use memocc_gpu::render::{MapRenderer, Palette, RenderStyle, RenderTarget, Scene, Trajectory, ViewCamera, DEPTH_FORMAT};
use memocc_gpu::{Context, GpuMapper};
use memocc_io::grid_file::GridFile;
use memocc_io::{FrameFolder, FrameSource, Prefetch, SourceOptions};
use winit::application::ApplicationHandler;
use winit::dpi::{LogicalSize, PhysicalPosition};
use winit::event::{ElementState, MouseButton, MouseScrollDelta, WindowEvent};
use winit::event_loop::{ActiveEventLoop, EventLoop};
use winit::keyboard::{Key, NamedKey};
use winit::window::{Window, WindowId};

/// The weights `memocc run` uses by default for SmeC on the EmbodiedScan classes.
const TRAINED: &[u8] = include_bytes!("../assets/weights/trained-embodiedscan80.safetensors");

#[derive(Parser)]
struct Args {
    /// A scene folder (see the top of examples/viewer.rs).
    scene: PathBuf,
    /// Map only the first N frames.
    #[arg(long)]
    frames: Option<usize>,
    /// `MINX,MINY,MINZ,VOXEL,NX,NY,NZ` or `embodiedscan`, as `memocc run --grid`
    /// (default: gt/grid.json's, else embodiedscan).
    #[arg(long)]
    grid: Option<GridSpec>,
    /// Close the window once N frames (or all there are) are mapped: for smoke tests.
    #[arg(long)]
    exit_after_frames: Option<usize>,
}

/// What to map: the frames and the mapper's configuration.
struct Plan {
    source: Arc<FrameFolder>,
    frames: usize,
    config: MapperConfig,
    /// No labels: every pixel is fused as class 1 ("occupied"), as `memocc run` does.
    geometry_only: bool,
}

fn plan(args: &Args) -> Result<Plan> {
    let grid_file = args.scene.join("gt/grid.json");
    let grid_file = grid_file.exists().then(|| GridFile::read(&grid_file)).transpose()?;
    let geometry_only = !args.scene.join("label-pred").is_dir();
    let labels = (!geometry_only).then(|| "label-pred".into());
    let source = FrameFolder::open(&args.scene, &SourceOptions { labels, ..Default::default() })?;
    let frames = args.frames.unwrap_or(usize::MAX).min(source.len());
    let (classes, weights) = match geometry_only {
        true => (1, Weights::prior(1 + 2)),
        false => (ClassList::embodiedscan().classes(), Weights::from_bytes(TRAINED, "trained-embodiedscan80.safetensors")?),
    };
    let mut config = match &grid_file {
        Some(g) => g.mapper_config(classes, weights),
        None => MapperConfig { scene_from_world: source.scene_from_world(), ..MapperConfig::new(GridSpec::EMBODIEDSCAN, classes, weights) },
    };
    if let Some(grid) = args.grid {
        // The truncation follows the grid, as in `memocc run`.
        (config.grid, config.truncation) = (grid, grid.half_diagonal());
    }
    Ok(Plan { source: Arc::new(source), frames, config, geometry_only })
}

/// Azimuth and elevation (radians) of the eye around `target`, at `distance`.
struct Orbit {
    target: Vec3,
    distance: f32,
    azimuth: f32,
    elevation: f32,
    /// Of the grid's bounding sphere: near and far planes bracket it.
    radius: f32,
}

impl Orbit {
    /// Starts where memocc's own pictures look from (`ViewCamera::overview`).
    fn for_grid(grid: &GridSpec, aspect: f32) -> Orbit {
        let (min, max) = grid_bounds(grid);
        let target = 0.5 * (min + max);
        let offset = ViewCamera::overview(min, max, aspect).eye() - target;
        let distance = offset.length();
        Orbit { target, distance, azimuth: offset.y.atan2(offset.x), elevation: (offset.z / distance).asin(), radius: 0.5 * (max - min).length() }
    }

    fn camera(&self, aspect: f32) -> ViewCamera {
        let ((sa, ca), (se, ce)) = (self.azimuth.sin_cos(), self.elevation.sin_cos());
        let eye = self.target + self.distance * Vec3::new(ce * ca, ce * sa, se);
        let near = (self.distance - 1.5 * self.radius).max(0.01 * self.distance);
        ViewCamera::look_at(eye, self.target, 45.0, aspect, near, self.distance + 1.5 * self.radius)
    }

    fn drag(&mut self, dx: f32, dy: f32) {
        self.azimuth -= 0.008 * dx;
        // Short of the poles, where the up vector would flip.
        self.elevation = (self.elevation + 0.008 * dy).clamp(-1.5, 1.5);
    }

    fn zoom(&mut self, steps: f32) {
        self.distance = (self.distance * 0.9f32.powf(steps)).clamp(0.05 * self.radius, 20.0 * self.radius);
    }
}

struct Viewer {
    window: Arc<Window>,
    surface: wgpu::Surface<'static>,
    surface_config: wgpu::SurfaceConfiguration,
    depth: wgpu::TextureView,
    ctx: Context,
    renderer: MapRenderer,
    mapper: GpuMapper,
    plan: Plan,
    prefetch: Prefetch,
    /// Frames taken from the folder (fused or skipped) and fused.
    taken: usize,
    fused: usize,
    centres: Vec<[f32; 3]>,
    trajectory: Trajectory,
    orbit: Orbit,
    style: RenderStyle,
    paused: bool,
    dragging: bool,
    cursor: PhysicalPosition<f64>,
}

impl Viewer {
    fn new(event_loop: &ActiveEventLoop, plan: Plan) -> Result<Viewer> {
        let attributes = Window::default_attributes().with_title("memocc viewer").with_inner_size(LogicalSize::new(1024, 768));
        let window = Arc::new(event_loop.create_window(attributes)?);
        // The display handle is what the GL backend needs; Vulkan ignores it.
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_with_display_handle_from_env(Box::new(event_loop.owned_display_handle())));
        let surface = instance.create_surface(window.clone())?;
        let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions { compatible_surface: Some(&surface), ..Default::default() }))?;
        eprintln!("adapter: {} ({:?})", adapter.get_info().name, adapter.get_info().backend);
        // The mapper's buffers outgrow the default binding limits.
        let device = wgpu::DeviceDescriptor { label: Some("memocc viewer"), required_limits: adapter.limits(), ..Default::default() };
        let (device, queue) = pollster::block_on(adapter.request_device(&device))?;
        let size = window.inner_size();
        let surface_config = surface.get_default_config(&adapter, size.width.max(1), size.height.max(1)).context("the adapter cannot present to this window")?;
        surface.configure(&device, &surface_config);
        // The adapter's info lets memocc take its lavapipe paths; watching turns a lost
        // device into an error of the next frame instead of wgpu's panic.
        let ctx = Context::from_device(device, queue).with_adapter_info(adapter.get_info());
        ctx.watch_device();
        let renderer = MapRenderer::new(&ctx, surface_config.format, plan.config.classes)?;
        if plan.geometry_only {
            renderer.set_palette(&Palette::height());
        }
        let mapper = GpuMapper::new(&ctx, plan.config.clone())?;
        // Frames decode ahead on one thread, off the event loop; the other cores are
        // left to the driver (lavapipe draws on the CPU).
        let prefetch = Prefetch::new(plan.source.clone(), (0..plan.frames).collect(), 1, 4);
        let orbit = Orbit::for_grid(&plan.config.grid, surface_config.width as f32 / surface_config.height as f32);
        let (depth, trajectory, style) = (depth_view(&ctx.device, &surface_config), Trajectory::new(&ctx, &[]), RenderStyle::for_grid(&plan.config.grid));
        Ok(Viewer { window, surface, surface_config, depth, ctx, renderer, mapper, plan, prefetch, taken: 0, fused: 0, centres: Vec::new(), trajectory, orbit, style, paused: false, dragging: false, cursor: Default::default() })
    }

    /// Fuse the next frame; one that cannot be read or fused is skipped, as `memocc run` does.
    fn map_next(&mut self) {
        let Some((i, frame)) = self.prefetch.next() else { return };
        self.taken += 1;
        let fused = frame.map_err(anyhow::Error::from).and_then(|mut frame| {
            if self.plan.geometry_only {
                frame.semantics = Semantics::Labels(vec![1; frame.pixel_count()]);
            }
            self.mapper.integrate(&frame)?;
            Ok(self.plan.config.scene_from_world.mul(&frame.camera_to_world).translation())
        });
        match fused {
            Ok(centre) => {
                self.fused += 1;
                self.centres.push(centre.map(|x| x as f32));
                self.trajectory = Trajectory::new(&self.ctx, &self.centres);
            }
            Err(e) => eprintln!("frame {}: skipped: {e:#}", self.plan.source.frame_name(i)),
        }
    }

    /// Fuse one frame, then draw: the map on screen is never more than a frame behind.
    fn redraw(&mut self) -> Result<()> {
        if !self.paused && self.taken < self.plan.frames {
            self.map_next();
            // Asked before drawing, so that a skipped draw does not stall the mapping.
            self.window.request_redraw();
        }
        let state = if self.taken == self.plan.frames { ", done" } else if self.paused { ", paused" } else { "" };
        self.window.set_title(&format!("memocc viewer: {} / {} frames mapped{state}", self.fused, self.plan.frames));
        let texture = match self.surface.get_current_texture() {
            wgpu::CurrentSurfaceTexture::Success(t) | wgpu::CurrentSurfaceTexture::Suboptimal(t) => t,
            wgpu::CurrentSurfaceTexture::Outdated | wgpu::CurrentSurfaceTexture::Lost => {
                self.surface.configure(&self.ctx.device, &self.surface_config);
                self.window.request_redraw();
                return Ok(());
            }
            // Timed out or hidden: the next redraw tries again.
            _ => return Ok(()),
        };
        let view = texture.texture.create_view(&Default::default());
        let mut encoder = self.ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("viewer frame") });
        let camera = self.orbit.camera(self.surface_config.width as f32 / self.surface_config.height as f32);
        let target = RenderTarget { color: &view, depth: &self.depth, clear: Some(wgpu::Color::WHITE) };
        let scene = Scene { voxels: Some(self.mapper.voxel_source()), mesh: None, trajectory: Some(&self.trajectory) };
        self.renderer.draw(&mut encoder, &target, &camera, &self.style, &scene)?;
        self.ctx.queue.submit([encoder.finish()]);
        self.window.pre_present_notify();
        self.ctx.queue.present(texture);
        Ok(())
    }

    fn resize(&mut self, width: u32, height: u32) {
        (self.surface_config.width, self.surface_config.height) = (width.max(1), height.max(1));
        self.surface.configure(&self.ctx.device, &self.surface_config);
        self.depth = depth_view(&self.ctx.device, &self.surface_config);
    }

    /// A cut at the highest camera centre so far: the walls stay, the ceiling goes.
    fn toggle_cut(&mut self) {
        let top = self.centres.iter().map(|c| c[2]).fold(self.style.heights[0], f32::max);
        self.style.clip_z = if self.style.clip_z.is_finite() { f32::INFINITY } else { top };
    }
}

/// The renderer's depth target, the size of the window's surface.
fn depth_view(device: &wgpu::Device, config: &wgpu::SurfaceConfiguration) -> wgpu::TextureView {
    let size = wgpu::Extent3d { width: config.width, height: config.height, depth_or_array_layers: 1 };
    let (dimension, usage) = (wgpu::TextureDimension::D2, wgpu::TextureUsages::RENDER_ATTACHMENT);
    let texture = wgpu::TextureDescriptor { label: Some("viewer depth"), size, mip_level_count: 1, sample_count: 1, dimension, format: DEPTH_FORMAT, usage, view_formats: &[] };
    device.create_texture(&texture).create_view(&Default::default())
}

struct App {
    exit_after_frames: Option<usize>,
    /// Taken when the window opens (winit creates windows only once the loop runs).
    plan: Option<Plan>,
    viewer: Option<Viewer>,
    error: Option<anyhow::Error>,
}

impl ApplicationHandler for App {
    fn resumed(&mut self, event_loop: &ActiveEventLoop) {
        let Some(plan) = self.plan.take() else { return };
        match Viewer::new(event_loop, plan) {
            Ok(viewer) => self.viewer = Some(viewer),
            Err(e) => {
                self.error = Some(e);
                event_loop.exit();
            }
        }
    }

    fn window_event(&mut self, event_loop: &ActiveEventLoop, _: WindowId, event: WindowEvent) {
        let Some(viewer) = self.viewer.as_mut() else { return };
        match event {
            WindowEvent::CloseRequested => event_loop.exit(),
            WindowEvent::Resized(size) => viewer.resize(size.width, size.height),
            WindowEvent::RedrawRequested => {
                if let Err(e) = viewer.redraw() {
                    self.error = Some(e);
                    event_loop.exit();
                } else if self.exit_after_frames.is_some_and(|n| viewer.taken >= n.min(viewer.plan.frames)) {
                    event_loop.exit();
                }
                return;
            }
            WindowEvent::KeyboardInput { event, .. } if event.state == ElementState::Pressed && !event.repeat => match event.logical_key.as_ref() {
                Key::Named(NamedKey::Escape) => event_loop.exit(),
                Key::Named(NamedKey::Space) => viewer.paused = !viewer.paused,
                Key::Character(c) if c.eq_ignore_ascii_case("c") => viewer.toggle_cut(),
                _ => return,
            },
            WindowEvent::MouseInput { state, button: MouseButton::Left, .. } => {
                viewer.dragging = state == ElementState::Pressed;
                return;
            }
            WindowEvent::CursorMoved { position, .. } => {
                let last = std::mem::replace(&mut viewer.cursor, position);
                if !viewer.dragging {
                    return;
                }
                viewer.orbit.drag((position.x - last.x) as f32, (position.y - last.y) as f32);
            }
            WindowEvent::MouseWheel { delta, .. } => viewer.orbit.zoom(match delta {
                MouseScrollDelta::LineDelta(_, y) => y,
                MouseScrollDelta::PixelDelta(p) => p.y as f32 / 40.0,
            }),
            _ => return,
        }
        viewer.window.request_redraw();
    }
}

fn main() -> Result<()> {
    let args = Args::parse();
    let plan = plan(&args).with_context(|| format!("{}: cannot map this folder", args.scene.display()))?;
    eprintln!("{}: {} frames, grid {:?}{}", args.scene.display(), plan.frames, plan.config.grid.dims, if plan.geometry_only { ", geometry only" } else { "" });
    let event_loop = EventLoop::new()?;
    let mut app = App { exit_after_frames: args.exit_after_frames, plan: Some(plan), viewer: None, error: None };
    event_loop.run_app(&mut app)?;
    if let Some(v) = &app.viewer {
        eprintln!("mapped {} of {} frames ({} skipped)", v.fused, v.plan.frames, v.taken - v.fused);
    }
    app.error.map_or(Ok(()), Err)
}
