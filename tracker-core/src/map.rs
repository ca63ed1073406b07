//! Keyframe maps for teach and repeat: collected during visual odometry (the teach pass),
//! stored in a checked binary file, and read back for relocalization (the repeat pass).
//!
//! - [`MapBuilder`] copies posed keyframes ([`KeyframeView`]s, for example
//!   [`crate::vo::Tracker::keyframe`] whenever a frame reports `new_keyframe`) into
//!   caller-provided point storage and a keyframe table of fixed capacity `MAX_KEYFRAMES`.
//!   Capacity overflow is [`MapError::Full`], never a panic.
//! - [`MapBuilder::serialize`] writes the map file described below into a caller buffer of
//!   [`MapBuilder::serialized_len`] bytes.
//! - [`MapView::parse`] checks a map file once (everything listed under *Checks*) and is then
//!   a zero-copy view of the bytes: keyframe poses are decoded on access and the points of
//!   one keyframe are decoded into a caller-provided scratch slice
//!   ([`MapView::load_keyframe`]), so a map can stay in flash and only the active keyframe
//!   needs RAM. Once parsed, no accessor can fail or panic (out-of-range indices give `None`).
//! - [`read_meta`] checks only the header and returns the sensor a file was built for.
//! - [`KeyframeMap`] is what the relocalizer reads; both types implement it.
//!
//! # File format, version 2
//! Every integer is a `u32` and every real an IEEE-754 `f32`, both little-endian, with no
//! padding. Offsets are in bytes. `K` is the keyframe count and `N` the point count.
//!
//! Header, at offset 0, 64 bytes:
//!
//! | offset | size | field |
//! |-------:|-----:|-------|
//! | 0  | 8 | magic: the ASCII bytes `CATMAP` then two zero bytes |
//! | 8  | 4 | format version, `2` (version `1` is read too, see below) |
//! | 12 | 4 | image width (level-0 pixels) |
//! | 16 | 4 | image height |
//! | 20 | 4 | pyramid levels, `1..=6` |
//! | 24 | 4 | `fx` (f32, level-0 pixels) |
//! | 28 | 4 | `fy` (f32) |
//! | 32 | 4 | `cx` (f32) |
//! | 36 | 4 | `cy` (f32) |
//! | 40 | 4 | depth source tag: `0` metric depth, `1` stereo disparity |
//! | 44 | 4 | depth parameter 0 (f32): `sigma0` (m) for metric, `fx_baseline` (px m) for disparity |
//! | 48 | 4 | depth parameter 1 (f32): `k` (1/m) for metric, `sigma_px` (px) for disparity |
//! | 52 | 4 | `K`, keyframe count |
//! | 56 | 4 | `N`, point count |
//! | 60 | 4 | CRC-32 ([`crate::crc32()`]) of bytes 0 .. 60 |
//!
//! Keyframe table, at offset 64, `80 K` bytes, then the CRC-32 of those `80 K` bytes
//! (4 bytes). Record `i` (at `64 + 80 i`):
//!
//! | offset | size | field |
//! |-------:|-----:|-------|
//! | 0  | 36 | rotation of keyframe camera to world, 9 f32, row-major `r00 r01 r02 r10 .. r22` |
//! | 36 | 12 | translation of keyframe camera to world, 3 f32 (metres) |
//! | 48 | 4  | index of the keyframe's first point in the points section |
//! | 52 | 24 | point count of each pyramid level `0..6` (level 0 first; zero from `levels` on) |
//! | 76 | 4  | point count of the raw image ([`KeyframeView::raw`]; zero without one) |
//!
//! A keyframe's points are contiguous: its levels, level 0 first, then its raw-image
//! points; keyframe `i + 1` starts where keyframe `i` ends (the first index of keyframe 0
//! is 0).
//!
//! Points, at offset `68 + 80 K`, `52 N` bytes, then the CRC-32 of those `52 N` bytes
//! (4 bytes). Point `j` (at `68 + 80 K + 52 j`) is the 13 f32 of
//! [`KeyPoint::to_floats`]: `p.x p.y p.z` (m, keyframe camera frame), `intensity`,
//! `grad.u grad.v`, `depth_sigma` (m), then the 6 `jacobian` entries.
//!
//! The file ends right after the points CRC: its length is exactly `72 + 80 K + 52 N`.
//!
//! Version 1 is version 2 without the raw point count: records of [`RECORD_LEN_V1`] (76)
//! bytes, no raw-image points. [`MapView::parse`] reads both; [`MapBuilder`] writes
//! version 2.
//!
//! # Checks
//! [`MapView::parse`] rejects, with the first failure found in this order:
//! 1. a prefix that differs from the magic ([`MapError::BadMagic`]);
//! 2. fewer bytes than the header or the sizes it declares ([`MapError::Truncated`]);
//! 3. a version other than 1 or [`FORMAT_VERSION`] ([`MapError::UnsupportedVersion`], checked
//!    before the header CRC because another version may lay the header out differently);
//! 4. a CRC that does not match its section ([`MapError::CrcMismatch`]; the header first,
//!    before any of its fields is trusted);
//! 5. header values no camera can have: levels outside `1..=6`, a size that cannot hold
//!    them, non-finite or zero focal lengths, an unknown depth tag, non-finite or negative
//!    depth noise ([`MapError::Inconsistent`]);
//! 6. a camera, size, level count or depth source other than the expected one
//!    ([`MapError::CameraMismatch`]);
//! 7. bytes after the points CRC, non-finite poses, rotations that are not orthonormal
//!    with determinant +1 (to 1e-4), point ranges that are not contiguous or do not cover
//!    the points section, points on levels past `levels`, and points that are not finite,
//!    not in front of the camera (`p.z > 0`) or have a negative depth sigma
//!    ([`MapError::Inconsistent`]).
//!
//! [`MapBuilder::push`] applies the same pose and point checks, so every map it builds
//! parses back; the round trip is bit for bit.

use crate::camera::{DepthSource, PinholeCamera};
use crate::crc32;
use crate::keyframe::{KeyPoint, KeyframeView};
use crate::lie::{Se3, So3};
use crate::math::{Mat3, Vec3};
use crate::pyramid::{supports, MAX_LEVELS};

/// The first 8 bytes of every map file.
pub const MAGIC: [u8; 8] = *b"CATMAP\0\0";

/// The format version this build writes (it reads this one and version 1).
pub const FORMAT_VERSION: u32 = 2;

/// Bytes of the header, its CRC included.
pub const HEADER_LEN: usize = 64;

/// Bytes of one keyframe table record.
pub const RECORD_LEN: usize = 80;

/// Bytes of one keyframe table record in version 1 files (no raw point count).
pub const RECORD_LEN_V1: usize = 76;

/// Bytes of one point.
pub const POINT_LEN: usize = 4 * KeyPoint::FLOATS;

const CRC_LEN: usize = 4;

/// Largest deviation of `R R^T` from the identity accepted as a rotation.
const ROTATION_TOLERANCE: f32 = 1e-4;

// The format stores exactly six level counts and 13 floats per point: a change of either
// constant must come with a new format version.
const _: () = assert!(MAX_LEVELS == 6 && KeyPoint::FLOATS == 13 && POINT_LEN == 52);

/// A section of the map file (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MapSection {
    /// The 64-byte header.
    Header,
    /// The keyframe table.
    Table,
    /// The points.
    Points,
}

impl core::fmt::Display for MapSection {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            MapSection::Header => "header",
            MapSection::Table => "keyframe table",
            MapSection::Points => "points",
        })
    }
}

/// Why a map could not be built, written or read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum MapError {
    /// The bytes end before the header or a section they declare.
    Truncated {
        /// Bytes the file needs.
        needed: usize,
        /// Bytes there are.
        found: usize,
    },
    /// The file does not start with [`MAGIC`].
    BadMagic,
    /// The file has a format version this build cannot read.
    UnsupportedVersion {
        /// The version in the file.
        found: u32,
    },
    /// A section's bytes do not match its CRC-32.
    CrcMismatch {
        /// Which section.
        section: MapSection,
    },
    /// The map was built for another camera, image size, level count or depth source.
    CameraMismatch {
        /// What differs.
        what: &'static str,
    },
    /// The values are well formed but contradict each other or cannot be a map.
    Inconsistent {
        /// What is wrong.
        what: &'static str,
    },
    /// A fixed capacity (keyframe table, point storage, output or scratch buffer) is too small.
    Full {
        /// Which capacity.
        what: &'static str,
        /// Its size (keyframes, points or bytes).
        capacity: usize,
        /// The size needed.
        needed: usize,
    },
}

impl core::fmt::Display for MapError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            MapError::Truncated { needed, found } => {
                write!(f, "map file truncated: {found} bytes, {needed} needed")
            }
            MapError::BadMagic => f.write_str("not a map file (bad magic bytes)"),
            MapError::UnsupportedVersion { found } => write!(
                f,
                "unsupported map format version {found} (this build reads versions 1 to {FORMAT_VERSION})"
            ),
            MapError::CrcMismatch { section } => {
                write!(f, "map {section} section fails its CRC-32 check")
            }
            MapError::CameraMismatch { what } => {
                write!(f, "map was built for a different camera: the {what} differ")
            }
            MapError::Inconsistent { what } => write!(f, "inconsistent map: {what}"),
            MapError::Full {
                what,
                capacity,
                needed,
            } => write!(f, "{what} capacity is {capacity}, {needed} needed"),
        }
    }
}

impl core::error::Error for MapError {}

/// The sensor a map was built with; a map is only usable with exactly the same one.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MapMeta {
    /// Level-0 intrinsics.
    pub camera: PinholeCamera,
    /// Image width (pixels).
    pub width: usize,
    /// Image height (pixels).
    pub height: usize,
    /// Pyramid levels of the keyframes.
    pub levels: usize,
    /// What the depth values meant (and their noise) when the points were made.
    pub depth: DepthSource,
}

impl MapMeta {
    /// Checks that the values can describe a map (the header checks of the module docs).
    fn check(&self) -> Result<(), MapError> {
        let bad = |what| Err(MapError::Inconsistent { what });
        if !supports(self.width, self.height, self.levels)
            || self.width > u32::MAX as usize
            || self.height > u32::MAX as usize
        {
            return bad("image size cannot hold the pyramid levels");
        }
        if !self.camera.is_valid() {
            return bad("camera intrinsics are not finite or have a zero focal length");
        }
        let (_, a, b) = depth_fields(&self.depth);
        if !(a.is_finite() && b.is_finite() && a >= 0.0 && b >= 0.0) {
            return bad("depth noise parameters are not finite and non-negative");
        }
        Ok(())
    }

    /// The first difference from `other`, by name.
    fn mismatch(&self, other: &MapMeta) -> Option<&'static str> {
        if (self.width, self.height) != (other.width, other.height) {
            Some("image sizes")
        } else if self.levels != other.levels {
            Some("pyramid levels")
        } else if self.camera != other.camera {
            Some("intrinsics")
        } else if self.depth != other.depth {
            Some("depth sources")
        } else {
            None
        }
    }
}

fn depth_fields(d: &DepthSource) -> (u32, f32, f32) {
    match *d {
        DepthSource::Metric { sigma0, k } => (0, sigma0, k),
        DepthSource::Disparity {
            fx_baseline,
            sigma_px,
        } => (1, fx_baseline, sigma_px),
    }
}

/// Pose and per-level point counts of one map keyframe.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KeyframeEntry {
    /// Keyframe camera to world.
    pub camera_to_world: Se3,
    /// Points of each level (level 0 first).
    pub counts: [usize; MAX_LEVELS],
    /// Points of the raw image ([`KeyframeView::raw`]), stored after the levels' points.
    pub raw: usize,
}

impl KeyframeEntry {
    /// Total points over all levels and the raw image's (saturating at `usize::MAX`: the
    /// counts are public fields and may come from any [`KeyframeMap`]).
    pub fn point_count(&self) -> usize {
        saturating_sum(&self.counts).saturating_add(self.raw)
    }
}

/// The sum of point counts, saturating at `usize::MAX`: counts from a [`KeyframeMap`]
/// may be anything.
pub(crate) fn saturating_sum(counts: &[usize]) -> usize {
    counts.iter().fold(0, |a, &c| a.saturating_add(c))
}

/// Read access to a keyframe map, in RAM ([`MapBuilder`]) or in a checked file ([`MapView`]).
pub trait KeyframeMap {
    /// The sensor the map was built with.
    fn meta(&self) -> &MapMeta;
    /// Number of keyframes.
    fn keyframe_count(&self) -> usize;
    /// Pose and point counts of keyframe `i`, `None` when `i` is out of range.
    fn keyframe_entry(&self, i: usize) -> Option<KeyframeEntry>;
    /// The most points any one keyframe has: the scratch length
    /// [`KeyframeMap::load_keyframe`] needs for every keyframe.
    fn max_keyframe_points(&self) -> usize;
    /// Point `j` of keyframe `i`, counting over its levels, level 0 first, then its raw
    /// image's (as [`KeyframeMap::load_keyframe`] writes them); `None` when either is out
    /// of range.
    fn keyframe_point(&self, i: usize, j: usize) -> Option<KeyPoint>;

    /// Writes the points of keyframe `i` to the front of `out` (level 0 first, the raw
    /// image's last) and returns the keyframe over them; `None` when `i` is out of range or
    /// `out` is too short.
    fn load_keyframe<'s>(&self, i: usize, out: &'s mut [KeyPoint]) -> Option<KeyframeView<'s>> {
        self.load_levels(i, 0, out)
    }

    /// Like [`KeyframeMap::load_keyframe`] for the levels from `first_level` on only (the
    /// finer levels of the view are empty, and so are the raw image's points unless
    /// `first_level` is 0): the coarse levels a search aligns, at a fraction of the
    /// decoding work.
    fn load_levels<'s>(
        &self,
        i: usize,
        first_level: usize,
        out: &'s mut [KeyPoint],
    ) -> Option<KeyframeView<'s>> {
        let entry = self.keyframe_entry(i)?;
        load_with(&entry, first_level, out, |j| self.keyframe_point(i, j))
    }
}

/// [`KeyframeMap::load_levels`] of `entry` with `point(j)` giving its point `j` (level 0
/// first, the raw image's last): the points from level `first_level` on (with the raw
/// image's when that is 0) go to the front of `out`.
fn load_with<'s>(
    entry: &KeyframeEntry,
    first_level: usize,
    out: &'s mut [KeyPoint],
    point: impl Fn(usize) -> Option<KeyPoint>,
) -> Option<KeyframeView<'s>> {
    let first_level = first_level.min(MAX_LEVELS);
    let mut counts = entry.counts;
    // No buffer holds counts whose sum overflows (any map's counts come here).
    let (skip, rest) = counts.split_at(first_level);
    let checked_sum = |c: &[usize]| c.iter().try_fold(0usize, |a, &n| a.checked_add(n));
    let (skip, n) = (checked_sum(skip)?, checked_sum(rest)?);
    let raw = if first_level == 0 { entry.raw } else { 0 };
    counts[..first_level].fill(0);
    let out = out.get_mut(..n.checked_add(raw)?)?;
    for (j, o) in out.iter_mut().enumerate() {
        *o = point(skip + j)?;
    }
    let (levels, raw) = out.split_at(n);
    Some(KeyframeView {
        camera_to_world: entry.camera_to_world,
        levels: split_levels(levels, &counts),
        raw,
    })
}

/// Splits `points` (the levels of one keyframe, level 0 first) by `counts`. A level
/// past the end of `points` is cut short (only a [`KeyframeMap`] whose loads disagree
/// with its own counts gets there).
pub(crate) fn split_levels<'a>(
    points: &'a [KeyPoint],
    counts: &[usize; MAX_LEVELS],
) -> [&'a [KeyPoint]; MAX_LEVELS] {
    let mut out: [&[KeyPoint]; MAX_LEVELS] = [&[]; MAX_LEVELS];
    let mut rest = points;
    for (o, &n) in out.iter_mut().zip(counts) {
        let (level, tail) = rest.split_at(n.min(rest.len()));
        *o = level;
        rest = tail;
    }
    out
}

/// True when `m` is orthonormal with determinant +1, to [`ROTATION_TOLERANCE`].
fn is_rotation(m: &Mat3) -> bool {
    let rows = [m.row(0), m.row(1), m.row(2)];
    for i in 0..3 {
        for j in 0..3 {
            let expect = if i == j { 1.0 } else { 0.0 };
            if !((rows[i].dot(rows[j]) - expect).abs() <= ROTATION_TOLERANCE) {
                return false;
            }
        }
    }
    rows[0].dot(rows[1].cross(rows[2])) > 0.0
}

fn check_pose(pose: &Se3) -> Result<(), MapError> {
    if pose.is_finite() && is_rotation(&pose.rotation.matrix) {
        Ok(())
    } else {
        Err(MapError::Inconsistent {
            what: "keyframe pose is not a finite rigid transform",
        })
    }
}

fn check_point(kp: &KeyPoint) -> Result<(), MapError> {
    if kp.to_floats().iter().all(|v| v.is_finite()) && kp.p[2] > 0.0 && kp.depth_sigma >= 0.0 {
        Ok(())
    } else {
        Err(MapError::Inconsistent {
            what:
                "point is not finite, not in front of its keyframe, or has a negative depth sigma",
        })
    }
}

/// One keyframe of a [`MapBuilder`].
#[derive(Clone, Copy, Debug)]
struct Slot {
    pose: Se3,
    first: usize,
    counts: [usize; MAX_LEVELS],
    raw: usize,
}

impl Slot {
    /// Points of the keyframe, its levels' and its raw image's.
    fn len(&self) -> usize {
        self.counts.iter().sum::<usize>() + self.raw
    }
}

const EMPTY_SLOT: Slot = Slot {
    pose: Se3::IDENTITY,
    first: 0,
    counts: [0; MAX_LEVELS],
    raw: 0,
};

/// Collects posed keyframes into fixed storage: points in a caller-provided slice, at most
/// `MAX_KEYFRAMES` keyframes in an inline table.
///
/// ```
/// use tracker_core::map::{MapBuilder, MapMeta};
/// use tracker_core::{DepthSource, KeyPoint, KeyframeView, PinholeCamera, Se3};
///
/// let meta = MapMeta {
///     camera: PinholeCamera::new(130.0, 130.0, 79.5, 59.5),
///     width: 160,
///     height: 120,
///     levels: 4,
///     depth: DepthSource::RGBD,
/// };
/// let mut storage = [KeyPoint::default(); 8];
/// let mut map = MapBuilder::<4>::new(meta, &mut storage).unwrap();
/// let point = KeyPoint { p: [0.1, 0.2, 2.0], ..KeyPoint::default() };
/// let points = [point; 3];
/// let mut levels: [&[KeyPoint]; 6] = [&[]; 6];
/// levels[0] = &points;
/// let view = KeyframeView { camera_to_world: Se3::IDENTITY, levels, raw: &[] };
/// map.push(&view).unwrap();
/// assert!(map.push(&view).is_ok());
/// // A third keyframe of 3 points does not fit 8 points of storage.
/// assert!(map.push(&view).is_err());
/// let mut file = vec![0u8; map.serialized_len()];
/// assert_eq!(map.serialize(&mut file), Ok(file.len()));
/// ```
pub struct MapBuilder<'a, const MAX_KEYFRAMES: usize> {
    meta: MapMeta,
    points: &'a mut [KeyPoint],
    used: usize,
    table: [Slot; MAX_KEYFRAMES],
    len: usize,
}

impl<'a, const MAX_KEYFRAMES: usize> MapBuilder<'a, MAX_KEYFRAMES> {
    /// An empty map for `meta`, storing points in `points`.
    ///
    /// # Errors
    /// [`MapError::Inconsistent`] when `meta` cannot describe a map (see the module docs).
    pub fn new(meta: MapMeta, points: &'a mut [KeyPoint]) -> Result<Self, MapError> {
        meta.check()?;
        Ok(MapBuilder {
            meta,
            points,
            used: 0,
            table: [EMPTY_SLOT; MAX_KEYFRAMES],
            len: 0,
        })
    }

    /// The sensor the map is built for.
    pub fn meta(&self) -> &MapMeta {
        &self.meta
    }

    /// Number of keyframes.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when there are no keyframes.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Points stored so far.
    pub fn point_count(&self) -> usize {
        self.used
    }

    /// Points the storage can hold in all.
    pub fn point_capacity(&self) -> usize {
        self.points.len()
    }

    /// Forgets every keyframe.
    pub fn clear(&mut self) {
        self.len = 0;
        self.used = 0;
    }

    /// Keyframe `i`, borrowing the stored points; `None` when out of range.
    pub fn get(&self, i: usize) -> Option<KeyframeView<'_>> {
        let s = self.table[..self.len].get(i)?;
        let (levels, raw) = self.points[s.first..s.first + s.len()].split_at(s.len() - s.raw);
        Some(KeyframeView {
            camera_to_world: s.pose,
            levels: split_levels(levels, &s.counts),
            raw,
        })
    }

    /// Appends a copy of `view` (its pose, the points of every level and the raw image's).
    ///
    /// On error the map is unchanged.
    ///
    /// # Errors
    /// [`MapError::Full`] when the keyframe table or the point storage (or the file format's
    /// `u32` point count) would overflow; [`MapError::Inconsistent`] when the view has points
    /// on levels past the map's, a pose that is not a finite rigid transform, or a point that
    /// the map file could not hold (see the module docs).
    pub fn push(&mut self, view: &KeyframeView<'_>) -> Result<(), MapError> {
        if self.len >= MAX_KEYFRAMES {
            return Err(MapError::Full {
                what: "keyframe table",
                capacity: MAX_KEYFRAMES,
                needed: self.len + 1,
            });
        }
        if view.levels[self.meta.levels..]
            .iter()
            .any(|l| !l.is_empty())
        {
            return Err(MapError::Inconsistent {
                what: "keyframe has points on levels past the map's",
            });
        }
        check_pose(&view.camera_to_world)?;
        let n = view.point_count();
        let needed = self.used + n;
        let capacity = self.points.len().min(u32::MAX as usize);
        if needed > capacity {
            return Err(MapError::Full {
                what: "map point storage",
                capacity,
                needed,
            });
        }
        let parts = || view.levels.iter().chain([&view.raw]);
        for kp in parts().flat_map(|l| l.iter()) {
            check_point(kp)?;
        }
        let mut at = self.used;
        for part in parts() {
            self.points[at..at + part.len()].copy_from_slice(part);
            at += part.len();
        }
        self.table[self.len] = Slot {
            pose: view.camera_to_world,
            first: self.used,
            counts: view.levels.map(<[KeyPoint]>::len),
            raw: view.raw.len(),
        };
        self.len += 1;
        self.used = needed;
        Ok(())
    }

    /// Bytes [`MapBuilder::serialize`] writes.
    pub fn serialized_len(&self) -> usize {
        // The table and the points are in memory, so their file sizes fit usize, but not
        // necessarily their sum: saturating (a length no buffer has) instead of wrapping.
        (HEADER_LEN + 2 * CRC_LEN)
            .saturating_add(self.len * RECORD_LEN)
            .saturating_add(self.used * POINT_LEN)
    }

    /// Writes the map file (see the module docs) to the front of `out`, returning its length.
    ///
    /// # Errors
    /// [`MapError::Full`] when `out` is shorter than [`MapBuilder::serialized_len`]
    /// (nothing is written then).
    pub fn serialize(&self, out: &mut [u8]) -> Result<usize, MapError> {
        let total = self.serialized_len();
        if out.len() < total {
            return Err(MapError::Full {
                what: "map file buffer",
                capacity: out.len(),
                needed: total,
            });
        }
        let m = &self.meta;
        let mut w = Writer { out, at: 0 };
        w.bytes(&MAGIC);
        w.u32(FORMAT_VERSION);
        w.u32(m.width as u32);
        w.u32(m.height as u32);
        w.u32(m.levels as u32);
        for v in [m.camera.fx, m.camera.fy, m.camera.cx, m.camera.cy] {
            w.f32(v);
        }
        let (tag, a, b) = depth_fields(&m.depth);
        w.u32(tag);
        w.f32(a);
        w.f32(b);
        w.u32(self.len as u32);
        w.u32(self.used as u32);
        w.crc_from(0);
        let table = w.at;
        for s in &self.table[..self.len] {
            for row in &s.pose.rotation.matrix.0 {
                for &v in row {
                    w.f32(v);
                }
            }
            for v in s.pose.translation.to_array() {
                w.f32(v);
            }
            w.u32(s.first as u32);
            for &c in &s.counts {
                w.u32(c as u32);
            }
            w.u32(s.raw as u32);
        }
        w.crc_from(table);
        let points = w.at;
        for kp in &self.points[..self.used] {
            for v in kp.to_floats() {
                w.f32(v);
            }
        }
        w.crc_from(points);
        debug_assert_eq!(w.at, total);
        Ok(total)
    }
}

impl<const MAX_KEYFRAMES: usize> KeyframeMap for MapBuilder<'_, MAX_KEYFRAMES> {
    fn meta(&self) -> &MapMeta {
        &self.meta
    }

    fn keyframe_count(&self) -> usize {
        self.len
    }

    fn keyframe_entry(&self, i: usize) -> Option<KeyframeEntry> {
        self.table[..self.len].get(i).map(|s| KeyframeEntry {
            camera_to_world: s.pose,
            counts: s.counts,
            raw: s.raw,
        })
    }

    fn max_keyframe_points(&self) -> usize {
        self.table[..self.len]
            .iter()
            .map(Slot::len)
            .max()
            .unwrap_or(0)
    }

    fn keyframe_point(&self, i: usize, j: usize) -> Option<KeyPoint> {
        let s = self.table[..self.len].get(i)?;
        (j < s.len()).then(|| self.points[s.first + j])
    }
}

/// Little-endian writer over a buffer the caller has checked is long enough.
struct Writer<'a> {
    out: &'a mut [u8],
    at: usize,
}

impl Writer<'_> {
    fn bytes(&mut self, b: &[u8]) {
        self.out[self.at..self.at + b.len()].copy_from_slice(b);
        self.at += b.len();
    }

    fn u32(&mut self, v: u32) {
        self.bytes(&v.to_le_bytes());
    }

    fn f32(&mut self, v: f32) {
        self.bytes(&v.to_le_bytes());
    }

    /// Appends the CRC-32 of everything written since `start`.
    fn crc_from(&mut self, start: usize) {
        let c = crc32(&self.out[start..self.at]);
        self.u32(c);
    }
}

/// Reads a little-endian `u32` at `at`; the caller has checked the length.
fn read_u32(b: &[u8], at: usize) -> u32 {
    let mut w = [0u8; 4];
    w.copy_from_slice(&b[at..at + 4]);
    u32::from_le_bytes(w)
}

fn read_f32(b: &[u8], at: usize) -> f32 {
    f32::from_bits(read_u32(b, at))
}

/// Checks the header of a map file (checks 1 to 5 of the module docs, up to the
/// truncation of the header itself) and returns the sensor it declares, without looking
/// at the sections. [`MapView::parse`] starts with it; it also tells a host which camera
/// a map file is for.
///
/// # Errors
/// [`MapError::BadMagic`], [`MapError::Truncated`] (shorter than the header),
/// [`MapError::UnsupportedVersion`], [`MapError::CrcMismatch`] of the header, or
/// [`MapError::Inconsistent`] for header values no camera can have.
pub fn read_meta(bytes: &[u8]) -> Result<MapMeta, MapError> {
    let len = bytes.len();
    if bytes[..len.min(MAGIC.len())] != MAGIC[..len.min(MAGIC.len())] {
        return Err(MapError::BadMagic);
    }
    let truncated = MapError::Truncated {
        needed: HEADER_LEN,
        found: len,
    };
    if len < 12 {
        return Err(truncated);
    }
    let version = read_u32(bytes, 8);
    if record_len(version).is_none() {
        return Err(MapError::UnsupportedVersion { found: version });
    }
    if len < HEADER_LEN {
        return Err(truncated);
    }
    if crc32(&bytes[..HEADER_LEN - CRC_LEN]) != read_u32(bytes, HEADER_LEN - CRC_LEN) {
        return Err(MapError::CrcMismatch {
            section: MapSection::Header,
        });
    }
    let depth = match read_u32(bytes, 40) {
        0 => DepthSource::Metric {
            sigma0: read_f32(bytes, 44),
            k: read_f32(bytes, 48),
        },
        1 => DepthSource::Disparity {
            fx_baseline: read_f32(bytes, 44),
            sigma_px: read_f32(bytes, 48),
        },
        _ => {
            return Err(MapError::Inconsistent {
                what: "unknown depth source tag",
            })
        }
    };
    let meta = MapMeta {
        camera: PinholeCamera::new(
            read_f32(bytes, 24),
            read_f32(bytes, 28),
            read_f32(bytes, 32),
            read_f32(bytes, 36),
        ),
        width: read_u32(bytes, 12) as usize,
        height: read_u32(bytes, 16) as usize,
        levels: read_u32(bytes, 20) as usize,
        depth,
    };
    meta.check()?;
    Ok(meta)
}

/// Bytes of a keyframe record in files of format `version`; `None` for a version this
/// build cannot read.
fn record_len(version: u32) -> Option<usize> {
    match version {
        1 => Some(RECORD_LEN_V1),
        FORMAT_VERSION => Some(RECORD_LEN),
        _ => None,
    }
}

/// Recomputes the three CRC-32s of a map file from the counts in its header, so that
/// tests and fuzzing can edit a file and still reach the checks after the CRCs.
/// Returns `false`, changing nothing, when `bytes` is shorter than the header or than
/// the sections its counts declare (bytes after them are left alone).
#[cfg(any(test, feature = "test-util"))]
pub fn reseal(bytes: &mut [u8]) -> bool {
    if bytes.len() < HEADER_LEN {
        return false;
    }
    let record = record_len(read_u32(bytes, 8)).unwrap_or(RECORD_LEN);
    let keyframes = read_u32(bytes, 52) as u64;
    let points = read_u32(bytes, 56) as u64;
    let table_end = HEADER_LEN as u64 + keyframes * record as u64;
    let points_end = table_end + CRC_LEN as u64 + points * POINT_LEN as u64;
    if points_end + CRC_LEN as u64 > bytes.len() as u64 {
        return false;
    }
    let (table_end, points_end) = (table_end as usize, points_end as usize);
    for (start, end) in [
        (0, HEADER_LEN - CRC_LEN),
        (HEADER_LEN, table_end),
        (table_end + CRC_LEN, points_end),
    ] {
        let c = crc32(&bytes[start..end]);
        bytes[end..end + CRC_LEN].copy_from_slice(&c.to_le_bytes());
    }
    true
}

/// Writes `bytes`, a version 2 map file whose keyframes have no raw-image points, as the
/// version 1 file of the same map to the front of `out` and returns its length; `None`,
/// when `bytes` is not such a file (or is truncated) or `out` is too short. For the tests
/// and fuzzing of the version 1 reader.
#[cfg(any(test, feature = "test-util"))]
pub fn to_version_1(bytes: &[u8], out: &mut [u8]) -> Option<usize> {
    if bytes.len() < HEADER_LEN || read_u32(bytes, 8) != FORMAT_VERSION {
        return None;
    }
    let k = read_u32(bytes, 52) as usize;
    let table_end = k.checked_mul(RECORD_LEN)?.checked_add(HEADER_LEN)?;
    if bytes.len() < table_end + CRC_LEN {
        return None;
    }
    let records = bytes[HEADER_LEN..table_end].chunks_exact(RECORD_LEN);
    if records.clone().any(|r| read_u32(r, RECORD_LEN_V1) != 0) {
        return None;
    }
    let n = bytes.len() - k * (RECORD_LEN - RECORD_LEN_V1);
    let out = out.get_mut(..n)?;
    out[..HEADER_LEN].copy_from_slice(&bytes[..HEADER_LEN]);
    out[8..12].copy_from_slice(&1u32.to_le_bytes());
    for (i, r) in records.enumerate() {
        let at = HEADER_LEN + i * RECORD_LEN_V1;
        out[at..at + RECORD_LEN_V1].copy_from_slice(&r[..RECORD_LEN_V1]);
    }
    out[HEADER_LEN + k * RECORD_LEN_V1..].copy_from_slice(&bytes[table_end..]);
    reseal(out).then_some(n)
}

/// A checked, zero-copy view of a map file (see the module docs for the format and checks).
#[derive(Clone, Copy, Debug)]
pub struct MapView<'a> {
    bytes: &'a [u8],
    meta: MapMeta,
    /// Bytes of a keyframe record ([`RECORD_LEN`], or [`RECORD_LEN_V1`] in version 1).
    record: usize,
    keyframes: usize,
    points: usize,
    max_points: usize,
}

impl<'a> MapView<'a> {
    /// Checks `bytes` as a map file built for `expected` (see *Checks* in the module docs).
    ///
    /// # Errors
    /// The first failed check, as the matching [`MapError`] variant.
    pub fn parse(bytes: &'a [u8], expected: &MapMeta) -> Result<MapView<'a>, MapError> {
        let len = bytes.len();
        let meta = read_meta(bytes)?;
        let truncated = |needed| MapError::Truncated { needed, found: len };
        let inconsistent = |what| MapError::Inconsistent { what };
        if let Some(what) = meta.mismatch(expected) {
            return Err(MapError::CameraMismatch { what });
        }
        // read_meta checked the version.
        let record = record_len(read_u32(bytes, 8)).unwrap_or(RECORD_LEN);
        let keyframes = read_u32(bytes, 52) as u64;
        let points = read_u32(bytes, 56) as u64;
        // At most 72 + 132 * 2^32 bytes: no overflow in u64.
        let total = (HEADER_LEN + 2 * CRC_LEN) as u64
            + keyframes * record as u64
            + points * POINT_LEN as u64;
        if (len as u64) < total {
            return Err(truncated(usize::try_from(total).unwrap_or(usize::MAX)));
        }
        if len as u64 > total {
            return Err(inconsistent("bytes after the points section"));
        }
        // The whole file is addressable now, so the counts fit usize.
        let (keyframes, points) = (keyframes as usize, points as usize);
        let table = HEADER_LEN;
        let table_end = table + keyframes * record;
        if crc32(&bytes[table..table_end]) != read_u32(bytes, table_end) {
            return Err(MapError::CrcMismatch {
                section: MapSection::Table,
            });
        }
        let pts = table_end + CRC_LEN;
        let pts_end = pts + points * POINT_LEN;
        if crc32(&bytes[pts..pts_end]) != read_u32(bytes, pts_end) {
            return Err(MapError::CrcMismatch {
                section: MapSection::Points,
            });
        }
        let view = MapView {
            bytes,
            meta,
            record,
            keyframes,
            points,
            max_points: 0,
        };
        // Sums in u64: seven u32 counts can overflow a 32-bit usize.
        let mut next = 0u64;
        let mut max_points = 0;
        for i in 0..keyframes {
            check_pose(&view.pose_at(i))?;
            if read_u32(bytes, view.record_at(i) + 48) as u64 != next {
                return Err(inconsistent(
                    "keyframe point ranges are not contiguous in file order",
                ));
            }
            let (counts, raw) = view.counts_at(i);
            if counts[meta.levels..].iter().any(|&c| c != 0) {
                return Err(inconsistent("keyframe has points on levels past the map's"));
            }
            let n = counts.iter().chain([&raw]).map(|&c| c as u64).sum::<u64>();
            next += n;
            if next > points as u64 {
                return Err(inconsistent(
                    "keyframe point counts exceed the points section",
                ));
            }
            // n <= points, which fits usize.
            max_points = max_points.max(n as usize);
        }
        if next != points as u64 {
            return Err(inconsistent("points section holds points no keyframe uses"));
        }
        for j in 0..points {
            check_point(&view.point_at(j))?;
        }
        Ok(MapView { max_points, ..view })
    }

    /// The sensor the map was built with.
    pub fn meta(&self) -> &MapMeta {
        &self.meta
    }

    /// Number of keyframes.
    pub fn len(&self) -> usize {
        self.keyframes
    }

    /// True when there are no keyframes.
    pub fn is_empty(&self) -> bool {
        self.keyframes == 0
    }

    /// Points over all keyframes.
    pub fn point_count(&self) -> usize {
        self.points
    }

    /// The file bytes.
    pub fn bytes(&self) -> &'a [u8] {
        self.bytes
    }

    /// The most points any one keyframe has: the scratch length
    /// [`MapView::load_keyframe`] needs for every keyframe.
    pub fn max_keyframe_points(&self) -> usize {
        self.max_points
    }

    /// Pose and point counts of keyframe `i`, `None` when out of range.
    pub fn keyframe(&self, i: usize) -> Option<KeyframeEntry> {
        (i < self.keyframes).then(|| self.entry_at(i))
    }

    /// The format version of the file (1 or [`FORMAT_VERSION`]).
    pub fn version(&self) -> u32 {
        read_u32(self.bytes, 8)
    }

    /// Offset of record `i` (`i < keyframes`).
    fn record_at(&self, i: usize) -> usize {
        HEADER_LEN + i * self.record
    }

    /// Decodes the pose and counts of record `i` (`i < keyframes`, the table length
    /// checked).
    fn entry_at(&self, i: usize) -> KeyframeEntry {
        let (counts, raw) = self.counts_at(i);
        KeyframeEntry {
            camera_to_world: self.pose_at(i),
            counts,
            raw,
        }
    }

    /// The level and raw-image point counts of record `i` (`i < keyframes`), without
    /// its pose.
    fn counts_at(&self, i: usize) -> ([usize; MAX_LEVELS], usize) {
        let rec = self.record_at(i);
        let counts = core::array::from_fn(|l| read_u32(self.bytes, rec + 52 + 4 * l) as usize);
        let raw = if self.record > RECORD_LEN_V1 {
            read_u32(self.bytes, rec + RECORD_LEN_V1) as usize
        } else {
            0
        };
        (counts, raw)
    }

    /// Decodes the points of keyframe `i` into the front of `out` (level 0 first) and returns
    /// the keyframe over them; `None` when `i` is out of range or `out` is shorter than the
    /// keyframe's point count (at most [`KeyframeMap::max_keyframe_points`]).
    pub fn load_keyframe<'s>(&self, i: usize, out: &'s mut [KeyPoint]) -> Option<KeyframeView<'s>> {
        KeyframeMap::load_keyframe(self, i, out)
    }

    /// Decodes the pose of record `i` (`i < keyframes`, the table length checked).
    fn pose_at(&self, i: usize) -> Se3 {
        let rec = self.record_at(i);
        let f = |k: usize| read_f32(self.bytes, rec + 4 * k);
        Se3::new(
            So3 {
                matrix: Mat3([[f(0), f(1), f(2)], [f(3), f(4), f(5)], [f(6), f(7), f(8)]]),
            },
            Vec3::new(f(9), f(10), f(11)),
        )
    }

    /// Decodes point `j` (`j < points`, the section length checked).
    fn point_at(&self, j: usize) -> KeyPoint {
        let at = self.record_at(self.keyframes) + CRC_LEN + j * POINT_LEN;
        let f: [f32; KeyPoint::FLOATS] = core::array::from_fn(|k| read_f32(self.bytes, at + 4 * k));
        KeyPoint::from_floats(&f)
    }
}

impl KeyframeMap for MapView<'_> {
    fn meta(&self) -> &MapMeta {
        &self.meta
    }

    fn keyframe_count(&self) -> usize {
        self.keyframes
    }

    fn keyframe_entry(&self, i: usize) -> Option<KeyframeEntry> {
        self.keyframe(i)
    }

    fn max_keyframe_points(&self) -> usize {
        self.max_points
    }

    fn keyframe_point(&self, i: usize, j: usize) -> Option<KeyPoint> {
        if i >= self.keyframes {
            return None;
        }
        // Checked at parse: the counts sum to at most the point count. (No pose decoded:
        // the shared view samples points one by one.)
        let (counts, raw) = self.counts_at(i);
        let n = counts.iter().sum::<usize>() + raw;
        let first = read_u32(self.bytes, self.record_at(i) + 48) as usize;
        (j < n).then(|| self.point_at(first + j))
    }

    fn load_levels<'s>(
        &self,
        i: usize,
        first_level: usize,
        out: &'s mut [KeyPoint],
    ) -> Option<KeyframeView<'s>> {
        let entry = self.keyframe(i)?;
        let first = read_u32(self.bytes, self.record_at(i) + 48) as usize;
        // Decoded straight from the section: `keyframe_point` would read the record again
        // for every point.
        load_with(&entry, first_level, out, |j| Some(self.point_at(first + j)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_util::Rng;
    use std::vec;
    use std::vec::Vec;

    fn meta() -> MapMeta {
        MapMeta {
            camera: PinholeCamera::new(130.0, 130.0, 79.5, 59.5),
            width: 160,
            height: 120,
            levels: 4,
            depth: DepthSource::RGBD,
        }
    }

    fn random_pose(rng: &mut Rng) -> Se3 {
        let mut v = || 2.0 * rng.uniform() - 1.0;
        Se3::new(
            So3::exp(Vec3::new(v(), v(), v())).normalized(),
            Vec3::new(v(), v(), v()),
        )
    }

    fn random_point(rng: &mut Rng) -> KeyPoint {
        let mut f: [f32; KeyPoint::FLOATS] = core::array::from_fn(|_| rng.normal());
        f[2] = 0.5 + 4.0 * rng.uniform();
        f[3] = rng.uniform();
        f[6] = 0.01 + rng.uniform() * 0.05;
        KeyPoint::from_floats(&f)
    }

    /// Points of every keyframe of [`small_map`], level 0 first.
    const COUNTS: [[usize; MAX_LEVELS]; 3] =
        [[7, 4, 2, 1, 0, 0], [5, 0, 3, 0, 0, 0], [9, 5, 2, 2, 0, 0]];

    /// Raw-image points of every keyframe of [`small_map`], after its levels'.
    const RAW: [usize; 3] = [3, 0, 6];

    /// Points of keyframe `i` of [`small_map`], its levels' and its raw image's.
    fn keyframe_len(i: usize) -> usize {
        COUNTS[i].iter().sum::<usize>() + RAW[i]
    }

    /// Keyframes with random poses and points, as views into `points`.
    fn random_keyframes(seed: u64, points: &mut Vec<KeyPoint>) -> Vec<(Se3, [usize; MAX_LEVELS])> {
        let mut rng = Rng::new(seed);
        points.clear();
        let mut out = Vec::new();
        for (i, counts) in COUNTS.into_iter().enumerate() {
            out.push((random_pose(&mut rng), counts));
            for _ in 0..keyframe_len(i) {
                points.push(random_point(&mut rng));
            }
        }
        out
    }

    /// Keyframe `i` of [`random_keyframes`] over `points`.
    fn view_of<'p>(
        i: usize,
        kfs: &[(Se3, [usize; MAX_LEVELS])],
        points: &'p [KeyPoint],
    ) -> KeyframeView<'p> {
        let start: usize = (0..i).map(keyframe_len).sum();
        let n: usize = COUNTS[i].iter().sum();
        let (levels, rest) = points[start..].split_at(n);
        KeyframeView {
            camera_to_world: kfs[i].0,
            levels: split_levels(levels, &COUNTS[i]),
            raw: &rest[..RAW[i]],
        }
    }

    fn push_all<const N: usize>(
        map: &mut MapBuilder<'_, N>,
        kfs: &[(Se3, [usize; MAX_LEVELS])],
        points: &[KeyPoint],
    ) {
        for i in 0..kfs.len() {
            map.push(&view_of(i, kfs, points)).unwrap();
        }
    }

    /// The serialized [`COUNTS`] map with random content.
    fn small_map_bytes(seed: u64) -> Vec<u8> {
        let mut points = Vec::new();
        let kfs = random_keyframes(seed, &mut points);
        let mut storage = vec![KeyPoint::default(); 64];
        let mut map = MapBuilder::<4>::new(meta(), &mut storage).unwrap();
        push_all(&mut map, &kfs, &points);
        let mut bytes = vec![0u8; map.serialized_len()];
        assert_eq!(map.serialize(&mut bytes), Ok(bytes.len()));
        bytes
    }

    fn parse(b: &[u8]) -> Result<MapView<'_>, MapError> {
        MapView::parse(b, &meta())
    }

    fn bits(kp: &KeyPoint) -> [u32; KeyPoint::FLOATS] {
        kp.to_floats().map(f32::to_bits)
    }

    fn pose_bits(p: &Se3) -> [u32; 12] {
        let m = p.rotation.matrix.0;
        let t = p.translation.to_array();
        core::array::from_fn(|k| if k < 9 { m[k / 3][k % 3] } else { t[k - 9] }.to_bits())
    }

    #[test]
    fn round_trip_is_bit_exact() {
        let mut points = Vec::new();
        let kfs = random_keyframes(11, &mut points);
        let mut storage = vec![KeyPoint::default(); 64];
        let mut map = MapBuilder::<4>::new(meta(), &mut storage).unwrap();
        push_all(&mut map, &kfs, &points);
        let mut bytes = vec![0u8; map.serialized_len()];
        let n = map.serialize(&mut bytes).unwrap();
        let total: usize = (0..3).map(keyframe_len).sum();
        assert_eq!(n, 72 + 3 * 80 + 52 * total);
        assert_eq!(&bytes[..8], b"CATMAP\0\0");
        let view = parse(&bytes).unwrap();
        assert_eq!((view.len(), view.point_count()), (3, total));
        assert_eq!((view.meta(), view.version()), (&meta(), 2));
        assert_eq!(view.max_keyframe_points(), 24);
        assert_eq!(map.max_keyframe_points(), 24);
        let mut scratch = vec![KeyPoint::default(); 24];
        let mut at = 0;
        // Levels, level 0 first, then the raw image's points.
        let all = |kf: &KeyframeView<'_>| -> Vec<_> {
            kf.levels
                .iter()
                .chain([&kf.raw])
                .flat_map(|l| l.iter())
                .map(bits)
                .collect()
        };
        for (i, (pose, counts)) in kfs.iter().enumerate() {
            let e = view.keyframe(i).unwrap();
            assert_eq!(pose_bits(&e.camera_to_world), pose_bits(pose));
            assert_eq!((&e.counts, e.raw), (counts, RAW[i]));
            assert_eq!(e.point_count(), keyframe_len(i));
            assert_eq!(map.keyframe_entry(i), Some(e));
            let kf = view.load_keyframe(i, &mut scratch).unwrap();
            let from_builder = map.get(i).unwrap();
            let original: Vec<_> = points[at..at + e.point_count()].iter().map(bits).collect();
            assert_eq!(all(&kf), original, "keyframe {i}");
            assert_eq!(all(&from_builder), original, "keyframe {i}");
            for l in 0..MAX_LEVELS {
                assert_eq!(kf.levels[l].len(), counts[l]);
            }
            assert_eq!(kf.raw.len(), RAW[i]);
            // Points one by one, and the coarse levels alone, from the file and the builder.
            for j in 0..e.point_count() {
                let p = view.keyframe_point(i, j).map(|p| bits(&p));
                assert_eq!(p, Some(bits(&points[at + j])));
                assert_eq!(map.keyframe_point(i, j).map(|p| bits(&p)), p);
            }
            assert!(view.keyframe_point(i, e.point_count()).is_none());
            assert!(map.keyframe_point(i, e.point_count()).is_none());
            for first in 0..=MAX_LEVELS + 1 {
                let mut a = vec![KeyPoint::default(); 24];
                let mut b = vec![KeyPoint::default(); 24];
                let va = view.load_levels(i, first, &mut a).unwrap();
                let vb = map.load_levels(i, first, &mut b).unwrap();
                // The raw image's points come with level 0 only.
                let raw = if first == 0 { RAW[i] } else { 0 };
                assert_eq!((va.raw.len(), vb.raw.len()), (raw, raw), "keyframe {i}");
                for l in 0..MAX_LEVELS {
                    let want: Vec<_> = if l < first {
                        Vec::new()
                    } else {
                        from_builder.levels[l].iter().map(bits).collect()
                    };
                    let got: Vec<_> = va.levels[l].iter().map(bits).collect();
                    assert_eq!(got, want, "keyframe {i}, from level {first}, level {l}");
                    let got: Vec<_> = vb.levels[l].iter().map(bits).collect();
                    assert_eq!(got, want, "builder: keyframe {i}, from level {first}");
                }
            }
            at += e.point_count();
        }
        assert!(view.keyframe_point(3, 0).is_none() && map.keyframe_point(3, 0).is_none());
        let coarse: usize = COUNTS[2][1..].iter().sum();
        assert!(view.load_levels(2, 1, &mut scratch[..coarse]).is_some());
        assert!(view.load_levels(2, 1, &mut scratch[..coarse - 1]).is_none());
        assert!(view.keyframe(3).is_none());
        assert!(view.load_keyframe(3, &mut scratch).is_none());
        assert!(view.load_keyframe(2, &mut scratch[..23]).is_none());
        // Through a second builder fed from the view: the same bytes.
        let mut storage2 = vec![KeyPoint::default(); 64];
        let mut again = MapBuilder::<3>::new(meta(), &mut storage2).unwrap();
        for i in 0..view.len() {
            again
                .push(&view.load_keyframe(i, &mut scratch).unwrap())
                .unwrap();
        }
        let mut bytes2 = vec![0u8; again.serialized_len()];
        again.serialize(&mut bytes2).unwrap();
        assert_eq!(bytes2, bytes);
    }

    #[test]
    fn version_1_files_are_read_without_raw_points() {
        let mut points = Vec::new();
        let kfs = random_keyframes(13, &mut points);
        let mut storage = vec![KeyPoint::default(); 64];
        let mut map = MapBuilder::<4>::new(meta(), &mut storage).unwrap();
        for i in 0..kfs.len() {
            let kf = KeyframeView {
                raw: &[],
                ..view_of(i, &kfs, &points)
            };
            map.push(&kf).unwrap();
        }
        let mut bytes = vec![0u8; map.serialized_len()];
        map.serialize(&mut bytes).unwrap();
        let mut v1 = vec![0u8; bytes.len()];
        let n = to_version_1(&bytes, &mut v1).unwrap();
        v1.truncate(n);
        assert_eq!(n, bytes.len() - 3 * (RECORD_LEN - RECORD_LEN_V1));
        // Not for a file with raw-image points, nor into a short buffer.
        let with_raw = small_map_bytes(13);
        assert_eq!(
            to_version_1(&with_raw, &mut vec![0u8; with_raw.len()]),
            None
        );
        assert_eq!(to_version_1(&bytes, &mut v1.clone()[..n - 1]), None);
        let (old, new) = (parse(&v1).unwrap(), parse(&bytes).unwrap());
        assert_eq!((old.version(), new.version()), (1, 2));
        assert_eq!(old.max_keyframe_points(), new.max_keyframe_points());
        let mut a = vec![KeyPoint::default(); 24];
        let mut b = vec![KeyPoint::default(); 24];
        for i in 0..3 {
            let (eo, en) = (old.keyframe(i).unwrap(), new.keyframe(i).unwrap());
            assert_eq!(eo, en);
            assert_eq!(eo.raw, 0);
            let (ko, kn) = (
                old.load_keyframe(i, &mut a).unwrap(),
                new.load_keyframe(i, &mut b).unwrap(),
            );
            for l in 0..MAX_LEVELS {
                let o: Vec<_> = ko.levels[l].iter().map(bits).collect();
                let n: Vec<_> = kn.levels[l].iter().map(bits).collect();
                assert_eq!(o, n, "keyframe {i} level {l}");
            }
            assert!(ko.raw.is_empty());
        }
        // A version 1 file relabelled as version 2 (header CRC fixed): its 76-byte records
        // are read as 80-byte ones, so the file is short of its declared sections.
        let mut wrong = v1.clone();
        put_u32(&mut wrong, 8, 2);
        let c = crc32(&wrong[..60]);
        put_u32(&mut wrong, 60, c);
        assert!(matches!(parse(&wrong), Err(MapError::Truncated { .. })));
        let mut future = v1;
        put_u32(&mut future, 8, 3);
        assert_eq!(
            parse(&future).unwrap_err(),
            MapError::UnsupportedVersion { found: 3 }
        );
    }

    #[test]
    fn empty_map_round_trips() {
        let map = MapBuilder::<1>::new(meta(), &mut []).unwrap();
        let mut bytes = [0u8; 72];
        assert_eq!(map.serialize(&mut bytes), Ok(72));
        let view = parse(&bytes).unwrap();
        assert!(view.is_empty() && view.max_keyframe_points() == 0);
        assert!(view.keyframe(0).is_none());
    }

    /// The error one flipped byte at `pos` must give.
    fn expected_for(pos: usize, bytes: &[u8], mask: u8) -> MapError {
        let k = read_u32(bytes, 52) as usize;
        let table_end = HEADER_LEN + k * RECORD_LEN + CRC_LEN;
        match pos {
            0..8 => MapError::BadMagic,
            8..12 => MapError::UnsupportedVersion {
                found: FORMAT_VERSION ^ ((mask as u32) << (8 * (pos - 8))),
            },
            12..64 => MapError::CrcMismatch {
                section: MapSection::Header,
            },
            p if p < table_end => MapError::CrcMismatch {
                section: MapSection::Table,
            },
            _ => MapError::CrcMismatch {
                section: MapSection::Points,
            },
        }
    }

    #[test]
    fn every_flipped_byte_is_rejected_with_its_section() {
        let bytes = small_map_bytes(5);
        let mut b = bytes.clone();
        for pos in 0..bytes.len() {
            for mask in [0x01u8, 0x80, 0xFF] {
                b[pos] ^= mask;
                assert_eq!(
                    parse(&b).unwrap_err(),
                    expected_for(pos, &bytes, mask),
                    "byte {pos} ^ {mask:#x}"
                );
                b[pos] ^= mask;
            }
        }
        assert!(parse(&b).is_ok());
    }

    #[test]
    fn truncation_at_every_length_is_rejected() {
        let bytes = small_map_bytes(6);
        for len in 0..bytes.len() {
            let needed = if len < HEADER_LEN {
                HEADER_LEN
            } else {
                bytes.len()
            };
            assert_eq!(
                parse(&bytes[..len]).unwrap_err(),
                MapError::Truncated { needed, found: len },
                "length {len}"
            );
        }
        let mut longer = bytes.clone();
        longer.push(0);
        assert!(matches!(parse(&longer), Err(MapError::Inconsistent { .. })));
    }

    #[test]
    fn read_meta_checks_the_header_only() {
        let bytes = small_map_bytes(10);
        assert_eq!(read_meta(&bytes), Ok(meta()));
        assert_eq!(read_meta(&bytes[..HEADER_LEN]), Ok(meta()));
        assert_eq!(
            read_meta(&bytes[..HEADER_LEN - 1]),
            Err(MapError::Truncated {
                needed: HEADER_LEN,
                found: HEADER_LEN - 1
            })
        );
        // A corrupt points section is parse's to find.
        let mut b = bytes.clone();
        let last = b.len() - 5;
        b[last] ^= 1;
        assert_eq!(read_meta(&b), Ok(meta()));
        assert_eq!(
            parse(&b).unwrap_err(),
            MapError::CrcMismatch {
                section: MapSection::Points
            }
        );
        // Header values no camera can have, with a valid header CRC.
        let mut b = bytes.clone();
        b[20..24].copy_from_slice(&7u32.to_le_bytes());
        assert!(reseal(&mut b));
        assert!(matches!(read_meta(&b), Err(MapError::Inconsistent { .. })));
        // reseal leaves bytes alone that cannot hold the sections the header declares.
        let mut short = bytes[..bytes.len() - 1].to_vec();
        let before = short.clone();
        assert!(!reseal(&mut short));
        assert_eq!(short, before);
        assert!(!reseal(&mut [0u8; HEADER_LEN - 1]));
    }

    #[test]
    fn wrong_version_magic_and_camera_are_rejected() {
        let bytes = small_map_bytes(7);
        for version in [0, 3, u32::MAX] {
            let mut b = bytes.clone();
            b[8..12].copy_from_slice(&version.to_le_bytes());
            assert!(reseal(&mut b));
            assert_eq!(
                parse(&b).unwrap_err(),
                MapError::UnsupportedVersion { found: version }
            );
        }
        assert_eq!(
            parse(b"P6\n160 120\n255\n").unwrap_err(),
            MapError::BadMagic
        );
        assert_eq!(parse(b"CATMAQ").unwrap_err(), MapError::BadMagic);
        type Change = fn(&mut MapMeta);
        let cases: [(Change, &str); 5] = [
            (|m| m.camera.fx += 0.5, "intrinsics"),
            (|m| m.camera.cy = 60.0, "intrinsics"),
            (|m| m.width = 320, "image sizes"),
            (|m| m.levels = 3, "pyramid levels"),
            (
                |m| {
                    m.depth = DepthSource::Metric {
                        sigma0: 0.01,
                        k: 0.002,
                    }
                },
                "depth sources",
            ),
        ];
        for (change, what) in cases {
            let mut other = meta();
            change(&mut other);
            assert_eq!(
                MapView::parse(&bytes, &other).unwrap_err(),
                MapError::CameraMismatch { what },
                "{what}"
            );
        }
    }

    fn put_u32(b: &mut [u8], at: usize, v: u32) {
        b[at..at + 4].copy_from_slice(&v.to_le_bytes());
    }

    fn put_f32(b: &mut [u8], at: usize, v: f32) {
        put_u32(b, at, v.to_bits());
    }

    #[test]
    fn crc_valid_but_inconsistent_files_are_rejected() {
        let bytes = small_map_bytes(8);
        let k = read_u32(&bytes, 52) as usize;
        // First point, and record 1 (whose first point index and counts are edited).
        let pts = HEADER_LEN + k * RECORD_LEN + CRC_LEN;
        let rec = HEADER_LEN + RECORD_LEN;
        type Edit = fn(&mut [u8], usize, usize);
        // (case, a word of the expected message, edit)
        let cases: [(&str, &str, Edit); 15] = [
            ("NaN point", "finite", |b, _, p| put_f32(b, p + 8, f32::NAN)),
            ("point behind the camera", "in front", |b, _, p| {
                put_f32(b, p + 52 + 8, -1.0)
            }),
            ("negative depth sigma", "sigma", |b, _, p| {
                put_f32(b, p + 24, -0.01)
            }),
            ("infinite jacobian", "finite", |b, _, p| {
                put_f32(b, p + 48, f32::INFINITY)
            }),
            ("scaled rotation", "rigid", |b, r, _| {
                put_f32(b, r, read_f32(b, r) * 1.01)
            }),
            ("reflection", "rigid", |b, r, _| {
                for at in [r, r + 4, r + 8] {
                    put_f32(b, at, -read_f32(b, at));
                }
            }),
            ("NaN translation", "rigid", |b, r, _| {
                put_f32(b, r + 40, f32::NAN)
            }),
            ("first index off", "contiguous", |b, r, _| {
                put_u32(b, r + 48, read_u32(b, r + 48) + 1)
            }),
            ("points past the levels", "past", |b, r, _| {
                // Move one point from level 0 to level 5 (the total stays right).
                put_u32(b, r + 52, read_u32(b, r + 52) - 1);
                put_u32(b, r + 72, 1);
            }),
            ("counts exceed the points", "exceed", |b, r, _| {
                put_u32(b, r + 56, 1000)
            }),
            ("raw count exceeds the points", "exceed", |b, r, _| {
                put_u32(b, r + 76, 1000)
            }),
            ("raw count one too many", "contiguous", |b, r, _| {
                // Keyframe 1 ends one point later than keyframe 2 starts.
                put_u32(b, r + 76, read_u32(b, r + 76) + 1)
            }),
            ("unused points", "no keyframe uses", |b, r, _| {
                // Keyframe 1 loses a point and keyframe 2 starts one earlier: one left over.
                put_u32(b, r + 52, read_u32(b, r + 52) - 1);
                let r2 = r + RECORD_LEN;
                put_u32(b, r2 + 48, read_u32(b, r2 + 48) - 1);
            }),
            ("unknown depth tag", "tag", |b, _, _| b[40] = 7),
            ("zero levels", "levels", |b, _, _| put_u32(b, 20, 0)),
        ];
        for (name, word, edit) in cases {
            let mut b = bytes.clone();
            edit(&mut b, rec, pts);
            assert!(reseal(&mut b));
            let err = parse(&b).err();
            assert!(
                matches!(err, Some(MapError::Inconsistent { what }) if what.contains(word)),
                "{name}: {err:?}"
            );
        }
        // A header declaring more keyframes than the file holds: truncated.
        let mut b = bytes.clone();
        b[52..56].copy_from_slice(&4u32.to_le_bytes());
        let c = crc32(&b[..60]);
        b[60..64].copy_from_slice(&c.to_le_bytes());
        assert!(matches!(parse(&b), Err(MapError::Truncated { .. })));
        // u32::MAX keyframes and points: no overflow, just truncated.
        b[52..60].copy_from_slice(&[0xFF; 8]);
        let c = crc32(&b[..60]);
        b[60..64].copy_from_slice(&c.to_le_bytes());
        assert!(matches!(parse(&b), Err(MapError::Truncated { .. })));
        // The untouched bytes still parse.
        let mut b = bytes.clone();
        assert!(reseal(&mut b));
        assert_eq!(b, bytes);
    }

    #[test]
    fn random_mutations_never_panic() {
        let bytes = small_map_bytes(9);
        let mut rng = Rng::new(1234);
        let mut scratch = vec![KeyPoint::default(); 64];
        let (mut rejected, mut accepted, mut semantic) = (0, 0, 0);
        for round in 0..3000 {
            let mut b = bytes.clone();
            let kind = rng.next_u64() % 5;
            let pos = (rng.next_u64() % b.len() as u64) as usize;
            match kind {
                0 => {
                    for _ in 0..1 + rng.next_u64() % 4 {
                        let p = (rng.next_u64() % b.len() as u64) as usize;
                        b[p] ^= 1 << (rng.next_u64() % 8);
                    }
                }
                1 => {
                    let n = (1 + rng.next_u64() % 16) as usize;
                    for p in pos..(pos + n).min(b.len()) {
                        b[p] = rng.next_u64() as u8;
                    }
                }
                2 => b.truncate(pos),
                3 => b.insert(pos, rng.next_u64() as u8),
                _ => {
                    // Random values with valid CRCs: the semantic checks must hold the line.
                    let n = (1 + rng.next_u64() % 8) as usize;
                    for p in pos.max(12)..(pos.max(12) + n).min(b.len()) {
                        b[p] = rng.next_u64() as u8;
                    }
                    if read_u32(&b, 52) == 3 && read_u32(&b, 56) == read_u32(&bytes, 56) {
                        assert!(reseal(&mut b));
                    }
                }
            }
            match parse(&b) {
                Ok(view) => {
                    accepted += 1;
                    // Only the CRC-fixed kind may pass, or a mutation that changed nothing.
                    assert!(
                        kind == 4 || b == bytes,
                        "round {round}: kind {kind} accepted"
                    );
                    for i in 0..view.len() {
                        let e = view.keyframe(i).unwrap();
                        assert!(e.camera_to_world.is_finite());
                        let kf = view.load_keyframe(i, &mut scratch).unwrap();
                        assert_eq!(kf.point_count(), e.point_count());
                        assert!(kf
                            .levels
                            .iter()
                            .flat_map(|l| l.iter())
                            .all(|p| p.p[2] > 0.0));
                    }
                }
                Err(e) => {
                    rejected += 1;
                    semantic += matches!(e, MapError::Inconsistent { .. }) as usize;
                }
            }
        }
        std::println!(
            "mutations: {rejected} rejected ({semantic} inconsistent), {accepted} accepted"
        );
        // Both outcomes of the CRC-valid kind occur, so the value checks are exercised.
        assert!(semantic > 0 && accepted > 0, "{semantic} {accepted}");
    }

    #[test]
    fn builder_capacity_is_an_error_not_a_panic() {
        let mut points = Vec::new();
        let kfs = random_keyframes(12, &mut points);
        let view_of = |i: usize| view_of(i, &kfs, &points);
        // Keyframe table.
        let mut storage = vec![KeyPoint::default(); 64];
        let mut map = MapBuilder::<2>::new(meta(), &mut storage).unwrap();
        map.push(&view_of(0)).unwrap();
        map.push(&view_of(1)).unwrap();
        assert_eq!(
            map.push(&view_of(2)),
            Err(MapError::Full {
                what: "keyframe table",
                capacity: 2,
                needed: 3
            })
        );
        assert_eq!((map.len(), map.point_count()), (2, 25));
        // Point storage: 17 + 8 fit 26, 24 more do not; the map is unchanged.
        let mut storage = vec![KeyPoint::default(); 26];
        let mut map = MapBuilder::<8>::new(meta(), &mut storage).unwrap();
        map.push(&view_of(0)).unwrap();
        map.push(&view_of(1)).unwrap();
        let before = map.serialized_len();
        assert_eq!(
            map.push(&view_of(2)),
            Err(MapError::Full {
                what: "map point storage",
                capacity: 26,
                needed: 49
            })
        );
        assert_eq!(
            (map.len(), map.point_count(), map.serialized_len()),
            (2, 25, before)
        );
        // Output buffer.
        let mut out = vec![0u8; before - 1];
        assert_eq!(
            map.serialize(&mut out),
            Err(MapError::Full {
                what: "map file buffer",
                capacity: before - 1,
                needed: before
            })
        );
        assert!(out.iter().all(|&b| b == 0));
        // Points past the map's levels, a bad pose, a bad point.
        let mut levels = view_of(1).levels;
        levels[4] = levels[0];
        let bad_level = KeyframeView {
            levels,
            ..view_of(1)
        };
        assert!(matches!(
            map.push(&bad_level),
            Err(MapError::Inconsistent { .. })
        ));
        let mut pose = kfs[1].0;
        pose.rotation.matrix.0[1][1] *= 1.1;
        let bad_pose = KeyframeView {
            camera_to_world: pose,
            ..view_of(1)
        };
        assert!(matches!(
            map.push(&bad_pose),
            Err(MapError::Inconsistent { .. })
        ));
        let mut nan = [points[0]];
        nan[0].intensity = f32::NAN;
        let mut levels: [&[KeyPoint]; MAX_LEVELS] = [&[]; MAX_LEVELS];
        levels[0] = &nan;
        let bad_point = KeyframeView {
            levels,
            ..view_of(1)
        };
        assert!(matches!(
            map.push(&bad_point),
            Err(MapError::Inconsistent { .. })
        ));
        let bad_raw = KeyframeView {
            levels: [&[]; MAX_LEVELS],
            raw: &nan,
            ..view_of(1)
        };
        assert!(matches!(
            map.push(&bad_raw),
            Err(MapError::Inconsistent { .. })
        ));
        assert_eq!((map.len(), map.point_count()), (2, 25));
        map.clear();
        assert!(map.is_empty());
        // A meta no camera can have.
        let mut m = meta();
        m.levels = 7;
        assert!(matches!(
            MapBuilder::<1>::new(m, &mut []),
            Err(MapError::Inconsistent { .. })
        ));
        m = meta();
        m.camera.fx = f32::NAN;
        assert!(MapBuilder::<1>::new(m, &mut []).is_err());
    }

    #[test]
    fn errors_display() {
        let e = MapError::CrcMismatch {
            section: MapSection::Points,
        };
        assert_eq!(
            std::format!("{e}"),
            "map points section fails its CRC-32 check"
        );
        let e: &dyn core::error::Error = &MapError::UnsupportedVersion { found: 9 };
        assert!(std::format!("{e}").contains("version 9"));
    }
}
