//! The Helium backend's register block, its loop over a patch's pairs of
//! channels with their requantization, the pixel block, the byte sum, the
//! gathers, the row copy, the buffer fill, the normalisation's moments,
//! table entries and lookup as inline assembly (Armv8.1-M with MVE;
//! `build.rs` sets `cat_int8_mve_asm` for it), the only `unsafe` code of the
//! backend.
//!
//! Per chunk of 16 taps: four `VLDRB.8` of the patch's pixels and two of the
//! channels' weights (each pointer post-incremented by 16), then eight
//! `VMLADAVA.S8`, which need their sums in even registers: r0, r2, r4, r8,
//! r10, r12, lr and r6. Rust does not let r6 be an operand (LLVM may keep a
//! base pointer there), so the block saves it on the stack, uses it and
//! restores it before it ends; nothing else touches the stack in between.
//! Every operand is in an explicit register (the pointers in r1, r3, r5, the
//! count in r9, the eighth sum in r11), so that none can be given r6.
//! A reduction whose length is not a multiple of 16 finishes its last chunk
//! with predicated weight loads (`VCTP.8`, then `VLDRBT.8`: the lanes past
//! the end are zeroed and not read).
//!
//! Each function computes exactly its portable twin in [`super::portable`]
//! (the `cat-int8/m55` program checks them against their definitions on a
//! Cortex-M55 in QEMU). Those that reach memory at computed offsets check
//! their bounds before the loop, as the block does.

use super::PIXELS;
use core::arch::asm;
use core::mem::MaybeUninit;

/// A whole chunk's loads for [`mac_loop`]: the patch's four vectors into q0
/// to q3 and the two weight rows' into q4 and q5, each pointer stepped on.
macro_rules! chunk_loads {
    () => {
        concat!(
            "vldrb.8 q0, [r1], #16\n",
            "vldrb.8 q1, [r1], #16\n",
            "vldrb.8 q2, [r1], #16\n",
            "vldrb.8 q3, [r1], #16\n",
            "vldrb.8 q4, [r3], #16\n",
            "vldrb.8 q5, [r5], #16\n",
        )
    };
}

/// The tail's loads for [`mac_loop`] (r9 taps, 1 to 15): the weight rows'
/// lanes past the tail predicated off, the patch's four vectors whole.
macro_rules! tail_loads {
    () => {
        concat!(
            "vctp.8 r9\n",
            "vpstt\n",
            "vldrbt.8 q4, [r3]\n",
            "vldrbt.8 q5, [r5]\n",
            "vldrb.8 q0, [r1]\n",
            "vldrb.8 q1, [r1, #16]\n",
            "vldrb.8 q2, [r1, #32]\n",
            "vldrb.8 q3, [r1, #48]\n",
        )
    };
}

/// The register block's loop, shared by [`block`] and [`patch_store`]: r9
/// counts the taps left less 16 (the loop runs while 16 more are left;
/// afterwards r9 + 16 is the tail, done with predicated weight loads); the
/// patch pointer in r1, the weight rows' in r3 and r5, the sums in r0, r2,
/// r4, r8 (first channel) and r10, r12, lr, r6 (second).
macro_rules! mac_loop {
    () => {
        concat!(
            "subs r9, r9, #16\n",
            "blo 2f\n",
            "1:\n",
            chunk_loads!(),
            mac_8!(),
            "subs r9, r9, #16\n",
            "bhs 1b\n",
            "2:\n",
            "adds r9, r9, #16\n",
            "beq 3f\n",
            tail_loads!(),
            mac_8!(),
            "3:\n",
        )
    };
}

/// One channel's requantization in [`patch_store`]: its four sums (`$q`) by
/// the multiplier `$m` and the negated shift `$s` (high word, rounding
/// shift, zero point r12, clamp to int8), stored through the offsets q7 at
/// the plane `$plane` for the first r5 pixels, the clipped lanes counted
/// into q6 (r6 holds 1). Uses q2 to q5.
macro_rules! requant_store {
    ($q:literal, $m:literal, $s:literal, $plane:literal) => {
        concat!(
            "vdup.32 q2, ",
            $m,
            "\n",
            "vmulh.s32 q3, ",
            $q,
            ", q2\n",
            "vmul.i32 q4, ",
            $q,
            ", q2\n",
            // high -= 1 where high < 0 and low == 0.
            "vshr.s32 q5, q3, #31\n",
            "vpt.i32 eq, q4, zr\n",
            "vaddt.i32 q3, q3, q5\n",
            // (high + 2^(s - 33)) >> (s - 32), the zero point.
            "vrshl.s32 q3, ",
            $s,
            "\n",
            "vadd.i32 q3, q3, r12\n",
            // The clamp to int8.
            "vqshl.s32 q4, q3, #24\n",
            "vshr.s32 q4, q4, #24\n",
            "vctp.32 r5\n",
            "vpstt\n",
            "vstrbt.32 q4, [",
            $plane,
            ", q7]\n",
            "vcmpt.i32 ne, q4, q3\n",
            "vpst\n",
            "vaddt.i32 q6, q6, r6\n",
        )
    };
}

/// The eight `VMLADAVA.S8` of a chunk (or with `"vmladav"` the eight
/// `VMLADAV.S8`, which set the sums instead of adding to them): pixels q0
/// to q3 times weights q4 and q5.
macro_rules! mac_8 {
    () => {
        mac_8!("vmladava")
    };
    ($op:literal) => {
        concat!(
            $op,
            ".s8 r0, q0, q4\n",
            $op,
            ".s8 r2, q1, q4\n",
            $op,
            ".s8 r4, q2, q4\n",
            $op,
            ".s8 r8, q3, q4\n",
            $op,
            ".s8 r10, q0, q5\n",
            $op,
            ".s8 r12, q1, q5\n",
            $op,
            ".s8 lr, q2, q5\n",
            $op,
            ".s8 r6, q3, q5\n",
        )
    };
}

/// [`mac_loop`] with the sums starting from zero instead of r0 to r6's
/// values (used by [`patch_store`], which adds the biases afterwards): the
/// first chunk, whole or the predicated tail, by `VMLADAV`. r9 holds the
/// taps (at least 1), as for [`mac_loop`].
macro_rules! mac_loop_from_zero {
    () => {
        concat!(
            "subs r9, r9, #16\n",
            "bhs 7f\n",
            "adds r9, r9, #16\n",
            tail_loads!(),
            mac_8!("vmladav"),
            "b 9f\n",
            "7:\n",
            chunk_loads!(),
            mac_8!("vmladav"),
            mac_loop!(),
            "9:\n",
        )
    };
}

/// [`super::portable::block`] in Helium instructions.
///
/// # Panics
/// As [`super::portable::block`].
#[inline]
pub fn block(p: &[u8], w0: &[u8], w1: &[u8], acc: [i32; 8]) -> [i32; 8] {
    let taps = w0.len();
    assert!(w1.len() == taps && p.len() >= PIXELS * taps.next_multiple_of(16));
    let [mut a0, mut a1, mut a2, mut a3, mut a4, mut a5, mut a6, mut a7] = acc;
    // SAFETY: the loop reads `taps / 16` chunks of 64 patch bytes and of 16
    // bytes of each weight row, the tail `taps % 16` lanes more of each row
    // (predicated: the others are not read) and one more 64-byte patch
    // chunk, all inside the slices (checked above). It writes no memory but
    // its own stack slot for r6 (pushed and popped), and declares every
    // other register it changes (q0 to q5 as s0 to s23).
    unsafe {
        asm!(
            "push {{r6}}",
            "mov r6, r11",
            mac_loop!(),
            "mov r11, r6",
            "pop {{r6}}",
            inout("r11") a7,
            inout("r1") p.as_ptr() => _,
            inout("r3") w0.as_ptr() => _,
            inout("r5") w1.as_ptr() => _,
            inout("r9") taps => _,
            inout("r0") a0,
            inout("r2") a1,
            inout("r4") a2,
            inout("r8") a3,
            inout("r10") a4,
            inout("r12") a5,
            inout("lr") a6,
            out("s0") _, out("s1") _, out("s2") _, out("s3") _,
            out("s4") _, out("s5") _, out("s6") _, out("s7") _,
            out("s8") _, out("s9") _, out("s10") _, out("s11") _,
            out("s12") _, out("s13") _, out("s14") _, out("s15") _,
            out("s16") _, out("s17") _, out("s18") _, out("s19") _,
            out("s20") _, out("s21") _, out("s22") _, out("s23") _,
        );
    }
    [a0, a1, a2, a3, a4, a5, a6, a7]
}

/// [`super::portable::sum`]: `VADDVA.S8` over the chunks, the tail
/// predicated.
#[inline]
pub fn sum(w: &[u8]) -> i32 {
    let mut acc = 0i32;
    // SAFETY: reads the `w.len()` bytes of `w` (the tail's lanes past the
    // end predicated off: not read); writes no memory.
    unsafe {
        asm!(
            "subs {t}, {t}, #16",
            "blo 2f",
            "1:",
            "vldrb.u8 q0, [{w}], #16",
            "vaddva.s8 r0, q0",
            "subs {t}, {t}, #16",
            "bhs 1b",
            "2:",
            "adds {t}, {t}, #16",
            "beq 3f",
            "vctp.8 {t}",
            "vpst",
            "vldrbt.u8 q0, [{w}]",
            "vaddva.s8 r0, q0",
            "3:",
            w = inout(reg) w.as_ptr() => _,
            t = inout(reg) w.len() => _,
            inout("r0") acc,
            out("s0") _, out("s1") _, out("s2") _, out("s3") _,
            options(nostack, readonly),
        );
    }
    acc
}

/// [`super::portable::max_offset`]: one `VMAXV.U8` predicated by `lanes`.
#[inline]
pub fn max_offset(offsets: &[u8; 16], lanes: u16) -> u32 {
    let mut max = 0u32;
    // SAFETY: reads the 16 bytes of `offsets`; writes no memory.
    unsafe {
        asm!(
            "vldrb.u8 q0, [{o}]",
            "vmsr p0, {lanes}",
            "vpst",
            "vmaxvt.u8 {m}, q0",
            o = in(reg) offsets.as_ptr(),
            lanes = in(reg) u32::from(lanes),
            m = inout(reg) max,
            out("s0") _, out("s1") _, out("s2") _, out("s3") _,
            options(nostack, readonly),
        );
    }
    max
}

/// [`super::portable::max_wide_offset`]: two `VMAXV.U16`.
#[inline]
pub fn max_wide_offset(offsets: &[u16; 16]) -> u32 {
    let mut max = 0u32;
    // SAFETY: reads the 32 bytes of `offsets`; writes no memory.
    unsafe {
        asm!(
            "vldrh.u16 q0, [{o}]",
            "vldrh.u16 q1, [{o}, #16]",
            "vmaxv.u16 {m}, q0",
            "vmaxv.u16 {m}, q1",
            o = in(reg) offsets.as_ptr(),
            m = inout(reg) max,
            out("s0") _, out("s1") _, out("s2") _, out("s3") _,
            out("s4") _, out("s5") _, out("s6") _, out("s7") _,
            options(nostack, readonly),
        );
    }
    max
}

/// [`super::portable::gather`]: per step one `VLDRB.U8` gather predicated
/// by `lanes` (`VMSR P0`, `VPST`) and one `VSTRB.8`.
///
/// # Panics
/// If a read of a set lane or a write would fall outside its slice.
#[inline]
pub fn gather<const STEP: usize>(
    src: &[u8],
    step: usize,
    offsets: &[u8; 16],
    lanes: u16,
    dst: &mut [u8],
    count: usize,
) {
    if count == 0 {
        return;
    }
    let reach = max_offset(offsets, lanes) as usize;
    assert!((count - 1) * step + reach < src.len() && (count - 1) * STEP + 16 <= dst.len());
    // SAFETY: step `k` reads `src[k step + offsets[l]]` for the set lanes
    // `l` (the others predicated off: not read) and writes `dst[k STEP ..
    // k STEP + 16]`, inside the slices (checked above).
    unsafe {
        asm!(
            "vldrb.u8 q1, [{o}]",
            "vmsr p0, {lanes}",
            "1:",
            "vpst",
            "vldrbt.u8 q0, [{s}, q1]",
            "vstrb.8 q0, [{d}], #{dstep}",
            "add {s}, {s}, {step}",
            "subs {n}, {n}, #1",
            "bne 1b",
            o = in(reg) offsets.as_ptr(),
            lanes = in(reg) lanes as u32,
            s = inout(reg) src.as_ptr() => _,
            d = inout(reg) dst.as_mut_ptr() => _,
            step = in(reg) step,
            n = inout(reg) count => _,
            dstep = const STEP,
            out("s0") _, out("s1") _, out("s2") _, out("s3") _,
            out("s4") _, out("s5") _, out("s6") _, out("s7") _,
            options(nostack),
        );
    }
}

/// [`super::portable::gather_wide`]: per step two `VLDRB.U16` gathers of
/// eight lanes with halfword offsets and the `VSTRB.16`s of their low bytes.
///
/// # Panics
/// If a read or a write would fall outside its slice.
#[inline]
pub fn gather_wide<const STEP: usize>(
    src: &[u8],
    step: usize,
    offsets: &[u16; 16],
    dst: &mut [u8],
    count: usize,
) {
    if count == 0 {
        return;
    }
    let reach = max_wide_offset(offsets) as usize;
    assert!((count - 1) * step + reach < src.len() && (count - 1) * STEP + 16 <= dst.len());
    // SAFETY: step `k` reads `src[k step + offsets[l]]` and writes `dst[k
    // STEP .. k STEP + 16]`, inside the slices (checked above).
    unsafe {
        asm!(
            "vldrh.u16 q2, [{o}]",
            "vldrh.u16 q3, [{o}, #16]",
            "1:",
            "vldrb.u16 q0, [{s}, q2]",
            "vldrb.u16 q1, [{s}, q3]",
            "vstrb.16 q0, [{d}]",
            "vstrb.16 q1, [{d}, #8]",
            "add {d}, {d}, #{dstep}",
            "add {s}, {s}, {step}",
            "subs {n}, {n}, #1",
            "bne 1b",
            o = in(reg) offsets.as_ptr(),
            s = inout(reg) src.as_ptr() => _,
            d = inout(reg) dst.as_mut_ptr() => _,
            step = in(reg) step,
            n = inout(reg) count => _,
            dstep = const STEP,
            out("s0") _, out("s1") _, out("s2") _, out("s3") _,
            out("s4") _, out("s5") _, out("s6") _, out("s7") _,
            out("s8") _, out("s9") _, out("s10") _, out("s11") _,
            out("s12") _, out("s13") _, out("s14") _, out("s15") _,
            options(nostack),
        );
    }
}

/// One accumulator's requantization and store in [`pixel_store`]: the
/// product's high word with `q5` (less one where the product is negative
/// with a zero low word), the rounding shift by r4 (`VRSHL`), the zero
/// point r5, the clamp (`VQSHL`, `VSHR`), four offsets `$step` bytes apart
/// from r2 (`VIDUP`, which steps r2 on by four of them), the scatter of the lanes below r12
/// into r1 and the clipped ones counted into lr.
macro_rules! requantize_store {
    ($q:literal, $step:literal) => {
        concat!(
            "vmulh.s32 q6, ",
            $q,
            ", q5\n",
            "vmul.i32 q7, ",
            $q,
            ", q5\n",
            "vshr.s32 q4, q6, #31\n",
            "vpt.i32 eq, q7, zr\n",
            "vaddt.i32 q6, q6, q4\n",
            "vrshl.s32 q6, r4\n",
            "vadd.i32 q6, q6, r5\n",
            "vqshl.s32 q7, q6, #24\n",
            "vshr.s32 q7, q7, #24\n",
            "vidup.u32 q4, r2, #",
            $step,
            "\n",
            "vctp.32 r12\n",
            "vpstt\n",
            "vstrbt.32 q7, [r1, q4]\n",
            "vcmpt.i32 ne, q7, q6\n",
            "vmov.i32 q4, #1\n",
            "vpst\n",
            "vaddvat.u32 lr, q4\n",
        )
    };
}

/// [`super::portable::pixel_store`]: per channel and tap one `LDRSB` of
/// the weight and four `VLDRB.S32` of four pixels' bytes each, multiplied
/// by it into the four accumulators (`VMLA.I32` by a scalar); then each
/// accumulator's requantization ([`patch_store`]'s steps), its pixels'
/// offsets by `VIDUP` and a `VSTRB.32` scatter of the first `n` (`VCTP.32`),
/// the clipped lanes counted by a predicated `VADDVA`.
///
/// # Panics
/// As [`super::portable::pixel_store`].
#[inline]
#[allow(clippy::too_many_arguments)]
pub fn pixel_store(
    band: &[u8],
    (plane, width): (usize, usize),
    weights: &[u8],
    channels: usize,
    bias: i32,
    requant: &[i32; 3],
    output: &mut [u8],
    (first, n): (usize, usize),
) -> u32 {
    assert!((1..=16).contains(&n) && (-30..=-1).contains(&requant[1]));
    assert!(first + 2 * (n - 1) < output.len());
    let acc = [bias; 16];
    if channels > 0 {
        assert!(weights.len() >= 4 * channels);
        assert!((channels - 1) * plane + width + 17 <= band.len());
    }
    let clipped: u32;
    // SAFETY: channel `c` reads `band[c plane + at ..][..16]` for `at` in
    // `0, 1, width, width + 1` and `weights[4 c .. 4 c + 4]`, inside the
    // slices (checked above; none for no channels), reads the 64 bytes of
    // `acc` and the 12 of `requant`, and writes `output[first + 2 i]` for
    // the pixels `i < n` only (`VCTP.32`), inside `output` (checked above).
    unsafe {
        asm!(
            "vldrw.u32 q0, [r3]",
            "vldrw.u32 q1, [r3, #16]",
            "vldrw.u32 q2, [r3, #32]",
            "vldrw.u32 q3, [r3, #48]",
            "mov r3, r9",
            "cmp r4, #0",
            "beq.w 8f",
            "1:",
            "add r1, r0, r8",
            "ldrsb r2, [r3], #1",
            "vldrb.s32 q4, [r0]",
            "vmla.i32 q0, q4, r2",
            "vldrb.s32 q4, [r0, #4]",
            "vmla.i32 q1, q4, r2",
            "vldrb.s32 q4, [r0, #8]",
            "vmla.i32 q2, q4, r2",
            "vldrb.s32 q4, [r0, #12]",
            "vmla.i32 q3, q4, r2",
            "ldrsb r2, [r3], #1",
            "vldrb.s32 q4, [r0, #1]",
            "vmla.i32 q0, q4, r2",
            "vldrb.s32 q4, [r0, #5]",
            "vmla.i32 q1, q4, r2",
            "vldrb.s32 q4, [r0, #9]",
            "vmla.i32 q2, q4, r2",
            "vldrb.s32 q4, [r0, #13]",
            "vmla.i32 q3, q4, r2",
            "ldrsb r2, [r3], #1",
            "vldrb.s32 q4, [r1]",
            "vmla.i32 q0, q4, r2",
            "vldrb.s32 q4, [r1, #4]",
            "vmla.i32 q1, q4, r2",
            "vldrb.s32 q4, [r1, #8]",
            "vmla.i32 q2, q4, r2",
            "vldrb.s32 q4, [r1, #12]",
            "vmla.i32 q3, q4, r2",
            "ldrsb r2, [r3], #1",
            "vldrb.s32 q4, [r1, #1]",
            "vmla.i32 q0, q4, r2",
            "vldrb.s32 q4, [r1, #5]",
            "vmla.i32 q1, q4, r2",
            "vldrb.s32 q4, [r1, #9]",
            "vmla.i32 q2, q4, r2",
            "vldrb.s32 q4, [r1, #13]",
            "vmla.i32 q3, q4, r2",
            "add r0, r0, r5",
            "subs r4, r4, #1",
            "bne 1b",
            "8:",
            // The requantization: q5 the multiplier, r4 the negated
            // shift, r5 the zero point; the pixels' offsets from r2 (the
            // first from lr), the pixels left in r12, the clipped count in
            // lr.
            "ldr r1, [r11]",
            "vdup.32 q5, r1",
            "ldrd r4, r5, [r11, #4]",
            "mov r2, lr",
            "mov r1, r10",
            "mov lr, #0",
            requantize_store!("q0", "2"),
            "subs r12, r12, #4",
            "ble 9f",
            requantize_store!("q1", "2"),
            "subs r12, r12, #4",
            "ble 9f",
            requantize_store!("q2", "2"),
            "subs r12, r12, #4",
            "ble 9f",
            requantize_store!("q3", "2"),
            "9:",
            inout("r0") band.as_ptr() => _,
            inout("r3") acc.as_ptr() => _,
            inout("r9") weights.as_ptr() => _,
            inout("r4") channels => _,
            inout("r5") plane => _,
            in("r8") width,
            in("r10") output.as_mut_ptr(),
            inout("r11") requant.as_ptr() => _,
            inout("lr") first => clipped,
            inout("r12") n => _,
            out("r1") _,
            out("r2") _,
            out("s0") _, out("s1") _, out("s2") _, out("s3") _,
            out("s4") _, out("s5") _, out("s6") _, out("s7") _,
            out("s8") _, out("s9") _, out("s10") _, out("s11") _,
            out("s12") _, out("s13") _, out("s14") _, out("s15") _,
            out("s16") _, out("s17") _, out("s18") _, out("s19") _,
            out("s20") _, out("s21") _, out("s22") _, out("s23") _,
            out("s24") _, out("s25") _, out("s26") _, out("s27") _,
            out("s28") _, out("s29") _, out("s30") _, out("s31") _,
            options(nostack),
        );
    }
    clipped
}

/// One tap of [`pixel_store_down`]: the weight (`LDRSB`, stepping r3), the
/// eight pixels' input bytes from r1 by two `VLDRB.S32` gathers (offsets
/// q4 and q5), multiplied by it into q0 and q1.
macro_rules! down_tap {
    () => {
        concat!(
            "ldrsb r2, [r3], #1\n",
            "vldrb.s32 q6, [r1, q4]\n",
            "vmla.i32 q0, q6, r2\n",
            "vldrb.s32 q6, [r1, q5]\n",
            "vmla.i32 q1, q6, r2\n",
        )
    };
}

/// One kernel row of [`pixel_store_down`] from r1: its four taps a byte
/// apart.
macro_rules! down_row {
    () => {
        concat!(
            down_tap!(),
            "adds r1, r1, #1\n",
            down_tap!(),
            "adds r1, r1, #1\n",
            down_tap!(),
            "adds r1, r1, #1\n",
            down_tap!(),
        )
    };
}

/// [`super::portable::pixel_store_down`]: per channel and tap one `LDRSB`
/// of the weight and two `VLDRB.S32` gathers of four pixels' bytes each
/// (offsets two bytes apart), multiplied by it into the two accumulators
/// (`VMLA.I32` by a scalar); then [`pixel_store`]'s requantization and
/// store, the pixels one byte apart.
///
/// # Panics
/// As [`super::portable::pixel_store_down`].
#[inline]
#[allow(clippy::too_many_arguments)]
pub fn pixel_store_down(
    band: &[u8],
    (plane, width): (usize, usize),
    weights: &[u8],
    channels: usize,
    bias: i32,
    requant: &[i32; 3],
    output: &mut [u8],
    (first, n): (usize, usize),
) -> u32 {
    assert!((1..=8).contains(&n) && (-30..=-1).contains(&requant[1]));
    assert!(first + n <= output.len());
    if channels > 0 {
        assert!(weights.len() >= 16 * channels);
        assert!((channels - 1) * plane + 3 * width + 18 <= band.len());
    }
    let init = [bias, bias, bias, bias, 0, 2, 4, 6];
    let clipped: u32;
    // SAFETY: channel `c` reads `band[c plane + ky width + kx + 2 i]` for
    // `ky, kx < 4`, `i < 8` and `weights[16 c .. 16 c + 16]`, inside the
    // slices (checked above; none for no channels), reads the 32 bytes of
    // `init` and the 12 of `requant`, and writes `output[first + i]` for the
    // pixels `i < n` only (`VCTP.32`), inside `output` (checked above).
    unsafe {
        asm!(
            "vldrw.u32 q0, [r3]",
            "vmov q1, q0",
            "vldrw.u32 q4, [r3, #16]",
            "vmov.i32 q5, #8",
            "vadd.i32 q5, q4, q5",
            "mov r3, r9",
            "add r9, r8, r8, lsl #1",
            "cmp r4, #0",
            "beq.w 8f",
            "1:",
            "mov r1, r0",
            down_row!(),
            "add r1, r0, r8",
            down_row!(),
            "add r1, r0, r8, lsl #1",
            down_row!(),
            "add r1, r0, r9",
            down_row!(),
            "add r0, r0, r5",
            "subs r4, r4, #1",
            "bne.w 1b",
            "8:",
            "ldr r1, [r11]",
            "vdup.32 q5, r1",
            "ldrd r4, r5, [r11, #4]",
            "mov r2, lr",
            "mov r1, r10",
            "mov lr, #0",
            requantize_store!("q0", "1"),
            "subs r12, r12, #4",
            "ble 9f",
            requantize_store!("q1", "1"),
            "9:",
            inout("r0") band.as_ptr() => _,
            inout("r3") init.as_ptr() => _,
            inout("r9") weights.as_ptr() => _,
            inout("r4") channels => _,
            inout("r5") plane => _,
            in("r8") width,
            in("r10") output.as_mut_ptr(),
            inout("r11") requant.as_ptr() => _,
            inout("lr") first => clipped,
            inout("r12") n => _,
            out("r1") _,
            out("r2") _,
            out("s0") _, out("s1") _, out("s2") _, out("s3") _,
            out("s4") _, out("s5") _, out("s6") _, out("s7") _,
            out("s8") _, out("s9") _, out("s10") _, out("s11") _,
            out("s12") _, out("s13") _, out("s14") _, out("s15") _,
            out("s16") _, out("s17") _, out("s18") _, out("s19") _,
            out("s20") _, out("s21") _, out("s22") _, out("s23") _,
            out("s24") _, out("s25") _, out("s26") _, out("s27") _,
            out("s28") _, out("s29") _, out("s30") _, out("s31") _,
            options(nostack),
        );
    }
    clipped
}

/// One tap of [`pixel_store_down2`]: both channels' weights (`LDRSB`, the
/// second 16 bytes on; stepping r3), the eight pixels' input bytes from r1
/// by two `VLDRB.S32` gathers (offsets q4 and q5), multiplied into q0, q1
/// (first channel) and q2, q3 (second).
macro_rules! down_tap2 {
    () => {
        concat!(
            "ldrsb r2, [r3], #1\n",
            "ldrsb r4, [r3, #15]\n",
            "vldrb.s32 q6, [r1, q4]\n",
            "vmla.i32 q0, q6, r2\n",
            "vmla.i32 q2, q6, r4\n",
            "vldrb.s32 q6, [r1, q5]\n",
            "vmla.i32 q1, q6, r2\n",
            "vmla.i32 q3, q6, r4\n",
        )
    };
}

/// One kernel row of [`pixel_store_down2`] from r1: its four taps a byte
/// apart.
macro_rules! down_row2 {
    () => {
        concat!(
            down_tap2!(),
            "adds r1, r1, #1\n",
            down_tap2!(),
            "adds r1, r1, #1\n",
            down_tap2!(),
            "adds r1, r1, #1\n",
            down_tap2!(),
        )
    };
}

/// [`super::portable::pixel_store_down2`]: [`pixel_store_down`] of one
/// input channel for two output channels at once, each gather feeding both
/// (`VMLA.I32` by either weight).
///
/// # Panics
/// As [`super::portable::pixel_store_down2`].
#[inline]
pub fn pixel_store_down2(
    band: &[u8],
    width: usize,
    weights: &[u8],
    params: &[i32; 8],
    output: &mut [u8],
    (first, second, n): (usize, usize, usize),
) -> u32 {
    assert!((1..=8).contains(&n) && (-30..=-1).contains(&params[2]));
    assert!((-30..=-1).contains(&params[6]));
    assert!(first + n <= output.len() && second + n <= output.len());
    assert!(weights.len() >= 32 && 3 * width + 18 <= band.len());
    let clipped: u32;
    // SAFETY: reads `band[ky width + kx + 2 i]` for `ky, kx < 4`, `i < 8`,
    // the first 32 bytes of `weights` and the 32 of `params`, inside the
    // slices (checked above), and writes `output[first + i]` and
    // `output[second + i]` for the pixels `i < n` only (`VCTP.32`), inside
    // `output` (checked above).
    unsafe {
        asm!(
            "ldr r1, [r11]",
            "vdup.32 q0, r1",
            "vmov q1, q0",
            "ldr r1, [r11, #16]",
            "vdup.32 q2, r1",
            "vmov q3, q2",
            "mov r2, #0",
            "vidup.u32 q4, r2, #2",
            "vidup.u32 q5, r2, #2",
            "mov r3, r4",
            "mov r1, r0",
            down_row2!(),
            "add r1, r0, r8",
            down_row2!(),
            "add r1, r0, r8, lsl #1",
            down_row2!(),
            "add r1, r0, r8, lsl #1",
            "add r1, r1, r8",
            down_row2!(),
            // The first channel's requantization and store, then the
            // second's (its pixels' offsets from r9, their count kept in
            // r8).
            "mov r8, r12",
            "ldr r1, [r11, #4]",
            "vdup.32 q5, r1",
            "ldrd r4, r5, [r11, #8]",
            "mov r2, lr",
            "mov r1, r10",
            "mov lr, #0",
            requantize_store!("q0", "1"),
            "subs r12, r12, #4",
            "ble 5f",
            requantize_store!("q1", "1"),
            "5:",
            "ldr r1, [r11, #20]",
            "vdup.32 q5, r1",
            "ldrd r4, r5, [r11, #24]",
            "mov r2, r9",
            "mov r12, r8",
            "mov r1, r10",
            requantize_store!("q2", "1"),
            "subs r12, r12, #4",
            "ble 9f",
            requantize_store!("q3", "1"),
            "9:",
            inout("r0") band.as_ptr() => _,
            inout("r4") weights.as_ptr() => _,
            inout("r8") width => _,
            in("r10") output.as_mut_ptr(),
            in("r11") params.as_ptr(),
            inout("lr") first => clipped,
            inout("r9") second => _,
            inout("r12") n => _,
            out("r1") _,
            out("r2") _,
            out("r3") _,
            out("r5") _,
            out("s0") _, out("s1") _, out("s2") _, out("s3") _,
            out("s4") _, out("s5") _, out("s6") _, out("s7") _,
            out("s8") _, out("s9") _, out("s10") _, out("s11") _,
            out("s12") _, out("s13") _, out("s14") _, out("s15") _,
            out("s16") _, out("s17") _, out("s18") _, out("s19") _,
            out("s20") _, out("s21") _, out("s22") _, out("s23") _,
            out("s24") _, out("s25") _, out("s26") _, out("s27") _,
            out("s28") _, out("s29") _, out("s30") _, out("s31") _,
            options(nostack),
        );
    }
    clipped
}

/// [`super::portable::gather_interleave`]: per quad four `VLDRB.U8`
/// gathers and the `VST40.32` to `VST43.32` that interleave them.
///
/// # Panics
/// If a read or a write would fall outside its slice.
#[inline]
pub fn gather_interleave(
    src: &[u8],
    plane: usize,
    offsets: &[u8; 16],
    dst: &mut [u8],
    quads: usize,
) {
    if quads == 0 {
        return;
    }
    let reach = max_offset(offsets, 0xFFFF) as usize;
    assert!((4 * quads - 1) * plane + reach < src.len() && 64 * quads <= dst.len());
    // SAFETY: quad `q` reads `src[(4 q + j) plane + offsets[l]]` and writes
    // `dst[64 q .. 64 q + 64]`, inside the slices (checked above).
    unsafe {
        asm!(
            "vldrb.u8 q4, [{o}]",
            "1:",
            "vldrb.u8 q0, [{s}, q4]",
            "add {s}, {s}, {plane}",
            "vldrb.u8 q1, [{s}, q4]",
            "add {s}, {s}, {plane}",
            "vldrb.u8 q2, [{s}, q4]",
            "add {s}, {s}, {plane}",
            "vldrb.u8 q3, [{s}, q4]",
            "add {s}, {s}, {plane}",
            "vst40.32 {{q0, q1, q2, q3}}, [{d}]",
            "vst41.32 {{q0, q1, q2, q3}}, [{d}]",
            "vst42.32 {{q0, q1, q2, q3}}, [{d}]",
            "vst43.32 {{q0, q1, q2, q3}}, [{d}]!",
            "subs {n}, {n}, #1",
            "bne 1b",
            o = in(reg) offsets.as_ptr(),
            s = inout(reg) src.as_ptr() => _,
            d = inout(reg) dst.as_mut_ptr() => _,
            plane = in(reg) plane,
            n = inout(reg) quads => _,
            out("s0") _, out("s1") _, out("s2") _, out("s3") _,
            out("s4") _, out("s5") _, out("s6") _, out("s7") _,
            out("s8") _, out("s9") _, out("s10") _, out("s11") _,
            out("s12") _, out("s13") _, out("s14") _, out("s15") _,
            out("s16") _, out("s17") _, out("s18") _, out("s19") _,
            options(nostack),
        );
    }
}

/// [`super::portable::requantize4`] in Helium instructions: `VMULH` and
/// `VMUL` (the product's high and low words; the high word less one where
/// the product is negative with a zero low word), the rounding add and
/// arithmetic shift by register, the zero point, the clamp, a `VSTRB.32`
/// scatter of the first `n` lanes (`VCTP.32`), and the clipped lanes
/// counted by `VADDV` over a 0/1 select.
///
/// # Panics
/// As [`super::portable::requantize4`].
#[inline]
#[allow(clippy::too_many_arguments)]
pub fn requantize4(
    acc: [i32; 4],
    m: i32,
    round: i32,
    shift: u32,
    zp: i32,
    out: &mut [u8],
    offsets: &[u32; 4],
    n: usize,
) -> u32 {
    assert!(n <= 4 && offsets.iter().take(n).all(|&o| (o as usize) < out.len()));
    let [a0, a1, a2, a3] = acc;
    let clipped: u32;
    // SAFETY: the scatter store writes `out[offsets[i]]` for the lanes
    // `i < n` only (predicated by `VCTP.32 n`), inside `out` (checked
    // above); the rest is register arithmetic and one load of `offsets`.
    unsafe {
        asm!(
            "vmov q0[2], q0[0], {a0}, {a2}",
            "vmov q0[3], q0[1], {a1}, {a3}",
            "vdup.32 q1, {m}",
            "vmulh.s32 q2, q0, q1",
            "vmul.i32 q3, q0, q1",
            // high -= 1 where high < 0 and low == 0.
            "vshr.s32 q4, q2, #31",
            "vmov.i32 q5, #0",
            "vcmp.i32 eq, q3, zr",
            "vpsel q4, q4, q5",
            "vadd.i32 q2, q2, q4",
            "vadd.i32 q2, q2, {round}",
            "vshl.s32 q2, {neg}",
            "vadd.i32 q2, q2, {zp}",
            "vmov.i32 q3, #0x7f",
            "vmin.s32 q3, q2, q3",
            "vmvn.i32 q4, #0x7f",
            "vmax.s32 q3, q3, q4",
            "vldrw.u32 q6, [{offs}]",
            "vctp.32 {n}",
            "vpst",
            "vstrbt.32 q3, [{out}, q6]",
            "vctp.32 {n}",
            "vpst",
            "vcmpt.i32 ne, q3, q2",
            "vmov.i32 q4, #1",
            "vpsel q4, q4, q5",
            "vaddv.u32 r0, q4",
            a0 = in(reg) a0,
            a1 = in(reg) a1,
            a2 = in(reg) a2,
            a3 = in(reg) a3,
            m = in(reg) m,
            round = in(reg) round,
            neg = in(reg) -(shift as i32),
            zp = in(reg) zp,
            offs = in(reg) offsets.as_ptr(),
            out = in(reg) out.as_mut_ptr(),
            n = in(reg) n,
            lateout("r0") clipped,
            out("s0") _, out("s1") _, out("s2") _, out("s3") _,
            out("s4") _, out("s5") _, out("s6") _, out("s7") _,
            out("s8") _, out("s9") _, out("s10") _, out("s11") _,
            out("s12") _, out("s13") _, out("s14") _, out("s15") _,
            out("s16") _, out("s17") _, out("s18") _, out("s19") _,
            out("s20") _, out("s21") _, out("s22") _, out("s23") _,
            out("s24") _, out("s25") _, out("s26") _, out("s27") _,
            options(nostack),
        );
    }
    clipped
}

/// [`super::portable::copy_rows`]: per row a low-overhead tail-predicated
/// loop (`WLSTP.8`, `LETP`) of 16-byte loads and stores.
///
/// # Panics
/// If a row would fall outside its slice.
#[inline]
pub fn copy_rows(src: &[u8], width: usize, dst: &mut [u8], stride: usize, rows: usize) {
    if rows == 0 {
        return;
    }
    assert!(rows * width <= src.len() && (rows - 1) * stride + width <= dst.len());
    // SAFETY: row `r` reads `src[r width ..][..width]` and writes `dst[r
    // stride ..][..width]` (the last iteration's lanes past the row
    // predicated off: not accessed), inside the slices (checked above).
    unsafe {
        asm!(
            "1:",
            "mov {s}, {sr}",
            "mov {d}, {dr}",
            "wlstp.8 lr, {w}, 3f",
            "2:",
            "vldrb.u8 q0, [{s}], #16",
            "vstrb.8 q0, [{d}], #16",
            "letp lr, 2b",
            "3:",
            "add {sr}, {sr}, {w}",
            "add {dr}, {dr}, {stride}",
            "subs {n}, {n}, #1",
            "bne 1b",
            sr = inout(reg) src.as_ptr() => _,
            dr = inout(reg) dst.as_mut_ptr() => _,
            s = out(reg) _,
            d = out(reg) _,
            w = in(reg) width,
            stride = in(reg) stride,
            n = inout(reg) rows => _,
            out("lr") _,
            out("s0") _, out("s1") _, out("s2") _, out("s3") _,
            options(nostack),
        );
    }
}

/// What [`patch_store`]'s loop over the pairs reads and advances (the
/// assembly reads the fields at their `repr(C)` offsets).
#[repr(C)]
struct Job {
    /// The patch (offset 0).
    patch: *const u8,
    /// The next pair's first weight row (4).
    weights: *const u8,
    /// Taps of a row (8).
    taps: usize,
    /// The next pair (12).
    pair: *const super::Pair,
    /// Pairs left (16).
    left: usize,
    /// Pixels stored (20).
    n: u32,
    /// The output (24).
    output: *mut u8,
}

/// [`super::portable::patch_store`] in one block of Helium instructions:
/// per pair [`block`]'s loop from zero (its first chunk by `VMLADAV`), the
/// eight sums moved into two vectors and the pair's biases added, then for each of its channels [`requantize4`]'s steps
/// with fewer instructions (the rounding add and the shift by one `VRSHL`,
/// the clamp by a saturating `VQSHL` by 24 and an arithmetic shift back,
/// the clipped lanes counted in a vector) and the scatter store into the
/// channel's plane.
///
/// Every operand is in an explicit register (r6 must not be one, see the
/// module documentation); r11 holds the `Job`, which the loop advances
/// in memory while the register block needs every other register.
///
/// # Panics
/// As [`super::portable::patch_store`].
#[inline]
pub fn patch_store(
    p: &[u8],
    weights: &[u8],
    taps: usize,
    pairs: &super::Pairs,
    pixels: &super::Pixels,
    output: &mut [u8],
) -> u32 {
    assert!(p.len() >= PIXELS * taps.next_multiple_of(16));
    assert!(weights.len() >= pairs.channels * taps);
    assert!(pairs.end <= output.len() && pixels.reach <= pairs.plane_len);
    let list = pairs.pairs();
    if list.is_empty() {
        return 0;
    }
    let mut job = Job {
        patch: p.as_ptr(),
        weights: weights.as_ptr(),
        taps,
        pair: list.as_ptr(),
        left: list.len(),
        n: pixels.n,
        output: output.as_mut_ptr(),
    };
    let clipped: u32;
    // SAFETY: pair `k` reads what `block` reads of the patch (checked
    // above) and weight rows `2 k` and `2 k + two` (`two` is 0 or 1, 1 for
    // every pair but the last: `Pairs`), inside `weights` (which holds
    // `channels` rows of `taps`: checked above). The stores write
    // `output[plane_j + offsets[i]]` for the pair's channels and the pixels
    // `i < n` only (`VCTP.32`), inside `output` (checked above: every plane
    // ends by `end` and every offset is below `reach <= plane_len`). It
    // writes `job` (its own local) and saves r6 on the stack and restores
    // it; every other register it changes is declared.
    unsafe {
        asm!(
            "push {{r6}}",
            "mov r11, r0",
            "vldrw.u32 q7, [r1]",
            "vmov.i32 q6, #0",
            "4:",
            // The patch, the weights, the taps and the pair.
            "ldm r11, {{r1, r3, r9, r10}}",
            // The second row: `two` rows on; the next pair's: two on.
            "ldr r0, [r10, #44]",
            "mla r5, r0, r9, r3",
            "add r0, r3, r9, lsl #1",
            "str r0, [r11, #4]",
            mac_loop_from_zero!(),
            // The sums as vectors: q0 the first channel's, q1 the second's,
            // and the pair's biases added.
            "vmov q0[2], q0[0], r0, r4",
            "vmov q0[3], q0[1], r2, r8",
            "vmov q1[2], q1[0], r10, lr",
            "vmov q1[3], q1[1], r12, r6",
            "ldr r10, [r11, #12]",
            "ldrd r0, r1, [r10]",
            "vadd.i32 q0, q0, r0",
            "vadd.i32 q1, q1, r1",
            // The pair's multipliers (r0, r1), shifts (r3, r4), zero point
            // (r12) and planes (r8, r9, the output added); the pixels (r5).
            "ldrd r5, r2, [r11, #20]",
            "ldrd r0, r1, [r10, #8]",
            "ldrd r3, r4, [r10, #24]",
            "ldrd r8, r9, [r10, #36]",
            "ldr r12, [r10, #32]",
            "add r8, r8, r2",
            "add r9, r9, r2",
            "movs r6, #1",
            requant_store!("q0", "r0", "r3", "r8"),
            // Channel 1 if the pair stores two.
            "ldr r0, [r10, #44]",
            "cbz r0, 6f",
            requant_store!("q1", "r1", "r4", "r9"),
            "6:",
            // The next pair, one fewer left.
            "ldrd r0, r1, [r11, #12]",
            "adds r0, r0, #{size}",
            "subs r1, r1, #1",
            "strd r0, r1, [r11, #12]",
            "bne 4b",
            "vaddv.u32 r0, q6",
            "pop {{r6}}",
            size = const core::mem::size_of::<super::Pair>(),
            inout("r0") &mut job as *mut Job => clipped,
            inout("r1") pixels as *const super::Pixels => _,
            out("r2") _,
            out("r3") _,
            out("r4") _,
            out("r5") _,
            out("r8") _,
            out("r9") _,
            out("r10") _,
            out("r11") _,
            out("r12") _,
            out("lr") _,
            out("s0") _, out("s1") _, out("s2") _, out("s3") _,
            out("s4") _, out("s5") _, out("s6") _, out("s7") _,
            out("s8") _, out("s9") _, out("s10") _, out("s11") _,
            out("s12") _, out("s13") _, out("s14") _, out("s15") _,
            out("s16") _, out("s17") _, out("s18") _, out("s19") _,
            out("s20") _, out("s21") _, out("s22") _, out("s23") _,
            out("s24") _, out("s25") _, out("s26") _, out("s27") _,
            out("s28") _, out("s29") _, out("s30") _, out("s31") _,
        );
    }
    clipped
}

/// [`super::portable::line_entries`]: a low-overhead tail-predicated loop
/// (`WLSTP.32`, `LETP`) over four raw values at a time (`VIDUP`): the
/// product's high word (`VMULH`, `VMUL`, the high word one less where the
/// product is negative with a zero low word), the rounding shift (`VRSHL`),
/// `beta` added saturating (`VQADD`), the negative values' slope (`VMULH.U32`
/// of the magnitude, a rounding shift by 2, negated, `VPSEL`), the rounding
/// shift by 16 ties away from zero (`VQADD` of the sign, `VRSHR`), the
/// offset, the clip flag (`VCMP.U32 HI`), the clamp to a byte (`VQSHLU`,
/// `VSHR`), its top bit flipped and the entries stored (`VSTRH.32`).
#[inline]
pub fn line_entries(line: &super::LineWords, first: i32, dst: &mut [u16]) {
    // SAFETY: writes the `dst.len()` halfwords of `dst` (the last
    // iteration's lanes past them predicated off: not written) and reads the
    // 28 bytes of `line`; saves nothing on the stack and declares every
    // register it changes.
    unsafe {
        asm!(
            "ldr r3, [r11, #8]",
            "vdup.32 q7, r3",
            "ldr r3, [r11, #20]",
            "vdup.32 q5, r3",
            "ldrd r9, r2, [r11]",
            "ldrd r3, r4, [r11, #12]",
            "ldr r5, [r11, #24]",
            "mov.w r8, #255",
            "vmov.i32 q6, #0x80",
            "wlstp.32 lr, r10, 2f",
            "1:",
            "vidup.u32 q0, r0, #1",
            "vmul.i32 q1, q0, r9",
            "vsub.i32 q1, q1, r2",
            "vmulh.s32 q2, q1, q7",
            "vmul.i32 q3, q1, q7",
            "vshr.s32 q4, q2, #31",
            "vpt.i32 eq, q3, zr",
            "vaddt.i32 q2, q2, q4",
            "vrshl.s32 q2, r3",
            "vqadd.s32 q2, q2, r4",
            "vabs.s32 q3, q2",
            "vmulh.u32 q3, q3, q5",
            "vrshr.u32 q3, q3, #2",
            "vneg.s32 q3, q3",
            "vcmp.s32 lt, q2, zr",
            "vpsel q2, q3, q2",
            "vshr.s32 q3, q2, #31",
            "vqadd.s32 q2, q2, q3",
            "vrshr.s32 q2, q2, #16",
            "vadd.i32 q2, q2, r5",
            "vcmp.u32 hi, q2, r8",
            "vqshlu.s32 q2, q2, #24",
            "vshr.u32 q2, q2, #24",
            "veor q2, q2, q6",
            "vpst",
            "vorrt.i32 q2, #0x100",
            "vstrh.32 q2, [r1], #8",
            "letp lr, 1b",
            "2:",
            in("r11") line as *const super::LineWords,
            inout("r0") first => _,
            inout("r1") dst.as_mut_ptr() => _,
            in("r10") dst.len(),
            out("r9") _, out("r2") _, out("r3") _, out("r4") _, out("r5") _,
            out("r8") _, out("lr") _,
            out("s0") _, out("s1") _, out("s2") _, out("s3") _,
            out("s4") _, out("s5") _, out("s6") _, out("s7") _,
            out("s8") _, out("s9") _, out("s10") _, out("s11") _,
            out("s12") _, out("s13") _, out("s14") _, out("s15") _,
            out("s16") _, out("s17") _, out("s18") _, out("s19") _,
            out("s20") _, out("s21") _, out("s22") _, out("s23") _,
            out("s24") _, out("s25") _, out("s26") _, out("s27") _,
            out("s28") _, out("s29") _, out("s30") _, out("s31") _,
            options(nostack),
        );
    }
}

/// [`super::portable::moments`]: a low-overhead tail-predicated loop
/// (`WLSTP.8`, `LETP`) of `VLDRB.S8`, `VADDVA.S8`, `VMLADAVA.S8`, `VMINV.S8`
/// and `VMAXV.S8` (the lanes past the end predicated off: not read, not
/// counted).
///
/// # Panics
/// If there are more than `2^16` values.
#[inline]
pub fn moments(values: &[u8]) -> [i32; 4] {
    assert!(values.len() <= 1 << 16);
    let (mut sum, mut squares, mut lo, mut hi) = (0i32, 0i32, 127i32, -128i32);
    // SAFETY: reads the `values.len()` bytes of `values`; writes no memory.
    unsafe {
        asm!(
            "wlstp.8 lr, {n}, 2f",
            "1:",
            "vldrb.s8 q0, [{s}], #16",
            "vaddva.s8 r0, q0",
            "vmladava.s8 r2, q0, q0",
            "vminv.s8 {lo}, q0",
            "vmaxv.s8 {hi}, q0",
            "letp lr, 1b",
            "2:",
            s = inout(reg) values.as_ptr() => _,
            n = in(reg) values.len(),
            lo = inout(reg) lo,
            hi = inout(reg) hi,
            inout("r0") sum,
            inout("r2") squares,
            out("lr") _,
            out("s0") _, out("s1") _, out("s2") _, out("s3") _,
            options(nostack, readonly),
        );
    }
    // The bounds are the low bytes, as int8.
    [sum, squares, lo as i8 as i32, hi as i8 as i32]
}

/// [`super::portable::lookup`]: a low-overhead tail-predicated loop
/// (`WLSTP.16`, `LETP`) of eight bytes widened (`VLDRB.U16`), their entries
/// gathered (`VLDRH.U16` with offsets scaled by 2), bits 8 and up added
/// (`VSHR.U16`, `VADDVA.U16`) and the low bytes stored (`VSTRB.16`).
#[inline]
pub fn lookup(values: &mut [u8], table: &[u16; 256]) -> u32 {
    let mut count = 0u32;
    // SAFETY: reads and writes the `values.len()` bytes of `values` (the
    // last iteration's lanes past the end predicated off: not accessed) and
    // reads `table` at offsets below 256 (a byte each).
    unsafe {
        asm!(
            "wlstp.16 lr, {n}, 2f",
            "1:",
            "vldrb.u16 q0, [{s}], #8",
            "vldrh.u16 q1, [{t}, q0, uxtw #1]",
            "vshr.u16 q2, q1, #8",
            "vaddva.u16 r0, q2",
            "vstrb.16 q1, [{d}], #8",
            "letp lr, 1b",
            "2:",
            s = inout(reg) values.as_ptr() => _,
            d = inout(reg) values.as_mut_ptr() => _,
            n = in(reg) values.len(),
            t = in(reg) table.as_ptr(),
            inout("r0") count,
            out("lr") _,
            out("s0") _, out("s1") _, out("s2") _, out("s3") _,
            out("s4") _, out("s5") _, out("s6") _, out("s7") _,
            out("s8") _, out("s9") _, out("s10") _, out("s11") _,
            options(nostack),
        );
    }
    count
}

/// [`super::portable::Buffer`] left uninitialised until
/// [`Buffer::filled`] fills the bytes it hands out, 16 a store.
pub struct Buffer<const N: usize>([MaybeUninit<u8>; N]);

impl<const N: usize> Buffer<N> {
    /// A buffer of `N` bytes, none of them written.
    #[inline]
    pub fn new() -> Self {
        Buffer([MaybeUninit::uninit(); N])
    }

    /// The first `len` bytes, each set to `byte` (a low-overhead
    /// tail-predicated loop of `VSTRB.8`).
    ///
    /// # Panics
    /// If `len > N`.
    #[inline]
    pub fn filled(&mut self, len: usize, byte: u8) -> &mut [u8] {
        assert!(len <= N);
        let at = self.0.as_mut_ptr().cast::<u8>();
        // SAFETY: writes the first `len` bytes of the buffer (the last
        // iteration's lanes past them predicated off: not written), then
        // hands out exactly those bytes, all initialised, for as long as the
        // buffer is borrowed.
        unsafe {
            asm!(
                "vdup.8 q0, {b}",
                "wlstp.8 lr, {n}, 2f",
                "1:",
                "vstrb.8 q0, [{d}], #16",
                "letp lr, 1b",
                "2:",
                d = inout(reg) at => _,
                n = in(reg) len,
                b = in(reg) u32::from(byte),
                out("lr") _,
                out("s0") _, out("s1") _, out("s2") _, out("s3") _,
                options(nostack),
            );
            core::slice::from_raw_parts_mut(at, len)
        }
    }
}

impl<const N: usize> Default for Buffer<N> {
    fn default() -> Self {
        Self::new()
    }
}
