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
pub fn read_color(path: &Path, intrinsics: memocc_core::Intrinsics) -> Result<memocc_core::ColorImage> {
    let image = image::ImageReader::open(path)
        .map_err(|source| Error::Io { path: path.into(), source })?
        .with_guessed_format()
        .map_err(|source| Error::Io { path: path.into(), source })?
        .decode()
        .map_err(|source| Error::Image { path: path.into(), source })?
        .into_rgb8();
    Ok(memocc_core::ColorImage { width: image.width(), height: image.height(), intrinsics, rgb: image.into_raw() })
}
