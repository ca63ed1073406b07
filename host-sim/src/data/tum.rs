//! Reading sequences in the TUM RGB-D layout.
//!
//! # Layout
//! ```text
//! sequence/
//!   rgb.txt           # `timestamp path` lines, `#` comments; 8-bit colour PNGs
//!   depth.txt         # `timestamp path` lines, `#` comments; 16-bit depth PNGs
//!   groundtruth.txt   # optional: `timestamp tx ty tz qx qy qz qw`, camera to world
//!   camera.txt        # optional calibration (see `data::camera`); `--camera` overrides it
//!   rgb/*.png depth/*.png
//! ```
//! Paths in the lists are relative to the sequence folder. Timestamps in each list must
//! increase. Colour and depth are paired by nearest timestamp as TUM's `associate.py` does
//! ([`associate`]); ground truth, often at a higher rate, is interpolated to each frame's
//! colour timestamp ([`interpolate`]) and is `None` where it would have to be extrapolated
//! or bridged over a gap.
//!
//! Every problem found is an error naming the file, and the line where there is one:
//! malformed list lines, missing images, PNGs of the wrong bit depth or size, bad
//! quaternions, sequences with no associated frames, missing or broken calibration.

use crate::data::camera::{Camera, CALIBRATION_FILE};
use crate::data::image::{read_depth, read_rgb, GrayImage, RgbImage};
use crate::data::preprocess::{Plan, Preprocess};
use crate::data::reader::{frame_entry, Opened, SequenceReader};
use crate::data::trajectory::{read_tum, Stamped};
use crate::{Error, Pose, Result};
use nalgebra::Translation3;
use std::path::{Path, PathBuf};

/// Colour image list inside a sequence folder.
pub const RGB_LIST: &str = "rgb.txt";
/// Depth image list inside a sequence folder.
pub const DEPTH_LIST: &str = "depth.txt";
/// Optional ground-truth trajectory inside a sequence folder.
pub const GROUNDTRUTH_FILE: &str = "groundtruth.txt";
/// Default largest colour-to-depth timestamp difference when associating (seconds), as in
/// the TUM tools.
pub const DEFAULT_MAX_DT: f64 = 0.02;
/// Default largest gap between two ground-truth poses that is interpolated over (seconds).
pub const DEFAULT_MAX_GT_GAP: f64 = 0.1;

/// How to open a sequence.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SequenceOptions {
    /// Intrinsics given by the user (`--camera`); they win over the sequence's `camera.txt`.
    pub camera: Option<Camera>,
    /// Largest colour-to-depth timestamp difference for a pair (seconds, exclusive).
    pub max_dt: f64,
    /// Largest gap between ground-truth poses to interpolate across (seconds).
    pub max_gt_gap: f64,
}

impl Default for SequenceOptions {
    fn default() -> Self {
        SequenceOptions {
            camera: None,
            max_dt: DEFAULT_MAX_DT,
            max_gt_gap: DEFAULT_MAX_GT_GAP,
        }
    }
}

/// One associated colour/depth pair of a sequence.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameEntry {
    /// Colour timestamp (seconds): the frame's time.
    pub t: f64,
    /// Depth timestamp (seconds).
    pub t_depth: f64,
    /// Colour PNG path (sequence folder joined with the listed path).
    pub rgb: PathBuf,
    /// Depth PNG path.
    pub depth: PathBuf,
    /// Ground truth interpolated to `t` (camera to world), when it exists there.
    pub gt: Option<Pose>,
}

/// An opened sequence: checked lists, calibration and per-frame ground truth.
#[derive(Clone, Debug, PartialEq)]
pub struct Sequence {
    /// The sequence folder.
    pub root: PathBuf,
    /// Intrinsics of the stored images (`size` is always set).
    pub camera: Camera,
    /// Stored image `(width, height)`, the same for every frame.
    pub size: (usize, usize),
    /// Associated frames in time order.
    pub frames: Vec<FrameEntry>,
}

/// A loaded, preprocessed frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Colour timestamp (seconds).
    pub t: f64,
    /// Colour image after preprocessing.
    pub rgb: RgbImage,
    /// Luma of `rgb`.
    pub gray: GrayImage,
    /// Depth in metres, row by row, `0.0` = no measurement.
    pub depth: Vec<f32>,
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Ground truth (camera to world) at `t`, when known.
    pub gt: Option<Pose>,
}

impl Frame {
    /// A frame from its preprocessed colour image and depth (the gray image is the
    /// colour image's luma).
    pub fn new(t: f64, rgb: RgbImage, depth: Vec<f32>, gt: Option<Pose>) -> Frame {
        Frame {
            t,
            gray: rgb.to_gray(),
            width: rgb.width,
            height: rgb.height,
            rgb,
            depth,
            gt,
        }
    }
}

/// One `timestamp path` line of an image list.
struct ListEntry {
    t: f64,
    path: PathBuf,
    line: usize,
}

/// Reads an image list (`timestamp path` lines, `#` comments, increasing timestamps).
fn read_list(path: &Path) -> Result<Vec<ListEntry>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut out: Vec<ListEntry> = Vec::new();
    for (lineno, line) in super::content_lines(&text) {
        let fields: Vec<&str> = line.split_whitespace().collect();
        let [t, file] = fields[..] else {
            return Err(Error::format(
                path,
                Some(lineno),
                format!(
                    "expected `timestamp path`, found {} fields: {line:?}",
                    fields.len()
                ),
            ));
        };
        let t: f64 = t
            .parse()
            .ok()
            .filter(|t: &f64| t.is_finite())
            .ok_or_else(|| Error::format(path, Some(lineno), format!("bad timestamp {t:?}")))?;
        if let Some(prev) = out.last() {
            if t <= prev.t {
                return Err(Error::format(
                    path,
                    Some(lineno),
                    format!(
                        "timestamps must increase: {t} follows {} (line {})",
                        prev.t, prev.line
                    ),
                ));
            }
        }
        out.push(ListEntry {
            t,
            path: PathBuf::from(file),
            line: lineno,
        });
    }
    if out.is_empty() {
        return Err(Error::format(path, None, "no frames listed"));
    }
    Ok(out)
}

/// Pairs the entries of `a` and `b` by timestamp as TUM's `associate.py` does: every pair
/// closer than `max_dt` is a candidate, candidates are taken closest first, and each entry
/// is used at most once. Returns `(index in a, index in b)` sorted by the index in `a`.
/// Ties are broken by the indices, so the result does not depend on the input order of
/// equal differences.
pub fn associate<T, U>(a: &[(f64, T)], b: &[(f64, U)], max_dt: f64) -> Vec<(usize, usize)> {
    let mut by_time: Vec<usize> = (0..b.len()).collect();
    by_time.sort_by(|&i, &j| b[i].0.total_cmp(&b[j].0).then(i.cmp(&j)));
    let mut candidates: Vec<(f64, usize, usize)> = Vec::new();
    for (i, &(ta, _)) in a.iter().enumerate() {
        let start = by_time.partition_point(|&j| b[j].0 <= ta - max_dt);
        for &j in &by_time[start..] {
            let dt = (b[j].0 - ta).abs();
            if b[j].0 >= ta + max_dt {
                break;
            }
            if dt < max_dt {
                candidates.push((dt, i, j));
            }
        }
    }
    candidates.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)).then(x.2.cmp(&y.2)));
    let (mut used_a, mut used_b) = (vec![false; a.len()], vec![false; b.len()]);
    let mut pairs = Vec::new();
    for (_, i, j) in candidates {
        if !used_a[i] && !used_b[j] {
            used_a[i] = true;
            used_b[j] = true;
            pairs.push((i, j));
        }
    }
    pairs.sort_unstable();
    pairs
}

/// The pose at time `t` from a trajectory sorted by time: linear in position, spherical
/// linear (shortest arc) in rotation. `None` before the first pose, after the last one, or
/// when the two poses around `t` are more than `max_gap` seconds apart; a pose exactly at
/// `t` is returned as it is.
pub fn interpolate(gt: &[Stamped], t: f64, max_gap: f64) -> Option<Pose> {
    if !t.is_finite() {
        return None;
    }
    let k = gt.partition_point(|s| s.t <= t);
    let a = gt.get(k.checked_sub(1)?)?;
    if a.t == t {
        return Some(a.pose);
    }
    let b = gt.get(k)?;
    let gap = b.t - a.t;
    if gap > max_gap || gap <= 0.0 {
        return None;
    }
    let f = (t - a.t) / gap;
    let (pa, pb) = (a.pose.translation.vector, b.pose.translation.vector);
    let ra = a.pose.rotation;
    let rotation = ra * (ra.inverse() * b.pose.rotation).powf(f);
    Some(Pose::from_parts(
        Translation3::from(pa + (pb - pa) * f),
        rotation,
    ))
}

impl Sequence {
    /// Opens the sequence in `dir`: reads and associates the lists, checks that every
    /// associated image exists, reads the calibration, checks the first frame against it,
    /// and interpolates the ground truth (when `groundtruth.txt` exists) to each frame.
    ///
    /// # Errors
    /// Invalid options ([`Error::Usage`]); unreadable or malformed lists, ground truth or
    /// calibration, missing images, a first frame of the wrong type or size, no associated
    /// frames, no intrinsics at all: each naming the file (and line).
    pub fn open(dir: &Path, opts: &SequenceOptions) -> Result<Sequence> {
        if !(opts.max_dt > 0.0 && opts.max_dt.is_finite()) {
            return Err(Error::Usage(format!(
                "association max difference must be a positive number of seconds, got {}",
                opts.max_dt
            )));
        }
        if opts.max_gt_gap.is_nan() || opts.max_gt_gap <= 0.0 {
            return Err(Error::Usage(format!(
                "ground-truth max gap must be positive, got {}",
                opts.max_gt_gap
            )));
        }
        let (rgb_path, depth_path) = (dir.join(RGB_LIST), dir.join(DEPTH_LIST));
        let rgb = read_list(&rgb_path)?;
        let depth = read_list(&depth_path)?;
        let a: Vec<(f64, &ListEntry)> = rgb.iter().map(|e| (e.t, e)).collect();
        let b: Vec<(f64, &ListEntry)> = depth.iter().map(|e| (e.t, e)).collect();
        let pairs = associate(&a, &b, opts.max_dt);
        if pairs.is_empty() {
            return Err(Error::format(
                &rgb_path,
                None,
                format!(
                    "no colour frame has a depth frame in {} within {} s",
                    depth_path.display(),
                    opts.max_dt
                ),
            ));
        }
        let resolve = |list: &Path, e: &ListEntry| -> Result<PathBuf> {
            let p = dir.join(&e.path);
            if p.is_file() {
                Ok(p)
            } else {
                Err(Error::format(
                    list,
                    Some(e.line),
                    format!("{}: image file not found", p.display()),
                ))
            }
        };
        let mut frames = Vec::with_capacity(pairs.len());
        for (i, j) in pairs {
            frames.push(FrameEntry {
                t: rgb[i].t,
                t_depth: depth[j].t,
                rgb: resolve(&rgb_path, &rgb[i])?,
                depth: resolve(&depth_path, &depth[j])?,
                gt: None,
            });
        }

        let calib = dir.join(CALIBRATION_FILE);
        let (mut camera, camera_source) = match opts.camera {
            Some(c) => (c, "the --camera intrinsics".to_string()),
            None => match std::fs::metadata(&calib) {
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                    return Err(Error::Usage(format!(
                        "{}: no calibration file {CALIBRATION_FILE} in this sequence; pass \
                         --camera (a preset: tum-fr1, tum-fr2, tum-fr3, ethl-syn, ethl-real; \
                         or fx,fy,cx,cy[,k1,k2,p1,p2,k3])",
                        dir.display()
                    )))
                }
                _ => (Camera::read(&calib)?, calib.display().to_string()),
            },
        };

        let first = &frames[0];
        let img = read_rgb(&first.rgb)?;
        let size = (img.width, img.height);
        camera.check_image_size(size, &first.rgb, &camera_source)?;
        camera.size = Some((size.0 as u32, size.1 as u32));
        check_size(&first.depth, &read_depth(&first.depth)?, size, &first.rgb)?;

        let gt_path = dir.join(GROUNDTRUTH_FILE);
        if gt_path.exists() {
            let gt = read_tum(&gt_path)?;
            for f in &mut frames {
                f.gt = interpolate(&gt, f.t, opts.max_gt_gap);
            }
        }
        Ok(Sequence {
            root: dir.to_path_buf(),
            camera,
            size,
            frames,
        })
    }

    /// The per-frame ground-truth poses that exist, at the frames' colour timestamps.
    pub fn groundtruth(&self) -> Vec<Stamped> {
        self.frames
            .iter()
            .filter_map(|f| f.gt.map(|pose| Stamped { t: f.t, pose }))
            .collect()
    }

    /// Intrinsics of the frames loaded with `prep`.
    ///
    /// # Errors
    /// An empty target size.
    pub fn working_camera(&self, prep: &Preprocess) -> Result<Camera> {
        prep.output_camera(&self.camera, self.size.0, self.size.1)
    }

    /// Loads frame `i` and preprocesses it with `prep`.
    ///
    /// # Errors
    /// As [`SequenceReader::load_with`] and [`SequenceReader::plan`].
    pub fn load(&self, i: usize, prep: &Preprocess) -> Result<Frame> {
        self.load_with(i, &self.plan(prep)?)
    }
}

impl SequenceReader for Sequence {
    fn opened(&self) -> Opened<'_> {
        Opened::new(&self.root, &self.camera, self.size, self.frames.len())
    }

    /// The colour timestamps in microseconds.
    fn frame_ids(&self) -> Vec<u64> {
        self.frames
            .iter()
            .map(|f| (f.t * 1e6).round().max(0.0) as u64)
            .collect()
    }

    /// Loads frame `i`. Depth values are converted to metres with the camera's
    /// `depth_scale`; 0 stays 0 (invalid).
    ///
    /// # Errors
    /// An index out of range; unreadable images, a colour PNG that is not 8-bit, a depth
    /// PNG that is not 16-bit, or an image whose size differs from the sequence's, naming
    /// the file; a plan made for another size.
    fn load_with(&self, i: usize, plan: &Plan) -> Result<Frame> {
        let entry = frame_entry(&self.frames, i, &self.root)?;
        let first = &self.frames[0].rgb;
        let rgb = read_rgb(&entry.rgb)?;
        check_size(&entry.rgb, &rgb, self.size, first)?;
        let depth = read_depth(&entry.depth)?;
        check_size(&entry.depth, &depth, self.size, first)?;
        let scale = self.camera.depth_scale;
        let metres: Vec<f32> = depth
            .data
            .iter()
            .map(|&v| (f64::from(v) / scale) as f32)
            .collect();
        Ok(Frame::new(
            entry.t,
            plan.rgb(&rgb)?,
            plan.depth(&metres)?,
            entry.gt,
        ))
    }
}

fn check_size<T, const C: usize>(
    path: &Path,
    img: &crate::data::image::Image<T, C>,
    size: (usize, usize),
    first: &Path,
) -> Result<()> {
    if (img.width, img.height) != size {
        return Err(Error::format(
            path,
            None,
            format!(
                "image is {}x{}, but the sequence's frames are {}x{} (as {})",
                img.width,
                img.height,
                size.0,
                size.1,
                first.display()
            ),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    #[test]
    fn association_takes_closest_pairs_once() {
        let a = [(0.0, ()), (0.998, ()), (1.011, ()), (2.0, ()), (3.0, ())];
        let b = [
            (0.015, 'a'),
            (1.005, 'b'),
            (2.03, 'c'),
            (2.99, 'd'),
            (3.004, 'e'),
        ];
        // 0.998 and 1.011 both want 1.005: the closer one (1.011, 0.006) wins; 2.0 has
        // nothing within 0.02; 3.0 takes 3.004 over 2.99.
        assert_eq!(associate(&a, &b, 0.02), vec![(0, 0), (2, 1), (4, 4)]);
        assert_eq!(associate(&a, &b, 0.0155), vec![(0, 0), (2, 1), (4, 4)]);
        assert_eq!(associate(&a, &b, 0.015), vec![(2, 1), (4, 4)]);
        assert_eq!(
            associate(&a, &b, 0.05),
            vec![(0, 0), (2, 1), (3, 2), (4, 4)]
        );
        // Order of b does not matter.
        let mut shuffled = b;
        shuffled.reverse();
        let back: Vec<(usize, usize)> = associate(&a, &shuffled, 0.02)
            .into_iter()
            .map(|(i, j)| (i, b.len() - 1 - j))
            .collect();
        assert_eq!(back, vec![(0, 0), (2, 1), (4, 4)]);
        assert!(associate::<(), ()>(&[], &[(0.0, ())], 0.02).is_empty());
    }

    fn stamped(t: f64, p: [f64; 3], axis_angle: [f64; 3]) -> Stamped {
        Stamped {
            t,
            pose: Pose::new(Vector3::from(p), Vector3::from(axis_angle)),
        }
    }

    #[test]
    fn interpolation_is_linear_and_slerp() {
        let axis = Vector3::new(1.0, 2.0, -0.5).normalize();
        let gt = [
            stamped(1.0, [0.0, 0.0, 0.0], [0.0; 3]),
            stamped(2.0, [1.0, -2.0, 4.0], (axis * 0.8).into()),
            stamped(2.05, [1.0, -2.0, 4.0], (axis * 0.8).into()),
            stamped(3.0, [0.0; 3], [0.0; 3]),
        ];
        let mid = interpolate(&gt, 1.5, 1.5).unwrap();
        assert!((mid.translation.vector - Vector3::new(0.5, -1.0, 2.0)).norm() < 1e-12);
        let want = UnitQuaternion::from_scaled_axis(axis * 0.4);
        assert!(mid.rotation.angle_to(&want) < 1e-12);
        let q = interpolate(&gt, 1.25, 1.5).unwrap();
        assert!((q.rotation.angle() - 0.2).abs() < 1e-12);
        // Exact samples, the ends, outside the range and across a gap.
        assert_eq!(interpolate(&gt, 1.0, 0.1), Some(gt[0].pose));
        assert_eq!(interpolate(&gt, 3.0, 0.1), Some(gt[3].pose));
        assert_eq!(interpolate(&gt, 0.999, 10.0), None);
        assert_eq!(interpolate(&gt, 3.001, 10.0), None);
        assert_eq!(interpolate(&gt, 1.5, 0.5), None);
        assert!(interpolate(&gt, 2.02, 0.1).is_some());
        assert_eq!(interpolate(&gt, f64::NAN, 10.0), None);
        assert_eq!(interpolate(&[], 1.0, 10.0), None);
    }

    #[test]
    fn interpolation_takes_the_short_way_round_a_sign_flip() {
        // The same rotations, the second written with the negated quaternion (as in TUM
        // ground truth, where the sign of q flips between lines).
        let r0 = UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.0, 0.1));
        let r1 = UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.0, 0.3));
        let flipped = UnitQuaternion::new_unchecked(-r1.into_inner());
        let gt = [
            Stamped {
                t: 0.0,
                pose: Pose::from_parts(Translation3::identity(), r0),
            },
            Stamped {
                t: 1.0,
                pose: Pose::from_parts(Translation3::identity(), flipped),
            },
        ];
        let mid = interpolate(&gt, 0.5, 2.0).unwrap();
        let want = UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.0, 0.2));
        assert!(mid.rotation.angle_to(&want) < 1e-12);
    }
}
