//! Seeded randomness for the renderer: splitmix64 streams and integer lattice hashes.
//!
//! Everything random in a scene is drawn from these, so a seed fixes every output byte.

/// One splitmix64 step: a bijective 64-bit mix (Steele, Lea & Flood 2014 constants).
pub fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Combines two values into one well-mixed seed (order matters).
pub fn mix(a: u64, b: u64) -> u64 {
    splitmix64(splitmix64(a) ^ b.wrapping_mul(0xd6e8_feb8_6659_fd93))
}

/// A small deterministic generator: a splitmix64 counter stream.
#[derive(Clone, Debug)]
pub struct Rng {
    state: u64,
}

impl Rng {
    /// A stream for `seed`.
    pub fn new(seed: u64) -> Self {
        Rng {
            state: splitmix64(seed),
        }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        splitmix64(self.state)
    }

    /// Uniform in [0, 1) with 53 random bits.
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }

    /// Uniform integer in `0..n` (`n > 0`).
    pub fn below(&mut self, n: usize) -> usize {
        (((self.next_u64() >> 32) * n as u64) >> 32) as usize
    }

    /// True with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        self.unit() < p
    }

    /// A standard normal sample (Box-Muller with `libm`, so it is the same on every platform).
    pub fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.unit(); // (0, 1]
        let u2 = self.unit();
        libm::sqrt(-2.0 * libm::log(u1)) * libm::cos(core::f64::consts::TAU * u2)
    }
}

/// Multiplier of lattice `x` in [`lattice`].
pub const LATTICE_KX: u64 = 0x8cb9_2ba7_2f3d_8dd7;
/// Multiplier of lattice `y` in [`lattice`].
pub const LATTICE_KY: u64 = 0xc2b2_ae3d_27d4_eb4f;

/// Finishes a lattice hash: `h = x * LATTICE_KX + (y * LATTICE_KY ^ seed)` mapped to [-1, 1]
/// by one multiply-xorshift round (cheap, and plenty for value noise).
#[inline]
pub fn lattice_finish(h: u64) -> f64 {
    let mut h = h ^ (h >> 31);
    h = h.wrapping_mul(0xd6e8_feb8_6659_fd93);
    h ^= h >> 32;
    (h >> 11) as f64 * (2.0 / (1u64 << 53) as f64) - 1.0
}

/// A hash of a 2-D integer lattice point and a seed, mapped to [-1, 1].
#[inline]
pub fn lattice(ix: i64, iy: i64, seed: u64) -> f64 {
    lattice_finish(
        (ix as u64)
            .wrapping_mul(LATTICE_KX)
            .wrapping_add((iy as u64).wrapping_mul(LATTICE_KY) ^ seed),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_are_reproducible_and_roughly_uniform() {
        let mut a = Rng::new(7);
        let mut b = Rng::new(7);
        let xs: Vec<f64> = (0..4000).map(|_| a.unit()).collect();
        let ys: Vec<f64> = (0..4000).map(|_| b.unit()).collect();
        assert_eq!(xs, ys);
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        assert!((mean - 0.5).abs() < 0.02, "{mean}");
        assert!(xs.iter().all(|&x| (0.0..1.0).contains(&x)));
        let mut c = Rng::new(8);
        assert_ne!(c.next_u64(), Rng::new(7).next_u64());
        let n: Vec<f64> = (0..4000).map(|_| c.normal()).collect();
        let m = n.iter().sum::<f64>() / 4000.0;
        let v = n.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / 4000.0;
        assert!(m.abs() < 0.06 && (v - 1.0).abs() < 0.08, "{m} {v}");
        let counts = (0..3000).fold([0usize; 3], |mut acc, _| {
            acc[c.below(3)] += 1;
            acc
        });
        assert!(counts.iter().all(|&k| k > 900), "{counts:?}");
    }

    #[test]
    fn lattice_hash_is_spread_over_the_interval() {
        let vals: Vec<f64> = (0..50)
            .flat_map(|x| (0..50).map(move |y| lattice(x - 25, y - 25, 3)))
            .collect();
        assert!(vals.iter().all(|v| (-1.0..=1.0).contains(v)));
        let mean = vals.iter().sum::<f64>() / vals.len() as f64;
        assert!(mean.abs() < 0.05, "{mean}");
        assert_ne!(lattice(1, 2, 3), lattice(2, 1, 3));
        assert_ne!(lattice(1, 2, 3), lattice(1, 2, 4));
    }
}
