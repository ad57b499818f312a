//! Pictures of a labelled map: `topdown.png` (what a person sees looking down into the
//! room with the ceiling off) and `slices.png` (every horizontal layer), each with a
//! legend of the classes present. Text uses the public-domain 8x8 font of `font8x8`.

use image::{Rgb, RgbImage};
use memocc_core::{class_colour, ClassList, GridSpec};

const UNOBSERVED_COLOUR: [u8; 3] = [48, 48, 48];
const BACKGROUND: Rgb<u8> = Rgb([255, 255, 255]);

/// Draw `text` with its top-left corner at (x, y), `scale` pixels per font pixel.
fn draw_text(img: &mut RgbImage, x: u32, y: u32, text: &str, scale: u32, colour: [u8; 3]) {
    for (i, ch) in text.chars().enumerate() {
        let glyph = font8x8::legacy::BASIC_LEGACY[if ch.is_ascii() { ch as usize } else { b'?' as usize }];
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8 {
                if bits >> col & 1 == 1 {
                    for dy in 0..scale {
                        for dx in 0..scale {
                            let (px, py) = (x + (i as u32 * 8 + col) * scale + dx, y + row as u32 * scale + dy);
                            if px < img.width() && py < img.height() {
                                img.put_pixel(px, py, Rgb(colour));
                            }
                        }
                    }
                }
            }
        }
    }
}

fn fill(img: &mut RgbImage, x: u32, y: u32, w: u32, h: u32, colour: [u8; 3]) {
    for py in y..(y + h).min(img.height()) {
        for px in x..(x + w).min(img.width()) {
            img.put_pixel(px, py, Rgb(colour));
        }
    }
}

/// Colour of a decoded label: classes by `class_colour`, unobserved dark, free white.
fn label_colour(label: u8) -> [u8; 3] {
    if label == 255 {
        UNOBSERVED_COLOUR
    } else {
        class_colour(label as u32)
    }
}

/// The labels present (occupied classes, plus unobserved if any), in id order.
fn present(labels: &[u8]) -> Vec<u8> {
    let mut seen = [false; 256];
    for &l in labels {
        seen[l as usize] = true;
    }
    (1..=255u8).filter(|&l| seen[l as usize]).collect()
}

/// A legend column: swatch and name per label. Returns its width.
fn legend_width(entries: &[u8], classes: &ClassList) -> u32 {
    let longest = entries.iter().map(|&l| classes.name(l as u32).len()).max().unwrap_or(0) as u32;
    24 + longest * 8 + 8
}

fn draw_legend(img: &mut RgbImage, x: u32, y: u32, entries: &[u8], classes: &ClassList) {
    for (i, &l) in entries.iter().enumerate() {
        let row = y + i as u32 * 14;
        fill(img, x, row, 12, 12, label_colour(l));
        draw_text(img, x + 18, row + 2, classes.name(l as u32), 1, [0, 0, 0]);
    }
}

/// Pixels per voxel, so a 40 x 40 grid comes out about 480 px wide.
fn cell_size(grid: &GridSpec) -> u32 {
    (480 / grid.dims[0].max(grid.dims[1])).clamp(2, 24)
}

/// Looking down the z axis: each column shows its highest occupied voxel's class;
/// observed free columns white, never observed dark. +x to the right, +y up.
pub fn topdown(grid: &GridSpec, labels: &[u8], classes: &ClassList, title: &str) -> RgbImage {
    let [nx, ny, nz] = grid.dims;
    let cell = cell_size(grid);
    let mut column = vec![255u8; (nx * ny) as usize];
    for ix in 0..nx {
        for iy in 0..ny {
            let mut top = 255u8;
            for iz in 0..nz {
                let l = labels[grid.voxel_index(ix, iy, iz)];
                if l != 255 && l != 0 {
                    top = l;
                } else if l == 0 && top == 255 {
                    top = 0;
                }
            }
            column[(ix * ny + iy) as usize] = top;
        }
    }
    let entries = present(&column);
    let (map_w, map_h) = (nx * cell, ny * cell);
    let header = 24;
    let legend_h = entries.len() as u32 * 14;
    let mut img = RgbImage::from_pixel(map_w + 16 + legend_width(&entries, classes), (map_h.max(legend_h) + header + 8).max(64), BACKGROUND);
    draw_text(&mut img, 4, 6, title, 1, [0, 0, 0]);
    for ix in 0..nx {
        for iy in 0..ny {
            let l = column[(ix * ny + iy) as usize];
            fill(&mut img, ix * cell, header + (ny - 1 - iy) * cell, cell, cell, label_colour(l));
        }
    }
    draw_legend(&mut img, map_w + 12, header, &entries, classes);
    img
}

/// Every horizontal layer of the grid side by side (bottom layer first), one tile each.
pub fn slices(grid: &GridSpec, labels: &[u8], classes: &ClassList, title: &str) -> RgbImage {
    let [nx, ny, nz] = grid.dims;
    let cell = (cell_size(grid) / 2).max(2);
    let columns = (nz as f32).sqrt().ceil() as u32;
    let rows = nz.div_ceil(columns);
    let (tile_w, tile_h) = (nx * cell + 8, ny * cell + 20);
    let entries = present(labels);
    let header = 24;
    let width = columns * tile_w + 16 + legend_width(&entries, classes);
    let height = (rows * tile_h).max(entries.len() as u32 * 14) + header + 8;
    let mut img = RgbImage::from_pixel(width, height, BACKGROUND);
    draw_text(&mut img, 4, 6, title, 1, [0, 0, 0]);
    for iz in 0..nz {
        let (tx, ty) = ((iz % columns) * tile_w, header + (iz / columns) * tile_h);
        let z = grid.min[2] + (iz as f32 + 0.5) * grid.voxel;
        draw_text(&mut img, tx, ty, &format!("z {z:.2} m"), 1, [0, 0, 0]);
        for ix in 0..nx {
            for iy in 0..ny {
                let l = labels[grid.voxel_index(ix, iy, iz)];
                fill(&mut img, tx + ix * cell, ty + 12 + (ny - 1 - iy) * cell, cell, cell, label_colour(l));
            }
        }
    }
    draw_legend(&mut img, columns * tile_w + 12, header, &entries, classes);
    img
}

/// A line plot of one or more series over steps (x: step index), y in [0, 1], with a
/// legend: e.g. mIoU over the frames of a sequence, one line per fusion mode.
pub fn line_plot(title: &str, y_label: &str, series: &[(String, Vec<f64>)]) -> RgbImage {
    let (w, h, left, top, bottom, right) = (720u32, 420u32, 56u32, 32u32, 40u32, 170u32);
    let mut img = RgbImage::from_pixel(w, h, BACKGROUND);
    draw_text(&mut img, 8, 10, title, 1, [0, 0, 0]);
    let (pw, ph) = (w - left - right, h - top - bottom);
    let steps = series.iter().map(|(_, v)| v.len()).max().unwrap_or(1).max(2);
    for tick in 0..=4 {
        let y = top + ph - tick * ph / 4;
        fill(&mut img, left, y, pw, 1, [225, 225, 225]);
        draw_text(&mut img, 8, y.saturating_sub(4), &format!("{:.2}", tick as f64 / 4.0), 1, [0, 0, 0]);
    }
    fill(&mut img, left, top, 1, ph, [0, 0, 0]);
    fill(&mut img, left, top + ph, pw, 1, [0, 0, 0]);
    draw_text(&mut img, left, h - 16, &format!("step (0..{})", steps - 1), 1, [0, 0, 0]);
    draw_text(&mut img, left + pw / 2, h - 16, y_label, 1, [0, 0, 0]);
    let at = |i: usize, v: f64| {
        let x = left as f64 + i as f64 / (steps - 1) as f64 * pw as f64;
        let y = (top + ph) as f64 - v.clamp(0.0, 1.0) * ph as f64;
        (x, y)
    };
    for (s, (name, values)) in series.iter().enumerate() {
        let colour = class_colour(3 + s as u32 * 5);
        for i in 1..values.len() {
            let ((x0, y0), (x1, y1)) = (at(i - 1, values[i - 1]), at(i, values[i]));
            let n = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as u32).max(1);
            for t in 0..=n {
                let f = t as f64 / n as f64;
                fill(&mut img, (x0 + f * (x1 - x0)) as u32, (y0 + f * (y1 - y0)) as u32, 2, 2, colour);
            }
        }
        let ly = top + s as u32 * 14;
        fill(&mut img, w - right + 10, ly + 4, 14, 3, colour);
        draw_text(&mut img, w - right + 28, ly, name, 1, [0, 0, 0]);
    }
    img
}

/// What a rendered view's legend explains.
pub enum Legend<'a> {
    /// The classes present in the map (labels 1..=254), by name.
    Classes(&'a [u8], &'a ClassList),
    /// The height ramp (`memocc_core::render::height_colour`) from `low` to `high` metres.
    Height(f32, f32),
    /// Nothing to explain (the fused colours of the frames).
    None,
}

/// A rendered view (`render.png`) with a title above it and its legend beside it.
pub fn framed_view(view: &RgbImage, title: &str, legend: Legend) -> RgbImage {
    let header = 24;
    let (entries, legend_w, legend_h) = match &legend {
        Legend::Classes(labels, classes) => {
            let entries = present(labels).into_iter().filter(|&l| l != 255).collect::<Vec<_>>();
            let w = legend_width(&entries, classes);
            (entries.clone(), w, entries.len() as u32 * 14)
        }
        Legend::Height(..) => (Vec::new(), 120, 12 * 14),
        Legend::None => (Vec::new(), 0, 0),
    };
    let (w, h) = (view.width() + if legend_w > 0 { 16 + legend_w } else { 0 }, header + view.height().max(legend_h));
    let mut img = RgbImage::from_pixel(w, h, BACKGROUND);
    image::imageops::replace(&mut img, view, 0, header as i64);
    draw_text(&mut img, 4, 6, title, 1, [0, 0, 0]);
    let x = view.width() + 12;
    match legend {
        Legend::Classes(_, classes) => draw_legend(&mut img, x, header, &entries, classes),
        Legend::Height(low, high) => {
            draw_text(&mut img, x, header + 2, &format!("z {high:.2} m"), 1, [0, 0, 0]);
            for i in 0..10u32 {
                let z = high - (high - low) * i as f32 / 9.0;
                let c = memocc_core::render::height_colour(z, low, high).map(|v| (v * 255.0).round() as u8);
                fill(&mut img, x, header + 16 + i * 14, 24, 14, c);
            }
            draw_text(&mut img, x, header + 16 + 10 * 14 + 4, &format!("z {low:.2} m"), 1, [0, 0, 0]);
        }
        Legend::None => {}
    }
    img
}
