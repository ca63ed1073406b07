//! The CAT at a working size larger than its input: the network runs on the frame averaged
//! down to its size, and its output is carried up to the working size by a guided filter
//! (the local linear model of He, Sun and Tang's guided filter, fitted at the network's
//! size and applied to the full-size frame).
//!
//! At the network's size, in every window of `(2 RADIUS + 1)^2` pixels, the CAT's output
//! `p` is fitted as an affine function of its input's gray `I`: `p = a I + b` in the least
//! squares sense with a ridge `EPS` on `a` (intensities in [0, 1]). The coefficients of
//! every window covering a pixel are averaged, sampled bilinearly at each full-size pixel,
//! and applied to the full-size gray there: `q = a I_full + b`. Where the light changes
//! smoothly the CAT's correction is carried over and the frame keeps its own detail,
//! which the network's small input loses: tracking the CAT's output at 256x192 instead of
//! its 128x96 (the README's "Results" give the figures). A change of light that is one
//! affine map of the intensities comes through to within rounding (tested: 2 of 255).

use crate::data::image::{bilinear, box_blur, GrayImage, RgbImage};

/// Half width of the fitting window, in pixels of the network's size.
pub const RADIUS: usize = 2;
/// Ridge on the local gain `a` (intensities in [0, 1]): flat windows, whose gain is not
/// determined, keep the CAT's mean there.
pub const EPS: f32 = 1e-4;

/// `rgb` averaged over blocks of `k x k` pixels (rounded); its size must be a multiple
/// of `k`, as [`scale`] checks.
pub fn downsample(rgb: &RgbImage, k: usize) -> RgbImage {
    let (w, h) = (rgb.width / k, rgb.height / k);
    let n = (k * k) as u32;
    let mut out = RgbImage::new(w, h);
    for (i, px) in out.data.chunks_exact_mut(3).enumerate() {
        let (x, y) = (i % w * k, i / w * k);
        for (c, v) in px.iter_mut().enumerate() {
            let s: u32 = (y..y + k)
                .flat_map(|yy| (x..x + k).map(move |xx| (yy * rgb.width + xx) * 3 + c))
                .map(|j| u32::from(rgb.data[j]))
                .sum();
            *v = ((s + n / 2) / n) as u8;
        }
    }
    out
}

/// The whole factor `k >= 1` by which `size` is the network's `net` size on both axes,
/// if it is one.
pub fn scale(size: (usize, usize), net: (usize, usize)) -> Option<usize> {
    let k = size.0 / net.0.max(1);
    (k >= 1 && size == (net.0 * k, net.1 * k)).then_some(k)
}

/// The CAT's output `target`, of the network's size, carried to `full`'s size along the
/// local affine maps from `guide` (the network input's gray, the size of `target`) to
/// `target`, applied to `full`.
pub fn upsample(full: &GrayImage, guide: &GrayImage, target: &GrayImage) -> GrayImage {
    let (w, h) = (guide.width, guide.height);
    let unit =
        |img: &GrayImage| -> Vec<f32> { img.data.iter().map(|&v| f32::from(v) / 255.0).collect() };
    let (i, p) = (unit(guide), unit(target));
    let mean = |v: &[f32]| box_blur(v, w, h, RADIUS);
    let products =
        |x: &[f32], y: &[f32]| -> Vec<f32> { x.iter().zip(y).map(|(a, b)| a * b).collect() };
    let (mi, mp) = (mean(&i), mean(&p));
    let (mii, mip) = (mean(&products(&i, &i)), mean(&products(&i, &p)));
    let mut a = vec![0.0f32; w * h];
    let mut b = vec![0.0f32; w * h];
    for k in 0..w * h {
        let var = mii[k] - mi[k] * mi[k];
        let cov = mip[k] - mi[k] * mp[k];
        a[k] = cov / (var + EPS);
        b[k] = mp[k] - a[k] * mi[k];
    }
    let (a, b) = (mean(&a), mean(&b));
    let (fw, fh) = (full.width, full.height);
    let (sx, sy) = (w as f32 / fw as f32, h as f32 / fh as f32);
    let mut out = GrayImage::new(fw, fh);
    for (j, q) in out.data.iter_mut().enumerate() {
        let x = (j % fw) as f32 + 0.5;
        let y = (j / fw) as f32 + 0.5;
        let (gx, gy) = (x * sx - 0.5, y * sy - 0.5);
        let v = bilinear(&a, w, h, gx, gy) * f32::from(full.data[j]) / 255.0
            + bilinear(&b, w, h, gx, gy);
        *q = (v * 255.0 + 0.5).clamp(0.0, 255.0) as u8;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A smooth full-size frame with texture on every scale.
    fn frame(w: usize, h: usize) -> RgbImage {
        let mut img = RgbImage::new(w, h);
        for (i, px) in img.data.chunks_exact_mut(3).enumerate() {
            let (x, y) = ((i % w) as f32, (i / w) as f32);
            let v = 128.0
                + 60.0 * (x * 0.21).sin() * (y * 0.13).cos()
                + 30.0 * (x * 0.05 + y * 0.03).sin();
            px.fill(v as u8);
        }
        img
    }

    #[test]
    fn sizes_that_are_whole_multiples_scale() {
        assert_eq!(scale((128, 96), (128, 96)), Some(1));
        assert_eq!(scale((256, 192), (128, 96)), Some(2));
        assert_eq!(scale((256, 96), (128, 96)), None);
        assert_eq!(scale((200, 150), (128, 96)), None);
        assert_eq!(scale((64, 48), (128, 96)), None);
    }

    #[test]
    fn an_affine_change_of_the_guide_comes_through_at_full_size() {
        let full = frame(64, 48);
        let low = downsample(&full, 2);
        let guide = low.to_gray();
        // The "CAT" darkens by half and lifts by 40: the full-size output must be the
        // same map of the full-size frame.
        let target = GrayImage {
            data: guide.data.iter().map(|&v| v / 2 + 40).collect(),
            ..guide.clone()
        };
        let out = upsample(&full.to_gray(), &guide, &target);
        assert_eq!((out.width, out.height), (64, 48));
        let worst = out
            .data
            .iter()
            .zip(&full.to_gray().data)
            .map(|(&q, &v)| (f32::from(q) - (f32::from(v) / 2.0 + 40.0)).abs())
            .fold(0.0, f32::max);
        assert!(worst <= 2.0, "worst difference {worst}");
        // And the identity keeps the full-size frame (its detail finer than the guide's).
        let same = upsample(&full.to_gray(), &guide, &guide);
        let worst = same
            .data
            .iter()
            .zip(&full.to_gray().data)
            .map(|(&q, &v)| (i32::from(q) - i32::from(v)).abs())
            .max()
            .unwrap();
        assert!(worst <= 2, "worst difference {worst}");
    }

    #[test]
    fn downsampling_averages_blocks() {
        let mut img = RgbImage::new(4, 2);
        img.data[..6].copy_from_slice(&[10, 20, 30, 11, 21, 31]);
        img.data[12..18].copy_from_slice(&[12, 22, 32, 13, 23, 33]);
        let d = downsample(&img, 2);
        assert_eq!((d.width, d.height), (2, 1));
        assert_eq!(&d.data[..3], &[12, 22, 32]); // (10 + 11 + 12 + 13 + 2) / 4
        assert_eq!(&d.data[3..], &[0, 0, 0]);
    }
}
