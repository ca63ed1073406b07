//! Virtual KITTI (Gaidon et al. 2016) 1.3.1 and 2.0: colour, depth ground truth and camera
//! poses of the synthetic driving sequences, in their published layouts.
//!
//! # Virtual KITTI 1.3.1 (`vkitti:ROOT/0001/clone`)
//! ```text
//! ROOT/vkitti_1.3.1_rgb/{seq}/{cond}/00000.png          8-bit RGB, 1242 x 375
//! ROOT/vkitti_1.3.1_depthgt/{seq}/{cond}/00000.png      16-bit gray, depth in centimetres
//! ROOT/vkitti_1.3.1_extrinsicsgt/{seq}_{cond}.txt       camera poses
//! ```
//! The extrinsics file has one header line (`frame r1,1 r1,2 r1,3 t1 r2,1 ... t3 0 0 0 1`)
//! and then one line per frame: the frame number and the 16 entries of the 4 x 4
//! **world-to-camera** matrix, row by row. The reader inverts it into the camera-to-world
//! ground truth. Intrinsics are fixed: fx = fy = 725.0, cx = 620.5, cy = 187.0 at
//! 1242 x 375 ([`V1_CAMERA`]); `--camera` overrides them.
//!
//! # Virtual KITTI 2.0 (`vkitti:ROOT/Scene01/clone`)
//! ```text
//! ROOT/{Scene}/{cond}/frames/rgb/Camera_0/rgb_00000.jpg      JPEG colour
//! ROOT/{Scene}/{cond}/frames/depth/Camera_0/depth_00000.png  16-bit gray, centimetres
//! ROOT/{Scene}/{cond}/intrinsic.txt   `frame cameraID K[0,0] K[1,1] K[0,2] K[1,2]`
//! ROOT/{Scene}/{cond}/extrinsic.txt   `frame cameraID r1,1 r1,2 r1,3 t1 ... 0 0 0 1`
//! ```
//! (the `rgb`, `depth` and `textgt` archives extracted into one folder). Both text files
//! have one header line, then a line per frame and camera; only `cameraID` 0 (the left
//! camera) is used. Assumed as for 1.3.1, and stated here because it could not be checked
//! against a download: the extrinsic matrix is world to camera, row-major; the intrinsics
//! of camera 0 are the same on every line (a change is an error); colour frames are JPEG
//! (decoded by `zune-jpeg`, its portable scalar code, so the pixels are the same on every
//! platform), and PNG colour frames are accepted as well.
//!
//! # Common to both
//! - Depth: `value / 100` metres. Values at or beyond [`MAX_DEPTH_CM`] (200 m; the far
//!   plane is stored as 65535 = 655.35 m, the sky) are invalid (0), as is 0.
//! - Time: frame number / [`FRAME_RATE_HZ`] seconds.
//! - Every frame with a pose must have its colour and depth image and vice versa; a missing
//!   file, a malformed line, a non-rotation matrix or a missing condition folder is an
//!   error naming the file (and line), listing the conditions that exist where one is missing.

use crate::data::camera::Camera;
use crate::data::image::{read_depth, read_rgb, RgbImage};
use crate::data::kitti::checked_rotation;
use crate::data::preprocess::Plan;
use crate::data::reader::{frame_entry, size_error, Opened, SequenceReader};
use crate::data::tum::Frame;
use crate::{Error, Pose, Result};
use nalgebra::{Matrix3, Translation3, Vector3};
use std::path::{Path, PathBuf};

/// Frame rate of both versions (Hz).
pub const FRAME_RATE_HZ: f64 = 10.0;
/// Depth PNG values at or beyond this (centimetres, = 200 m) are invalid.
pub const MAX_DEPTH_CM: u16 = 20_000;
/// The fixed Virtual KITTI 1.3.1 intrinsics: fx = fy = 725, cx 620.5, cy 187 at 1242 x 375.
pub const V1_CAMERA: Camera = Camera {
    fx: 725.0,
    fy: 725.0,
    cx: 620.5,
    cy: 187.0,
    distortion: None,
    size: Some((1242, 375)),
    depth_scale: 100.0,
};

/// Which published layout a dataset root has.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Version {
    /// Virtual KITTI 1.3.1.
    V1,
    /// Virtual KITTI 2.0.
    V2,
}

/// One frame of a sequence.
#[derive(Clone, Debug, PartialEq)]
pub struct VkittiFrame {
    /// Frame number.
    pub id: u32,
    /// Time (s): `id / FRAME_RATE_HZ`.
    pub t: f64,
    /// Colour image.
    pub rgb: PathBuf,
    /// Depth image (centimetres).
    pub depth: PathBuf,
    /// Camera to world.
    pub gt: Pose,
}

/// An opened sequence in one condition.
#[derive(Clone, Debug, PartialEq)]
pub struct VkittiSequence {
    /// The layout.
    pub version: Version,
    /// The folder the colour frames are in.
    pub dir: PathBuf,
    /// Intrinsics of the stored images (`size` set).
    pub camera: Camera,
    /// Stored image size.
    pub size: (usize, usize),
    /// Frames in order.
    pub frames: Vec<VkittiFrame>,
}

/// Metres of a depth PNG value (0 = invalid).
pub fn depth_metres(cm: u16) -> f32 {
    if cm == 0 || cm >= MAX_DEPTH_CM {
        0.0
    } else {
        f32::from(cm) / 100.0
    }
}

/// A usage error for a missing `dir`, listing the folders that `listing` does hold.
pub(crate) fn missing_folder(what: &str, dir: &Path, listing: &Path) -> Error {
    Error::Usage(format!(
        "{}: no such {what} folder; {} has: {}",
        dir.display(),
        listing.display(),
        super::holds(listing)
    ))
}

/// The sequences under a Virtual KITTI root with their condition folders, each sorted by
/// name: 1.3.1 when `root/vkitti_1.3.1_rgb` exists (`vkitti_1.3.1_rgb/SEQ/COND`), else 2.0
/// (`SCENE/COND/frames`). Sequences without a condition are left out.
///
/// # Errors
/// [`Error::Usage`] when `root` is not a folder; I/O errors naming the folder.
pub fn sequences(root: &Path) -> Result<Vec<(String, Vec<String>)>> {
    if !root.is_dir() {
        return Err(Error::Usage(format!(
            "{}: no such Virtual KITTI root folder",
            root.display()
        )));
    }
    let v1 = root.join("vkitti_1.3.1_rgb");
    let (base, is_condition): (PathBuf, fn(&Path) -> bool) = if v1.is_dir() {
        (v1, |_| true)
    } else {
        (root.to_path_buf(), |dir| dir.join("frames").is_dir())
    };
    let mut out = Vec::new();
    for seq in super::subfolders(&base)? {
        let dir = base.join(&seq);
        let conds: Vec<String> = super::subfolders(&dir)?
            .into_iter()
            .filter(|c| is_condition(&dir.join(c)))
            .collect();
        if !conds.is_empty() {
            out.push((seq, conds));
        }
    }
    Ok(out)
}

/// Frame numbers of the files `{prefix}{digits}.{ext}` in `dir`, increasing.
fn numbered_files(dir: &Path, prefix: &str, ext: &str) -> Result<Vec<u32>> {
    let mut ids = Vec::new();
    for e in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
        let e = e.map_err(|e| Error::io(dir, e))?;
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(stem) = name
            .strip_prefix(prefix)
            .and_then(|s| s.strip_suffix(ext))
            .and_then(|s| s.strip_suffix('.'))
        else {
            continue;
        };
        if !stem.is_empty() && stem.bytes().all(|b| b.is_ascii_digit()) {
            if let Ok(id) = stem.parse::<u32>() {
                ids.push(id);
            }
        }
    }
    ids.sort_unstable();
    Ok(ids)
}

/// A 4 x 4 world-to-camera matrix (row-major) as a camera-to-world pose.
fn invert_extrinsic(path: &Path, line: usize, m: &[f64]) -> Result<Pose> {
    let bottom = [m[12], m[13], m[14], m[15]];
    if bottom
        .iter()
        .zip([0.0, 0.0, 0.0, 1.0])
        .any(|(a, b)| (a - b).abs() > 1e-6)
    {
        return Err(Error::format(
            path,
            Some(line),
            format!("last matrix row must be 0 0 0 1, found {bottom:?}"),
        ));
    }
    let r = Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
    let t = Vector3::new(m[3], m[7], m[11]);
    let rot = checked_rotation(path, line, &r)?.inverse();
    Ok(Pose::from_parts(Translation3::from(-(rot * t)), rot))
}

/// One data line of a Virtual KITTI text file.
struct Row {
    line: usize,
    ints: Vec<u32>,
    vals: Vec<f64>,
}

/// Parses a header-plus-rows text file: each row `lead` leading integers then `n` numbers.
fn read_rows(path: &Path, header_start: &str, lead: usize, n: usize) -> Result<Vec<Row>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    match lines.next() {
        Some((_, l)) if l.trim_start().starts_with(header_start) => {}
        Some((i, _)) => {
            return Err(Error::format(
                path,
                Some(i + 1),
                format!("expected the header line `{header_start} ...`"),
            ))
        }
        None => return Err(Error::format(path, None, "empty file")),
    }
    let mut rows = Vec::new();
    for (i, l) in lines {
        let lineno = i + 1;
        let fields: Vec<&str> = l.split_whitespace().collect();
        if fields.len() != lead + n {
            return Err(Error::format(
                path,
                Some(lineno),
                format!("expected {} numbers, found {}", lead + n, fields.len()),
            ));
        }
        let ints: Option<Vec<u32>> = fields[..lead].iter().map(|s| s.parse().ok()).collect();
        let ints = ints.ok_or_else(|| {
            Error::format(
                path,
                Some(lineno),
                "frame and camera numbers must be integers",
            )
        })?;
        let vals: Option<Vec<f64>> = fields[lead..]
            .iter()
            .map(|s| s.parse::<f64>().ok().filter(|v| v.is_finite()))
            .collect();
        let vals =
            vals.ok_or_else(|| Error::format(path, Some(lineno), "values must be finite numbers"))?;
        rows.push(Row {
            line: lineno,
            ints,
            vals,
        });
    }
    Ok(rows)
}

/// Reads a Virtual KITTI 1.3.1 extrinsics file: `(frame, camera-to-world)` per line.
///
/// # Errors
/// A missing header, malformed lines, frame numbers that do not increase, matrices that are
/// not rigid transforms, each naming the file and line.
pub fn read_extrinsics_v1(path: &Path) -> Result<Vec<(u32, Pose)>> {
    let rows = read_rows(path, "frame", 1, 16)?;
    poses_of(path, rows.into_iter().map(|r| (r.line, r.ints[0], r.vals)))
}

/// Reads a Virtual KITTI 2.0 `extrinsic.txt`: `(frame, camera-to-world)` of camera 0.
///
/// # Errors
/// As [`read_extrinsics_v1`].
pub fn read_extrinsics_v2(path: &Path) -> Result<Vec<(u32, Pose)>> {
    let rows = read_rows(path, "frame", 2, 16)?;
    poses_of(
        path,
        rows.into_iter()
            .filter(|r| r.ints[1] == 0)
            .map(|r| (r.line, r.ints[0], r.vals)),
    )
}

fn poses_of(
    path: &Path,
    rows: impl Iterator<Item = (usize, u32, Vec<f64>)>,
) -> Result<Vec<(u32, Pose)>> {
    let mut out: Vec<(u32, Pose)> = Vec::new();
    for (line, frame, v) in rows {
        if out.last().is_some_and(|(f, _)| frame <= *f) {
            return Err(Error::format(
                path,
                Some(line),
                "frame numbers must increase",
            ));
        }
        out.push((frame, invert_extrinsic(path, line, &v)?));
    }
    if out.is_empty() {
        return Err(Error::format(path, None, "no poses"));
    }
    Ok(out)
}

/// Reads a Virtual KITTI 2.0 `intrinsic.txt`: the intrinsics of camera 0.
///
/// # Errors
/// Malformed lines, non-positive focal lengths, intrinsics that change between frames,
/// naming the file and line.
pub fn read_intrinsics_v2(path: &Path) -> Result<Camera> {
    let rows = read_rows(path, "frame", 2, 4)?;
    let mut cam: Option<[f64; 4]> = None;
    for Row { line, ints, vals } in rows {
        if ints[1] != 0 {
            continue;
        }
        let k = [vals[0], vals[1], vals[2], vals[3]];
        if !(k[0] > 0.0 && k[1] > 0.0) {
            return Err(Error::format(
                path,
                Some(line),
                "focal lengths must be positive",
            ));
        }
        match cam {
            None => cam = Some(k),
            Some(c)
                if c.iter()
                    .zip(&k)
                    .all(|(a, b)| (a - b).abs() <= 1e-6 * a.abs().max(1.0)) => {}
            Some(c) => {
                return Err(Error::format(
                    path,
                    Some(line),
                    format!("camera 0 intrinsics change from {c:?} to {k:?}: not supported"),
                ))
            }
        }
    }
    let [fx, fy, cx, cy] =
        cam.ok_or_else(|| Error::format(path, None, "no intrinsics for camera 0"))?;
    Ok(Camera {
        depth_scale: 100.0,
        ..Camera::pinhole(fx, fy, cx, cy)
    })
}

/// Decodes a JPEG file to RGB.
///
/// # Errors
/// I/O errors and undecodable files, naming the file.
pub fn read_jpeg(path: &Path) -> Result<RgbImage> {
    use zune_jpeg::zune_core::bytestream::ZCursor;
    use zune_jpeg::zune_core::colorspace::ColorSpace;
    use zune_jpeg::zune_core::options::DecoderOptions;
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let opts = DecoderOptions::default().jpeg_set_out_colorspace(ColorSpace::RGB);
    let mut dec = zune_jpeg::JpegDecoder::new_with_options(ZCursor::new(&bytes), opts);
    let data = dec
        .decode()
        .map_err(|e| Error::format(path, None, format!("not a readable JPEG: {e:?}")))?;
    let info = dec
        .info()
        .ok_or_else(|| Error::format(path, None, "JPEG without a frame header"))?;
    let (w, h) = (usize::from(info.width), usize::from(info.height));
    if data.len() != w * h * 3 {
        return Err(Error::format(
            path,
            None,
            format!("JPEG decoded to {} bytes, expected {w}x{h}x3", data.len()),
        ));
    }
    Ok(RgbImage {
        width: w,
        height: h,
        data,
    })
}

/// Reads a colour frame: JPEG by extension (`.jpg`, `.jpeg`), else PNG.
fn read_colour(path: &Path) -> Result<RgbImage> {
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase());
    match ext.as_deref() {
        Some("jpg" | "jpeg") => read_jpeg(path),
        _ => read_rgb(path),
    }
}

impl VkittiSequence {
    /// Opens sequence `seq` in condition `cond` under `root`, detecting the version: 1.3.1
    /// when `root/vkitti_1.3.1_rgb` exists, else 2.0. `camera` overrides the intrinsics.
    ///
    /// # Errors
    /// A missing sequence or condition folder (listing what exists); missing images,
    /// extrinsics or intrinsics; malformed files; frames of a wrong size; each naming the file.
    pub fn open(root: &Path, seq: &str, cond: &str, camera: Option<Camera>) -> Result<Self> {
        let v1_rgb = root.join("vkitti_1.3.1_rgb");
        if v1_rgb.is_dir() {
            Self::open_v1(root, seq, cond, camera)
        } else if root.join(seq).is_dir() {
            Self::open_v2(root, seq, cond, camera)
        } else {
            Err(Error::Usage(format!(
                "{}: not a Virtual KITTI root: expected {} (1.3.1) or {} (2.0); {} has: {}",
                root.display(),
                v1_rgb.join(seq).join(cond).display(),
                root.join(seq).join(cond).join("frames").display(),
                root.display(),
                super::holds(root)
            )))
        }
    }

    fn open_v1(root: &Path, seq: &str, cond: &str, camera: Option<Camera>) -> Result<Self> {
        let seq_dir = root.join("vkitti_1.3.1_rgb").join(seq);
        if !seq_dir.is_dir() {
            return Err(missing_folder(
                "sequence",
                &seq_dir,
                &root.join("vkitti_1.3.1_rgb"),
            ));
        }
        let rgb_dir = seq_dir.join(cond);
        if !rgb_dir.is_dir() {
            return Err(missing_folder("condition", &rgb_dir, &seq_dir));
        }
        let depth_dir = root.join("vkitti_1.3.1_depthgt").join(seq).join(cond);
        let ext = root
            .join("vkitti_1.3.1_extrinsicsgt")
            .join(format!("{seq}_{cond}.txt"));
        let poses = read_extrinsics_v1(&ext)?;
        let name = |id: u32| format!("{id:05}.png");
        let ids = numbered_files(&rgb_dir, "", "png")?;
        let frames = Self::frames(&ext, &poses, &ids, &rgb_dir, |id| {
            (rgb_dir.join(name(id)), depth_dir.join(name(id)))
        })?;
        Self::finish(Version::V1, rgb_dir, camera.unwrap_or(V1_CAMERA), frames)
    }

    fn open_v2(root: &Path, seq: &str, cond: &str, camera: Option<Camera>) -> Result<Self> {
        let seq_dir = root.join(seq);
        let cond_dir = seq_dir.join(cond);
        if !cond_dir.is_dir() {
            return Err(missing_folder("condition", &cond_dir, &seq_dir));
        }
        let rgb_dir = cond_dir.join("frames/rgb/Camera_0");
        let depth_dir = cond_dir.join("frames/depth/Camera_0");
        if !rgb_dir.is_dir() {
            return Err(missing_folder("colour", &rgb_dir, &cond_dir.join("frames")));
        }
        let ext = cond_dir.join("extrinsic.txt");
        let poses = read_extrinsics_v2(&ext)?;
        let camera = match camera {
            Some(c) => c,
            None => read_intrinsics_v2(&cond_dir.join("intrinsic.txt"))?,
        };
        let jpg = numbered_files(&rgb_dir, "rgb_", "jpg")?;
        let (ids, ext_name) = if jpg.is_empty() {
            (numbered_files(&rgb_dir, "rgb_", "png")?, "png")
        } else {
            (jpg, "jpg")
        };
        let frames = Self::frames(&ext, &poses, &ids, &rgb_dir, |id| {
            (
                rgb_dir.join(format!("rgb_{id:05}.{ext_name}")),
                depth_dir.join(format!("depth_{id:05}.png")),
            )
        })?;
        Self::finish(Version::V2, rgb_dir, camera, frames)
    }

    /// Joins poses and images: each pose needs both images, each colour image a pose.
    fn frames(
        ext: &Path,
        poses: &[(u32, Pose)],
        ids: &[u32],
        rgb_dir: &Path,
        paths: impl Fn(u32) -> (PathBuf, PathBuf),
    ) -> Result<Vec<VkittiFrame>> {
        if ids.is_empty() {
            return Err(Error::format(
                rgb_dir,
                None,
                "no colour frames in this folder",
            ));
        }
        let mut frames = Vec::with_capacity(poses.len());
        for &(id, gt) in poses {
            let (rgb, depth) = paths(id);
            for p in [&rgb, &depth] {
                if !p.is_file() {
                    return Err(Error::format(
                        p,
                        None,
                        format!("missing: frame {id} has a pose in {}", ext.display()),
                    ));
                }
            }
            frames.push(VkittiFrame {
                id,
                t: f64::from(id) / FRAME_RATE_HZ,
                rgb,
                depth,
                gt,
            });
        }
        if let Some(&id) = ids
            .iter()
            .find(|&&id| poses.binary_search_by_key(&id, |p| p.0).is_err())
        {
            return Err(Error::format(
                ext,
                None,
                format!(
                    "no pose for frame {id} ({} exists): {} poses, {} colour frames",
                    paths(id).0.display(),
                    poses.len(),
                    ids.len()
                ),
            ));
        }
        Ok(frames)
    }

    fn finish(
        version: Version,
        dir: PathBuf,
        mut camera: Camera,
        frames: Vec<VkittiFrame>,
    ) -> Result<Self> {
        camera.depth_scale = 100.0;
        let first = &frames[0];
        let img = read_colour(&first.rgb)?;
        let size = (img.width, img.height);
        camera.check_image_size(
            size,
            &first.rgb,
            "the intrinsics (pass --camera to override)",
        )?;
        camera.size = Some((size.0 as u32, size.1 as u32));
        Ok(VkittiSequence {
            version,
            dir,
            camera,
            size,
            frames,
        })
    }
}

impl SequenceReader for VkittiSequence {
    fn opened(&self) -> Opened<'_> {
        Opened::new(&self.dir, &self.camera, self.size, self.frames.len())
    }

    /// The frame numbers of the file names.
    fn frame_ids(&self) -> Vec<u64> {
        self.frames.iter().map(|f| u64::from(f.id)).collect()
    }

    /// Loads frame `i`: colour, depth in metres (invalid beyond 200 m), ground truth.
    ///
    /// # Errors
    /// An index out of range; unreadable images or images of another size, naming the file.
    fn load_with(&self, i: usize, plan: &Plan) -> Result<Frame> {
        let f = frame_entry(&self.frames, i, &self.dir)?;
        let rgb = read_colour(&f.rgb)?;
        let depth = read_depth(&f.depth)?;
        for (p, size) in [
            (&f.rgb, (rgb.width, rgb.height)),
            (&f.depth, (depth.width, depth.height)),
        ] {
            if size != self.size {
                return Err(size_error(p, size, self.size));
            }
        }
        let metres: Vec<f32> = depth.data.iter().map(|&v| depth_metres(v)).collect();
        Ok(Frame::new(
            f.t,
            plan.rgb(&rgb)?,
            plan.depth(&metres)?,
            Some(f.gt),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    #[test]
    fn depth_far_plane_is_invalid() {
        assert_eq!(depth_metres(0), 0.0);
        assert_eq!(depth_metres(1234), 12.34);
        assert_eq!(depth_metres(19_999), 199.99);
        assert_eq!(depth_metres(20_000), 0.0);
        assert_eq!(depth_metres(65_535), 0.0);
    }

    #[test]
    fn extrinsic_is_inverted() {
        // World to camera: rotate 90 deg about y, then translate.
        let r = Rotation3::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_2);
        let t = Vector3::new(1.0, -2.0, 3.0);
        let m = r.matrix();
        let rows = [
            m[(0, 0)],
            m[(0, 1)],
            m[(0, 2)],
            t.x,
            m[(1, 0)],
            m[(1, 1)],
            m[(1, 2)],
            t.y,
            m[(2, 0)],
            m[(2, 1)],
            m[(2, 2)],
            t.z,
            0.0,
            0.0,
            0.0,
            1.0,
        ];
        let c2w = invert_extrinsic(Path::new("x"), 2, &rows).unwrap();
        // The camera centre maps to the camera origin.
        let centre = c2w.translation.vector;
        assert!((r * centre + t).norm() < 1e-12);
        let mut bad = rows;
        bad[0] = 2.0;
        assert!(invert_extrinsic(Path::new("x"), 2, &bad)
            .unwrap_err()
            .to_string()
            .contains("x:2"));
    }
}
