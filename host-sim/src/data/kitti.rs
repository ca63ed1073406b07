//! KITTI odometry (Geiger et al. 2012): rectified grayscale stereo pairs, calibration and
//! poses, tracked with stereo disparity.
//!
//! # Layout (`kitti:ROOT/05`)
//! ```text
//! ROOT/sequences/05/image_0/000000.png   left camera, 8-bit gray
//! ROOT/sequences/05/image_1/000000.png   right camera, 8-bit gray
//! ROOT/sequences/05/calib.txt            `P0: 12 numbers` .. `P3:`, `Tr:` (3 x 4, row-major)
//! ROOT/sequences/05/times.txt            one timestamp (s) per frame
//! ROOT/poses/05.txt                      optional (sequences 00-10): 12 numbers per frame,
//!                                        the 3 x 4 camera-to-world pose of camera 0
//! ```
//! Frames are numbered `0..n` without gaps; `times.txt` and `poses/XX.txt` must have one
//! line per frame. `calib.txt` must have `P0` and `P1` (other keys are read if well
//! formed and otherwise ignored); the intrinsics are those of `P0`, the baseline is
//! `b = -P1[0,3] / P1[0,0]` (positive: camera 1 is to the right), and `P1` must have the
//! same intrinsics as `P0` (rectified pair).
//!
//! # Disparity
//! Each frame's disparity is computed by [`crate::data::stereo::disparity`] (OpenCV
//! `StereoBM` defaults) on the **full-resolution** pair, as the paper does for its keyframes,
//! and then mapped to the working size with the same resize-and-crop as the image
//! (nearest valid sample, never averaged) and scaled by the resize factor, so it is in
//! working-size pixels: `z = (fx_working * b) / d_working`. It is computed for every frame
//! (the tracker decides what becomes a keyframe only while tracking): about 0.08 s per
//! 1241 x 376 pair on one core in a release build, so a 2761-frame sequence (05) adds about
//! 4 minutes of single-core loading, spread over the cores by the parallel frame loader.
//!
//! # Affine conditions
//! The paper's synthetic lighting changes apply `I' = clamp(a I + b, 0, 1)` (intensities in
//! `[0, 1]`) to both images before matching: [`affine_condition`] names them.

use crate::data::camera::Camera;
use crate::data::image::{read_png, Decoded, GrayImage, RgbImage};
use crate::data::preprocess::Plan;
use crate::data::reader::{frame_entry, size_error, DepthKind, Opened, SequenceReader};
use crate::data::stereo::{disparity, StereoParams};
use crate::data::tum::Frame;
use crate::{Error, Pose, Result};
use nalgebra::{Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use std::path::{Path, PathBuf};

/// The paper's KITTI conditions: `clone` (the images as they are, where the map is made),
/// `light` and `dark` (see [`affine_condition`]).
pub const CONDITIONS: [&str; 3] = ["clone", "light", "dark"];

/// The sequence names under `root/sequences`, sorted.
///
/// # Errors
/// A missing `root/sequences` folder (listing what `root` holds); I/O errors naming it.
pub fn sequences(root: &Path) -> Result<Vec<String>> {
    let seqs = root.join("sequences");
    if !seqs.is_dir() {
        return Err(super::vkitti::missing_folder(
            "KITTI sequences",
            &seqs,
            root,
        ));
    }
    super::subfolders(&seqs)
}

/// The ground-truth file of sequence `seq` (`ROOT/poses/XX.txt`; only 00-10 have one).
pub fn poses_file(root: &Path, seq: &str) -> PathBuf {
    root.join("poses").join(format!("{seq}.txt"))
}

/// The paper's affine conditions: `clone` (1, 0), `light` (1.5, 0.1), `dark` (0.8, -0.2).
pub fn affine_condition(name: &str) -> Option<(f32, f32)> {
    match name {
        "clone" => Some((1.0, 0.0)),
        "light" => Some((1.5, 0.1)),
        "dark" => Some((0.8, -0.2)),
        _ => None,
    }
}

/// Applies `I' = clamp(a I + b, 0, 1)` to 8-bit intensities (rounded to nearest).
pub fn apply_affine(img: &mut GrayImage, gain: f32, bias: f32) {
    for v in &mut img.data {
        let x = (gain * f32::from(*v) / 255.0 + bias).clamp(0.0, 1.0);
        *v = (x * 255.0 + 0.5) as u8;
    }
}

/// The projection matrices of `calib.txt`.
#[derive(Clone, Debug, PartialEq)]
pub struct KittiCalib {
    /// `P0` .. `P3`, row-major 3 x 4 (`None` when absent; `P0` and `P1` are always there).
    pub p: [Option<[f64; 12]>; 4],
    /// `Tr` (velodyne to camera 0), when present.
    pub tr: Option<[f64; 12]>,
}

impl KittiCalib {
    /// Reads `calib.txt`.
    ///
    /// # Errors
    /// An unreadable file; a `Pn:`/`Tr:` line without exactly 12 finite numbers; a missing
    /// `P0` or `P1`; a non-positive focal length, differing `P0`/`P1` intrinsics or a
    /// non-positive baseline; each naming the file (and line).
    pub fn read(path: &Path) -> Result<KittiCalib> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let mut calib = KittiCalib {
            p: [None; 4],
            tr: None,
        };
        for (i, raw) in text.lines().enumerate() {
            let line = raw.trim();
            if line.is_empty() {
                continue;
            }
            let lineno = Some(i + 1);
            let Some((key, rest)) = line.split_once(':') else {
                return Err(Error::format(
                    path,
                    lineno,
                    "expected `KEY: numbers` (P0: .. P3:, Tr:)",
                ));
            };
            let slot = match key.trim() {
                "P0" => &mut calib.p[0],
                "P1" => &mut calib.p[1],
                "P2" => &mut calib.p[2],
                "P3" => &mut calib.p[3],
                "Tr" => &mut calib.tr,
                _ => continue,
            };
            let vals: Option<Vec<f64>> = rest
                .split_whitespace()
                .map(|s| s.parse::<f64>().ok().filter(|v| v.is_finite()))
                .collect();
            let vals = vals.ok_or_else(|| {
                Error::format(
                    path,
                    lineno,
                    format!("{}: values must be numbers", key.trim()),
                )
            })?;
            let arr: [f64; 12] = vals.as_slice().try_into().map_err(|_| {
                Error::format(
                    path,
                    lineno,
                    format!(
                        "{}: expected 12 numbers (3 x 4 row-major), found {}",
                        key.trim(),
                        vals.len()
                    ),
                )
            })?;
            *slot = Some(arr);
        }
        let (Some(p0), Some(p1)) = (calib.p[0], calib.p[1]) else {
            return Err(Error::format(
                path,
                None,
                "missing P0 or P1 (the left and right camera projections)",
            ));
        };
        if !(p0[0] > 0.0 && p0[5] > 0.0) {
            return Err(Error::format(
                path,
                None,
                "P0: focal lengths must be positive",
            ));
        }
        let same = [0, 2, 5, 6]
            .iter()
            .all(|&k| (p0[k] - p1[k]).abs() <= 1e-6 * p0[k].abs().max(1.0));
        if !same {
            return Err(Error::format(
                path,
                None,
                "P1 has other intrinsics than P0: the pair is not rectified",
            ));
        }
        if calib.baseline().is_nan() || calib.baseline() <= 0.0 {
            return Err(Error::format(
                path,
                None,
                format!(
                    "baseline -P1[0,3] / P1[0,0] = {} m must be positive",
                    calib.baseline()
                ),
            ));
        }
        Ok(calib)
    }

    fn p0(&self) -> [f64; 12] {
        self.p[0].unwrap_or_default()
    }

    /// The left camera's intrinsics (from `P0`, no distortion: the images are rectified).
    pub fn camera(&self) -> Camera {
        let p = self.p0();
        Camera::pinhole(p[0], p[5], p[2], p[6])
    }

    /// Stereo baseline (m): `-P1[0,3] / P1[0,0]`.
    pub fn baseline(&self) -> f64 {
        let p1 = self.p[1].unwrap_or_default();
        -p1[3] / p1[0]
    }
}

/// Reads `times.txt`: one non-decreasing timestamp (s) per line.
///
/// # Errors
/// Malformed or decreasing values, naming the file and line; an empty file.
pub fn read_times(path: &Path) -> Result<Vec<f64>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut out: Vec<f64> = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.is_empty() {
            continue;
        }
        let t: f64 = line
            .parse()
            .ok()
            .filter(|v: &f64| v.is_finite())
            .ok_or_else(|| Error::format(path, Some(i + 1), format!("bad timestamp {line:?}")))?;
        if out.last().is_some_and(|&p| t < p) {
            return Err(Error::format(
                path,
                Some(i + 1),
                "timestamps must not decrease",
            ));
        }
        out.push(t);
    }
    if out.is_empty() {
        return Err(Error::format(path, None, "no timestamps"));
    }
    Ok(out)
}

/// Reads a KITTI pose file: 12 numbers per line, the 3 x 4 camera-to-world matrix.
///
/// # Errors
/// A line without 12 finite numbers or whose 3 x 3 block is not a rotation, naming the
/// file and line.
pub fn read_poses(path: &Path) -> Result<Vec<Pose>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut out = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.is_empty() {
            continue;
        }
        let lineno = Some(i + 1);
        let vals: Option<Vec<f64>> = line
            .split_whitespace()
            .map(|s| s.parse::<f64>().ok().filter(|v| v.is_finite()))
            .collect();
        let v = vals
            .filter(|v| v.len() == 12)
            .ok_or_else(|| Error::format(path, lineno, "expected 12 numbers (3 x 4 row-major)"))?;
        let r = Matrix3::new(v[0], v[1], v[2], v[4], v[5], v[6], v[8], v[9], v[10]);
        let rot = checked_rotation(path, i + 1, &r)?;
        out.push(Pose::from_parts(
            Translation3::from(Vector3::new(v[3], v[7], v[11])),
            rot,
        ));
    }
    Ok(out)
}

/// The rotation nearest to `r` (as written in a file, to 6 or 7 digits), or an error naming
/// the file and line when `r` is not close to a rotation (`|R^T R - I| >= 1e-3` or a
/// reflection).
pub(crate) fn checked_rotation(
    path: &Path,
    line: usize,
    r: &Matrix3<f64>,
) -> Result<UnitQuaternion<f64>> {
    let err = (r.transpose() * r - Matrix3::identity()).abs().max();
    if err >= 1e-3 || r.determinant() <= 0.0 {
        return Err(Error::format(
            path,
            Some(line),
            format!("the 3 x 3 block is not a rotation (|R^T R - I| = {err:.2e})"),
        ));
    }
    Ok(UnitQuaternion::from_rotation_matrix(
        &Rotation3::from_matrix(r),
    ))
}

/// One stereo frame.
#[derive(Clone, Debug, PartialEq)]
pub struct KittiFrame {
    /// Time (s) from `times.txt`.
    pub t: f64,
    /// Left image (`image_0`).
    pub left: PathBuf,
    /// Right image (`image_1`).
    pub right: PathBuf,
    /// Camera 0 to world, when `poses/XX.txt` exists.
    pub gt: Option<Pose>,
}

/// An opened KITTI odometry sequence.
#[derive(Clone, Debug, PartialEq)]
pub struct KittiSequence {
    /// The sequence folder (`ROOT/sequences/XX`).
    pub dir: PathBuf,
    /// The calibration.
    pub calib: KittiCalib,
    /// Left camera intrinsics at the stored size (`size` set).
    pub camera: Camera,
    /// Stereo baseline (m).
    pub baseline: f64,
    /// Stored image size.
    pub size: (usize, usize),
    /// Frames in order.
    pub frames: Vec<KittiFrame>,
    /// The affine condition applied to both images, if any.
    pub affine: Option<(f32, f32)>,
    /// Block matching of the stereo pairs (OpenCV's defaults unless set).
    pub stereo: StereoParams,
}

/// Reads an 8-bit gray image (colour is converted to luma).
fn read_gray(path: &Path) -> Result<GrayImage> {
    match read_png(path)? {
        Decoded::Gray(g) => Ok(g),
        Decoded::Rgb(c) => Ok(c.to_gray()),
        Decoded::Gray16(_) => Err(Error::format(
            path,
            None,
            "expected an 8-bit gray image, found 16-bit",
        )),
    }
}

impl KittiSequence {
    /// Opens sequence `seq` under `root` (see the module docs).
    ///
    /// # Errors
    /// A missing sequence folder (listing the sequences that exist); missing or unreadable
    /// `calib.txt`, `times.txt`, images; counts that disagree; poses that do not parse;
    /// each naming the file.
    pub fn open(root: &Path, seq: &str, affine: Option<(f32, f32)>) -> Result<Self> {
        let seqs = root.join("sequences");
        let dir = seqs.join(seq);
        if !dir.is_dir() {
            return Err(super::vkitti::missing_folder("KITTI sequence", &dir, &seqs));
        }
        let calib = KittiCalib::read(&dir.join("calib.txt"))?;
        let times_path = dir.join("times.txt");
        let times = read_times(&times_path)?;
        let (left_dir, right_dir) = (dir.join("image_0"), dir.join("image_1"));
        let mut frames = Vec::with_capacity(times.len());
        for (i, &t) in times.iter().enumerate() {
            let name = format!("{i:06}.png");
            let (left, right) = (left_dir.join(&name), right_dir.join(&name));
            for p in [&left, &right] {
                if !p.is_file() {
                    return Err(Error::format(
                        p,
                        None,
                        format!(
                            "missing: {} lists {} frames",
                            times_path.display(),
                            times.len()
                        ),
                    ));
                }
            }
            frames.push(KittiFrame {
                t,
                left,
                right,
                gt: None,
            });
        }
        let extra = left_dir.join(format!("{:06}.png", times.len()));
        if extra.is_file() {
            return Err(Error::format(
                &times_path,
                None,
                format!(
                    "lists {} frames, but {} exists too",
                    times.len(),
                    extra.display()
                ),
            ));
        }
        let poses_path = poses_file(root, seq);
        if poses_path.exists() {
            let poses = read_poses(&poses_path)?;
            if poses.len() != frames.len() {
                return Err(Error::format(
                    &poses_path,
                    None,
                    format!(
                        "{} poses, but {} lists {} frames",
                        poses.len(),
                        times_path.display(),
                        frames.len()
                    ),
                ));
            }
            for (f, p) in frames.iter_mut().zip(poses) {
                f.gt = Some(p);
            }
        }
        let first = read_gray(&frames[0].left)?;
        let size = (first.width, first.height);
        let mut camera = calib.camera();
        camera.size = Some((size.0 as u32, size.1 as u32));
        let baseline = calib.baseline();
        Ok(KittiSequence {
            dir,
            calib,
            camera,
            baseline,
            size,
            frames,
            affine,
            stereo: StereoParams::default(),
        })
    }
}

impl SequenceReader for KittiSequence {
    fn opened(&self) -> Opened<'_> {
        Opened::new(&self.dir, &self.camera, self.size, self.frames.len())
    }

    /// The frame numbers `0..n`.
    fn frame_ids(&self) -> Vec<u64> {
        (0..self.frames.len() as u64).collect()
    }

    /// Loads frame `i`: the left image (as gray and replicated RGB) and the disparity in
    /// working-size pixels (see the module docs) by [`KittiSequence::stereo`], both
    /// preprocessed with `plan`.
    ///
    /// # Errors
    /// An index out of range; unreadable images, or images of another size, naming the file.
    fn load_with(&self, i: usize, plan: &Plan) -> Result<Frame> {
        let f = frame_entry(&self.frames, i, &self.dir)?;
        let mut left = read_gray(&f.left)?;
        let mut right = read_gray(&f.right)?;
        for (p, img) in [(&f.left, &left), (&f.right, &right)] {
            if (img.width, img.height) != self.size {
                return Err(size_error(p, (img.width, img.height), self.size));
            }
        }
        if let Some((a, b)) = self.affine {
            apply_affine(&mut left, a, b);
            apply_affine(&mut right, a, b);
        }
        let disp = disparity(&left, &right, &self.stereo)?;
        let rgb = RgbImage {
            width: left.width,
            height: left.height,
            data: left.data.iter().flat_map(|&v| [v, v, v]).collect(),
        };
        let scale = (plan.camera().fx / self.camera.fx) as f32;
        let depth: Vec<f32> = plan.depth(&disp)?.iter().map(|&d| d * scale).collect();
        Ok(Frame::new(f.t, plan.rgb(&rgb)?, depth, f.gt))
    }

    /// Disparity, with the working-size `fx` times the baseline.
    fn depth_kind(&self, plan: &Plan) -> DepthKind {
        DepthKind::Disparity {
            fx_baseline: (plan.camera().fx * self.baseline) as f32,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn affine_is_clamped() {
        let mut g = GrayImage {
            width: 4,
            height: 1,
            data: vec![0, 51, 200, 255],
        };
        apply_affine(&mut g, 0.8, -0.2);
        // 0.8 * 0.2 - 0.2 = -0.04 -> 0; 0.8 * 200/255 - 0.2 = 0.42745 -> 109.
        assert_eq!(g.data, vec![0, 0, 109, 153]);
        let mut g = GrayImage {
            width: 2,
            height: 1,
            data: vec![0, 200],
        };
        let (a, b) = affine_condition("light").unwrap();
        apply_affine(&mut g, a, b);
        assert_eq!(g.data, vec![26, 255]);
        assert_eq!(affine_condition("clone"), Some((1.0, 0.0)));
        assert_eq!(affine_condition("noon"), None);
    }
}
