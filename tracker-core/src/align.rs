//! Photometric alignment of a frame against a keyframe: the paper's Section III.
//!
//! Inverse compositional Gauss-Newton (with Levenberg-Marquardt damping) over SE(3),
//! coarse to fine. For a keyframe point `p` with reference intensity `I_r` and the current
//! estimate `T` (reference to tracking), the residual is
//! `e = I_t(pi(T p)) - (g I_r + b)` where `(g, b)` is the optional affine brightness model
//! (fixed at `(1, 0)` unless enabled). The pose Jacobian is the keyframe's precomputed
//! `dI_r/dxi` (the inverse compositional approximation of the paper's equation 10), and
//! an update `delta` is applied as `T <- T exp(delta)^-1`.
//!
//! Each residual is whitened by its own standard deviation,
//! `sigma^2 = sigma_I^2 + G_D^2 sigma_D^2` with `G_D` the derivative of the residual with
//! respect to the keyframe depth at the current pose, and weighted by Huber IRLS on the
//! whitened residual. The default `huber_k = 0.5` (with `sigma_I = 0.1`: residuals beyond
//! 0.05 intensity, about 13 gray levels, are down-weighted) really down-weights outliers;
//! the reference's `k = 10` never does: in the occluder test a 40 x 40 px bright patch
//! moves the estimate by 49 mm with `k = 10`, 20 mm with `k = 1.345` and 7 mm with 0.5.
//!
//! # Saturated pixels
//! A tracking image may mark pixels as unusable with NaN: the trackers do so for clipped
//! pixels (0 or 255; see [`crate::vo::Config::mask_saturated`]), and the pyramid blurs
//! only the unmarked pixels into its coarser levels, marking a coarse pixel only where
//! most of its blur footprint is marked (see [`crate::pyramid`]). A point whose bilinear
//! sample touches a marked pixel is counted in [`LevelStats::clipped`] and left out of the
//! cost, so a clipped region (an over-exposed window, the black corners of an undistorted
//! image, the paper's affine `light` that clips everything above 0.6) neither pulls the
//! pose nor biases the brightness estimate: a clipped pixel says nothing about
//! `g I_r + b`.
//!
//! # Brightness
//! With [`AlignConfig::affine`] on, gain and bias are solved with the pose on every level
//! but the finest, which keeps them (it holds half of the points, and the brightness
//! change is the same at every level). The Huber
//! weights make that estimate robust to the points whose brightness changed otherwise
//! (shadows, highlights), and the clipped points are out of it. Where no estimate is at
//! hand (the first frame against a map made in other light, a recovery),
//! [`estimate_affine`] gives a starting one from the mean and spread of the reference and
//! live intensities.
//!
//! # Depth
//! A level given the tracking frame's own depth ([`LevelImage::depth`]; the trackers give
//! it to the finest level with [`crate::vo::Config::depth_residual`]) adds, per visible
//! point, a second residual: the live depth at the point's projection (bilinear, from a
//! 2x2 neighbourhood of valid, in-range depths that agree to within
//! [`DEPTH_EDGE_RATIO`]; elsewhere none) minus the point's depth in the tracking camera,
//! `e_z = D_t(pi(T p)) - (T p)_z`. It is whitened by the noise of both depths
//! (`sigma^2 = sigma_D(D_t)^2 + sigma_D(z_ref)^2`, the depth model's) and Huber-weighted
//! like the photometric one; its Jacobian is the tracking side's (the live depth's image
//! gradient through the projection), computed at each evaluation. It weighs the geometry
//! the photometric term sees poorly: on the real TUM fixture at 640x480 the RPE falls
//! from 6.1 mm / 0.491 deg to 4.2 mm / 0.441 deg a frame (OpenCV's photometric
//! odometry on the same frames: 6.4 mm / 0.467 deg). Only the photometric residuals
//! count in [`LevelStats`] and the tracked/lost decision; the gain and bias, held at the
//! finest level, are untouched by it.

use crate::camera::{DepthSource, PinholeCamera};
use crate::image::ImageView;
use crate::keyframe::KeyPoint;
use crate::lie::Se3;
use crate::math::{solve_spd_leading, Vec3};
use crate::pyramid::{DEPTH_EDGE_RATIO, MAX_LEVELS};

/// Settings of the solver.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AlignConfig {
    /// Image noise standard deviation (intensity in `[0, 1]`).
    pub sigma_intensity: f32,
    /// Huber threshold on the whitened residual.
    pub huber_k: f32,
    /// Maximum residual evaluations per level.
    pub max_iterations: usize,
    /// Stop a level when the pose update norm falls below this.
    pub step_epsilon: f32,
    /// Stop a level after this many consecutive rejected (cost-increasing) steps.
    pub max_rejections: usize,
    /// Solve only for rotation at the coarsest level.
    pub rotation_only_coarsest: bool,
    /// Estimate an affine brightness change (gain, bias) jointly with the pose.
    pub affine: bool,
    /// Fewest visible points for a level to be used. The default 25 leaves out the
    /// coarsest level of a 128x96 pyramid (16x12 pixels, at most 32 points after the
    /// border): a rotation fitted to a dozen points there sent the alignment astray more
    /// often than it helped (relocalization with the int8 CAT on held-out scenes).
    pub min_points: usize,
    /// Trust region: the farthest (metres) an estimate may move from the starting pose;
    /// a step beyond it is rejected like one that raises the cost. The trackers set it
    /// to 1.5 times the jump limit of their decision
    /// ([`crate::vo::QualityConfig::trust_region`]), so the solver stays near its start
    /// instead of sliding off to a far pose; infinite (off) by default.
    pub max_translation: f32,
    /// Trust region: the largest rotation (radians) from the starting pose.
    pub max_rotation: f32,
}

impl AlignConfig {
    /// The defaults (the paper's ETHL noise, this project's Huber threshold), usable in
    /// `const` contexts.
    pub const DEFAULT: AlignConfig = AlignConfig {
        sigma_intensity: 0.1,
        huber_k: 0.5,
        max_iterations: 30,
        step_epsilon: 1e-6,
        max_rejections: 5,
        rotation_only_coarsest: true,
        affine: false,
        min_points: 25,
        max_translation: f32::INFINITY,
        max_rotation: f32::INFINITY,
    };
}

impl Default for AlignConfig {
    fn default() -> Self {
        AlignConfig::DEFAULT
    }
}

/// Affine brightness model: the tracking image is `gain * reference + bias`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Affine {
    /// Multiplicative gain.
    pub gain: f32,
    /// Additive bias (intensity in `[0, 1]`).
    pub bias: f32,
}

impl Affine {
    /// No brightness change.
    pub const IDENTITY: Affine = Affine {
        gain: 1.0,
        bias: 0.0,
    };
}

/// Statistics of one pyramid level.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LevelStats {
    /// Residual evaluations made.
    pub iterations: u16,
    /// Keyframe points of this level.
    pub points: u32,
    /// Points that projected inside the image at the final estimate onto a usable
    /// (unmasked) pixel: the residuals of the cost.
    pub visible: u32,
    /// Visible points with whitened residual within the Huber threshold.
    pub inliers: u32,
    /// Points that projected inside the image onto a saturated (masked) pixel: not visible,
    /// not used.
    pub clipped: u32,
    /// Visible points with a depth residual (the level had the frame's depth and the live
    /// depth at the point's projection was usable); 0 without a depth residual.
    pub depth_visible: u32,
    /// Points of `depth_visible` whose whitened depth residual is within the Huber
    /// threshold.
    pub depth_inliers: u32,
    /// Final mean robust cost per visible point.
    pub cost: f32,
    /// True when the update norm fell below the threshold.
    pub converged: bool,
    /// False when the level had too few visible points and was skipped.
    pub used: bool,
}

impl LevelStats {
    /// Inliers over visible points (0 with none visible).
    pub fn inlier_ratio(&self) -> f32 {
        ratio(self.inliers, self.visible)
    }

    /// Depth inliers over the points with a depth residual (0 with none).
    pub fn depth_inlier_ratio(&self) -> f32 {
        ratio(self.depth_inliers, self.depth_visible)
    }
}

/// `part / whole`, 0 for an empty `whole`.
fn ratio(part: u32, whole: u32) -> f32 {
    if whole > 0 {
        part as f32 / whole as f32
    } else {
        0.0
    }
}

/// The result of [`align`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Alignment {
    /// Reference (keyframe) camera to tracking camera.
    pub ref_to_track: Se3,
    /// Estimated brightness model.
    pub affine: Affine,
    /// Per-level statistics, coarsest level last (index = level).
    pub levels: [LevelStats; MAX_LEVELS],
    /// Gauss-Newton Hessian of the pose at the finest level's final estimate.
    pub hessian: [[f32; 6]; 6],
    /// Root mean square whitened residual at the finest level.
    pub residual_rms: f32,
}

/// One level of the tracking image.
#[derive(Clone, Copy, Debug)]
pub struct LevelImage<'a> {
    /// Intensities in `[0, 1]`.
    pub image: ImageView<'a, f32>,
    /// Intrinsics of the level.
    pub camera: PinholeCamera,
    /// The tracking frame's own depth at this level, for the depth residual (see the
    /// module docs, "Depth"); `None`: photometric residuals only.
    pub depth: Option<DepthLevel<'a>>,
}

/// A tracking frame's depth image at one level (the level's size), as the frame gives it.
#[derive(Clone, Copy, Debug)]
pub struct DepthLevel<'a> {
    /// Raw depth values, read through `source` (invalid ones are left out).
    pub values: ImageView<'a, f32>,
    /// What the values mean and their noise.
    pub source: DepthSource,
    /// Depths (metres) outside `min_depth ..= max_depth` are left out, as in the
    /// keyframes' point selection ([`crate::keyframe::SelectConfig`]).
    pub min_depth: f32,
    /// See `min_depth`.
    pub max_depth: f32,
}

/// The live depth at `(u, v)` and its derivatives `(d/du, d/dv)`, bilinear in the 2x2
/// neighbourhood; `None` unless all four depths are valid, in range and agree to within
/// [`DEPTH_EDGE_RATIO`] (a neighbourhood across a depth edge has no usable depth).
#[inline(always)]
fn sample_depth(d: &DepthLevel<'_>, u: f32, v: f32) -> Option<(f32, f32, f32)> {
    let (raw, fx, fy) = d.values.neighbourhood(u, v)?;
    let [a, b, c, e] = raw.map(|r| match d.source {
        DepthSource::Metric { .. } => r,
        DepthSource::Disparity { fx_baseline, .. } => fx_baseline / r,
    });
    // One test for all four (NaN compares false; a raw value <= 0 or infinite gives a
    // depth <= 0, infinite or NaN, all out of range), the branches of a per-value check
    // being the cost here.
    let (near, far) = (
        d.min_depth.max(f32::MIN_POSITIVE),
        d.max_depth.min(f32::MAX),
    );
    let ok = |z: f32| (z >= near) & (z <= far);
    if !(ok(a) & ok(b) & ok(c) & ok(e)) {
        return None;
    }
    let (lo, hi) = (a.min(b).min(c.min(e)), a.max(b).max(c.max(e)));
    if hi - lo > DEPTH_EDGE_RATIO * lo {
        return None;
    }
    let (top, bottom) = (a + fx * (b - a), c + fx * (e - c));
    let du = (b - a) + fy * ((e - c) - (b - a));
    Some((top + fy * (bottom - top), du, bottom - top))
}

const P: usize = 8;

/// The most points of one level the solver uses (the rest are left out): its counts are
/// `u32`, and twice the count must fit. No keyframe comes near it (a level has thousands).
pub const MAX_LEVEL_POINTS: usize = (u32::MAX / 2) as usize;

/// The first [`MAX_LEVEL_POINTS`] points of `pts`.
fn capped(pts: &[KeyPoint]) -> &[KeyPoint] {
    &pts[..pts.len().min(MAX_LEVEL_POINTS)]
}

struct Accum {
    h: [[f32; P]; P],
    b: [f32; P],
    cost: f32,
    sq: f32,
    visible: u32,
    inliers: u32,
    clipped: u32,
    depth_visible: u32,
    depth_inliers: u32,
}

/// Evaluates all points of a level at `t`, `aff`, accumulating the normal equations of
/// the first `n` parameters (6 = pose, 8 = pose and brightness).
fn evaluate(
    level: &LevelImage<'_>,
    pts: &[KeyPoint],
    t: &Se3,
    aff: Affine,
    cfg: &AlignConfig,
    n: usize,
) -> Accum {
    // One loop per parameter count, so that each accumulates with its count known (the
    // same sums in the same order).
    if n == 8 {
        evaluate_n::<8>(level, pts, t, aff, cfg)
    } else {
        evaluate_n::<6>(level, pts, t, aff, cfg)
    }
}

/// [`evaluate`] of the first `N` parameters.
fn evaluate_n<const N: usize>(
    level: &LevelImage<'_>,
    pts: &[KeyPoint],
    t: &Se3,
    aff: Affine,
    cfg: &AlignConfig,
) -> Accum {
    let n = N;
    let mut acc = Accum {
        h: [[0.0; P]; P],
        b: [0.0; P],
        cost: 0.0,
        sq: 0.0,
        visible: 0,
        inliers: 0,
        clipped: 0,
        depth_visible: 0,
        depth_inliers: 0,
    };
    let cam = &level.camera;
    let r = &t.rotation.matrix;
    let var_i = cfg.sigma_intensity * cfg.sigma_intensity;
    let k = cfg.huber_k;
    let limit = huber_limit(k);
    for kp in pts {
        let p = Vec3::from_array(kp.p);
        let q = *r * p + t.translation;
        if q.z <= 1e-3 {
            continue;
        }
        let iz = 1.0 / q.z;
        let u = cam.fx * q.x * iz + cam.cx;
        let v = cam.fy * q.y * iz + cam.cy;
        let Some(it) = level.image.sample(u, v) else {
            continue;
        };
        if it.is_nan() {
            acc.clipped += 1;
            continue;
        }
        let e = it - (aff.gain * kp.intensity + aff.bias);
        // Derivative of the residual with respect to the keyframe depth at this pose.
        let dq = *r * (p * (1.0 / p.z));
        let du = cam.fx * (dq.x - q.x * iz * dq.z) * iz;
        let dv = cam.fy * (dq.y - q.y * iz * dq.z) * iz;
        let gd = aff.gain * (kp.grad[0] * du + kp.grad[1] * dv) * kp.depth_sigma;
        let inv_var = 1.0 / (var_i + gd * gd);
        let ew2 = e * e * inv_var;
        let (hw, rho, inlier) = huber(ew2, k, limit);
        if inlier {
            acc.inliers += 1;
        }
        acc.visible += 1;
        acc.cost += rho;
        acc.sq += ew2;
        let w = inv_var * hw;
        let mut a = [0.0f32; P];
        for i in 0..6 {
            a[i] = -aff.gain * kp.jacobian[i];
        }
        a[6] = -kp.intensity;
        a[7] = -1.0;
        accumulate(&mut acc, &a, w, e, n);
        if let Some(d) = &level.depth {
            if let Some((z, dzu, dzv)) = sample_depth(d, u, v) {
                depth_residual(
                    &mut acc,
                    d.source,
                    kp,
                    (p, q, iz),
                    (z, dzu, dzv),
                    (r, cam, k, limit),
                );
            }
        }
    }
    for i in 0..n {
        for j in 0..i {
            acc.h[i][j] = acc.h[j][i];
        }
    }
    acc
}

/// Adds `w a a^T` and `w a e` to the normal equations of the first `n` parameters.
#[inline(always)]
fn accumulate(acc: &mut Accum, a: &[f32; P], w: f32, e: f32, n: usize) {
    for i in 0..n {
        let wa = w * a[i];
        acc.b[i] += wa * e;
        for j in i..n {
            acc.h[i][j] += wa * a[j];
        }
    }
}

/// Adds the depth residual of keyframe point `kp` (`p` in the keyframe, `q = R p + t` in
/// the tracking camera, `iz = 1 / q_z`) where the live depth at its projection is `z`
/// with image derivatives `(dzu, dzv)`: `e = z - q_z`, whitened by the noise of both
/// depths and Huber-weighted; its Jacobian is that of the tracking-side warp under the
/// solver's update `T <- T exp(delta)^-1`, `dq/d(rho, phi) = (-R, R [p]x)`.
#[inline(always)]
fn depth_residual(
    acc: &mut Accum,
    source: DepthSource,
    kp: &KeyPoint,
    (p, q, iz): (Vec3, Vec3, f32),
    (z, dzu, dzv): (f32, f32, f32),
    (r, cam, k, limit): (&crate::math::Mat3, &PinholeCamera, f32, f32),
) {
    let e = z - q.z;
    // d e / d q: the live depth's image gradient through the projection, minus q_z.
    let g = Vec3::new(
        dzu * cam.fx * iz,
        dzv * cam.fy * iz,
        -(dzu * cam.fx * q.x + dzv * cam.fy * q.y) * iz * iz - 1.0,
    );
    let m = r.transpose() * g;
    let rot = m.cross(p);
    let mut a = [0.0f32; P];
    a[..6].copy_from_slice(&[-m.x, -m.y, -m.z, rot.x, rot.y, rot.z]);
    let (s_live, s_key) = (source.depth_sigma(z), kp.depth_sigma);
    let inv_var = 1.0 / (s_live * s_live + s_key * s_key);
    let (hw, rho, inlier) = huber(e * e * inv_var, k, limit);
    acc.depth_visible += 1;
    acc.depth_inliers += u32::from(inlier);
    acc.cost += rho;
    accumulate(acc, &a, inv_var * hw, e, 6);
}

/// The Huber threshold `k` on the squared whitened residual: the greatest `t` with
/// `sqrtf(t) <= k` (`-1` where no residual is within a negative or NaN `k`). `sqrtf` is
/// correctly rounded and so never decreasing: for every squared residual `x` (zero,
/// positive, infinite or NaN), `x <= t` exactly when `sqrtf(x) <= k`, and an inlier
/// needs no root. `k * k` is within a few steps of it.
fn huber_limit(k: f32) -> f32 {
    if !(k >= 0.0) {
        return -1.0;
    }
    if k == f32::INFINITY {
        return k;
    }
    let step =
        |t: f32, up: bool| f32::from_bits(if up { t.to_bits() + 1 } else { t.to_bits() - 1 });
    let mut t = (k * k).min(f32::MAX);
    while t > 0.0 && libm::sqrtf(t) > k {
        t = step(t, false);
    }
    while t < f32::MAX && libm::sqrtf(step(t, true)) <= k {
        t = step(t, true);
    }
    t
}

/// The Huber IRLS weight and cost of a squared whitened residual `ew2` at threshold `k`,
/// and whether it is an inlier (within `k`); `limit` is [`huber_limit`]`(k)`, which
/// spares an inlier the square root (the result is the same bit for bit).
#[inline(always)]
fn huber(ew2: f32, k: f32, limit: f32) -> (f32, f32, bool) {
    if ew2 <= limit {
        (1.0, 0.5 * ew2, true)
    } else {
        let ew = libm::sqrtf(ew2);
        (k / ew, k * (ew - 0.5 * k), false)
    }
}

/// Solves the damped normal equations for the active parameters and scatters the step
/// back to the full 8-vector (pose 0..6, gain 6, bias 7).
fn solve_step(acc: &Accum, active: &[usize], lambda: f32) -> Option<[f32; P]> {
    let m = active.len();
    let mut a = [[0.0f32; P]; P];
    let mut b = [0.0f32; P];
    for (i, &pi) in active.iter().enumerate() {
        for (j, &pj) in active.iter().enumerate() {
            a[i][j] = acc.h[pi][pj];
        }
        a[i][i] *= 1.0 + lambda;
        b[i] = -acc.b[pi];
    }
    let x = solve_spd_leading(&a, &b, m)?;
    let mut full = [0.0f32; P];
    for (i, &pi) in active.iter().enumerate() {
        full[pi] = x[i];
    }
    Some(full)
}

fn apply(t: &Se3, aff: Affine, step: &[f32; P]) -> (Se3, Affine) {
    let mut xi = [0.0f32; 6];
    xi.copy_from_slice(&step[..6]);
    let t_new = *t * Se3::exp(&xi).inverse();
    let aff_new = Affine {
        gain: (aff.gain + step[6]).max(0.05),
        bias: aff.bias + step[7],
    };
    (t_new, aff_new)
}

/// Aligns a tracking image pyramid with a keyframe, coarse to fine.
///
/// `levels[l]` and `keyframe[l]` are level `l` of the image and the keyframe points
/// (level 0 is the finest); only the first `n_levels` are used. Starting from `init`
/// (reference to tracking), each level refines the previous level's result. Never fails:
/// levels with too few visible points are skipped and reported in [`LevelStats::used`].
/// A level uses at most [`MAX_LEVEL_POINTS`] points and [`u16::MAX`] evaluations (whatever
/// [`AlignConfig::max_iterations`] says), so its counts never overflow.
pub fn align(
    levels: &[LevelImage<'_>],
    keyframe: &[&[KeyPoint]; MAX_LEVELS],
    n_levels: usize,
    init: Se3,
    init_affine: Affine,
    cfg: &AlignConfig,
) -> Alignment {
    align_levels(levels, keyframe, 0, n_levels, init, init_affine, cfg)
}

/// [`align`] over levels `finest .. n_levels` only (coarsest first), so that a search can
/// try several starting poses on the cheap coarse levels and refine only the best one.
/// The Hessian and the RMS residual of the result are those of level `finest`.
pub fn align_levels(
    levels: &[LevelImage<'_>],
    keyframe: &[&[KeyPoint]; MAX_LEVELS],
    finest: usize,
    n_levels: usize,
    init: Se3,
    init_affine: Affine,
    cfg: &AlignConfig,
) -> Alignment {
    let n_levels = n_levels.min(levels.len()).min(MAX_LEVELS);
    let mut t = init;
    let mut aff = init_affine;
    let mut stats = [LevelStats::default(); MAX_LEVELS];
    let mut out = Alignment {
        ref_to_track: init,
        affine: init_affine,
        levels: stats,
        hessian: [[0.0; 6]; 6],
        residual_rms: f32::INFINITY,
    };
    const FULL: [usize; 8] = [0, 1, 2, 3, 4, 5, 6, 7];
    const ROT: [usize; 5] = [3, 4, 5, 6, 7];
    for l in (finest.min(n_levels)..n_levels).rev() {
        let level = &levels[l];
        let pts = capped(keyframe[l]);
        // The brightness is solved on the coarser levels and held at level 0 (with more
        // than one level): the finest level has half the points, and the gain and bias
        // are the same at every level.
        let n = if cfg.affine && (l > 0 || n_levels == 1) {
            8
        } else {
            6
        };
        let active: &[usize] = if cfg.rotation_only_coarsest && l == n_levels - 1 && n_levels > 1 {
            &ROT[..n - 3]
        } else {
            &FULL[..n]
        };
        let st = &mut stats[l];
        st.points = pts.len() as u32;
        let mut acc = evaluate(level, pts, &t, aff, cfg, n);
        st.iterations = 1;
        if (acc.visible as usize) < cfg.min_points {
            st.visible = acc.visible;
            st.clipped = acc.clipped;
            st.depth_visible = acc.depth_visible;
            st.depth_inliers = acc.depth_inliers;
            continue;
        }
        st.used = true;
        let mut lambda = 1e-4f32;
        let mut rejections = 0;
        let max_iterations = cfg.max_iterations.min(u16::MAX as usize);
        // Each rejection multiplies the damping by 8 or more: after 51 in a row it is
        // infinite (from its floor of 1e-7), no step solves, and every further pass is a
        // rejection too. So capping the limit changes no result, and a huge
        // `max_rejections` cannot loop (almost) forever.
        let max_rejections = cfg.max_rejections.min(64);
        while (st.iterations as usize) < max_iterations {
            let Some(step) = solve_step(&acc, active, lambda) else {
                lambda *= 10.0;
                rejections += 1;
                if rejections >= max_rejections {
                    break;
                }
                continue;
            };
            let (t_try, aff_try) = apply(&t, aff, &step);
            if !t_try.is_finite() {
                break;
            }
            let moved = init.inverse() * t_try;
            if !(moved.translation_norm() <= cfg.max_translation
                && moved.rotation_angle() <= cfg.max_rotation)
            {
                rejections += 1;
                lambda *= 8.0;
                if rejections >= max_rejections {
                    break;
                }
                continue;
            }
            let acc_try = evaluate(level, pts, &t_try, aff_try, cfg, n);
            st.iterations += 1;
            let enough =
                acc_try.visible as usize >= cfg.min_points && 2 * acc_try.visible >= acc.visible;
            let mean = |a: &Accum| a.cost / a.visible.max(1) as f32;
            if enough && mean(&acc_try) <= mean(&acc) {
                t = t_try.normalized();
                aff = aff_try;
                acc = acc_try;
                rejections = 0;
                lambda = (lambda * 0.25).max(1e-7);
                let norm2: f32 = step[..6].iter().map(|v| v * v).sum();
                if norm2 < cfg.step_epsilon * cfg.step_epsilon {
                    st.converged = true;
                    break;
                }
            } else {
                rejections += 1;
                lambda *= 8.0;
                if rejections >= max_rejections {
                    break;
                }
            }
        }
        st.visible = acc.visible;
        st.inliers = acc.inliers;
        st.clipped = acc.clipped;
        st.depth_visible = acc.depth_visible;
        st.depth_inliers = acc.depth_inliers;
        st.cost = acc.cost / acc.visible.max(1) as f32;
        if l == finest {
            for i in 0..6 {
                out.hessian[i][..6].copy_from_slice(&acc.h[i][..6]);
            }
            out.residual_rms = libm::sqrtf(acc.sq / acc.visible.max(1) as f32);
        }
    }
    out.ref_to_track = t;
    out.affine = aff;
    out.levels = stats;
    out
}

/// Smallest gain [`estimate_affine`] returns.
pub const MIN_GAIN: f32 = 0.1;
/// Largest gain [`estimate_affine`] returns.
pub const MAX_GAIN: f32 = 10.0;

/// A starting brightness model for `pts` seen at `t` in `level`: the gain that matches the
/// spread (standard deviation) and the bias that matches the mean of the live intensities
/// to the reference ones, over the points that project onto usable pixels. Clipped
/// pixels are masked (see the module docs), so clipping does not bias it. The gain is
/// clamped to `MIN_GAIN ..= MAX_GAIN`.
///
/// Returns `None` when fewer than `min_points` points are usable or the reference
/// intensities have no spread. At most [`MAX_LEVEL_POINTS`] points are used.
pub fn estimate_affine(
    level: &LevelImage<'_>,
    pts: &[KeyPoint],
    t: &Se3,
    min_points: usize,
) -> Option<Affine> {
    let cam = &level.camera;
    let (mut n, mut sr, mut srr, mut sl, mut sll) = (0u32, 0.0f32, 0.0f32, 0.0f32, 0.0f32);
    for kp in capped(pts) {
        let q = t.transform(Vec3::from_array(kp.p));
        if !(q.z > 1e-3) {
            continue;
        }
        let iz = 1.0 / q.z;
        let Some(it) = level
            .image
            .sample(cam.fx * q.x * iz + cam.cx, cam.fy * q.y * iz + cam.cy)
        else {
            continue;
        };
        if it.is_nan() || !kp.intensity.is_finite() {
            continue;
        }
        n += 1;
        sr += kp.intensity;
        srr += kp.intensity * kp.intensity;
        sl += it;
        sll += it * it;
    }
    if (n as usize) < min_points.max(2) {
        return None;
    }
    let inv = 1.0 / n as f32;
    let (mr, ml) = (sr * inv, sl * inv);
    let var_r = srr * inv - mr * mr;
    let var_l = (sll * inv - ml * ml).max(0.0);
    if !(var_r > 1e-8) {
        return None;
    }
    let gain = libm::sqrtf(var_l / var_r).clamp(MIN_GAIN, MAX_GAIN);
    let bias = ml - gain * mr;
    (gain.is_finite() && bias.is_finite()).then_some(Affine { gain, bias })
}

#[cfg(test)]
mod huber_tests {
    use super::huber_limit;
    use crate::test_util::Rng;
    use std::vec;
    use std::vec::Vec;

    /// `x <= huber_limit(k)` is `sqrtf(x) <= k` at the limit, a few steps either side of
    /// it and of `k * k`, on random residuals and on zeros, infinities and NaN, for
    /// thresholds from zero and subnormals to past `sqrt(f32::MAX)`.
    #[test]
    fn limit_decides_as_the_root_does() {
        let mut rng = Rng::new(5);
        let mut ks = vec![0.0, f32::from_bits(1), 1e-20, 0.5, 1.0, 1.345, 2.0, 3.0];
        ks.extend([
            1.8e19,
            1.9e19,
            3e19,
            f32::MAX,
            f32::INFINITY,
            -1.0,
            -0.0,
            f32::NAN,
        ]);
        ks.extend((0..20_000).map(|_| f32::from_bits((rng.next_u64() >> 33) as u32)));
        let around =
            |t: f32| (-8i64..=8).map(move |d| f32::from_bits((t.to_bits() as i64 + d) as u32));
        for &k in &ks {
            let limit = huber_limit(k);
            let mut xs: Vec<f32> = vec![0.0, -0.0, f32::INFINITY, f32::NAN, f32::MAX];
            for t in [limit, k * k] {
                if t.is_finite() && t > 0.0 {
                    xs.extend(around(t).filter(|x| *x >= 0.0));
                }
            }
            xs.extend((0..8).map(|_| f32::from_bits((rng.next_u64() >> 33) as u32)));
            for x in xs {
                assert_eq!(
                    x <= limit,
                    libm::sqrtf(x) <= k,
                    "k {k:e} x {x:e} limit {limit:e}"
                );
            }
        }
    }
}
