//! memocc in a browser: [`start`] opens WebGPU for a canvas, maps the demo room one frame
//! per animation frame and draws the map on the canvas as the view orbits it.
//!
//! The browser never lets a page block, so this uses only what returns at once: the
//! hits geometry (the TSDF layer reads its table back every frame), no memory bank, no
//! `read_*`, and `GpuMapper::integrate` (`integrate_profiled` times stages with
//! `std::time::Instant`, which panics on wasm32). Its wait for the frame before last is
//! a device poll, which WebGPU answers at once, so the page counts frames in flight
//! itself and fuses the next one only when the GPU has caught up. [`MapRenderer`] draws
//! from the mapper's own buffers: the map never comes back to the page.
//!
//! Progress is on `window`, for the page and web/test.mjs: `memoccFrames` (frames
//! fused), `memoccDrawn` (the frames of the map on the canvas, when copied there: the
//! GPU may be behind), and `memoccError` once something failed.

mod room;

use std::cell::{Cell, RefCell};
use std::rc::Rc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use glam::{Quat, Vec3};
use memocc_core::render::grid_bounds;
use memocc_core::{MapperConfig, Pose, Weights};
use memocc_gpu::render::{MapRenderer, RenderStyle, RenderTarget, Scene, ViewCamera, DEPTH_FORMAT};
use memocc_gpu::{Context, GpuMapper, MAX_FRAMES_IN_FLIGHT};
use wasm_bindgen::prelude::*;
use wasm_bindgen::JsCast;

/// Frames of the camera's walk, and their size: small, for software WebGPU.
const FRAMES: usize = 90;
const FRAME_SIZE: (u32, u32) = (128, 96);
/// The view's turn per animation frame, radians.
const ORBIT_STEP: f32 = 0.004;
/// The copied picture's format: the byte order of the canvas's `ImageData`.
const COPY_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;

/// Map the demo room on the canvas with id `canvas_id` (its width and height attributes
/// size the picture). With `copy`, draw into a texture and copy each picture into the
/// canvas's 2D context instead of presenting to its WebGPU context: headless Chromium
/// on SwiftShader cannot present a WebGPU canvas (web/README.md). Resolves once the
/// first frame is scheduled.
#[wasm_bindgen]
pub async fn start(canvas_id: String, copy: bool) -> Result<(), JsValue> {
    std::panic::set_hook(Box::new(|info| {
        console_error_panic_hook::hook(info);
        set("memoccError", &info.to_string().into());
    }));
    animate(Page::new(&canvas_id, copy).await.map_err(|e| fail(&e))?);
    Ok(())
}

struct Page {
    ctx: Context,
    output: Output,
    size: (u32, u32),
    depth: wgpu::TextureView,
    mapper: GpuMapper,
    renderer: MapRenderer,
    style: RenderStyle,
    poses: Vec<Pose>,
    /// Frames submitted that the GPU has not finished (`on_submitted_work_done`).
    in_flight: Arc<AtomicUsize>,
    angle: f32,
}

/// Where the pictures go.
enum Output {
    Canvas { surface: wgpu::Surface<'static>, config: wgpu::SurfaceConfiguration },
    Copy(CanvasCopy),
}

impl Page {
    async fn new(canvas_id: &str, copy: bool) -> Result<Page, String> {
        let canvas: web_sys::HtmlCanvasElement = web_sys::window()
            .and_then(|w| w.document()?.get_element_by_id(canvas_id))
            .and_then(|e| e.dyn_into().ok())
            .ok_or_else(|| format!("no <canvas id=\"{canvas_id}\"> on the page"))?;
        let size = (canvas.width().max(1), canvas.height().max(1));
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor { backends: wgpu::Backends::BROWSER_WEBGPU, ..wgpu::InstanceDescriptor::new_without_display_handle() });
        let surface = match copy {
            true => None,
            false => Some(instance.create_surface(wgpu::SurfaceTarget::Canvas(canvas.clone())).map_err(|e| format!("no WebGPU canvas context: {e}"))?),
        };
        let options = wgpu::RequestAdapterOptions { compatible_surface: surface.as_ref(), ..Default::default() };
        let adapter = instance.request_adapter(&options).await.map_err(|e| format!("no WebGPU adapter: {e}"))?;
        // As `Context::headless_async`: the adapter's own limits, not WebGPU's defaults.
        let descriptor = wgpu::DeviceDescriptor { label: Some("memocc web"), required_limits: adapter.limits(), ..Default::default() };
        let (device, queue) = adapter.request_device(&descriptor).await.map_err(|e| format!("no WebGPU device: {e}"))?;
        // WebGPU reports invalid use later, on the device: to the page, not as a panic.
        device.on_uncaptured_error(Arc::new(|e| drop(fail(&e.to_string()))));
        device.set_device_lost_callback(|reason, message| drop(fail(&format!("the WebGPU device was lost ({reason:?}): {message}"))));
        let output = match surface {
            Some(surface) => {
                let config = surface.get_default_config(&adapter, size.0, size.1).ok_or("the adapter cannot draw to this canvas")?;
                surface.configure(&device, &config);
                Output::Canvas { surface, config }
            }
            None => Output::Copy(CanvasCopy::new(&device, &canvas, size)?),
        };
        let format = match &output {
            Output::Canvas { config, .. } => config.format,
            Output::Copy(_) => COPY_FORMAT,
        };
        let ctx = Context::from_device(device, queue);
        let grid = room::grid();
        let config = MapperConfig::new(grid, room::CLASSES, Weights::prior(room::CLASSES as usize + 2));
        let mapper = GpuMapper::new(&ctx, config).map_err(|e| e.to_string())?;
        let renderer = MapRenderer::new(&ctx, format, room::CLASSES).map_err(|e| e.to_string())?;
        let depth = texture(&ctx.device, "memocc web depth", DEPTH_FORMAT, size, wgpu::TextureUsages::RENDER_ATTACHMENT).create_view(&Default::default());
        let (style, poses) = (RenderStyle::for_grid(&grid), room::walk(FRAMES));
        Ok(Page { ctx, output, size, depth, mapper, renderer, style, poses, in_flight: Default::default(), angle: 0.0 })
    }

    /// One animation frame: fuse the walk's next frame while there is one (and the GPU
    /// keeps up), then draw.
    fn frame(&mut self) -> Result<(), String> {
        let fused = self.mapper.frames_integrated() as usize;
        let pose = self.poses.get(fused).filter(|_| self.in_flight.load(Ordering::Relaxed) < MAX_FRAMES_IN_FLIGHT);
        if let Some(&pose) = pose {
            self.mapper.integrate(&room::render(pose, FRAME_SIZE.0, FRAME_SIZE.1)).map_err(|e| e.to_string())?;
            set("memoccFrames", &(fused as u32 + 1).into());
            self.in_flight.fetch_add(1, Ordering::Relaxed);
            let in_flight = self.in_flight.clone();
            self.ctx.queue.on_submitted_work_done(move || _ = in_flight.fetch_sub(1, Ordering::Relaxed));
        }
        let (camera, ctx, depth, style) = (self.camera(), &self.ctx, &self.depth, &self.style);
        let (renderer, scene) = (&mut self.renderer, Scene { voxels: Some(self.mapper.voxel_source()), ..Default::default() });
        let mut draw = |color: &wgpu::TextureView| {
            let mut encoder = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("memocc web frame") });
            let target = RenderTarget { color, depth, clear: Some(wgpu::Color::WHITE) };
            renderer.draw(&mut encoder, &target, &camera, style, &scene).map_err(|e| e.to_string())?;
            Ok::<_, String>(encoder)
        };
        match &self.output {
            Output::Canvas { surface, config } => {
                let texture = match surface.get_current_texture() {
                    wgpu::CurrentSurfaceTexture::Success(t) | wgpu::CurrentSurfaceTexture::Suboptimal(t) => t,
                    // Lost or not ready: configure again and draw at the next animation frame.
                    _ => {
                        surface.configure(&ctx.device, config);
                        return Ok(());
                    }
                };
                let encoder = draw(&texture.texture.create_view(&Default::default()))?;
                ctx.queue.submit([encoder.finish()]);
                ctx.queue.present(texture);
            }
            // The last picture is still on its way to the canvas.
            Output::Copy(copy) if copy.busy.get() => return Ok(()),
            Output::Copy(copy) => {
                let mut encoder = draw(&copy.view)?;
                copy.record(&mut encoder);
                ctx.queue.submit([encoder.finish()]);
                copy.show(self.mapper.frames_integrated());
            }
        }
        self.angle += ORBIT_STEP;
        Ok(())
    }

    /// memocc's overview of the grid (`ViewCamera::overview`), turned about the
    /// vertical through the grid's centre by `angle`.
    fn camera(&self) -> ViewCamera {
        let (min, max) = grid_bounds(&self.mapper.config().grid);
        let aspect = self.size.0 as f32 / self.size.1 as f32;
        let centre = 0.5 * (min + max);
        let eye: Vec3 = centre + Quat::from_rotation_z(self.angle) * (ViewCamera::overview(min, max, aspect).eye() - centre);
        ViewCamera::looking(eye, centre, min, max, aspect)
    }
}

/// A picture drawn into a texture, copied to a buffer and from there, once mapped (a
/// promise, not a wait), into a 2D canvas. One picture at a time is on its way.
struct CanvasCopy {
    texture: wgpu::Texture,
    view: wgpu::TextureView,
    rows: wgpu::Buffer,
    /// Bytes per row in `rows` (copies pad rows to 256 bytes).
    pitch: u32,
    canvas: web_sys::CanvasRenderingContext2d,
    busy: Rc<Cell<bool>>,
}

impl CanvasCopy {
    fn new(device: &wgpu::Device, canvas: &web_sys::HtmlCanvasElement, (width, height): (u32, u32)) -> Result<CanvasCopy, String> {
        let usage = wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC;
        let texture = texture(device, "memocc web picture", COPY_FORMAT, (width, height), usage);
        let pitch = (4 * width).next_multiple_of(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT);
        let usage = wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ;
        let rows = device.create_buffer(&wgpu::BufferDescriptor { label: Some("memocc web picture rows"), size: (pitch * height) as u64, usage, mapped_at_creation: false });
        let canvas = canvas.get_context("2d").ok().flatten().and_then(|c| c.dyn_into().ok()).ok_or("the canvas has no 2D context")?;
        Ok(CanvasCopy { view: texture.create_view(&Default::default()), texture, rows, pitch, canvas, busy: Default::default() })
    }

    fn record(&self, encoder: &mut wgpu::CommandEncoder) {
        let layout = wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(self.pitch), rows_per_image: None };
        encoder.copy_texture_to_buffer(self.texture.as_image_copy(), wgpu::TexelCopyBufferInfo { buffer: &self.rows, layout }, self.texture.size());
    }

    /// Once the copy is done: the rows, unpadded, onto the canvas, and `memoccDrawn`
    /// says the picture shows the map of `frames` frames.
    fn show(&self, frames: u32) {
        self.busy.set(true);
        let (rows, canvas, busy, pitch, width, height) = (self.rows.clone(), self.canvas.clone(), self.busy.clone(), self.pitch as usize, self.texture.width(), self.texture.height());
        self.rows.map_async(wgpu::MapMode::Read, .., move |mapped| {
            if let (Ok(()), Ok(view)) = (mapped, rows.get_mapped_range(..)) {
                let pixels: Vec<u8> = view.chunks(pitch).flat_map(|row| &row[..4 * width as usize]).copied().collect();
                drop(view);
                let image = web_sys::ImageData::new_with_u8_clamped_array_and_sh(wasm_bindgen::Clamped(&pixels), width, height);
                match image.and_then(|image| canvas.put_image_data(&image, 0.0, 0.0)) {
                    Ok(()) => set("memoccDrawn", &frames.into()),
                    Err(e) => drop(fail(&format!("could not put the picture on the canvas: {e:?}"))),
                }
            }
            rows.unmap();
            busy.set(false);
        });
    }
}

/// Run `page.frame()` at every animation frame until something fails. The callback
/// keeps itself alive through the cell it schedules itself from (a cycle, on purpose:
/// the page runs as long as it is open).
fn animate(mut page: Page) {
    type Callback = Rc<RefCell<Option<Closure<dyn FnMut()>>>>;
    let callback: Callback = Default::default();
    let next = callback.clone();
    let request = |c: &Callback| {
        let window = web_sys::window().expect("a page has a window");
        window.request_animation_frame(c.borrow().as_ref().expect("set").as_ref().unchecked_ref()).expect("requestAnimationFrame");
    };
    // After a failure (here or on the device) the page keeps its last picture.
    *callback.borrow_mut() = Some(Closure::new(move || match page.frame() {
        Ok(()) if !failed() => request(&next),
        Ok(()) => {}
        Err(e) => drop(fail(&e)),
    }));
    request(&callback);
}

fn texture(device: &wgpu::Device, label: &str, format: wgpu::TextureFormat, (width, height): (u32, u32), usage: wgpu::TextureUsages) -> wgpu::Texture {
    device.create_texture(&wgpu::TextureDescriptor {
        label: Some(label),
        size: wgpu::Extent3d { width, height, depth_or_array_layers: 1 },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format,
        usage,
        view_formats: &[],
    })
}

/// Report `message` on the console and as `window.memoccError` (the first one stays).
fn fail(message: &str) -> JsValue {
    web_sys::console::error_1(&message.into());
    if !failed() {
        set("memoccError", &message.into());
    }
    message.into()
}

fn failed() -> bool {
    web_sys::window().and_then(|w| js_sys::Reflect::get(&w, &"memoccError".into()).ok()).is_some_and(|e| e.is_truthy())
}

fn set(key: &str, value: &JsValue) {
    if let Some(window) = web_sys::window() {
        let _ = js_sys::Reflect::set(&window, &key.into(), value);
    }
}
