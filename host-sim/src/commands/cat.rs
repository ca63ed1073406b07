//! `host-sim cat`: runs a CAT on one image or a folder of PNGs (no training code needed:
//! the float reference and the int8 engine are `cat-int8`'s).
//!
//! Each image is resized to cover the network size and centre-cropped
//! ([`crate::data::preprocess::resize_to`]), converted to the network's input channels,
//! run through the model ([`crate::pipeline::cat`]), and written at the network size under
//! the same file name in `--out` (gray or RGB PNG, by the network's output channels).

use crate::data::image::{png_files, read_rgb, write_gray, write_rgb, GrayImage, RgbImage};
use crate::data::preprocess::resize_to;
use crate::pipeline::cat::{load_cat, planar_input, shipped};
use crate::progress::Progress;
use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// Options of `host-sim cat`.
#[derive(clap::Args, Debug, Clone)]
pub struct CatArgs {
    /// CAT model: a `.catf` or `.cat8` file, or a model folder (its `model.cat8`, what the
    /// board runs, else its `model.catf`).
    #[arg(long, default_value = shipped::DIR)]
    pub cat: PathBuf,
    /// A PNG image, or a folder of them.
    #[arg(long = "in")]
    pub input: PathBuf,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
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
    let v = png_files(input)?;
    if v.is_empty() {
        return Err(Error::format(input, None, "no PNG images found"));
    }
    Ok(v)
}

/// Runs `host-sim cat`; returns the files written.
///
/// # Errors
/// An unreadable model or image, or a failed write, naming the file.
pub fn run(a: &CatArgs) -> Result<Vec<PathBuf>> {
    let cat = load_cat(&a.cat)?;
    let c = cat.config();
    let files = inputs(&a.input)?;
    std::fs::create_dir_all(&a.out).map_err(|e| Error::io(&a.out, e))?;
    let (w, h) = cat.size();
    let plane = w * h;
    let mut engine = cat.engine()?;
    let mut input = Vec::new();
    let mut written = Vec::with_capacity(files.len());
    let bar = Progress::new("cat", files.len() as u64, a.quiet);
    for p in &files {
        planar_input(&resize_to(&read_rgb(p)?, (w, h))?, &c, &mut input)
            .map_err(|e| Error::format(p, None, e.to_string()))?;
        let out = engine.run(&input)?;
        let dst = a.out.join(p.file_name().unwrap_or_default());
        if c.out_channels == 1 {
            let g = GrayImage {
                width: w,
                height: h,
                data: out.to_vec(),
            };
            write_gray(&dst, &g)?;
        } else {
            let ch = |k: usize, i: usize| out[k.min(c.out_channels as usize - 1) * plane + i];
            let data = (0..plane)
                .flat_map(|i| (0..3).map(move |k| ch(k, i)))
                .collect();
            write_rgb(
                &dst,
                &RgbImage {
                    width: w,
                    height: h,
                    data,
                },
            )?;
        }
        written.push(dst);
        bar.inc(1);
    }
    bar.finish();
    println!(
        "cat: {} images through {} ({}x{}) into {}",
        written.len(),
        cat.source().display(),
        w,
        h,
        a.out.display()
    );
    Ok(written)
}
