//! The Helium backend's inline assembly on the target (this Cortex-M55)
//! against its portable definitions (`mve::portable`, the ones the host
//! tests check): the register block on random patches and weights with
//! extreme bytes, on every reduction length from 4 to 200 taps in steps of 4
//! (whole chunks of 16 and every tail) and some long ones; the byte sum on
//! every length from 0 to 100; the gathers (byte and halfword offsets, and
//! the interleaving one) and their reaches on random offsets, steps and
//! counts; the copy of one to three rows and the filling of a buffer's start
//! on every length from 0 to 100; the moments and the table lookup on every
//! length from 0 to 100 and a long one; the requantization of four sums on
//! random sums, multipliers, shifts, offsets and lane counts; the patch
//! through one to three pairs of channels with their requantization; a
//! normalisation's table entries for random lines, both activations, on
//! random runs of raw values; sixteen pixels of one channel in the lanes
//! (eight with stride 2, for one or two output channels) on random planes
//! and depths, with their requantization.

use cat_int8::kernels::mve::{self, portable, PIXELS};
use cat_int8::rng::SplitMix64;

/// Most taps checked.
const MOST: usize = 1040;

/// A byte: an extreme one (-128, -1, 0, 127) in a quarter of the draws.
fn byte(rng: &mut SplitMix64) -> u8 {
    let v = rng.next_u64();
    if v.is_multiple_of(4) {
        [0x80, 0xFF, 0, 0x7F][(v >> 8) as usize % 4]
    } else {
        (v >> 32) as u8
    }
}

/// Checks the block; the number of comparisons, or the name of the first
/// that differs.
pub fn check() -> Result<usize, &'static str> {
    let mut rng = SplitMix64::new(73);
    let mut patch = [0u8; PIXELS * MOST];
    let (mut w0, mut w1) = ([0u8; MOST], [0u8; MOST]);
    let mut count = 0;
    let lengths = (1..=50usize).map(|n| 4 * n).chain([512, 768, 1024, 1036]);
    for taps in lengths {
        for _ in 0..4 {
            for b in patch.iter_mut().chain(&mut w0).chain(&mut w1) {
                *b = byte(&mut rng);
            }
            let acc: [i32; 8] = core::array::from_fn(|_| rng.next_u64() as i32);
            let p = &patch[..PIXELS * taps.next_multiple_of(16)];
            let (a, b) = (&w0[..taps], &w1[..taps]);
            if mve::block(p, a, b, acc) != portable::block(p, a, b, acc) {
                return Err("VMLADAVA block");
            }
            count += 1;
        }
    }
    for len in 0..=100 {
        let w = &w0[..len];
        if mve::sum(w) != portable::sum(w) {
            return Err("VADDVA sum");
        }
        count += 1;
    }
    let src = &patch[..];
    for case in 0..200 {
        let offsets: [u8; 16] = core::array::from_fn(|_| rng.next_u64() as u8);
        let step = rng.range_i64(0, 64) as usize;
        let n = rng.range_i64(0, 8) as usize;
        let (mut a, mut b) = ([0u8; 8 * 64], [0u8; 8 * 64]);
        let lanes = if case % 4 < 2 {
            0xFFFF
        } else {
            rng.next_u64() as u16
        };
        if case % 2 == 0 {
            mve::gather::<64>(src, step, &offsets, lanes, &mut a, n);
            portable::gather::<64>(src, step, &offsets, lanes, &mut b, n);
        } else {
            mve::gather::<16>(src, step, &offsets, lanes, &mut a, n);
            portable::gather::<16>(src, step, &offsets, lanes, &mut b, n);
        }
        if a != b {
            return Err("VLDRB gather");
        }
        if mve::max_offset(&offsets, lanes) != portable::max_offset(&offsets, lanes) {
            return Err("VMAXV.U8 predicated reach");
        }
        let wide: [u16; 16] = core::array::from_fn(|_| rng.range_i64(0, 700) as u16);
        if mve::max_wide_offset(&wide) != portable::max_wide_offset(&wide) {
            return Err("VMAXV.U16 reach");
        }
        let (mut a, mut b) = ([0u8; 8 * 64], [0u8; 8 * 64]);
        mve::gather_wide::<64>(src, step, &wide, &mut a, n);
        portable::gather_wide::<64>(src, step, &wide, &mut b, n);
        if a != b {
            return Err("VLDRB.U16 gather");
        }
        let quads = rng.range_i64(0, 2) as usize;
        let (mut a, mut b) = ([0u8; 2 * 64], [0u8; 2 * 64]);
        mve::gather_interleave(src, step, &offsets, &mut a, quads);
        portable::gather_interleave(src, step, &offsets, &mut b, quads);
        if a != b {
            return Err("VLDRB gather, VST4 interleave");
        }
        count += 3;
    }
    for len in 0..=100 {
        let (mut a, mut b) = ([0x5Au8; 400], [0x5Au8; 400]);
        let (rows, stride) = (1 + len % 3, len + len % 7);
        mve::copy_rows(&w0[..rows * len], len, &mut a, stride, rows);
        portable::copy_rows(&w0[..rows * len], len, &mut b, stride, rows);
        if a != b {
            return Err("tail-predicated copy of rows");
        }
        count += 1;
    }
    let (mut a, mut b) = (mve::Buffer::<128>::new(), portable::Buffer::<128>::new());
    for len in (0..=100).chain([128]) {
        let fill = w0[len];
        a.filled(128, 0).copy_from_slice(&w0[..128]);
        b.filled(128, 0).copy_from_slice(&w0[..128]);
        if a.filled(len, fill) != b.filled(len, fill) || a.filled(128, 0) != b.filled(128, 0) {
            return Err("tail-predicated fill");
        }
        count += 1;
    }
    // Random lines, and (every other case, over every raw value) the two
    // families of `dsp::norm`'s host test whose roundings meet ties.
    for case in 0..400 {
        let mut shift = rng.range_i64(1, 30) as u32;
        let mut slope = if case % 2 == 0 { 3_435_973_837 } else { 0 };
        let mut nsm = [
            rng.range_i64(1, 1 << 16) as i32,
            rng.range_i64(-(1 << 24), 1 << 24) as i32,
            rng.range_i64(1 << 30, (1 << 31) - 1) as i32,
        ];
        let mut beta = rng.next_u64() as i32 >> rng.range_i64(0, 31);
        if case % 4 == 1 {
            (nsm[1], slope) = (0, 3_435_973_837);
            beta = -(2 * rng.range_i64(0, 100) as i32 + 1) * 163_840;
        }
        if case % 4 == 3 {
            shift = rng.range_i64(1, 7) as u32;
            (nsm, beta) = ([1 << (shift + 1), 0, 1 << 30], 1 << 15);
        }
        let line =
            mve::LineWords::from_parts(nsm, shift, beta, slope, rng.range_i64(0, 255) as i32);
        let len = if case % 2 == 1 {
            256
        } else {
            rng.range_i64(0, 256) as usize
        };
        let first = rng.range_i64(-128, 128 - len as i64) as i32;
        let (mut a, mut b) = ([0x5A5Au16; 256], [0x5A5Au16; 256]);
        mve::line_entries(&line, first, &mut a[..len]);
        portable::line_entries(&line, first, &mut b[..len]);
        if a != b {
            return Err("VMULH, VRSHL, VQSHLU normalisation entries");
        }
        count += 1;
    }
    let mut table = [0u16; 256];
    for e in table.iter_mut() {
        *e = rng.next_u64() as u16;
    }
    for len in (0..=100).chain([MOST]) {
        if mve::moments(&w0[..len]) != portable::moments(&w0[..len]) {
            return Err("VMINV, VMAXV moments");
        }
        let (mut a, mut b) = ([0u8; MOST], [0u8; MOST]);
        a[..len].copy_from_slice(&w0[..len]);
        b[..len].copy_from_slice(&w0[..len]);
        let (ca, cb) = (
            mve::lookup(&mut a[..len], &table),
            portable::lookup(&mut b[..len], &table),
        );
        if ca != cb || a != b {
            return Err("VLDRH gather lookup");
        }
        count += 2;
    }
    for fill in [0x80u8, 0x7F, 0] {
        let same = [fill; 37];
        if mve::moments(&same) != portable::moments(&same) {
            return Err("VMINV, VMAXV moments of one value");
        }
        count += 1;
    }
    for case in 0..200 {
        let (channels, width) = (case % 9, 16 + case % 41);
        let plane = 2 * width + case % 5;
        let bias = rng.next_u64() as i32 >> rng.range_i64(0, 16);
        let s = rng.range_i64(33, 62) as i32;
        let m = rng.range_i64(1 << 30, (1 << 31) - 1) as i32;
        let requant = [m, 32 - s, rng.range_i64(-128, 127) as i32];
        let n = 1 + case % 16;
        let first = rng.range_i64(0, 64 - 2 * n as i64) as usize;
        let (mut a, mut b) = ([0x5Au8; 64], [0x5Au8; 64]);
        let w = (plane, width);
        let x = mve::pixel_store(src, w, &w0, channels, bias, &requant, &mut a, (first, n));
        let y = portable::pixel_store(src, w, &w0, channels, bias, &requant, &mut b, (first, n));
        if x != y || a != b {
            return Err("VLDRB.S32, VMLA pixel block and its requantization");
        }
        count += 1;
    }
    for case in 0..200 {
        let (channels, width) = (case % 5, 16 + case % 41);
        let plane = 4 * width + case % 5;
        let bias = rng.next_u64() as i32 >> rng.range_i64(0, 16);
        let s = rng.range_i64(33, 62) as i32;
        let m = rng.range_i64(1 << 30, (1 << 31) - 1) as i32;
        let requant = [m, 32 - s, rng.range_i64(-128, 127) as i32];
        let n = 1 + case % 8;
        let first = rng.range_i64(0, 64 - n as i64) as usize;
        let (mut a, mut b) = ([0x5Au8; 64], [0x5Au8; 64]);
        let w = (plane, width);
        let x = mve::pixel_store_down(src, w, &w0, channels, bias, &requant, &mut a, (first, n));
        let y =
            portable::pixel_store_down(src, w, &w0, channels, bias, &requant, &mut b, (first, n));
        if x != y || a != b {
            return Err("VLDRB.S32 gathers, VMLA stride-2 pixel block and its requantization");
        }
        let mut params = [0i32; 8];
        for j in 0..2 {
            let s = rng.range_i64(33, 62) as i32;
            params[4 * j..][..4].copy_from_slice(&[
                rng.next_u64() as i32 >> rng.range_i64(0, 16),
                rng.range_i64(1 << 30, (1 << 31) - 1) as i32,
                32 - s,
                rng.range_i64(-128, 127) as i32,
            ]);
        }
        let second = rng.range_i64(0, 64 - n as i64) as usize;
        let (mut a, mut b) = ([0x5Au8; 64], [0x5Au8; 64]);
        let at = (first, second, n);
        let x = mve::pixel_store_down2(src, width, &w0, &params, &mut a, at);
        let y = portable::pixel_store_down2(src, width, &w0, &params, &mut b, at);
        if x != y || a != b {
            return Err("stride-2 pixel block of two channels");
        }
        count += 2;
    }
    let mut rows = [0u8; 6 * 256];
    // Wide parameters reach the clipping edges; narrow ones (small biases, shifts that
    // keep the sums in range) make most outputs depend on every weight, so that a wrong
    // weight row or pixel shows. One to three pairs, the last one alone or not.
    for (case, (taps, narrow)) in [4usize, 16, 20, 64, 100, 256]
        .into_iter()
        .flat_map(|t| [(t, false), (t, true)])
        .enumerate()
    {
        for b in patch.iter_mut().chain(&mut rows) {
            *b = byte(&mut rng);
        }
        let (shifts, bias_shift) = if narrow {
            ((36, 44), 18)
        } else {
            ((33, 62), 8)
        };
        let npairs = 1 + case % 3;
        let lone = case % 4 < 2;
        let channels = 2 * npairs - usize::from(lone);
        let mut list = [mve::Pair::default(); 3];
        for (k, pair) in list.iter_mut().enumerate().take(npairs) {
            let mut shift = || rng.range_i64(shifts.0, shifts.1) as i32;
            let s = [shift(), shift()];
            let bias = [
                rng.next_u64() as i32 >> bias_shift,
                rng.next_u64() as i32 >> bias_shift,
            ];
            let m = [
                rng.range_i64(1 << 30, (1 << 31) - 1) as i32,
                rng.range_i64(1 << 30, (1 << 31) - 1) as i32,
            ];
            let two = !(lone && k + 1 == npairs);
            let planes = [64 * k as u32, 64 * k as u32 + 32];
            *pair = mve::Pair::from_parts(bias, m, s, -5, planes, 32, two);
        }
        let pairs = mve::Pairs::from_pairs(&list[..npairs]);
        let offsets: [u32; 4] = core::array::from_fn(|_| rng.range_i64(0, 31) as u32);
        let pixels = mve::Pixels::new(offsets, (taps % 5).min(4));
        let (mut a, mut b) = ([0x5Au8; 192], [0x5Au8; 192]);
        let p = &patch[..PIXELS * taps.next_multiple_of(16)];
        let w = &rows[..channels * taps];
        let x = mve::patch_store(p, w, taps, &pairs, &pixels, &mut a);
        let y = portable::patch_store(p, w, taps, &pairs, &pixels, &mut b);
        if x != y || a != b {
            return Err("patch through the pairs and requantization");
        }
        count += 1;
    }
    let mut out = [0u8; 64];
    let mut expected = [0u8; 64];
    for _ in 0..2000 {
        let acc: [i32; 4] = core::array::from_fn(|_| rng.next_u64() as i32 >> rng.range_i64(0, 24));
        let m = rng.range_i64(1 << 30, (1 << 31) - 1) as i32;
        let s = rng.range_i64(33, 62) as i32;
        let zp = rng.range_i64(-128, 127) as i32;
        let offsets: [u32; 4] = core::array::from_fn(|_| rng.range_i64(0, 63) as u32);
        let n = rng.range_i64(0, 4) as usize;
        let args = (1 << (s - 33), (s - 32) as u32);
        let a = mve::requantize4(acc, m, args.0, args.1, zp, &mut out, &offsets, n);
        let b = portable::requantize4(acc, m, args.0, args.1, zp, &mut expected, &offsets, n);
        if a != b || out != expected {
            return Err("requantization");
        }
        count += 1;
    }
    Ok(count)
}
