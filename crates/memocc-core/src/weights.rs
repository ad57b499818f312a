//! The weights file: parameters of MemOcc's write and read gates (and an optional
//! classification head and learned bank key layer) as a safetensors file whose tensor names are exactly those of a
//! PyTorch `state_dict`, so weights trained in PyTorch load without conversion.
//!
//! Loading is strict on purpose: a weights file that is silently misread (a dropped
//! tensor, a converted dtype, a NaN) gives a map that looks plausible and is wrong.

use std::collections::BTreeMap;
#[cfg(feature = "fs")]
use std::path::Path;

use safetensors::{Dtype, SafeTensorError, SafeTensors};

use crate::error::{Error, Result};

/// The shaders keep H accumulators in a fixed-size private array.
pub const MAX_HIDDEN: usize = 16;
pub const FORMAT: &str = "memocc-weights";
pub const FORMAT_VERSION: u32 = 1;

const DEFAULT_TAU: f32 = 8.0;
const DEFAULT_C_MAX: f32 = 64.0;
const PRIOR_HIDDEN: usize = 8;
/// Index of kernel tap (1, 1, 1) in a 3x3x3 kernel: the voxel itself.
const CENTRE_TAP: usize = 13;
const GATES: [&str; 2] = ["smec.write_gate", "smec.read_gate"];
const GATE_PARTS: [&str; 4] = ["0.weight", "0.bias", "2.weight", "2.bias"];
const HEAD_W: &str = "head.weight";
const HEAD_B: &str = "head.bias";
const KEY_W: &str = "lmeb.key.weight";
const KEY_B: &str = "lmeb.key.bias";

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WeightsKind {
    Prior,
    Trained,
}

impl WeightsKind {
    fn as_str(self) -> &'static str {
        match self {
            WeightsKind::Prior => "prior",
            WeightsKind::Trained => "trained",
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct WeightsMeta {
    /// Confidence scale.
    pub tau: f32,
    /// Confidence cap.
    pub c_max: f32,
    /// Which label set the channels mean, e.g. "embodiedscan-80".
    pub class_space: String,
    /// What the evidence was computed from, e.g. "labels".
    pub feature_source: String,
    pub kind: WeightsKind,
    pub description: String,
}

/// One gate: `Conv3d(2C+2 -> H, 1x1x1), ReLU, Conv3d(H -> 1, 3x3x3, zero padding)`.
#[derive(Clone, Debug, PartialEq)]
pub struct GateWeights {
    /// `[H][2C+2]` row-major; PyTorch `[H, 2C+2, 1, 1, 1]`.
    pub w1: Vec<f32>,
    /// `[H]`.
    pub b1: Vec<f32>,
    /// `[H][3][3][3]` row-major, kernel axes (kd, kh, kw) = grid (x, y, z); PyTorch `[1, H, 3, 3, 3]`.
    pub w2: Vec<f32>,
    /// PyTorch `[1]`.
    pub b2: f32,
}

impl GateWeights {
    fn zeros(channels: usize, hidden: usize) -> GateWeights {
        GateWeights {
            w1: vec![0.0; hidden * (2 * channels + 2)],
            b1: vec![0.0; hidden],
            w2: vec![0.0; hidden * 27],
            b2: 0.0,
        }
    }
}

/// Optional `Conv3d(C -> K+1, 1x1x1)` classification head.
#[derive(Clone, Debug, PartialEq)]
pub struct Head {
    /// `[K+1][C]`; PyTorch `[K+1, C, 1, 1, 1]`.
    pub w: Vec<f32>,
    /// `[K+1]`.
    pub b: Vec<f32>,
}

impl Head {
    /// Labels (K + 1) and channels (C).
    fn shape(&self) -> (usize, usize) {
        (self.b.len(), self.w.len() / self.b.len().max(1))
    }

    /// (width, height) of [`Self::texels`]: C + 1 columns, a row per four labels.
    pub fn texel_size(&self) -> (u32, u32) {
        let (labels, channels) = self.shape();
        (channels as u32 + 1, labels.div_ceil(4) as u32)
    }

    /// The head as an rgba32float image for decode.wgsl, row-major: texel (ch, q) holds
    /// channel ch's weights of labels 4q..4q+3, texel (C, q) their biases; zero past
    /// label K.
    pub fn texels(&self) -> Vec<f32> {
        let (labels, channels) = self.shape();
        let (width, height) = self.texel_size();
        let mut out = vec![0.0; 4 * (width * height) as usize];
        for label in 0..labels {
            let (q, j) = (label / 4, label % 4);
            let row = q * width as usize;
            for ch in 0..channels {
                out[4 * (row + ch) + j] = self.w[label * channels + ch];
            }
            out[4 * (row + channels) + j] = self.b[label];
        }
        out
    }
}

/// Optional learned key layer of the memory bank, `nn.Linear(Din, Dk)` over a frame's
/// pooled observation (Din = C x key cells), replacing the seeded random projection.
#[derive(Clone, Debug, PartialEq)]
pub struct KeyWeights {
    /// `[Dk][Din]`; PyTorch `[Dk, Din]`.
    pub w: Vec<f32>,
    /// `[Dk]`.
    pub b: Vec<f32>,
}

impl KeyWeights {
    pub fn outputs(&self) -> usize {
        self.b.len()
    }
    pub fn inputs(&self) -> usize {
        self.w.len() / self.b.len().max(1)
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct Weights {
    /// C: evidence channels per voxel.
    pub channels: usize,
    /// H: hidden width, 1..=MAX_HIDDEN.
    pub hidden: usize,
    pub write_gate: GateWeights,
    pub read_gate: GateWeights,
    pub head: Option<Head>,
    pub key: Option<KeyWeights>,
    pub meta: WeightsMeta,
}

impl Weights {
    /// The hand-set prior for C channels (H = 8, tau 8, c_max 64, kind Prior): a usable
    /// default before any training, and a readable reference for what the gates do.
    /// Only hidden unit 0 is used, as relu(rho), rho = confidence = input channel 2C+1;
    /// the 3x3x3 kernel uses its centre tap only, so each voxel gates itself:
    /// write alpha = sigmoid(2 - 4 rho) stays open while confidence is low and closes
    /// as it saturates; read beta = sigmoid(-3 + 5 rho) trusts memory as far as it is
    /// confident.
    ///
    /// Panics if `channels == 0` (there is always at least one evidence channel).
    pub fn prior(channels: usize) -> Weights {
        assert!(channels >= 1, "Weights::prior needs at least one channel");
        let rho = 2 * channels + 1;
        let gate = |centre: f32, bias: f32| {
            let mut g = GateWeights::zeros(channels, PRIOR_HIDDEN);
            g.w1[rho] = 1.0;
            g.w2[CENTRE_TAP] = centre;
            g.b2 = bias;
            g
        };
        let class_space = if channels == 82 { "embodiedscan-80" } else { "generic" };
        Weights {
            channels,
            hidden: PRIOR_HIDDEN,
            write_gate: gate(-4.0, 2.0),
            read_gate: gate(5.0, -3.0),
            head: None,
            key: None,
            meta: WeightsMeta {
                tau: DEFAULT_TAU,
                c_max: DEFAULT_C_MAX,
                class_space: class_space.to_string(),
                feature_source: "labels".to_string(),
                kind: WeightsKind::Prior,
                description: "hand-set prior, not trained: write gate alpha = sigmoid(2 - 4 rho), \
                              read gate beta = sigmoid(-3 + 5 rho), rho = confidence (input channel 2C+1)"
                    .to_string(),
            },
        }
    }

    /// Parse and validate a safetensors file's bytes; `origin` (usually the path) goes in
    /// every error so the user knows which file to fix.
    pub fn from_bytes(bytes: &[u8], origin: &str) -> Result<Weights> {
        let bad = |problem: String| Error::Weights { origin: origin.to_string(), problem };
        let unreadable =
            |e: SafeTensorError| bad(format!("not a readable safetensors file ({e}); is it truncated or corrupt?"));
        let (_, header) = SafeTensors::read_metadata(bytes).map_err(unreadable)?;
        let st = SafeTensors::deserialize(bytes).map_err(unreadable)?;
        let md = header.metadata().as_ref();
        let get = |key: &str| md.and_then(|m| m.get(key)).map(String::as_str);

        // Hugging Face tools tag plain PyTorch files "pt": those load like untagged ones.
        if let Some(f) = get("format").filter(|f| *f != FORMAT && *f != "pt") {
            return Err(bad(format!("metadata format is {f:?}, expected {FORMAT:?}")));
        }
        if let Some(v) = get("version").filter(|v| v.trim() != FORMAT_VERSION.to_string()) {
            return Err(bad(format!("metadata version is {v:?}, this build reads version {FORMAT_VERSION}")));
        }

        // Refuse strays: a misspelt name would otherwise drop its weights silently.
        let mut known: Vec<String> =
            GATES.iter().flat_map(|g| GATE_PARTS.iter().map(move |p| format!("{g}.{p}"))).collect();
        known.extend([HEAD_W, HEAD_B, KEY_W, KEY_B].map(String::from));
        let mut names = st.names();
        names.sort_unstable();
        let unknown: Vec<&str> = names.iter().copied().filter(|n| !known.iter().any(|k| k == n)).collect();
        if !unknown.is_empty() {
            return Err(bad(format!("unknown tensor(s) {}; expected only {}", unknown.join(", "), known.join(", "))));
        }
        let missing: Vec<&str> = known[..8].iter().map(String::as_str).filter(|k| !names.contains(k)).collect();
        if !missing.is_empty() {
            return Err(bad(format!("missing tensor(s) {}", missing.join(", "))));
        }

        let read = |name: &str, expected: Option<&[usize]>| -> Result<(Vec<usize>, Vec<f32>)> {
            let t = st.tensor(name).map_err(|_| bad(format!("missing tensor {name}")))?;
            if t.dtype() != Dtype::F32 {
                return Err(bad(format!(
                    "tensor {name} has dtype {}, expected F32 (memocc does not convert)",
                    t.dtype()
                )));
            }
            if let Some(expected) = expected.filter(|e| *e != t.shape()) {
                return Err(bad(format!("tensor {name} has shape {:?}, expected {expected:?}", t.shape())));
            }
            // The data may sit at any byte offset: decode per chunk, never cast.
            let values = t.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
            Ok((t.shape().to_vec(), values))
        };

        // A bare PyTorch file carries no metadata, so C and H come from the first layer.
        let first = "smec.write_gate.0.weight";
        let (shape, _) = read(first, None)?;
        let (hidden, channels) = match shape[..] {
            [h, d, 1, 1, 1] if d >= 4 && d % 2 == 0 => (h, (d - 2) / 2),
            _ => {
                return Err(bad(format!(
                    "tensor {first} has shape {shape:?}, expected [H, 2C+2, 1, 1, 1] with 2C+2 even and >= 4"
                )))
            }
        };
        // H outside 1..=MAX_HIDDEN is refused by `validate` below.
        for (key, found) in [("channels", channels), ("hidden", hidden)] {
            let Some(s) = get(key) else { continue };
            let n: usize =
                s.trim().parse().map_err(|_| bad(format!("metadata {key} = {s:?} is not a whole number")))?;
            if n != found {
                return Err(bad(format!(
                    "metadata says {key} = {n} but the tensors have {key} = {found} ({first} has shape {shape:?})"
                )));
            }
        }

        let (c, h) = (channels, hidden);
        let gate = |prefix: &str| -> Result<GateWeights> {
            let part = |p: &str, shape: &[usize]| read(&format!("{prefix}.{p}"), Some(shape)).map(|r| r.1);
            Ok(GateWeights {
                w1: part("0.weight", &[h, 2 * c + 2, 1, 1, 1])?,
                b1: part("0.bias", &[h])?,
                w2: part("2.weight", &[1, h, 3, 3, 3])?,
                b2: part("2.bias", &[1])?[0],
            })
        };
        let write_gate = gate(GATES[0])?;
        let read_gate = gate(GATES[1])?;

        let pair = |w: &str, b: &str| match (names.contains(&w), names.contains(&b)) {
            (false, false) => Ok(false),
            (true, true) => Ok(true),
            (has_w, _) => {
                let (have, lack) = if has_w { (w, b) } else { (b, w) };
                Err(bad(format!("has {have} but not {lack}: a layer needs both or neither")))
            }
        };
        let head = match pair(HEAD_W, HEAD_B)? {
            false => None,
            true => {
                let (shape, w) = read(HEAD_W, None)?;
                let rows = match shape[..] {
                    [rows, cc, 1, 1, 1] if rows >= 1 && cc == c => rows,
                    _ => {
                        return Err(bad(format!(
                            "tensor {HEAD_W} has shape {shape:?}, expected [K+1, {c}, 1, 1, 1] with K+1 >= 1"
                        )))
                    }
                };
                let (_, b) = read(HEAD_B, Some(&[rows]))?;
                Some(Head { w, b })
            }
        };
        let key = match pair(KEY_W, KEY_B)? {
            false => None,
            true => {
                let (shape, w) = read(KEY_W, None)?;
                let [outputs, inputs] = shape[..] else {
                    return Err(bad(format!("tensor {KEY_W} has shape {shape:?}, expected [Dk, Din]")));
                };
                if outputs == 0 || inputs == 0 {
                    return Err(bad(format!("tensor {KEY_W} has shape {shape:?}: Dk and Din must be at least 1")));
                }
                let (_, b) = read(KEY_B, Some(&[outputs]))?;
                Some(KeyWeights { w, b })
            }
        };

        let number = |key: &str, default: f32| -> Result<f32> {
            match get(key) {
                None => Ok(default),
                Some(s) => s.trim().parse().map_err(|_| bad(format!("metadata {key} = {s:?} is not a number"))),
            }
        };
        let text = |key: &str| get(key).unwrap_or("unknown").to_string();
        let kind = match get("kind") {
            None | Some("trained") => WeightsKind::Trained,
            Some("prior") => WeightsKind::Prior,
            Some(k) => return Err(bad(format!("metadata kind = {k:?}, expected \"prior\" or \"trained\""))),
        };
        let meta = WeightsMeta {
            tau: number("tau", DEFAULT_TAU)?,
            c_max: number("c_max", DEFAULT_C_MAX)?,
            class_space: text("class_space"),
            feature_source: text("feature_source"),
            kind,
            description: get("description").unwrap_or_default().to_string(),
        };
        let weights = Weights { channels, hidden, write_gate, read_gate, head, key, meta };
        weights.validate(origin)?;
        Ok(weights)
    }

    #[cfg(feature = "fs")]
    pub fn load(path: &Path) -> Result<Weights> {
        let bytes = std::fs::read(path).map_err(|source| Error::Io { path: path.to_path_buf(), source })?;
        Weights::from_bytes(&bytes, &path.display().to_string())
    }

    /// Deterministic bytes (sorted header, no hash-map order), so regenerating a shipped
    /// file gives the same file. Readable by any safetensors reader, PyTorch's included.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut tensors = self.tensors();
        tensors.sort_by(|a, b| a.0.cmp(&b.0));
        let mut header = BTreeMap::new();
        header.insert("__metadata__".to_string(), serde_json::json!(self.metadata()));
        let mut offset = 0;
        for (name, shape, data) in &tensors {
            let end = offset + 4 * data.len();
            header.insert(
                name.clone(),
                serde_json::json!({ "dtype": "F32", "shape": shape, "data_offsets": [offset, end] }),
            );
            offset = end;
        }
        let mut json = serde_json::to_vec(&header).expect("strings and numbers always serialize");
        // Pad the header with spaces to 8 bytes, as safetensors does, so the data is aligned.
        json.resize(json.len().next_multiple_of(8), b' ');
        let mut out = Vec::with_capacity(8 + json.len() + offset);
        out.extend((json.len() as u64).to_le_bytes());
        out.extend(json);
        for (_, _, data) in &tensors {
            out.extend(data.iter().flat_map(|v| v.to_le_bytes()));
        }
        out
    }

    /// Atomic save (`crate::atomic::replace_file`), so a crash leaves the old file or the
    /// new one, never half of one. Refuses weights that `load` would refuse, so no
    /// unloadable file is written.
    #[cfg(feature = "fs")]
    pub fn save(&self, path: &Path) -> Result<()> {
        self.validate(&path.display().to_string())?;
        crate::atomic::replace_with_bytes(path, &self.to_bytes())
    }

    /// Catches weights trained for another class set before they produce a garbage map.
    pub fn check_fits(&self, channels: usize, classes: usize) -> Result<()> {
        // Weights built in code never went through `from_bytes`: check them here too
        // (a hidden width past MAX_HIDDEN would overrun the shaders' accumulators).
        self.validate(&format!("({} weights for {})", self.meta.kind.as_str(), self.meta.class_space))?;
        let mismatch = |problem: String| Error::WeightsMismatch {
            origin: format!("({} weights for {})", self.meta.kind.as_str(), self.meta.class_space),
            problem,
        };
        if self.channels != channels {
            return Err(mismatch(format!(
                "the weights are for C = {} evidence channels, the mapper has C = {channels}",
                self.channels
            )));
        }
        if let Some(head) = &self.head {
            if head.b.len() != classes + 1 {
                return Err(mismatch(format!(
                    "the head has {} outputs, the mapper has K = {classes} classes and needs K+1 = {}",
                    head.b.len(),
                    classes + 1
                )));
            }
        }
        Ok(())
    }

    /// H rounded up to a multiple of 4: the hidden units of `packed()` and of the
    /// shaders' hidden buffer come in vec4 groups, the ones past H zero.
    pub fn padded_hidden(&self) -> usize {
        self.hidden.div_ceil(4) * 4
    }

    /// Floats per gate in `packed()`: (2C+2)*P + P + 27*P + 4, P = `padded_hidden()`.
    pub fn gate_stride(&self) -> usize {
        let p = self.padded_hidden();
        (2 * self.channels + 2) * p + p + 27 * p + 4
    }

    /// One flat f32 buffer for the GPU, in vec4 groups of hidden units (gates.wgsl reads
    /// four units per load and keeps its accumulators in vec4 registers): per gate, w1
    /// transposed to [input][P], b1 [P], w2 transposed to [tap][P], b2 and three zeros
    /// (P = `padded_hidden()`, units past H zero); write gate, read gate (gate g starts
    /// at `g * gate_stride()`). The head goes to the GPU as [`Head::texels`].
    pub fn packed(&self) -> Vec<f32> {
        let (inputs, h, p) = (2 * self.channels + 2, self.hidden, self.padded_hidden());
        let mut out = Vec::with_capacity(2 * self.gate_stride());
        let unit_major = |out: &mut Vec<f32>, w: &[f32], rows: usize| {
            for row in 0..rows {
                out.extend((0..p).map(|unit| if unit < h { w[unit * rows + row] } else { 0.0 }));
            }
        };
        for g in [&self.write_gate, &self.read_gate] {
            unit_major(&mut out, &g.w1, inputs);
            out.extend((0..p).map(|unit| if unit < h { g.b1[unit] } else { 0.0 }));
            unit_major(&mut out, &g.w2, 27);
            out.extend([g.b2, 0.0, 0.0, 0.0]);
        }
        out
    }

    /// Every tensor under its PyTorch name, with its PyTorch shape.
    fn tensors(&self) -> Vec<(String, Vec<usize>, &[f32])> {
        let (c, h) = (self.channels, self.hidden);
        let mut out = Vec::new();
        for (prefix, g) in GATES.iter().zip([&self.write_gate, &self.read_gate]) {
            out.push((format!("{prefix}.0.weight"), vec![h, 2 * c + 2, 1, 1, 1], &g.w1[..]));
            out.push((format!("{prefix}.0.bias"), vec![h], &g.b1[..]));
            out.push((format!("{prefix}.2.weight"), vec![1, h, 3, 3, 3], &g.w2[..]));
            out.push((format!("{prefix}.2.bias"), vec![1], std::slice::from_ref(&g.b2)));
        }
        if let Some(head) = &self.head {
            let rows = head.b.len();
            out.push((HEAD_W.to_string(), vec![rows, c, 1, 1, 1], &head.w[..]));
            out.push((HEAD_B.to_string(), vec![rows], &head.b[..]));
        }
        if let Some(key) = &self.key {
            out.push((KEY_W.to_string(), vec![key.outputs(), key.inputs()], &key.w[..]));
            out.push((KEY_B.to_string(), vec![key.outputs()], &key.b[..]));
        }
        out
    }

    fn metadata(&self) -> BTreeMap<&'static str, String> {
        let m = &self.meta;
        BTreeMap::from([
            ("format", FORMAT.to_string()),
            ("version", FORMAT_VERSION.to_string()),
            ("channels", self.channels.to_string()),
            ("hidden", self.hidden.to_string()),
            // Display of f32 is the shortest text that parses back to the same value.
            ("tau", m.tau.to_string()),
            ("c_max", m.c_max.to_string()),
            ("class_space", m.class_space.clone()),
            ("feature_source", m.feature_source.clone()),
            ("kind", m.kind.as_str().to_string()),
            ("description", m.description.clone()),
        ])
    }

    /// What every loaded file is checked for beyond its shapes; also run before saving,
    /// since a hand-built or freshly trained `Weights` has had no such check.
    fn validate(&self, origin: &str) -> Result<()> {
        let bad = |problem: String| Err(Error::Weights { origin: origin.to_string(), problem });
        if self.hidden == 0 || self.hidden > MAX_HIDDEN {
            return bad(format!("hidden width H = {} must be 1..={MAX_HIDDEN}", self.hidden));
        }
        if self.channels == 0 {
            return bad("C = 0 evidence channels".to_string());
        }
        if self.head.as_ref().is_some_and(|h| h.b.is_empty()) {
            return bad(format!("{HEAD_B} is empty: a head needs at least one output"));
        }
        if self.key.as_ref().is_some_and(|k| k.b.is_empty() || k.w.is_empty() || k.w.len() % k.b.len() != 0) {
            return bad(format!("{KEY_W} / {KEY_B}: a key layer needs Dk >= 1 outputs and Din >= 1 inputs"));
        }
        for (name, shape, data) in self.tensors() {
            let n: usize = shape.iter().product();
            if data.len() != n {
                return bad(format!("tensor {name} has {} values, its shape {shape:?} needs {n}", data.len()));
            }
            if let Some(i) = data.iter().position(|v| !v.is_finite()) {
                return bad(format!("tensor {name} has a non-finite value ({}) at flat index {i}", data[i]));
            }
        }
        for (key, v) in [("tau", self.meta.tau), ("c_max", self.meta.c_max)] {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!("metadata {key} = {v} must be finite and > 0"));
            }
        }
        Ok(())
    }
}
