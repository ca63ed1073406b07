//! The keyframe-based visual odometry front end: pyramids, keyframe policy, constant
//! velocity prediction and the per-frame tracking-quality decision.
//!
//! # Storage
//! The tracker owns no memory of its own size: the caller hands it two buffers at
//! construction ([`Buffers`]), sized by [`Buffers::f32_len`] and [`Buffers::points_len`]
//! (for example `static` arrays on a board, or `Vec`s allocated once on a host).
//! Nothing is allocated afterwards; [`Tracker::track`] works entirely in them.
//!
//! # Tracking-quality decision
//! A frame is [`Status::Tracked`] only when all of these hold at the finest level
//! (thresholds in [`QualityConfig`]):
//! 1. at least `min_points` keyframe points are visible in the frame, and at least
//!    `min_visible_ratio` of the keyframe's finest-level points;
//! 2. the inlier ratio (visible points whose whitened residual is within the Huber
//!    threshold) is at least `min_inlier_ratio`;
//! 3. the RMS whitened residual is at most `max_residual_rms`;
//! 4. the pose Hessian is well conditioned: smallest over largest eigenvalue at least
//!    `min_condition` (a degenerate, texture-poor view fails here);
//! 5. the estimate is finite and does not jump from the constant-velocity prediction by
//!    more than `max_jump_translation` metres or `max_jump_rotation` radians.
//!
//! Otherwise the frame is [`Status::Lost`] with the first failed test as the reason.

use crate::align::{align, Affine, AlignConfig, Alignment, LevelImage, LevelStats};
use crate::camera::{DepthSource, PinholeCamera};
use crate::image::ImageView;
use crate::keyframe::{
    level_slice, select_level, KeyPoint, KeyframeView, LevelInput, SelectConfig,
};
use crate::lie::Se3;
use crate::math::symmetric_eigenvalues;
use crate::pyramid::{
    build_depth, build_intensity, pyramid_len, scratch_len, supports, Gray, MAX_LEVELS,
};

/// Thresholds of the per-frame tracked/lost decision (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub struct QualityConfig {
    /// Fewest visible finest-level points.
    pub min_points: usize,
    /// Fewest visible points as a fraction of the keyframe's finest-level points.
    pub min_visible_ratio: f32,
    /// Fewest inliers as a fraction of the visible points.
    pub min_inlier_ratio: f32,
    /// Largest RMS whitened residual.
    pub max_residual_rms: f32,
    /// Smallest ratio of the pose Hessian's extreme eigenvalues.
    pub min_condition: f32,
    /// Largest distance between estimate and prediction (metres).
    pub max_jump_translation: f32,
    /// Largest angle between estimate and prediction (radians).
    pub max_jump_rotation: f32,
}

impl QualityConfig {
    /// The defaults, usable in `const` contexts.
    pub const DEFAULT: QualityConfig = QualityConfig {
        min_points: 50,
        min_visible_ratio: 0.25,
        min_inlier_ratio: 0.5,
        max_residual_rms: 3.0,
        min_condition: 1e-9,
        max_jump_translation: 0.15,
        max_jump_rotation: 0.25,
    };
}

impl Default for QualityConfig {
    fn default() -> Self {
        QualityConfig::DEFAULT
    }
}

/// Everything the tracker can be told, with the paper's ETHL settings as defaults.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub struct Config {
    /// Pyramid levels (1 ..= [`MAX_LEVELS`]); the paper uses 4.
    pub levels: usize,
    /// Point selection.
    pub select: SelectConfig,
    /// Photometric solver.
    pub align: AlignConfig,
    /// What the depth values mean and their noise.
    pub depth: DepthSource,
    /// New keyframe when the translation to the active keyframe exceeds this (metres).
    pub keyframe_translation: f32,
    /// New keyframe when the rotation to the active keyframe exceeds this (radians).
    pub keyframe_rotation: f32,
    /// Predict each frame with the previous frame's motion (else: the previous pose).
    pub constant_velocity: bool,
    /// Tracked/lost thresholds.
    pub quality: QualityConfig,
}

impl Default for Config {
    fn default() -> Self {
        Config::ethl()
    }
}

impl Config {
    /// ETHL / indoor RGB-D: sigma_I 0.1, depth noise 0.01 m, keyframes every 0.2 m / 15 deg.
    pub const fn ethl() -> Config {
        Config {
            levels: 4,
            select: SelectConfig {
                min_gradient: 0.0125,
                max_points: [3000, 1500, 800, 400, 200, 100],
                min_depth: 0.1,
                max_depth: 20.0,
            },
            align: AlignConfig::DEFAULT,
            depth: DepthSource::RGBD,
            keyframe_translation: 0.2,
            keyframe_rotation: 15f32.to_radians(),
            constant_velocity: true,
            quality: QualityConfig::DEFAULT,
        }
    }

    /// ETHL settings with point caps sized for a Cortex-M7 board (1200, 600, 300, 150
    /// points on levels 0-3: 117 KB of keyframe points instead of 299 KB).
    pub const fn embedded() -> Config {
        let mut c = Config::ethl();
        c.select.max_points = [1200, 600, 300, 150, 0, 0];
        c
    }

    /// Virtual KITTI: sigma_I 0.2, keyframes every 2 m / 15 deg, depths to 200 m.
    pub const fn vkitti() -> Config {
        let mut c = Config::ethl();
        c.align.sigma_intensity = 0.2;
        c.select.max_depth = 200.0;
        c.keyframe_translation = 2.0;
        c.quality.max_jump_translation = 2.0;
        c
    }

    /// KITTI stereo: sigma_I 0.3, disparity noise 0.5 px, keyframes every 1 m / 10 deg.
    pub const fn kitti(fx_baseline: f32) -> Config {
        let mut c = Config::vkitti();
        c.align.sigma_intensity = 0.3;
        c.depth = DepthSource::Disparity {
            fx_baseline,
            sigma_px: 0.5,
        };
        c.keyframe_translation = 1.0;
        c.keyframe_rotation = 10f32.to_radians();
        c
    }

    /// Total keyframe point capacity the configuration asks for.
    pub const fn points_capacity(&self) -> usize {
        let levels = if self.levels < MAX_LEVELS {
            self.levels
        } else {
            MAX_LEVELS
        };
        let mut total = 0;
        let mut l = 0;
        while l < levels {
            total += self.select.max_points[l];
            l += 1;
        }
        total
    }
}

/// Why a frame was not tracked.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum LostReason {
    /// Too few keyframe points visible in the frame.
    TooFewPoints,
    /// Too few residuals within the Huber threshold.
    LowInlierRatio,
    /// The whitened residuals are too large.
    HighResidual,
    /// The pose is poorly constrained by the points.
    IllConditioned,
    /// The estimate moved too far from the prediction.
    PoseJump,
    /// The keyframe has no usable points (texture-less or no valid depth).
    EmptyKeyframe,
}

/// The tracking outcome of one frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Status {
    /// The pose was estimated and passed every quality test.
    Tracked,
    /// The pose is a prediction only.
    Lost(LostReason),
}

/// Measured quantities of one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackStats {
    /// Per-level solver statistics (index = level).
    pub levels: [LevelStats; MAX_LEVELS],
    /// Inliers over visible points at the finest level.
    pub inlier_ratio: f32,
    /// Visible over keyframe points at the finest level.
    pub visible_ratio: f32,
    /// RMS whitened residual at the finest level.
    pub residual_rms: f32,
    /// Smallest over largest eigenvalue of the pose Hessian.
    pub condition: f32,
    /// Translation between estimate and prediction (metres).
    pub jump_translation: f32,
    /// Rotation between estimate and prediction (radians).
    pub jump_rotation: f32,
    /// Estimated brightness change against the keyframe.
    pub affine: Affine,
    /// The finest level's Gauss-Newton Hessian of the pose ([`Alignment::hessian`]): the
    /// information matrix of the twist `delta` in `ref_to_track = estimate * exp(-delta)`
    /// (keyframe coordinates, translation first), in units of the whitened residuals.
    /// All zero when no alignment ran (a first keyframe, an empty map).
    pub hessian: [[f32; 6]; 6],
}

/// The result of tracking one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackResult {
    /// Camera to world: the estimate when tracked, the prediction when lost.
    pub camera_to_world: Se3,
    /// Tracked or lost.
    pub status: Status,
    /// True when this frame became the new active keyframe.
    pub new_keyframe: bool,
    /// Measured quantities.
    pub stats: TrackStats,
}

/// Errors that are the caller's fault (never the frame's content).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum TrackError {
    /// The image size cannot hold the configured number of levels.
    UnsupportedSize {
        /// Width asked for.
        width: usize,
        /// Height asked for.
        height: usize,
        /// Levels asked for.
        levels: usize,
    },
    /// A buffer given at construction is too small.
    BufferTooSmall {
        /// Which buffer.
        what: &'static str,
        /// Length needed.
        needed: usize,
        /// Length given.
        given: usize,
    },
    /// A frame's gray or depth buffer does not hold `width * height` samples.
    FrameSize {
        /// Which buffer.
        what: &'static str,
        /// Samples needed.
        expected: usize,
        /// Samples given.
        found: usize,
    },
    /// The camera intrinsics are not finite or have a zero focal length.
    InvalidCamera,
}

impl core::fmt::Display for TrackError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            TrackError::UnsupportedSize { width, height, levels } => write!(
                f,
                "{width}x{height} cannot hold {levels} pyramid levels (sides must divide by 2^(levels-1), coarsest at least 8x8)"
            ),
            TrackError::BufferTooSmall { what, needed, given } => {
                write!(f, "{what} buffer holds {given} elements, {needed} needed")
            }
            TrackError::FrameSize { what, expected, found } => {
                write!(f, "frame {what} has {found} samples, expected {expected}")
            }
            TrackError::InvalidCamera => write!(f, "camera intrinsics are not finite or have a zero focal length"),
        }
    }
}

impl core::error::Error for TrackError {}

/// One input frame: gray intensities and per-pixel depth (metres) or disparity
/// (level-0 pixels), row-major, `width * height` each. Invalid depths are 0, NaN or negative.
#[derive(Clone, Copy, Debug)]
pub struct Frame<'a> {
    /// Gray image.
    pub gray: Gray<'a>,
    /// Depth or disparity image.
    pub depth: &'a [f32],
}

/// The caller-provided storage of a [`Tracker`].
pub struct Buffers<F, K> {
    /// `f32` working memory, at least [`Buffers::f32_len`] long.
    pub floats: F,
    /// Keyframe points, at least [`Buffers::points_len`] long.
    pub points: K,
}

impl<F, K> Buffers<F, K> {
    /// `f32` samples needed: the frame pyramid, the depth pyramid and the blur scratch.
    pub const fn f32_len(width: usize, height: usize, levels: usize) -> usize {
        2 * pyramid_len(width, height, levels) + scratch_len(width, height)
    }

    /// Keyframe points needed for `config`.
    pub const fn points_len(config: &Config) -> usize {
        config.points_capacity()
    }
}

/// Builds the per-level keyframe points of a frame whose intensity pyramid is in `pyr`
/// and depth pyramid in `dpyr`, writing them to `out`; returns the count per level.
fn build_keyframe_points(
    cfg: &Config,
    cameras: &[PinholeCamera; MAX_LEVELS],
    pyr: &[f32],
    dpyr: &[f32],
    width: usize,
    height: usize,
    out: &mut [KeyPoint],
) -> [usize; MAX_LEVELS] {
    let mut counts = [0usize; MAX_LEVELS];
    let mut start = 0;
    for l in 0..cfg.levels {
        let input = LevelInput {
            image: level_slice(pyr, width, height, l),
            depth: level_slice(dpyr, width, height, l),
            width: width >> l,
            height: height >> l,
            camera: cameras[l],
            source: cfg.depth,
        };
        let cap = cfg.select.max_points[l];
        let end = (start + cap).min(out.len());
        counts[l] = select_level(&input, &cfg.select, cap, &mut out[start..end]);
        start = end;
    }
    counts
}

/// Splits the point storage into per-level slices of the given counts and capacities.
fn level_points<'a>(
    cfg: &Config,
    points: &'a [KeyPoint],
    counts: &[usize; MAX_LEVELS],
) -> [&'a [KeyPoint]; MAX_LEVELS] {
    let mut out: [&[KeyPoint]; MAX_LEVELS] = [&[]; MAX_LEVELS];
    let mut start = 0;
    for l in 0..cfg.levels {
        let n = counts[l];
        out[l] = &points[start..start + n];
        start += cfg.select.max_points[l];
    }
    out
}

/// The visual odometry tracker (mapping mode of the paper).
pub struct Tracker<F, K> {
    cfg: Config,
    width: usize,
    height: usize,
    cameras: [PinholeCamera; MAX_LEVELS],
    buf: Buffers<F, K>,
    counts: [usize; MAX_LEVELS],
    has_keyframe: bool,
    keyframe_to_world: Se3,
    initial_pose: Se3,
    /// Reference (keyframe) to the previous frame.
    last_ref_to_track: Se3,
    /// Motion from the previous frame to the one before it (camera frames): `prev_from_prevprev`.
    velocity: Se3,
    affine: Affine,
}

impl<F: AsRef<[f32]> + AsMut<[f32]>, K: AsRef<[KeyPoint]> + AsMut<[KeyPoint]>> Tracker<F, K> {
    /// A tracker for `width x height` frames seen by `camera` (level-0 intrinsics).
    ///
    /// # Errors
    /// [`TrackError`] when the size does not support the levels, the camera is invalid,
    /// or a buffer is too small.
    pub fn new(
        cfg: Config,
        camera: PinholeCamera,
        width: usize,
        height: usize,
        buf: Buffers<F, K>,
    ) -> Result<Self, TrackError> {
        if !supports(width, height, cfg.levels) {
            return Err(TrackError::UnsupportedSize {
                width,
                height,
                levels: cfg.levels,
            });
        }
        if !camera.is_valid() {
            return Err(TrackError::InvalidCamera);
        }
        let needed = Buffers::<F, K>::f32_len(width, height, cfg.levels);
        if buf.floats.as_ref().len() < needed {
            return Err(TrackError::BufferTooSmall {
                what: "f32",
                needed,
                given: buf.floats.as_ref().len(),
            });
        }
        let needed = cfg.points_capacity();
        if buf.points.as_ref().len() < needed {
            return Err(TrackError::BufferTooSmall {
                what: "keyframe point",
                needed,
                given: buf.points.as_ref().len(),
            });
        }
        let mut cameras = [camera; MAX_LEVELS];
        for (l, c) in cameras.iter_mut().enumerate() {
            *c = camera.at_level(l);
        }
        Ok(Tracker {
            cfg,
            width,
            height,
            cameras,
            buf,
            counts: [0; MAX_LEVELS],
            has_keyframe: false,
            keyframe_to_world: Se3::IDENTITY,
            initial_pose: Se3::IDENTITY,
            last_ref_to_track: Se3::IDENTITY,
            velocity: Se3::IDENTITY,
            affine: Affine::IDENTITY,
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &Config {
        &self.cfg
    }

    /// Level-0 intrinsics.
    pub fn camera(&self) -> PinholeCamera {
        self.cameras[0]
    }

    /// Forgets the keyframe; the next frame becomes the first keyframe at `camera_to_world`.
    pub fn reset(&mut self, camera_to_world: Se3) {
        self.has_keyframe = false;
        self.initial_pose = camera_to_world;
        self.velocity = Se3::IDENTITY;
        self.last_ref_to_track = Se3::IDENTITY;
        self.affine = Affine::IDENTITY;
    }

    /// The active keyframe, if any.
    pub fn keyframe(&self) -> Option<KeyframeView<'_>> {
        self.has_keyframe.then(|| KeyframeView {
            camera_to_world: self.keyframe_to_world,
            levels: level_points(&self.cfg, self.buf.points.as_ref(), &self.counts),
        })
    }

    fn check_frame(&self, frame: &Frame<'_>) -> Result<(), TrackError> {
        let expected = self.width * self.height;
        if frame.gray.len() != expected {
            return Err(TrackError::FrameSize {
                what: "gray",
                expected,
                found: frame.gray.len(),
            });
        }
        if frame.depth.len() != expected {
            return Err(TrackError::FrameSize {
                what: "depth",
                expected,
                found: frame.depth.len(),
            });
        }
        Ok(())
    }

    /// Builds the frame's intensity pyramid into the working buffer.
    fn load(&mut self, frame: &Frame<'_>) {
        let (w, h, l) = (self.width, self.height, self.cfg.levels);
        let p = pyramid_len(w, h, l);
        let floats = self.buf.floats.as_mut();
        let (pyr, rest) = floats.split_at_mut(p);
        let tmp = &mut rest[p..p + scratch_len(w, h)];
        build_intensity(frame.gray, w, h, l, tmp, pyr);
    }

    /// Makes the loaded frame the active keyframe at `camera_to_world`.
    fn make_keyframe(&mut self, frame: &Frame<'_>, camera_to_world: Se3) {
        let (w, h, l) = (self.width, self.height, self.cfg.levels);
        let p = pyramid_len(w, h, l);
        let floats = self.buf.floats.as_mut();
        let (pyr, rest) = floats.split_at_mut(p);
        let dpyr = &mut rest[..p];
        build_depth(frame.depth, w, h, l, dpyr);
        self.counts = build_keyframe_points(
            &self.cfg,
            &self.cameras,
            pyr,
            dpyr,
            w,
            h,
            self.buf.points.as_mut(),
        );
        self.keyframe_to_world = camera_to_world;
        self.has_keyframe = true;
        self.last_ref_to_track = Se3::IDENTITY;
        self.affine = Affine::IDENTITY;
    }

    /// The loaded pyramid as solver input (levels past the configured count repeat the
    /// coarsest one; `align` never reads them).
    fn level_images(&self) -> [LevelImage<'_>; MAX_LEVELS] {
        let floats = self.buf.floats.as_ref();
        core::array::from_fn(|l| {
            let l = l.min(self.cfg.levels - 1);
            LevelImage {
                image: ImageView::new_trusted(
                    level_slice(floats, self.width, self.height, l),
                    self.width >> l,
                    self.height >> l,
                ),
                camera: self.cameras[l],
            }
        })
    }

    /// Tracks one frame against the active keyframe, updates the keyframe when the motion
    /// exceeds the thresholds, and returns the pose and status.
    ///
    /// The first frame after construction or [`Tracker::reset`] becomes the first keyframe.
    /// A lost frame also becomes a keyframe (at the predicted pose), so odometry goes on.
    ///
    /// # Errors
    /// [`TrackError::FrameSize`] when a buffer of `frame` has the wrong length.
    pub fn track(&mut self, frame: &Frame<'_>) -> Result<TrackResult, TrackError> {
        self.check_frame(frame)?;
        self.load(frame);
        if !self.has_keyframe {
            let pose = self.initial_pose;
            self.make_keyframe(frame, pose);
            return Ok(self.first_result(pose));
        }
        let predicted = if self.cfg.constant_velocity {
            self.velocity * self.last_ref_to_track
        } else {
            self.last_ref_to_track
        };
        let kf = level_points(&self.cfg, self.buf.points.as_ref(), &self.counts);
        let images = self.level_images();
        let result = align(
            &images,
            &kf,
            self.cfg.levels,
            predicted,
            self.affine,
            &self.cfg.align,
        );
        let stats = assess(&self.cfg.quality, &result, predicted, self.counts[0]);
        let status = stats.0;
        let stats = stats.1;
        let ref_to_track = if status == Status::Tracked {
            result.ref_to_track
        } else {
            predicted
        };
        let camera_to_world = (self.keyframe_to_world * ref_to_track.inverse()).normalized();
        self.velocity = ref_to_track * self.last_ref_to_track.inverse();
        self.last_ref_to_track = ref_to_track;
        if status == Status::Tracked {
            self.affine = result.affine;
        }
        let far = ref_to_track.log();
        let moved = libm::sqrtf(far[0] * far[0] + far[1] * far[1] + far[2] * far[2]);
        let new_keyframe = status != Status::Tracked
            || moved > self.cfg.keyframe_translation
            || ref_to_track.rotation_angle() > self.cfg.keyframe_rotation;
        if new_keyframe {
            self.make_keyframe(frame, camera_to_world);
        }
        Ok(TrackResult {
            camera_to_world,
            status,
            new_keyframe,
            stats,
        })
    }

    fn first_result(&self, pose: Se3) -> TrackResult {
        let status = if self.counts[0] == 0 {
            Status::Lost(LostReason::EmptyKeyframe)
        } else {
            Status::Tracked
        };
        TrackResult {
            camera_to_world: pose,
            status,
            new_keyframe: true,
            stats: TrackStats {
                levels: [LevelStats::default(); MAX_LEVELS],
                inlier_ratio: 1.0,
                visible_ratio: 1.0,
                residual_rms: 0.0,
                condition: 1.0,
                jump_translation: 0.0,
                jump_rotation: 0.0,
                affine: Affine::IDENTITY,
                hessian: [[0.0; 6]; 6],
            },
        }
    }
}

/// Applies the documented tracked/lost tests to an alignment.
pub fn assess(
    q: &QualityConfig,
    a: &Alignment,
    predicted: Se3,
    keyframe_points: usize,
) -> (Status, TrackStats) {
    let fin = &a.levels[0];
    let visible = fin.visible as f32;
    let inlier_ratio = if fin.visible > 0 {
        fin.inliers as f32 / visible
    } else {
        0.0
    };
    let visible_ratio = if keyframe_points > 0 {
        visible / keyframe_points as f32
    } else {
        0.0
    };
    let ev = symmetric_eigenvalues(&a.hessian);
    let condition = if ev[5] > 0.0 && ev[0].is_finite() {
        (ev[0] / ev[5]).max(0.0)
    } else {
        0.0
    };
    let jump = predicted.inverse() * a.ref_to_track;
    let stats = TrackStats {
        levels: a.levels,
        inlier_ratio,
        visible_ratio,
        residual_rms: a.residual_rms,
        condition,
        jump_translation: jump.translation_norm(),
        jump_rotation: jump.rotation_angle(),
        affine: a.affine,
        hessian: a.hessian,
    };
    let reason = if keyframe_points == 0 {
        Some(LostReason::EmptyKeyframe)
    } else if !fin.used
        || (fin.visible as usize) < q.min_points
        || visible_ratio < q.min_visible_ratio
    {
        Some(LostReason::TooFewPoints)
    } else if inlier_ratio < q.min_inlier_ratio {
        Some(LostReason::LowInlierRatio)
    } else if !(a.residual_rms <= q.max_residual_rms) {
        Some(LostReason::HighResidual)
    } else if !(condition >= q.min_condition) {
        Some(LostReason::IllConditioned)
    } else if !a.ref_to_track.is_finite()
        || !(stats.jump_translation <= q.max_jump_translation)
        || !(stats.jump_rotation <= q.max_jump_rotation)
    {
        Some(LostReason::PoseJump)
    } else {
        None
    };
    let status = match reason {
        Some(r) => Status::Lost(r),
        None => Status::Tracked,
    };
    (status, stats)
}
