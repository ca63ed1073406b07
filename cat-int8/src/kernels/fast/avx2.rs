//! The optimised backend's convolutions with an AVX2 register block, and
//! the run-time check that picks them (x86-64 hosts with `std`).
//!
//! [`direct_micro`] and [`micro`] are the register blocks of the direct
//! driver ([`direct`], which reads the strip's pair words in place) and of
//! the panel driver ([`panel`](crate::kernels::panel), which gathers them)
//! in AVX2 instructions: per pair word, the two 256-bit loads of a strip's
//! 16 lanes and, per channel, a broadcast of the channel's weight pair and
//! two `VPMADDWD` (8 lanes each: `x0 w0 + x1 w1`, exact in 32 bits) added
//! to the channel's accumulators, all eight in registers. The direct driver
//! takes every layer whose band holds its kernel's rows (its band in this
//! thread's storage, [`BAND_STORAGE`]), the panel driver the others; both
//! compiled with AVX2 enabled, both with the weights of
//! [`Prepared`](crate::kernels::prepared::Prepared) where given.
//! [`requantize`] turns a strip's accumulators into bytes eight lanes at a
//! time, straight into the output where the strip is a whole run of a row
//! (or every other byte of one), and the instance normalisation
//! ([`super::norm_act`]) fills its tables, and normalises channels of fewer
//! values than their range, eight values at a time ([`fill`], [`apply`];
//! its moments loop vectorises with AVX2's byte minimum and maximum).
//!
//! Calling a function built for a feature the CPU lacks would be undefined
//! behaviour, which is why the calls are `unsafe`; each one is made only
//! after `is_x86_feature_detected!` said yes for AVX2 and POPCNT (the
//! answer is cached by `std` after the first call).

use super::panel::{Acc, Group, Strip, LANES, MR};
use super::{moments, norm_act_with, panel_with, Channel, NormSteps};
use crate::config::Activation;
use crate::fixed::Requantizer;
use crate::fixed::{isqrt_from, LEAKY_SLOPE_Q34, NORM_FRACTION_BITS};
use crate::kernels::direct::{self, Offsets, Out, Word, WIDE};
use crate::kernels::{ConvLayer, NormLayer};
use core::arch::x86_64::*;

/// Whether this CPU runs AVX2 (and POPCNT, which every AVX2 CPU has: the
/// build counts clipped lanes with it).
#[inline]
pub(crate) fn detected() -> bool {
    std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("popcnt")
}

/// The AVX2 build of [`Fast`](super::Fast)'s convolutions (either kind, the
/// layer's; with the weights `layout` made by
/// [`lay_out`](crate::kernels::panel::lay_out) for the layer, where given),
/// `None` (nothing written) where the CPU lacks AVX2.
pub(crate) fn conv(
    layer: &ConvLayer<'_>,
    input: &[u8],
    output: &mut [u8],
    layout: Option<&[Group]>,
) -> Option<u64> {
    // SAFETY: called only once the CPU said it runs AVX2 and POPCNT, the
    // features `conv_avx2` enables.
    detected().then(|| unsafe { conv_avx2(layer, input, output, layout) })
}

/// `bytes` as pair-word groups: `None` unless aligned for them and a whole
/// number of them (the storage of a [`lay_out`](crate::kernels::panel::lay_out)).
pub(crate) fn groups(bytes: &[u8]) -> Option<&[Group]> {
    // SAFETY: a `Group` is plain `i16`s, for which every bit pattern is a
    // value; `align_to` takes only aligned, whole groups.
    let (head, groups, tail) = unsafe { bytes.align_to::<Group>() };
    (head.is_empty() && tail.is_empty()).then_some(groups)
}

/// [`groups`] of mutable bytes.
pub(crate) fn groups_mut(bytes: &mut [u8]) -> Option<&mut [Group]> {
    // SAFETY: as in `groups`; any groups written are bytes again.
    let (head, groups, tail) = unsafe { bytes.align_to_mut::<Group>() };
    (head.is_empty() && tail.is_empty()).then_some(groups)
}

/// The AVX2 build of [`super::norm_act`], `None` (nothing written) where the
/// CPU lacks AVX2.
pub(super) fn norm_act(layer: &NormLayer<'_>, data: &mut [u8]) -> Option<u64> {
    // SAFETY: as in `conv`, for `norm_act_avx2`.
    detected().then(|| unsafe { norm_act_avx2(layer, data) })
}

#[target_feature(enable = "avx2,popcnt")]
fn norm_act_avx2(layer: &NormLayer<'_>, data: &mut [u8]) -> u64 {
    let steps = NormSteps {
        moments,
        // A double's root is within one of the integer one; the steps of
        // `isqrt_from` make it exact.
        root: |n| isqrt_from(n, (n as f64).sqrt() as u64),
        fill: |c: &Channel, lo, hi, t: &mut [u16; 256]| fill(c, lo, hi, t),
        apply: |c: &Channel, values: &mut [u8]| apply(c, values),
    };
    norm_act_with(layer, data, steps)
}

/// [`Channel::fill`] eight values at a time where [`Norm8`] takes the
/// channel (and the range has at least eight values); the scalar steps
/// otherwise.
#[target_feature(enable = "avx2,popcnt")]
#[inline]
fn fill(c: &Channel, lo: i32, hi: i32, table: &mut [u16; 256]) {
    let Some(norm) = Norm8::new(c).filter(|_| hi - lo >= 7) else {
        return c.fill(lo, hi, table);
    };
    let steps = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    // Chunks from lo; the last one ends at hi (it may overlap the one
    // before: the same entries again).
    let starts = (lo..hi - 6).step_by(8).chain(core::iter::once(hi - 7));
    for q0 in starts {
        let (out, clip) = norm.apply(_mm256_add_epi32(_mm256_set1_epi32(q0), steps));
        let entries = _mm256_or_si256(
            _mm256_and_si256(out, _mm256_set1_epi32(0xFF)),
            _mm256_and_si256(clip, _mm256_set1_epi32(0x100)),
        );
        let packed =
            _mm256_permute4x64_epi64::<0b11_01_10_00>(_mm256_packs_epi32(entries, entries));
        let mut e = [0u16; 8];
        // SAFETY: 16 bytes into an 8-entry `u16` array.
        unsafe {
            _mm_storeu_si128(
                e.as_mut_ptr().cast::<__m128i>(),
                _mm256_castsi256_si128(packed),
            )
        };
        for (i, &e) in e.iter().enumerate() {
            table[(q0 + i as i32) as u8 as usize] = e;
        }
    }
}

/// [`Channel::apply`] of every value, eight at a time where [`Norm8`] takes
/// the channel (the last few as eight with spare lanes); returns the
/// clipped count.
#[target_feature(enable = "avx2,popcnt")]
#[inline]
fn apply(c: &Channel, values: &mut [u8]) -> u32 {
    let Some(norm) = Norm8::new(c) else {
        return c.apply_all(values);
    };
    let mut count = 0;
    let mut chunks = values.chunks_exact_mut(8);
    for chunk in &mut chunks {
        let bytes: &mut [u8; 8] = chunk.try_into().expect("8 values");
        count += norm.bytes(bytes).count_ones();
    }
    let rest = chunks.into_remainder();
    if !rest.is_empty() {
        let mut bytes = [0u8; 8];
        bytes[..rest.len()].copy_from_slice(rest);
        let clipped = norm.bytes(&mut bytes) & ((1 << rest.len()) - 1);
        rest.copy_from_slice(&bytes[..rest.len()]);
        count += clipped.count_ones();
    }
    count
}

/// A channel's normalisation ([`Channel::apply`]) on eight lanes: where the
/// requantization has a form [`Requant8`] takes.
#[derive(Clone, Copy)]
struct Norm8 {
    requant: Requant8,
    n: __m256i,
    sum: __m256i,
    beta: __m256i,
    zero_point: __m256i,
    activation: Activation,
}

impl Norm8 {
    #[target_feature(enable = "avx2,popcnt")]
    #[inline]
    fn new(c: &Channel) -> Option<Self> {
        Some(Norm8 {
            requant: Requant8::new(&c.requant)?,
            n: _mm256_set1_epi32(c.n),
            sum: _mm256_set1_epi32(c.sum),
            beta: _mm256_set1_epi32(c.beta),
            zero_point: _mm256_set1_epi32(c.zero_point),
            activation: c.activation,
        })
    }

    /// The output bytes of the raw bytes `bytes`, in place, and the clipped
    /// ones (bit `i` for byte `i`).
    #[target_feature(enable = "avx2,popcnt")]
    #[inline]
    fn bytes(&self, bytes: &mut [u8; 8]) -> u32 {
        let q = _mm256_cvtepi8_epi32(_mm_set_epi64x(0, i64::from_le_bytes(*bytes)));
        let (out, clip) = self.apply(q);
        let words = _mm256_permute4x64_epi64::<0b11_01_10_00>(_mm256_packs_epi32(out, out));
        let packed = _mm_packs_epi16(_mm256_castsi256_si128(words), _mm256_castsi256_si128(words));
        *bytes = (_mm_cvtsi128_si64(packed) as u64).to_le_bytes();
        _mm256_movemask_ps(_mm256_castsi256_ps(clip)) as u32
    }

    /// The output values (in `[-128, 127]`) of the raw values `q`, and the
    /// clipped lanes (all ones).
    #[target_feature(enable = "avx2,popcnt")]
    #[inline]
    fn apply(&self, q: __m256i) -> (__m256i, __m256i) {
        let zero = _mm256_setzero_si256();
        let centred = _mm256_sub_epi32(_mm256_mullo_epi32(self.n, q), self.sum);
        // saturate_i32(requantize(centred) + beta).
        let r = self.requant.apply(centred);
        let s = _mm256_add_epi32(r, self.beta);
        let overflow = _mm256_srai_epi32::<31>(_mm256_and_si256(
            _mm256_xor_si256(r, s),
            _mm256_xor_si256(self.beta, s),
        ));
        let limit = _mm256_xor_si256(_mm256_srai_epi32::<31>(r), _mm256_set1_epi32(i32::MAX));
        let v = _mm256_blendv_epi8(s, limit, overflow);
        let v = match self.activation {
            Activation::Relu => _mm256_max_epi32(v, zero),
            Activation::LeakyRelu => {
                // -((|v| LEAKY_SLOPE_Q34 + 2^33) >> 34) where v < 0.
                let a = _mm256_abs_epi32(v);
                let slope = _mm256_set1_epi32(LEAKY_SLOPE_Q34 as i32);
                let half = _mm256_set1_epi64x(1 << 33);
                let [even, odd] = [a, _mm256_srli_epi64::<32>(a)].map(|x| {
                    _mm256_srli_epi64::<34>(_mm256_add_epi64(_mm256_mul_epu32(x, slope), half))
                });
                let scaled = _mm256_blend_epi32::<0b1010_1010>(even, _mm256_slli_epi64::<32>(odd));
                let negative = _mm256_cmpgt_epi32(zero, v);
                _mm256_blendv_epi8(v, _mm256_sub_epi32(zero, scaled), negative)
            }
        };
        // rounding_shift_right(v, 16) (|v| + 2^15 < 2^32 unsigned), the
        // zero point, the int8 range.
        let half = _mm256_set1_epi32(1 << (NORM_FRACTION_BITS - 1));
        let r = _mm256_srli_epi32::<16>(_mm256_add_epi32(_mm256_abs_epi32(v), half));
        let out = _mm256_add_epi32(_mm256_sign_epi32(r, v), self.zero_point);
        let clamped = _mm256_min_epi32(
            _mm256_max_epi32(out, _mm256_set1_epi32(-128)),
            _mm256_set1_epi32(127),
        );
        let clip = _mm256_xor_si256(_mm256_cmpeq_epi32(out, clamped), _mm256_set1_epi32(-1));
        (clamped, clip)
    }
}

/// [`Requantizer::apply`] on eight lanes for shifts 1 to 62.
#[derive(Clone, Copy)]
enum Requant8 {
    /// Shifts 33 to 62.
    High(HighWord),
    /// Shifts 1 to 31: the 64-bit products rounded, shifted and saturated.
    Low {
        multiplier: __m256i,
        half: __m256i,
        shift: __m128i,
        /// `64 - shift`.
        rest: __m128i,
    },
}

impl Requant8 {
    /// `None` for shifts 0, 32 and 63.
    #[target_feature(enable = "avx2,popcnt")]
    #[inline]
    fn new(r: &Requantizer) -> Option<Self> {
        if let Some((multiplier, round, shift)) = r.high_word() {
            return Some(Requant8::High(HighWord::new(multiplier, round, shift)));
        }
        let (multiplier, shift) = r.parts();
        (1..=31).contains(&shift).then(|| Requant8::Low {
            multiplier: _mm256_set1_epi32(multiplier),
            half: _mm256_set1_epi64x(1 << (shift - 1)),
            shift: _mm_cvtsi32_si128(shift),
            rest: _mm_cvtsi32_si128(64 - shift),
        })
    }

    /// `requantize(a, multiplier, shift)` of each lane.
    #[target_feature(enable = "avx2,popcnt")]
    #[inline]
    fn apply(&self, a: __m256i) -> __m256i {
        let Requant8::Low {
            multiplier,
            half,
            shift,
            rest,
        } = *self
        else {
            let Requant8::High(high) = self else {
                unreachable!()
            };
            return high.apply(a);
        };
        let zero = _mm256_setzero_si256();
        // Per 64-bit lane (the even lanes, then the odd ones): t = p +
        // (p >> 63) + 2^(s-1), t >> s (arithmetic), saturated to i32 in
        // the lane's low word.
        let [even, odd] = [a, _mm256_srli_epi64::<32>(a)].map(|x| {
            let p = _mm256_mul_epi32(x, multiplier);
            let t = _mm256_add_epi64(_mm256_add_epi64(p, _mm256_cmpgt_epi64(zero, p)), half);
            let negative = _mm256_cmpgt_epi64(zero, t);
            let r = _mm256_or_si256(_mm256_srl_epi64(t, shift), _mm256_sll_epi64(negative, rest));
            // It fits when its high word is its low word's sign.
            let fits = _mm256_cmpeq_epi32(_mm256_srli_epi64::<32>(r), _mm256_srai_epi32::<31>(r));
            let limit = _mm256_xor_si256(negative, _mm256_set1_epi32(i32::MAX));
            _mm256_blendv_epi8(limit, r, fits)
        });
        _mm256_blend_epi32::<0b1010_1010>(even, _mm256_slli_epi64::<32>(odd))
    }
}

/// The high-word form of [`Requantizer::apply`] on eight lanes.
#[derive(Clone, Copy)]
struct HighWord {
    multiplier: __m256i,
    round: __m256i,
    shift: __m128i,
}

impl HighWord {
    #[target_feature(enable = "avx2,popcnt")]
    #[inline]
    fn new(multiplier: i32, round: i32, shift: u32) -> Self {
        HighWord {
            multiplier: _mm256_set1_epi32(multiplier),
            round: _mm256_set1_epi32(round),
            shift: _mm_cvtsi32_si128(shift as i32),
        }
    }

    /// `(floor(P / 2^32) + round) >> shift`, `P = p + (p >> 63)`, `p = a m`.
    #[target_feature(enable = "avx2,popcnt")]
    #[inline]
    fn apply(&self, a: __m256i) -> __m256i {
        let zero = _mm256_setzero_si256();
        // P of the even and of the odd lanes' products.
        let p = [a, _mm256_srli_epi64::<32>(a)].map(|x| {
            let p = _mm256_mul_epi32(x, self.multiplier);
            _mm256_add_epi64(p, _mm256_cmpgt_epi64(zero, p))
        });
        let high = _mm256_blend_epi32::<0b1010_1010>(_mm256_srli_epi64::<32>(p[0]), p[1]);
        _mm256_sra_epi32(_mm256_add_epi32(high, self.round), self.shift)
    }
}

/// Either convolution (the layer's kind): the direct driver where it takes
/// the layer, else the panel driver.
#[target_feature(enable = "avx2,popcnt")]
fn conv_avx2(
    layer: &ConvLayer<'_>,
    input: &[u8],
    output: &mut [u8],
    layout: Option<&[Group]>,
) -> u64 {
    let direct_micro = |q: &[Word], o: Offsets<'_>, w: &[Group], acc: &mut Acc, c, l, h| {
        direct_micro(q, o, w, acc, c, l, h)
    };
    let requant = |r: &Requantizer, zp, a: &[i32; LANES], out: Out<'_>| requantize(r, zp, a, out);
    let micro = |x: &[Strip], w: &[Group], acc: &mut Acc, c| self::micro(x, w, acc, c);
    let direct = BAND_STORAGE.with(|cell| {
        let mut storage = cell.try_borrow_mut().ok()?;
        direct::run(
            layer,
            input,
            output,
            direct_micro,
            requant,
            layout,
            &mut *storage,
        )
    });
    direct.unwrap_or_else(|| panel_with(layer, input, output, micro, layout))
}

std::thread_local! {
    /// The direct driver's band storage, one per thread (128 KiB of
    /// thread-local storage, no heap), never cleared: a band writes every
    /// word it reads ([`direct`]'s memory section).
    static BAND_STORAGE: core::cell::RefCell<[Word; direct::BAND]> =
        const { core::cell::RefCell::new([[0; 2]; direct::BAND]) };
}

/// The 256-bit vectors of a strip: lanes 0 to 7, then 8 to 15.
const HALVES: usize = LANES / 8;

/// [`panel::micro`](crate::kernels::panel::micro) in AVX2 instructions: all
/// [`MR`] channels, or the first alone when it is the only one.
#[target_feature(enable = "avx2,popcnt")]
#[inline]
fn micro(x: &[Strip], w: &[Group], acc: &mut Acc, channels: usize) {
    if channels == 1 {
        block::<1>(x, w, acc)
    } else {
        block::<MR>(x, w, acc)
    }
}

/// The first `C` channels of [`micro`].
#[target_feature(enable = "avx2,popcnt")]
#[inline]
fn block<const C: usize>(x: &[Strip], w: &[Group], acc: &mut Acc) {
    products::<C, HALVES>(w, acc.as_flattened_mut(), |k| {
        // SAFETY: `x[k]` is `LANES` pairs of `i16`: `HALVES` times 32 bytes.
        let p = x[k].as_ptr().cast::<__m256i>();
        core::array::from_fn(|h| unsafe { _mm256_loadu_si256(p.add(h)) })
    })
}

/// [`direct::micro`] in AVX2 instructions: the first channel alone when it
/// is the only one, 8 lanes when 8 are asked for.
#[target_feature(enable = "avx2,popcnt")]
#[inline]
fn direct_micro(
    q: &[Word],
    offsets: Offsets<'_>,
    w: &[Group],
    acc: &mut Acc,
    channels: usize,
    lanes: usize,
    half: usize,
) {
    let half = if direct::checked_wide(q, offsets, channels, lanes, half) {
        8
    } else {
        half
    };
    let o = &offsets.get()[..w.len()];
    // The first lanes' words from `q0`, the second 8 lanes' from `q1`.
    let (q0, q1) = (q.as_ptr(), q[half..].as_ptr());
    // SAFETY (every load below): `products` asks for `k < w.len()`, the
    // length of `o`; 8 words from word `8 h` of `q0[o[k]]` (`h` below 8
    // when wide, else 0) and from `q1[o[k]]` are inside `q` (the
    // assertion).
    let load = |q: *const Word, k: usize, h: usize| unsafe {
        let o = usize::from(*o.get_unchecked(k));
        _mm256_loadu_si256(q.add(o).cast::<__m256i>().add(h))
    };
    let acc = acc.as_flattened_mut();
    match (channels == 1, lanes) {
        (true, WIDE) => products::<1, 8>(w, acc, |k| core::array::from_fn(|h| load(q0, k, h))),
        (true, 8) => products::<1, 1>(w, acc, |k| [load(q0, k, 0)]),
        (true, _) => products::<1, 2>(w, acc, |k| [load(q0, k, 0), load(q1, k, 0)]),
        (false, 8) => products::<MR, 1>(w, acc, |k| [load(q0, k, 0)]),
        (false, _) => products::<MR, 2>(w, acc, |k| [load(q0, k, 0), load(q1, k, 0)]),
    }
}

/// [`direct::requantize`] in AVX2 instructions where the requantization has
/// the high-word form ([`Requantizer::high_word`]); the portable one
/// otherwise.
#[target_feature(enable = "avx2,popcnt")]
#[inline]
fn requantize(r: &Requantizer, zp: i32, acc: &[i32; LANES], out: Out<'_>) -> u32 {
    let Some((multiplier, round, shift)) = r.high_word() else {
        return direct::requantize(r, zp, acc, out);
    };
    let high = HighWord::new(multiplier, round, shift);
    let zp = _mm256_set1_epi32(zp);
    let (lo, hi) = (_mm256_set1_epi32(-128), _mm256_set1_epi32(127));
    let mut clipped = 0;
    let halves: [__m256i; HALVES] = core::array::from_fn(|h| {
        // SAFETY: lanes 8 h .. 8 h + 8 of `acc`, 32 bytes.
        let a = unsafe { _mm256_loadu_si256(acc.as_ptr().add(8 * h).cast::<__m256i>()) };
        let v = _mm256_add_epi32(high.apply(a), zp);
        let c = _mm256_min_epi32(_mm256_max_epi32(v, lo), hi);
        let kept = _mm256_movemask_ps(_mm256_castsi256_ps(_mm256_cmpeq_epi32(v, c))) as u32;
        clipped |= (!kept & 0xFF) << (8 * h);
        c
    });
    // i32 -> i16 (the halves' 128-bit lanes interleaved, put back in
    // order) -> i8.
    let words = _mm256_permute4x64_epi64::<0b11_01_10_00>(_mm256_packs_epi32(halves[0], halves[1]));
    let bytes = _mm_packs_epi16(
        _mm256_castsi256_si128(words),
        _mm256_extracti128_si256::<1>(words),
    );
    match out {
        // SAFETY: 16 bytes into a 16-byte array.
        Out::Run(o) => unsafe { _mm_storeu_si128(o.as_mut_ptr().cast::<__m128i>(), bytes) },
        Out::Spaced(o) => {
            // The bytes in the even bytes of 32, the odd ones as they were.
            let zero = _mm_setzero_si128();
            let spread = _mm256_set_m128i(
                _mm_unpackhi_epi8(bytes, zero),
                _mm_unpacklo_epi8(bytes, zero),
            );
            let p = o.as_mut_ptr().cast::<__m256i>();
            // SAFETY: 32 bytes of a 32-byte array, read and written.
            unsafe {
                let kept = _mm256_loadu_si256(p);
                let even = _mm256_set1_epi16(0x00FF);
                _mm256_storeu_si256(p, _mm256_blendv_epi8(kept, spread, even));
            }
        }
    }
    clipped
}

/// The register block of `C` channels by `H` vectors of 8 lanes:
/// `acc[j LANES + lanes of h] += madd(x(k)[h], w[k][j])` over the words
/// `k` of `w` (`x` is called for `k < w.len()` only), in registers (`acc`: an [`Acc`] flattened, channel `j`'s
/// lanes from `j LANES`; one channel may have all of them).
#[target_feature(enable = "avx2,popcnt")]
#[inline]
fn products<const C: usize, const H: usize>(
    w: &[Group],
    acc: &mut [i32],
    x: impl Fn(usize) -> [__m256i; H],
) {
    assert!(
        (C - 1) * LANES + 8 * H <= acc.len(),
        "the block's accumulators"
    );
    let mut a = [[_mm256_set1_epi32(0); H]; C];
    for (j, aj) in a.iter_mut().enumerate() {
        for (h, v) in aj.iter_mut().enumerate() {
            // SAFETY: 8 `i32`s from `j LANES + 8 h`, inside `acc` (the
            // assertion): one unaligned load.
            *v = unsafe { _mm256_loadu_si256(acc.as_ptr().add(j * LANES + 8 * h).cast()) };
        }
    }
    for (k, ws) in w.iter().enumerate() {
        let xv = x(k);
        for (aj, &[w0, w1]) in a.iter_mut().zip(&ws[..C]) {
            // The pair as one word, `w0` in the low half (the memory order
            // of the strip's pairs).
            let wv = _mm256_set1_epi32((w0 as u16 as u32 | (w1 as u16 as u32) << 16) as i32);
            for (v, &xh) in aj.iter_mut().zip(&xv) {
                *v = _mm256_add_epi32(*v, _mm256_madd_epi16(xh, wv));
            }
        }
    }
    for (j, aj) in a.iter().enumerate() {
        for (h, &v) in aj.iter().enumerate() {
            // SAFETY: as the loads.
            unsafe { _mm256_storeu_si256(acc.as_mut_ptr().add(j * LANES + 8 * h).cast(), v) };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::generic::NormChannel;
    use crate::rng::SplitMix64;

    /// [`Norm8`] against the reference's normalisation of one value, for
    /// every int8 input of random channels of both requantization forms,
    /// both activations and betas of every size: the rounding of LeakyReLU
    /// and the saturation of the 64-bit form change an output byte only for
    /// rare values, so many channels are drawn (the conformance suite's
    /// layers reach neither).
    #[test]
    fn norm8_matches_the_reference_value_by_value() {
        if !detected() {
            std::eprintln!("skipped: this CPU has no AVX2");
            return;
        }
        let mut rng = SplitMix64::new(8);
        let (mut taken, mut clipped_seen, mut kept_seen) = (0, 0, 0);
        for i in 0..20_000 {
            let n = rng.range_i64(1, 1 << 16) as i32;
            let magnitude = rng.range_i64(1 << 30, (1 << 31) - 1);
            let nc = NormChannel {
                n,
                sum: rng.range_i64(-128 * n as i64, 127 * n as i64) as i32,
                multiplier: if i % 3 == 0 { -magnitude } else { magnitude } as i32,
                shift: rng.range_i64(0, 63) as i32,
                beta: (rng.next_u64() as i32) >> rng.range_i64(0, 31),
                activation: if i % 2 == 0 {
                    Activation::Relu
                } else {
                    Activation::LeakyRelu
                },
                zero_point: rng.range_i64(-128, 127),
            };
            let c = Channel::new(&nc);
            // SAFETY: the CPU has AVX2 (checked above).
            let Some(norm) = (unsafe { Norm8::new(&c) }) else {
                continue;
            };
            taken += 1;
            for q0 in (-128..128).step_by(8) {
                let mut bytes: [u8; 8] = core::array::from_fn(|i| (q0 + i as i32) as i8 as u8);
                let expected = bytes.map(|b| nc.apply(b));
                // SAFETY: as above.
                let clipped = unsafe { norm.bytes(&mut bytes) };
                for (i, &(out, clip)) in expected.iter().enumerate() {
                    let got = (bytes[i], clipped >> i & 1 == 1);
                    assert_eq!(got, (out, clip), "{nc:?}, input {}", q0 + i as i32);
                    (clipped_seen, kept_seen) =
                        (clipped_seen + clip as u32, kept_seen + !clip as u32);
                }
            }
        }
        // Most shifts have a vector form; both clipped and kept outputs seen.
        assert!(taken > 15_000, "{taken} channels in 8 lanes");
        assert!(clipped_seen > 0 && kept_seen > 0);
    }
}
