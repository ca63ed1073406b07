//! The DSP backend's instance normalisation and activation: the optimised
//! backend's algorithm (moments, then a table of the byte range or each
//! value directly, [`crate::kernels::fast`]) with each value's steps written
//! for a 32-bit core (one `SMULL` and 32-bit operations, no 64-bit shifts
//! or branches on the shift), which the portable code leaves to the
//! compiler at about twice the instructions on a Cortex-M7.
//!
//! Each channel's multiplier takes its integer square root from the FPU's
//! (`VSQRT`, [`root`]) rather than the 64-bit digit loop of
//! [`crate::fixed::isqrt`], the same number.
//!
//! A channel whose requantization shift is outside 1 to 62, or whose scaled
//! values would not fit 32 bits (see [`Line::new`]), runs the portable
//! per-channel code.

use super::{moments, vsqrt, Moments};
use crate::config::Activation;
use crate::fixed::{isqrt, isqrt_from, leaky_relu, NORM_FRACTION_BITS};
use crate::kernels::fast::{normalise, Channel};
use crate::kernels::generic::NormChannel;
use crate::kernels::NormLayer;

/// Instance normalisation and activation of `data` in place (the contract of
/// [`crate::kernels::Kernels::norm_act`]); returns the clipped count.
pub(super) fn norm_act(layer: &NormLayer<'_>, data: &mut [u8]) -> u64 {
    norm_act_with(layer, data, moments, lookup, (entries, 1))
}

/// The table entries of raw values `lo ..= hi` of `line`, one at a time.
fn entries(line: &Line, lo: i32, hi: i32, table: &mut [u16; 256]) {
    for q in lo..hi + 1 {
        table[q as u8 as usize] = line.apply(q) as u16;
    }
}

/// Each byte of `values` replaced by the low byte of its entry of `table`;
/// the sum of the entries' bits 8 and up.
fn lookup(values: &mut [u8], table: &[u16; 256]) -> u32 {
    let mut count = 0u32;
    for b in values.iter_mut() {
        let e = table[*b as usize];
        count += u32::from(e >> 8);
        *b = e as u8;
    }
    count
}

/// [`norm_act`] with each channel's [`Moments`] found by `moments` (bounds
/// that hold every value: the table is built over them), its table entries
/// of the values `lo ..= hi` written by `table.0` (each [`Line::apply`] at
/// the value's byte), and the table applied by `lookup` (each byte becomes
/// the low byte of its entry; the sum of the entries' bits 8 and up is the
/// clipped count), for the Helium backend. A channel is normalised value by
/// value instead where `table.1` times its values is at most its range.
pub(in crate::kernels) fn norm_act_with(
    layer: &NormLayer<'_>,
    data: &mut [u8],
    moments: impl Fn(&[u8]) -> Moments,
    lookup: impl Fn(&mut [u8], &[u16; 256]) -> u32,
    table: (impl Fn(&Line, i32, i32, &mut [u16; 256]), usize),
) -> u64 {
    let (entries, direct) = table;
    let n = layer.pixels;
    let mut saturated = 0u64;
    let mut table = [0u16; 256];
    for c in 0..layer.channels {
        let values = &mut data[c * n..(c + 1) * n];
        let m: Moments = moments(values);
        let channel = NormChannel::with_root(layer, c, m.sum, m.squares, root);
        let Some(line) = Line::new(&channel) else {
            saturated += u64::from(normalise(
                &channel,
                m,
                values,
                &mut table,
                (Channel::fill, Channel::apply_all),
            ));
            continue;
        };
        let mut count = 0u32;
        if direct * values.len() <= (m.hi as i32 - m.lo as i32) as usize {
            for b in values.iter_mut() {
                let e = line.apply(*b as i8 as i32);
                count += e >> 8;
                *b = e as u8;
            }
        } else {
            entries(&line, m.lo as i32, m.hi as i32, &mut table);
            count = lookup(values, &table);
        }
        saturated += u64::from(count);
    }
    saturated
}

/// [`isqrt`]`(n)` for the `n` of [`crate::fixed::norm_scaled`] (in
/// `[2^60, 2^62)`; any other `n` takes [`isqrt`]) without 64-bit loops: the
/// single-precision root of the top word (`VSQRT`, within about `2^8` of the
/// root), one Newton step `e / 2r` for its error `e = n - r^2` (in single
/// precision from `e`'s top bits: within one), then [`isqrt_from`]'s exact
/// steps.
fn root(n: u64) -> u64 {
    if !(1 << 60..1 << 62).contains(&n) {
        return isqrt(n);
    }
    // (n >> 32) is in [2^28, 2^30): sqrt(n) ~ 2^16 sqrt(n >> 32) < 2^31 + 1.
    let r0 = (vsqrt((n >> 32) as u32 as f32) * 65536.0) as u32 as u64;
    // |r0 - sqrt(n)| < 2^9, so |e| < 2^41 and e >> 16 fits an i32.
    let e = n as i64 - (r0 * r0) as i64;
    let step = ((e >> 16) as i32 as f32) * (32768.0 / r0 as f32);
    isqrt_from(n, (r0 as i64 + step as i32 as i64) as u64)
}

/// One channel's normalisation of a raw int8 value, with a shift of 33 to 62.
pub(in crate::kernels) struct Line {
    pub(in crate::kernels) n: i32,
    pub(in crate::kernels) sum: i32,
    pub(in crate::kernels) multiplier: i32,
    /// `2^(shift - 33)`: half a unit of the result in the high word.
    round: i32,
    /// `shift - 32`.
    pub(in crate::kernels) shift: u32,
    pub(in crate::kernels) beta: i32,
    pub(in crate::kernels) leaky: bool,
    /// The output zero point plus 128.
    pub(in crate::kernels) offset: i32,
}

impl Line {
    /// `None` when the channel's shift is outside 33 to 62 and cannot be
    /// brought there.
    ///
    /// A shift `s` from 1 to 32 becomes 33 with `N q - S` scaled by
    /// `2^(33 - s)` first (where that fits `i32`: `255 N 2^(33 - s) < 2^31`):
    /// with `X = p + 2^(s-1)`, the rounding `floor((X - [p < 0]) / 2^s)`
    /// equals `floor((X 2^e - [p < 0]) / 2^(s+e))` for every integer `X`
    /// (both are `floor((X - 1) / 2^s)` for a negative `p`), so the result
    /// is the same.
    fn new(c: &NormChannel) -> Option<Line> {
        let scale = match c.shift {
            33..=62 => 0,
            1..=32 => 33 - c.shift as u32,
            _ => return None,
        };
        if (255 * c.n as i64) << scale >= 1 << 31 {
            return None;
        }
        let shift = c.shift + scale as i32;
        Some(Line {
            n: c.n << scale,
            sum: c.sum << scale,
            multiplier: c.multiplier,
            round: 1 << (shift - 33),
            shift: (shift - 32) as u32,
            beta: c.beta,
            leaky: c.activation == Activation::LeakyRelu,
            offset: c.zero_point as i32 + 128,
        })
    }

    /// The output byte of raw value `q` in bits 0 to 7, 1 in bit 8 when it
    /// was clipped: [`NormChannel::apply`]'s steps.
    #[inline(always)]
    pub(in crate::kernels) fn apply(&self, q: i32) -> u32 {
        // requantize(N q - S): `Requantizer`'s high-word form (see
        // `crate::fixed::Requantizer`), |result| < 2^30.
        let p = (self.n * q - self.sum) as i64 * self.multiplier as i64;
        let high = ((p + (p >> 63)) >> 32) as i32;
        let r = (high + self.round) >> self.shift;
        let v = r.saturating_add(self.beta);
        let v = if self.leaky {
            leaky_relu(v)
        } else {
            v & !(v >> 31)
        };
        // Past 2^30 in magnitude every value clips the same way, and the
        // rounding below cannot overflow.
        let v = v.clamp(-(1 << 30), 1 << 30);
        let half = 1 << (NORM_FRACTION_BITS - 1);
        // rounding_shift_right(v, 16) (ties away from zero), plus the zero
        // point and 128: the output is t - 128 when 0 <= t <= 255.
        let t = ((v + (v >> 31) + half) >> NORM_FRACTION_BITS) + self.offset;
        let clipped = u32::from(t as u32 > 255);
        ((t.clamp(0, 255) as u32) ^ 0x80) | clipped << 8
    }
}

#[cfg(test)]
mod tests {
    use super::{root, Line};
    use crate::fixed::isqrt;
    use crate::kernels::mve::{portable::line_entries, LineWords};
    use crate::rng::SplitMix64;

    /// The Helium backend's table entries (its portable definition, which
    /// the `cat-int8/m55` program checks the assembly against) are
    /// [`Line::apply`]'s over every raw value, for random lines with both
    /// activations, wide and narrow betas (clipping at both ends, or not),
    /// and lines whose roundings meet ties.
    #[test]
    fn helium_line_entries_are_line_apply() {
        let mut rng = SplitMix64::new(21);
        for case in 0..40_000 {
            let shift = rng.range_i64(33, 62) as i32;
            let mut line = Line {
                n: rng.range_i64(1, 1 << 16) as i32,
                sum: rng.range_i64(-(1 << 24), 1 << 24) as i32,
                multiplier: rng.range_i64(1 << 30, (1 << 31) - 1) as i32,
                round: 1 << (shift - 33),
                shift: (shift - 32) as u32,
                beta: rng.next_u64() as i32 >> rng.range_i64(0, 31),
                leaky: case % 2 == 0,
                offset: rng.range_i64(0, 255) as i32,
            };
            if case % 4 == 1 {
                // At q = 0, v = beta < 0 and the slope takes it to an odd
                // multiple of 2^15 (0.2 of 5 (2 j + 1) 2^15): the last
                // rounding's tie below zero.
                line.sum = 0;
                line.leaky = true;
                line.beta = -(2 * rng.range_i64(0, 100) as i32 + 1) * 163_840;
            }
            if case % 4 == 3 {
                // At q = -1 the product -2^(31 + s) has a zero low word: its
                // high word less one takes the shift's rounding down by one,
                // to 2^15 - 1 after beta, just below the last rounding's tie.
                let s = rng.range_i64(1, 7) as u32;
                line.n = 1 << (s + 1);
                line.sum = 0;
                line.multiplier = 1 << 30;
                line.round = 1 << (s - 1);
                line.shift = s;
                line.beta = 1 << 15;
            }
            let mut e = [0u16; 256];
            line_entries(&LineWords::new(&line), -128, &mut e);
            for (q, &e) in (-128..128).zip(&e) {
                assert_eq!(u32::from(e), line.apply(q), "case {case}, q {q}");
            }
        }
    }

    /// The root equals `isqrt` over the whole scaled range: its ends, around
    /// perfect squares (where one off shows) and random values.
    #[test]
    fn root_is_isqrt() {
        let mut rng = SplitMix64::new(20);
        let check = |n: u64| assert_eq!(root(n), isqrt(n), "n = {n:#x}");
        for n in [
            0,
            1,
            (1 << 60) - 1,
            1 << 60,
            (1 << 62) - 1,
            1 << 62,
            u64::MAX,
        ] {
            check(n);
        }
        for _ in 0..20_000 {
            let r = (1u64 << 30) + rng.next_u64() % (1 << 30);
            for n in [
                r * r - 1,
                r * r,
                r * r + 1,
                r * r + 2 * r,
                (r + 1) * (r + 1) - 1,
            ] {
                check(n);
            }
            check((1 << 60) + rng.next_u64() % (3 << 60));
        }
    }
}
