//! Seeded randomness for training: `cat_int8`'s SplitMix64 (the generator of its weight
//! initialisation), with epoch streams, bounded integers and shuffles on top.

use cat_int8::rng::SplitMix64;

/// A SplitMix64 stream, the same on every platform.
#[derive(Clone, Debug)]
pub struct Rng(SplitMix64);

impl Rng {
    /// A generator started from `seed`.
    pub fn new(seed: u64) -> Self {
        Rng(SplitMix64::new(seed))
    }

    /// A generator for stream `stream` of `seed` (for example one per epoch), so that a
    /// resumed run draws what an uninterrupted one would.
    pub fn stream(seed: u64, stream: u64) -> Self {
        let mut r = Rng::new(seed ^ stream.wrapping_mul(0xD6E8_FEB8_6659_FD93));
        r.0.next_u64();
        r
    }

    /// Uniform in `[0, 1)` with 53 random bits.
    pub fn uniform(&mut self) -> f64 {
        self.0.uniform()
    }

    /// Uniform integer in `0..n` (`n > 0`).
    pub fn below(&mut self, n: usize) -> usize {
        // Multiply-shift: unbiased enough for shuffles and crops (n is small).
        ((self.0.next_u64() as u128 * n as u128) >> 64) as usize
    }

    /// A standard normal sample (Box-Muller, `libm`).
    pub fn normal(&mut self) -> f32 {
        self.0.normal(0.0, 1.0) as f32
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
    use super::Rng;

    #[test]
    fn streams_are_seeded_and_distinct() {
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
