//! The DSP backend's instructions on the target (inline assembly on this
//! Cortex-M7, and its FPU square root) against their portable definitions (`dsp::portable`, the ones
//! the host tests check): random and extreme operands, and the two block
//! loops on every length class (odd and even pair counts, every remainder of
//! four) with random words, the pair-band loops at two strides, rows of
//! 4 x 2 blocks in both layouts, the
//! requantization of a row of sums, the weights' unpacking, the gathering of
//! pixel pairs and the moments and bounds of a channel.

use cat_int8::kernels::dsp::{self, portable};
use cat_int8::rng::SplitMix64;

/// Words whose halves or bytes sit at the edges of their ranges.
const EXTREMES: [u32; 8] = [
    0,
    0xFFFF_FFFF,
    0x8000_8000,
    0x7FFF_7FFF,
    0x8000_7FFF,
    0x0080_807F,
    0x7F80_0180,
    0x0001_FFFF,
];

/// An operand: an extreme one in a quarter of the draws, else random.
fn operand(rng: &mut SplitMix64) -> u32 {
    let v = rng.next_u64();
    if v.is_multiple_of(4) {
        EXTREMES[(v >> 8) as usize % EXTREMES.len()]
    } else {
        (v >> 32) as u32
    }
}

/// Checks every instruction and block; the number of comparisons, or the
/// name of the first that differs.
pub fn check() -> Result<usize, &'static str> {
    let mut rng = SplitMix64::new(72);
    let mut count = 0;
    for _ in 0..20_000 {
        let (a, b) = (operand(&mut rng), operand(&mut rng));
        let acc = operand(&mut rng) as i32;
        let same = [
            dsp::smlad(a, b, acc) == portable::smlad(a, b, acc),
            dsp::sxtb16::<0>(a) == portable::sxtb16::<0>(a),
            dsp::sxtb16::<8>(a) == portable::sxtb16::<8>(a),
            dsp::sxtb16::<16>(a) == portable::sxtb16::<16>(a),
            dsp::sxtb16::<24>(a) == portable::sxtb16::<24>(a),
            dsp::ssub16(a, b) == portable::ssub16(a, b),
            // Every finite non-negative float, subnormals and zero included.
            dsp::vsqrt(f32::from_bits(a & 0x7F7F_FFFF)).to_bits()
                == portable::vsqrt(f32::from_bits(a & 0x7F7F_FFFF)).to_bits(),
        ];
        let names = [
            "smlad",
            "sxtb16",
            "sxtb16 ror 8",
            "sxtb16 ror 16",
            "sxtb16 ror 24",
            "ssub16",
            "vsqrt",
        ];
        if let Some(i) = same.iter().position(|&ok| !ok) {
            return Err(names[i]);
        }
        count += same.len();
    }
    let mut x = [0u32; 64];
    let mut w = [0u32; 64];
    let mut band = [0u16; 512];
    let mut pairs = [0u32; 160];
    for round in 0..400 {
        x.iter_mut()
            .chain(w.iter_mut())
            .for_each(|v| *v = operand(&mut rng));
        band.iter_mut().for_each(|v| *v = operand(&mut rng) as u16);
        let acc = [0; 4].map(|_: i32| operand(&mut rng) as i32);
        // block: 1 to 16 pair steps of 4 words.
        let len = 4 * (1 + round % 16);
        if dsp::block(&x[..len], &w[..len], acc) != portable::block(&x[..len], &w[..len], acc) {
            return Err("block");
        }
        // band_block: 0 to 24 rows, strides 3 to 20, any start.
        let rows = round % 25;
        let stride = 3 + (rng.next_u64() % 18) as usize;
        let start = (rng.next_u64() % 8) as usize;
        let (wb, band) = (&w[..2 * rows], &band[..]);
        let want = portable::band_block(band, start, stride, wb, acc);
        if dsp::band_block(band, start, stride, wb, acc) != want {
            return Err("band_block");
        }
        // pair_block and pair_block4: 0 to 8 rows 6 words apart, 0 to 4 rows 34
        // words apart, any start inside the band, 0 to 3 blocks 4 words apart.
        pairs.iter_mut().for_each(|v| *v = operand(&mut rng));
        let (rows, start) = (round % 9, (rng.next_u64() % 90) as usize);
        let w6 = &w[..2 * rows];
        let (rows, start34) = (round % 5, (rng.next_u64() % 40) as usize);
        let w34 = &w[..2 * rows];
        let (p, n) = (&pairs[..], round / 9 % 4);
        let ([mut got, mut want], [mut got34, mut want34]) = ([[[0; 4]; 3]; 2], [[[0; 4]; 3]; 2]);
        dsp::pair_block::<6>(p, start, 4, w6, acc, n, |b, s| got[b] = s);
        portable::pair_block::<6>(p, start, 4, w6, acc, n, |b, s| want[b] = s);
        dsp::pair_block::<34>(p, start34, 4, w34, acc, n, |b, s| got34[b] = s);
        portable::pair_block::<34>(p, start34, 4, w34, acc, n, |b, s| want34[b] = s);
        if got != want || got34 != want34 {
            return Err("pair_block");
        }
        dsp::pair_block4::<6>(p, start, 4, w6, acc, n, |b, s| got[b] = s);
        portable::pair_block4::<6>(p, start, 4, w6, acc, n, |b, s| want[b] = s);
        dsp::pair_block4::<34>(p, start34, 4, w34, acc, n, |b, s| got34[b] = s);
        portable::pair_block4::<34>(p, start34, 4, w34, acc, n, |b, s| want34[b] = s);
        if got != want || got34 != want34 {
            return Err("pair_block4");
        }
        // quad_blocks: 1 to 3 blocks of 8 or 16 rows (the assembly loop) or of 0 to 15 (the
        // portable code below eight), both layouts, steps of 0 to 5 words (all inside).
        let acc8 = [0; 8].map(|_: i32| operand(&mut rng) as i32);
        let rows = [8, 16, round % 16][round % 3];
        let (blocks, da, db) = (1 + round % 3, round % 6, (round / 6) % 6);
        let (a, b) = (&pairs[..], &w[..]);
        let (mut got, mut want) = ([0i32; 80], [0i32; 80]);
        dsp::quad_blocks::<4, 32, true>(a, da, b, db, rows, blocks, &acc8, &mut got);
        portable::quad_blocks::<4, 32, true>(a, da, b, db, rows, blocks, &acc8, &mut want);
        if got != want {
            return Err("quad_blocks pixels");
        }
        dsp::quad_blocks::<4, 24, false>(a, da, b, db, rows, blocks, &acc8, &mut got);
        portable::quad_blocks::<4, 24, false>(a, da, b, db, rows, blocks, &acc8, &mut want);
        if got != want {
            return Err("quad_blocks channels");
        }
        // requantize_row: 1 to 24 random sums, any multiplier, shifts 33 to 62
        // (some rows clip, some do not).
        let len = 1 + round % 24;
        let mut sums = [0i32; 24];
        sums.iter_mut().zip(&x).for_each(|(s, &v)| *s = v as i32);
        let sums = &sums[..len];
        let shift = 33 + (rng.next_u64() % 30) as i32;
        let r = cat_int8::fixed::Requantizer::new(operand(&mut rng) as i32, shift);
        let form = r.high_word().ok_or("requantize_row form")?;
        let zp = (rng.next_u64() % 256) as i32 - 128;
        let (mut got, mut want) = ([0u8; 24], [0u8; 24]);
        let clipped = dsp::requantize_row(sums, &mut got[..len], form, zp);
        if clipped != portable::requantize_row(sums, &mut want[..len], form, zp) || got != want {
            return Err("requantize_row");
        }
        // unpack_rows and unpack_columns: 0 to 15 rows, 1 to 15 channels 12
        // or 16 bytes apart, from any byte.
        let mut bytes = [0u8; 320];
        bytes.iter_mut().for_each(|b| *b = operand(&mut rng) as u8);
        let (rows, at) = (round % 16, (rng.next_u64() % 64) as usize);
        let (f0, f1) = (&bytes[at..][..4 * rows], &bytes[at + 64..][..4 * rows]);
        let (mut got, mut want) = ([0u32; 64], [0u32; 64]);
        dsp::unpack_rows::<4>(f0, f1, &mut got);
        portable::unpack_rows::<4>(f0, f1, &mut want);
        if got != want {
            return Err("unpack_rows");
        }
        // ... rows 8 words apart, from any word of the first two.
        let odd = round % 2;
        dsp::unpack_rows::<8>(f0, f1, &mut got[odd..]);
        portable::unpack_rows::<8>(f0, f1, &mut want[odd..]);
        if got != want {
            return Err("unpack_rows 8");
        }
        let (channels, stride) = (1 + round % 15, 12 + 4 * (round % 2));
        let (f0, f1) = (
            &bytes[at..][..stride * channels],
            &bytes[..stride * channels],
        );
        let (mut got, mut want) = ([0u32; 64], [0u32; 64]);
        let (g0, g1) = got.split_at_mut(32);
        dsp::unpack_columns(f0, f1, stride, &mut g0[..2 * channels], g1);
        let (w0, w1) = want.split_at_mut(32);
        portable::unpack_columns(f0, f1, stride, &mut w0[..2 * channels], w1);
        if got != want {
            return Err("unpack_columns");
        }
        // moments_words: 0 to 79 bytes from any byte, bounds from the
        // extremes or random.
        let (len, at) = (round % 80, (rng.next_u64() % 64) as usize);
        let (hi, lo) = (operand(&mut rng), operand(&mut rng));
        let values = &bytes[at..][..len];
        if dsp::moments_words(values, hi, lo) != portable::moments_words(values, hi, lo) {
            return Err("moments_words");
        }
        // gather_columns: 1 to 6 channels 37 bytes apart, steps of 4 to 12
        // words.
        let (channels, step) = (1 + round % 6, 4 + round % 9);
        let zp = operand(&mut rng);
        let (mut got, mut want) = ([0u32; 80], [0u32; 80]);
        let dst = 4 + (channels - 1) * step;
        dsp::gather_columns(&bytes, at, 37, zp, &mut got[..dst], step);
        portable::gather_columns(&bytes, at, 37, zp, &mut want[..dst], step);
        if got != want {
            return Err("gather_columns");
        }
        // gather_rows: 1 to 4 channels 70 bytes apart, 1 to 4 kernel rows 17
        // bytes apart.
        let (channels, kh) = (1 + round % 4, 1 + (round / 4) % 4);
        let (mut got, mut want) = ([0u32; 80], [0u32; 80]);
        let dst = 4 * kh * channels;
        dsp::gather_rows(&bytes, at % 8, 17, 70, kh, zp, &mut got[..dst]);
        portable::gather_rows(&bytes, at % 8, 17, 70, kh, zp, &mut want[..dst]);
        if got != want {
            return Err("gather_rows");
        }
        count += 13;
    }
    Ok(count)
}
