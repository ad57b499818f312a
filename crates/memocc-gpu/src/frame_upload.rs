//! How a frame's depth and colour reach [`crate::GpuTsdf`]: written by the host into one
//! of two persistently reused staging buffers (depth as it is, colour packed to one
//! r32uint texel per pixel, rows at the texture copy's pitch) and copied into the
//! frame's textures by the frame's own submission. A buffer is mapped again right after
//! that submission; the map completes in the frame's own wait. (`write_buffer` took ~0.7
//! ms a frame on lavapipe, mostly fresh staging memory each frame.)
//!
//! Two buffers so that the next frame can be written while the GPU works on this one
//! ([`FrameUpload::stage`]): its call then finds it staged and only submits.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use memocc_core::Frame;

use crate::{Context, Error, Result};

/// Where a staged frame's images lie in its buffer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Layout {
    pub depth_size: (u32, u32),
    /// (0, 0): the frame has no colour.
    pub color_size: (u32, u32),
    /// Bytes per row (copies into a texture need rows aligned to 256 bytes).
    pub depth_pitch: u32,
    pub color_pitch: u32,
}

impl Layout {
    pub fn color_offset(&self) -> u64 {
        self.depth_pitch as u64 * self.depth_size.1 as u64
    }

    fn bytes(&self) -> u64 {
        self.color_offset() + self.color_pitch as u64 * self.color_size.1 as u64
    }
}

/// Which frame a staging buffer holds: its size, pose and buffers' addresses, and a
/// sample of its values (a caller that staged one frame and then integrates another,
/// even one decoded into the same memory, uploads it anew).
#[derive(Clone, Debug, PartialEq)]
struct Fingerprint {
    size: (u32, u32),
    pose: [u64; 16],
    addresses: (usize, usize),
    sample: u64,
}

impl Fingerprint {
    fn of(frame: &Frame) -> Fingerprint {
        let depth = frame.depth.as_deref().unwrap_or(&[]);
        let rgb = frame.color.as_ref().map_or(&[][..], |c| &c.rgb[..]);
        // FNV-1a over 256 depth values and 256 colour bytes spread over the images.
        let mut h = 0xCBF2_9CE4_8422_2325u64;
        let mut mix = |v: u64| h = (h ^ v).wrapping_mul(0x100_0000_01B3);
        for i in (0..depth.len()).step_by(depth.len().div_ceil(256).max(1)) {
            mix(depth[i].to_bits() as u64);
        }
        for i in (0..rgb.len()).step_by(rgb.len().div_ceil(256).max(1)) {
            mix(rgb[i] as u64);
        }
        let rows = frame.camera_to_world.0;
        Fingerprint {
            size: (frame.width, frame.height),
            pose: std::array::from_fn(|i| rows[i / 4][i % 4].to_bits()),
            addresses: (depth.as_ptr() as usize, rgb.as_ptr() as usize),
            sample: h,
        }
    }
}

struct Staging {
    buffer: wgpu::Buffer,
    mapped: Arc<AtomicBool>,
    layout: Layout,
}

#[derive(Default)]
pub(crate) struct FrameUpload {
    buffers: [Option<Staging>; 2],
    /// The buffer the next frame goes into.
    next: usize,
    /// A frame written ahead by `stage`, not yet submitted: its buffer and which frame.
    staged: Option<(usize, Fingerprint)>,
    /// The buffer of the frame being submitted.
    in_flight: Option<usize>,
    /// Zero depth for a frame without one, and a row of packed colour, reused.
    zeros: Vec<f32>,
    packed: Vec<u32>,
}

/// Bytes per staging row of a `width`-texel image of 4-byte texels.
fn row_pitch(width: u32) -> u32 {
    (width * 4).next_multiple_of(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT)
}

impl FrameUpload {
    /// The staging buffer holding `frame` and where its images lie: the one `stage` wrote
    /// it into, else one written now. The caller copies it into the frame's textures in
    /// its next submission (`buffer`) and then calls [`Self::submitted`].
    pub fn frame(&mut self, ctx: &Context, frame: &Frame) -> Result<(usize, Layout)> {
        let i = match self.staged.take() {
            Some((i, fingerprint)) if fingerprint == Fingerprint::of(frame) => i,
            Some((discarded, _)) => {
                // Staged for another frame: that buffer is free again.
                self.remap(discarded);
                self.write(ctx, frame)?
            }
            None => self.write(ctx, frame)?,
        };
        self.in_flight = Some(i);
        Ok((i, self.buffers[i].as_ref().expect("written").layout))
    }

    pub fn buffer(&self, i: usize) -> &wgpu::Buffer {
        &self.buffers[i].as_ref().expect("written").buffer
    }

    /// After the submission that copied the frame out of its buffer: map that buffer
    /// again (the map completes in the frame's wait).
    pub fn submitted(&mut self) {
        if let Some(i) = self.in_flight.take() {
            self.remap(i);
        }
    }

    fn remap(&self, i: usize) {
        if let Some(s) = &self.buffers[i] {
            let flag = s.mapped.clone();
            s.buffer.slice(..).map_async(wgpu::MapMode::Write, move |r| {
                if r.is_ok() {
                    flag.store(true, Ordering::Release);
                }
            });
        }
    }

    /// Write `frame` ahead, into the buffer the frame in flight does not use. A frame that
    /// cannot be written is left for its own call, which then refuses it.
    pub fn stage(&mut self, ctx: &Context, frame: &Frame) {
        self.staged = self.write(ctx, frame).ok().map(|i| (i, Fingerprint::of(frame)));
    }

    /// Validate `frame` and write it into the next buffer; returns that buffer.
    fn write(&mut self, ctx: &Context, frame: &Frame) -> Result<usize> {
        frame.validate(memocc_core::LiftMode::Depth)?;
        // Depth as it is: the shaders test its validity (`0 < d <= depth_max`, which NaN
        // fails) themselves.
        let depth: &[f32] = match &frame.depth {
            Some(d) => d,
            None => {
                self.zeros.clear();
                self.zeros.resize(frame.pixel_count(), 0.0);
                &self.zeros
            }
        };
        let rgb: &[u8] = match &frame.color {
            Some(c) if c.rgb.len() != c.width as usize * c.height as usize * 3 => {
                return Err(memocc_core::Error::InvalidFrame(format!("colour has {} bytes for {}x{} RGB", c.rgb.len(), c.width, c.height)).into());
            }
            Some(c) => &c.rgb,
            None => &[],
        };
        let color_size = frame.color.as_ref().map_or((0, 0), |c| (c.width, c.height));
        let layout = Layout {
            depth_size: (frame.width, frame.height),
            color_size,
            depth_pitch: row_pitch(frame.width),
            color_pitch: if rgb.is_empty() { 0 } else { row_pitch(color_size.0) },
        };
        let i = self.next;
        let need = layout.bytes();
        if self.buffers[i].as_ref().is_none_or(|s| s.buffer.size() < need) {
            let buffer = ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("tsdf frame upload"),
                size: need,
                usage: wgpu::BufferUsages::MAP_WRITE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: true,
            });
            self.buffers[i] = Some(Staging { buffer, mapped: Arc::new(AtomicBool::new(true)), layout });
        }
        let s = self.buffers[i].as_mut().expect("made above");
        if !s.mapped.load(Ordering::Acquire) {
            ctx.device.poll(wgpu::PollType::Wait { submission_index: None, timeout: Some(crate::POLL_TIMEOUT) })?;
            if !s.mapped.load(Ordering::Acquire) {
                return Err(Error::Readback { what: "tsdf frame upload", detail: "staging buffer did not map".into() });
            }
        }
        {
            let mut view = s.buffer.slice(..need).get_mapped_range_mut().map_err(|e| Error::Readback { what: "tsdf frame upload", detail: e.to_string() })?;
            // Row by row at the copy's pitch (the mapping is write-only: colour is packed
            // on the host first, r | g << 8 | b << 16, one r32uint texel).
            let w = frame.width as usize;
            for (y, row) in depth.chunks_exact(w).enumerate() {
                let at = y * layout.depth_pitch as usize;
                view.slice(at..at + 4 * w).copy_from_slice(bytemuck::cast_slice(row));
            }
            if layout.color_pitch > 0 {
                let cw = color_size.0 as usize;
                // One row at a time through a row buffer that stays in cache (a whole
                // packed image first cost another 1.2 MB written and read a frame).
                self.packed.resize(cw, 0);
                for (y, row) in rgb.chunks_exact(3 * cw).enumerate() {
                    memocc_core::cpu::tsdf_integrate::pack_rgb_into(row, bytemuck::cast_slice_mut(&mut self.packed));
                    let at = layout.color_offset() as usize + y * layout.color_pitch as usize;
                    view.slice(at..at + 4 * cw).copy_from_slice(bytemuck::cast_slice(&self.packed));
                }
            }
        }
        s.buffer.unmap();
        s.mapped.store(false, Ordering::Release);
        s.layout = layout;
        self.next = 1 - i;
        Ok(i)
    }
}
