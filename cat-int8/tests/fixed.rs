//! Fixed-point primitives against exact (i128 / rational) references.

use cat_int8::crc32;
use cat_int8::fixed::{
    isqrt, leaky_relu, norm_denominator, norm_multiplier, quantize_multiplier, requantize,
    rounding_shift_right, split_q31, Epsilon, Requantizer, LEAKY_SLOPE_Q34, NORM_FRACTION_BITS,
};
use cat_int8::rng::SplitMix64;

/// round(x / 2^n), ties away from zero, in i128.
fn exact_shift(x: i128, n: u32) -> i128 {
    if n == 0 {
        return x;
    }
    let d = 1i128 << n;
    let q = x.abs() / d;
    let r = x.abs() % d;
    let q = if 2 * r >= d { q + 1 } else { q };
    if x < 0 {
        -q
    } else {
        q
    }
}

/// The exact requantization: round(acc * m * 2^-shift) saturated to i32.
fn exact_requantize(acc: i32, m: i32, shift: i32) -> i32 {
    let p = acc as i128 * m as i128;
    let v = if shift >= 0 {
        exact_shift(p, shift as u32)
    } else {
        p << (-shift).min(64)
    };
    v.clamp(i32::MIN as i128, i32::MAX as i128) as i32
}

#[test]
fn requantize_rounds_half_away_from_zero() {
    let half = 1 << 30; // 0.5
    assert_eq!(requantize(5, half, 31), 3); // 2.5
    assert_eq!(requantize(-5, half, 31), -3); // -2.5
    assert_eq!(requantize(3, half, 31), 2); // 1.5
    assert_eq!(requantize(-3, half, 31), -2);
    assert_eq!(requantize(-1, half, 31), -1); // -0.5
    assert_eq!(requantize(1, half, 32), 0); // 0.25
    assert_eq!(requantize(-1, half, 32), 0);
    assert_eq!(requantize(7, half, 33), 1); // 0.875
    assert_eq!(requantize(-7, half, 33), -1);
    assert_eq!(requantize(-9, half, 33), -1); // -1.125
    assert_eq!(requantize(-10, half, 33), -1); // -1.25
    assert_eq!(requantize(-11, half, 33), -1); // -1.375
    assert_eq!(requantize(-12, half, 33), -2); // -1.5
    assert_eq!(rounding_shift_right(-6, 2), -2); // -1.5
    assert_eq!(rounding_shift_right(-5, 2), -1); // -1.25
    assert_eq!(rounding_shift_right(6, 2), 2);
}

#[test]
fn requantize_saturates() {
    assert_eq!(requantize(i32::MIN, i32::MIN, 0), i32::MAX); // 2^62
    assert_eq!(requantize(i32::MIN, 1 << 30, 0), i32::MIN);
    assert_eq!(requantize(i32::MAX, i32::MAX, 0), i32::MAX);
    assert_eq!(requantize(1, 1 << 30, -2), i32::MAX); // 2^32
    assert_eq!(requantize(-1, 1 << 30, -2), i32::MIN);
    assert_eq!(requantize(0, i32::MAX, -40), 0);
    assert_eq!(requantize(3, 1 << 30, -200), i32::MAX);
    assert_eq!(requantize(1, 1, -30), 1 << 30);
}

#[test]
fn requantize_handles_large_shifts() {
    let p = (i32::MIN, i32::MIN); // product 2^62
    assert_eq!(requantize(p.0, p.1, 62), 1);
    assert_eq!(requantize(p.0, p.1, 63), 1); // exactly one half
    assert_eq!(requantize(p.0, p.1, 64), 0);
    assert_eq!(requantize(p.0, p.1, 1000), 0);
    assert_eq!(requantize(i32::MIN, i32::MAX, 63), 0); // -(0.5 - 2^-32)
    assert_eq!(requantize(i32::MIN, i32::MIN, 63), 1); // 0.5 exactly
    assert_eq!(requantize(i32::MIN, -i32::MAX, 63), 0);
    assert_eq!(requantize(i32::MAX, i32::MAX, 63), 0); // just below one half
    assert_eq!(rounding_shift_right(i64::MIN, 64), -1);
    assert_eq!(rounding_shift_right(i64::MIN, 65), 0);
    assert_eq!(rounding_shift_right(i64::MAX, 63), 1);
    assert_eq!(rounding_shift_right(i64::MAX, 64), 0);
}

#[test]
fn requantize_multiplier_extremes() {
    for acc in [-(1 << 30), -12345, -1, 0, 1, 777, 1 << 30] {
        assert_eq!(requantize(acc, 0, 31), 0);
        assert_eq!(requantize(acc, 1, 0), acc);
        // (1 - 2^-31) keeps every accumulator up to 2^30 unchanged.
        assert_eq!(requantize(acc, i32::MAX, 31), acc);
        assert_eq!(requantize(acc, 1 << 30, 30), acc);
        // A negative multiplier (instance norm with negative gamma) mirrors.
        assert_eq!(
            requantize(acc, -(1 << 30), 31),
            -requantize(acc, 1 << 30, 31)
        );
    }
}

#[test]
fn requantize_matches_exact_arithmetic() {
    let mut rng = SplitMix64::new(1);
    for i in 0..200_000 {
        let acc = match i % 3 {
            0 => rng.next_u64() as i32,
            1 => rng.range_i64(-70_000, 70_000) as i32,
            _ => rng.range_i64(-300, 300) as i32,
        };
        let m = match i % 4 {
            0 => rng.next_u64() as i32,
            _ => rng.range_i64(1 << 30, (1 << 31) - 1) as i32,
        };
        let shift = rng.range_i64(-40, 70) as i32;
        assert_eq!(
            requantize(acc, m, shift),
            exact_requantize(acc, m, shift),
            "{acc} {m} {shift}"
        );
        let x = rng.next_u64() as i64 >> rng.range_i64(0, 63);
        let n = rng.range_i64(0, 70) as u32;
        assert_eq!(
            rounding_shift_right(x, n) as i128,
            exact_shift(x as i128, n)
        );
    }
}

#[test]
fn requantizer_equals_requantize() {
    // Every shift (the fast path is 32..=62), the extreme accumulators and
    // multipliers, rounding ties, and random values.
    let mut rng = SplitMix64::new(12);
    let multipliers = [
        i32::MIN,
        -(1 << 30),
        -1,
        0,
        1,
        1 << 30,
        1_518_500_250,
        i32::MAX,
    ];
    let mut accs = vec![
        i32::MIN,
        i32::MIN + 1,
        -(1 << 30),
        -3,
        -2,
        -1,
        0,
        1,
        2,
        3,
        i32::MAX,
    ];
    let mut checked = 0;
    for shift in -8..=70 {
        for &m in &multipliers {
            let r = Requantizer::new(m, shift);
            // Exact ties: acc * m = (2j + 1) 2^(shift - 1) for m = 2^30.
            if m == 1 << 30 && (31..=61).contains(&shift) {
                let tie = 1i64 << (shift - 31);
                accs.extend([tie, 3 * tie, -tie, -3 * tie].map(|v| v as i32));
            }
            for &acc in &accs {
                assert_eq!(r.apply(acc), requantize(acc, m, shift), "{acc} {m} {shift}");
                assert_eq!(r.apply(acc), exact_requantize(acc, m, shift));
                checked += 1;
            }
        }
        for _ in 0..2000 {
            let acc = (rng.next_u64() as i32) >> rng.range_i64(0, 31);
            let m = rng.next_u64() as i32;
            let r = Requantizer::new(m, shift);
            assert_eq!(r.apply(acc), requantize(acc, m, shift), "{acc} {m} {shift}");
        }
    }
    assert!(checked > 5000);
}

#[test]
fn quantize_multiplier_round_trips() {
    let mut rng = SplitMix64::new(2);
    for _ in 0..10_000 {
        let real = libm::exp2(rng.uniform() * 60.0 - 32.0);
        let (m, s) = quantize_multiplier(real);
        assert!((1 << 30..=i32::MAX).contains(&m) && (0..=63).contains(&s));
        let back = m as f64 * libm::exp2(-s as f64);
        assert!(((back - real) / real).abs() < 1e-9, "{real} {m} {s}");
    }
    assert_eq!(quantize_multiplier(1e-12), (0, 0));
    assert_eq!(quantize_multiplier(3e9), (i32::MAX, 0));
    assert_eq!(quantize_multiplier(0.0), (0, 0));
    assert_eq!(quantize_multiplier(f64::NAN), (0, 0));
    assert_eq!(split_q31(-0.75), (-(3 << 29), 0));
    assert_eq!(split_q31(1.0), (1 << 30, 1));
}

#[test]
fn isqrt_is_exact() {
    let mut rng = SplitMix64::new(3);
    let mut values: Vec<u64> = vec![0, 1, 2, 3, 4, 5, 15, 16, 17, u64::MAX, u64::MAX - 1];
    for r in [1u64, 3, 1 << 20, (1 << 32) - 1, 3_037_000_499] {
        values.extend([r * r - 1, r * r, r * r + 1]);
    }
    for _ in 0..100_000 {
        values.push(rng.next_u64() >> rng.range_i64(0, 63));
    }
    for n in values {
        assert_eq!(isqrt(n), n.isqrt(), "{n}");
    }
}

#[test]
fn norm_multiplier_is_accurate() {
    let mut rng = SplitMix64::new(4);
    for _ in 0..50_000 {
        let spread = rng.next_u64() >> rng.range_i64(6, 63);
        let eps = Epsilon::from_f64(libm::exp2(rng.uniform() * 80.0 - 50.0));
        assert!(eps.is_valid());
        let e = eps.mantissa as f64 * libm::exp2(eps.exponent as f64);
        let gamma = (rng.uniform() * 4.0 - 2.0) * libm::exp2(rng.uniform() * 20.0 - 10.0);
        let (gm, ge) = split_q31(gamma);
        let (m, s) = norm_multiplier(norm_denominator(spread, eps), gm, ge);
        let real = gm as f64 * libm::exp2((ge - 31) as f64) * (1u64 << NORM_FRACTION_BITS) as f64
            / (spread as f64 + e).sqrt();
        let got = m as f64 * libm::exp2(-s as f64);
        assert!(
            ((got - real) / real).abs() < 5e-9,
            "{spread} {e} {gamma}: {got} vs {real}"
        );
        assert!(m.unsigned_abs() < 1 << 31 && m.unsigned_abs() >= 1 << 30);
    }
    assert_eq!(norm_multiplier(100, 0, 3), (0, 0));
    // Degenerate denominators do not panic.
    let _ = norm_multiplier(0, i32::MAX, 64);
    let _ = norm_multiplier(u128::MAX, i32::MIN, -64);
    let _ = norm_denominator(
        u64::MAX,
        Epsilon {
            mantissa: u32::MAX,
            exponent: i32::MAX,
        },
    );
    let _ = norm_denominator(
        0,
        Epsilon {
            mantissa: 0,
            exponent: i32::MIN,
        },
    );
    // E = 0.8 exactly representable: (1 + 0.8) * 2^64.
    let e = Epsilon::from_f64(0.8);
    let d = norm_denominator(1, e);
    assert!(((d as f64) / libm::exp2(64.0) - 1.8).abs() < 1e-9);
}

#[test]
fn leaky_relu_is_a_fifth_rounded_away_from_zero() {
    assert!((LEAKY_SLOPE_Q34 as f64 / (1u64 << 34) as f64 - 0.2).abs() < 2e-11);
    let mut rng = SplitMix64::new(5);
    for i in 0..100_000 {
        let v = if i < 2000 { -i } else { rng.next_u64() as i32 };
        let expected = if v >= 0 {
            v
        } else {
            // round(v / 5), ties away (there are none: v / 5 never ends in .5).
            -((-(v as i64) * 2 + 5) / 10) as i32
        };
        assert_eq!(leaky_relu(v), expected, "{v}");
    }
    assert_eq!(leaky_relu(i32::MIN), -429_496_730); // -2^31 / 5 = -429 496 729.6
}

#[test]
fn crc32_check_values() {
    assert_eq!(crc32(b""), 0);
    assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
    assert_eq!(
        crc32(b"The quick brown fox jumps over the lazy dog"),
        0x414F_A339
    );
    let data: Vec<u8> = (0..1000u32).map(|i| (i * 7 + 3) as u8).collect();
    // Any single bit flip changes the CRC.
    let base = crc32(&data);
    for bit in (0..data.len() * 8).step_by(13) {
        let mut d = data.clone();
        d[bit / 8] ^= 1 << (bit % 8);
        assert_ne!(crc32(&d), base);
    }
}
