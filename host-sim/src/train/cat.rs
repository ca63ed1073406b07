//! `host-sim cat`: runs a trained CAT on one image or a folder of PNGs.
//!
//! Each image is resized to cover the network size and centre-cropped
//! ([`crate::data::preprocess`]), converted to the network's input channels, run
//! through the model, and written at the network size under the same file name in
//! `--out` (gray or RGB PNG, by the network's output channels).

use super::data::{denormalise, load_frame, push_chw};
use super::store::ModelDir;
use super::trainer::infer;
use crate::data::image::{write_gray, write_rgb, GrayImage, RgbImage};
use crate::progress::Progress;
use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// `host-sim cat`: canonical appearance of images.
#[derive(clap::Args, Debug, Clone)]
pub struct CatArgs {
    /// Model folder (`net.json` and `model.bpk`, as written by `host-sim train`).
    #[arg(long)]
    pub model: PathBuf,
    /// A PNG image, or a folder of them.
    #[arg(long = "in")]
    pub input: PathBuf,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Compute device: `cpu`, or `cuda` / `cuda:N` (build with `--features cuda`).
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// The PNG files `input` names: itself, or the `*.png` of the folder, sorted.
///
/// # Errors
/// An unreadable folder, or no PNG at all.
pub fn inputs(input: &Path) -> Result<Vec<PathBuf>> {
    if input.is_file() {
        return Ok(vec![input.to_path_buf()]);
    }
    let mut v = Vec::new();
    for e in std::fs::read_dir(input).map_err(|e| Error::io(input, e))? {
        let p = e.map_err(|e| Error::io(input, e))?.path();
        if p.is_file() && p.extension().is_some_and(|x| x.eq_ignore_ascii_case("png")) {
            v.push(p);
        }
    }
    v.sort();
    if v.is_empty() {
        return Err(Error::format(input, None, "no PNG images found"));
    }
    Ok(v)
}

/// Runs `host-sim cat`.
///
/// # Errors
/// An unreadable model or image, or a failed write, naming the file.
pub fn run(a: &CatArgs) -> Result<()> {
    let device = super::device(&a.device)?;
    let (f, model) = ModelDir::new(&a.model).load(&device)?;
    let net = f.net;
    let files = inputs(&a.input)?;
    std::fs::create_dir_all(&a.out).map_err(|e| Error::io(&a.out, e))?;
    let (w, h) = (net.width, net.height);
    let bar = Progress::new("cat", files.len() as u64, a.quiet);
    for chunk in files.chunks(16) {
        let mut x = Vec::new();
        for p in chunk {
            push_chw(&mut x, &load_frame(p, (w, h), net.in_channels)?, 0, 0, w, h);
        }
        let out = infer(&model, x, chunk.len(), &net, &device);
        let plane = w * h;
        let c = net.out_channels;
        for (i, p) in chunk.iter().enumerate() {
            let img = &out[i * plane * c..(i + 1) * plane * c];
            let to8 = |v: f32| (denormalise(v) * 255.0 + 0.5) as u8;
            let dst = a.out.join(p.file_name().unwrap_or_default());
            if c == 1 {
                let g = GrayImage {
                    width: w,
                    height: h,
                    data: img.iter().map(|&v| to8(v)).collect(),
                };
                write_gray(&dst, &g)?;
            } else {
                let mut data = Vec::with_capacity(plane * 3);
                for k in 0..plane {
                    for ch in 0..3 {
                        data.push(to8(img[ch.min(c - 1) * plane + k]));
                    }
                }
                write_rgb(
                    &dst,
                    &RgbImage {
                        width: w,
                        height: h,
                        data,
                    },
                )?;
            }
            bar.inc(1);
        }
    }
    bar.finish();
    Ok(())
}
