//! Key math of the long-term memory bank (docs/ARCHITECTURE.md section 5): the projection
//! that turns a pooled observation into a key (fixed seeded random, or the learned
//! `lmeb.key.*` layer of a weights file), unit normalisation, the scene key of eq. 7,
//! and the one f32 dot product every similarity is computed with.

use crate::weights::KeyWeights;

/// Default seed of the key projection: the bytes of "LMeBkeys". Changing it changes
/// every key, so the bank file records the seed and refuses a mapper with another.
pub const DEFAULT_PROJECTION_SEED: u64 = 0x4C4D_6542_6B65_7973;

/// SplitMix64 (Steele, Lea, Flood 2014): tiny, seedable with any u64, and the same on
/// every platform, which is all a fixed projection needs.
struct SplitMix64(u64);

impl SplitMix64 {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in (0, 1]: the top 53 bits, plus one ulp so that ln() never sees 0.
    fn unit(&mut self) -> f64 {
        ((self.next() >> 11) + 1) as f64 / (1u64 << 53) as f64
    }
}

/// Which projection made a bank's keys; keys of two projections are not comparable, so
/// the bank file records it and a mapper with another is refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum KeySource {
    /// [`Projection::gaussian`] with this seed.
    Gaussian { seed: u64 },
    /// [`Projection::learned`]: a weights file's `lmeb.key.*` layer, named by the
    /// [`fingerprint`] of its values.
    Learned { fingerprint: u64 },
}

impl KeySource {
    /// The keys a mapper with these weights makes for a new bank: the learned layer when
    /// the weights carry one, else the default seeded projection.
    pub fn for_weights(key: Option<&KeyWeights>) -> KeySource {
        match key {
            Some(k) => KeySource::Learned { fingerprint: fingerprint(k) },
            None => KeySource::Gaussian { seed: DEFAULT_PROJECTION_SEED },
        }
    }
}

impl std::fmt::Display for KeySource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            KeySource::Gaussian { seed } => write!(f, "gaussian projection seed {seed:#x}"),
            KeySource::Learned { fingerprint } => write!(f, "learned lmeb.key projection {fingerprint:#018x}"),
        }
    }
}

/// FNV-1a (64 bit) over a learned key layer's shape and f32 bits: a name for its exact
/// values, so a bank refuses keys from a retrained layer.
pub fn fingerprint(key: &KeyWeights) -> u64 {
    let words = [key.outputs() as u32, key.inputs() as u32].into_iter().chain(key.w.iter().chain(&key.b).map(|v| v.to_bits()));
    words.flat_map(u32::to_le_bytes).fold(0xCBF2_9CE4_8422_2325u64, |h, byte| (h ^ byte as u64).wrapping_mul(0x0000_0100_0000_01B3))
}

/// The linear map (Dk x Din, plus a bias) of a pooled observation onto a key.
///
/// Gaussian entries are i.i.d. standard normal (Johnson-Lindenstrauss: inner products, and so
/// cosine similarities, survive the reduction up to about 1/sqrt(Dk)), drawn row-major
/// (output j, then input i) from SplitMix64(seed) by Box-Muller in f64 (`sqrt(-2 ln u1)
/// cos(2 pi u2)` and its sine partner, in that order), then rounded to f32. No 1/sqrt(Dk)
/// scale: keys are unit-normalised, so a scale would cancel.
#[derive(Clone, Debug, PartialEq)]
pub struct Projection {
    pub inputs: usize,
    pub outputs: usize,
    pub source: KeySource,
    /// Row-major [outputs][inputs].
    pub matrix: Vec<f32>,
    /// [outputs]; zero for the gaussian projection.
    pub bias: Vec<f32>,
}

impl Projection {
    pub fn gaussian(inputs: usize, outputs: usize, seed: u64) -> Projection {
        let mut rng = SplitMix64(seed);
        let mut matrix = Vec::with_capacity(inputs * outputs);
        while matrix.len() < inputs * outputs {
            let (u1, u2) = (rng.unit(), rng.unit());
            let (r, theta) = ((-2.0 * u1.ln()).sqrt(), std::f64::consts::TAU * u2);
            matrix.push((r * theta.cos()) as f32);
            if matrix.len() < inputs * outputs {
                matrix.push((r * theta.sin()) as f32);
            }
        }
        Projection { inputs, outputs, source: KeySource::Gaussian { seed }, matrix, bias: vec![0.0; outputs] }
    }

    /// A weights file's `lmeb.key.*` layer (PyTorch `nn.Linear(Din, Dk)`).
    pub fn learned(key: &KeyWeights) -> Projection {
        let source = KeySource::Learned { fingerprint: fingerprint(key) };
        Projection { inputs: key.inputs(), outputs: key.outputs(), source, matrix: key.w.clone(), bias: key.b.clone() }
    }

    /// The key of one pooled observation: `normalize(P x + b)`, or None when the frame saw
    /// nothing (x = 0 has no direction; such a frame neither retrieves nor counts in
    /// the scene key; with a learned bias, an all-zero observation has no key either).
    pub fn key(&self, pooled: &[f32]) -> Option<Vec<f32>> {
        assert_eq!(pooled.len(), self.inputs, "pooled observation has the wrong length for the key projection");
        if pooled.iter().all(|&x| x == 0.0) {
            return None;
        }
        let key: Vec<f32> = self
            .matrix
            .chunks_exact(self.inputs)
            .zip(&self.bias)
            .map(|(row, &bias)| (bias as f64 + row.iter().zip(pooled).map(|(&a, &b)| a as f64 * b as f64).sum::<f64>()) as f32)
            .collect();
        normalized(key)
    }
}

/// `v / |v|` (norm in f64), or None for a zero or non-finite vector.
pub fn normalized(mut v: Vec<f32>) -> Option<Vec<f32>> {
    let norm = v.iter().map(|&x| x as f64 * x as f64).sum::<f64>().sqrt();
    if !(norm > 0.0 && norm.is_finite()) {
        return None;
    }
    v.iter_mut().for_each(|x| *x = (*x as f64 / norm) as f32);
    Some(v)
}

/// The scene key of eq. 7: the normalised mean of the scene's frame keys (summed in
/// f64, in frame order). None when no frame had a key.
pub fn scene_key<'a>(frame_keys: impl IntoIterator<Item = &'a [f32]>) -> Option<Vec<f32>> {
    let mut sum: Vec<f64> = Vec::new();
    let mut count = 0usize;
    for key in frame_keys {
        if sum.is_empty() {
            sum = vec![0.0; key.len()];
        }
        sum.iter_mut().zip(key).for_each(|(s, &k)| *s += k as f64);
        count += 1;
    }
    if count == 0 {
        return None;
    }
    normalized(sum.iter().map(|&s| (s / count as f64) as f32).collect())
}

/// The f32 dot product every similarity is computed with (8 partial sums, then added
/// left to right): retrieval's exact rescoring and the brute-force reference alike.
#[inline]
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for j in 0..8 {
            acc[j] += x[j] * y[j];
        }
    }
    let mut total = acc.iter().sum::<f32>();
    for (x, y) in ra.iter().zip(rb) {
        total += x * y;
    }
    total
}
