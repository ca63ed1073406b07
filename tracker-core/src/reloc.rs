//! Relocalization against a keyframe map: the repeat pass of teach and repeat (the
//! paper's Section III-C and Table II).
//!
//! The [`Relocalizer`] starts from an initial pose guess and, for every frame:
//! 1. predicts the pose with a constant velocity model: the previous frame's motion in its
//!    own camera frame is applied again, `T_pred = T_prev * (T_prevprev^-1 * T_prev)`
//!    (camera-to-world poses; with `constant_velocity` off, `T_pred = T_prev`). The model
//!    works on world poses, so it does not care which keyframe the frames were aligned to;
//! 2. ranks the map's keyframes by the view they share with the live camera at the
//!    predicted pose (below);
//! 3. aligns the frame ([`crate::align::align`]) against the best-ranked keyframe from the
//!    predicted relative pose, and applies the tracked/lost decision of
//!    [`crate::vo::assess`] (the jump test compares with that prediction, its thresholds
//!    widened while frames are lost: [`crate::vo::QualityConfig::widened`]);
//! 4. when that keyframe does not track, tries the next, up to
//!    [`Relocalizer::candidates`] keyframes in all (default [`DEFAULT_CANDIDATES`]),
//!    keeping the first one that tracks.
//!
//! # Keyframe choice by shared view
//! Ranking by position alone fails where a hand-held camera turns in place: the
//! position-nearest keyframe may look the other way. The rank weighs position and
//! orientation through what the camera would see:
//! 1. a shortlist of the [`SHORTLIST`] keyframes with the smallest pose distance
//!    `|t_kf - t_pred| + ANGLE_WEIGHT * angle(R_pred^-1 R_kf)` ([`ANGLE_WEIGHT`] metres per
//!    radian, the scale of an indoor scene: turning by 1 rad moves the view about as
//!    much as walking 1 m);
//! 2. for each of them the *shared view*: the fraction of its points (up to
//!    [`SHARED_VIEW_SAMPLES`], evenly strided over its coarsest non-empty level) that,
//!    moved into the predicted camera, lie in front of it (depth above 1 mm) and project
//!    inside the image;
//! 3. the candidates are the shortlisted keyframes with a non-zero shared view, best first
//!    (ties: the smaller pose distance, then the lower index).
//!
//! The work is bounded: one pose distance per keyframe and at most
//! `SHORTLIST * SHARED_VIEW_SAMPLES` point projections per frame, in fixed arrays.
//!
//! # Recovery after lost frames
//! A lost frame reports the prediction as its pose (the last finite pose when the
//! prediction is not finite), keeps the velocity for the predictions while it lasts, and the
//! run never stops. The frame after
//! a lost one (or a frame whose prediction shares no view with any keyframe, or the first
//! frame when the initial guess is not finite) runs the *recovery search* instead of step
//! 3 and 4: it gathers at most [`SEARCH_STARTS`] starts, each a keyframe and a starting pose:
//! - the two best keyframes by shared view at the prediction, from the prediction;
//! - the two best by shared view at the last tracked pose, from that pose;
//! - keyframes in index order around the last tracked one (`k, k+1, k-1, k+2, ...`, on
//!   from where the previous search frame stopped, so that a long loss sweeps the whole
//!   map), each from its own pose (the camera back where the keyframe was).
//!
//! Each start is aligned on the two coarsest pyramid levels only (about a fifth of the
//! points; with the affine model on, from the brightness of
//! [`crate::align::estimate_affine`]); the two with the most coarse inliers are refined
//! over every level, the better first, and the first that passes the decision (jump
//! limits measured from its start, no dip rule) is the frame's pose. Per frame that is at
//! most `SEARCH_STARTS` coarse alignments and two full ones: the work (reported in
//! [`crate::vo::TrackStats::evaluations`]) stays within 5 times that of a normal frame
//! (the tests check it).
//!
//! The velocity is only measured between two consecutive tracked frames: the first frame
//! and a recovery set it to zero, so the error of the initial guess or of a lost
//! stretch's predictions is not extrapolated, and a velocity that led to the loss (a
//! wrong pose taken for tracked just before it) is not applied again to the frame after
//! the recovery, which would fail the jump test on it and every frame after another
//! recovery, tracked and lost in turn. A tracked frame
//! after a lost one counts as a recovery ([`RelocStats::recoveries`], with the frames it
//! took in [`RelocStats::recovery`]).
//!
//! # Brightness and clipping
//! With the affine model on, the gain and bias of the last tracked frame carry over to
//! the next; a recovery start begins from its own estimate. Clipped pixels are masked as
//! in odometry ([`crate::vo::Config::mask_saturated`]).
//!
//! # Refinement on the raw image
//! As in odometry ([`crate::vo`], "Refinement on the raw image"), a relocalizer with
//! [`Config::refine`] that sees a CAT's output refines each tracked pose on the camera's
//! own image, given to [`Relocalizer::track_refined`]: one finest-level alignment of the
//! raw image against the tracked keyframe's raw-image points
//! ([`crate::KeyframeView::raw`], kept in the map by a teach pass that refined), within
//! the same trust region. Unlike odometry, whose raw images meet keyframes of the same
//! run, the map was taught under other light, and two things follow:
//! - the alignment always estimates the affine brightness change (whatever
//!   [`AlignConfig::affine`] says for the tracking image); its gain and bias carry from
//!   frame to frame;
//! - the refined pose is accepted only where the raw image meets the map nearly
//!   everywhere: an inlier ratio of at least [`REFINE_INLIER_RATIO`], with no allowance
//!   for the CAT's own ratio (besides the gain limits and a finite pose). Under a moving
//!   local light the CAT's output meets the map at 0.6-0.7, and a raw image that agrees
//!   as poorly, accepted, pulls the pose toward the light's pattern until the jump test
//!   fails (rendered scene 12 of the demo under `local_global`: lost at frame 228 of 300
//!   with the relative bar of odometry).
//!
//! Where the light differs from the map's in a way the affine model cannot follow (a
//! moving local light, a flashlight), the CAT's pose stands; a map without raw-image
//! points (version 1, or a teach pass without the CAT) is never refined on. Refined
//! frames are counted in [`RelocStats::refined`].
//!
//! [`AlignConfig::affine`]: crate::align::AlignConfig::affine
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

use crate::align::{align, align_levels, estimate_affine, Affine, Alignment, LevelImage};
use crate::camera::PinholeCamera;
use crate::keyframe::KeyPoint;
use crate::lie::Se3;
use crate::map::{KeyframeEntry, KeyframeMap};
use crate::math::Vec3;
use crate::pyramid::{supports, Gray, MAX_LEVELS};
pub use crate::vo::MAX_JUMP_WIDENING;
use crate::vo::{
    assess, evaluations, level_images, load_images, raw_level, search_level, search_score, Buffers,
    Config, Frame, LostReason, RecoveryStats, Status, TrackError, TrackResult, TrackStats,
    REFINE_INLIER_RATIO,
};

/// The most keyframes one frame may be aligned against.
pub const MAX_CANDIDATES: usize = 8;

/// Keyframes tried per frame unless [`Relocalizer::with_candidates`] says otherwise.
pub const DEFAULT_CANDIDATES: usize = 3;

/// Keyframes whose shared view is measured per frame (the nearest by pose distance).
pub const SHORTLIST: usize = 8;

/// Points of a keyframe projected to measure its shared view.
pub const SHARED_VIEW_SAMPLES: usize = 64;

/// Metres of pose distance per radian of orientation difference in the shortlist.
pub const ANGLE_WEIGHT: f32 = 1.0;

/// The most starts one recovery search aligns on the coarse levels.
pub const SEARCH_STARTS: usize = 8;

/// The most keyframes the recovery sweep goes through (a map with more is swept over its
/// first ones): far beyond any map, and small enough that its index sums cannot overflow.
const MAX_SWEPT_KEYFRAMES: usize = usize::MAX / 4;

/// The result of relocalizing one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RelocResult {
    /// Pose, status and statistics, as in visual odometry (`new_keyframe` is always false:
    /// the map is never changed).
    pub track: TrackResult,
    /// The keyframe the frame tracked against, or the first one tried when lost;
    /// `None` when no keyframe was tried (an empty map).
    pub keyframe: Option<usize>,
    /// Alignments run for this frame, full and coarse (0 for an empty map).
    pub attempts: usize,
}

/// Counts over all frames since construction (saturating at `usize::MAX`).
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
    /// Tracked frames whose pose is the refinement on the raw image ([`Config::refine`]).
    pub refined: usize,
    /// Alignments run (full and coarse).
    pub alignments: usize,
    /// Dips, recovery searches and frames to recover.
    pub recovery: RecoveryStats,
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

/// Which keyframe the point buffer holds, and which of its levels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Loaded {
    keyframe: usize,
    first_level: usize,
}

/// One tried alignment: its keyframe, the pose it started from and what came out.
struct Attempt {
    keyframe: usize,
    status: Status,
    stats: TrackStats,
    /// Keyframe to live.
    ref_to_track: Se3,
    /// Camera to world.
    pose: Se3,
    affine: Affine,
}

/// The relocalizer: tracks frames against the keyframes of a fixed map that share the
/// most view with the predicted camera.
pub struct Relocalizer<'m, M, F, K> {
    map: &'m M,
    cfg: Config,
    width: usize,
    height: usize,
    cameras: [PinholeCamera; MAX_LEVELS],
    buf: Buffers<F, K>,
    candidates: usize,
    /// What `buf.points` holds.
    loaded: Option<Loaded>,
    /// Camera to world of the previous frame (the initial guess before the first frame);
    /// always finite.
    pose: Se3,
    /// False while no pose is known (a non-finite initial guess): search the keyframes.
    pose_known: bool,
    /// Camera to world of the last tracked frame.
    last_good: Se3,
    /// Motion of the previous frame in the frame before it: `T_prevprev^-1 * T_prev`.
    motion: Se3,
    affine: Affine,
    /// Brightness of the live raw image against the map's ([`Config::refine`]).
    raw_affine: Affine,
    /// The previous frame was tracked (so `motion` can be measured from it).
    prev_tracked: bool,
    /// Frames lost since the last tracked one.
    frames_lost: u32,
    last_tracked_keyframe: Option<usize>,
    /// Keyframe-pose starts the current lost stretch has tried (where the sweep goes on).
    sweep: usize,
    stats: RelocStats,
}

impl<'m, M, F, K> Relocalizer<'m, M, F, K>
where
    M: KeyframeMap,
    F: AsRef<[f32]> + AsMut<[f32]>,
    K: AsRef<[KeyPoint]> + AsMut<[KeyPoint]>,
{
    /// A relocalizer against `map` (whose meta gives the camera and frame size), starting at
    /// `initial_camera_to_world`. A guess that is not finite means *unknown*: the first
    /// frames search the map from its keyframes' poses (and report the identity until
    /// one tracks).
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
        let mut reloc = Relocalizer {
            map,
            cfg,
            width,
            height,
            cameras: core::array::from_fn(|l| meta.camera.at_level(l)),
            buf,
            candidates: DEFAULT_CANDIDATES,
            loaded: None,
            pose: Se3::IDENTITY,
            pose_known: false,
            last_good: Se3::IDENTITY,
            motion: Se3::IDENTITY,
            affine: Affine::IDENTITY,
            raw_affine: Affine::IDENTITY,
            prev_tracked: false,
            frames_lost: 0,
            last_tracked_keyframe: None,
            sweep: 0,
            stats: RelocStats::default(),
        };
        reloc.reset(initial_camera_to_world);
        Ok(reloc)
    }

    /// Tries up to `n` keyframes per frame (clamped to `1..=`[`MAX_CANDIDATES`]).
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

    /// Restarts from `camera_to_world` with zero velocity (the counts are kept); a pose
    /// that is not finite means unknown, as in [`Relocalizer::new`].
    pub fn reset(&mut self, camera_to_world: Se3) {
        self.pose_known = camera_to_world.is_finite();
        self.pose = if self.pose_known {
            camera_to_world
        } else {
            Se3::IDENTITY
        };
        self.last_good = self.pose;
        self.motion = Se3::IDENTITY;
        self.affine = Affine::IDENTITY;
        self.raw_affine = Affine::IDENTITY;
        self.prev_tracked = false;
        self.frames_lost = 0;
        self.last_tracked_keyframe = None;
        self.sweep = 0;
    }

    /// The shared view of keyframe `entry` (its points as seen from its own camera)
    /// for a live camera at `live_from_keyframe` (see the module docs).
    fn shared_view(&self, i: usize, entry: &KeyframeEntry, live_from_keyframe: &Se3) -> f32 {
        let Some(level) = (0..self.cfg.levels).rev().find(|&l| entry.counts[l] > 0) else {
            return 0.0;
        };
        // Saturating: the counts come from the map, which may be any implementation.
        let first = crate::map::saturating_sum(&entry.counts[..level]);
        let n = entry.counts[level];
        let stride = n.div_ceil(SHARED_VIEW_SAMPLES);
        let cam = &self.cameras[0];
        let (w, h) = ((self.width - 1) as f32, (self.height - 1) as f32);
        let (mut seen, mut tried) = (0u32, 0u32);
        for j in (0..n).step_by(stride) {
            let Some(kp) = self.map.keyframe_point(i, first.saturating_add(j)) else {
                break;
            };
            tried += 1;
            let q = live_from_keyframe.transform(Vec3::from_array(kp.p));
            if q.z > 1e-3 {
                let (u, v) = (cam.fx * q.x / q.z + cam.cx, cam.fy * q.y / q.z + cam.cy);
                seen += (u >= 0.0 && v >= 0.0 && u < w && v < h) as u32;
            }
        }
        if tried == 0 {
            0.0
        } else {
            seen as f32 / tried as f32
        }
    }

    /// Up to `limit` keyframes sharing view with a camera at `pose`, best first (see the
    /// module docs), with their shared views.
    fn ranked(&self, pose: &Se3, limit: usize) -> ([usize; SHORTLIST], usize) {
        let limit = limit.min(SHORTLIST);
        // The shortlist by pose distance: a sorted insertion, equal keys keep the lower
        // index first. A distance that is not a number (a huge or broken pose) ranks last.
        let mut near = [(0usize, 0.0f32); SHORTLIST];
        let mut n = 0;
        let inv_rot = pose.rotation.inverse();
        for i in 0..self.map.keyframe_count() {
            let Some(e) = self.map.keyframe_entry(i) else {
                continue;
            };
            let d = (e.camera_to_world.translation - pose.translation).norm()
                + ANGLE_WEIGHT * (inv_rot * e.camera_to_world.rotation).angle();
            let d = if d >= 0.0 { d } else { f32::INFINITY };
            let mut at = n;
            while at > 0 && d < near[at - 1].1 {
                at -= 1;
            }
            if at >= SHORTLIST {
                continue;
            }
            let end = n.min(SHORTLIST - 1);
            for j in (at..end).rev() {
                near[j + 1] = near[j];
            }
            near[at] = (i, d);
            n = (n + 1).min(SHORTLIST);
        }
        // Their shared views; the candidates are those with some, best first.
        let world_to_live = pose.inverse();
        let mut best = [(0usize, 0.0f32); SHORTLIST];
        let mut m = 0;
        for &(i, _) in &near[..n] {
            let Some(e) = self.map.keyframe_entry(i) else {
                continue;
            };
            let shared = self.shared_view(i, &e, &(world_to_live * e.camera_to_world));
            if !(shared > 0.0) {
                continue;
            }
            // Stable: equal shared views keep the shortlist (pose distance) order.
            let mut at = m;
            while at > 0 && shared > best[at - 1].1 {
                at -= 1;
            }
            for j in (at..m).rev() {
                best[j + 1] = best[j];
            }
            best[at] = (i, shared);
            m += 1;
        }
        let mut out = [0usize; SHORTLIST];
        for (o, b) in out.iter_mut().zip(&best[..m]) {
            *o = b.0;
        }
        (out, m.min(limit))
    }

    /// Makes the point buffer hold keyframe `i` from level `first_level` on; returns its
    /// entry with the counts of what is held (finer levels zero, the raw image's points
    /// only from level 0). `None` only when the map cannot give it (out of range).
    fn load(&mut self, i: usize, first_level: usize) -> Option<KeyframeEntry> {
        let entry = self.map.keyframe_entry(i)?;
        let have = self
            .loaded
            .is_some_and(|l| l.keyframe == i && l.first_level <= first_level);
        if !have {
            self.loaded = None;
            self.map
                .load_levels(i, first_level, self.buf.points.as_mut())?;
            self.loaded = Some(Loaded {
                keyframe: i,
                first_level,
            });
            self.stats.keyframe_loads = self.stats.keyframe_loads.saturating_add(1);
        }
        let from = self.loaded.map_or(first_level, |l| l.first_level);
        let mut held = entry;
        held.counts[..from].fill(0);
        if from > 0 {
            held.raw = 0;
        }
        Some(held)
    }

    /// The loaded keyframe's levels for the counts [`Relocalizer::load`] returned.
    fn loaded_levels(&self, counts: &[usize; MAX_LEVELS]) -> [&[KeyPoint]; MAX_LEVELS] {
        crate::map::split_levels(self.buf.points.as_ref(), counts)
    }

    /// The frame pyramid as solver input, with the frame's `depth` ([`level_images`]).
    fn images<'a>(&'a self, depth: Option<&'a [f32]>) -> [LevelImage<'a>; MAX_LEVELS] {
        let floats = self.buf.floats.as_ref();
        level_images(
            floats,
            self.width,
            self.height,
            &self.cfg,
            &self.cameras,
            depth,
        )
    }

    /// A full alignment of the frame against keyframe `c` from `(init, affine)` (keyframe
    /// to live, brightness), judged with the jump test measured from `from`.
    fn attempt(
        &mut self,
        c: usize,
        (init, affine): (Se3, Affine),
        from: Se3,
        after_tracked: bool,
        quality: &crate::vo::QualityConfig,
        depth: Option<&[f32]>,
    ) -> Option<(Attempt, u32)> {
        let held = self.load(c, 0)?;
        let (kf_pose, counts) = (held.camera_to_world, held.counts);
        let levels = self.loaded_levels(&counts);
        let points0 = counts[0];
        let images = self.images(depth);
        let a = align(
            &images,
            &levels,
            self.cfg.levels,
            init,
            affine,
            &quality.trust_region(&self.cfg.align),
        );
        let (status, stats) = assess(quality, &a, from, points0, after_tracked);
        let pose = (kf_pose * a.ref_to_track.inverse()).normalized();
        Some((
            Attempt {
                keyframe: c,
                status,
                stats,
                ref_to_track: a.ref_to_track,
                pose,
                affine: a.affine,
            },
            evaluations(&a),
        ))
    }

    /// The refinement of tracked attempt `a` on the loaded raw image (see the module docs):
    /// replaces its pose when accepted; returns the work done.
    fn refine(&mut self, a: &mut Attempt, depth: Option<&[f32]>) -> u32 {
        let Some(held) = self.load(a.keyframe, 0) else {
            return 0;
        };
        let floats = self.buf.floats.as_ref();
        let (w, h) = (self.width, self.height);
        let raw = raw_level(floats, w, h, &self.cfg, self.cameras[0], depth);
        // The raw points follow the levels' (a map whose counts lie gets none).
        let first = crate::map::saturating_sum(&held.counts);
        let points = self
            .buf
            .points
            .as_ref()
            .get(first..first.saturating_add(held.raw))
            .unwrap_or(&[]);
        // The map was taught under other light: the raw image meets it through a
        // brightness model whatever the preset says.
        let cfg = Config {
            align: crate::align::AlignConfig {
                affine: true,
                ..self.cfg.align
            },
            ..self.cfg
        };
        let (refined, work) = crate::vo::refine(
            &cfg,
            raw,
            points,
            a.ref_to_track,
            self.raw_affine,
            REFINE_INLIER_RATIO,
        );
        if let Some(r) = refined {
            a.ref_to_track = r.ref_to_track;
            a.pose = (held.camera_to_world * r.ref_to_track.inverse()).normalized();
            a.stats.refined = true;
            self.raw_affine = r.affine;
        }
        work
    }

    /// The recovery search (see the module docs). Returns the best attempt (tracked if
    /// one was), the alignments run and the work.
    fn search(
        &mut self,
        predicted: &Se3,
        quality: &crate::vo::QualityConfig,
        depth: Option<&[f32]>,
    ) -> (Option<Attempt>, usize, u32) {
        // Capped so that the sweep's index sums below cannot overflow (no real map comes
        // near: a keyframe takes 80 bytes of a map file).
        let count = self.map.keyframe_count().min(MAX_SWEPT_KEYFRAMES);
        if count == 0 {
            return (None, 0, 0);
        }
        // The starts: (keyframe, camera-to-world start pose).
        let mut starts = [(0usize, Se3::IDENTITY); SEARCH_STARTS];
        let mut n = 0;
        if self.pose_known {
            for from in [*predicted, self.last_good] {
                let (order, m) = self.ranked(&from, 2);
                for &c in &order[..m] {
                    if n < SEARCH_STARTS && !starts[..n].contains(&(c, from)) {
                        starts[n] = (c, from);
                        n += 1;
                    }
                }
            }
        }
        let center = self.last_tracked_keyframe.unwrap_or(0) % count;
        let sweep = (SEARCH_STARTS - n).min(count);
        for k in 0..sweep {
            let step = (self.sweep + k) % count;
            // 0, +1, -1, +2, -2, ... around the last tracked keyframe: distinct for the
            // first `count` steps.
            let offset = step.div_ceil(2);
            let c = if step % 2 == 1 {
                (center + offset) % count
            } else {
                (center + count - offset % count) % count
            };
            if let Some(e) = self.map.keyframe_entry(c) {
                starts[n] = (c, e.camera_to_world);
                n += 1;
            }
        }
        self.sweep = (self.sweep + sweep) % count;
        // Coarse alignments: keep the two best.
        let coarse = search_level(self.cfg.levels);
        let mut top: [Option<(f32, usize, Se3, Alignment)>; 2] = [None, None];
        let mut work = 0u32;
        let mut runs = 0;
        for &(c, from) in &starts[..n] {
            let Some(held) = self.load(c, coarse) else {
                continue;
            };
            let (kf_pose, counts) = (held.camera_to_world, held.counts);
            let levels = self.loaded_levels(&counts);
            let init = from.inverse() * kf_pose;
            // Coarse levels only: no depth.
            let images = self.images(None);
            let affine = if self.cfg.align.affine {
                let l = self.cfg.levels - 1;
                estimate_affine(&images[l], levels[l], &init, self.cfg.align.min_points)
                    .unwrap_or(self.affine)
            } else {
                self.affine
            };
            let a = align_levels(
                &images,
                &levels,
                coarse,
                self.cfg.levels,
                init,
                affine,
                &quality.trust_region(&self.cfg.align),
            );
            runs += 1;
            work = work.saturating_add(evaluations(&a));
            let score = search_score(&a, coarse);
            if !(score > 0.0) {
                continue;
            }
            if top[0].as_ref().is_none_or(|t| score > t.0) {
                top[1] = top[0].take();
                top[0] = Some((score, c, init, a));
            } else if top[1].as_ref().is_none_or(|t| score > t.0) {
                top[1] = Some((score, c, init, a));
            }
        }
        // Refine the best, then the second.
        let mut first: Option<Attempt> = None;
        for (_, c, init, a) in top.into_iter().flatten() {
            let Some((attempt, w)) =
                self.attempt(c, (a.ref_to_track, a.affine), init, false, quality, depth)
            else {
                continue;
            };
            runs += 1;
            work = work.saturating_add(w);
            if attempt.status == Status::Tracked {
                return (Some(attempt), runs, work);
            }
            first.get_or_insert(attempt);
        }
        (first, runs, work)
    }

    /// Relocalizes one frame (gray intensities, `width * height` of the map's size).
    ///
    /// # Errors
    /// [`TrackError::FrameSize`] when `gray` has the wrong length.
    pub fn track(&mut self, gray: Gray<'_>) -> Result<RelocResult, TrackError> {
        self.track_with(gray, None, None)
    }

    /// [`Relocalizer::track`] for a frame whose `gray` is a CAT's output, with `raw`, the
    /// camera's own image of the frame (same size): with [`Config::refine`] every tracked
    /// pose is refined on it against the keyframe's raw-image points, where the map has
    /// them (see the module docs); without, `raw` is not used.
    ///
    /// # Errors
    /// [`TrackError::FrameSize`] when `gray` or `raw` has the wrong length.
    pub fn track_refined(
        &mut self,
        gray: Gray<'_>,
        raw: Gray<'_>,
    ) -> Result<RelocResult, TrackError> {
        self.track_with(gray, Some(raw).filter(|_| self.cfg.refine), None)
    }

    /// Relocalizes an RGB-D frame: [`Relocalizer::track`], or with `raw`
    /// [`Relocalizer::track_refined`], and with [`Config::depth_residual`] the finest
    /// level aligned on the frame's depth too, as odometry does (the tracked keyframe's
    /// points against the frame's depth at their projections; see [`crate::align`]).
    ///
    /// # Errors
    /// [`TrackError::FrameSize`] when a buffer of `frame` or `raw` has the wrong length.
    pub fn track_rgbd(
        &mut self,
        frame: &Frame<'_>,
        raw: Option<Gray<'_>>,
    ) -> Result<RelocResult, TrackError> {
        let raw = raw.filter(|_| self.cfg.refine);
        self.track_with(frame.gray, raw, Some(frame.depth))
    }

    fn track_with(
        &mut self,
        gray: Gray<'_>,
        raw: Option<Gray<'_>>,
        depth: Option<&[f32]>,
    ) -> Result<RelocResult, TrackError> {
        let (w, h) = (self.width, self.height);
        for (what, found) in [
            ("gray", Some(gray.len())),
            ("raw gray", raw.map(|r| r.len())),
            ("depth", depth.map(|d| d.len())),
        ] {
            if let Some(found) = found.filter(|&n| n != w * h) {
                return Err(TrackError::FrameSize {
                    what,
                    expected: w * h,
                    found,
                });
            }
        }
        load_images(self.buf.floats.as_mut(), gray, raw, w, h, &self.cfg);
        let predicted = if self.cfg.constant_velocity {
            self.pose * self.motion
        } else {
            self.pose
        };
        let quality = self.cfg.quality.widened(self.frames_lost);
        let mut outcome: Option<Attempt> = None;
        let mut attempts = 0;
        let mut work = 0u32;
        let mut searched = false;
        let normal = self.pose_known && self.frames_lost == 0 && predicted.is_finite();
        let (order, n) = if normal {
            self.ranked(&predicted, self.candidates)
        } else {
            ([0; SHORTLIST], 0)
        };
        for &c in &order[..n] {
            let Some(e) = self.map.keyframe_entry(c) else {
                continue;
            };
            let init = predicted.inverse() * e.camera_to_world;
            let Some((a, wk)) = self.attempt(
                c,
                (init, self.affine),
                init,
                self.prev_tracked,
                &quality,
                depth,
            ) else {
                continue;
            };
            attempts += 1;
            work = work.saturating_add(wk);
            let tracked = a.status == Status::Tracked;
            if tracked || outcome.is_none() {
                outcome = Some(a);
            }
            if tracked {
                break;
            }
        }
        if n == 0 {
            searched = true;
            let (found, runs, wk) = self.search(&predicted, &quality, depth);
            outcome = found;
            attempts += runs;
            work = work.saturating_add(wk);
        }
        self.stats.frames = self.stats.frames.saturating_add(1);
        self.stats.alignments = self.stats.alignments.saturating_add(attempts);
        let fallback = if predicted.is_finite() {
            predicted
        } else {
            self.pose
        };
        if let Some(a) = outcome.as_mut().filter(|a| a.status == Status::Tracked) {
            if raw.is_some() {
                work = work.saturating_add(self.refine(a, depth));
            }
        }
        let (keyframe, status, mut stats, camera_to_world) = match outcome {
            Some(a) if a.status == Status::Tracked && a.pose.is_finite() => {
                self.stats.tracked = self.stats.tracked.saturating_add(1);
                self.stats.refined = self.stats.refined.saturating_add(a.stats.refined as usize);
                if self.last_tracked_keyframe.is_some_and(|k| k != a.keyframe) {
                    self.stats.keyframe_switches = self.stats.keyframe_switches.saturating_add(1);
                }
                self.last_tracked_keyframe = Some(a.keyframe);
                self.affine = a.affine;
                self.motion = if self.prev_tracked {
                    self.pose.inverse() * a.pose
                } else {
                    Se3::IDENTITY
                };
                (Some(a.keyframe), Status::Tracked, a.stats, a.pose)
            }
            lost => {
                self.stats.lost = self.stats.lost.saturating_add(1);
                let (c, status, stats) = match lost {
                    // A tracked attempt lands here only with a pose past f32's range.
                    Some(a) if a.status == Status::Tracked => (
                        Some(a.keyframe),
                        Status::Lost(LostReason::PoseJump),
                        a.stats,
                    ),
                    Some(a) => (Some(a.keyframe), a.status, a.stats),
                    None => (
                        None,
                        Status::Lost(LostReason::EmptyKeyframe),
                        TrackStats::NONE,
                    ),
                };
                (c, status, stats, fallback)
            }
        };
        let tracked = status == Status::Tracked;
        stats.frames_lost = self.frames_lost;
        stats.recovery = searched;
        stats.evaluations = work;
        let recovered = self.stats.recovery.record(tracked, &stats) as usize;
        self.stats.recoveries = self.stats.recoveries.saturating_add(recovered);
        if tracked {
            self.frames_lost = 0;
            self.sweep = 0;
            self.pose_known = true;
            self.last_good = camera_to_world;
        } else {
            self.frames_lost = self.frames_lost.saturating_add(1);
        }
        self.prev_tracked = tracked;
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
