//! Activation statistics and the choice of a quantization range.

use std::vec::Vec;

/// Number of histogram bins per tensor.
pub const BINS: usize = 2048;

/// Running minimum and maximum of a tensor over the calibration frames.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MinMax {
    /// Smallest value seen.
    pub min: f64,
    /// Largest value seen.
    pub max: f64,
}

impl Default for MinMax {
    fn default() -> Self {
        Self {
            min: f64::INFINITY,
            max: f64::NEG_INFINITY,
        }
    }
}

impl MinMax {
    /// Takes `values` into account.
    pub fn add(&mut self, values: &[f32]) {
        for &v in values {
            let v = v as f64;
            if v < self.min {
                self.min = v;
            }
            if v > self.max {
                self.max = v;
            }
        }
    }

    /// The range widened to contain 0 (so that 0, the padding, is exact).
    pub fn with_zero(&self) -> (f64, f64) {
        if self.min > self.max {
            return (0.0, 0.0);
        }
        (self.min.min(0.0), self.max.max(0.0))
    }
}

/// A histogram over a fixed range `[lo, hi]` with [`BINS`] bins.
#[derive(Clone, Debug, PartialEq)]
pub struct Histogram {
    lo: f64,
    hi: f64,
    counts: Vec<u64>,
    total: u64,
}

impl Histogram {
    /// An empty histogram of `[lo, hi]` (`lo <= 0 <= hi`).
    pub fn new(lo: f64, hi: f64) -> Self {
        Self {
            lo,
            hi,
            counts: std::vec![0; BINS],
            total: 0,
        }
    }

    fn width(&self) -> f64 {
        (self.hi - self.lo) / BINS as f64
    }

    /// Adds `values` (values outside the range go to the end bins).
    pub fn add(&mut self, values: &[f32]) {
        let w = self.width();
        if w <= 0.0 {
            self.counts[0] += values.len() as u64;
            self.total += values.len() as u64;
            return;
        }
        for &v in values {
            let i = ((v as f64 - self.lo) / w).floor();
            let i = if i < 0.0 {
                0
            } else if i >= BINS as f64 {
                BINS - 1
            } else {
                i as usize
            };
            self.counts[i] += 1;
        }
        self.total += values.len() as u64;
    }

    /// The value below which a fraction `q` of the samples lie, interpolated
    /// linearly inside the bin.
    pub fn quantile(&self, q: f64) -> f64 {
        let target = q * self.total as f64;
        let w = self.width();
        let mut below = 0.0;
        for (i, &c) in self.counts.iter().enumerate() {
            let c = c as f64;
            if below + c >= target && c > 0.0 {
                let f = ((target - below) / c).clamp(0.0, 1.0);
                return self.lo + (i as f64 + f) * w;
            }
            below += c;
        }
        self.hi
    }

    /// Expected squared quantization error of the samples for the int8
    /// quantization of `[lo, hi]`: clipping error for samples outside the
    /// representable range, `step^2 / 12` for those inside.
    pub fn quantization_mse(&self, lo: f64, hi: f64) -> f64 {
        let (scale, zero_point) = affine(lo, hi);
        let min = scale * (-128.0 - zero_point as f64);
        let max = scale * (127.0 - zero_point as f64);
        let w = self.width();
        let inside = scale * scale / 12.0;
        let mut error = 0.0;
        for (i, &c) in self.counts.iter().enumerate() {
            if c == 0 {
                continue;
            }
            let v = self.lo + (i as f64 + 0.5) * w;
            let e = if v < min {
                (min - v) * (min - v)
            } else if v > max {
                (v - max) * (v - max)
            } else {
                inside
            };
            error += c as f64 * e;
        }
        error / self.total.max(1) as f64
    }

    /// The range `alpha * [lo, hi]`, `alpha` in `0.01, 0.02, ..., 1`, with the
    /// smallest [`Histogram::quantization_mse`].
    pub fn mse_range(&self) -> (f64, f64) {
        let mut best = (self.lo, self.hi);
        let mut best_error = f64::INFINITY;
        for k in 1..=100 {
            let alpha = k as f64 / 100.0;
            let (lo, hi) = (alpha * self.lo, alpha * self.hi);
            let e = self.quantization_mse(lo, hi);
            if e < best_error {
                best_error = e;
                best = (lo, hi);
            }
        }
        best
    }
}

/// Scale and zero point of the int8 quantization of `[lo, hi]` (widened to
/// contain 0): `real = scale * (q - zero_point)`, `q` in `[-128, 127]`.
pub fn affine(lo: f64, hi: f64) -> (f64, i32) {
    let lo = lo.min(0.0);
    let mut hi = hi.max(0.0);
    if !(hi - lo).is_finite() || hi - lo <= 1e-9 {
        // A tensor that is always zero: any scale is exact.
        hi = lo + 1.0;
    }
    let scale = (hi - lo) / 255.0;
    let zero_point = libm::round(-128.0 - lo / scale).clamp(-128.0, 127.0) as i32;
    (scale, zero_point)
}
