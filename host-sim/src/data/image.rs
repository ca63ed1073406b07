//! Images on the host: owned buffers, PNG reading and writing with checks that name the file.

use crate::{Error, Result};
use std::fs::File;
use std::io::{BufReader, BufWriter};
use std::path::{Path, PathBuf};

/// An owned, row-major image with `C` interleaved channels of `T`.
#[derive(Clone, Debug, PartialEq)]
pub struct Image<T, const C: usize> {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `width * height * C` samples, row by row.
    pub data: Vec<T>,
}

/// 8-bit RGB.
pub type RgbImage = Image<u8, 3>;
/// 8-bit grayscale.
pub type GrayImage = Image<u8, 1>;
/// 16-bit depth as stored in TUM-layout PNGs (value / depth scale = metres, 0 = no measurement).
pub type DepthImage = Image<u16, 1>;

impl<T: Copy + Default, const C: usize> Image<T, C> {
    /// A zero-filled image.
    pub fn new(width: usize, height: usize) -> Self {
        Image {
            width,
            height,
            data: vec![T::default(); width * height * C],
        }
    }

    /// The `C` samples of pixel `(x, y)`.
    pub fn pixel(&self, x: usize, y: usize) -> &[T] {
        let i = (y * self.width + x) * C;
        &self.data[i..i + C]
    }
}

/// The luma of one RGB pixel with the ITU-R BT.601 weights, rounded: how every colour image
/// (a frame, an RGB CAT's output) becomes the tracker's gray.
pub fn luma(r: u8, g: u8, b: u8) -> u8 {
    let y = 0.299 * r as f32 + 0.587 * g as f32 + 0.114 * b as f32;
    (y + 0.5).min(255.0) as u8
}

impl RgbImage {
    /// Luma in [0, 255] with the ITU-R BT.601 weights, rounded ([`luma`]).
    pub fn to_gray(&self) -> GrayImage {
        let data = self
            .data
            .chunks_exact(3)
            .map(|p| luma(p[0], p[1], p[2]))
            .collect();
        GrayImage {
            width: self.width,
            height: self.height,
            data,
        }
    }
}

/// Separable box filter of half width `r`, clamped at the borders (running sums).
pub(crate) fn box_blur(src: &[f32], w: usize, h: usize, r: usize) -> Vec<f32> {
    let line = |get: &dyn Fn(usize) -> f32, len: usize, out: &mut dyn FnMut(usize, f32)| {
        let mut prefix = Vec::with_capacity(len + 1);
        prefix.push(0.0f64);
        for k in 0..len {
            let last = prefix[k];
            prefix.push(last + f64::from(get(k)));
        }
        for k in 0..len {
            let (a, b) = (k.saturating_sub(r), (k + r + 1).min(len));
            out(k, ((prefix[b] - prefix[a]) / (b - a) as f64) as f32);
        }
    };
    let mut tmp = vec![0.0f32; src.len()];
    for y in 0..h {
        line(&|x| src[y * w + x], w, &mut |x, v| tmp[y * w + x] = v);
    }
    let mut out = vec![0.0f32; src.len()];
    for x in 0..w {
        line(&|y| tmp[y * w + x], h, &mut |y, v| out[y * w + x] = v);
    }
    out
}

/// Bilinear sample of `img` (`w x h`) at `(x, y)`, clamped to the image.
pub(crate) fn bilinear(img: &[f32], w: usize, h: usize, x: f32, y: f32) -> f32 {
    let x = x.clamp(0.0, (w - 1) as f32);
    let y = y.clamp(0.0, (h - 1) as f32);
    let (x0, y0) = (x as usize, y as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (x - x0 as f32, y - y0 as f32);
    let p = |xx: usize, yy: usize| img[yy * w + xx];
    (1.0 - fy) * ((1.0 - fx) * p(x0, y0) + fx * p(x1, y0))
        + fy * ((1.0 - fx) * p(x0, y1) + fx * p(x1, y1))
}

/// What a PNG file held.
#[derive(Clone, Debug, PartialEq)]
pub enum Decoded {
    /// 8-bit RGB (RGBA and palette images are converted, alpha dropped).
    Rgb(RgbImage),
    /// 8-bit gray.
    Gray(GrayImage),
    /// 16-bit gray.
    Gray16(DepthImage),
}

/// The `*.png` files of folder `dir` (any case), sorted by name.
///
/// # Errors
/// An unreadable folder, naming it.
pub fn png_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut v = Vec::new();
    for e in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
        let p = e.map_err(|e| Error::io(dir, e))?.path();
        if p.is_file() && p.extension().is_some_and(|x| x.eq_ignore_ascii_case("png")) {
            v.push(p);
        }
    }
    v.sort();
    Ok(v)
}

/// Largest width or height (px) of an image file this program decodes when the size it
/// should have is not known (the datasets' largest frames are KITTI's 1241 x 376).
pub const MAX_IMAGE_SIDE: usize = 8192;
/// Largest number of pixels of an image file this program decodes when the size it should
/// have is not known: 16 M (64 MB as 8-bit RGBA).
pub const MAX_IMAGE_PIXELS: usize = 1 << 24;

/// Checks the size `(w, h)` an image file's header declares, before anything is
/// allocated for it: `expect`, the size the file must have, when it is known; else within
/// [`MAX_IMAGE_SIDE`] and [`MAX_IMAGE_PIXELS`].
///
/// # Errors
/// [`Error::Format`] naming the file and both sizes.
pub fn check_declared_size(
    path: &Path,
    (w, h): (usize, usize),
    expect: Option<(usize, usize)>,
) -> Result<()> {
    match expect {
        Some(size) if (w, h) != size => Err(crate::data::reader::size_error(path, (w, h), size)),
        Some(_) => Ok(()),
        None if w == 0 || h == 0 => Err(Error::format(path, None, "image of zero size")),
        None if w > MAX_IMAGE_SIDE || h > MAX_IMAGE_SIDE || w * h > MAX_IMAGE_PIXELS => {
            Err(Error::format(
                path,
                None,
                format!(
                    "image declares {w}x{h}, beyond the {MAX_IMAGE_SIDE} px per side and \
                     {MAX_IMAGE_PIXELS} pixels this program decodes"
                ),
            ))
        }
        None => Ok(()),
    }
}

/// Reads any 8-bit gray/RGB(A)/palette or 16-bit gray PNG, of at most the documented
/// caps ([`check_declared_size`]).
///
/// # Errors
/// I/O errors and undecodable or unsupported files, naming the file.
pub fn read_png(path: &Path) -> Result<Decoded> {
    read_png_sized(path, None)
}

/// As [`read_png`], with the size the file must have when `expect` gives it: the header
/// is checked against it before the pixels are allocated.
///
/// # Errors
/// As [`read_png`]; a file of another size.
pub fn read_png_sized(path: &Path, expect: Option<(usize, usize)>) -> Result<Decoded> {
    let file = File::open(path).map_err(|e| Error::io(path, e))?;
    let mut dec = png::Decoder::new(BufReader::new(file));
    dec.set_transformations(png::Transformations::EXPAND);
    let mut reader = dec
        .read_info()
        .map_err(|e| Error::format(path, None, format!("not a readable PNG: {e}")))?;
    let declared = (reader.info().width as usize, reader.info().height as usize);
    check_declared_size(path, declared, expect)?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| Error::format(path, None, "PNG too large"))?;
    let mut buf = vec![0u8; size];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| Error::format(path, None, format!("corrupt PNG data: {e}")))?;
    buf.truncate(info.buffer_size());
    let (w, h) = (info.width as usize, info.height as usize);
    use png::{BitDepth, ColorType};
    match (info.color_type, info.bit_depth) {
        (ColorType::Grayscale, BitDepth::Eight) => Ok(Decoded::Gray(GrayImage {
            width: w,
            height: h,
            data: buf,
        })),
        (ColorType::Grayscale, BitDepth::Sixteen) => Ok(Decoded::Gray16(DepthImage {
            width: w,
            height: h,
            data: buf
                .chunks_exact(2)
                .map(|b| u16::from_be_bytes([b[0], b[1]]))
                .collect(),
        })),
        (ColorType::Rgb, BitDepth::Eight) => Ok(Decoded::Rgb(RgbImage {
            width: w,
            height: h,
            data: buf,
        })),
        (ColorType::Rgba, BitDepth::Eight) => Ok(Decoded::Rgb(RgbImage {
            width: w,
            height: h,
            data: buf
                .chunks_exact(4)
                .flat_map(|p| [p[0], p[1], p[2]])
                .collect(),
        })),
        (ColorType::GrayscaleAlpha, BitDepth::Eight) => Ok(Decoded::Gray(GrayImage {
            width: w,
            height: h,
            data: buf.chunks_exact(2).map(|p| p[0]).collect(),
        })),
        (c, d) => Err(Error::format(
            path,
            None,
            format!("unsupported PNG type {c:?} at {d:?} bits"),
        )),
    }
}

/// Reads an 8-bit colour or gray PNG as RGB (gray is replicated).
///
/// # Errors
/// As [`read_png`], and a 16-bit file is rejected as the wrong bit depth.
pub fn read_rgb(path: &Path) -> Result<RgbImage> {
    read_rgb_sized(path, None)
}

/// As [`read_rgb`], of the size `expect` when given ([`read_png_sized`]).
///
/// # Errors
/// As [`read_rgb`]; a file of another size.
pub fn read_rgb_sized(path: &Path, expect: Option<(usize, usize)>) -> Result<RgbImage> {
    match read_png_sized(path, expect)? {
        Decoded::Rgb(img) => Ok(img),
        Decoded::Gray(g) => Ok(RgbImage {
            width: g.width,
            height: g.height,
            data: g.data.iter().flat_map(|&v| [v, v, v]).collect(),
        }),
        Decoded::Gray16(_) => Err(Error::format(
            path,
            None,
            "expected an 8-bit colour image, found 16-bit gray",
        )),
    }
}

/// Reads a 16-bit depth PNG.
///
/// # Errors
/// As [`read_png`], and an 8-bit file is rejected as the wrong bit depth.
pub fn read_depth(path: &Path) -> Result<DepthImage> {
    read_depth_sized(path, None)
}

/// As [`read_depth`], of the size `expect` when given ([`read_png_sized`]).
///
/// # Errors
/// As [`read_depth`]; a file of another size.
pub fn read_depth_sized(path: &Path, expect: Option<(usize, usize)>) -> Result<DepthImage> {
    match read_png_sized(path, expect)? {
        Decoded::Gray16(d) => Ok(d),
        _ => Err(Error::format(
            path,
            None,
            "expected a 16-bit gray depth image, found 8-bit",
        )),
    }
}

fn write_png(
    path: &Path,
    w: usize,
    h: usize,
    color: png::ColorType,
    depth: png::BitDepth,
    bytes: &[u8],
) -> Result<()> {
    let file = File::create(path).map_err(|e| Error::io(path, e))?;
    let mut enc = png::Encoder::new(BufWriter::new(file), w as u32, h as u32);
    enc.set_color(color);
    enc.set_depth(depth);
    enc.set_compression(png::Compression::Fast);
    let to_err =
        |e: png::EncodingError| Error::format(path, None, format!("PNG encoding failed: {e}"));
    let mut writer = enc.write_header().map_err(to_err)?;
    writer.write_image_data(bytes).map_err(to_err)?;
    writer.finish().map_err(to_err)
}

/// Writes an 8-bit RGB PNG.
///
/// # Errors
/// I/O and encoding errors naming the file.
pub fn write_rgb(path: &Path, img: &RgbImage) -> Result<()> {
    write_png(
        path,
        img.width,
        img.height,
        png::ColorType::Rgb,
        png::BitDepth::Eight,
        &img.data,
    )
}

/// Writes an 8-bit gray PNG.
///
/// # Errors
/// I/O and encoding errors naming the file.
pub fn write_gray(path: &Path, img: &GrayImage) -> Result<()> {
    write_png(
        path,
        img.width,
        img.height,
        png::ColorType::Grayscale,
        png::BitDepth::Eight,
        &img.data,
    )
}

/// Writes a 16-bit gray PNG (big-endian samples, as PNG requires).
///
/// # Errors
/// I/O and encoding errors naming the file.
pub fn write_depth(path: &Path, img: &DepthImage) -> Result<()> {
    let bytes: Vec<u8> = img.data.iter().flat_map(|v| v.to_be_bytes()).collect();
    write_png(
        path,
        img.width,
        img.height,
        png::ColorType::Grayscale,
        png::BitDepth::Sixteen,
        &bytes,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_round_trip_and_bit_depth_checks() {
        let dir = std::env::temp_dir().join(format!("host-sim-img-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut rgb = RgbImage::new(5, 3);
        for (i, v) in rgb.data.iter_mut().enumerate() {
            *v = (i * 7) as u8;
        }
        let mut depth = DepthImage::new(5, 3);
        for (i, v) in depth.data.iter_mut().enumerate() {
            *v = (i * 4001) as u16;
        }
        let (pr, pd) = (dir.join("c.png"), dir.join("d.png"));
        write_rgb(&pr, &rgb).unwrap();
        write_depth(&pd, &depth).unwrap();
        assert_eq!(read_rgb(&pr).unwrap(), rgb);
        assert_eq!(read_depth(&pd).unwrap(), depth);
        assert!(read_depth(&pr).unwrap_err().to_string().contains("16-bit"));
        assert!(read_rgb(&pd).unwrap_err().to_string().contains("8-bit"));
        std::fs::write(&pr, b"\x89PNG\r\n\x1a\nbroken").unwrap();
        let e = read_rgb(&pr).unwrap_err().to_string();
        assert!(e.contains("c.png"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
