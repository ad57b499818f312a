//! Nearest-key search over the bank, exact and fast at a million entries.
//!
//! A lookup scans M x Dk similarities; at 1M x 256 f32 keys that is 1 GB read per
//! lookup, and memory bandwidth, not arithmetic, is the limit (about 60 ms on a 2-core
//! machine). So the scan reads an [`Index`]: every key in 8-bit fixed point with its
//! own scale (a quarter of the bytes), multiplied with AVX2 where the CPU has it, on
//! all cores (rayon). It then rescores in f32 every entry whose approximate similarity
//! could still be the best given a bound on each entry's quantisation error, so the
//! answer is exactly the f32 argmax of [`keys::dot`](super::keys::dot), as a brute-force
//! scan gives it (ties: the lowest index).
//!
//! Bound: key k (unit norm) is stored as `k' / s` with `s = 127 / max|k_j|` and
//! `k'` rounded to integers; its error `e_k = |k - k'/s|` is computed exactly and kept.
//! The query q is quantised the same way (error `e_q`). Then
//! `|q.k - (q'.k')/(s_q s_k)| <= |q| e_k + e_q |k'/s| <= e_k + e_q (1 + t + e_k)`
//! (t = [`NORM_TOLERANCE`]), plus [`ROUNDING`] for the f32
//! arithmetic of both scores. With `B_i` that bound, the best entry b has
//! `a_b + B_b >= s_b >= s_j >= a_j - B_j` for every j, so every entry with
//! `a_i + B_i >= max_j (a_j - B_j)` is rescored, and nothing else can win.

use rayon::prelude::*;

use super::keys::dot;

/// How far from 1 a stored key's norm may be (the bank refuses others).
pub const NORM_TOLERANCE: f32 = 1e-3;
/// Slack for f32 rounding in the exact dot product (Dk <= 4096 terms of unit vectors)
/// and in scaling the approximate one.
pub const ROUNDING: f32 = 1e-4;
/// Entries per rayon task: large enough that splitting costs nothing next to the scan.
const CHUNK: usize = 4096;

/// i8 values per quantised row: Dk rounded up to 16, zero-padded, so the scan's inner
/// loop has whole 16-lane steps and no remainder.
pub fn stride(dim: usize) -> usize {
    dim.next_multiple_of(16)
}

/// A vector in 8-bit fixed point: padded values, 1 / scale, and the exact error norm.
fn quantize(v: &[f32]) -> (Vec<i8>, f32, f32) {
    let peak = v.iter().fold(0.0f32, |m, &x| m.max(x.abs()));
    if !(peak > 0.0) {
        return (vec![0; stride(v.len())], 0.0, v.iter().map(|&x| x as f64 * x as f64).sum::<f64>().sqrt() as f32);
    }
    let scale = 127.0 / peak;
    let mut q: Vec<i8> = v.iter().map(|&x| (x * scale).round().clamp(-127.0, 127.0) as i8).collect();
    let inv = 1.0 / scale;
    let error = v.iter().zip(&q).map(|(&x, &k)| (x as f64 - k as f64 * inv as f64).powi(2)).sum::<f64>().sqrt() as f32;
    q.resize(stride(v.len()), 0);
    (q, inv, error)
}

/// The scan copy of the keys.
#[derive(Clone, Debug, Default)]
pub struct Index {
    dim: usize,
    values: Vec<i8>,
    inv_scale: Vec<f32>,
    error: Vec<f32>,
}

impl Index {
    pub fn new(dim: usize) -> Index {
        Index { dim, ..Default::default() }
    }

    /// The index of an M x dim key matrix.
    pub fn from_keys(keys: &[f32], dim: usize) -> Index {
        let mut index = Index::new(dim);
        keys.chunks_exact(dim).for_each(|k| index.push(k));
        index
    }

    pub fn len(&self) -> usize {
        self.error.len()
    }

    pub fn is_empty(&self) -> bool {
        self.error.is_empty()
    }

    pub fn push(&mut self, key: &[f32]) {
        let (q, inv, e) = quantize(key);
        self.values.extend(q);
        self.inv_scale.push(inv);
        self.error.push(e);
    }

    pub fn set(&mut self, i: usize, key: &[f32]) {
        let (q, inv, e) = quantize(key);
        let w = stride(self.dim);
        self.values[i * w..(i + 1) * w].copy_from_slice(&q);
        (self.inv_scale[i], self.error[i]) = (inv, e);
    }

    /// Keep rows `keep` (ascending), in that order.
    pub fn retain(&mut self, keep: &[usize]) {
        let w = stride(self.dim);
        self.values = keep.iter().flat_map(|&i| self.values[i * w..(i + 1) * w].to_vec()).collect();
        self.inv_scale = keep.iter().map(|&i| self.inv_scale[i]).collect();
        self.error = keep.iter().map(|&i| self.error[i]).collect();
    }
}

/// Integer dot products of each row with the widened query, portable version (LLVM
/// vectorises it, but widening i8 costs it more than AVX2's `vpmovsxbw`).
fn scan_portable(rows: &[i8], width: usize, q: &[i16], out: &mut [i32]) {
    for (s, row) in out.iter_mut().zip(rows.chunks_exact(width)) {
        let mut acc = [0i32; 16];
        for (x, y) in row.chunks_exact(16).zip(q.chunks_exact(16)) {
            for j in 0..16 {
                acc[j] += x[j] as i32 * y[j] as i32;
            }
        }
        *s = acc.iter().sum();
    }
}

/// [`scan_portable`] with AVX2: 16 values widened to i16 and multiplied pairwise into
/// i32 (`vpmaddwd`) per step. Products of |127| values cannot overflow an i32 sum.
///
/// # Safety
/// The CPU must support AVX2; `width` must be a multiple of 16 with `rows` whole rows
/// and `q.len() == width`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn scan_avx2(rows: &[i8], width: usize, q: &[i16], out: &mut [i32]) {
    use std::arch::x86_64::*;
    for (s, row) in out.iter_mut().zip(rows.chunks_exact(width)) {
        let mut acc = _mm256_setzero_si256();
        for (x, y) in row.chunks_exact(16).zip(q.chunks_exact(16)) {
            // SAFETY: x holds 16 i8 (16 bytes) and y 16 i16 (32 bytes); unaligned loads.
            let k = _mm256_cvtepi8_epi16(unsafe { _mm_loadu_si128(x.as_ptr() as *const __m128i) });
            let v = unsafe { _mm256_loadu_si256(y.as_ptr() as *const __m256i) };
            acc = _mm256_add_epi32(acc, _mm256_madd_epi16(k, v));
        }
        let four = _mm_add_epi32(_mm256_castsi256_si128(acc), _mm256_extracti128_si256(acc, 1));
        let two = _mm_add_epi32(four, _mm_shuffle_epi32(four, 0b01_00_11_10));
        let one = _mm_add_epi32(two, _mm_shuffle_epi32(two, 0b10_11_00_01));
        *s = _mm_cvtsi128_si32(one);
    }
}

fn scan(rows: &[i8], width: usize, q: &[i16], out: &mut [i32]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        assert!(width.is_multiple_of(16) && q.len() == width && rows.len() == out.len() * width);
        // SAFETY: AVX2 is present (checked above) and the shapes are as required.
        return unsafe { scan_avx2(rows, width, q, out) };
    }
    scan_portable(rows, width, q, out)
}

/// The entry whose key has the highest f32 similarity with `query` (unit norm), and that
/// similarity; None for an empty bank. `keys` is M x dim f32, `index` the same keys.
pub fn nearest(keys: &[f32], index: &Index, query: &[f32]) -> Option<(usize, f32)> {
    let (dim, width, m) = (index.dim, stride(index.dim), index.len());
    if m == 0 {
        return None;
    }
    let (q8, q_inv, q_err) = quantize(query);
    let q16: Vec<i16> = q8.iter().map(|&v| v as i16).collect();
    let mut dots = vec![0i32; m];
    dots.par_chunks_mut(CHUNK).zip(index.values.par_chunks(CHUNK * width)).for_each(|(out, rows)| scan(rows, width, &q16, out));
    let approx = |i: usize| dots[i] as f32 * (index.inv_scale[i] * q_inv);
    let bound = |i: usize| index.error[i] + q_err * (1.0 + NORM_TOLERANCE + index.error[i]) + ROUNDING;
    let floor = (0..m).into_par_iter().with_min_len(CHUNK).map(|i| approx(i) - bound(i)).reduce(|| f32::NEG_INFINITY, f32::max);
    let candidates: Vec<usize> = (0..m).into_par_iter().with_min_len(CHUNK).filter(|&i| approx(i) + bound(i) >= floor).collect();
    let mut winner: Option<(usize, f32)> = None;
    for i in candidates {
        let s = dot(&keys[i * dim..(i + 1) * dim], query);
        if winner.is_none_or(|(_, w)| s > w) {
            winner = Some((i, s));
        }
    }
    winner
}

/// The entry with the lowest f32 similarity: the deliberately mismatched token of the
/// Neg-TGI ablation. A plain scan: it is an experiment, not a hot path.
pub fn farthest(keys: &[f32], dim: usize, query: &[f32]) -> Option<(usize, f32)> {
    let mut worst: Option<(usize, f32)> = None;
    for (i, k) in keys.chunks_exact(dim).enumerate() {
        let s = dot(k, query);
        if worst.is_none_or(|(_, w)| s < w) {
            worst = Some((i, s));
        }
    }
    worst
}

/// Brute force over the f32 keys: what [`nearest`] must agree with.
pub fn nearest_brute_force(keys: &[f32], dim: usize, query: &[f32]) -> Option<(usize, f32)> {
    let mut best: Option<(usize, f32)> = None;
    for (i, k) in keys.chunks_exact(dim).enumerate() {
        let s = dot(k, query);
        if best.is_none_or(|(_, b)| s > b) {
            best = Some((i, s));
        }
    }
    best
}

/// The count of entries [`nearest`] rescored for a query: how tight the bound is (for
/// tests and the benchmark; it repeats the scan).
pub fn candidates(index: &Index, query: &[f32]) -> usize {
    let (width, m) = (stride(index.dim), index.len());
    let (q8, q_inv, q_err) = quantize(query);
    let q16: Vec<i16> = q8.iter().map(|&v| v as i16).collect();
    let mut dots = vec![0i32; m];
    scan(&index.values, width, &q16, &mut dots);
    let approx = |i: usize| dots[i] as f32 * (index.inv_scale[i] * q_inv);
    let bound = |i: usize| index.error[i] + q_err * (1.0 + NORM_TOLERANCE + index.error[i]) + ROUNDING;
    let floor = (0..m).map(|i| approx(i) - bound(i)).fold(f32::NEG_INFINITY, f32::max);
    (0..m).filter(|&i| approx(i) + bound(i) >= floor).count()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The AVX2 scan (where this CPU has it) and the portable one give the same sums,
    /// extremes included.
    #[test]
    fn both_scans_agree() {
        let width = 48;
        let mut s = 7u32;
        let mut next = || {
            s ^= s << 13;
            s ^= s >> 17;
            s ^= s << 5;
            s
        };
        let mut rows: Vec<i8> = (0..width * 37).map(|_| (next() % 255) as i32 as i8).collect();
        rows[..width].fill(-127);
        let mut q: Vec<i16> = (0..width).map(|_| (next() % 255) as i16 - 127).collect();
        q[..16].fill(-127);
        let (mut a, mut b) = (vec![0; 37], vec![0; 37]);
        scan(&rows, width, &q, &mut a);
        scan_portable(&rows, width, &q, &mut b);
        assert_eq!(a, b);
    }
}
