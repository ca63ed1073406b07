//! `host-sim vo`, `host-sim map` and `host-sim reloc`: one sequence through the pipeline
//! ([`crate::pipeline`]) with or without a CAT, written as a run ([`crate::runs`]).

use super::TrackerArgs;
use crate::convert::parse_size;
use crate::data::camera::Camera;
use crate::data::stereo::StereoParams;
use crate::data::{load_dataset, DatasetSpec, LoadOptions, LoadedSequence};
use crate::eval::run::{table_header, write_run, RunReport};
use crate::pipeline::{load_cat, Cat, MapFile, Pipeline, Preset, Track, Variant};
use crate::runs::output::{ForceArg, Output};
use crate::runs::write_atomically;
use crate::Result;
use std::path::{Path, PathBuf};

/// Options of every command that reads one sequence.
#[derive(clap::Args, Debug, Clone)]
pub struct SequenceArgs {
    /// The sequence: `tum:DIR` or a bare DIR (TUM RGB-D layout, as `host-sim synth`
    /// writes), `ethl:ROOT/SEQ/COND`, `vkitti:ROOT/SEQ/COND`, `kitti:ROOT/SEQ[@light|@dark]`
    /// (see `data::spec`).
    #[arg(long)]
    pub dataset: String,
    /// Intrinsics: a preset (tum-fr1, tum-fr2, tum-fr3, ethl-syn, ethl-real) or
    /// `fx,fy,cx,cy[,k1,k2,p1,p2,k3]`; default: the dataset's own (camera.txt, the ETHL or
    /// Virtual KITTI camera); not for KITTI.
    #[arg(long, value_parser = Camera::parse_option)]
    pub camera: Option<Camera>,
    /// Working size WxH: frames are undistorted, resized and centre-cropped to it (the
    /// paper: 256x192); with `--cat` the model's input size, which is the default then.
    #[arg(long, value_parser = parse_size)]
    pub size: Option<(usize, usize)>,
    /// Use only the first N frames.
    #[arg(long)]
    pub max_frames: Option<usize>,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}

/// What the tracker sees: the frames, the affine baseline, or a CAT's output (with or
/// without the affine estimation on it).
#[derive(clap::Args, Debug, Clone, Default)]
pub struct VariantArgs {
    /// CAT model to run before tracking: a `.catf` or `.cat8` file, or a model folder
    /// (its `model.cat8`, what the board runs, else its `model.catf`).
    #[arg(long)]
    pub cat: Option<PathBuf>,
    /// Estimate an affine brightness change per frame: alone, the classical baseline to the
    /// CAT; with `--cat`, on the CAT's output (what the CAT leaves of a light change).
    #[arg(long)]
    pub affine: bool,
    /// `--no-refine`, `--depth`.
    #[command(flatten)]
    pub tracker: TrackerArgs,
}

impl VariantArgs {
    /// The model of `--cat`, if given.
    ///
    /// # Errors
    /// As [`load_cat`].
    pub fn load(&self) -> Result<Option<Cat>> {
        self.cat.as_deref().map(load_cat).transpose()
    }
}

/// Segment lengths of the errors.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct SegmentArgs {
    /// Segment lengths (m) of the translational and rotational errors, comma separated;
    /// default: the paper's for the dataset (ETHL and TUM 0.25,0.5,1,2,3; Virtual KITTI
    /// 25,50,100,200,300; KITTI 100,200,400,600,800).
    #[arg(long, value_delimiter = ',')]
    pub segments: Option<Vec<f64>>,
}

/// The sequence and what the tracker sees of it: the options of every command that tracks
/// one sequence.
#[derive(clap::Args, Debug, Clone)]
pub struct TrackArgs {
    /// The sequence.
    #[command(flatten)]
    pub seq: SequenceArgs,
    /// What the tracker sees (a map is used with the variant it was made with).
    #[command(flatten)]
    pub variant: VariantArgs,
    /// Tracker preset instead of the variant's on this dataset (a map is used with the
    /// preset it was made with: its pyramid levels and depth model are checked).
    #[arg(long, value_enum)]
    pub preset: Option<Preset>,
}

impl TrackArgs {
    /// The outputs of `command` on these options: they may not overlap the dataset or the
    /// model read.
    ///
    /// # Errors
    /// A bad `--dataset`.
    pub fn output(&self, command: &str, force: ForceArg) -> Result<Output> {
        let spec = DatasetSpec::parse(&self.seq.dataset)?;
        let out = Output::new(command, force.force).reading(spec.path());
        Ok(match &self.variant.cat {
            Some(cat) => out.reading(cat),
            None => out,
        })
    }
}

/// Options of `host-sim vo`.
#[derive(clap::Args, Debug, Clone)]
pub struct VoArgs {
    /// The sequence and variant.
    #[command(flatten)]
    pub track: TrackArgs,
    /// Output folder for `trajectory.txt`, `groundtruth.txt`, `frames.csv` and `metrics.json`.
    #[arg(long)]
    pub out: PathBuf,
    /// Segment lengths.
    #[command(flatten)]
    pub segments: SegmentArgs,
    /// Writing into a folder of others' files.
    #[command(flatten)]
    pub force: ForceArg,
}

/// Options of `host-sim map`.
#[derive(clap::Args, Debug, Clone)]
pub struct MapArgs {
    /// The sequence to map and the variant.
    #[command(flatten)]
    pub track: TrackArgs,
    /// The map file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Replacing a file that is not a map.
    #[command(flatten)]
    pub force: ForceArg,
}

/// Options of `host-sim reloc`.
#[derive(clap::Args, Debug, Clone)]
pub struct RelocArgs {
    /// The sequence to relocalize (same camera and working size as the map's) and the
    /// variant.
    #[command(flatten)]
    pub track: TrackArgs,
    /// The map file (from `host-sim map`).
    #[arg(long)]
    pub map: PathBuf,
    /// Output folder for `trajectory.txt`, `groundtruth.txt`, `frames.csv` and `metrics.json`.
    #[arg(long)]
    pub out: PathBuf,
    /// Segment lengths.
    #[command(flatten)]
    pub segments: SegmentArgs,
    /// Writing into a folder of others' files.
    #[command(flatten)]
    pub force: ForceArg,
}

/// The paper's working size, when no model sets it.
pub const PAPER_SIZE: (usize, usize) = crate::data::preprocess::PAPER_SIZE;

/// A sequence with the model that runs on it.
pub struct Loaded {
    /// The sequence at the working size.
    pub seq: LoadedSequence,
    /// The model of `--cat`.
    pub cats: Vec<Cat>,
    /// The variant the options select.
    pub variant: Variant,
    /// The preset of `--preset`.
    pub preset: Option<Preset>,
    /// Not `--no-refine`.
    pub refine: bool,
    /// `--depth`.
    pub depth: bool,
}

impl Loaded {
    /// The pipeline of the options on the sequence: the variant's tracker configuration on
    /// it ([`Variant::config`]) or the one of `--preset` ([`Variant::config_with`]),
    /// without the refinement on the raw image under `--no-refine`, with the depth residual
    /// under `--depth`.
    ///
    /// # Errors
    /// As [`Pipeline::for_sequence`].
    pub fn pipeline(&self) -> Result<Pipeline<'_>> {
        let p = match self.preset {
            Some(p) => Pipeline::with_config(self.variant, &self.cats, self.variant.config_with(p)),
            None => Pipeline::for_sequence(self.variant, &self.cats, &self.seq),
        };
        Ok(p?.refining(self.refine).with_depth(self.depth))
    }

    /// The segment lengths: `--segments` or the dataset's.
    pub fn segments(&self, args: &SegmentArgs) -> Vec<f64> {
        args.segments
            .clone()
            .unwrap_or_else(|| self.seq.kind.segments().to_vec())
    }

    /// The label of a run of `task`: the task and the variant.
    pub fn label(&self, task: &str) -> String {
        match self.preset {
            Some(p) => format!("{task} {} ({} preset)", self.variant.slug(), p.name()),
            None => format!("{task} {}", self.variant.slug()),
        }
    }

    /// Evaluates the run `track` of `task`, then claims `out` for `output` and writes the
    /// run there; prints its row of the paper's tables and its timing.
    ///
    /// # Errors
    /// As [`RunReport::of`] (nothing is written then), [`Output::claim_dir`] and
    /// [`write_run`].
    pub fn finish(
        &self,
        task: &str,
        track: &Track,
        (output, out): (&Output, &Path),
        segments: &SegmentArgs,
    ) -> Result<RunReport> {
        let seq = &self.seq;
        let report = RunReport::of(&self.label(task), track, seq, &self.segments(segments))?;
        output.claim_dir(out)?;
        write_run(out, track, seq, &report)?;
        println!("{}\n{}", table_header(), report.table_row());
        let t = &report.timing;
        print!(
            "per-frame {task} at {}x{}: median {:.2} ms, mean {:.2} ms, p90 {:.2} ms; {:.0} visible points; iterations per level",
            seq.width, seq.height, t.median_ms, t.mean_ms, t.p90_ms, report.mean_visible_points
        );
        for l in &report.levels {
            print!(" {}: {:.1}", l.level, l.iterations);
        }
        match &report.relocalization {
            Some(r) => println!(
                "; {} keyframe switches, {} alignments",
                r.keyframe_switches, r.alignments
            ),
            None => println!("; {} keyframes", track.keyframes()),
        }
        let r = &report.recovery;
        println!(
            "{} dips tracked, {} recovery searches, {} recoveries (frames to recover: {} in all, at most {}), {} restarts",
            r.dips, r.searches, r.recoveries, r.frames_to_recover, r.longest_recovery, r.restarts
        );
        if report.refined_frames > 0 {
            println!(
                "{} of {} tracked frames refined on the frames' own images",
                report.refined_frames,
                track.tracked().count()
            );
        }
        println!("{}", report.metrics);
        println!("wrote {}", out.display());
        Ok(report)
    }
}

/// Loads the model (if any) and the sequence at the working size: `--size`, the model's
/// input size, or the paper's.
///
/// # Errors
/// A bad `--dataset`; a model that cannot be loaded; a `--size` the model does not take;
/// everything the readers report, naming the file.
pub fn load(args: &TrackArgs) -> Result<Loaded> {
    let (seq, variant) = (&args.seq, &args.variant);
    let cat = variant.load()?;
    let size = working_size(seq.size, cat.as_ref())?;
    let spec = DatasetSpec::parse(&seq.dataset)?;
    let opts = LoadOptions {
        size,
        max_frames: seq.max_frames,
        camera: seq.camera,
        quiet: seq.quiet,
        stereo: StereoParams::default(),
    };
    Ok(Loaded {
        seq: load_dataset(&spec, &opts)?,
        variant: Variant::of_options(cat.as_ref(), variant.affine),
        preset: args.preset,
        refine: !variant.tracker.no_refine,
        depth: variant.tracker.depth,
        cats: cat.into_iter().collect(),
    })
}

/// The working size: `size` when given (with a model, its input size or a whole multiple
/// of it on both axes: the CAT's output is then carried up to it, [`crate::pipeline::guided`]),
/// else the model's input size when there is a model, else the paper's.
///
/// # Errors
/// [`crate::Error::Usage`] for a `--size` the model does not take.
pub fn working_size(size: Option<(usize, usize)>, cat: Option<&Cat>) -> Result<(usize, usize)> {
    match (size, cat) {
        (Some(s), Some(c)) if crate::pipeline::guided::scale(s, c.size()).is_none() => {
            let (w, h) = c.size();
            Err(crate::Error::Usage(format!(
                "--size {}x{}: the CAT takes {w}x{h} or a whole multiple of it ({}x{}, ...; \
                 leave --size out to use {w}x{h})",
                s.0,
                s.1,
                2 * w,
                2 * h
            )))
        }
        (Some(s), _) => Ok(s),
        (None, Some(c)) => Ok(c.size()),
        (None, None) => Ok(PAPER_SIZE),
    }
}

/// Runs `host-sim vo`.
///
/// # Errors
/// Bad input (naming the file), an unsupported size, unwritable output.
pub fn run_vo(args: &VoArgs) -> Result<()> {
    let output = args.track.output("vo", args.force)?;
    output.check_dir(&args.out)?;
    let l = load(&args.track)?;
    let p = l.pipeline()?;
    let track = p.vo(&p.input(&l.seq)?, args.track.seq.quiet)?;
    l.finish("vo", &track, (&output, &args.out), &args.segments)
        .map(|_| ())
}

/// Runs `host-sim map`.
///
/// # Errors
/// Bad input naming the file; an unwritable map.
pub fn run_map(args: &MapArgs) -> Result<()> {
    let output = args.track.output("map", args.force)?;
    let is_map = |head: &[u8]| head.starts_with(&tracker_core::map::MAGIC);
    output.claim_file(&args.out, is_map)?;
    let l = load(&args.track)?;
    let p = l.pipeline()?;
    let (bytes, track) = p.map(&p.input(&l.seq)?, args.track.seq.quiet)?;
    output.claim_file(&args.out, is_map)?;
    write_atomically(&args.out, &bytes)?;
    // The file was just written by the builder: it parses.
    let raw_points = tracker_core::map::read_meta(&bytes)
        .and_then(|meta| tracker_core::map::MapView::parse(&bytes, &meta))
        .map_or(0, |v| {
            (0..v.len())
                .filter_map(|i| v.keyframe(i))
                .map(|e| e.raw)
                .sum::<usize>()
        });
    println!(
        "map {} ({}): {} keyframes, {} bytes, from {} frames ({} tracked); {}",
        args.out.display(),
        l.variant.name(),
        track.keyframes(),
        bytes.len(),
        track.records.len(),
        track.tracked().count(),
        if raw_points > 0 {
            format!("{raw_points} points of the frames' own images, for the refinement of a CAT's poses in relocalization")
        } else {
            "no points of the frames' own images (no refinement in relocalization)".to_string()
        }
    );
    Ok(())
}

/// Runs `host-sim reloc`.
///
/// # Errors
/// Bad input or a map that does not fit the sequence, naming the file; unwritable output.
pub fn run_reloc(args: &RelocArgs) -> Result<()> {
    let output = args.track.output("reloc", args.force)?.reading(&args.map);
    output.check_dir(&args.out)?;
    let l = load(&args.track)?;
    let map = MapFile::read(&args.map)?;
    let p = l.pipeline()?;
    let track = p.reloc(&p.input(&l.seq)?, &map, args.track.seq.quiet)?;
    l.finish("reloc", &track, (&output, &args.out), &args.segments)
        .map(|_| ())
}
