//! Deterministic randomness without a shared stream.
//!
//! Every random decision is keyed: a pixel's depth noise is `Rng::keyed(&[seed, STREAM,
//! frame, pixel])`, never "the next number" of a generator that rayon threads share. So
//! the output does not depend on how work is split over threads, and the same options
//! give byte-identical folders. The mixer is splitmix64 (Steele, Lea, Flood 2014):
//! one add and two multiply-xorshift rounds, statistically good enough for noise and
//! trivially portable. Sequential draws (room layout, trajectory) use the same
//! generator as a counter-based stream from one keyed start.

/// Stream tags: one per kind of decision, so streams never overlap.
pub mod stream {
    pub const ROOM: u64 = 0x524f_4f4d;
    pub const TRAJECTORY: u64 = 0x5452_414a;
    pub const DEPTH: u64 = 0x4445_5054;
    pub const HOLES: u64 = 0x484f_4c45;
    pub const COLOUR: u64 = 0x434f_4c52;
    pub const TEXTURE: u64 = 0x5445_5854;
    pub const SEGMENT: u64 = 0x5345_474d;
    pub const POSE_NOISE: u64 = 0x504f_5345;
    pub const MOVES: u64 = 0x4d4f_5645;
}

const GOLDEN: u64 = 0x9E37_79B9_7F4A_7C15;

/// The splitmix64 finaliser.
#[inline]
pub fn mix(mut x: u64) -> u64 {
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

/// Hash a tuple of keys to 64 bits (order matters).
#[inline]
pub fn hash(keys: &[u64]) -> u64 {
    keys.iter().fold(0x243F_6A88_85A3_08D3, |h, &k| mix(h.wrapping_add(GOLDEN) ^ k))
}

/// Uniform in [0, 1) from a hash, 24 bits (exact in f32).
#[inline]
pub fn unit(h: u64) -> f32 {
    (h >> 40) as f32 * (1.0 / (1u64 << 24) as f32)
}

#[derive(Clone, Debug)]
pub struct Rng(u64);

impl Rng {
    pub fn keyed(keys: &[u64]) -> Rng {
        Rng(hash(keys))
    }

    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(GOLDEN);
        mix(self.0)
    }

    /// Uniform in [0, 1).
    #[inline]
    pub fn f32(&mut self) -> f32 {
        unit(self.next_u64())
    }

    /// Uniform in [lo, hi).
    #[inline]
    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.f32()
    }

    /// Uniform integer in [0, n); n > 0.
    #[inline]
    pub fn below(&mut self, n: usize) -> usize {
        (((self.next_u64() >> 32) * n as u64) >> 32) as usize
    }

    pub fn chance(&mut self, p: f32) -> bool {
        self.f32() < p
    }

    /// Standard normal (Box-Muller, f64 inside so the tails are right).
    #[inline]
    pub fn gaussian(&mut self) -> f32 {
        let u1 = ((self.next_u64() >> 11) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64);
        let u2 = (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
        ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
    }

    pub fn shuffle<T>(&mut self, items: &mut [T]) {
        for i in (1..items.len()).rev() {
            items.swap(i, self.below(i + 1));
        }
    }
}

/// Smooth value noise in [0, 1]: hashed values on the integer lattice, interpolated with
/// smoothstep. Used for surface texture (keyed on world position, so a surface looks
/// the same from every frame) and for the wobble of segmentation boundaries.
pub fn value_noise3(key: u64, p: [f32; 3]) -> f32 {
    let f = p.map(|v| v.floor());
    let i = f.map(|v| v as i64 as u64);
    let t = [p[0] - f[0], p[1] - f[1], p[2] - f[2]].map(|t| t * t * (3.0 - 2.0 * t));
    // One mixing round per lattice corner (odd multipliers decorrelate the axes): this
    // runs for every pixel of every colour image.
    let corner = |dx: u64, dy: u64, dz: u64| {
        let h = key
            ^ i[0].wrapping_add(dx).wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ i[1].wrapping_add(dy).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
            ^ i[2].wrapping_add(dz).wrapping_mul(0x1656_67B1_9E37_79F9);
        unit(mix(h))
    };
    let lerp = |a: f32, b: f32, t: f32| a + (b - a) * t;
    let x00 = lerp(corner(0, 0, 0), corner(1, 0, 0), t[0]);
    let x10 = lerp(corner(0, 1, 0), corner(1, 1, 0), t[0]);
    let x01 = lerp(corner(0, 0, 1), corner(1, 0, 1), t[0]);
    let x11 = lerp(corner(0, 1, 1), corner(1, 1, 1), t[0]);
    lerp(lerp(x00, x10, t[1]), lerp(x01, x11, t[1]), t[2])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaussian_moments_and_uniform_range() {
        let mut rng = Rng::keyed(&[1, 2, 3]);
        let n = 200_000;
        let (mut s, mut s2) = (0.0f64, 0.0f64);
        for _ in 0..n {
            let g = rng.gaussian() as f64;
            s += g;
            s2 += g * g;
        }
        let mean = s / n as f64;
        let var = s2 / n as f64 - mean * mean;
        assert!(mean.abs() < 0.01 && (var - 1.0).abs() < 0.02, "mean {mean} var {var}");
        for _ in 0..10_000 {
            let u = rng.f32();
            assert!((0.0..1.0).contains(&u));
            assert!(rng.below(7) < 7);
        }
        assert_ne!(hash(&[1, 2]), hash(&[2, 1]));
    }
}
