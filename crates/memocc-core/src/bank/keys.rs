//! Key math of the long-term memory bank (docs/ARCHITECTURE.md section 5): the fixed seeded random
//! projection that turns a pooled observation into a key, unit normalisation, the
//! scene key of eq. 7, and the one f32 dot product every similarity is computed with.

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

/// The Gaussian random projection `P` (Dk x Din) of a pooled observation onto a key.
///
/// Entries are i.i.d. standard normal (Johnson-Lindenstrauss: inner products, and so
/// cosine similarities, survive the reduction up to about 1/sqrt(Dk)), drawn row-major
/// (output j, then input i) from SplitMix64(seed) by Box-Muller in f64 (`sqrt(-2 ln u1)
/// cos(2 pi u2)` and its sine partner, in that order), then rounded to f32. No 1/sqrt(Dk)
/// scale: keys are unit-normalised, so a scale would cancel.
#[derive(Clone, Debug, PartialEq)]
pub struct Projection {
    pub inputs: usize,
    pub outputs: usize,
    pub seed: u64,
    /// Row-major [outputs][inputs].
    pub matrix: Vec<f32>,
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
        Projection { inputs, outputs, seed, matrix }
    }

    /// The key of one pooled observation: `normalize(P x)`, or None when the frame saw
    /// nothing (x = 0 has no direction; such a frame neither retrieves nor counts in
    /// the scene key).
    pub fn key(&self, pooled: &[f32]) -> Option<Vec<f32>> {
        assert_eq!(pooled.len(), self.inputs, "pooled observation has the wrong length for the key projection");
        let key: Vec<f32> = self
            .matrix
            .chunks_exact(self.inputs)
            .map(|row| row.iter().zip(pooled).map(|(&a, &b)| a as f64 * b as f64).sum::<f64>() as f32)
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
