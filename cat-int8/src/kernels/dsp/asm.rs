//! The DSP-extension instructions the backend uses, and its loops, as
//! inline assembly.
//!
//! Compiled only for Armv7E-M targets (`thumbv7em-*`: Cortex-M4 and M7,
//! which always have the DSP extension; `build.rs` sets `cat_int8_dsp_asm`
//! for them), and the only `unsafe` code of the backend.
//!
//! * [`smlad`], [`sxtb16`] and [`ssub16`] are one instruction each on
//!   registers: no memory access, no stack, so `options(pure, nomem,
//!   nostack)` hold and the compiler may schedule, merge or drop the calls
//!   like arithmetic. `SXTB16` leaves the flags alone (`preserves_flags`);
//!   `SMLAD` may set the sticky `Q` flag and `SSUB16` sets the `GE` flags, so
//!   those two do not claim to preserve them.
//! * [`block`], [`band_block`], [`pair_block`] and [`pair_block4`] are the
//!   backend's inner loops. Left to the compiler, four accumulators, four
//!   operands and the pointers and count do not fit the registers it leaves
//!   free and it spills (24 instructions per 16 multiply-accumulates);
//!   written out they use eleven or twelve registers and no stack: [`block`]
//!   and [`pair_block`] take 6 instructions per step of eight
//!   multiply-accumulates (two `LDRD`s, four `SMLAD`s; the pair band's row
//!   stride is a constant of the loop, the `LDRD`'s own post-increment),
//!   [`pair_block4`] 7 per four pixels of one channel, [`band_block`] 8 (its
//!   pixel words are two unaligned `LDR`s from a strided band), plus 2 a pass
//!   of four steps. They only read memory (`readonly, nostack`), within the
//!   slices they are given (checked before the loop).
//! * [`quad_blocks`], the 4 x 2 blocks that most of the work runs in, needs
//!   fourteen registers (eight accumulators, four operands, two pointers):
//!   it runs on fixed registers, among them `r6` and `r7`, which `asm!`
//!   cannot name as operands, saved on the stack around it, its own loop's values (pointers,
//!   steps, count, the output) kept on the stack. 11 instructions per step
//!   of sixteen multiply-accumulates (three `LDRD`s, eight `SMLAD`s), plus 3
//!   a pass of eight steps and about 30 a block (the sums loaded by one
//!   `LDM`, stored by eight `STR`s). It writes only the sums and its stack.
//! * [`gather_columns`], [`gather_rows`], [`unpack_rows`], [`unpack_columns`],
//!   [`moments_words`] and [`requantize_row`] are the loops around them that
//!   the compiler spilled or bounds-checked at about twice the instructions:
//!   the pixel pairs, the weight pairs, a channel's moments and bounds, a row
//!   of requantized outputs. Each checks the slices' bounds before its loop.
//!
//! Each function computes exactly what its portable twin in
//! [`super::portable`] defines (the host tests check those definitions; the
//! `cat-int8/m7` program checks these against them on the Cortex-M7 in QEMU).

use core::arch::asm;

/// The four `SMLAD`s of a step: the 2 x 2 block's accumulators `a b / c d` gain pixel
/// pairs `x0`, `x1` times weight pairs `w0`, `w1`.
macro_rules! mac_2x2 {
    () => {
        concat!(
            "smlad {a}, {x0}, {w0}, {a}\n",
            "smlad {b}, {x1}, {w0}, {b}\n",
            "smlad {c}, {x0}, {w1}, {c}\n",
            "smlad {d}, {x1}, {w1}, {d}\n",
        )
    };
}

/// One step of [`block`]: two pixel words and two weight words, then [`mac_2x2`].
macro_rules! block_step {
    () => {
        concat!(
            "ldrd {x0}, {x1}, [{xp}], #8\n",
            "ldrd {w0}, {w1}, [{wp}], #8\n",
            mac_2x2!(),
        )
    };
}

/// One step of [`band_block`]: the pixel words at halfwords 0 and 1 of the band row, the
/// next row, two weight words, then [`mac_2x2`].
macro_rules! band_step {
    () => {
        concat!(
            "ldr {x0}, [{xp}]\n",
            "ldr {x1}, [{xp}, #2]\n",
            "add {xp}, {xp}, {st}\n",
            "ldrd {w0}, {w1}, [{wp}], #8\n",
            mac_2x2!(),
        )
    };
}

/// One step of [`pair_block`]: the pixel words at words 0 and 1 of the band row, the next
/// row (`{st}` bytes on), two weight words, then [`mac_2x2`].
macro_rules! pair_step {
    () => {
        concat!(
            "ldrd {x0}, {x1}, [{xp}], #{st}\n",
            "ldrd {w0}, {w1}, [{wp}], #8\n",
            mac_2x2!(),
        )
    };
}

/// One step of [`pair_block4`]: one weight word (the next is the second channel's, skipped),
/// the pixel words at words 2 and 3 of the band row, then those at 0 and 1 and the next row.
macro_rules! pair4_step {
    () => {
        concat!(
            "ldr {w0}, [{wp}], #8\n",
            "ldrd {x0}, {x1}, [{xp}, #8]\n",
            "smlad {c}, {x0}, {w0}, {c}\n",
            "smlad {d}, {x1}, {w0}, {d}\n",
            "ldrd {x0}, {x1}, [{xp}], #{st}\n",
            "smlad {a}, {x0}, {w0}, {a}\n",
            "smlad {b}, {x1}, {w0}, {b}\n",
        )
    };
}

/// The passes of a band loop over `{n}` rows of `$step`: one row if the count is odd, two if
/// it has bit 1 set, then four a pass.
macro_rules! rows_loop {
    ($step:ident) => {
        concat!(
            "lsrs {n}, {n}, #1\n",
            "bcc 3f\n",
            $step!(),
            "3:\n",
            "lsrs {n}, {n}, #1\n",
            "bcc 5f\n",
            $step!(),
            $step!(),
            "5:\n",
            "cmp {n}, #0\n",
            "beq 4f\n",
            "2:\n",
            $step!(),
            $step!(),
            $step!(),
            $step!(),
            "subs {n}, {n}, #1\n",
            "bne 2b\n",
            "4:\n",
        )
    };
}

/// `SMLAD`: [`super::portable::smlad`].
#[inline(always)]
pub fn smlad(a: u32, b: u32, acc: i32) -> i32 {
    let out: i32;
    // SAFETY: one register-only instruction of the Armv7E-M DSP extension,
    // which every target this module is compiled for has.
    unsafe {
        asm!("smlad {0}, {1}, {2}, {3}", lateout(reg) out, in(reg) a, in(reg) b, in(reg) acc,
             options(pure, nomem, nostack));
    }
    out
}

/// `SXTB16` of the operand rotated right by `ROR` bits (0, 8, 16 or 24):
/// [`super::portable::sxtb16`].
#[inline(always)]
pub fn sxtb16<const ROR: u32>(x: u32) -> u32 {
    const {
        assert!(
            ROR.is_multiple_of(8) && ROR < 32,
            "SXTB16 rotates by 0, 8, 16 or 24"
        )
    };
    let out: u32;
    // SAFETY: as in `smlad`.
    unsafe {
        asm!("sxtb16 {0}, {1}, ror #{r}", lateout(reg) out, in(reg) x, r = const ROR,
             options(pure, nomem, nostack, preserves_flags));
    }
    out
}

/// `SSUB16`: [`super::portable::ssub16`].
#[inline(always)]
pub fn ssub16(a: u32, b: u32) -> u32 {
    let out: u32;
    // SAFETY: as in `smlad`.
    unsafe {
        asm!("ssub16 {0}, {1}, {2}", lateout(reg) out, in(reg) a, in(reg) b,
             options(pure, nomem, nostack));
    }
    out
}

/// `VSQRT.F32` (hard-float targets, which have the FPU):
/// [`super::portable::vsqrt`].
#[cfg(target_abi = "eabihf")]
#[inline(always)]
pub fn vsqrt(x: f32) -> f32 {
    let out: u32;
    // SAFETY: FPU instructions, which every hard-float Armv7E-M target has,
    // on `s0` saved and restored around them on the stack (Rust's `asm!`
    // gives no FPU register operands on these targets); they leave the
    // integer flags alone.
    unsafe {
        asm!(
            "vpush {{s0}}",
            "vmov s0, {0}",
            "vsqrt.f32 s0, s0",
            "vmov {0}, s0",
            "vpop {{s0}}",
            inout(reg) x.to_bits() => out,
            options(pure, nomem, preserves_flags),
        );
    }
    f32::from_bits(out)
}

/// The 2 x 2 block loop: [`super::portable::block`].
///
/// # Panics
/// Unless `x` and `w` have the same length, a non-zero multiple of 4.
#[inline(always)]
pub fn block(x: &[u32], w: &[u32], acc: [i32; 4]) -> [i32; 4] {
    assert!(x.len() == w.len() && x.len().is_multiple_of(4) && !x.is_empty());
    let [mut a, mut b, mut c, mut d] = acc;
    // SAFETY: the passes together read each word of both slices exactly
    // once, in order (word-aligned, as `LDRD` needs): `x.len() / 4` double
    // steps, an odd one first, then four steps a pass. The block writes no
    // memory and declares every register it changes.
    unsafe {
        asm!(
            "lsrs {n}, {n}, #1",
            "bcc 3f",
            block_step!(),
            block_step!(),
            "3:",
            "cmp {n}, #0",
            "beq 4f",
            "2:",
            block_step!(),
            block_step!(),
            block_step!(),
            block_step!(),
            "subs {n}, {n}, #1",
            "bne 2b",
            "4:",
            xp = inout(reg) x.as_ptr() => _,
            wp = inout(reg) w.as_ptr() => _,
            n = inout(reg) x.len() / 4 => _,
            a = inout(reg) a,
            b = inout(reg) b,
            c = inout(reg) c,
            d = inout(reg) d,
            x0 = out(reg) _,
            x1 = out(reg) _,
            w0 = out(reg) _,
            w1 = out(reg) _,
            options(nostack, readonly),
        );
    }
    [a, b, c, d]
}

/// The 2 x 2 block over a band of centred rows: [`super::portable::band_block`].
///
/// Reads words at halfword (2-byte aligned) addresses: Armv7-M performs
/// unaligned `LDR`s unless `CCR.UNALIGN_TRP` is set, which nothing here does
/// (the compiler emits such loads for `u32::from_le_bytes` on this target too).
///
/// # Panics
/// If `w.len()` is odd or a read would fall outside `band`.
#[inline(always)]
pub fn band_block(band: &[u16], start: usize, stride: usize, w: &[u32], acc: [i32; 4]) -> [i32; 4] {
    let rows = w.len() / 2;
    assert!(w.len().is_multiple_of(2));
    if rows == 0 {
        return acc;
    }
    // The last row's reads end at halfword start + (rows - 1) stride + 2.
    assert!((rows - 1)
        .checked_mul(stride)
        .and_then(|v| v.checked_add(start + 3))
        .is_some_and(|end| end <= band.len()));
    let [mut a, mut b, mut c, mut d] = acc;
    // SAFETY: the steps run `rows` times in all; step `k` reads the words at
    // bytes 0 and 2 of halfword `start + k stride` of `band` (inside it,
    // checked above) and words `2k` and `2k + 1` of `w` (word-aligned, as
    // `LDRD` needs). It writes no memory and declares every register it
    // changes.
    unsafe {
        asm!(
            rows_loop!(band_step),
            xp = inout(reg) band[start..].as_ptr() => _,
            st = in(reg) 2 * stride,
            wp = inout(reg) w.as_ptr() => _,
            n = inout(reg) rows => _,
            a = inout(reg) a,
            b = inout(reg) b,
            c = inout(reg) c,
            d = inout(reg) d,
            x0 = out(reg) _,
            x1 = out(reg) _,
            w0 = out(reg) _,
            w1 = out(reg) _,
            options(nostack, readonly),
        );
    }
    [a, b, c, d]
}

/// Checks the reads of `blocks` blocks `step` words apart from word `start`
/// of a pair band of `len` words, each `rows` rows `stride` words apart of
/// `width` words: all inside.
fn pair_rows_inside(
    len: usize,
    (start, step, blocks): (usize, usize, usize),
    stride: usize,
    rows: usize,
    width: usize,
) {
    let end = (blocks - 1)
        .checked_mul(step)
        .and_then(|v| v.checked_add((rows - 1).checked_mul(stride)?))
        .and_then(|v| v.checked_add(start.checked_add(width)?));
    assert!(end.is_some_and(|end| end <= len));
}

/// What [`pair_block`] and [`pair_block4`] share: the checks (an even
/// `w.len()`, every read of `blocks` blocks of `w.len() / 2` rows, `stride`
/// words apart, `width` words wide, inside `x`), then `put(b, sums)` for
/// each block with `sums = run(first word of block b, rows, acc)`.
///
/// # Panics
/// If `w.len()` is odd or a read would fall outside `x`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn band_blocks(
    x: &[u32],
    (start, step, blocks): (usize, usize, usize),
    (stride, width): (usize, usize),
    w: &[u32],
    acc: [i32; 4],
    mut put: impl FnMut(usize, [i32; 4]),
    run: impl Fn(*const u32, usize, [i32; 4]) -> [i32; 4],
) {
    let rows = w.len() / 2;
    assert!(w.len().is_multiple_of(2));
    if blocks == 0 {
        return;
    }
    if rows == 0 {
        (0..blocks).for_each(|b| put(b, acc));
        return;
    }
    pair_rows_inside(x.len(), (start, step, blocks), stride, rows, width);
    let base = x[start..].as_ptr();
    for b in 0..blocks {
        put(b, run(base.wrapping_add(b * step), rows, acc));
    }
}

/// The 2 x 2 blocks over a band of pair words:
/// [`super::portable::pair_block`]. The bounds are checked once for all
/// the blocks.
///
/// # Panics
/// If `w.len()` is odd or a read would fall outside `x`.
#[inline(always)]
pub fn pair_block<const S: usize>(
    x: &[u32],
    start: usize,
    step: usize,
    w: &[u32],
    acc: [i32; 4],
    blocks: usize,
    put: impl FnMut(usize, [i32; 4]),
) {
    const { assert!(S >= 2 && S <= 255, "LDRD steps at most 1020 bytes") };
    band_blocks(
        x,
        (start, step, blocks),
        (S, 2),
        w,
        acc,
        put,
        |xp, rows, acc| {
            let [mut p, mut q, mut r, mut t] = acc;
            // SAFETY: `xp` is a block's first word (inside `x`, with every read
            // of its rows: checked by `band_blocks`); the steps run `rows` times
            // in all, step `k` reading words `k S` and the next from there and
            // words `2k` and `2k + 1` of `w`, all word-aligned as `LDRD` needs.
            // It writes no memory and declares every register it changes.
            unsafe {
                asm!(
                    rows_loop!(pair_step),
                    xp = inout(reg) xp => _,
                    st = const 4 * S,
                    wp = inout(reg) w.as_ptr() => _,
                    n = inout(reg) rows => _,
                    a = inout(reg) p,
                    b = inout(reg) q,
                    c = inout(reg) r,
                    d = inout(reg) t,
                    x0 = out(reg) _,
                    x1 = out(reg) _,
                    w0 = out(reg) _,
                    w1 = out(reg) _,
                    options(nostack, readonly),
                );
            }
            [p, q, r, t]
        },
    );
}

/// One step of [`quad_blocks`] on its fixed registers (`a` at `r10`, `b` at `r11`, the
/// sums in `r0`-`r5`, `r8`, `r9`): the two `b` words (`r6`, `r7`), `a`'s words 2 and 3
/// (`r12`, `lr`), their four `SMLAD`s, then words 0 and 1 and the next row (`{st}` bytes
/// on), theirs; sum `4 j + i` gains `a` word `i` times `b` word `j`.
macro_rules! quad_step {
    () => {
        concat!(
            "ldrd r6, r7, [r11], #8\n",
            "ldrd r12, lr, [r10, #8]\n",
            "smlad r2, r12, r6, r2\n",
            "smlad r3, lr, r6, r3\n",
            "smlad r8, r12, r7, r8\n",
            "smlad r9, lr, r7, r9\n",
            "ldrd r12, lr, [r10], #{st}\n",
            "smlad r0, r12, r6, r0\n",
            "smlad r1, lr, r6, r1\n",
            "smlad r4, r12, r7, r4\n",
            "smlad r5, lr, r7, r5\n",
        )
    };
}

/// [`quad_blocks`]' stores of a block's sums at `{o0}` to `{o7}` bytes from `r12`.
macro_rules! quad_stores {
    () => {
        concat!(
            "str r0, [r12, #{o0}]\n",
            "str r1, [r12, #{o1}]\n",
            "str r2, [r12, #{o2}]\n",
            "str r3, [r12, #{o3}]\n",
            "str r4, [r12, #{o4}]\n",
            "str r5, [r12, #{o5}]\n",
            "str r8, [r12, #{o6}]\n",
            "str r9, [r12, #{o7}]\n",
        )
    };
}

/// Blocks of [`super::portable::quad_block`] in one assembly loop:
/// [`super::portable::quad_blocks`] where the rows are a non-zero multiple of eight (every
/// layer of the shipped models; other counts run the portable code). Eight accumulators,
/// four operands and two pointers take fourteen registers, all but `sp` and `pc`; the loop
/// runs on fixed registers (the accumulators `r0`-`r5`, `r8`, `r9`, loaded from
/// `init` by one `LDM`; `r6` and `r7`, which `asm!` cannot name, saved on the stack),
/// with the loop's own values (the end of a block's `b`, the output, the count, both
/// pointers and their steps) on the stack. 11 instructions per step of sixteen
/// multiply-accumulates (three `LDRD`s, eight `SMLAD`s), 3 a pass of eight steps and
/// about 30 a block (against 60 to 110 for a block among the compiler's registers).
///
/// # Panics
/// If a read or write would fall outside `a`, `b` or `out`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub fn quad_blocks<const S: usize, const R: usize, const PIXELS: bool>(
    a: &[u32],
    da: usize,
    b: &[u32],
    db: usize,
    rows: usize,
    blocks: usize,
    init: &[i32; 8],
    out: &mut [i32],
) {
    use super::portable::{quad_offset, quad_out_step};
    const { assert!(S >= 4 && S <= 255, "LDRD steps at most 1020 bytes") };
    const {
        assert!(
            4 * quad_offset::<R, PIXELS>(7) < 4096,
            "STR offsets below 4096 bytes"
        )
    };
    if blocks == 0 {
        return;
    }
    if rows == 0 || !rows.is_multiple_of(8) {
        // Plain Rust (no layer of the shipped models comes here).
        super::portable::quad_blocks::<S, R, PIXELS>(a, da, b, db, rows, blocks, init, out);
        return;
    }
    let last = blocks - 1;
    let fits = |len: usize, step: usize, extent: Option<usize>| {
        last.checked_mul(step)
            .zip(extent)
            .and_then(|(v, e)| v.checked_add(e))
            .is_some_and(|end| end <= len)
    };
    assert!(fits(
        a.len(),
        da,
        (rows - 1).checked_mul(S).and_then(|v| v.checked_add(4))
    ));
    assert!(fits(b.len(), db, rows.checked_mul(2)));
    let widest = [0, 1, 2, 3, 4, 5, 6, 7].map(quad_offset::<R, PIXELS>);
    let widest = widest.iter().max().map(|&w| w + 1);
    assert!(fits(out.len(), quad_out_step::<PIXELS>(), widest));
    // SAFETY: `blocks` blocks; block `n` reads words `n da + k S .. n da + k S + 4` of `a`
    // and `n db + 2 k`, `n db + 2 k + 1` of `b` for `k < rows` and writes word
    // `n quad_out_step + quad_offset(j)` of `out` for `j < 8`, all inside (checked above),
    // all word-aligned (`LDRD`, `STR`, `LDM`); `init` is eight words. The loop runs
    // `rows / 8` passes of eight steps a block (`rows` a non-zero multiple of eight). `r6`
    // and `r7`, which `asm!` cannot name as operands, are saved on the stack first and restored
    // last with the stack pointer; between, the stack holds the loop's eight values. It
    // declares every other register it changes.
    unsafe {
        asm!(
            "push {{r6, r7}}",
            // [sp]: end of the block's b, out, blocks left, a, b, init, a step, b step.
            "push {{r0-r5, r8, r9}}",
            "2:",
            "ldr lr, [sp, #20]",
            "ldm lr, {{r0-r5, r8, r9}}",
            "ldr r10, [sp, #12]",
            "ldr r11, [sp, #16]",
            "3:",
            quad_step!(),
            quad_step!(),
            quad_step!(),
            quad_step!(),
            quad_step!(),
            quad_step!(),
            quad_step!(),
            quad_step!(),
            "ldr r12, [sp]",
            "cmp r11, r12",
            "bne 3b",
            "ldr r12, [sp, #4]",
            quad_stores!(),
            "add r12, r12, #{ostep}",
            "str r12, [sp, #4]",
            "ldrd r10, r11, [sp, #12]",
            "ldrd r12, lr, [sp, #24]",
            "add r10, r10, r12",
            "add r11, r11, lr",
            "strd r10, r11, [sp, #12]",
            "ldr r12, [sp]",
            "add r12, r12, lr",
            "str r12, [sp]",
            "ldr r12, [sp, #8]",
            "subs r12, r12, #1",
            "str r12, [sp, #8]",
            "bne 2b",
            "add sp, sp, #32",
            "pop {{r6, r7}}",
            st = const 4 * S,
            ostep = const 4 * quad_out_step::<PIXELS>(),
            o0 = const 4 * quad_offset::<R, PIXELS>(0),
            o1 = const 4 * quad_offset::<R, PIXELS>(1),
            o2 = const 4 * quad_offset::<R, PIXELS>(2),
            o3 = const 4 * quad_offset::<R, PIXELS>(3),
            o4 = const 4 * quad_offset::<R, PIXELS>(4),
            o5 = const 4 * quad_offset::<R, PIXELS>(5),
            o6 = const 4 * quad_offset::<R, PIXELS>(6),
            o7 = const 4 * quad_offset::<R, PIXELS>(7),
            inout("r0") b.as_ptr().wrapping_add(2 * rows) => _,
            inout("r1") out.as_mut_ptr() => _,
            inout("r2") blocks => _,
            inout("r3") a.as_ptr() => _,
            inout("r4") b.as_ptr() => _,
            inout("r5") init.as_ptr() => _,
            inout("r8") 4 * da => _,
            inout("r9") 4 * db => _,
            out("r10") _,
            out("r11") _,
            out("r12") _,
            out("lr") _,
        );
    }
}

/// One channel's blocks of four pixels over a band of pair words:
/// [`super::portable::pair_block4`]. The bounds are checked once for all
/// the blocks.
///
/// # Panics
/// If `w.len()` is odd or a read would fall outside `x`.
#[inline(always)]
pub fn pair_block4<const S: usize>(
    x: &[u32],
    start: usize,
    step: usize,
    w: &[u32],
    acc: [i32; 4],
    blocks: usize,
    put: impl FnMut(usize, [i32; 4]),
) {
    const { assert!(S >= 4 && S <= 255, "LDRD steps at most 1020 bytes") };
    band_blocks(
        x,
        (start, step, blocks),
        (S, 4),
        w,
        acc,
        put,
        |xp, rows, acc| {
            let [mut p, mut q, mut r, mut t] = acc;
            // SAFETY: `xp` is a block's first word (inside `x`, with every read
            // of its rows: checked by `band_blocks`); the steps run `rows` times
            // in all, step `k` reading words `k S` to `k S + 3` from there and
            // word `2k` of `w`, all word-aligned as `LDRD` needs. It writes no
            // memory and declares every register it changes.
            unsafe {
                asm!(
                    rows_loop!(pair4_step),
                    xp = inout(reg) xp => _,
                    st = const 4 * S,
                    wp = inout(reg) w.as_ptr() => _,
                    n = inout(reg) rows => _,
                    a = inout(reg) p,
                    b = inout(reg) q,
                    c = inout(reg) r,
                    d = inout(reg) t,
                    x0 = out(reg) _,
                    x1 = out(reg) _,
                    w0 = out(reg) _,
                    options(nostack, readonly),
                );
            }
            [p, q, r, t]
        },
    );
}

/// One value of [`requantize_row`]: sum `{v}` requantized (for a positive multiplier `p < 0`
/// exactly when the sum is, so `P + 2^32 round` is `SMLAL` from `(sign, sign + round)`),
/// shifted, the zero point `{zp}` added (`folded`: the zero point is in `{rnd}`, shifted
/// up), saturated and stored.
macro_rules! requantize_one {
    ($v:literal) => {
        requantize_one!($v, "add {hi}, {hi}, {zp}\n")
    };
    ($v:literal, folded) => {
        requantize_one!($v, "")
    };
    ($v:literal, $zp:literal) => {
        concat!(
            "asr {lo}, {",
            $v,
            "}, #31\n",
            "add {hi}, {lo}, {rnd}\n",
            "smlal {lo}, {hi}, {",
            $v,
            "}, {m}\n",
            "asr {hi}, {hi}, {sh}\n",
            $zp,
            "ssat {hi}, #8, {hi}\n",
            "strb {hi}, [{op}], #1\n",
        )
    };
}

/// The assembly of [`requantize_row`]: values of `{v}` form (`requantize_one!`), one if
/// the count is odd, two if it has bit 1 set, then four a pass; whether any was clipped is
/// the sticky `Q` flag, which `SSAT` sets when it saturates (cleared first, read at the
/// end).
macro_rules! requantize_pass {
    ($acc:ident, $out:ident, ($m:expr, $rnd:expr, $sh:expr, $zp:expr) $(, $form:ident)?) => {{
        let apsr: u32;
        // SAFETY: `out.len()` values (`acc` holds as many: checked by the caller), value
        // `i` reads word `i` of `acc` and writes byte `i` of `out` (`LDRD` of the
        // word-aligned sums). It declares every register it changes; it sets the flags
        // (and `Q`, which nothing else reads) and uses no stack.
        unsafe {
            asm!(
                "msr APSR_nzcvq, {a}",
                "lsrs {n}, {n}, #1",
                "bcc 3f",
                "ldr {a}, [{ap}], #4",
                requantize_one!("a" $(, $form)?),
                "3:",
                "lsrs {n}, {n}, #1",
                "bcc 5f",
                "ldrd {a}, {b}, [{ap}], #8",
                requantize_one!("a" $(, $form)?),
                requantize_one!("b" $(, $form)?),
                "5:",
                "cmp {n}, #0",
                "beq 4f",
                "2:",
                "ldrd {a}, {b}, [{ap}], #8",
                "ldrd {c}, {d}, [{ap}], #8",
                requantize_one!("a" $(, $form)?),
                requantize_one!("b" $(, $form)?),
                requantize_one!("c" $(, $form)?),
                requantize_one!("d" $(, $form)?),
                "subs {n}, {n}, #1",
                "bne 2b",
                "4:",
                "mrs {a}, apsr",
                // (The zero point's register, unread in the folded form.)
                "@ {zp}",
                ap = inout(reg) $acc.as_ptr() => _,
                op = inout(reg) $out.as_mut_ptr() => _,
                n = inout(reg) $out.len() => _,
                m = in(reg) $m,
                rnd = in(reg) $rnd,
                sh = in(reg) $sh,
                zp = in(reg) $zp,
                a = inout(reg) 0u32 => apsr,
                b = out(reg) _,
                c = out(reg) _,
                d = out(reg) _,
                lo = out(reg) _,
                hi = out(reg) _,
                options(nostack),
            );
        }
        apsr & (1 << 27) != 0
    }};
}

/// The requantization of a row of sums: [`super::portable::requantize_row`].
///
/// For a positive multiplier (a negative one or 0 runs the portable code)
/// each value is 7 instructions, half a load and a quarter of the loop's
/// four: `SMLAL` from the sign-corrected rounding constant, the shift, the
/// zero point, `SSAT` and the store. For a shift of at most 22 and an int8
/// zero point it is one fewer: `(high + round) >> shift` plus `zp` is
/// `(high + round + zp 2^shift) >> shift` exactly, and that sum stays within
/// `i32` (`|high| < 2^30`), so the zero point goes into the rounding
/// constant.
///
/// # Panics
/// If `acc` is shorter than `out`.
#[inline(always)]
pub fn requantize_row(
    acc: &[i32],
    out: &mut [u8],
    (multiplier, round, shift): (i32, i32, u32),
    zp: i32,
) -> bool {
    assert!(acc.len() >= out.len());
    if multiplier <= 0 {
        return super::portable::requantize_row(acc, out, (multiplier, round, shift), zp);
    }
    if shift <= 22 && (-128..=127).contains(&zp) {
        let folded = round + (zp << shift);
        requantize_pass!(acc, out, (multiplier, folded, shift, 0), folded)
    } else {
        requantize_pass!(acc, out, (multiplier, round, shift, zp))
    }
}

/// The weight pairs of kernel rows of four bytes, rows `STEP` words apart:
/// [`super::portable::unpack_rows`], 10 instructions a row.
#[inline(always)]
pub fn unpack_rows<const STEP: usize>(f0: &[u8], f1: &[u8], dst: &mut [u32]) {
    const { assert!(STEP == 4 || STEP == 8, "rows 4 or 8 words apart") };
    // Row r writes up to word STEP r + STEP / 2 + 1.
    let rows = (f0.len() / 4)
        .min(f1.len() / 4)
        .min((dst.len() + STEP / 2 - 2) / STEP);
    if rows == 0 {
        return;
    }
    // SAFETY: `rows` iterations; iteration `r` reads bytes `4 r .. 4 r + 4`
    // of `f0` and `f1` (unaligned `LDR`s, which Armv7-M performs) and writes
    // words `STEP r`, `STEP r + 1`, `STEP r + STEP / 2` and the next of `dst`
    // (word-aligned for `STRD`), all inside (`rows` is the least the three
    // hold). It declares every register it changes and uses no stack.
    unsafe {
        asm!(
            "2:",
            "ldr {a}, [{p0}], #4",
            "ldr {b}, [{p1}], #4",
            "sxtb16 {e0}, {a}",
            "sxtb16 {e1}, {b}",
            "sxtb16 {a}, {a}, ror #8",
            "sxtb16 {b}, {b}, ror #8",
            "strd {a}, {b}, [{d}, #{half}]",
            "strd {e0}, {e1}, [{d}], #{full}",
            "subs {n}, {n}, #1",
            "bne 2b",
            p0 = inout(reg) f0.as_ptr() => _,
            p1 = inout(reg) f1.as_ptr() => _,
            d = inout(reg) dst.as_mut_ptr() => _,
            n = inout(reg) rows => _,
            half = const 2 * STEP,
            full = const 4 * STEP,
            a = out(reg) _,
            b = out(reg) _,
            e0 = out(reg) _,
            e1 = out(reg) _,
            options(nostack),
        );
    }
}

/// The weight pairs of both column parities of a transposed convolution:
/// [`super::portable::unpack_columns`], 11 instructions a channel.
///
/// # Panics
/// If a word read would fall outside `f0` or `f1`.
#[inline(always)]
pub fn unpack_columns(f0: &[u8], f1: &[u8], stride: usize, d0: &mut [u32], d1: &mut [u32]) {
    let rows = (d0.len() / 2).min(d1.len() / 2);
    if rows == 0 {
        return;
    }
    let end = (rows - 1)
        .checked_mul(stride)
        .and_then(|v| v.checked_add(4));
    assert!(end.is_some_and(|end| end <= f0.len() && end <= f1.len()));
    // SAFETY: `rows` iterations; iteration `c` reads the four bytes at
    // `c stride` of `f0` and `f1` (inside, checked above; unaligned `LDR`s)
    // and writes words `2 c` and `2 c + 1` of `d0` and `d1` (inside: `rows`
    // is the least they hold; word-aligned for `STRD`). It declares every
    // register it changes and uses no stack.
    unsafe {
        asm!(
            "2:",
            "ldr {a}, [{p0}, {k}]",
            "ldr {b}, [{p1}, {k}]",
            "add {k}, {k}, {st}",
            "sxtb16 {e0}, {a}, ror #24",
            "sxtb16 {e1}, {b}, ror #24",
            "sxtb16 {a}, {a}, ror #16",
            "sxtb16 {b}, {b}, ror #16",
            "strd {e0}, {e1}, [{q0}], #8",
            "strd {a}, {b}, [{q1}], #8",
            "subs {n}, {n}, #1",
            "bne 2b",
            p0 = in(reg) f0.as_ptr(),
            p1 = in(reg) f1.as_ptr(),
            k = inout(reg) 0usize => _,
            st = in(reg) stride,
            q0 = inout(reg) d0.as_mut_ptr() => _,
            q1 = inout(reg) d1.as_mut_ptr() => _,
            n = inout(reg) rows => _,
            a = out(reg) _,
            b = out(reg) _,
            e0 = out(reg) _,
            e1 = out(reg) _,
            options(nostack),
        );
    }
}

/// The moments and byte bounds of int8 values:
/// [`super::portable::moments_words`], 13 instructions a word (`SXTB16` and
/// four `SMLAD`s for the sums, `SSUB8` and `SEL` for each bound).
#[inline(always)]
pub fn moments_words(values: &[u8], hi: u32, lo: u32) -> (i32, i32, u32, u32) {
    let words = values.len() / 4;
    if words == 0 {
        return (0, 0, hi, lo);
    }
    let (sum, squares): (i32, i32);
    let (mut hi, mut lo) = (hi, lo);
    // SAFETY: `words` iterations, iteration `k` reads bytes `4 k .. 4 k + 4`
    // of `values` (inside it; an unaligned `LDR`). It declares every
    // register it changes (and sets the flags, `GE` among them) and uses no
    // stack.
    unsafe {
        asm!(
            "2:",
            "ldr {v}, [{p}], #4",
            "sxtb16 {e}, {v}",
            "sxtb16 {o}, {v}, ror #8",
            "smlad {q}, {e}, {e}, {q}",
            "smlad {q}, {o}, {o}, {q}",
            "smlad {s}, {e}, {one}, {s}",
            "smlad {s}, {o}, {one}, {s}",
            "ssub8 {e}, {v}, {hi}",
            "sel {hi}, {v}, {hi}",
            "ssub8 {e}, {v}, {lo}",
            "sel {lo}, {lo}, {v}",
            "subs {n}, {n}, #1",
            "bne 2b",
            p = inout(reg) values.as_ptr() => _,
            n = inout(reg) words => _,
            one = in(reg) 0x0001_0001u32,
            s = inout(reg) 0i32 => sum,
            q = inout(reg) 0i32 => squares,
            hi = inout(reg) hi,
            lo = inout(reg) lo,
            v = out(reg) _,
            e = out(reg) _,
            o = out(reg) _,
            options(nostack, readonly),
        );
    }
    (sum, squares, hi, lo)
}

/// A convolution's pixel pairs at one kernel row:
/// [`super::portable::gather_columns`], 16 instructions a channel.
///
/// # Panics
/// If a read would fall outside `input` or `step` is 0.
#[inline(always)]
pub fn gather_columns(
    input: &[u8],
    at: usize,
    plane: usize,
    zp: u32,
    dst: &mut [u32],
    step: usize,
) {
    assert!(step > 0);
    if dst.len() < 4 {
        return;
    }
    let channels = (dst.len() - 4) / step + 1;
    let end = (channels - 1)
        .checked_mul(plane)
        .and_then(|v| v.checked_add(at + 6));
    assert!(end.is_some_and(|end| end <= input.len()));
    // SAFETY: `channels` iterations; iteration `c` reads the bytes `at + c
    // plane` to 5 on of `input` (inside, checked above; unaligned `LDR`s)
    // and writes words `c step` to 3 on of `dst` (inside: `channels` is the
    // most that fit; word-aligned for `STRD`). It declares every register it
    // changes (and sets the flags, `GE`) and uses no stack.
    unsafe {
        asm!(
            "2:",
            "ldr {a}, [{s}, #2]",
            "ldr {b}, [{s}]",
            "add {s}, {s}, {pl}",
            "sxtb16 {e0}, {b}",
            "sxtb16 {e1}, {a}",
            "sxtb16 {b}, {b}, ror #8",
            "sxtb16 {a}, {a}, ror #8",
            "ssub16 {e0}, {e0}, {zp}",
            "ssub16 {e1}, {e1}, {zp}",
            "ssub16 {b}, {b}, {zp}",
            "ssub16 {a}, {a}, {zp}",
            "strd {b}, {a}, [{d}, #8]",
            "strd {e0}, {e1}, [{d}]",
            "add {d}, {d}, {st}",
            "subs {n}, {n}, #1",
            "bne 2b",
            s = inout(reg) input[at..].as_ptr() => _,
            pl = in(reg) plane,
            d = inout(reg) dst.as_mut_ptr() => _,
            st = in(reg) 4 * step,
            n = inout(reg) channels => _,
            zp = in(reg) zp,
            a = out(reg) _,
            b = out(reg) _,
            e0 = out(reg) _,
            e1 = out(reg) _,
            options(nostack),
        );
    }
}

/// The pixel pairs at every kernel row of an output pixel pair:
/// [`super::portable::gather_rows`], 15 instructions a channel's kernel
/// row and 4 a channel.
///
/// # Panics
/// If a read would fall outside `input` or `kh` is 0.
#[inline(always)]
pub fn gather_rows(
    input: &[u8],
    at: usize,
    width: usize,
    plane: usize,
    kh: usize,
    zp: u32,
    dst: &mut [u32],
) {
    assert!(kh > 0);
    let channels = dst.len() / (4 * kh);
    if channels == 0 {
        return;
    }
    // The last read ends at at + (channels - 1) plane + (kh - 1) width + 6.
    let end = (channels - 1)
        .checked_mul(plane)
        .and_then(|v| v.checked_add((kh - 1).checked_mul(width)?))
        .and_then(|v| v.checked_add(at + 6));
    assert!(end.is_some_and(|end| end <= input.len()));
    assert!(kh.checked_mul(width).is_some_and(|rows| rows <= plane));
    // SAFETY: `channels` times `kh` steps; step `(c, ky)` reads the bytes
    // `at + c plane + ky width` to 5 on of `input` (inside, checked above;
    // unaligned `LDR`s) and writes words `4 (c kh + ky)` to 3 on of `dst`
    // (inside: `channels` is the most that fit; word-aligned for `STRD`).
    // It declares every register it changes (and sets the flags, `GE`) and
    // uses no stack.
    unsafe {
        asm!(
            "2:",
            "mov {k}, {kh}",
            "3:",
            "ldr {a}, [{s}, #2]",
            "ldr {b}, [{s}]",
            "add {s}, {s}, {w}",
            "sxtb16 {e0}, {b}",
            "sxtb16 {e1}, {a}",
            "sxtb16 {b}, {b}, ror #8",
            "sxtb16 {a}, {a}, ror #8",
            "ssub16 {e0}, {e0}, {zp}",
            "ssub16 {e1}, {e1}, {zp}",
            "ssub16 {b}, {b}, {zp}",
            "ssub16 {a}, {a}, {zp}",
            "strd {b}, {a}, [{d}, #8]",
            "strd {e0}, {e1}, [{d}], #16",
            "subs {k}, {k}, #1",
            "bne 3b",
            "add {s}, {s}, {skip}",
            "subs {n}, {n}, #1",
            "bne 2b",
            s = inout(reg) input[at..].as_ptr() => _,
            w = in(reg) width,
            skip = in(reg) plane - kh * width,
            kh = in(reg) kh,
            d = inout(reg) dst.as_mut_ptr() => _,
            n = inout(reg) channels => _,
            zp = in(reg) zp,
            k = out(reg) _,
            a = out(reg) _,
            b = out(reg) _,
            e0 = out(reg) _,
            e1 = out(reg) _,
            options(nostack),
        );
    }
}
