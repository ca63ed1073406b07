//! The pipeline layer: from loaded frames to the tracker's results, written once for every
//! command (and for the host side of the firmware test).
//!
//! A [`Variant`] says what the tracker sees of a frame: its own gray image (without CAT, or
//! with the tracker's affine brightness estimation) or a CAT's output (float or int8, with
//! or without the affine estimation on it: what a CAT leaves of a light change). A
//! [`Pipeline`] is a variant with its model and tracker configuration; it turns a sequence
//! into the tracker's input ([`Pipeline::input`]: the CAT runs here, over all frames, with
//! one engine per worker; at a working size that is a whole multiple of the model's, its
//! output carried up to that size by [`guided`]) and runs visual odometry ([`Pipeline::vo`]), mapping
//! ([`Pipeline::map`], VO that keeps its keyframes as a map file) or relocalization
//! against a map ([`Pipeline::reloc`]). Each gives a [`Track`]: per frame a
//! [`FrameRecord`] with the tracker's pose (its `f32` bits as the core gave them), status
//! and measurements.
//!
//! The tracker configuration of a variant on a sequence ([`Variant::config`]) is the
//! dataset's preset ([`crate::data::DatasetKind::preset`]), except that the int8 CAT, the
//! firmware's engine, runs the firmware's preset where the board runs such data
//! ([`crate::data::DatasetKind::board_preset`], [`tracker_core::Config::embedded`] on
//! indoor RGB-D data): the int8 column is the board's pipeline. A CAT variant's odometry
//! (and mapping) refines every tracked pose on the frame's own gray image
//! ([`tracker_core::Config::refine`], as the board does; [`Pipeline::refining`] turns it
//! off), its maps keep the points of those images, and its relocalization refines on
//! them.

pub mod cat;
pub mod guided;

pub use cat::{load_cat, load_cats, Cat, CatEngine, Precision};

use crate::convert::to_pose;
use crate::data::image::GrayImage;
use crate::data::LoadedSequence;
use crate::progress::Progress;
use crate::{Error, Pose, Result};
use std::path::{Path, PathBuf};
use std::time::Instant;
use tracker_core::map::{MapBuilder, MapError, MapMeta, MapView};
use tracker_core::reloc::{RelocStats, Relocalizer};
use tracker_core::vo::TrackStats;
use tracker_core::{
    Buffers, Config, Gray, KeyPoint, KeyframeView, Se3, Status, TrackError, TrackResult, Tracker,
};

/// Most keyframes a host map may hold (the table is fixed-size; points are sized exactly).
pub const HOST_MAX_KEYFRAMES: usize = 1024;

/// One way of feeding frames to the tracker.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Variant {
    /// The frames as they are.
    Plain,
    /// The frames with per-frame affine brightness estimation in the tracker.
    Affine,
    /// The float CAT's output.
    FloatCat,
    /// The int8 CAT's output (the firmware's engine).
    Int8Cat,
    /// The float CAT's output, with per-frame affine brightness estimation in the tracker.
    FloatCatAffine,
    /// The int8 CAT's output, with per-frame affine brightness estimation in the tracker
    /// (the board's pipeline with `align.affine` on).
    Int8CatAffine,
}

impl Variant {
    /// Column name in the tables.
    pub fn name(self) -> &'static str {
        match self {
            Variant::Plain => "without CAT",
            Variant::Affine => "affine",
            Variant::FloatCat => "float CAT",
            Variant::Int8Cat => "int8 CAT",
            Variant::FloatCatAffine => "float CAT + affine",
            Variant::Int8CatAffine => "int8 CAT + affine",
        }
    }

    /// Folder name of its runs, and its label in `metrics.json`.
    pub fn slug(self) -> &'static str {
        match self {
            Variant::Plain => "plain",
            Variant::Affine => "affine",
            Variant::FloatCat => "cat-float",
            Variant::Int8Cat => "cat-int8",
            Variant::FloatCatAffine => "cat-float-affine",
            Variant::Int8CatAffine => "cat-int8-affine",
        }
    }

    /// The CAT precision the variant runs, if it runs one.
    pub fn precision(self) -> Option<Precision> {
        match self {
            Variant::FloatCat | Variant::FloatCatAffine => Some(Precision::Float),
            Variant::Int8Cat | Variant::Int8CatAffine => Some(Precision::Int8),
            Variant::Plain | Variant::Affine => None,
        }
    }

    /// Whether the CAT panels show this variant's images: a CAT's own column (the one with
    /// the affine estimation sees the same images).
    pub fn in_cat_panel(self) -> bool {
        self.precision().is_some() && !self.affine()
    }

    /// Whether the tracker estimates an affine brightness change per frame.
    pub fn affine(self) -> bool {
        matches!(
            self,
            Variant::Affine | Variant::FloatCatAffine | Variant::Int8CatAffine
        )
    }

    /// The same input with the affine brightness estimation on.
    pub fn with_affine(self) -> Variant {
        match self {
            Variant::Plain | Variant::Affine => Variant::Affine,
            Variant::FloatCat | Variant::FloatCatAffine => Variant::FloatCatAffine,
            Variant::Int8Cat | Variant::Int8CatAffine => Variant::Int8CatAffine,
        }
    }

    /// The variant that runs `cat`.
    pub fn of(cat: &Cat) -> Variant {
        match cat.precision() {
            Precision::Float => Variant::FloatCat,
            Precision::Int8 => Variant::Int8Cat,
        }
    }

    /// The variant of a single-run command's options: the CAT of `--cat` or the frames,
    /// with the affine estimation when `affine` (`--affine`).
    pub fn of_options(cat: Option<&Cat>, affine: bool) -> Variant {
        let v = cat.map_or(Variant::Plain, Variant::of);
        if affine {
            v.with_affine()
        } else {
            v
        }
    }

    /// The columns of a table: without CAT, the affine baseline when `affine`, one per
    /// model of `cats`, then, when `affine`, the int8 CAT with the affine estimation (the
    /// board's pipeline with it on; the float CAT is the int8 one's reference and gets no
    /// such column).
    pub fn columns(affine: bool, cats: &[Cat]) -> Vec<Variant> {
        let mut v = vec![Variant::Plain];
        if affine {
            v.push(Variant::Affine);
        }
        v.extend(cats.iter().map(Variant::of));
        if affine && v.contains(&Variant::Int8Cat) {
            v.push(Variant::Int8CatAffine);
        }
        v
    }

    /// The tracker configuration of this variant on `seq`: the dataset's preset (the int8
    /// CAT: the board's, where the board runs such data), with affine brightness
    /// estimation exactly for the variants that have it ([`Variant::affine`]), and for a
    /// CAT the refinement of every tracked pose on the frame's own image
    /// ([`Config::refine`]; the board does it too).
    pub fn config(self, seq: &LoadedSequence) -> Config {
        self.config_on(seq, true)
    }

    /// [`Variant::config`], the board's preset only when `board` (the int8 CAT at a
    /// working size larger than the model's is not the board's pipeline).
    fn config_on(self, seq: &LoadedSequence, board: bool) -> Config {
        let board = match self.precision() {
            Some(Precision::Int8) if board => seq.kind.board_preset(),
            _ => None,
        };
        let mut cfg = board.unwrap_or_else(|| seq.preset());
        cfg.align.affine = self.affine();
        cfg.refine = self.precision().is_some();
        cfg
    }

    /// The tracker configuration of this variant with `preset` chosen by the user in place
    /// of the dataset's: the preset as it is, with affine brightness estimation switched on
    /// for the variants that have it (never off: [`Preset::Handheld`] has it on), and the
    /// refinement on the raw image for a CAT.
    pub fn config_with(self, preset: Preset) -> Config {
        let mut cfg = preset.config();
        cfg.align.affine |= self.affine();
        cfg.refine = self.precision().is_some();
        cfg
    }
}

/// A tracker preset a user may choose instead of the dataset's (`--preset`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Preset {
    /// [`Config::ethl`]: ETHL and the TUM-layout renders (the default on such data).
    Ethl,
    /// [`Config::handheld`]: a real hand-held RGB-D camera (TUM RGB-D class); five levels,
    /// so working sizes from 256x192 up.
    Handheld,
    /// [`Config::embedded`]: the firmware's (ETHL with the board's point caps).
    Embedded,
    /// [`Config::vkitti`]: Virtual KITTI.
    Vkitti,
}

impl Preset {
    /// Its name on the command line.
    pub const fn name(self) -> &'static str {
        match self {
            Preset::Ethl => "ethl",
            Preset::Handheld => "handheld",
            Preset::Embedded => "embedded",
            Preset::Vkitti => "vkitti",
        }
    }

    /// The core's configuration.
    pub const fn config(self) -> Config {
        match self {
            Preset::Ethl => Config::ethl(),
            Preset::Handheld => Config::handheld(),
            Preset::Embedded => Config::embedded(),
            Preset::Vkitti => Config::vkitti(),
        }
    }
}

/// What happened to one frame.
#[derive(Clone, Debug)]
pub struct FrameRecord {
    /// Timestamp (s).
    pub t: f64,
    /// Camera to world as the tracker gave it (estimate, or prediction when lost).
    pub camera_to_world: Se3,
    /// The same in double precision.
    pub pose: Pose,
    /// Tracked or lost.
    pub status: Status,
    /// The frame became a keyframe (VO and mapping).
    pub new_keyframe: bool,
    /// Relocalization: the map keyframe the frame tracked against, or the nearest one
    /// tried when lost (`None` for visual odometry and for an empty map).
    pub keyframe: Option<usize>,
    /// The core's measurements.
    pub stats: TrackStats,
    /// Time spent in the core's `track` call (ms).
    pub track_ms: f64,
}

impl FrameRecord {
    /// The core's result for the frame, as the tracker returned it.
    pub fn result(&self) -> TrackResult {
        TrackResult {
            camera_to_world: self.camera_to_world,
            status: self.status,
            new_keyframe: self.new_keyframe,
            stats: self.stats,
        }
    }
}

/// What the tracker did over a sequence.
#[derive(Clone, Debug)]
pub struct Track {
    /// Per frame, in order.
    pub records: Vec<FrameRecord>,
    /// Pyramid levels the tracker ran (the levels of each record's statistics that count).
    pub levels: usize,
    /// The relocalizer's counters (relocalization only).
    pub reloc: Option<RelocStats>,
    /// The keyframe poses of the map relocalized against, camera to world (relocalization
    /// only; empty for visual odometry).
    pub map_keyframes: Vec<Pose>,
}

impl Track {
    /// The tracked frames.
    pub fn tracked(&self) -> impl Iterator<Item = &FrameRecord> {
        self.records.iter().filter(|r| r.status == Status::Tracked)
    }

    /// Frames tracked within `within_m` metres and `within_deg` degrees of the same frame
    /// of `reference` (frame by frame, in order): for example a repeat run against the
    /// teach run's own poses, the map's frame.
    pub fn tracked_near(&self, reference: &[FrameRecord], within_m: f64, within_deg: f64) -> usize {
        self.records
            .iter()
            .zip(reference)
            .filter(|(r, t)| {
                let e = t.pose.inverse() * r.pose;
                r.status == Status::Tracked
                    && e.translation.vector.norm() <= within_m
                    && e.rotation.angle().to_degrees() <= within_deg
            })
            .count()
    }

    /// Keyframes created (VO and mapping; relocalization creates none).
    pub fn keyframes(&self) -> usize {
        self.records.iter().filter(|r| r.new_keyframe).count()
    }

    /// The keyframes the run used, camera to world: those it made (visual odometry and
    /// mapping, at their frame's time) or the map's (relocalization, at their index in
    /// the map as the time).
    pub fn keyframe_poses(&self) -> Vec<crate::data::trajectory::Stamped> {
        use crate::data::trajectory::Stamped;
        if self.reloc.is_some() {
            self.map_keyframes
                .iter()
                .enumerate()
                .map(|(k, p)| Stamped {
                    t: k as f64,
                    pose: *p,
                })
                .collect()
        } else {
            self.records
                .iter()
                .filter(|r| r.new_keyframe)
                .map(|r| Stamped {
                    t: r.t,
                    pose: r.pose,
                })
                .collect()
        }
    }
}

/// A map file's bytes and where they came from (named in messages).
#[derive(Clone, Debug)]
pub struct MapFile {
    /// The file (or the folder of the run that made it).
    pub path: PathBuf,
    /// The serialized map.
    pub bytes: Vec<u8>,
}

impl MapFile {
    /// Reads a map file (checked against a sequence when used, [`Pipeline::reloc`]).
    ///
    /// # Errors
    /// I/O errors naming the file.
    pub fn read(path: &Path) -> Result<MapFile> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        Ok(MapFile {
            path: path.to_path_buf(),
            bytes,
        })
    }
}

/// The tracker's input for every frame of a sequence under one pipeline: the frames' own
/// gray images or the CAT's outputs, with the frames' depth.
pub struct TrackerInput<'s> {
    seq: &'s LoadedSequence,
    cat: Option<Vec<GrayImage>>,
}

impl<'s> TrackerInput<'s> {
    /// The sequence.
    pub fn sequence(&self) -> &'s LoadedSequence {
        self.seq
    }

    /// The intensities the tracker sees of frame `i`.
    pub fn image(&self, i: usize) -> &GrayImage {
        match &self.cat {
            Some(c) => &c[i],
            None => &self.seq.frames[i].gray,
        }
    }

    /// [`TrackerInput::image`] as the core's view.
    pub fn gray(&self, i: usize) -> Gray<'_> {
        Gray::U8(&self.image(i).data)
    }
}

/// A variant with its CAT model and tracker configuration.
#[derive(Clone, Copy, Debug)]
pub struct Pipeline<'c> {
    /// What the tracker sees.
    pub variant: Variant,
    /// The model of a CAT variant.
    pub cat: Option<&'c Cat>,
    /// The tracker configuration.
    pub config: Config,
}

impl<'c> Pipeline<'c> {
    /// The pipeline of `variant` on `seq` with the tracker configuration
    /// [`Variant::config`]; `cats` must hold the model of a CAT variant. At a working size
    /// larger than the model's (its output carried up, [`guided`]) the int8 CAT tracks
    /// with the dataset's preset, as the other variants: the board runs the model's size.
    ///
    /// # Errors
    /// [`Error::Usage`] when a CAT variant has no model of its precision in `cats`.
    pub fn for_sequence(variant: Variant, cats: &'c [Cat], seq: &LoadedSequence) -> Result<Self> {
        let mut p = Pipeline::with_config(variant, cats, variant.config(seq))?;
        if p.cat.is_some_and(|c| c.size() != (seq.width, seq.height)) {
            p.config = variant.config_on(seq, false);
        }
        Ok(p)
    }

    /// The same pipeline with the refinement on the raw image off when `refine` is false
    /// (`--no-refine`: the CAT's own poses).
    pub fn refining(mut self, refine: bool) -> Self {
        self.config.refine &= refine;
        self
    }

    /// The same pipeline with the depth residual on when `depth` (`--depth`; never off:
    /// `handheld` has it on), see [`tracker_core::Config::depth_residual`].
    pub fn with_depth(mut self, depth: bool) -> Self {
        self.config.depth_residual |= depth;
        self
    }

    /// The pipeline of `variant` with the tracker configuration `config` as it is (no
    /// preset chosen here; for the board's host check, which runs the board's preset).
    ///
    /// # Errors
    /// As [`Pipeline::for_sequence`].
    pub fn with_config(variant: Variant, cats: &'c [Cat], config: Config) -> Result<Self> {
        let cat = match variant.precision() {
            None => None,
            Some(p) => Some(cats.iter().find(|c| c.precision() == p).ok_or_else(|| {
                Error::Usage(format!("{}: no {} model given", variant.name(), p.file()))
            })?),
        };
        Ok(Pipeline {
            variant,
            cat,
            config,
        })
    }

    /// The tracker's input for every frame of `seq` (for a CAT variant, the CAT's outputs).
    ///
    /// # Errors
    /// [`Error::Invalid`] when the frames do not fit the model.
    pub fn input<'s>(&self, seq: &'s LoadedSequence) -> Result<TrackerInput<'s>> {
        let cat = match self.cat {
            Some(c) => Some(c.apply_all(&seq.frames)?),
            None => None,
        };
        Ok(TrackerInput { seq, cat })
    }

    /// Visual odometry over every frame of `input`, from the ground truth of frame 0.
    ///
    /// # Errors
    /// [`Error::Invalid`] when the core rejects the size or camera, or a frame does not fit.
    pub fn vo(&self, input: &TrackerInput<'_>, quiet: bool) -> Result<Track> {
        self.vo_keeping(input, quiet, |_| {})
    }

    /// Visual odometry that calls `keep` with every new keyframe.
    fn vo_keeping(
        &self,
        input: &TrackerInput<'_>,
        quiet: bool,
        mut keep: impl FnMut(&KeyframeView<'_>),
    ) -> Result<Track> {
        let seq = input.seq;
        let cfg = self.config;
        let buf = Buffers {
            floats: vec![0.0f32; Buffers::<(), ()>::f32_len(seq.width, seq.height, cfg.levels)],
            points: vec![KeyPoint::default(); Buffers::<(), ()>::points_len(&cfg)],
        };
        let mut tracker: Tracker<Vec<f32>, Vec<KeyPoint>> =
            Tracker::new(cfg, seq.camera, seq.width, seq.height, buf)
                .map_err(|e| Error::Invalid(format!("{}: {e}", seq.root.display())))?;
        tracker.reset(crate::convert::to_se3(&seq.initial_pose()));
        let records = track_frames(input, "tracking", quiet, |i, gray| {
            let frame = tracker_core::Frame {
                gray,
                depth: &seq.frames[i].depth,
            };
            // The frame's own image, for the refinement of a CAT's pose (unused without).
            let r = tracker.track_refined(&frame, Gray::U8(&seq.frames[i].gray.data))?;
            if r.new_keyframe {
                if let Some(kf) = tracker.keyframe() {
                    keep(&kf);
                }
            }
            Ok((r, None))
        })?;
        Ok(Track {
            records,
            levels: cfg.levels,
            reloc: None,
            map_keyframes: Vec::new(),
        })
    }

    /// Mapping (teach): visual odometry over `input`, keeping every keyframe it makes;
    /// returns the serialized map (format in `tracker_core::map`) and the run.
    ///
    /// # Errors
    /// As [`Pipeline::vo`], and a map that exceeds [`HOST_MAX_KEYFRAMES`].
    pub fn map(&self, input: &TrackerInput<'_>, quiet: bool) -> Result<(Vec<u8>, Track)> {
        let seq = input.seq;
        // Keyframes are copied out as they come (levels, then the raw image's points),
        // then packed into exactly sized storage.
        let mut keyframes: Vec<(Se3, Vec<Vec<KeyPoint>>, Vec<KeyPoint>)> = Vec::new();
        let track = self.vo_keeping(input, quiet, |kf| {
            keyframes.push((
                kf.camera_to_world,
                kf.levels.iter().map(|l| l.to_vec()).collect(),
                kf.raw.to_vec(),
            ))
        })?;
        let total = keyframes
            .iter()
            .map(|(_, l, raw)| l.iter().map(Vec::len).sum::<usize>() + raw.len())
            .sum();
        let mut storage = vec![KeyPoint::default(); total];
        let map_err = |e: MapError| Error::Invalid(format!("{}: map: {e}", seq.root.display()));
        let mut builder = MapBuilder::<HOST_MAX_KEYFRAMES>::new(self.map_meta(seq), &mut storage)
            .map_err(map_err)?;
        for (pose, levels, raw) in &keyframes {
            let mut view = KeyframeView {
                camera_to_world: *pose,
                levels: [&[]; tracker_core::pyramid::MAX_LEVELS],
                raw,
            };
            for (slot, pts) in view.levels.iter_mut().zip(levels) {
                *slot = pts;
            }
            builder.push(&view).map_err(map_err)?;
        }
        let mut bytes = vec![0u8; builder.serialized_len()];
        let n = builder.serialize(&mut bytes).map_err(map_err)?;
        bytes.truncate(n);
        Ok((bytes, track))
    }

    /// Relocalization (repeat): every frame of `input` against `map`, from the ground
    /// truth of frame 0.
    ///
    /// # Errors
    /// A map that does not belong to this sequence's camera, size or tracker levels (naming
    /// the map file); frame errors.
    pub fn reloc(&self, input: &TrackerInput<'_>, map: &MapFile, quiet: bool) -> Result<Track> {
        let seq = input.seq;
        let cfg = self.config;
        let view = MapView::parse(&map.bytes, &self.map_meta(seq))
            .map_err(|e| Error::format(&map.path, None, e.to_string()))?;
        let buf = Buffers {
            floats: vec![0.0f32; Buffers::<(), ()>::f32_len(seq.width, seq.height, cfg.levels)],
            points: vec![KeyPoint::default(); view.max_keyframe_points()],
        };
        let start = crate::convert::to_se3(&seq.initial_pose());
        let map_keyframes = (0..view.len())
            .filter_map(|i| view.keyframe(i))
            .map(|k| to_pose(&k.camera_to_world))
            .collect();
        let mut reloc = Relocalizer::new(&view, cfg, buf, start)
            .map_err(|e| Error::Invalid(format!("{}: {e}", map.path.display())))?;
        let records = track_frames(input, "relocalizing", quiet, |i, gray| {
            // The frame's own image, for the refinement of a CAT's pose on the map's raw
            // points, and its depth (each unused where the preset does not ask for it).
            let frame = tracker_core::Frame {
                gray,
                depth: &seq.frames[i].depth,
            };
            reloc
                .track_rgbd(&frame, Some(Gray::U8(&seq.frames[i].gray.data)))
                .map(|r| (r.track, r.keyframe))
        })?;
        Ok(Track {
            records,
            levels: cfg.levels,
            reloc: Some(*reloc.stats()),
            map_keyframes,
        })
    }

    /// The metadata a map made by this pipeline on `seq` has (and a map used with it must
    /// have).
    pub fn map_meta(&self, seq: &LoadedSequence) -> MapMeta {
        MapMeta {
            camera: seq.camera,
            width: seq.width,
            height: seq.height,
            levels: self.config.levels,
            depth: self.config.depth,
        }
    }
}

/// Feeds every frame's input to `step` (a tracker's `track`), timing each call, and records
/// the results.
fn track_frames(
    input: &TrackerInput<'_>,
    what: &str,
    quiet: bool,
    mut step: impl FnMut(
        usize,
        Gray<'_>,
    ) -> std::result::Result<(TrackResult, Option<usize>), TrackError>,
) -> Result<Vec<FrameRecord>> {
    let seq = input.seq;
    let bar = Progress::new(what, seq.frames.len() as u64, quiet);
    let mut out = Vec::with_capacity(seq.frames.len());
    for (i, f) in seq.frames.iter().enumerate() {
        let start = Instant::now();
        let (r, keyframe) = step(i, input.gray(i)).map_err(|e| {
            Error::Invalid(format!(
                "{}: frame {i} (t = {:.6}): {e}",
                seq.root.display(),
                f.t
            ))
        })?;
        let track_ms = start.elapsed().as_secs_f64() * 1e3;
        out.push(FrameRecord {
            t: f.t,
            camera_to_world: r.camera_to_world,
            pose: to_pose(&r.camera_to_world),
            status: r.status,
            new_keyframe: r.new_keyframe,
            keyframe,
            stats: r.stats,
            track_ms,
        });
        bar.inc(1);
    }
    bar.finish();
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::image::RgbImage;
    use crate::data::tum::Frame;
    use crate::data::{DatasetKind, DepthKind};
    use std::path::Path;

    fn sequence(kind: DatasetKind, frames: Vec<Frame>) -> LoadedSequence {
        LoadedSequence {
            root: PathBuf::from("test"),
            camera: tracker_core::PinholeCamera::new(100.0, 100.0, 63.5, 47.5),
            width: 128,
            height: 96,
            frames,
            kind,
            depth_kind: DepthKind::Metric,
        }
    }

    fn shipped(precision: Precision) -> Cat {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/micro");
        Cat::load(&dir, precision).unwrap()
    }

    /// Frames of the network's size with different content (smooth ramps and a checker).
    fn frames(n: usize) -> Vec<Frame> {
        (0..n)
            .map(|k| {
                let data = (0..96 * 128)
                    .flat_map(|i| {
                        let (x, y) = (i % 128, i / 128);
                        let v = ((x * (k + 1) + y * 2) % 256) as u8
                            ^ (((x / 8 + y / 8) % 2) * 40) as u8;
                        [v, v / 2, 255 - v]
                    })
                    .collect();
                let rgb = RgbImage {
                    width: 128,
                    height: 96,
                    data,
                };
                Frame::new(k as f64, rgb, vec![1.0; 128 * 96], None)
            })
            .collect()
    }

    /// `cfg` with the refinement on the raw image on (a CAT's pipeline off the board).
    fn refining(mut cfg: Config) -> Config {
        cfg.refine = true;
        cfg
    }

    #[test]
    fn variants_pick_their_tracker_preset() {
        let tum = sequence(DatasetKind::Tum, Vec::new());
        let vkitti = sequence(DatasetKind::Vkitti, Vec::new());
        assert_eq!(Variant::Plain.config(&tum), Config::ethl());
        assert_eq!(Variant::FloatCat.config(&tum), refining(Config::ethl()));
        // The int8 CAT is the board's pipeline where the board runs such data.
        assert_eq!(Variant::Int8Cat.config(&tum), refining(Config::embedded()));
        assert_eq!(Variant::Int8Cat.config(&vkitti), refining(Config::vkitti()));
        let affine = Variant::Affine.config(&tum);
        assert!(affine.align.affine && !Variant::Plain.config(&tum).align.affine);
        // The CAT with the affine estimation: the same preset, the brightness model on.
        let mut board_affine = Config::embedded();
        board_affine.align.affine = true;
        assert_eq!(Variant::Int8CatAffine.config(&tum), refining(board_affine));
        let mut ethl_affine = Config::ethl();
        ethl_affine.align.affine = true;
        assert_eq!(Variant::FloatCatAffine.config(&tum), refining(ethl_affine));
        let cats = [shipped(Precision::Float), shipped(Precision::Int8)];
        assert_eq!(
            Variant::columns(true, &cats),
            [
                Variant::Plain,
                Variant::Affine,
                Variant::FloatCat,
                Variant::Int8Cat,
                Variant::Int8CatAffine
            ]
        );
        assert_eq!(
            Variant::columns(false, &cats),
            [Variant::Plain, Variant::FloatCat, Variant::Int8Cat]
        );
        assert_eq!(
            Variant::of_options(Some(&cats[0]), true),
            Variant::FloatCatAffine
        );
        assert_eq!(Variant::of_options(Some(&cats[1]), false), Variant::Int8Cat);
        assert_eq!(Variant::of_options(None, true), Variant::Affine);
        // A CAT variant needs its model.
        let int8 = [shipped(Precision::Int8)];
        let e = Pipeline::for_sequence(Variant::FloatCat, &int8, &tum).unwrap_err();
        assert!(e.to_string().contains("model.catf"), "{e}");
        let p = Pipeline::for_sequence(Variant::Int8Cat, &int8, &tum).unwrap();
        assert_eq!(p.config, refining(Config::embedded()));
        // At twice the model's size it is not the board's pipeline: the dataset's preset.
        let big = LoadedSequence {
            width: 256,
            height: 192,
            ..sequence(DatasetKind::Tum, Vec::new())
        };
        let p = Pipeline::for_sequence(Variant::Int8CatAffine, &int8, &big).unwrap();
        assert_eq!(p.config, refining(ethl_affine));
        assert_eq!(p.refining(false).config, ethl_affine);
        assert_eq!(p.refining(true).config, refining(ethl_affine));
    }

    /// One engine per worker, its arena reused frame after frame, gives what a fresh
    /// engine (blob parsed, arena allocated) gives for each frame alone.
    #[test]
    fn a_reused_engine_gives_the_fresh_engines_output() {
        let frames = frames(5);
        for precision in [Precision::Int8, Precision::Float] {
            let cat = shipped(precision);
            let all = cat.apply_all(&frames).unwrap();
            let mut engine = cat.engine().unwrap();
            for (k, f) in frames.iter().enumerate() {
                let fresh = cat.engine().unwrap().apply(&f.rgb).unwrap();
                assert_eq!(all[k], fresh, "{precision:?} frame {k}");
                assert_eq!(
                    engine.apply(&f.rgb).unwrap(),
                    fresh,
                    "{precision:?} frame {k}"
                );
            }
            // Different frames, different outputs: the check compares something.
            assert_ne!(all[0], all[1]);
        }
        let small = RgbImage {
            width: 64,
            height: 48,
            data: vec![0; 64 * 48 * 3],
        };
        let e = shipped(Precision::Int8)
            .engine()
            .unwrap()
            .apply(&small)
            .unwrap_err();
        assert!(
            e.to_string().contains("64x48") && e.to_string().contains("128x96"),
            "{e}"
        );
    }

    /// A frame twice the network's size: the CAT runs on it averaged down, and its output
    /// is carried up to the frame's size ([`guided`]); the working size takes the model's
    /// size or a whole multiple of it.
    #[test]
    fn a_larger_frame_gets_the_cats_output_at_its_own_size() {
        use crate::commands::track::working_size;
        let cat = shipped(Precision::Int8);
        let f = &frames(1)[0].rgb;
        let mut big = RgbImage::new(2 * f.width, 2 * f.height);
        for (i, px) in big.data.chunks_exact_mut(3).enumerate() {
            let (x, y) = (i % big.width, i / big.width);
            // Each pixel of the frame, with a ramp inside each 2x2 block (detail the
            // network's size cannot hold).
            let v = f.pixel(x / 2, y / 2);
            let d = (x % 2 + 2 * (y % 2)) as u8;
            px.copy_from_slice(&[
                v[0].saturating_add(d),
                v[1].saturating_add(d),
                v[2].saturating_add(d),
            ]);
        }
        let mut engine = cat.engine().unwrap();
        let out = engine.apply(&big).unwrap();
        assert_eq!((out.width, out.height), (big.width, big.height));
        let small = guided::downsample(&big, 2);
        let want = guided::upsample(
            &big.to_gray(),
            &small.to_gray(),
            &engine.apply(&small).unwrap(),
        );
        assert_eq!(out, want);
        assert_eq!(
            working_size(Some((256, 192)), Some(&cat)).unwrap(),
            (256, 192)
        );
        assert_eq!(working_size(None, Some(&cat)).unwrap(), (128, 96));
        for size in [(200, 150), (256, 96), (64, 48)] {
            let e = working_size(Some(size), Some(&cat))
                .unwrap_err()
                .to_string();
            assert!(e.contains("whole multiple") && e.contains("256x192"), "{e}");
        }
    }

    /// The paper's RGB CAT (3 to 3 channels), float and int8: the tracker gets the luma of
    /// its three output planes, as frames become gray.
    #[test]
    fn an_rgb_cat_gives_the_luma_of_its_output() {
        use crate::data::image::luma;
        use cat_int8::float::FloatModel;
        use cat_int8::quant::{quantize, QuantOptions};
        let mut config = cat_int8::UNetConfig::micro();
        (config.in_channels, config.out_channels) = (3, 3);
        let float = FloatModel::random(config, 11).unwrap();
        let dir = std::env::temp_dir().join(format!("host-sim-rgb-cat-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("model.catf");
        float.write(&path).unwrap();
        let frames = frames(2);
        let mut input = Vec::new();
        cat::planar_input(&frames[0].rgb, &config, &mut input).unwrap();
        let calib = vec![input.iter().map(|&v| f32::from(v) / 255.0).collect()];
        let int8 = quantize(&float, &calib, &QuantOptions::default()).unwrap();
        let cats = [
            Cat::load_file(&path, Precision::Float).unwrap(),
            Cat::from_blob(int8.blob, "rgb.cat8").unwrap(),
        ];
        std::fs::remove_dir_all(&dir).unwrap();
        for cat in &cats {
            let mut engine = cat.engine().unwrap();
            for f in &frames {
                cat::planar_input(&f.rgb, &config, &mut input).unwrap();
                let planes = engine.run(&input).unwrap().to_vec();
                let n = 128 * 96;
                let want: Vec<u8> = (0..n)
                    .map(|i| luma(planes[i], planes[n + i], planes[2 * n + i]))
                    .collect();
                // The planes differ, so taking one plane (or the wrong order) would fail.
                assert_ne!(planes[..n], planes[n..2 * n]);
                assert_eq!(
                    engine.apply(&f.rgb).unwrap().data,
                    want,
                    "{:?}",
                    cat.precision()
                );
            }
        }
    }

    /// `--preset` replaces the dataset's preset; the affine variant switches the brightness
    /// model on, and no variant switches off the one `handheld` has on; a CAT refines.
    #[test]
    fn a_chosen_preset_replaces_the_datasets() {
        assert_eq!(Variant::Plain.config_with(Preset::Vkitti), Config::vkitti());
        assert_eq!(
            Variant::Int8Cat.config_with(Preset::Ethl),
            refining(Config::ethl())
        );
        assert_eq!(
            Variant::Int8Cat.config_with(Preset::Embedded),
            refining(Config::embedded())
        );
        let mut affine = Config::embedded();
        affine.align.affine = true;
        assert_eq!(Variant::Affine.config_with(Preset::Embedded), affine);
        assert!(Config::handheld().align.affine);
        assert_eq!(
            Variant::Plain.config_with(Preset::Handheld),
            Config::handheld()
        );
    }

    /// `--depth` switches the depth residual on for any preset and variant, and its absence
    /// does not switch off the one `handheld` has on.
    #[test]
    fn depth_option_switches_the_depth_residual_on() {
        let none: [Cat; 0] = [];
        for (preset, on) in [(Preset::Ethl, false), (Preset::Handheld, true)] {
            for variant in [Variant::Plain, Variant::Affine] {
                let p = || Pipeline::with_config(variant, &none, variant.config_with(preset));
                assert_eq!(p().unwrap().with_depth(false).config.depth_residual, on);
                let depth = p().unwrap().with_depth(true).config;
                let mut want = variant.config_with(preset);
                want.depth_residual = true;
                assert_eq!(depth, want, "{preset:?} {variant:?}");
            }
        }
    }
}
