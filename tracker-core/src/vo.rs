//! The keyframe-based visual odometry front end: pyramids, keyframe policy, constant
//! velocity prediction, the per-frame tracking-quality decision and the recovery after
//! lost frames.
//!
//! # Storage
//! The tracker owns no memory of its own size: the caller hands it two buffers at
//! construction ([`Buffers`]), sized by [`Buffers::f32_len`] and [`Buffers::points_len`]
//! (for example `static` arrays on a board, or `Vec`s allocated once on a host).
//! Nothing is allocated afterwards; [`Tracker::track`] works entirely in them.
//!
//! # Tracking-quality decision
//! A frame is [`Status::Tracked`] only when all of these hold at the finest level
//! (thresholds in [`QualityConfig`]; the function is [`assess`]):
//! 1. at least `min_points` keyframe points are visible on usable (unclipped) pixels, and
//!    at least `min_visible_ratio` of the keyframe's finest-level points project inside
//!    the image (clipped pixels included: that is the view overlap);
//! 2. the inlier ratio (visible points whose whitened residual is within the Huber
//!    threshold) is at least `min_inlier_ratio`, or the frame is a *momentary dip* or
//!    *depth-confirmed* (below);
//! 3. the RMS whitened residual is at most `max_residual_rms`;
//! 4. the pose Hessian is well conditioned: smallest over largest eigenvalue at least
//!    `min_condition` (a degenerate, texture-poor view fails here);
//! 5. the estimated brightness gain is within `min_gain ..= max_gain` (always true with
//!    the affine model off: the gain is then 1);
//! 6. the estimate is finite and does not jump from the prediction by more than
//!    `max_jump_translation` metres or `max_jump_rotation` radians (while frames are
//!    lost both widen: see [`QualityConfig::widened`]).
//!
//! Otherwise the frame is [`Status::Lost`] with the first failed test as the reason.
//!
//! A *momentary dip*: motion blur or a keyframe grown stale lowers the inlier ratio of a
//! frame whose pose is right (on the real TUM fixture, ratios of 0.14 to 0.24 at poses
//! as good as their neighbours'). A frame whose inlier ratio is below `min_inlier_ratio`
//! but at least `min_dip_inlier_ratio` is still tracked when the frame before it was
//! tracked, every other test passes, and the estimate stays within `dip_jump_scale`
//! times the jump limits of the constant-velocity prediction. It is reported with
//! [`TrackStats::dip`]. One dip is taken for a bad frame (blur, noise) and changes
//! nothing else; in odometry the second dip in a row is taken for a keyframe that no
//! longer explains the view, and becomes the new keyframe (at its estimated pose).
//!
//! A *depth-confirmed* frame: with [`Config::depth_residual`] the frame's own depth
//! checks the pose whatever the light does. A frame whose inlier ratio is below
//! `min_inlier_ratio` but at least `min_confirmed_inlier_ratio` is still tracked when at
//! least half its visible points have a depth residual, at least `min_depth_inlier_ratio`
//! of those are depth inliers (within the Huber threshold), the estimate stays within
//! `dip_jump_scale` times the jump limits (of the prediction, or of a search's start) and
//! every other test passes; after a tracked frame or not. It is reported with
//! [`TrackStats::depth_confirmed`]. It is for light the brightness model does not follow:
//! on the rendered held-out scenes with a depth residual (the demo's `--depth`), the first
//! frames of scene 11 under a camera-mounted flashlight meet the map at 0.33-0.45 with
//! every depth residual an inlier, and were lost, after which every search went wrong;
//! with the rule the affine model relocalizes every frame of every one of eight scenes
//! under the flashlight (six before), and of seven under the moving local lights (five
//! and six before).
//! The photometric floor is there because depth alone does not fix a pose: sliding along
//! a wall keeps the depth (there, without a brightness model, a pose 18 cm off met the
//! map at 0.11 photometric and 0.90 depth inliers).
//!
//! # Lost frames and recovery
//! A lost frame reports the constant-velocity prediction as its pose, and changes
//! nothing else: the keyframe, its brightness model and the velocity (measured only
//! between two consecutive tracked frames) are kept: a lost frame makes no keyframe at
//! a guessed pose (but for the restarts below). When the first alignment fails, the same frame runs the
//! recovery search against the kept keyframe: it aligns the two coarsest pyramid levels
//! from the last tracked pose and from the keyframe's own pose (the camera back where the
//! keyframe was), keeps the start whose coarse alignment has the most inliers, and
//! refines it over every level; the refined pose must pass the decision above (without
//! the dip rule, with the jump limits measured from its start). A recovery frame thus
//! costs at most two full and two coarse alignments (the two coarsest levels hold about a
//! fifth of a keyframe's points): about 2.5 times a normal frame; the work is reported
//! in [`TrackStats::evaluations`].
//!
//! Only after [`Config::restart_after_lost`] consecutive lost frames does odometry start
//! over: the frame becomes the keyframe at the predicted pose (reported lost, with
//! `new_keyframe`, and counted in [`VoStats::restarts`]). That is the one place a
//! keyframe is made at a guessed pose, and it is a choice of the preset: the dataset
//! presets restart at the first lost frame whose search failed (on rendered sequences
//! the light changes for good, so the old keyframe never fits again and waiting only
//! extrapolates further), [`Config::handheld`] after 3 (a hand-held camera loses frames
//! to blur and brief occlusions, and its view returns). A frame that is mostly clipped
//! (at least half of its coarsest level: a blackout) never restarts odometry, so the
//! keyframe from before the blackout is still there when the light returns.
//! [`Tracker::stats`] counts tracked and lost frames, dips, recoveries and the frames
//! each took ([`RecoveryStats`]).
//!
//! # Keyframes
//! A tracked frame becomes the new keyframe when its translation or rotation from the
//! keyframe exceeds [`Config::keyframe_translation`] or [`Config::keyframe_rotation`],
//! when its inlier ratio falls below [`Config::keyframe_inlier_ratio`] (the keyframe no
//! longer explains the image, say in changing light: it is refreshed from a frame whose
//! pose is still trusted, before frames are lost), or on a second dip in a row. A pose
//! refined on the raw image ([`Config::refine`]) whose inlier ratio there is at least
//! [`REFINE_INLIER_RATIO`] is judged by that ratio instead of the tracking image's, as
//! long as the tracking image's is at least halfway from `min_inlier_ratio` to the
//! keyframe bar (0.55 with the defaults): the raw image still meets the keyframe (the
//! light did not change), so the keyframes fall where a tracker of the raw images alone
//! makes them, not where a CAT's view-dependent error lowers its output's ratio; below
//! the margin the keyframe is refreshed for the tracking image's sake, which the next
//! frames are tracked on.
//!
//! # Trust region
//! Every alignment runs with [`AlignConfig::max_translation`] and
//! [`AlignConfig::max_rotation`] set to [`TRUST_REGION`] (1.5) times the (widened) jump
//! limits of the decision ([`QualityConfig::trust_region`]): the solver looks for a pose
//! near its start instead of sliding off (under a badly changed appearance) to a far
//! one, and an estimate that stops at the region's edge is past the jump limits, so the
//! decision rejects it.
//!
//! # Saturated pixels
//! With [`Config::mask_saturated`] (on in every preset) a clipped pixel (0 or 255) is
//! marked and left out of point selection, alignment and brightness estimation (see
//! [`crate::align`]).
//!
//! # Refinement on the raw image
//! A CAT's output makes the tracking image independent of the light, but it is not the
//! same picture of the scene from one view to the next (the network sees each frame's
//! window, not the scene), so its finest level carries a small view-dependent error into
//! every pose and, through the keyframes, into the drift. With [`Config::refine`] each
//! tracked pose is refined on the camera's own image, given with the tracking image to
//! [`Tracker::track_refined`]:
//! - every keyframe also selects its points on the raw image's finest level (the same
//!   rule and cap as the tracking image's level 0);
//! - a tracked frame's pose (the tracked/lost decision is made on the tracking image, as
//!   without) starts one alignment of the raw image's finest level against them, with
//!   the affine brightness model as [`AlignConfig::affine`] says (its gain and bias carried
//!   from frame to frame like the tracking image's), within a trust region of
//!   [`REFINE_REGION`] times the jump limits around the tracked pose;
//! - the refined pose replaces the tracked one when at least `min_points` points are
//!   visible, their inlier ratio is at least the tracking image's finest level's or at
//!   least [`REFINE_INLIER_RATIO`] (the raw image follows the keyframe's as well as the
//!   CAT's output does, or nearly everywhere: the light did not change in a way the
//!   brightness model misses, such as a moving local light; the real TUM fixture's frames
//!   have 0.62-0.96 against their keyframes, rendered ones 0.95 and more, so the bar is
//!   relative), the gain is within the decision's limits and the pose is finite; it is
//!   reported with [`TrackStats::refined`] and counted in [`VoStats::refined`].
//!   Otherwise the tracking image's pose stands.
//!
//! The frame's statistics stay those of the tracking image (the keyframe decision may
//! read the raw image's ratio, see "Keyframes"). The refinement costs one
//! finest-level alignment a tracked frame (its work is in [`TrackStats::evaluations`])
//! and one more level-0 point cap of storage ([`Buffers::points_len`]); the raw image's
//! finest level lives where the depth pyramid is built when a keyframe is made, so it
//! takes no more `f32` storage.

use crate::align::{
    align, align_levels, Affine, AlignConfig, Alignment, DepthLevel, LevelImage, LevelStats,
};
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
    /// Fewest visible finest-level points (on unclipped pixels).
    pub min_points: usize,
    /// Fewest points inside the image as a fraction of the keyframe's finest-level points.
    pub min_visible_ratio: f32,
    /// Fewest inliers as a fraction of the visible points.
    pub min_inlier_ratio: f32,
    /// Fewest inliers as a fraction of the visible points for a momentary dip (a frame
    /// after a tracked one; see the module docs). At `min_inlier_ratio` or above, the
    /// dip rule is off.
    pub min_dip_inlier_ratio: f32,
    /// A dip is tracked only within this fraction of the jump limits.
    pub dip_jump_scale: f32,
    /// Fewest photometric inliers as a fraction of the visible points for a
    /// *depth-confirmed* frame (see the module docs).
    pub min_confirmed_inlier_ratio: f32,
    /// Fewest depth inliers as a fraction of the points with a depth residual for a
    /// depth-confirmed frame. Above 1 the rule is off.
    pub min_depth_inlier_ratio: f32,
    /// Largest RMS whitened residual.
    pub max_residual_rms: f32,
    /// Smallest ratio of the pose Hessian's extreme eigenvalues.
    pub min_condition: f32,
    /// Smallest estimated brightness gain (with the affine model on).
    pub min_gain: f32,
    /// Largest estimated brightness gain (with the affine model on).
    pub max_gain: f32,
    /// Largest distance between estimate and prediction (metres).
    pub max_jump_translation: f32,
    /// Largest angle between estimate and prediction (radians).
    pub max_jump_rotation: f32,
}

/// The most the jump test's thresholds widen while frames are lost.
pub const MAX_JUMP_WIDENING: u32 = 5;

/// The solver's trust region as a multiple of the jump limits (see
/// [`QualityConfig::trust_region`]).
pub const TRUST_REGION: f32 = 1.5;

/// The refinement on the raw image ([`Config::refine`]) moves the pose at most this
/// fraction of the (unwidened) jump limits.
pub const REFINE_REGION: f32 = 0.1;

/// The refinement on the raw image ([`Config::refine`]) is accepted with an inlier ratio
/// on the raw image of at least the tracking image's, or at least this; at this ratio or
/// above the raw image's ratio can make the keyframe decision (module docs, "Keyframes").
pub const REFINE_INLIER_RATIO: f32 = 0.9;

/// Builds `gray`'s intensity pyramid (`cfg.levels`, `w` x `h`) at the front of `floats`
/// and, with `raw`, the raw image's finest level right after it, in the place of the
/// depth pyramid (odometry builds that only when it makes a keyframe, after the raw
/// image's last use); the scratch comes after both. `floats` holds
/// [`Buffers::f32_len`] values (the caller checked). Shared by odometry and
/// relocalization.
pub(crate) fn load_images(
    floats: &mut [f32],
    gray: Gray<'_>,
    raw: Option<Gray<'_>>,
    w: usize,
    h: usize,
    cfg: &Config,
) {
    let p = pyramid_len(w, h, cfg.levels);
    let mask = cfg.mask_saturated;
    let (pyr, rest) = floats.split_at_mut(p);
    let (raw_level, tmp) = rest.split_at_mut(p);
    let tmp = &mut tmp[..scratch_len(w, h)];
    build_intensity(gray, w, h, cfg.levels, mask, tmp, pyr);
    if let Some(raw) = raw {
        build_intensity(raw, w, h, 1, mask, tmp, &mut raw_level[..w * h]);
    }
}

/// The pyramid [`load_images`] left in `floats` as solver input, level `l` seen by
/// `cameras[l]` (levels past the configured count repeat the coarsest one; `align` never
/// reads them), with the frame's `depth` at the finest level where
/// [`Config::depth_residual`] is on.
pub(crate) fn level_images<'a>(
    floats: &'a [f32],
    w: usize,
    h: usize,
    cfg: &Config,
    cameras: &[PinholeCamera; MAX_LEVELS],
    depth: Option<&'a [f32]>,
) -> [LevelImage<'a>; MAX_LEVELS] {
    core::array::from_fn(|l| {
        let l = l.min(cfg.levels - 1);
        LevelImage {
            image: ImageView::new_trusted(level_slice(floats, w, h, l), w >> l, h >> l),
            camera: cameras[l],
            depth: depth_level(depth.filter(|_| l == 0), w, h, cfg),
        }
    })
}

/// The raw image's finest level as [`load_images`] left it in `floats`, seen by `camera`,
/// with the frame's `depth` where [`Config::depth_residual`] is on.
pub(crate) fn raw_level<'a>(
    floats: &'a [f32],
    w: usize,
    h: usize,
    cfg: &Config,
    camera: PinholeCamera,
    depth: Option<&'a [f32]>,
) -> LevelImage<'a> {
    let start = pyramid_len(w, h, cfg.levels);
    LevelImage {
        image: ImageView::new_trusted(&floats[start..start + w * h], w, h),
        camera,
        depth: depth_level(depth, w, h, cfg),
    }
}

/// A frame's `depth` (checked to be `w * h` long) as the finest level's depth for the
/// solver, read with the configured depth model and range; `None` without a depth or
/// without [`Config::depth_residual`].
pub(crate) fn depth_level<'a>(
    depth: Option<&'a [f32]>,
    w: usize,
    h: usize,
    cfg: &Config,
) -> Option<DepthLevel<'a>> {
    let depth = depth.filter(|_| cfg.depth_residual)?;
    Some(DepthLevel {
        values: ImageView::new_trusted(&depth[..w * h], w, h),
        source: cfg.depth,
        min_depth: cfg.select.min_depth,
        max_depth: cfg.select.max_depth,
    })
}

/// The refinement on a raw image's finest level `raw` against a keyframe's raw-image
/// `points` from `start` (keyframe to live, a tracked pose), with the raw image's
/// brightness `affine` (see the module docs): the alignment when it is accepted (its
/// inlier ratio at least `min_ratio`), and the work done. Shared by odometry and
/// relocalization.
pub(crate) fn refine(
    cfg: &Config,
    raw: LevelImage<'_>,
    points: &[KeyPoint],
    start: Se3,
    affine: Affine,
    min_ratio: f32,
) -> (Option<Alignment>, u32) {
    if points.is_empty() {
        return (None, 0);
    }
    let q = &cfg.quality;
    let mut kf: [&[KeyPoint]; MAX_LEVELS] = [&[]; MAX_LEVELS];
    kf[0] = points;
    let align_cfg = AlignConfig {
        max_translation: REFINE_REGION * q.max_jump_translation,
        max_rotation: REFINE_REGION * q.max_jump_rotation,
        ..cfg.align
    };
    let a = align(&[raw], &kf, 1, start, affine, &align_cfg);
    let l = &a.levels[0];
    let ratio = l.inlier_ratio();
    let accepted = l.used
        && l.visible as usize >= q.min_points
        && ratio >= min_ratio
        && a.ref_to_track.is_finite()
        && a.affine.gain >= q.min_gain
        && a.affine.gain <= q.max_gain;
    (accepted.then_some(a), evaluations(&a))
}

impl QualityConfig {
    /// The defaults, usable in `const` contexts.
    pub const DEFAULT: QualityConfig = QualityConfig {
        min_points: 50,
        min_visible_ratio: 0.25,
        min_inlier_ratio: 0.5,
        min_dip_inlier_ratio: 0.1,
        dip_jump_scale: 1.0 / 3.0,
        min_confirmed_inlier_ratio: 0.25,
        min_depth_inlier_ratio: 0.9,
        max_residual_rms: 3.0,
        min_condition: 1e-9,
        min_gain: 0.25,
        max_gain: 4.0,
        max_jump_translation: 0.15,
        max_jump_rotation: 0.25,
    };

    /// The thresholds after `frames_lost` lost frames: the prediction grows less certain
    /// with every lost frame, so the jump limits are multiplied by
    /// `1 + min(frames_lost, MAX_JUMP_WIDENING - 1)` (1x, 2x, ... at most 5x).
    pub fn widened(&self, frames_lost: u32) -> QualityConfig {
        let widen = (1 + frames_lost.min(MAX_JUMP_WIDENING - 1)) as f32;
        let mut q = *self;
        q.max_jump_translation *= widen;
        q.max_jump_rotation *= widen;
        q
    }

    /// `align` with its trust region set to these jump limits (see
    /// [`AlignConfig::max_translation`]).
    pub fn trust_region(&self, align: &AlignConfig) -> AlignConfig {
        AlignConfig {
            max_translation: TRUST_REGION * self.max_jump_translation,
            max_rotation: TRUST_REGION * self.max_jump_rotation,
            ..*align
        }
    }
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
    /// New keyframe when a tracked frame's inlier ratio falls below this: the keyframe no
    /// longer explains the image well (the light changed, the view moved on), so it is
    /// refreshed from a frame whose pose is still trusted, before frames are lost.
    pub keyframe_inlier_ratio: f32,
    /// Predict each frame with the previous frame's motion (else: the previous pose).
    pub constant_velocity: bool,
    /// Tracked/lost thresholds.
    pub quality: QualityConfig,
    /// Mark clipped pixels (8-bit 0 and 255) and leave them out (see [`crate::align`]).
    pub mask_saturated: bool,
    /// Odometry starts over (a new keyframe at the predicted pose) after this many
    /// consecutive lost frames whose recovery failed; 0: never (the tracker then stays
    /// lost until the keyframe's view returns or [`Tracker::reset`] is called).
    pub restart_after_lost: u32,
    /// Refine every tracked pose on the camera's own image at the finest level (see the
    /// module docs, "Refinement on the raw image"): for a tracker that sees a CAT's
    /// output, given the raw image by [`Tracker::track_refined`]. Off in every preset;
    /// on, the tracker needs [`Buffers::points_len`] keyframe points.
    pub refine: bool,
    /// Align the finest level on the frame's depth too (see [`crate::align`], "Depth"):
    /// each point's depth in the tracking camera against the frame's depth at its
    /// projection. On in [`Config::handheld`]; it needs metric or disparity depth in
    /// every frame (a frame without depth at a point leaves that point photometric).
    pub depth_residual: bool,
}

impl Default for Config {
    fn default() -> Self {
        Config::ethl()
    }
}

impl Config {
    /// ETHL / indoor RGB-D: sigma_I 0.1, depth noise 0.01 m, keyframes every 0.2 m / 15 deg
    /// or below an inlier ratio of 0.6, clipped pixels masked, the affine model off (the
    /// tables run it as a variant), restarts at the first lost frame whose recovery search
    /// failed; the solver and decision defaults of [`AlignConfig::DEFAULT`] and
    /// [`QualityConfig::DEFAULT`]. The other dataset presets derive from it.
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
            keyframe_inlier_ratio: 0.6,
            constant_velocity: true,
            quality: QualityConfig::DEFAULT,
            mask_saturated: true,
            restart_after_lost: 1,
            refine: false,
            depth_residual: false,
        }
    }

    /// ETHL settings with point caps sized for a Cortex-M7 board (1200, 600, 300, 150
    /// points on levels 0-3: 117 KB of keyframe points instead of 299 KB).
    pub const fn embedded() -> Config {
        let mut c = Config::ethl();
        c.select.max_points = [1200, 600, 300, 150, 0, 0];
        c
    }

    /// A hand-held RGB-D camera (a Kinect, Xtion or RealSense class sensor at 30 Hz with
    /// automatic exposure, as in the TUM RGB-D benchmark). What differs from
    /// [`Config::ethl`], field by field:
    /// - `levels` 5 (the fifth with at most 200 points): a hand-held camera turns by
    ///   several degrees between frames, and the coarsest level sets how far the
    ///   alignment reaches (at 640x480 it is 40x30). The frame size must then divide by
    ///   16 with a coarsest level of at least 8x8: 256x192 and up, not 128x96;
    /// - `select.min_depth` 0.3 m and `select.max_depth` 6 m: the range in which such
    ///   sensors measure (nearer is no reading, farther is noise);
    /// - `depth`: noise `0.005 + 0.0025 z^2` m, the structured-light law (about 7.5 mm at
    ///   1 m, 15 mm at 2 m, 45 mm at 4 m) instead of a constant 0.01 m;
    /// - `align.affine` on: the camera changes exposure and gain between frames, and a
    ///   map is relocalized in other light; clipped pixels are masked (`mask_saturated`,
    ///   as in every preset), so the estimate holds when the light clips;
    /// - `keyframe_rotation` 10 degrees: a hand-held camera turns fast and in place, and
    ///   a keyframe 15 degrees away shares too little of the view;
    /// - `restart_after_lost` 3: a hand-held camera loses single frames to motion blur and
    ///   brief occlusions, after which the view returns, and the exposure changes are
    ///   followed by the affine model; so the keyframe is kept (and searched against)
    ///   for two lost frames before odometry starts over;
    /// - `depth_residual` on: every frame of such a camera has its depth, and aligning
    ///   the finest level on it too (see [`crate::align`], "Depth") lowers the RPE of
    ///   the TUM fixture from 6.1 mm / 0.491 deg to 4.2 mm / 0.441 deg a frame; on the
    ///   coarser levels as well it gave no more (0.443 deg) at twice the cost.
    ///
    /// The rest is ETHL's: the point caps of the first four levels, sigma_I 0.1, the Huber threshold,
    /// keyframes every 0.2 m or when the inlier ratio falls below 0.6, the quality
    /// thresholds (the dip rule included: motion blur of a hand-held camera lowers the
    /// inlier ratio of frames whose pose is right, 0.14 to 0.24 on the TUM fixture).
    pub const fn handheld() -> Config {
        let mut c = Config::ethl();
        c.levels = 5;
        c.select.min_depth = 0.3;
        c.select.max_depth = 6.0;
        c.depth = DepthSource::Metric {
            sigma0: 0.005,
            k: 0.0025,
        };
        c.align.affine = true;
        c.keyframe_rotation = 10f32.to_radians();
        c.restart_after_lost = 3;
        c.depth_residual = true;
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

    /// Total keyframe point capacity the configuration asks for; saturates at
    /// `usize::MAX` (a length no buffer has, so [`Tracker::new`] refuses it) when the caps
    /// sum past `usize`.
    pub const fn points_capacity(&self) -> usize {
        let levels = if self.levels < MAX_LEVELS {
            self.levels
        } else {
            MAX_LEVELS
        };
        let mut total: usize = 0;
        let mut l = 0;
        while l < levels {
            total = total.saturating_add(self.select.max_points[l]);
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
    /// The estimated brightness gain is outside `min_gain ..= max_gain`: no exposure
    /// change a camera makes (a blackout, a glare), so the pose is not trusted.
    Exposure,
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
    /// Consecutive frames lost before this one (on the frame that recovers: the frames
    /// the recovery took).
    pub frames_lost: u32,
    /// Tracked by the momentary-dip rule (see the module docs).
    pub dip: bool,
    /// Depth inliers over the finest level's points with a depth residual (0 without
    /// one).
    pub depth_inlier_ratio: f32,
    /// Tracked by the depth-confirmed rule (see the module docs).
    pub depth_confirmed: bool,
    /// The recovery search ran on this frame.
    pub recovery: bool,
    /// Point residual evaluations over all alignments of this frame (the work of the
    /// frame, for the recovery budget).
    pub evaluations: u32,
    /// The pose is the refinement on the raw image ([`Config::refine`]).
    pub refined: bool,
}

impl TrackStats {
    /// The statistics of a frame that could not be aligned at all.
    pub const NONE: TrackStats = TrackStats {
        levels: [LevelStats {
            iterations: 0,
            points: 0,
            visible: 0,
            inliers: 0,
            clipped: 0,
            depth_visible: 0,
            depth_inliers: 0,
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
        frames_lost: 0,
        dip: false,
        depth_inlier_ratio: 0.0,
        depth_confirmed: false,
        recovery: false,
        evaluations: 0,
        refined: false,
    };
}

/// How the frames after a loss went: shared by [`VoStats`] and
/// [`crate::reloc::RelocStats`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RecoveryStats {
    /// Frames tracked by the momentary-dip rule.
    pub dips: usize,
    /// Frames that ran the recovery search.
    pub searches: usize,
    /// Lost frames before each recovery, summed over the recoveries (divide by the
    /// recoveries for the mean frames to recover).
    pub frames_to_recover: usize,
    /// The most lost frames before one recovery.
    pub longest_recovery: usize,
}

impl RecoveryStats {
    /// Counts one frame's outcome; true when the frame is a recovery (tracked after lost
    /// frames). The counts saturate at `usize::MAX`.
    pub fn record(&mut self, tracked: bool, stats: &TrackStats) -> bool {
        self.dips = self.dips.saturating_add(stats.dip as usize);
        self.searches = self.searches.saturating_add(stats.recovery as usize);
        let recovered = tracked && stats.frames_lost > 0;
        if recovered {
            let n = stats.frames_lost as usize;
            self.frames_to_recover = self.frames_to_recover.saturating_add(n);
            self.longest_recovery = self.longest_recovery.max(n);
        }
        recovered
    }
}

/// Counts over all frames since construction (saturating at `usize::MAX`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct VoStats {
    /// Frames processed.
    pub frames: usize,
    /// Frames tracked.
    pub tracked: usize,
    /// Frames lost.
    pub lost: usize,
    /// Tracked frames that follow a lost frame, without a restart between.
    pub recoveries: usize,
    /// Keyframes made (the first ones and restarts included).
    pub keyframes: usize,
    /// Restarts after [`Config::restart_after_lost`] lost frames.
    pub restarts: usize,
    /// Dips, recovery searches and frames to recover.
    pub recovery: RecoveryStats,
    /// Tracked frames whose pose is the refinement on the raw image ([`Config::refine`]).
    pub refined: usize,
}

/// Residual evaluations of an alignment: points times evaluations, over its levels.
pub(crate) fn evaluations(a: &Alignment) -> u32 {
    a.levels
        .iter()
        .map(|l| l.points.saturating_mul(l.iterations as u32))
        .fold(0u32, u32::saturating_add)
}

/// The first level of the coarse search: the two coarsest levels of `levels` (all of
/// them for one or two levels).
pub(crate) const fn search_level(levels: usize) -> usize {
    levels.saturating_sub(2)
}

/// Coarse score of a search alignment: inliers at level `finest` over its points.
pub(crate) fn search_score(a: &Alignment, finest: usize) -> f32 {
    let l = &a.levels[finest];
    if l.used && l.points > 0 {
        l.inliers as f32 / l.points as f32
    } else {
        0.0
    }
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
    /// Saturates at `usize::MAX` (a length no buffer has, so [`Tracker::new`] refuses it)
    /// when the total overflows `usize`, as it can for a huge size on a 32-bit target.
    pub const fn f32_len(width: usize, height: usize, levels: usize) -> usize {
        pyramid_len(width, height, levels)
            .saturating_mul(2)
            .saturating_add(scratch_len(width, height))
    }

    /// Keyframe points needed for `config`: [`Config::points_capacity`], and with
    /// [`Config::refine`] one more finest level (the raw image's points).
    pub const fn points_len(config: &Config) -> usize {
        let base = config.points_capacity();
        if config.refine {
            base.saturating_add(config.select.max_points[0])
        } else {
            base
        }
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
    /// Reference (keyframe) to the previous frame (its prediction when it was lost).
    last_ref_to_track: Se3,
    /// Reference to the last tracked frame.
    last_good: Se3,
    /// Camera to world of the previous frame (always finite).
    last_pose: Se3,
    /// Motion from the previous frame to the one before it (camera frames): `prev_from_prevprev`.
    velocity: Se3,
    affine: Affine,
    /// Consecutive lost frames before the next one.
    frames_lost: u32,
    /// The previous frame was a dip.
    prev_dip: bool,
    /// Points of the keyframe's raw image ([`Config::refine`]; 0 without one).
    raw_count: usize,
    /// Brightness of the live raw image against the keyframe's.
    raw_affine: Affine,
    stats: VoStats,
}

impl<F: AsRef<[f32]> + AsMut<[f32]>, K: AsRef<[KeyPoint]> + AsMut<[KeyPoint]>> Tracker<F, K> {
    /// A tracker for `width x height` frames seen by `camera` (level-0 intrinsics).
    ///
    /// # Errors
    /// [`TrackError`] when the size does not support the levels, the camera is invalid,
    /// or a buffer is too small (a size or point caps whose storage overflows `usize`
    /// needs `usize::MAX` elements, so it is always too small).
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
        let needed = Buffers::<F, K>::points_len(&cfg);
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
            last_good: Se3::IDENTITY,
            last_pose: Se3::IDENTITY,
            velocity: Se3::IDENTITY,
            affine: Affine::IDENTITY,
            frames_lost: 0,
            prev_dip: false,
            raw_count: 0,
            raw_affine: Affine::IDENTITY,
            stats: VoStats::default(),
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

    /// Counts since construction.
    pub fn stats(&self) -> &VoStats {
        &self.stats
    }

    /// Forgets the keyframe; the next frame becomes the first keyframe at `camera_to_world`
    /// (the identity when `camera_to_world` is not finite, so no pose is ever NaN).
    pub fn reset(&mut self, camera_to_world: Se3) {
        let pose = if camera_to_world.is_finite() {
            camera_to_world
        } else {
            Se3::IDENTITY
        };
        self.has_keyframe = false;
        self.initial_pose = pose;
        self.last_pose = pose;
        self.velocity = Se3::IDENTITY;
        self.last_ref_to_track = Se3::IDENTITY;
        self.last_good = Se3::IDENTITY;
        self.affine = Affine::IDENTITY;
        self.frames_lost = 0;
        self.prev_dip = false;
    }

    /// The active keyframe, if any (with its raw image's points under [`Config::refine`]:
    /// what a map keeps for the refinement in relocalization).
    pub fn keyframe(&self) -> Option<KeyframeView<'_>> {
        self.has_keyframe.then(|| KeyframeView {
            camera_to_world: self.keyframe_to_world,
            levels: level_points(&self.cfg, self.buf.points.as_ref(), &self.counts),
            raw: self.raw_points(),
        })
    }

    fn check_frame(&self, frame: &Frame<'_>, raw: Option<Gray<'_>>) -> Result<(), TrackError> {
        let expected = self.width * self.height;
        if frame.gray.len() != expected {
            return Err(TrackError::FrameSize {
                what: "gray",
                expected,
                found: frame.gray.len(),
            });
        }
        if let Some(raw) = raw.filter(|r| r.len() != expected) {
            return Err(TrackError::FrameSize {
                what: "raw gray",
                expected,
                found: raw.len(),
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

    /// Builds the frame's intensity pyramid into the working buffer, and the raw image's
    /// finest level ([`Config::refine`]) where the depth pyramid goes: the depth pyramid
    /// is only built, and used, when a keyframe is made, after the raw image's last use.
    fn load(&mut self, frame: &Frame<'_>, raw: Option<Gray<'_>>) {
        let (w, h) = (self.width, self.height);
        let floats = self.buf.floats.as_mut();
        load_images(floats, frame.gray, raw, w, h, &self.cfg);
    }

    /// The loaded raw image's finest level ([`Config::refine`] only; until a keyframe is
    /// made, see [`Tracker::load`]).
    fn raw_level<'a>(&'a self, depth: &'a [f32]) -> LevelImage<'a> {
        let (w, h) = (self.width, self.height);
        let floats = self.buf.floats.as_ref();
        raw_level(floats, w, h, &self.cfg, self.cameras[0], Some(depth))
    }

    /// The keyframe's raw-image points (empty without [`Config::refine`]).
    fn raw_points(&self) -> &[KeyPoint] {
        let start = self.cfg.points_capacity();
        &self.buf.points.as_ref()[start..start + self.raw_count]
    }

    /// Makes the loaded frame the active keyframe at `camera_to_world`; with `raw` (the
    /// frame's raw image was loaded) it also selects the raw image's finest-level points
    /// (first: the depth pyramid is built over the raw image, see [`Tracker::load`]).
    fn make_keyframe(&mut self, frame: &Frame<'_>, camera_to_world: Se3, raw: bool) {
        let (w, h, l) = (self.width, self.height, self.cfg.levels);
        let p = pyramid_len(w, h, l);
        let floats = self.buf.floats.as_mut();
        let (pyr, rest) = floats.split_at_mut(p);
        let dpyr = &mut rest[..p];
        let points = self.buf.points.as_mut();
        let (level_points, raw_points) = points.split_at_mut(self.cfg.points_capacity());
        self.raw_count = if raw {
            // The depth pyramid's finest level is the frame's depth as it is.
            let input = LevelInput {
                image: &dpyr[..w * h],
                depth: &frame.depth[..w * h],
                width: w,
                height: h,
                camera: self.cameras[0],
                source: self.cfg.depth,
            };
            let cap = self.cfg.select.max_points[0];
            select_level(&input, &self.cfg.select, cap, raw_points)
        } else {
            0
        };
        build_depth(frame.depth, w, h, l, dpyr);
        self.counts =
            build_keyframe_points(&self.cfg, &self.cameras, pyr, dpyr, w, h, level_points);
        self.raw_affine = Affine::IDENTITY;
        self.keyframe_to_world = camera_to_world;
        self.has_keyframe = true;
        self.last_ref_to_track = Se3::IDENTITY;
        self.last_good = Se3::IDENTITY;
        self.affine = Affine::IDENTITY;
        self.stats.keyframes = self.stats.keyframes.saturating_add(1);
    }

    /// The loaded pyramid as solver input, with the frame's `depth` ([`level_images`]).
    fn level_images<'a>(&'a self, depth: &'a [f32]) -> [LevelImage<'a>; MAX_LEVELS] {
        let floats = self.buf.floats.as_ref();
        let (w, h) = (self.width, self.height);
        level_images(floats, w, h, &self.cfg, &self.cameras, Some(depth))
    }

    /// True when at least half of the loaded frame's coarsest level is usable (not
    /// masked): a frame that may restart odometry.
    fn mostly_usable(&self) -> bool {
        let l = self.cfg.levels - 1;
        let level = level_slice(self.buf.floats.as_ref(), self.width, self.height, l);
        2 * level.iter().filter(|v| !v.is_nan()).count() >= level.len()
    }

    /// The recovery search against the active keyframe (see the module docs): returns the
    /// refined alignment, the start it was measured from, and the work done.
    fn search(
        &self,
        quality: &QualityConfig,
        depth: &[f32],
    ) -> (Status, TrackStats, Alignment, u32) {
        let kf = level_points(&self.cfg, self.buf.points.as_ref(), &self.counts);
        let images = self.level_images(depth);
        let (levels, align_cfg) = (self.cfg.levels, &quality.trust_region(&self.cfg.align));
        let coarse = search_level(levels);
        let run =
            |start: Se3| align_levels(&images, &kf, coarse, levels, start, self.affine, align_cfg);
        let (from_good, from_keyframe) = (run(self.last_good), run(Se3::IDENTITY));
        let mut work = evaluations(&from_good).saturating_add(evaluations(&from_keyframe));
        let (start, coarse_result) =
            if search_score(&from_keyframe, coarse) > search_score(&from_good, coarse) {
                (Se3::IDENTITY, from_keyframe)
            } else {
                (self.last_good, from_good)
            };
        let a = align(
            &images,
            &kf,
            levels,
            coarse_result.ref_to_track,
            coarse_result.affine,
            align_cfg,
        );
        work = work.saturating_add(evaluations(&a));
        let (status, stats) = assess(quality, &a, start, self.counts[0], false);
        (status, stats, a, work)
    }

    /// Tracks one frame against the active keyframe, updates the keyframe when the motion
    /// exceeds the thresholds (or on a second dip in a row), and returns the pose and
    /// status.
    ///
    /// The first frame after construction or [`Tracker::reset`] becomes the first keyframe.
    /// A lost frame keeps the keyframe and reports the prediction (see the module docs:
    /// recovery and restarts).
    ///
    /// # Errors
    /// [`TrackError::FrameSize`] when a buffer of `frame` has the wrong length.
    pub fn track(&mut self, frame: &Frame<'_>) -> Result<TrackResult, TrackError> {
        self.track_with(frame, None)
    }

    /// [`Tracker::track`] for a frame whose `gray` is a CAT's output, with `raw`, the
    /// camera's own image of the frame (same size): with [`Config::refine`] every tracked
    /// pose is refined on it (see the module docs); without, `raw` is not used.
    ///
    /// # Errors
    /// [`TrackError::FrameSize`] when a buffer of `frame` or `raw` has the wrong length.
    pub fn track_refined(
        &mut self,
        frame: &Frame<'_>,
        raw: Gray<'_>,
    ) -> Result<TrackResult, TrackError> {
        self.track_with(frame, Some(raw).filter(|_| self.cfg.refine))
    }

    fn track_with(
        &mut self,
        frame: &Frame<'_>,
        raw: Option<Gray<'_>>,
    ) -> Result<TrackResult, TrackError> {
        self.check_frame(frame, raw)?;
        self.load(frame, raw);
        if !self.has_keyframe {
            let pose = self.initial_pose;
            self.make_keyframe(frame, pose, raw.is_some());
            let r = self.first_result(pose);
            self.count(&r);
            return Ok(r);
        }
        let predicted = if self.cfg.constant_velocity {
            self.velocity * self.last_ref_to_track
        } else {
            self.last_ref_to_track
        };
        let quality = self.cfg.quality.widened(self.frames_lost);
        let kf = level_points(&self.cfg, self.buf.points.as_ref(), &self.counts);
        let images = self.level_images(frame.depth);
        let mut result = align(
            &images,
            &kf,
            self.cfg.levels,
            predicted,
            self.affine,
            &quality.trust_region(&self.cfg.align),
        );
        let mut work = evaluations(&result);
        let (mut status, mut stats) = assess(
            &quality,
            &result,
            predicted,
            self.counts[0],
            self.frames_lost == 0,
        );
        let searched = status != Status::Tracked && self.counts[0] > 0;
        if searched {
            let (s, st, a, w) = self.search(&quality, frame.depth);
            work = work.saturating_add(w);
            if s == Status::Tracked {
                (status, stats, result) = (s, st, a);
            }
        }
        let tracked = status == Status::Tracked;
        let mut ref_to_track = if tracked {
            result.ref_to_track
        } else {
            predicted
        };
        // The inlier ratio the keyframe decision reads (see the module docs).
        let mut keyframe_ratio = stats.inlier_ratio;
        if tracked && raw.is_some() {
            let (refined, w) = refine(
                &self.cfg,
                self.raw_level(frame.depth),
                self.raw_points(),
                ref_to_track,
                self.raw_affine,
                stats.inlier_ratio.min(REFINE_INLIER_RATIO),
            );
            work = work.saturating_add(w);
            if let Some(a) = refined {
                ref_to_track = a.ref_to_track;
                self.raw_affine = a.affine;
                stats.refined = true;
                let raw_ratio = a.levels[0].inlier_ratio();
                let margin = 0.5 * (quality.min_inlier_ratio + self.cfg.keyframe_inlier_ratio);
                // The raw image postpones a keyframe only while the tracking image keeps
                // a margin above the tracking bar for the frames until then.
                if raw_ratio >= REFINE_INLIER_RATIO && stats.inlier_ratio >= margin {
                    keyframe_ratio = raw_ratio;
                }
            }
        }
        let mut camera_to_world = (self.keyframe_to_world * ref_to_track.inverse()).normalized();
        if !camera_to_world.is_finite() {
            // Only a keyframe pose near the limits of f32 gets here.
            status = Status::Lost(LostReason::PoseJump);
            camera_to_world = self.last_pose;
        }
        let tracked = status == Status::Tracked;
        stats.frames_lost = self.frames_lost;
        stats.recovery = searched;
        stats.evaluations = work;
        if tracked {
            // Velocity only between two consecutive tracked frames.
            if self.frames_lost == 0 {
                self.velocity = ref_to_track * self.last_ref_to_track.inverse();
            }
            self.last_good = ref_to_track;
            self.affine = result.affine;
        }
        self.last_ref_to_track = ref_to_track;
        self.last_pose = camera_to_world;
        let far = ref_to_track.log();
        let moved = libm::sqrtf(far[0] * far[0] + far[1] * far[1] + far[2] * far[2]);
        let restart = !tracked
            && (self.counts[0] == 0
                || (self.cfg.restart_after_lost > 0
                    && self.frames_lost.saturating_add(1) >= self.cfg.restart_after_lost
                    && self.mostly_usable()));
        let new_keyframe = restart
            || (tracked
                && ((stats.dip && self.prev_dip)
                    || (!stats.dip && keyframe_ratio < self.cfg.keyframe_inlier_ratio)
                    || moved > self.cfg.keyframe_translation
                    || ref_to_track.rotation_angle() > self.cfg.keyframe_rotation));
        let r = TrackResult {
            camera_to_world,
            status,
            new_keyframe,
            stats,
        };
        self.count(&r);
        self.frames_lost = if tracked || restart {
            0
        } else {
            self.frames_lost.saturating_add(1)
        };
        self.prev_dip = stats.dip;
        if restart {
            self.stats.restarts = self.stats.restarts.saturating_add(1);
        }
        if new_keyframe {
            self.make_keyframe(frame, camera_to_world, raw.is_some());
        }
        Ok(r)
    }

    /// Counts a frame's outcome in [`Tracker::stats`].
    fn count(&mut self, r: &TrackResult) {
        let tracked = r.status == Status::Tracked;
        let s = &mut self.stats;
        s.frames = s.frames.saturating_add(1);
        s.tracked = s.tracked.saturating_add(tracked as usize);
        s.lost = s.lost.saturating_add(!tracked as usize);
        s.refined = s.refined.saturating_add(r.stats.refined as usize);
        s.recoveries = s
            .recoveries
            .saturating_add(s.recovery.record(tracked, &r.stats) as usize);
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
                inlier_ratio: 1.0,
                visible_ratio: 1.0,
                residual_rms: 0.0,
                condition: 1.0,
                frames_lost: self.frames_lost,
                ..TrackStats::NONE
            },
        }
    }
}

/// Applies the documented tracked/lost tests to an alignment: `predicted` is the pose the
/// jump test measures from, and `after_tracked` says whether the frame before was
/// tracked (only then may a momentary dip pass).
pub fn assess(
    q: &QualityConfig,
    a: &Alignment,
    predicted: Se3,
    keyframe_points: usize,
    after_tracked: bool,
) -> (Status, TrackStats) {
    let fin = &a.levels[0];
    let inlier_ratio = fin.inlier_ratio();
    let visible_ratio = if keyframe_points > 0 {
        (u64::from(fin.visible) + u64::from(fin.clipped)) as f32 / keyframe_points as f32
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
    let mut stats = TrackStats {
        levels: a.levels,
        inlier_ratio,
        visible_ratio,
        residual_rms: a.residual_rms,
        condition,
        jump_translation: jump.translation_norm(),
        jump_rotation: jump.rotation_angle(),
        affine: a.affine,
        hessian: a.hessian,
        ..TrackStats::NONE
    };
    let within = |scale: f32| {
        stats.jump_translation <= scale * q.max_jump_translation
            && stats.jump_rotation <= scale * q.max_jump_rotation
    };
    // Below the bar but near the prediction: a dip, or a depth-confirmed frame.
    let near = inlier_ratio < q.min_inlier_ratio && within(q.dip_jump_scale);
    let dip = after_tracked && near && inlier_ratio >= q.min_dip_inlier_ratio;
    let depth_inlier_ratio = fin.depth_inlier_ratio();
    stats.depth_inlier_ratio = depth_inlier_ratio;
    let confirmed = !dip
        && near
        && inlier_ratio >= q.min_confirmed_inlier_ratio
        && 2 * u64::from(fin.depth_visible) >= u64::from(fin.visible)
        && depth_inlier_ratio >= q.min_depth_inlier_ratio;
    let reason = if keyframe_points == 0 {
        Some(LostReason::EmptyKeyframe)
    } else if !fin.used
        || (fin.visible as usize) < q.min_points
        || visible_ratio < q.min_visible_ratio
    {
        Some(LostReason::TooFewPoints)
    } else if !(inlier_ratio >= q.min_inlier_ratio || dip || confirmed) {
        Some(LostReason::LowInlierRatio)
    } else if !(a.residual_rms <= q.max_residual_rms) {
        Some(LostReason::HighResidual)
    } else if !(condition >= q.min_condition) {
        Some(LostReason::IllConditioned)
    } else if !(a.affine.gain >= q.min_gain && a.affine.gain <= q.max_gain) {
        Some(LostReason::Exposure)
    } else if !a.ref_to_track.is_finite() || !within(1.0) {
        Some(LostReason::PoseJump)
    } else {
        None
    };
    stats.dip = dip && reason.is_none();
    stats.depth_confirmed = confirmed && reason.is_none();
    let status = match reason {
        Some(r) => Status::Lost(r),
        None => Status::Tracked,
    };
    (status, stats)
}
