use std::io::Cursor;
use std::path::Path;

use image::{DynamicImage, ImageFormat, ImageReader, Limits};

use crate::{Error, Result};

/// The longest image side memocc decodes (ScanNet's colour images are 1296x968). A
/// header that claims more is refused before the decoder allocates any pixels.
pub const MAX_IMAGE_SIDE: u32 = 8192;

fn read_file(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|source| Error::Io { path: path.into(), source })
}

/// Why an image file is cut short, judged by its end marker. The JPEG decoder fills in
/// what is missing and reports success (a JPEG cut in its scan comes back grey below
/// the cut); the PNG decoder refuses a cut file ("unexpected end of file", also for a
/// missing IEND or an IDAT stream cut inside whole chunks), checked here too so that
/// the message says what happened.
fn truncation(bytes: &[u8], format: Option<ImageFormat>) -> Option<&'static str> {
    match format {
        Some(ImageFormat::Jpeg) => {
            // Entropy-coded data never holds FF D9 or FF DA (an FF byte is stuffed as
            // FF 00), so the image is whole when its end marker follows its last scan's start.
            let last = |marker: u8| bytes.windows(2).rposition(|w| w == [0xFF, marker]);
            let whole = matches!((last(0xDA), last(0xD9)), (Some(scan), Some(end)) if end > scan);
            (!whole).then_some("cannot decode image: truncated JPEG (no end-of-image marker FF D9 after its last scan)")
        }
        Some(ImageFormat::Png) => (!bytes.windows(8).any(|w| w == b"IEND\xAE\x42\x60\x82")).then_some("cannot decode image: truncated PNG (no IEND chunk)"),
        _ => None,
    }
}

/// Decode a PNG or JPEG from its bytes; `path` names it in errors.
fn decode(bytes: &[u8], path: &Path) -> Result<DynamicImage> {
    let mut reader = ImageReader::new(Cursor::new(bytes)).with_guessed_format().map_err(|source| Error::Io { path: path.into(), source })?;
    if let Some(problem) = truncation(bytes, reader.format()) {
        return Err(Error::invalid(path, problem));
    }
    let mut limits = Limits::default();
    limits.max_image_width = Some(MAX_IMAGE_SIDE);
    limits.max_image_height = Some(MAX_IMAGE_SIDE);
    reader.limits(limits);
    reader.decode().map_err(|source| Error::Image { path: path.into(), source })
}

/// A 16-bit depth PNG in metres: raw / `units_per_metre`. 0 and 65535 (7-Scenes'
/// "no reading") become 0, which the passes treat as invalid. Returns (width, height, depth).
pub fn read_depth_png(path: &Path, units_per_metre: f32) -> Result<(u32, u32, Vec<f32>)> {
    decode_depth_png(&read_file(path)?, path, units_per_metre)
}

/// [`read_depth_png`] of bytes already read; `path` names them in errors.
pub fn decode_depth_png(bytes: &[u8], path: &Path, units_per_metre: f32) -> Result<(u32, u32, Vec<f32>)> {
    let image = decode(bytes, path)?;
    let DynamicImage::ImageLuma16(depth) = image else {
        return Err(Error::invalid(path, format!("depth must be a 16-bit grey PNG, found {:?}", image.color())));
    };
    let (w, h) = depth.dimensions();
    let metres = depth.into_raw().into_iter().map(|d| if d == 0 || d == u16::MAX { 0.0 } else { d as f32 / units_per_metre }).collect();
    Ok((w, h, metres))
}

/// A 16-bit (or 8-bit) grey label PNG: (width, height, ids).
pub fn read_label_png(path: &Path) -> Result<(u32, u32, Vec<u16>)> {
    decode_label_png(&read_file(path)?, path)
}

/// [`read_label_png`] of bytes already read; `path` names them in errors.
pub fn decode_label_png(bytes: &[u8], path: &Path) -> Result<(u32, u32, Vec<u16>)> {
    let image = decode(bytes, path)?;
    let (w, h) = (image.width(), image.height());
    let ids = match image {
        DynamicImage::ImageLuma16(img) => img.into_raw(),
        DynamicImage::ImageLuma8(img) => img.into_raw().into_iter().map(u16::from).collect(),
        other => return Err(Error::invalid(path, format!("labels must be a grey PNG, found {:?}", other.color()))),
    };
    Ok((w, h, ids))
}

/// A colour image (JPEG or PNG) as RGB bytes; a truncated or corrupt file is an error
/// naming it.
pub fn read_color(path: &Path, intrinsics: memocc_core::Intrinsics, color_from_depth: memocc_core::Pose) -> Result<memocc_core::ColorImage> {
    decode_color(&read_file(path)?, path, intrinsics, color_from_depth)
}

/// [`read_color`] of bytes already read; `path` names them in errors.
pub fn decode_color(bytes: &[u8], path: &Path, intrinsics: memocc_core::Intrinsics, color_from_depth: memocc_core::Pose) -> Result<memocc_core::ColorImage> {
    let image = decode(bytes, path)?.into_rgb8();
    Ok(memocc_core::ColorImage { width: image.width(), height: image.height(), intrinsics, color_from_depth, rgb: image.into_raw() })
}

/// Intrinsics belong to one image size: a colour image of another size would sample
/// the wrong pixels. `size` is the size they were given for, where known (the folder's
/// header, or the depth image's when the colour camera is the depth camera). An image
/// of that size passes; one of the same aspect ratio gets its intrinsics scaled to it,
/// which is what resampling it to `size` would give without touching a pixel; any other
/// is refused naming the file. Where no size is known, the principal point must lie
/// within an eighth of the image's sides from its centre, as a real camera's does.
pub fn fit_color_intrinsics(path: &Path, color: &mut memocc_core::ColorImage, size: Option<(u32, u32)>) -> Result<()> {
    let (w, h) = (color.width, color.height);
    let k = &mut color.intrinsics;
    match size {
        Some((sw, sh)) if (sw, sh) == (w, h) => Ok(()),
        Some((sw, sh)) => {
            let aspect = |a: u32, b: u32| a as f64 / b as f64;
            if (aspect(w, h) / aspect(sw, sh) - 1.0).abs() > 0.01 {
                return Err(Error::invalid(path, format!("colour image is {w}x{h}, its intrinsics are for {sw}x{sh}: not the same image (another aspect ratio)")));
            }
            let (sx, sy) = (w as f32 / sw as f32, h as f32 / sh as f32);
            k.fx *= sx;
            k.fy *= sy;
            k.cx = (k.cx + 0.5) * sx - 0.5;
            k.cy = (k.cy + 0.5) * sy - 0.5;
            Ok(())
        }
        None => {
            let off = |c: f32, side: u32| (c - (side as f32 - 1.0) / 2.0).abs() > side as f32 / 8.0;
            if off(k.cx, w) || off(k.cy, h) {
                return Err(Error::invalid(
                    path,
                    format!("colour image is {w}x{h}, but its intrinsics' principal point ({}, {}) implies about {:.0}x{:.0}: not the image they describe", k.cx, k.cy, 2.0 * k.cx + 1.0, 2.0 * k.cy + 1.0),
                ));
            }
            Ok(())
        }
    }
}
