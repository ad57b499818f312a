//! Class lists and their colours. The EmbodiedScan and NYU40 lists ship as
//! assets/classes/*.tsv (`id<TAB>name`, id 0 = empty).

use crate::{Error, Result};

const EMBODIEDSCAN_TSV: &str = include_str!("../../../assets/classes/embodiedscan.tsv");
const NYU40_TSV: &str = include_str!("../../../assets/classes/nyu40.tsv");

#[derive(Clone, Debug, PartialEq)]
pub struct ClassList {
    /// Index = class id; entry 0 is "empty".
    names: Vec<String>,
}

impl ClassList {
    /// The 80 EmbodiedScan occupancy classes.
    pub fn embodiedscan() -> ClassList {
        ClassList::parse(EMBODIEDSCAN_TSV, "assets/classes/embodiedscan.tsv").expect("the shipped class list is valid")
    }

    /// The 40 NYU Depth v2 classes, numbered as ScanNet's `nyu40id` column.
    pub fn nyu40() -> ClassList {
        ClassList::parse(NYU40_TSV, "assets/classes/nyu40.tsv").expect("the shipped class list is valid")
    }

    /// `id<TAB>name` lines, ids 0, 1, 2, ... in order; `#` starts a comment line.
    pub fn parse(text: &str, origin: &str) -> Result<ClassList> {
        let mut names = Vec::new();
        for (line_no, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty() && !l.starts_with('#')) {
            let bad = |what: &str| Error::Config(format!("{origin}:{}: {what}", line_no + 1));
            let (id, name) = line.split_once('\t').ok_or_else(|| bad("expected `id<TAB>name`"))?;
            let id: usize = id.trim().parse().map_err(|_| bad("id is not a number"))?;
            if id != names.len() {
                return Err(bad(&format!("id {id} out of order, expected {}", names.len())));
            }
            names.push(name.trim().to_string());
        }
        if names.len() < 2 || names.len() > 255 {
            return Err(Error::Config(format!("{origin}: {} entries; expected empty plus 1..=254 classes", names.len())));
        }
        Ok(ClassList { names })
    }

    /// K: classes, not counting "empty".
    pub fn classes(&self) -> u32 {
        self.names.len() as u32 - 1
    }

    /// Name of a decoded label: a class, "empty", "unknown class" (K + 1) or "unobserved" (255).
    pub fn name(&self, id: u32) -> &str {
        match id {
            255 => "unobserved",
            _ if (id as usize) < self.names.len() => &self.names[id as usize],
            _ => "unknown class",
        }
    }

    pub fn id(&self, name: &str) -> Option<u32> {
        self.names.iter().position(|n| n == name).map(|i| i as u32)
    }
}

/// A fixed colour per label id: hand-picked for the large structural classes so maps read
/// at a glance (floor brown, wall grey), golden-angle hues for the rest.
pub fn class_colour(id: u32) -> [u8; 3] {
    match id {
        0 => [255, 255, 255],
        1 => [152, 118, 84],
        2 => [174, 174, 174],
        255 => [40, 40, 40],
        _ => {
            let hue = (id as f32 * 137.508).rem_euclid(360.0);
            let (s, v) = (0.65 + 0.25 * ((id % 3) as f32 / 2.0), 0.95 - 0.2 * ((id % 2) as f32));
            hsv_to_rgb(hue, s, v)
        }
    }
}

fn hsv_to_rgb(h: f32, s: f32, v: f32) -> [u8; 3] {
    let c = v * s;
    let x = c * (1.0 - ((h / 60.0).rem_euclid(2.0) - 1.0).abs());
    let (r, g, b) = match (h / 60.0) as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    [r, g, b].map(|u| ((u + m) * 255.0).round() as u8)
}
