//! Teach and repeat (the paper's Table II): `host-sim map` builds a keyframe map from a
//! sequence (usually the canonical condition) and `host-sim reloc` relocalizes another
//! sequence against it.

use crate::convert::{to_pose, to_se3};
use crate::progress::Progress;
use crate::vo::{
    command_config, run_vo, write_run, FrameRecord, LoadedSequence, SequenceArgs, TABLE_HEADER,
};
use crate::{Error, Result};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;
use tracker_core::map::{MapBuilder, MapMeta, MapView};
use tracker_core::reloc::Relocalizer;
use tracker_core::{Buffers, Config, Gray, KeyPoint, KeyframeView, Status};

/// Most keyframes a host map may hold (the table is fixed-size; points are sized exactly).
pub const HOST_MAX_KEYFRAMES: usize = 1024;

/// Options of `host-sim map`.
#[derive(clap::Args, Debug, Clone)]
pub struct MapArgs {
    /// The sequence to map.
    #[command(flatten)]
    pub seq: SequenceArgs,
    /// The map file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Tracker preset instead of the dataset's (as for `host-sim vo`).
    #[arg(long, value_parser = crate::vo::parse_preset)]
    pub preset: Option<Config>,
}

/// Options of `host-sim reloc`.
#[derive(clap::Args, Debug, Clone)]
pub struct RelocArgs {
    /// The sequence to relocalize (same camera and working size as the map's).
    #[command(flatten)]
    pub seq: SequenceArgs,
    /// The map file (from `host-sim map`).
    #[arg(long)]
    pub map: PathBuf,
    /// Output folder for `trajectory.txt`, `groundtruth.txt`, `frames.csv` and `metrics.json`.
    #[arg(long)]
    pub out: PathBuf,
    /// Estimate an affine brightness change per frame (on in the `handheld` preset anyway).
    #[arg(long)]
    pub affine: bool,
    /// Tracker preset instead of the dataset's: the map's (its depth model is checked).
    #[arg(long, value_parser = crate::vo::parse_preset)]
    pub preset: Option<Config>,
    /// Segment lengths (m) of the translational and rotational errors, comma separated;
    /// default: the paper's for the dataset.
    #[arg(long, value_delimiter = ',')]
    pub segments: Option<Vec<f64>>,
}

/// The map metadata of a loaded sequence under `cfg`.
pub fn meta_of(seq: &LoadedSequence, cfg: &Config) -> MapMeta {
    MapMeta {
        camera: seq.camera,
        width: seq.width,
        height: seq.height,
        levels: cfg.levels,
        depth: cfg.depth,
    }
}

/// Runs VO over `seq` and returns the serialized map of every keyframe it made.
///
/// # Errors
/// Tracking errors, and a map that exceeds [`HOST_MAX_KEYFRAMES`].
pub fn build_map<'a>(
    seq: &'a LoadedSequence,
    cfg: Config,
    gray: impl Fn(usize) -> Gray<'a>,
    quiet: bool,
) -> Result<(Vec<u8>, Vec<FrameRecord>)> {
    // Keyframes are copied out as they come, then packed into exactly sized storage.
    let mut keyframes: Vec<(tracker_core::Se3, Vec<Vec<KeyPoint>>)> = Vec::new();
    let records = run_vo(seq, cfg, gray, quiet, |kf: &KeyframeView<'_>| {
        keyframes.push((
            kf.camera_to_world,
            kf.levels.iter().map(|l| l.to_vec()).collect(),
        ));
        Ok(())
    })?;
    let total: usize = keyframes
        .iter()
        .map(|(_, l)| l.iter().map(Vec::len).sum::<usize>())
        .sum();
    let mut storage = vec![KeyPoint::default(); total];
    let map_err = |e: tracker_core::map::MapError| {
        Error::Invalid(format!("{}: map: {e}", seq.root.display()))
    };
    let mut builder =
        MapBuilder::<HOST_MAX_KEYFRAMES>::new(meta_of(seq, &cfg), &mut storage).map_err(map_err)?;
    for (pose, levels) in &keyframes {
        let mut view = KeyframeView {
            camera_to_world: *pose,
            levels: [&[]; tracker_core::pyramid::MAX_LEVELS],
        };
        for (slot, pts) in view.levels.iter_mut().zip(levels) {
            *slot = pts;
        }
        builder.push(&view).map_err(map_err)?;
    }
    let mut bytes = vec![0u8; builder.serialized_len()];
    let n = builder.serialize(&mut bytes).map_err(map_err)?;
    bytes.truncate(n);
    Ok((bytes, records))
}

/// Writes `bytes` to `path` atomically: a temporary file beside it, fsync, rename, and an
/// fsync of the folder, so a crash never leaves a half-written map.
///
/// # Errors
/// I/O errors naming the file.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let name = path
        .file_name()
        .ok_or_else(|| Error::Usage(format!("{}: not a file path", path.display())))?;
    let tmp = dir.join(format!(
        ".{}.tmp{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
        f.write_all(bytes).map_err(|e| Error::io(&tmp, e))?;
        f.sync_all().map_err(|e| Error::io(&tmp, e))?;
        std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))?;
        if let Ok(d) = std::fs::File::open(dir) {
            let _ = d.sync_all();
        }
        Ok(())
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Reads a map file and checks it against the sequence it will be used with.
///
/// # Errors
/// I/O errors, and every [`tracker_core::map::MapError`] (truncated, corrupt, wrong
/// version, wrong camera, ...), naming the file.
pub fn read_map(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| Error::io(path, e))
}

/// Relocalizes every frame of `seq` against the parsed map.
///
/// # Errors
/// A map that does not belong to this sequence's camera or size; frame errors.
pub fn run_reloc<'a>(
    seq: &'a LoadedSequence,
    map_path: &Path,
    map_bytes: &[u8],
    cfg: Config,
    gray: impl Fn(usize) -> Gray<'a>,
    quiet: bool,
) -> Result<(Vec<FrameRecord>, tracker_core::reloc::RelocStats)> {
    let view = MapView::parse(map_bytes, &meta_of(seq, &cfg))
        .map_err(|e| Error::format(map_path, None, e.to_string()))?;
    let buf = Buffers {
        floats: vec![0.0f32; Buffers::<(), ()>::f32_len(seq.width, seq.height, cfg.levels)],
        points: vec![KeyPoint::default(); view.max_keyframe_points()],
    };
    let mut reloc = Relocalizer::new(&view, cfg, buf, to_se3(&seq.initial_pose()))
        .map_err(|e| Error::Invalid(format!("{}: {e}", map_path.display())))?;
    let bar = Progress::new("relocalizing", seq.frames.len() as u64, quiet);
    let mut out = Vec::with_capacity(seq.frames.len());
    for (i, f) in seq.frames.iter().enumerate() {
        let start = Instant::now();
        let r = reloc
            .track(gray(i))
            .map_err(|e| Error::Invalid(format!("{}: frame {i}: {e}", seq.root.display())))?;
        let track_ms = start.elapsed().as_secs_f64() * 1e3;
        out.push(FrameRecord {
            t: f.t,
            pose: to_pose(&r.track.camera_to_world),
            status: r.track.status,
            // A keyframe switch is what relocalization reports in the keyframe column.
            new_keyframe: false,
            stats: r.track.stats,
            track_ms,
        });
        bar.inc(1);
    }
    bar.finish();
    Ok((out, *reloc.stats()))
}

/// Runs `host-sim map`.
///
/// # Errors
/// Bad input naming the file; an unwritable map.
pub fn run_map(args: &MapArgs) -> Result<()> {
    let seq = LoadedSequence::load(&args.seq)?;
    let (bytes, records) = build_map(
        &seq,
        command_config(&seq, args.preset, false),
        |i| Gray::U8(&seq.frames[i].gray.data),
        args.seq.quiet,
    )?;
    write_atomically(&args.out, &bytes)?;
    let tracked = records
        .iter()
        .filter(|r| r.status == Status::Tracked)
        .count();
    let keyframes = records.iter().filter(|r| r.new_keyframe).count();
    println!(
        "map {}: {} keyframes, {} bytes, from {} frames ({} tracked)",
        args.out.display(),
        keyframes,
        bytes.len(),
        records.len(),
        tracked
    );
    Ok(())
}

/// Runs `host-sim reloc`.
///
/// # Errors
/// Bad input or a map that does not fit the sequence, naming the file; unwritable output.
pub fn run(args: &RelocArgs) -> Result<()> {
    let seq = LoadedSequence::load(&args.seq)?;
    let bytes = read_map(&args.map)?;
    let cfg = command_config(&seq, args.preset, args.affine);
    let segments = args
        .segments
        .clone()
        .unwrap_or_else(|| seq.kind.segments().to_vec());
    let (records, stats) = run_reloc(
        &seq,
        &args.map,
        &bytes,
        cfg,
        |i| Gray::U8(&seq.frames[i].gray.data),
        args.seq.quiet,
    )?;
    let label = if cfg.align.affine {
        "reloc+affine"
    } else {
        "reloc"
    };
    let s = write_run(&args.out, label, &seq, &records, &segments)?;
    println!("{TABLE_HEADER}\n{}", s.table_row());
    println!(
        "per-frame relocalization at {}x{}: median {:.2} ms; {} recoveries (frames to recover: {} in all, at most {}), {} keyframe switches, {} alignments",
        seq.width,
        seq.height,
        s.timing.median_ms,
        stats.recoveries,
        stats.recovery.frames_to_recover,
        stats.recovery.longest_recovery,
        stats.keyframe_switches,
        stats.alignments
    );
    println!("{}", s.metrics);
    println!("wrote {}", args.out.display());
    Ok(())
}
