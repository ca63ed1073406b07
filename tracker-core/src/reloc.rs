//! Relocalization against a keyframe map: the repeat pass of teach and repeat (the
//! paper's Section III-C and Table II).
//!
//! The [`Relocalizer`] starts from an initial pose guess and, for every frame:
//! 1. predicts the pose with a constant velocity model: the previous frame's motion in its
//!    own camera frame is applied again, `T_pred = T_prev * (T_prevprev^-1 * T_prev)`
//!    (camera-to-world poses; with `constant_velocity` off, `T_pred = T_prev`). The model
//!    works on world poses, so it does not care which keyframe the frames were aligned to;
//! 2. ranks the map's keyframes by the Euclidean distance between their positions and the
//!    predicted position (ties: the smaller rotation angle to the predicted orientation,
//!    then the lower index);
//! 3. aligns the frame ([`crate::align::align`]) against the nearest keyframe from the
//!    predicted relative pose, and applies the tracked/lost decision of
//!    [`crate::vo::assess`] (the jump test compares with that prediction, its thresholds
//!    multiplied by 1 + the number of frames lost since the last tracked one, at most
//!    [`MAX_JUMP_WIDENING`], as the prediction grows less certain);
//! 4. when that keyframe does not track, tries the next nearest, up to
//!    [`Relocalizer::candidates`] keyframes in all (default [`DEFAULT_CANDIDATES`]),
//!    keeping the first one that tracks.
//!
//! A tracked frame's pose is the alignment's; a lost frame reports the nearest keyframe's
//! statistics and the prediction as its pose, the velocity is kept, and the next frames try
//! again from the prediction, so the run never stops. The velocity is only measured
//! between two consecutive tracked frames: the first frame and a recovery keep the previous
//! velocity (zero at the start), so the error of the initial guess or of a lost stretch's
//! predictions is not extrapolated. A tracked frame after a lost one
//! counts as a recovery ([`RelocStats::recoveries`]).
//!
//! # Storage
//! Like [`crate::vo::Tracker`], the relocalizer owns no memory of its own size: it is handed
//! a [`Buffers`] whose `floats` hold [`Buffers::f32_len`] samples (the frame pyramid and its
//! scratch) and whose `points` hold [`KeyframeMap::max_keyframe_points`] points: the active
//! keyframe, decoded from the map ([`crate::map::MapView::load_keyframe`]) only when the
//! keyframe changes. [`Relocalizer::track`] allocates nothing and works in those buffers.
//!
//! # Example
//! The repeat pass of a host: parse the map file written by the teach pass
//! ([`crate::map::MapBuilder::serialize`]) and relocalize every frame from the first
//! frame's pose.
//! ```
//! use tracker_core::map::{MapMeta, MapView};
//! use tracker_core::{Buffers, Config, Gray, KeyPoint, Relocalizer, Se3, Status};
//!
//! fn repeat(
//!     file: &[u8],
//!     sensor: &MapMeta,
//!     frames: &[Vec<u8>],
//!     start: Se3,
//! ) -> Result<Vec<(Se3, bool)>, Box<dyn std::error::Error>> {
//!     let map = MapView::parse(file, sensor)?;
//!     let cfg = Config::ethl();
//!     let buf = Buffers {
//!         floats: vec![0.0; Buffers::<(), ()>::f32_len(sensor.width, sensor.height, cfg.levels)],
//!         points: vec![KeyPoint::default(); map.max_keyframe_points()],
//!     };
//!     let mut reloc = Relocalizer::new(&map, cfg, buf, start)?;
//!     let mut poses = Vec::new();
//!     for gray in frames {
//!         let r = reloc.track(Gray::U8(gray))?;
//!         poses.push((r.track.camera_to_world, r.track.status == Status::Tracked));
//!     }
//!     Ok(poses)
//! }
//! # assert!(repeat(b"not a map", &tracker_core::map::MapMeta {
//! #     camera: tracker_core::PinholeCamera::new(100.0, 100.0, 79.5, 59.5),
//! #     width: 160, height: 120, levels: 4, depth: tracker_core::DepthSource::RGBD,
//! # }, &[], Se3::IDENTITY).is_err());
//! ```

use crate::align::{align, Affine, LevelImage, LevelStats};
use crate::camera::PinholeCamera;
use crate::image::ImageView;
use crate::keyframe::{level_slice, KeyPoint};
use crate::lie::Se3;
use crate::map::{split_levels, KeyframeMap};
use crate::pyramid::{build_intensity, pyramid_len, scratch_len, supports, Gray, MAX_LEVELS};
use crate::vo::{assess, Buffers, Config, LostReason, Status, TrackError, TrackResult, TrackStats};

/// The most keyframes one frame may be aligned against.
pub const MAX_CANDIDATES: usize = 8;

/// Keyframes tried per frame unless [`Relocalizer::with_candidates`] says otherwise.
pub const DEFAULT_CANDIDATES: usize = 3;

/// The result of relocalizing one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RelocResult {
    /// Pose, status and statistics, as in visual odometry (`new_keyframe` is always false:
    /// the map is never changed).
    pub track: TrackResult,
    /// The keyframe the frame tracked against, or the nearest one tried when lost;
    /// `None` when the map is empty.
    pub keyframe: Option<usize>,
    /// Alignments run for this frame (0 for an empty map).
    pub attempts: usize,
}

/// The most the jump test's thresholds widen while frames are lost.
pub const MAX_JUMP_WIDENING: u32 = 5;

/// Counts over all frames since construction.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RelocStats {
    /// Frames processed.
    pub frames: usize,
    /// Frames tracked.
    pub tracked: usize,
    /// Frames lost.
    pub lost: usize,
    /// Tracked frames that follow a lost frame.
    pub recoveries: usize,
    /// Tracked frames whose keyframe differs from the previous tracked frame's.
    pub keyframe_switches: usize,
    /// Keyframes decoded into the point buffer.
    pub keyframe_loads: usize,
    /// Alignments run.
    pub alignments: usize,
}

/// Errors of [`Relocalizer::new`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum RelocError {
    /// The map's geometry or a buffer is unusable, as for the odometry tracker.
    Track(TrackError),
    /// The configuration's pyramid levels differ from the map's.
    LevelsMismatch {
        /// Levels of the map.
        map: usize,
        /// Levels of the configuration.
        config: usize,
    },
}

impl core::fmt::Display for RelocError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            RelocError::Track(e) => e.fmt(f),
            RelocError::LevelsMismatch { map, config } => write!(
                f,
                "the map has {map} pyramid levels but the configuration asks for {config}"
            ),
        }
    }
}

impl core::error::Error for RelocError {}

impl From<TrackError> for RelocError {
    fn from(e: TrackError) -> Self {
        RelocError::Track(e)
    }
}

/// Statistics of a frame that could not be aligned at all.
const NO_STATS: TrackStats = TrackStats {
    levels: [LevelStats {
        iterations: 0,
        points: 0,
        visible: 0,
        inliers: 0,
        cost: 0.0,
        converged: false,
        used: false,
    }; MAX_LEVELS],
    inlier_ratio: 0.0,
    visible_ratio: 0.0,
    residual_rms: f32::INFINITY,
    condition: 0.0,
    jump_translation: 0.0,
    jump_rotation: 0.0,
    affine: Affine::IDENTITY,
    hessian: [[0.0; 6]; 6],
};

/// The relocalizer: tracks frames against the nearest keyframes of a fixed map.
pub struct Relocalizer<'m, M, F, K> {
    map: &'m M,
    cfg: Config,
    width: usize,
    height: usize,
    cameras: [PinholeCamera; MAX_LEVELS],
    buf: Buffers<F, K>,
    candidates: usize,
    /// The keyframe decoded into `buf.points`.
    loaded: Option<usize>,
    /// Camera to world of the previous frame (the initial guess before the first frame).
    pose: Se3,
    /// Motion of the previous frame in the frame before it: `T_prevprev^-1 * T_prev`.
    motion: Se3,
    affine: Affine,
    /// The previous frame was tracked (so `motion` can be measured from it).
    prev_tracked: bool,
    /// The previous frame was lost (the next tracked one is a recovery).
    was_lost: bool,
    /// Frames lost since the last tracked one.
    lost_streak: u32,
    last_tracked_keyframe: Option<usize>,
    stats: RelocStats,
}

impl<'m, M, F, K> Relocalizer<'m, M, F, K>
where
    M: KeyframeMap,
    F: AsRef<[f32]> + AsMut<[f32]>,
    K: AsRef<[KeyPoint]> + AsMut<[KeyPoint]>,
{
    /// A relocalizer against `map` (whose meta gives the camera and frame size), starting at
    /// `initial_camera_to_world`.
    ///
    /// # Errors
    /// [`RelocError::LevelsMismatch`] when `cfg.levels` differs from the map's;
    /// [`RelocError::Track`] when the map's size or camera is unusable or a buffer is too
    /// small (`floats` below [`Buffers::f32_len`], `points` below
    /// [`KeyframeMap::max_keyframe_points`]).
    pub fn new(
        map: &'m M,
        cfg: Config,
        buf: Buffers<F, K>,
        initial_camera_to_world: Se3,
    ) -> Result<Self, RelocError> {
        let meta = *map.meta();
        if cfg.levels != meta.levels {
            return Err(RelocError::LevelsMismatch {
                map: meta.levels,
                config: cfg.levels,
            });
        }
        let (width, height) = (meta.width, meta.height);
        if !supports(width, height, cfg.levels) {
            return Err(TrackError::UnsupportedSize {
                width,
                height,
                levels: cfg.levels,
            }
            .into());
        }
        if !meta.camera.is_valid() {
            return Err(TrackError::InvalidCamera.into());
        }
        let needed = Buffers::<F, K>::f32_len(width, height, cfg.levels);
        let given = buf.floats.as_ref().len();
        if given < needed {
            return Err(TrackError::BufferTooSmall {
                what: "f32",
                needed,
                given,
            }
            .into());
        }
        let needed = map.max_keyframe_points();
        let given = buf.points.as_ref().len();
        if given < needed {
            return Err(TrackError::BufferTooSmall {
                what: "keyframe point",
                needed,
                given,
            }
            .into());
        }
        Ok(Relocalizer {
            map,
            cfg,
            width,
            height,
            cameras: core::array::from_fn(|l| meta.camera.at_level(l)),
            buf,
            candidates: DEFAULT_CANDIDATES,
            loaded: None,
            pose: initial_camera_to_world,
            motion: Se3::IDENTITY,
            affine: Affine::IDENTITY,
            prev_tracked: false,
            was_lost: false,
            lost_streak: 0,
            last_tracked_keyframe: None,
            stats: RelocStats::default(),
        })
    }

    /// Tries up to `n` nearest keyframes per frame (clamped to `1..=`[`MAX_CANDIDATES`]).
    pub fn with_candidates(mut self, n: usize) -> Self {
        self.candidates = n.clamp(1, MAX_CANDIDATES);
        self
    }

    /// Keyframes tried per frame at most.
    pub fn candidates(&self) -> usize {
        self.candidates
    }

    /// The configuration in use.
    pub fn config(&self) -> &Config {
        &self.cfg
    }

    /// The map.
    pub fn map(&self) -> &'m M {
        self.map
    }

    /// Counts since construction.
    pub fn stats(&self) -> &RelocStats {
        &self.stats
    }

    /// Restarts from `camera_to_world` with zero velocity (the counts are kept).
    pub fn reset(&mut self, camera_to_world: Se3) {
        self.pose = camera_to_world;
        self.motion = Se3::IDENTITY;
        self.affine = Affine::IDENTITY;
        self.prev_tracked = false;
        self.was_lost = false;
        self.lost_streak = 0;
        self.last_tracked_keyframe = None;
    }

    /// Up to `self.candidates` keyframe indices nearest to `pose`, nearest first.
    fn nearest(&self, pose: &Se3) -> ([usize; MAX_CANDIDATES], usize) {
        let mut idx = [0usize; MAX_CANDIDATES];
        let mut key = [(0.0f32, 0.0f32); MAX_CANDIDATES];
        let mut n = 0;
        let inv_rot = pose.rotation.inverse();
        let less = |a: (f32, f32), b: (f32, f32)| {
            a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)) == core::cmp::Ordering::Less
        };
        for i in 0..self.map.keyframe_count() {
            let Some(e) = self.map.keyframe_entry(i) else {
                continue;
            };
            let k = (
                (e.camera_to_world.translation - pose.translation).norm_squared(),
                (inv_rot * e.camera_to_world.rotation).angle(),
            );
            // Insertion into the sorted short list; equal keys keep the lower index first.
            let mut at = n;
            while at > 0 && less(k, key[at - 1]) {
                at -= 1;
            }
            if at >= self.candidates {
                continue;
            }
            let end = n.min(self.candidates - 1);
            for j in (at..end).rev() {
                idx[j + 1] = idx[j];
                key[j + 1] = key[j];
            }
            idx[at] = i;
            key[at] = k;
            n = (n + 1).min(self.candidates);
        }
        (idx, n)
    }

    /// Relocalizes one frame (gray intensities, `width * height` of the map's size).
    ///
    /// # Errors
    /// [`TrackError::FrameSize`] when `gray` has the wrong length.
    pub fn track(&mut self, gray: Gray<'_>) -> Result<RelocResult, TrackError> {
        let (w, h, levels) = (self.width, self.height, self.cfg.levels);
        if gray.len() != w * h {
            return Err(TrackError::FrameSize {
                what: "gray",
                expected: w * h,
                found: gray.len(),
            });
        }
        let p = pyramid_len(w, h, levels);
        {
            let (pyr, rest) = self.buf.floats.as_mut().split_at_mut(p);
            build_intensity(gray, w, h, levels, &mut rest[..scratch_len(w, h)], pyr);
        }
        let predicted = if self.cfg.constant_velocity {
            self.pose * self.motion
        } else {
            self.pose
        };
        let (order, n) = self.nearest(&predicted);
        let floats = self.buf.floats.as_ref();
        let images: [LevelImage<'_>; MAX_LEVELS] = core::array::from_fn(|l| {
            let l = l.min(levels - 1);
            LevelImage {
                image: ImageView::new_trusted(level_slice(floats, w, h, l), w >> l, h >> l),
                camera: self.cameras[l],
            }
        });
        // The prediction grows less certain with every lost frame, so the jump test widens
        // with the number of frames since the last tracked one (1x, 2x, 3x, ... at most
        // MAX_JUMP_WIDENING x).
        let mut quality = self.cfg.quality;
        let widen = (1 + self.lost_streak.min(MAX_JUMP_WIDENING - 1)) as f32;
        quality.max_jump_translation *= widen;
        quality.max_jump_rotation *= widen;
        let mut outcome: Option<(usize, Status, TrackStats, Se3, Affine)> = None;
        let mut attempts = 0;
        for &c in &order[..n] {
            let Some(entry) = self.map.keyframe_entry(c) else {
                continue;
            };
            if self.loaded != Some(c) {
                // The buffer was sized by max_keyframe_points, so this cannot fail.
                if self
                    .map
                    .load_keyframe(c, self.buf.points.as_mut())
                    .is_none()
                {
                    self.loaded = None;
                    continue;
                }
                self.loaded = Some(c);
                self.stats.keyframe_loads += 1;
            }
            let kf = split_levels(self.buf.points.as_ref(), &entry.counts);
            let init = predicted.inverse() * entry.camera_to_world;
            let a = align(&images, &kf, levels, init, self.affine, &self.cfg.align);
            attempts += 1;
            let (status, stats) = assess(&quality, &a, init, entry.counts[0]);
            let pose = (entry.camera_to_world * a.ref_to_track.inverse()).normalized();
            if status == Status::Tracked {
                outcome = Some((c, status, stats, pose, a.affine));
                break;
            }
            if outcome.is_none() {
                outcome = Some((c, status, stats, predicted, self.affine));
            }
        }
        self.stats.frames += 1;
        self.stats.alignments += attempts;
        let (keyframe, status, stats, camera_to_world) = match outcome {
            Some((c, Status::Tracked, stats, pose, affine)) => {
                self.stats.tracked += 1;
                if self.was_lost {
                    self.stats.recoveries += 1;
                }
                if self.last_tracked_keyframe.is_some_and(|k| k != c) {
                    self.stats.keyframe_switches += 1;
                }
                self.last_tracked_keyframe = Some(c);
                self.was_lost = false;
                self.lost_streak = 0;
                self.affine = affine;
                if self.prev_tracked {
                    self.motion = self.pose.inverse() * pose;
                }
                self.prev_tracked = true;
                (Some(c), Status::Tracked, stats, pose)
            }
            lost => {
                self.stats.lost += 1;
                self.was_lost = true;
                self.lost_streak = self.lost_streak.saturating_add(1);
                self.prev_tracked = false;
                let (c, status, stats) = match lost {
                    Some((c, status, stats, ..)) => (Some(c), status, stats),
                    None => (None, Status::Lost(LostReason::EmptyKeyframe), NO_STATS),
                };
                (c, status, stats, predicted)
            }
        };
        self.pose = camera_to_world;
        Ok(RelocResult {
            track: TrackResult {
                camera_to_world,
                status,
                new_keyframe: false,
                stats,
            },
            keyframe,
            attempts,
        })
    }
}
