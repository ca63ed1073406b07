//! Runs `tracker-core` visual odometry over a dataset sequence (`host-sim vo`), and the
//! pieces the other tracking commands share: loading a sequence at the working size,
//! recording per-frame results, and writing trajectory, metrics and per-frame CSV.

use crate::convert::{parse_size, to_pose, to_se3};
use crate::data::camera::Camera;
use crate::data::spec::{load_dataset, DatasetKind, DatasetSpec, DepthKind, LoadOptions};
use crate::data::stereo::StereoParams;
use crate::data::trajectory::{write_tum, Stamped};
use crate::data::tum::Frame;
use crate::metrics::{evaluate, EvalOptions, Report};
use crate::progress::Progress;
use crate::{Error, Pose, Result};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;
use tracker_core::vo::TrackStats;
use tracker_core::{Buffers, Config, Gray, KeyPoint, KeyframeView, PinholeCamera, Status, Tracker};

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
    #[arg(long)]
    pub camera: Option<String>,
    /// Working size WxH: frames are undistorted, resized and centre-cropped to it (the paper: 256x192).
    #[arg(long, default_value = "256x192", value_parser = parse_size)]
    pub size: (usize, usize),
    /// Use only the first N frames.
    #[arg(long)]
    pub max_frames: Option<usize>,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}

/// Options of `host-sim vo`.
#[derive(clap::Args, Debug, Clone)]
pub struct VoArgs {
    /// The sequence.
    #[command(flatten)]
    pub seq: SequenceArgs,
    /// Output folder for `trajectory.txt`, `groundtruth.txt`, `frames.csv` and `metrics.json`.
    #[arg(long)]
    pub out: PathBuf,
    /// Estimate an affine brightness change per frame (the classical baseline to the CAT;
    /// on in the `handheld` preset anyway).
    #[arg(long)]
    pub affine: bool,
    /// Tracker preset instead of the dataset's (see [`parse_preset`]).
    #[arg(long, value_parser = parse_preset)]
    pub preset: Option<Config>,
    /// Segment lengths (m) of the translational and rotational errors, comma separated;
    /// default: the paper's for the dataset (ETHL and TUM 0.25,0.5,1,2,3; Virtual KITTI
    /// 25,50,100,200,300; KITTI 100,200,400,600,800).
    #[arg(long, value_delimiter = ',')]
    pub segments: Option<Vec<f64>>,
}

/// `--preset`: `ethl`, `handheld` (a real hand-held RGB-D camera, [`Config::handheld`]),
/// `embedded` (the firmware's) or `vkitti`.
///
/// # Errors
/// [`Error::Usage`] for any other name.
pub fn parse_preset(text: &str) -> Result<Config> {
    match text {
        "ethl" => Ok(Config::ethl()),
        "handheld" => Ok(Config::handheld()),
        "embedded" => Ok(Config::embedded()),
        "vkitti" => Ok(Config::vkitti()),
        _ => Err(Error::Usage(format!(
            "--preset {text:?}: expected ethl, handheld, embedded or vkitti"
        ))),
    }
}

/// The tracker configuration of a command: `preset` or the sequence's, with the affine
/// model switched on by `affine` (never off: a preset may have it on).
pub fn command_config(seq: &LoadedSequence, preset: Option<Config>, affine: bool) -> Config {
    let mut cfg = preset.unwrap_or_else(|| seq.config());
    cfg.align.affine |= affine;
    cfg
}

/// A sequence loaded at the working size, ready to track (whatever the dataset: see
/// [`crate::data::spec`]).
#[derive(Debug)]
pub struct LoadedSequence {
    /// The folder it came from.
    pub root: PathBuf,
    /// Working-size intrinsics.
    pub camera: PinholeCamera,
    /// Working width.
    pub width: usize,
    /// Working height.
    pub height: usize,
    /// The frames, in time order. Their `depth` is in metres, or for
    /// [`DepthKind::Disparity`] the stereo disparity in working-size pixels.
    pub frames: Vec<Frame>,
    /// The dataset family (tracker preset, segment lengths).
    pub kind: DatasetKind,
    /// What the frames' `depth` values are.
    pub depth_kind: DepthKind,
}

impl LoadedSequence {
    /// Parses `--dataset`, then opens and loads the sequence (frames decoded in parallel).
    ///
    /// # Errors
    /// A bad `--dataset` or `--camera` ([`Error::Usage`]); everything the readers report,
    /// naming the file (see [`load_dataset`]).
    pub fn load(args: &SequenceArgs) -> Result<LoadedSequence> {
        let camera = args
            .camera
            .as_deref()
            .map(Camera::parse_option)
            .transpose()?;
        let spec = DatasetSpec::parse(&args.dataset)?;
        let opts = LoadOptions {
            size: args.size,
            max_frames: args.max_frames,
            camera,
            quiet: args.quiet,
            stereo: StereoParams::default(),
        };
        load_dataset(&spec, &opts)
    }

    /// The tracker preset for this sequence: ETHL settings for TUM and ETHL, Virtual KITTI's,
    /// or KITTI's stereo settings with this sequence's working-size `fx * baseline`.
    pub fn config(&self) -> Config {
        self.kind.config(self.depth_kind)
    }

    /// Ground truth at the frame times (frames without ground truth are left out).
    pub fn groundtruth(&self) -> Vec<Stamped> {
        self.frames
            .iter()
            .filter_map(|f| f.gt.map(|pose| Stamped { t: f.t, pose }))
            .collect()
    }

    /// The pose the tracker starts from: ground truth of frame 0 (identity if unknown).
    pub fn initial_pose(&self) -> Pose {
        self.frames
            .first()
            .and_then(|f| f.gt)
            .unwrap_or_else(Pose::identity)
    }
}

/// What happened to one frame.
#[derive(Clone, Debug)]
pub struct FrameRecord {
    /// Timestamp (s).
    pub t: f64,
    /// Camera to world (estimate, or prediction when lost).
    pub pose: Pose,
    /// Tracked or lost.
    pub status: Status,
    /// The frame became a keyframe.
    pub new_keyframe: bool,
    /// The core's measurements.
    pub stats: TrackStats,
    /// Time spent in the core's `track` call (ms).
    pub track_ms: f64,
}

/// A tracker over heap buffers allocated once.
pub type HostTracker = Tracker<Vec<f32>, Vec<KeyPoint>>;

/// Allocates the buffers and builds a tracker for a loaded sequence.
///
/// # Errors
/// [`Error::Invalid`] when the core rejects the size or camera.
pub fn new_tracker(cfg: Config, seq: &LoadedSequence) -> Result<HostTracker> {
    let buf = Buffers {
        floats: vec![0.0f32; Buffers::<(), ()>::f32_len(seq.width, seq.height, cfg.levels)],
        points: vec![KeyPoint::default(); Buffers::<(), ()>::points_len(&cfg)],
    };
    Tracker::new(cfg, seq.camera, seq.width, seq.height, buf)
        .map_err(|e| Error::Invalid(format!("{}: {e}", seq.root.display())))
}

/// Tracks every frame of `seq` with `gray(i)` as the intensities of frame `i`
/// (the frame's own gray image, or a CAT output), calling `on_keyframe` with every new
/// keyframe (mapping mode).
///
/// # Errors
/// [`Error::Invalid`] when a frame does not fit the tracker; errors of `on_keyframe`.
pub fn run_vo<'a>(
    seq: &'a LoadedSequence,
    cfg: Config,
    gray: impl Fn(usize) -> Gray<'a>,
    quiet: bool,
    mut on_keyframe: impl FnMut(&KeyframeView<'_>) -> Result<()>,
) -> Result<Vec<FrameRecord>> {
    let mut tracker = new_tracker(cfg, seq)?;
    tracker.reset(to_se3(&seq.initial_pose()));
    let bar = Progress::new("tracking", seq.frames.len() as u64, quiet);
    let mut out = Vec::with_capacity(seq.frames.len());
    for (i, f) in seq.frames.iter().enumerate() {
        let frame = tracker_core::Frame {
            gray: gray(i),
            depth: &f.depth,
        };
        let start = Instant::now();
        let r = tracker.track(&frame).map_err(|e| {
            Error::Invalid(format!(
                "{}: frame {i} (t = {:.6}): {e}",
                seq.root.display(),
                f.t
            ))
        })?;
        let track_ms = start.elapsed().as_secs_f64() * 1e3;
        if r.new_keyframe {
            if let Some(kf) = tracker.keyframe() {
                on_keyframe(&kf)?;
            }
        }
        out.push(FrameRecord {
            t: f.t,
            pose: to_pose(&r.camera_to_world),
            status: r.status,
            new_keyframe: r.new_keyframe,
            stats: r.stats,
            track_ms,
        });
        bar.inc(1);
    }
    bar.finish();
    Ok(out)
}

/// Median, mean and 90th percentile of per-frame times.
#[derive(Clone, Debug, Serialize)]
pub struct Timing {
    /// Median (ms).
    pub median_ms: f64,
    /// Mean (ms).
    pub mean_ms: f64,
    /// 90th percentile (ms).
    pub p90_ms: f64,
}

impl Timing {
    /// Statistics of the `track_ms` of `records`.
    pub fn of(records: &[FrameRecord]) -> Timing {
        let mut v: Vec<f64> = records.iter().map(|r| r.track_ms).collect();
        v.sort_by(f64::total_cmp);
        let at = |q: f64| {
            v.get(((v.len() as f64 - 1.0) * q).round() as usize)
                .copied()
                .unwrap_or(0.0)
        };
        Timing {
            median_ms: at(0.5),
            mean_ms: v.iter().sum::<f64>() / v.len().max(1) as f64,
            p90_ms: at(0.9),
        }
    }
}

/// Everything `metrics.json` holds for one run.
#[derive(Clone, Debug, Serialize)]
pub struct RunSummary {
    /// What ran (for example `vo` or `reloc`, and the variant).
    pub label: String,
    /// The sequence folder.
    pub dataset: String,
    /// Working size.
    pub size: (usize, usize),
    /// The paper's metrics, ATE and RPE.
    pub metrics: Report,
    /// Per-frame tracking time.
    pub timing: Timing,
    /// Keyframes created (VO) or keyframe switches (relocalization).
    pub keyframes: usize,
    /// Mean keyframe points used at the finest level (visible points).
    pub mean_visible_points: f64,
    /// Mean solver iterations per level (level 0 first) over tracked frames.
    pub mean_iterations: Vec<f64>,
    /// Lost frames by reason.
    pub lost_reasons: Vec<(String, usize)>,
}

impl RunSummary {
    /// One row of the paper's tables: frames tracked, trans. error, rot. error.
    pub fn table_row(&self) -> String {
        let m = &self.metrics;
        let f = |v: Option<f64>, scale: f64| {
            v.map_or("n/a".to_string(), |v| format!("{:.2}", v * scale))
        };
        format!(
            "| {} | {:.2} | {} | {} |",
            self.label,
            m.tracked_percent,
            f(m.trans_err_percent, 1.0),
            f(m.rot_err_deg_per_m, 100.0)
        )
    }
}

/// Header of [`RunSummary::table_row`].
pub const TABLE_HEADER: &str =
    "| run | frames tracked (%) | trans. err. (% dist.) | rot. err. (1e-2 deg/m) |\n|---|---|---|---|";

/// Writes `trajectory.txt` (tracked frames only, TUM format), `groundtruth.txt`
/// (ground truth at the frame times), `frames.csv` and `metrics.json` into `out`, and
/// returns the summary.
///
/// # Errors
/// I/O errors naming the file; [`Error::Invalid`] when there is no ground truth to evaluate against.
pub fn write_run(
    out: &Path,
    label: &str,
    seq: &LoadedSequence,
    records: &[FrameRecord],
    segments: &[f64],
) -> Result<RunSummary> {
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let est: Vec<Stamped> = records
        .iter()
        .filter(|r| r.status == Status::Tracked)
        .map(|r| Stamped {
            t: r.t,
            pose: r.pose,
        })
        .collect();
    let gt = seq.groundtruth();
    write_tum(&out.join("trajectory.txt"), &est)?;
    write_tum(&out.join("groundtruth.txt"), &gt)?;
    let mut csv = String::from("t,status,new_keyframe,visible,inliers,inlier_ratio,residual_rms,condition,it0,it1,it2,it3,gain,bias,track_ms\n");
    for r in records {
        let s = &r.stats;
        let status = match r.status {
            Status::Tracked => "tracked".to_string(),
            Status::Lost(why) => format!("lost:{why:?}"),
        };
        csv += &format!(
            "{:.6},{},{},{},{},{:.4},{:.4},{:.3e},{},{},{},{},{:.4},{:.4},{:.3}\n",
            r.t,
            status,
            r.new_keyframe as u8,
            s.levels[0].visible,
            s.levels[0].inliers,
            s.inlier_ratio,
            s.residual_rms,
            s.condition,
            s.levels[0].iterations,
            s.levels[1].iterations,
            s.levels[2].iterations,
            s.levels[3].iterations,
            s.affine.gain,
            s.affine.bias,
            r.track_ms
        );
    }
    let csv_path = out.join("frames.csv");
    std::fs::write(&csv_path, csv).map_err(|e| Error::io(&csv_path, e))?;
    if gt.is_empty() {
        return Err(Error::Invalid(format!(
            "{}: no ground truth to evaluate against",
            seq.root.display()
        )));
    }
    let opts = EvalOptions::with_segments(segments);
    opts.validate()?;
    let metrics = evaluate(&gt, &est, &opts)?;
    let tracked: Vec<&FrameRecord> = records
        .iter()
        .filter(|r| r.status == Status::Tracked)
        .collect();
    let mean = |f: &dyn Fn(&FrameRecord) -> f64| {
        tracked.iter().map(|r| f(r)).sum::<f64>() / tracked.len().max(1) as f64
    };
    let mut reasons: Vec<(String, usize)> = Vec::new();
    for r in records {
        if let Status::Lost(why) = r.status {
            let key = format!("{why:?}");
            match reasons.iter_mut().find(|(k, _)| *k == key) {
                Some((_, n)) => *n += 1,
                None => reasons.push((key, 1)),
            }
        }
    }
    let summary = RunSummary {
        label: label.to_string(),
        dataset: seq.root.display().to_string(),
        size: (seq.width, seq.height),
        metrics,
        timing: Timing::of(records),
        keyframes: records.iter().filter(|r| r.new_keyframe).count(),
        mean_visible_points: mean(&|r| r.stats.levels[0].visible as f64),
        mean_iterations: (0..4)
            .map(|l| mean(&|r| r.stats.levels[l].iterations as f64))
            .collect(),
        lost_reasons: reasons,
    };
    let json = out.join("metrics.json");
    let text = serde_json::to_string_pretty(&summary)
        .map_err(|e| Error::Invalid(format!("{}: {e}", json.display())))?;
    std::fs::write(&json, text + "\n").map_err(|e| Error::io(&json, e))?;
    Ok(summary)
}

/// Runs `host-sim vo`.
///
/// # Errors
/// Bad input (naming the file), an unsupported size, unwritable output.
pub fn run(args: &VoArgs) -> Result<()> {
    let seq = LoadedSequence::load(&args.seq)?;
    let cfg = command_config(&seq, args.preset, args.affine);
    let segments = args
        .segments
        .clone()
        .unwrap_or_else(|| seq.kind.segments().to_vec());
    let records = run_vo(
        &seq,
        cfg,
        |i| Gray::U8(&seq.frames[i].gray.data),
        args.seq.quiet,
        |_| Ok(()),
    )?;
    let label = if cfg.align.affine { "vo+affine" } else { "vo" };
    let s = write_run(&args.out, label, &seq, &records, &segments)?;
    println!("{TABLE_HEADER}\n{}", s.table_row());
    println!(
        "per-frame tracking at {}x{}: median {:.2} ms, mean {:.2} ms, p90 {:.2} ms; {:.0} visible points, iterations per level {:?}, {} keyframes",
        seq.width,
        seq.height,
        s.timing.median_ms,
        s.timing.mean_ms,
        s.timing.p90_ms,
        s.mean_visible_points,
        s.mean_iterations.iter().map(|v| (v * 10.0).round() / 10.0).collect::<Vec<_>>(),
        s.keyframes
    );
    let recovered: Vec<u32> = records
        .iter()
        .filter(|r| r.status == Status::Tracked && r.stats.frames_lost > 0)
        .map(|r| r.stats.frames_lost)
        .collect();
    println!(
        "{} dips tracked, {} recoveries (frames to recover: {} in all, at most {}), {} restarts",
        records.iter().filter(|r| r.stats.dip).count(),
        recovered.len(),
        recovered.iter().sum::<u32>(),
        recovered.iter().max().unwrap_or(&0),
        records
            .iter()
            .filter(|r| r.new_keyframe && r.status != Status::Tracked)
            .count()
    );
    println!("{}", s.metrics);
    println!("wrote {}", args.out.display());
    Ok(())
}
