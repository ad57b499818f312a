use std::path::Path;

use crate::{Error, Result};

/// A 16-bit depth PNG in metres: raw / `units_per_metre`. 0 and 65535 (7-Scenes'
/// "no reading") become 0, which the passes treat as invalid. Returns (width, height, depth).
pub fn read_depth_png(path: &Path, units_per_metre: f32) -> Result<(u32, u32, Vec<f32>)> {
    let image = image::ImageReader::open(path)
        .map_err(|source| Error::Io { path: path.into(), source })?
        .decode()
        .map_err(|source| Error::Image { path: path.into(), source })?;
    let image::DynamicImage::ImageLuma16(depth) = image else {
        return Err(Error::invalid(path, format!("depth must be a 16-bit grey PNG, found {:?}", image.color())));
    };
    let (w, h) = depth.dimensions();
    let metres = depth.into_raw().into_iter().map(|d| if d == 0 || d == u16::MAX { 0.0 } else { d as f32 / units_per_metre }).collect();
    Ok((w, h, metres))
}

/// A 16-bit (or 8-bit) grey label PNG: (width, height, ids).
pub fn read_label_png(path: &Path) -> Result<(u32, u32, Vec<u16>)> {
    let image = image::ImageReader::open(path)
        .map_err(|source| Error::Io { path: path.into(), source })?
        .decode()
        .map_err(|source| Error::Image { path: path.into(), source })?;
    let (w, h) = (image.width(), image.height());
    let ids = match image {
        image::DynamicImage::ImageLuma16(img) => img.into_raw(),
        image::DynamicImage::ImageLuma8(img) => img.into_raw().into_iter().map(u16::from).collect(),
        other => return Err(Error::invalid(path, format!("labels must be a grey PNG, found {:?}", other.color()))),
    };
    Ok((w, h, ids))
}

/// A colour image (JPEG or PNG) as RGB bytes; a truncated or corrupt file is an error
/// naming it.
pub fn read_color(path: &Path, intrinsics: memocc_core::Intrinsics, color_from_depth: memocc_core::Pose) -> Result<memocc_core::ColorImage> {
    let image = image::ImageReader::open(path)
        .map_err(|source| Error::Io { path: path.into(), source })?
        .with_guessed_format()
        .map_err(|source| Error::Io { path: path.into(), source })?
        .decode()
        .map_err(|source| Error::Image { path: path.into(), source })?
        .into_rgb8();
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
