//! The one seeded random number generator of the host: `cat_int8`'s SplitMix64 (the
//! generator of its weight initialisation), with the draws the renderer and the training
//! code need. Same seed, same numbers, on every platform (the normal deviates use `libm`).

use cat_int8::rng::SplitMix64;

/// The SplitMix64 increment (the golden ratio in 64-bit fixed point).
const GAMMA: u64 = 0x9e37_79b9_7f4a_7c15;

/// One splitmix64 output for state `x`: a bijective 64-bit mix (Steele, Lea & Flood 2014
/// constants), used as a hash of seeds.
pub fn splitmix64(x: u64) -> u64 {
    SplitMix64::new(x).next_u64()
}

/// Combines two values into one well-mixed seed (order matters).
pub fn mix(a: u64, b: u64) -> u64 {
    splitmix64(splitmix64(a) ^ b.wrapping_mul(0xd6e8_feb8_6659_fd93))
}

/// A seeded stream of random numbers.
#[derive(Clone, Debug)]
pub struct Rng(SplitMix64);

impl Rng {
    /// A stream for `seed`; the seed is mixed first, so nearby seeds give unrelated streams.
    pub fn new(seed: u64) -> Self {
        Rng(SplitMix64::new(splitmix64(seed).wrapping_add(GAMMA)))
    }

    /// Stream `stream` of `seed` (for example one per epoch), so that a resumed run draws
    /// what an uninterrupted one would.
    pub fn stream(seed: u64, stream: u64) -> Self {
        Rng::new(mix(seed, stream))
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0.next_u64()
    }

    /// Uniform in [0, 1) with 53 random bits.
    pub fn unit(&mut self) -> f64 {
        self.0.uniform()
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }

    /// Uniform integer in `0..n` (`0 < n < 2^32`), by a multiply-shift of 32 random bits.
    pub fn below(&mut self, n: usize) -> usize {
        (((self.next_u64() >> 32) * n as u64) >> 32) as usize
    }

    /// True with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        self.unit() < p
    }

    /// A standard normal sample (Box-Muller with `libm`).
    pub fn normal(&mut self) -> f64 {
        self.0.normal(0.0, 1.0)
    }

    /// Shuffles `v` in place (Fisher-Yates).
    pub fn shuffle<T>(&mut self, v: &mut [T]) {
        for i in (1..v.len()).rev() {
            let j = self.below(i + 1);
            v.swap(i, j);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The renderer's generator before it was built on `cat_int8`'s: a splitmix64 counter
    /// stream from `splitmix64(seed)`. Every rendered scene depends on the two agreeing.
    fn renderer_stream(seed: u64, n: usize) -> Vec<u64> {
        let mix = |x: u64| {
            let mut z = x.wrapping_add(GAMMA);
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            z ^ (z >> 31)
        };
        let mut state = mix(seed);
        (0..n)
            .map(|_| {
                state = state.wrapping_add(GAMMA);
                mix(state)
            })
            .collect()
    }

    #[test]
    fn streams_are_the_renderers_and_reproducible() {
        for seed in [0, 1, 7, u64::MAX] {
            let mut r = Rng::new(seed);
            let got: Vec<u64> = (0..16).map(|_| r.next_u64()).collect();
            assert_eq!(got, renderer_stream(seed, 16), "seed {seed}");
        }
        let mut a = Rng::new(7);
        let xs: Vec<f64> = (0..4000).map(|_| a.unit()).collect();
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        assert!((mean - 0.5).abs() < 0.02, "{mean}");
        assert!(xs.iter().all(|&x| (0.0..1.0).contains(&x)));
        let mut c = Rng::new(8);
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
    fn epoch_streams_and_shuffles() {
        let draw = |mut r: Rng| (0..8).map(|_| r.below(1000)).collect::<Vec<_>>();
        assert_eq!(draw(Rng::stream(1, 2)), draw(Rng::stream(1, 2)));
        assert_ne!(draw(Rng::stream(1, 2)), draw(Rng::stream(1, 3)));
        let mut r = Rng::new(5);
        let mut v: Vec<usize> = (0..50).collect();
        r.shuffle(&mut v);
        let mut sorted = v.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..50).collect::<Vec<_>>());
        assert_ne!(v, sorted);
    }
}
