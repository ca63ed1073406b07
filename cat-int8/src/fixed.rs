//! Fixed-point arithmetic shared by every kernel: requantization, the integer
//! reciprocal square root of instance normalisation, and LeakyReLU.
//!
//! Everything here is exact integer arithmetic on `i32`/`i64`/`u64`, with one
//! rounding rule, so that every backend on every platform produces the same
//! bits. The functions are total: no input makes them panic or overflow.
//!
//! # Requantization
//!
//! A real multiplier `M > 0` is stored as a pair `(multiplier, shift)` with
//! `M = multiplier * 2^-shift`. The quantizer normalises `multiplier` to
//! `[2^30, 2^31)`, i.e. a Q0.31 fraction in `[0.5, 1)`, so that it keeps 31
//! significant bits; `shift` then is `31 - e` for `M = fraction * 2^e`.
//!
//! [`requantize`] computes `round(acc * multiplier / 2^shift)`:
//!
//! 1. `p = acc * multiplier` as an `i64`. Both factors are at most `2^31` in
//!    magnitude, so `|p| <= 2^62`: the product is exact, there is no
//!    intermediate rounding (unlike gemmlowp's doubling high multiply, which
//!    rounds once after the multiply and again after the shift).
//! 2. [`rounding_shift_right`]`(p, shift)`: the magnitude `|p|` (a `u64`) gets
//!    `2^(shift - 1)` added, i.e. one half in units of the result, and is shifted
//!    right by `shift`; the sign is put back. This is *round half away from
//!    zero*: `2.5 -> 3`, `-2.5 -> -3`, `-2.4 -> -2`. Working on the magnitude
//!    makes the rule symmetric, so negative accumulators are not biased
//!    towards minus infinity as a plain arithmetic shift would be.
//! 3. The result is saturated to the `i32` range; the caller adds the output
//!    zero point and saturates to `[-128, 127]`.
//!
//! A negative `shift` (a multiplier above `2^31`, which only the run-time
//! normalisation multipliers can need) shifts left with saturation.

/// Fraction bits of the intermediate value of instance normalisation: the
/// normalised, scaled value `gamma' * y` (in output quantization steps) is
/// held with 16 fraction bits while the shift `beta'` is added and the
/// activation is applied, then rounded once to an integer step.
pub const NORM_FRACTION_BITS: u32 = 16;

/// LeakyReLU's slope 0.2 with 34 fraction bits: `round(0.2 * 2^34)`
/// = 3 435 973 837, i.e. `0.2 + 1.2e-11`. With 34 bits the product error
/// stays below 0.025 for every `i32` input, less than the 0.1 that separates
/// `v / 5` from a rounding tie, so [`leaky_relu`] equals `round(v / 5)` exactly.
pub const LEAKY_SLOPE_Q34: i64 = 3_435_973_837;

/// `round(x / 2^n)`, ties away from zero, for any `x` and any `n`.
///
/// Works on the magnitude as a `u64` (which holds `|i64::MIN|` = 2^63), adds
/// half of the last kept unit, shifts, and restores the sign. For `n >= 64`
/// the quotient `|x| / 2^n` is at most one half, which rounds to `±1` only
/// for `|x| = 2^63, n = 64`.
pub const fn rounding_shift_right(x: i64, n: u32) -> i64 {
    if n == 0 {
        return x;
    }
    let magnitude = x.unsigned_abs();
    let rounded = if n >= 64 {
        if n == 64 && magnitude == 1 << 63 {
            1
        } else {
            0
        }
    } else {
        // magnitude <= 2^63 and half <= 2^62: the sum fits in a u64, and the
        // shifted result is below 2^63.
        let half = 1u64 << (n - 1);
        (magnitude + half) >> n
    };
    if x < 0 {
        -(rounded as i64)
    } else {
        rounded as i64
    }
}

/// `x * 2^n` saturated to the `i64` range.
const fn saturating_shift_left(x: i64, n: u32) -> i64 {
    if x == 0 {
        return 0;
    }
    let limit = if n >= 63 { 0 } else { i64::MAX >> n };
    if x > limit {
        i64::MAX
    } else if x < -limit {
        i64::MIN
    } else {
        x << n
    }
}

/// Saturates an `i64` to the `i32` range.
pub const fn saturate_i32(x: i64) -> i32 {
    if x > i32::MAX as i64 {
        i32::MAX
    } else if x < i32::MIN as i64 {
        i32::MIN
    } else {
        x as i32
    }
}

/// Saturates an `i64` to the int8 range `[-128, 127]`.
pub const fn saturate_i8(x: i64) -> i8 {
    if x > 127 {
        127
    } else if x < -128 {
        -128
    } else {
        x as i8
    }
}

/// `round(acc * multiplier / 2^shift)` (ties away from zero), saturated to
/// `i32`. See the module documentation for the derivation.
///
/// ```
/// use cat_int8::fixed::requantize;
/// let half = 1 << 30; // 0.5 in Q0.31
/// assert_eq!(requantize(5, half, 31), 3); // 2.5 rounds away from zero
/// assert_eq!(requantize(-5, half, 31), -3);
/// assert_eq!(requantize(i32::MAX, i32::MAX, -8), i32::MAX); // saturates
/// ```
pub const fn requantize(acc: i32, multiplier: i32, shift: i32) -> i32 {
    let product = acc as i64 * multiplier as i64;
    let scaled = if shift >= 0 {
        rounding_shift_right(product, shift as u32)
    } else {
        saturating_shift_left(product, shift.unsigned_abs())
    };
    saturate_i32(scaled)
}

/// [`requantize`] with the per-channel work done once: the same function of
/// `acc`, bit for bit, in five 32-bit instructions for the common shifts.
///
/// For `33 <= shift <= 62` (every multiplier below `2^-2`, which is what a
/// convolution's requantization almost always is), with `p = acc * multiplier`
/// (exact, `|p| <= 2^62`), `D = 2^shift` and `h = D / 2`:
///
/// * `p >= 0`: rounding half away from zero is `floor((p + h) / D)`;
/// * `p < 0`: it is `-floor((-p + h) / D) = floor((p + h - 1) / D)`, because
///   `-floor((q + h) / D) = ceil((-q - h) / D) = floor((-q - h + D - 1) / D)`
///   and `D - h = h`.
///
/// So the result is `floor((P + h) / D)` with `P = p + (p >> 63)` (`p >> 63`
/// is `-1` for a negative `p`, else 0). As `h = 2^32 * 2^(shift - 33)` is a
/// whole number of `2^32`, `floor((P + h) / D) = floor((floor(P / 2^32) +
/// 2^(shift - 33)) / 2^(shift - 32))`: the high word of `P` (below `2^30` in
/// magnitude), plus a constant below `2^30`, shifted right arithmetically.
/// No step overflows and the result always fits in an `i32` (no saturation
/// needed). For `1 <= shift <= 31` the same `t = P + h` (below `2^63` in
/// magnitude) is shifted right in two 32-bit halves, and saturated to `i32`
/// as [`requantize`] does when the high half of `t >> shift` is more than the
/// sign of its low half; other shifts (0, 32, negative, 63 and more) take
/// [`requantize`] itself.
///
/// ```
/// use cat_int8::fixed::{requantize, Requantizer};
/// let r = Requantizer::new(1_518_500_250, 37);
/// for acc in [-1_000_000, -45_264, -1, 0, 1, 45_264, 1_000_000] {
///     assert_eq!(r.apply(acc), requantize(acc, 1_518_500_250, 37));
/// }
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Requantizer {
    multiplier: i32,
    shift: i32,
    /// `2^(shift - 33)` when `33 <= shift <= 62`, else 0 (the general path).
    round: i32,
}

impl Requantizer {
    /// The requantization `(multiplier, shift)` of [`requantize`].
    pub const fn new(multiplier: i32, shift: i32) -> Self {
        let round = if shift >= 33 && shift <= 62 {
            1 << (shift - 33)
        } else {
            0
        };
        Requantizer {
            multiplier,
            shift,
            round,
        }
    }

    /// `(multiplier, 2^(shift - 33), shift - 32)` for `33 <= shift <= 62`,
    /// the high-word form: [`Requantizer::apply`] is then
    /// `(floor(P / 2^32) + 2^(shift - 33)) >> (shift - 32)` with
    /// `P = p + (p >> 63)`, `p = acc * multiplier`; `None` for other shifts.
    ///
    /// ```
    /// use cat_int8::fixed::Requantizer;
    /// assert_eq!(Requantizer::new(7, 40).high_word(), Some((7, 128, 8)));
    /// assert_eq!(Requantizer::new(7, 31).high_word(), None);
    /// ```
    pub const fn high_word(&self) -> Option<(i32, i32, u32)> {
        if self.round != 0 {
            Some((self.multiplier, self.round, (self.shift - 32) as u32))
        } else {
            None
        }
    }

    /// The `(multiplier, shift)` it was made from.
    pub const fn parts(&self) -> (i32, i32) {
        (self.multiplier, self.shift)
    }

    /// `requantize(acc, multiplier, shift)`.
    #[inline(always)]
    pub const fn apply(&self, acc: i32) -> i32 {
        if self.round != 0 {
            let p = acc as i64 * self.multiplier as i64;
            let high = ((p + (p >> 63)) >> 32) as i32;
            (high + self.round) >> (self.shift - 32)
        } else if self.shift >= 1 && self.shift <= 31 {
            let p = acc as i64 * self.multiplier as i64;
            let t = p + (p >> 63) + (1 << (self.shift - 1));
            let (low, high) = (t as u32, (t >> 32) as i32);
            let low = (low >> self.shift) | ((high as u32) << (32 - self.shift));
            let high = high >> self.shift;
            if high == (low as i32) >> 31 {
                low as i32
            } else if high < 0 {
                i32::MIN
            } else {
                i32::MAX
            }
        } else {
            requantize(acc, self.multiplier, self.shift)
        }
    }
}

/// LeakyReLU(0.2) of a fixed-point value: `v` for `v >= 0`, otherwise
/// `round(v * LEAKY_SLOPE_Q34 / 2^34)`, ties away from zero, which is exactly
/// `round(v / 5)`.
pub const fn leaky_relu(v: i32) -> i32 {
    if v >= 0 {
        v
    } else {
        // |v| <= 2^31 and the slope < 2^32: the product fits in an i64.
        rounding_shift_right(v as i64 * LEAKY_SLOPE_Q34, 34) as i32
    }
}

/// Integer square root `floor(sqrt(n))` by the bitwise (digit-by-digit) method.
///
/// The root is built one bit at a time from the top: `bit` walks the even
/// powers of two, `root` holds the partial root shifted so that
/// `root + bit` is the square of the candidate's new contribution, and
/// `rest` is what remains of `n`. 32 iterations at most, no division.
pub const fn isqrt(n: u64) -> u64 {
    let mut rest = n;
    let mut root = 0u64;
    let mut bit = 1u64 << 62;
    while bit > rest {
        bit >>= 2;
    }
    while bit != 0 {
        if rest >= root + bit {
            rest -= root + bit;
            root = (root >> 1) + bit;
        } else {
            root >>= 1;
        }
        bit >>= 2;
    }
    root
}

/// [`isqrt`]`(n)` from any `estimate` of it: stepped down while its square
/// is above `n`, then up while the next square is not, so the result is
/// exact whatever the estimate (for backends that find a close one from a
/// floating-point square root); one step per unit of the estimate's error.
pub const fn isqrt_from(n: u64, estimate: u64) -> u64 {
    // floor(sqrt(n)) < 2^32, whose square does not overflow.
    let mut r = if estimate > u32::MAX as u64 {
        u32::MAX as u64
    } else {
        estimate
    };
    while r * r > n {
        r -= 1;
    }
    while r < u32::MAX as u64 && (r + 1) * (r + 1) <= n {
        r += 1;
    }
    r
}

/// The epsilon term of instance normalisation in integer units,
/// `E = N^2 eps / scale^2 = mantissa * 2^exponent`: a small floating-point
/// number, because `E` ranges from below 1 (small bottleneck, coarse scale) to
/// above 2^40 (large image, fine scale) and its precision matters for nearly
/// constant channels.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct Epsilon {
    /// Significand, at least 1 (normalised to `[2^31, 2^32)` by the quantizer).
    pub mantissa: u32,
    /// Power of two, `MIN_EPS_EXPONENT` to `MAX_EPS_EXPONENT`.
    pub exponent: i32,
}

/// Smallest [`Epsilon::exponent`] (values below `2^-32` are negligible).
pub const MIN_EPS_EXPONENT: i32 = -64;
/// Largest [`Epsilon::exponent`], keeping `E < 2^60`.
pub const MAX_EPS_EXPONENT: i32 = 28;

impl Epsilon {
    /// The nearest `Epsilon` to a positive real (host side; non-positive or
    /// non-finite input gives the smallest one, huge input the largest).
    pub fn from_f64(real: f64) -> Self {
        let smallest = Epsilon {
            mantissa: 1,
            exponent: MIN_EPS_EXPONENT,
        };
        if !(real.is_finite() && real > 0.0) {
            return smallest;
        }
        let (fraction, e) = libm::frexp(real); // fraction in [0.5, 1)
        let mut mantissa = libm::round(fraction * (1u64 << 32) as f64) as u64;
        let mut exponent = e - 32;
        if mantissa == 1 << 32 {
            mantissa >>= 1;
            exponent += 1;
        }
        if exponent < MIN_EPS_EXPONENT {
            smallest
        } else if exponent > MAX_EPS_EXPONENT {
            Epsilon {
                mantissa: u32::MAX,
                exponent: MAX_EPS_EXPONENT,
            }
        } else {
            Epsilon {
                mantissa: mantissa as u32,
                exponent,
            }
        }
    }

    /// Whether the value is one a blob may hold.
    pub const fn is_valid(&self) -> bool {
        self.mantissa >= 1 && self.exponent >= MIN_EPS_EXPONENT && self.exponent <= MAX_EPS_EXPONENT
    }
}

/// `(V + E) * 2^64` exactly, for `V = N sum q^2 - S^2` (below 2^58) and a
/// valid `E`: both terms are below 2^124, their sum fits in a `u128`.
/// Out-of-range exponents are clamped so that the function stays total.
pub const fn norm_denominator(spread: u64, eps: Epsilon) -> u128 {
    let spread = if spread >= 1 << 60 { 1 << 60 } else { spread };
    let e = if eps.exponent < MIN_EPS_EXPONENT {
        MIN_EPS_EXPONENT
    } else if eps.exponent > MAX_EPS_EXPONENT {
        MAX_EPS_EXPONENT
    } else {
        eps.exponent
    };
    ((spread as u128) << 64) + ((eps.mantissa as u128) << (64 + e) as u32)
}

/// Run-time multiplier of instance normalisation for one channel.
///
/// With `N` pixels, raw int8 values `q`, `S = sum q` and
/// `V = N * sum q^2 - S^2`, the normalised value of a pixel is
/// `y = (N q - S) / sqrt(V + E)`, where `E = N^2 eps / scale^2` folds the
/// epsilon into integer units (the zero point cancels out). The channel's
/// scale `gamma' = gamma / output_scale = gamma_multiplier * 2^(gamma_exponent - 31)`
/// is folded in as well, so that
/// `requantize(N q - S, multiplier, shift)` is `gamma' * y` with
/// [`NORM_FRACTION_BITS`] fraction bits.
///
/// `denominator` is `(V + E) * 2^64` ([`norm_denominator`]); 0 is treated
/// as its smallest positive value.
///
/// Steps (integer reciprocal square root, then normalisation):
/// 1. `D = denominator` is scaled by `4^k` (`k` of either sign; a right
///    shift drops bits below a relative `2^-60`) so that it has 61 or 62 bits:
///    `Dn = D * 4^k` in `[2^60, 2^62)`, and `sqrt(V + E) = sqrt(Dn) / 2^(k + 32)`.
/// 2. `r = isqrt(Dn)`, in `[2^30, 2^31)` (relative error below `2^-30`).
/// 3. `m = floor(|gamma_multiplier| * 2^32 / r)`, at most `2^33`; then
///    `gamma' * 2^F / sqrt(V + E) = m * 2^(gamma_exponent - 31 + F + k)`.
/// 4. `m` is rounded to 31 bits, `m = m31 * 2^x`, giving `multiplier = ±m31`
///    and `shift = 31 - gamma_exponent - F - k - x`.
pub const fn norm_multiplier(
    denominator: u128,
    gamma_multiplier: i32,
    gamma_exponent: i32,
) -> (i32, i32) {
    let (scaled, k) = norm_scaled(denominator);
    norm_from_root(isqrt(scaled), k, gamma_multiplier, gamma_exponent)
}

/// Step 1 of [`norm_multiplier`]: `(Dn, k)` with `Dn = D * 4^k` in
/// `[2^60, 2^62)` (`D = 0` counts as 1).
pub const fn norm_scaled(denominator: u128) -> (u64, i32) {
    let d = if denominator == 0 { 1 } else { denominator };
    let bits = (128 - d.leading_zeros()) as i32;
    let k = (62 - bits).div_euclid(2);
    let dn = if k >= 0 {
        (d << (2 * k) as u32) as u64
    } else {
        (d >> (-2 * k) as u32) as u64
    };
    (dn, k)
}

/// `floor(g 2^32 / r)` for `g <= 2^31` and a non-zero `r`: the 64-bit
/// division on a 64-bit target (one instruction), else [`digit_quotient`].
const fn shifted_quotient(g: u64, r: u64) -> u64 {
    if cfg!(target_pointer_width = "64") {
        (g << 32) / r
    } else {
        digit_quotient(g, r)
    }
}

/// [`shifted_quotient`] for the `r` of [`norm_from_root`] (`[2^30, 2^31)`)
/// by two 16-bit digits of 32-bit divisions (the schoolbook method with each
/// digit estimated from the divisor's top half and corrected, at most
/// twice, by its low half), which a 32-bit core without a 64-bit divide
/// does in a few instructions; the 64-bit division for any other `r`.
const fn digit_quotient(g: u64, r: u64) -> u64 {
    if g > 1 << 31 || r < 1 << 30 || r >= 1 << 31 {
        return (g << 32) / r;
    }
    let (g, r) = (g as u32, r as u32);
    let high = g / r;
    // floor(rem 2^32 / r) = floor(u 2^32 / v), u < v, v's top bit set.
    let u = (g - high * r) << 1;
    let v = r << 1;
    let (top, low) = (v >> 16, v & 0xFFFF);
    let first = digit(u, top, low);
    // u 2^16 - first v < v: exact modulo 2^32.
    let rest = (u << 16).wrapping_sub(first.wrapping_mul(v));
    let second = digit(rest, top, low);
    ((high as u64) << 32) | ((first as u64) << 16) | second as u64
}

/// `floor(x 2^16 / v)` for `x < v`, `v = top 2^16 + low` with `top` in
/// `[2^15, 2^16)`: `x / top` lowered while it exceeds the exact digit.
const fn digit(x: u32, top: u32, low: u32) -> u32 {
    let mut q = x / top;
    let mut rest = x - q * top;
    while q >= 1 << 16 || q as u64 * low as u64 > (rest as u64) << 16 {
        q -= 1;
        rest += top;
        if rest >= 1 << 16 {
            break;
        }
    }
    q
}

/// Steps 3 and 4 of [`norm_multiplier`] from `r = isqrt(Dn)` and the `k` of
/// [`norm_scaled`] (a backend may find `r` another way, as long as it is
/// exactly [`isqrt`]'s; a zero `r`, which no `Dn` has, counts as 1).
pub const fn norm_from_root(
    r: u64,
    k: i32,
    gamma_multiplier: i32,
    gamma_exponent: i32,
) -> (i32, i32) {
    let g = gamma_multiplier.unsigned_abs() as u64;
    let r = if r == 0 { 1 } else { r };
    norm_from_quotient(shifted_quotient(g, r), k, gamma_multiplier, gamma_exponent)
}

/// Step 4 of [`norm_multiplier`] from step 3's quotient
/// `m = floor(|gamma_multiplier| * 2^32 / r)` (a backend may find it another
/// way, as long as it is exactly this number) and the `k` of
/// [`norm_scaled`].
pub const fn norm_from_quotient(
    m: u64,
    k: i32,
    gamma_multiplier: i32,
    gamma_exponent: i32,
) -> (i32, i32) {
    if gamma_multiplier == 0 {
        return (0, 0);
    }
    let mut m = m;
    let mbits = 64 - m.leading_zeros();
    let mut x = 0u32;
    if mbits > 31 {
        x = mbits - 31;
        m = rounding_shift_right(m as i64, x) as u64;
        if m == 1 << 31 {
            m >>= 1;
            x += 1;
        }
    }
    let shift = 31 - gamma_exponent - NORM_FRACTION_BITS as i32 - k - x as i32;
    let multiplier = if gamma_multiplier < 0 {
        -(m as i32)
    } else {
        m as i32
    };
    (multiplier, shift)
}

/// Splits a positive real multiplier into `(multiplier, shift)` with
/// `real ~= multiplier * 2^-shift`, `multiplier` in `[2^30, 2^31)` and `shift`
/// in `[0, 63]`, as stored for convolution outputs (host side, used by the
/// quantizer).
///
/// Multipliers too small to move any int32 accumulator by half a step
/// (below `2^-32`) become `(0, 0)`; multipliers of `2^31` or more (which would
/// saturate every non-zero accumulator) become `(i32::MAX, 0)`. Zero,
/// negative or non-finite input gives `(0, 0)`.
pub fn quantize_multiplier(real: f64) -> (i32, i32) {
    if !(real.is_finite() && real > 0.0) {
        return (0, 0);
    }
    let (multiplier, exponent) = split_q31(real);
    let shift = 31 - exponent;
    if shift > 63 {
        (0, 0)
    } else if shift < 0 {
        (i32::MAX, 0)
    } else {
        (multiplier, shift)
    }
}

/// Splits a real number into a signed Q0.31 mantissa and an exponent:
/// `real ~= mantissa * 2^(exponent - 31)`, `|mantissa|` in `[2^30, 2^31)`
/// (0 for a zero or non-finite input).
pub fn split_q31(real: f64) -> (i32, i32) {
    if !real.is_finite() || real == 0.0 {
        return (0, 0);
    }
    let (fraction, mut exponent) = libm::frexp(real); // |fraction| in [0.5, 1)
    let mut mantissa = libm::round(fraction * (1u64 << 31) as f64) as i64;
    if mantissa.unsigned_abs() == 1 << 31 {
        mantissa /= 2;
        exponent += 1;
    }
    (mantissa as i32, exponent)
}

#[cfg(test)]
mod tests {
    use super::digit_quotient;
    use crate::rng::SplitMix64;

    /// The two-digit quotient equals the 64-bit division over the root's
    /// range (its ends, `g` at 0, 1 and `2^31`, random values) and outside.
    #[test]
    fn digit_quotient_is_the_division() {
        let mut rng = SplitMix64::new(31);
        let check = |g: u64, r: u64| assert_eq!(digit_quotient(g, r), (g << 32) / r, "{g} / {r}");
        let rs = [1 << 30, (1 << 30) + 1, (1 << 31) - 1, 3 << 29];
        let gs = [0, 1, (1 << 30) - 1, 1 << 30, (1 << 31) - 1, 1 << 31];
        for r in rs {
            for g in gs {
                check(g, r);
            }
        }
        for _ in 0..200_000 {
            let r = (1 << 30) + rng.next_u64() % (1 << 30);
            let g = rng.next_u64() % ((1 << 31) + 1);
            check(g, r);
            check(g, (r >> (rng.next_u64() % 31)).max(1));
            check(r - 1 - g % r, r);
        }
    }
}
