//! Borrowed image views over caller buffers, checked once at construction,
//! with infallible accessors and bilinear sampling afterwards.

/// Errors constructing an image view.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum ImageError {
    /// Width or height is zero.
    Empty,
    /// `width * height` overflows `usize`.
    TooLarge {
        /// Width asked for.
        width: usize,
        /// Height asked for.
        height: usize,
    },
    /// The buffer does not hold `width * height` samples.
    WrongLength {
        /// Samples needed.
        expected: usize,
        /// Samples given.
        found: usize,
    },
}

impl core::fmt::Display for ImageError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ImageError::Empty => write!(f, "image has zero width or height"),
            ImageError::TooLarge { width, height } => {
                write!(f, "image size {width}x{height} overflows the address space")
            }
            ImageError::WrongLength { expected, found } => {
                write!(f, "image buffer has {found} samples, expected {expected}")
            }
        }
    }
}

impl core::error::Error for ImageError {}

/// A row-major image over a borrowed, tightly packed buffer.
#[derive(Clone, Copy, Debug)]
pub struct ImageView<'a, T> {
    data: &'a [T],
    width: usize,
    height: usize,
}

impl<'a, T: Copy> ImageView<'a, T> {
    /// A view of `data` as `width x height`.
    ///
    /// # Errors
    /// [`ImageError`] when the size is zero, `width * height` overflows, or the buffer
    /// length does not match.
    pub fn new(data: &'a [T], width: usize, height: usize) -> Result<Self, ImageError> {
        if width == 0 || height == 0 {
            return Err(ImageError::Empty);
        }
        let expected = width
            .checked_mul(height)
            .ok_or(ImageError::TooLarge { width, height })?;
        if data.len() != expected {
            return Err(ImageError::WrongLength {
                expected,
                found: data.len(),
            });
        }
        Ok(ImageView {
            data,
            width,
            height,
        })
    }

    /// A view whose size the crate has already established (debug-checked).
    pub(crate) fn new_trusted(data: &'a [T], width: usize, height: usize) -> Self {
        debug_assert!(width > 0 && height > 0 && data.len() == width * height);
        ImageView {
            data,
            width,
            height,
        }
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// The samples, row by row.
    pub fn data(&self) -> &'a [T] {
        self.data
    }

    /// Sample at `(x, y)`; coordinates are clamped into the image, so this never panics.
    pub fn get(&self, x: usize, y: usize) -> T {
        let x = x.min(self.width - 1);
        let y = y.min(self.height - 1);
        self.data[y * self.width + x]
    }
}

impl ImageView<'_, f32> {
    /// Bilinear interpolation at `(u, v)` (pixel-centre coordinates); `None` unless the
    /// 2x2 neighbourhood lies inside the image.
    // Always inlined: it is the inner loop of the solver.
    #[inline(always)]
    pub fn sample(&self, u: f32, v: f32) -> Option<f32> {
        let ([a, b, c, d], fx, fy) = self.neighbourhood(u, v)?;
        let top = a + fx * (b - a);
        let bottom = c + fx * (d - c);
        Some(top + fy * (bottom - top))
    }

    /// The 2x2 neighbourhood of `(u, v)`: with `x0, y0` the integer parts of `u, v`, the
    /// samples at `(x0, y0)`, `(x0 + 1, y0)`, `(x0, y0 + 1)` and `(x0 + 1, y0 + 1)`, and
    /// `(u - x0, v - y0)`; `None` unless it lies inside the image.
    #[inline(always)]
    pub fn neighbourhood(&self, u: f32, v: f32) -> Option<([f32; 4], f32, f32)> {
        if !(u >= 0.0 && v >= 0.0) {
            return None;
        }
        // The casts saturate (an infinite or huge coordinate gives usize::MAX), and the
        // sides are at least 1, so nothing here can overflow.
        let (x0, y0) = (u as usize, v as usize);
        if x0 >= self.width - 1 || y0 >= self.height - 1 {
            return None;
        }
        let i = y0 * self.width + x0;
        let d = self.data;
        Some((
            [d[i], d[i + 1], d[i + self.width], d[i + self.width + 1]],
            u - x0 as f32,
            v - y0 as f32,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checked_construction() {
        let buf = [0u8; 12];
        assert!(ImageView::new(&buf, 4, 3).is_ok());
        assert_eq!(
            ImageView::new(&buf, 5, 3).unwrap_err(),
            ImageError::WrongLength {
                expected: 15,
                found: 12
            }
        );
        assert_eq!(
            ImageView::new(&buf[..0], 0, 3).unwrap_err(),
            ImageError::Empty
        );
        // A size whose sample count overflows is an error, not a panic or a wrapped length.
        for (w, h) in [
            (usize::MAX, 2),
            (1 << (usize::BITS / 2), 1 << (usize::BITS / 2)),
        ] {
            assert_eq!(
                ImageView::new(&buf, w, h).unwrap_err(),
                ImageError::TooLarge {
                    width: w,
                    height: h
                }
            );
        }
    }

    #[test]
    fn bilinear_is_exact_on_planes_and_rejects_borders() {
        let mut buf = [0.0f32; 20];
        for y in 0..4 {
            for x in 0..5 {
                buf[y * 5 + x] = 2.0 * x as f32 + 3.0 * y as f32;
            }
        }
        let img = ImageView::new(&buf, 5, 4).unwrap();
        assert!((img.sample(1.25, 2.5).unwrap() - (2.5 + 7.5)).abs() < 1e-6);
        assert!(img.sample(3.99, 2.99).is_some());
        assert!(img.sample(4.0, 1.0).is_none());
        assert!(img.sample(-0.01, 1.0).is_none());
        assert!(img.sample(f32::NAN, 1.0).is_none());
        for huge in [f32::INFINITY, f32::MAX, 1e30, 4.0] {
            assert!(img.sample(huge, 1.0).is_none() && img.sample(1.0, huge).is_none());
        }
        assert!(img.sample(f32::NEG_INFINITY, 1.0).is_none());
        assert_eq!(img.get(100, 100), buf[19]);
    }
}
