//! Small PNG plots for the reports: line plots with axes, ticks and a legend, and image
//! panels. Drawing goes through `embedded-graphics` (lines, text in its built-in bitmap
//! fonts) onto an in-memory RGB canvas, so no system font or plotting stack is needed.

use crate::data::image::{write_rgb, GrayImage, RgbImage};
use crate::Result;
use embedded_graphics::mono_font::ascii::{FONT_6X10, FONT_7X13_BOLD};
use embedded_graphics::mono_font::MonoTextStyle;
use embedded_graphics::pixelcolor::Rgb888;
use embedded_graphics::prelude::*;
use embedded_graphics::primitives::{Line, PrimitiveStyle, Rectangle};
use embedded_graphics::text::{Alignment, Text};
use std::path::Path;

/// An RGB canvas that `embedded-graphics` can draw on.
pub struct Canvas {
    /// The pixels.
    pub image: RgbImage,
}

impl Canvas {
    /// A white canvas.
    pub fn new(width: usize, height: usize) -> Canvas {
        let mut image = RgbImage::new(width, height);
        image.data.fill(255);
        Canvas { image }
    }

    /// Copies a gray image to `(x, y)`, clipped to the canvas.
    pub fn blit_gray(&mut self, img: &GrayImage, x: usize, y: usize) {
        for yy in 0..img.height {
            for xx in 0..img.width {
                let (cx, cy) = (x + xx, y + yy);
                if cx < self.image.width && cy < self.image.height {
                    let v = img.data[yy * img.width + xx];
                    let i = (cy * self.image.width + cx) * 3;
                    self.image.data[i..i + 3].copy_from_slice(&[v, v, v]);
                }
            }
        }
    }

    /// Copies an RGB image to `(x, y)`, clipped to the canvas.
    pub fn blit_rgb(&mut self, img: &RgbImage, x: usize, y: usize) {
        let w = img.width.min(self.image.width.saturating_sub(x));
        for yy in 0..img.height.min(self.image.height.saturating_sub(y)) {
            let src = &img.data[yy * img.width * 3..(yy * img.width + w) * 3];
            let dst = ((y + yy) * self.image.width + x) * 3;
            self.image.data[dst..dst + w * 3].copy_from_slice(src);
        }
    }

    /// Writes `s` in the small font, its baseline at `y`, starting at `x`.
    pub fn label(&mut self, s: &str, x: i32, y: i32) {
        self.text(s, x, y, Alignment::Left, false);
    }

    /// Writes the canvas as a PNG.
    ///
    /// # Errors
    /// I/O errors naming the file.
    pub fn save(&self, path: &Path) -> Result<()> {
        write_rgb(path, &self.image)
    }

    fn text(&mut self, s: &str, x: i32, y: i32, align: Alignment, bold: bool) {
        let style = if bold {
            MonoTextStyle::new(&FONT_7X13_BOLD, Rgb888::BLACK)
        } else {
            MonoTextStyle::new(&FONT_6X10, Rgb888::BLACK)
        };
        let _ = Text::with_alignment(s, Point::new(x, y), style, align).draw(self);
    }

    fn line(&mut self, a: (i32, i32), b: (i32, i32), color: Rgb888, width: u32) {
        let _ = Line::new(Point::new(a.0, a.1), Point::new(b.0, b.1))
            .into_styled(PrimitiveStyle::with_stroke(color, width))
            .draw(self);
    }
}

impl OriginDimensions for Canvas {
    fn size(&self) -> Size {
        Size::new(self.image.width as u32, self.image.height as u32)
    }
}

impl DrawTarget for Canvas {
    type Color = Rgb888;
    type Error = core::convert::Infallible;

    fn draw_iter<I: IntoIterator<Item = Pixel<Rgb888>>>(
        &mut self,
        pixels: I,
    ) -> core::result::Result<(), Self::Error> {
        for Pixel(p, c) in pixels {
            if p.x >= 0
                && p.y >= 0
                && (p.x as usize) < self.image.width
                && (p.y as usize) < self.image.height
            {
                let i = (p.y as usize * self.image.width + p.x as usize) * 3;
                self.image.data[i..i + 3].copy_from_slice(&[c.r(), c.g(), c.b()]);
            }
        }
        Ok(())
    }
}

/// One curve of a plot.
#[derive(Clone, Debug)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// Line colour.
    pub color: [u8; 3],
    /// Points in data units; `NaN` breaks the line.
    pub points: Vec<(f64, f64)>,
    /// Draw the points as square markers instead of a line.
    pub markers: bool,
    /// x positions marked by ticks in the series' colour in its own lane under the plot
    /// area (for example the frames a run lost).
    pub marks: Vec<f64>,
}

impl Series {
    /// A line through `points`.
    pub fn line(label: &str, color: [u8; 3], points: Vec<(f64, f64)>) -> Series {
        Series {
            label: label.into(),
            color,
            points,
            markers: false,
            marks: Vec::new(),
        }
    }
}

/// Distinct colours for up to eight series.
pub const PALETTE: [[u8; 3]; 8] = [
    [0, 0, 0],
    [214, 39, 40],
    [31, 119, 180],
    [44, 160, 44],
    [255, 127, 14],
    [148, 103, 189],
    [140, 86, 75],
    [23, 190, 207],
];

fn nice_step(range: f64) -> f64 {
    let raw = range / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    let norm = raw / mag;
    let step = if norm < 1.5 {
        1.0
    } else if norm < 3.5 {
        2.0
    } else if norm < 7.5 {
        5.0
    } else {
        10.0
    };
    step * mag
}

fn label(v: f64, step: f64) -> String {
    let decimals = (-step.log10().floor()).max(0.0) as usize;
    format!("{v:.decimals$}")
}

/// Draws a line plot. With `equal_aspect`, one unit is as long on both axes (for
/// trajectories seen from above).
pub fn line_plot(
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
    equal_aspect: bool,
    width: usize,
    height: usize,
) -> Canvas {
    let mut c = Canvas::new(width, height);
    // One 4-pixel lane of ticks per series with marks, under the plot area.
    let lanes: Vec<usize> = (0..series.len())
        .filter(|&k| !series[k].marks.is_empty())
        .collect();
    let lane_h = 4i32;
    let (left, right, top) = (60i32, 20i32, 30i32);
    let bottom = 45 + lane_h * lanes.len() as i32;
    let (pw, ph) = (width as i32 - left - right, height as i32 - top - bottom);
    let finite = series
        .iter()
        .flat_map(|s| {
            s.points
                .iter()
                .copied()
                .chain(s.marks.iter().map(|&x| (x, f64::NAN)))
        })
        .filter(|(x, _)| x.is_finite());
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for (x, y) in finite {
        x0 = x0.min(x);
        x1 = x1.max(x);
        if y.is_finite() {
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    }
    if !y0.is_finite() {
        (y0, y1) = (0.0, 1.0);
    }
    if !x0.is_finite() {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    let pad = |a: f64, b: f64| {
        let r = (b - a).max(1e-9);
        (a - 0.05 * r, b + 0.05 * r)
    };
    (x0, x1) = pad(x0, x1);
    (y0, y1) = pad(y0, y1);
    if equal_aspect {
        let sx = (x1 - x0) / pw as f64;
        let sy = (y1 - y0) / ph as f64;
        let s = sx.max(sy);
        let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        (x0, x1) = (cx - s * pw as f64 / 2.0, cx + s * pw as f64 / 2.0);
        (y0, y1) = (cy - s * ph as f64 / 2.0, cy + s * ph as f64 / 2.0);
    }
    let px = |x: f64| left + ((x - x0) / (x1 - x0) * pw as f64).round() as i32;
    let py = |y: f64| top + ph - ((y - y0) / (y1 - y0) * ph as f64).round() as i32;
    let grid = Rgb888::new(225, 225, 225);
    // The tick labels go under the lanes.
    let under = lane_h * lanes.len() as i32;
    let (sx, sy) = (nice_step(x1 - x0), nice_step(y1 - y0));
    let mut v = (x0 / sx).ceil() * sx;
    while v <= x1 {
        c.line((px(v), top), (px(v), top + ph), grid, 1);
        c.text(
            &label(v, sx),
            px(v),
            top + ph + under + 13,
            Alignment::Center,
            false,
        );
        v += sx;
    }
    let mut v = (y0 / sy).ceil() * sy;
    while v <= y1 {
        c.line((left, py(v)), (left + pw, py(v)), grid, 1);
        c.text(&label(v, sy), left - 4, py(v) + 3, Alignment::Right, false);
        v += sy;
    }
    let _ = Rectangle::new(Point::new(left, top), Size::new(pw as u32, ph as u32))
        .into_styled(PrimitiveStyle::with_stroke(Rgb888::BLACK, 1))
        .draw(&mut c);
    for s in series {
        let color = Rgb888::new(s.color[0], s.color[1], s.color[2]);
        if s.markers {
            for &(x, y) in s
                .points
                .iter()
                .filter(|(x, y)| x.is_finite() && y.is_finite())
            {
                let _ = Rectangle::new(Point::new(px(x) - 3, py(y) - 3), Size::new(7, 7))
                    .into_styled(PrimitiveStyle::with_stroke(color, 2))
                    .draw(&mut c);
            }
        } else {
            for w in s.points.windows(2) {
                let ((ax, ay), (bx, by)) = (w[0], w[1]);
                if [ax, ay, bx, by].iter().all(|v| v.is_finite()) {
                    c.line((px(ax), py(ay)), (px(bx), py(by)), color, 2);
                }
            }
        }
    }
    for (lane, &k) in lanes.iter().enumerate() {
        let s = &series[k];
        let color = Rgb888::new(s.color[0], s.color[1], s.color[2]);
        let y = top + ph + 1 + lane_h * lane as i32;
        for &x in s.marks.iter().filter(|x| x.is_finite()) {
            c.line((px(x), y), (px(x), y + lane_h - 2), color, 1);
        }
    }
    c.text(title, width as i32 / 2, 18, Alignment::Center, true);
    c.text(
        x_label,
        left + pw / 2,
        height as i32 - 8,
        Alignment::Center,
        false,
    );
    c.text(y_label, 4, top - 8, Alignment::Left, false);
    // Legend, top right inside the plot.
    for (k, s) in series.iter().enumerate() {
        let y = top + 14 + 12 * k as i32;
        let color = Rgb888::new(s.color[0], s.color[1], s.color[2]);
        c.line((left + pw - 150, y - 3), (left + pw - 130, y - 3), color, 2);
        c.text(&s.label, left + pw - 125, y, Alignment::Left, false);
    }
    c
}

/// A grid of gray images with a caption above each column and one at the left of each row.
pub fn image_panel(columns: &[&str], rows: &[(String, Vec<GrayImage>)]) -> Canvas {
    let (iw, ih) = rows
        .iter()
        .flat_map(|(_, imgs)| imgs.iter())
        .fold((1, 1), |(w, h), i| (w.max(i.width), h.max(i.height)));
    let (left, top, gap) = (110usize, 24usize, 6usize);
    let width = left + columns.len() * (iw + gap);
    let height = top + rows.len() * (ih + gap);
    let mut c = Canvas::new(width, height);
    for (k, name) in columns.iter().enumerate() {
        c.text(
            name,
            (left + k * (iw + gap) + iw / 2) as i32,
            16,
            Alignment::Center,
            true,
        );
    }
    for (r, (name, imgs)) in rows.iter().enumerate() {
        let y = top + r * (ih + gap);
        c.text(name, 6, (y + ih / 2) as i32, Alignment::Left, false);
        for (k, img) in imgs.iter().enumerate() {
            c.blit_gray(img, left + k * (iw + gap), y);
        }
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plot_draws_series_in_their_colours() {
        let s = Series::line(
            "a",
            [214, 39, 40],
            vec![(0.0, 0.0), (1.0, 1.0), (f64::NAN, 0.0), (2.0, 0.5)],
        );
        let c = line_plot("t", "x", "y", &[s], true, 300, 200);
        let red = c
            .image
            .data
            .chunks_exact(3)
            .filter(|p| p == &[214, 39, 40])
            .count();
        assert!(red > 100, "only {red} red pixels");
        assert_eq!(c.image.width, 300);
    }

    /// Marks go in a lane under the plot area; markers draw squares, not a line.
    #[test]
    fn marks_and_markers_are_drawn() {
        let blue = [31, 119, 180];
        let count = |c: &Canvas, rows: std::ops::Range<usize>| {
            rows.map(|y| {
                (0..c.image.width)
                    .filter(|x| {
                        let i = (y * c.image.width + x) * 3;
                        c.image.data[i..i + 3] == blue
                    })
                    .count()
            })
            .sum::<usize>()
        };
        let mut s = Series::line("a", blue, vec![(0.0, 0.0), (10.0, 1.0)]);
        let plain = line_plot("t", "x", "y", std::slice::from_ref(&s), false, 300, 200);
        s.marks = vec![2.0, 5.0, 7.0];
        let marked = line_plot("t", "x", "y", std::slice::from_ref(&s), false, 300, 200);
        // With one lane the plot area's frame is at row 150 and the lane's ticks in rows
        // 152 to 154: three ticks of three pixels, and nothing else of the series there.
        assert_eq!(count(&marked, 151..156), 3 * 3);
        s.marks.clear();
        s.markers = true;
        let boxes = line_plot("t", "x", "y", &[s], false, 300, 200);
        assert!(count(&boxes, 0..200) < count(&plain, 0..200));
        assert!(count(&boxes, 0..200) > 20);
    }

    #[test]
    fn ticks_are_round_numbers() {
        assert_eq!(nice_step(10.0), 2.0);
        assert_eq!(nice_step(0.9), 0.2);
        assert_eq!(label(0.25, 0.05), "0.25");
    }
}
