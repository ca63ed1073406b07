//! The Helium backend's register block defined in portable Rust: what the
//! inline assembly (`mve/asm.rs`) computes, run on every other target so
//! that the host tests check the backend's arithmetic.

use super::PIXELS;

/// The register block: for the two weight rows `w0`, `w1` (`taps` bytes
/// each, int8) and the patch `p` of four pixels (`[chunk][pixel][16]`,
/// int8, at least `taps` rounded up to 16 bytes for each pixel),
/// `acc[4 j + i] += sum over k < taps of p[pixel i, k] * w_j[k]`, each sum
/// modulo `2^32` as `VMLADAVA` adds.
///
/// ```
/// use cat_int8::kernels::mve::portable::block;
/// let mut p = [0u8; 64];
/// p[16 + 2] = 3; // pixel 1, tap 2
/// let (w0, w1) = ([0u8, 0, 5, 0], [0u8, 0, (-2i8) as u8, 0]);
/// let acc = block(&p, &w0, &w1, [10; 8]);
/// assert_eq!(acc, [10, 25, 10, 10, 10, 4, 10, 10]);
/// ```
///
/// # Panics
/// Unless `w0` and `w1` have the same length and `p` holds four pixels of it
/// rounded up to 16.
#[inline]
pub fn block(p: &[u8], w0: &[u8], w1: &[u8], acc: [i32; 8]) -> [i32; 8] {
    let taps = w0.len();
    assert!(w1.len() == taps && p.len() >= PIXELS * taps.next_multiple_of(16));
    let mut acc = acc;
    for (k, (&a, &b)) in w0.iter().zip(w1).enumerate() {
        let chunk = &p[(k / 16) * 16 * PIXELS + k % 16..];
        for i in 0..PIXELS {
            let x = chunk[16 * i] as i8 as i32;
            acc[i] = acc[i].wrapping_add(x * a as i8 as i32);
            acc[PIXELS + i] = acc[PIXELS + i].wrapping_add(x * b as i8 as i32);
        }
    }
    acc
}
