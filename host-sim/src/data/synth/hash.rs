//! Integer lattice hashes of the renderer's value noise. With the host's generator
//! ([`crate::rng`]) they are all the randomness of a scene, so a seed fixes every output
//! byte.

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
    // Through i64: the value fits, and the signed conversion is one instruction.
    ((h >> 11) as i64) as f64 * (2.0 / (1u64 << 53) as f64) - 1.0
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
