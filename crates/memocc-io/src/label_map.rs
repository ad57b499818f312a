//! ScanNet's raw label ids mapped through `scannetv2-labels.combined.tsv` to the class
//! space the mapper uses: NYU40 (its `nyu40id` column) or the EmbodiedScan 80 classes
//! by name (the category, then the raw category, then the NYU40 class name, matched
//! case-insensitively; raw categories without an EmbodiedScan class become 0, void).

use std::collections::HashMap;
use std::path::Path;

use memocc_core::ClassList;

use crate::{Error, Result};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LabelSpace {
    EmbodiedScan,
    Nyu40,
}

impl LabelSpace {
    pub fn classes(self) -> u32 {
        match self {
            LabelSpace::EmbodiedScan => 80,
            LabelSpace::Nyu40 => 40,
        }
    }
}

/// Raw ScanNet id -> class id. Id 0 (unannotated) maps to 0.
#[derive(Clone, Debug)]
pub struct LabelMap {
    map: HashMap<u16, u16>,
    origin: String,
}

impl LabelMap {
    pub fn read(path: &Path, space: LabelSpace) -> Result<LabelMap> {
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io { path: path.into(), source })?;
        Self::parse(&text, space, &path.display().to_string())
    }

    pub fn parse(text: &str, space: LabelSpace, origin: &str) -> Result<LabelMap> {
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().unwrap_or("").split('\t').collect();
        let column = |name: &str| {
            header.iter().position(|h| *h == name).ok_or_else(|| Error::invalid(origin, format!("no '{name}' column in the header")))
        };
        let (id_col, raw_col, cat_col, nyu_col, nyu_name_col) =
            (column("id")?, column("raw_category")?, column("category")?, column("nyu40id")?, column("nyu40class")?);
        let classes = ClassList::embodiedscan();
        let by_name: HashMap<String, u32> = (1..=classes.classes()).map(|i| (classes.name(i).to_lowercase(), i)).collect();
        let mut map = HashMap::from([(0u16, 0u16)]);
        for (n, line) in lines.enumerate().filter(|(_, l)| !l.trim().is_empty()) {
            let cells: Vec<&str> = line.split('\t').collect();
            let cell = |c: usize| cells.get(c).copied().unwrap_or("").trim();
            let bad = |what: String| Error::invalid(origin, format!("line {}: {what}", n + 2));
            let id: u16 = cell(id_col).parse().map_err(|_| bad(format!("id '{}' is not a number", cell(id_col))))?;
            let target = match space {
                LabelSpace::Nyu40 => match cell(nyu_col) {
                    "" => 0,
                    v => v.parse::<u16>().ok().filter(|&v| v <= 40).ok_or_else(|| bad(format!("nyu40id '{v}' is not in 0..=40")))?,
                },
                LabelSpace::EmbodiedScan => [cat_col, raw_col, nyu_name_col]
                    .iter()
                    .find_map(|&c| by_name.get(&cell(c).to_lowercase()))
                    .map_or(0, |&v| v as u16),
            };
            map.insert(id, target);
        }
        Ok(LabelMap { map, origin: origin.into() })
    }

    /// Map a label image in place; an id the table does not know is an error naming
    /// the image and the id (a wrong table would silently mislabel everything).
    pub fn apply(&self, ids: &mut [u16], image: &Path) -> Result<()> {
        for id in ids.iter_mut() {
            *id = *self.map.get(id).ok_or_else(|| Error::invalid(image, format!("label id {id} is not in {}", self.origin)))?;
        }
        Ok(())
    }
}
