//! PNG panels of `host-sim relight`'s example frames ([`crate::data::relight`]): the
//! original, what the model sees of it (depth with its filled holes, normals, albedo,
//! shadows) and every relit condition.

use crate::data::image::RgbImage;
use crate::data::relight::{Condition, Frame, Relit, INPUT_GAMMA};
use crate::report::plot::Canvas;

/// Tiles are shrunk by a whole factor to at most this width.
const TILE_WIDTH: usize = 256;
/// Tiles per row.
const COLUMNS: usize = 6;

/// Box-shrinks `img` by the whole factor `f`.
fn shrink(img: &RgbImage, f: usize) -> RgbImage {
    let (w, h) = (img.width / f, img.height / f);
    let mut out = RgbImage::new(w, h);
    for y in 0..h {
        for x in 0..w {
            for c in 0..3 {
                let mut sum = 0u32;
                for yy in 0..f {
                    for xx in 0..f {
                        sum += u32::from(img.data[((y * f + yy) * img.width + x * f + xx) * 3 + c]);
                    }
                }
                out.data[(y * w + x) * 3 + c] = (sum / (f * f) as u32) as u8;
            }
        }
    }
    out
}

fn image(w: usize, h: usize, data: Vec<u8>) -> RgbImage {
    RgbImage {
        width: w,
        height: h,
        data,
    }
}

fn to_u8(x: f32) -> u8 {
    (255.0 * x.clamp(0.0, 1.0) + 0.5) as u8
}

/// The panel of one frame: original, depth (near bright; filled holes red), normals
/// (`(n + 1) / 2` as RGB), albedo (gamma-encoded), the shadowed fraction of the moving
/// lights and of the flashlight (white: lit), then each condition but `static`.
pub fn panel(frame: &Frame, relit: &Relit, conditions: &[Condition]) -> Canvas {
    let g = &frame.geometry;
    let (w, h) = (g.width, g.height);
    let mut tiles: Vec<(String, RgbImage)> = vec![("original".into(), frame.rgb.clone())];
    let mut sorted = g.inv_depth.clone();
    sorted.sort_by(f32::total_cmp);
    let (lo, hi) = (
        sorted[sorted.len() / 50],
        sorted[sorted.len() - 1 - sorted.len() / 50],
    );
    let depth = g
        .inv_depth
        .iter()
        .zip(&g.measured)
        .flat_map(|(&v, &m)| {
            let s = to_u8((v - lo) / (hi - lo).max(1e-6));
            if m {
                [s, s, s]
            } else {
                [200, 0, 0]
            }
        })
        .collect();
    tiles.push(("depth (red: filled)".into(), image(w, h, depth)));
    let normals = g
        .normals
        .iter()
        .flat_map(|n| n.map(|c| to_u8(0.5 * (c + 1.0))))
        .collect();
    tiles.push(("normals".into(), image(w, h, normals)));
    let albedo = frame
        .linear
        .albedo
        .iter()
        .map(|&a| to_u8(libm::powf(a, 1.0 / INPUT_GAMMA)))
        .collect();
    tiles.push(("albedo".into(), image(w, h, albedo)));
    for (name, s) in [
        ("shadows: local", &relit.local_shadow),
        ("shadows: flashlight", &relit.flash_shadow),
    ] {
        if let Some(s) = s {
            let data = s.iter().flat_map(|&v| [to_u8(1.0 - v); 3]).collect();
            tiles.push((name.into(), image(w, h, data)));
        }
    }
    for (c, img) in conditions.iter().zip(&relit.images) {
        if !c.is_identity() {
            tiles.push((c.name(), img.clone()));
        }
    }
    let f = w.div_ceil(TILE_WIDTH).max(1);
    let (tw, th) = (w / f, h / f);
    let (gap, caption) = (6usize, 14usize);
    let cols = COLUMNS.min(tiles.len());
    let rows = tiles.len().div_ceil(cols);
    let mut canvas = Canvas::new(gap + cols * (tw + gap), gap + rows * (th + caption + gap));
    for (k, (name, img)) in tiles.iter().enumerate() {
        let (x, y) = (
            gap + (k % cols) * (tw + gap),
            gap + (k / cols) * (th + caption + gap),
        );
        canvas.label(name, x as i32, (y + caption - 4) as i32);
        canvas.blit_rgb(&shrink(img, f), x, y + caption);
    }
    canvas
}
