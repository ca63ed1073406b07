//! `host-sim demo`: the paper's claim on data the project makes itself. Renders scenes the
//! shipped CAT never saw ([`shipped::DEMO_SCENES`] by default) under every illumination
//! condition, runs visual odometry and relocalization (against a map made in the canonical
//! condition) without the CAT, with affine brightness compensation, with the float CAT and
//! with the int8 CAT (the board's pipeline: the firmware's engine and tracker preset) and
//! with the int8 CAT plus the affine estimation on its output, each
//! at its own working size (256x192 without a CAT, the model's input size with one;
//! `--size` sets one for all), and writes the paper's Tables I and II for each scene with
//! their mean and worst, plots and a `report.md` whose verdicts use the worst scene. Each
//! step's duration is printed and listed in the report.
//!
//! With `--dataset-root ROOT --kind ethl|vkitti|kitti` the same runs, tables, plots and
//! report cover every sequence and condition of a dataset root instead (found and checked
//! as `host-sim tables` does, see [`crate::commands::tables`]); the tables then have a
//! sequence column and the plots are named `SEQ_...`.

use super::tables::{print_tables, Columns, RootOptions};
use super::TrackerArgs;
use crate::convert::parse_size;
use crate::data::synth::{ensure_rendered, DEMO_CONDITIONS};
use crate::data::{DatasetKind, DatasetSpec, SequencePlan};
use crate::eval::dataset::{evaluate_plans, Evaluation};
use crate::pipeline::cat::shipped;
use crate::report::demo::{write_report, ReportContext};
use crate::runs::output::ForceArg;
use crate::{Error, Result};
use std::path::PathBuf;
use std::time::Instant;

/// Options of `host-sim demo`.
#[derive(clap::Args, Debug, Clone)]
pub struct DemoArgs {
    /// Folder where the rendered scenes are cached between runs (`DATA/seed_S/scene_KK`).
    #[arg(long, default_value = "data/demo")]
    pub data: PathBuf,
    /// Report folder.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// CAT model: a folder with `model.catf` and `model.cat8` (the shipped micro CAT by
    /// default), or one `.catf` or `.cat8` file.
    #[arg(long, default_value = shipped::DIR)]
    pub cat: PathBuf,
    /// Scene indices to render and evaluate, comma separated.
    #[arg(long, value_delimiter = ',', default_values_t = shipped::DEMO_SCENES, help = scenes_help())]
    pub scenes: Vec<usize>,
    /// Seed of the synthetic dataset.
    #[arg(long, default_value_t = shipped::SEED)]
    pub seed: u64,
    /// Frames of each sequence.
    #[arg(long, default_value_t = 300)]
    pub frames: usize,
    /// Rendered size.
    #[arg(long, default_value = "320x240", value_parser = parse_size)]
    pub render_size: (usize, usize),
    /// Working size WxH of every column (default: each column its own: 256x192 without CAT
    /// and affine, the model's input size for a CAT).
    #[arg(long, value_parser = parse_size)]
    pub size: Option<(usize, usize)>,
    /// `--no-refine`, `--depth`.
    #[command(flatten)]
    pub tracker: TrackerArgs,
    /// Evaluate the sequences of this dataset root instead of the rendered scenes.
    #[arg(long, requires = "kind")]
    pub dataset_root: Option<PathBuf>,
    /// Layout of --dataset-root.
    #[arg(long, value_enum, requires = "dataset_root")]
    pub kind: Option<DatasetKind>,
    /// With --dataset-root: which sequences and conditions, and how.
    #[command(flatten)]
    pub root: RootOptions,
    /// Writing into a folder of others' files (the report folder and the render cache).
    #[command(flatten)]
    pub force: ForceArg,
    /// No progress bars or progress lines.
    #[arg(long)]
    pub quiet: bool,
}

fn scenes_help() -> String {
    format!(
        "Scene indices to render, comma separated ({}; the default scenes are all held out)",
        shipped::scenes_help()
    )
}

/// The durations of the demo's steps, printed as they end and listed in the report.
#[derive(Clone, Debug, Default)]
pub struct Steps(pub Vec<(String, f64)>);

impl Steps {
    /// Adds `seconds` to step `name` (a new step unless it is the last one).
    fn add(&mut self, name: &str, seconds: f64) {
        match self.0.last_mut() {
            Some((n, s)) if n == name => *s += seconds,
            _ => self.0.push((name.to_string(), seconds)),
        }
    }

    /// `name 1.2 s, ...`.
    pub fn line(&self) -> String {
        self.0
            .iter()
            .map(|(n, s)| format!("{n} {s:.1} s"))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// The plans of the demo: the rendered scenes (rendered unless cached), or every sequence
/// of `--dataset-root`; whether the tables get a sequence column (several sequences); and
/// notes on scenes that are not held out.
fn plans(args: &DemoArgs, steps: &mut Steps) -> Result<(Vec<SequencePlan>, bool, Vec<String>)> {
    match (&args.dataset_root, args.kind) {
        (None, None) => {
            if args.scenes.is_empty() {
                return Err(Error::Usage("--scenes: at least one scene".into()));
            }
            let mut plans = Vec::new();
            let mut notes = Vec::new();
            let data = args.data.join(format!("seed_{}", args.seed));
            for (k, &scene) in args.scenes.iter().enumerate() {
                let name = format!("scene_{scene:02}");
                if !args.quiet {
                    println!(
                        "[{}/{}] {name} of seed {}: rendering unless cached in {}",
                        k + 1,
                        args.scenes.len(),
                        args.seed,
                        data.display()
                    );
                }
                let start = Instant::now();
                let scene_dir = ensure_rendered(
                    &data,
                    scene,
                    args.seed,
                    args.frames,
                    args.render_size,
                    args.force.force,
                    args.quiet,
                )?;
                steps.add(&format!("render {name}"), start.elapsed().as_secs_f64());
                if !shipped::held_out(args.seed, scene) {
                    let n = format!(
                        "{name} of seed {} is in the shipped model's training, validation or \
                         calibration data ({}): not held out for it",
                        args.seed,
                        shipped::DIR
                    );
                    eprintln!("note: {n}");
                    notes.push(n);
                }
                let conditions = DEMO_CONDITIONS
                    .iter()
                    .map(|c| (c.to_string(), DatasetSpec::Tum(scene_dir.join(c))))
                    .collect();
                plans.push(SequencePlan::new(
                    &name,
                    conditions,
                    DEMO_CONDITIONS[0],
                    None,
                ));
            }
            let labelled = plans.len() > 1;
            Ok((plans, labelled, notes))
        }
        (Some(root), Some(kind)) => Ok((args.root.discover(root, kind)?, true, Vec::new())),
        _ => Err(Error::Usage("--dataset-root and --kind go together".into())),
    }
}

/// The report's first paragraph and segment lengths.
fn context(args: &DemoArgs, eval: &Evaluation, steps: &Steps, board: bool) -> ReportContext {
    let source = match (&args.dataset_root, args.kind) {
        (Some(root), Some(kind)) => format!(
            "Every sequence and condition found under `{}` ({}), with the model in `{}`. \
             Total time {:.0} s.",
            root.display(),
            kind.name(),
            args.cat.display(),
            eval.seconds
        ),
        _ => format!(
            "Scene(s) {} of seed {} ({} frames each, rendered at {}x{}), rendered by \
             `host-sim synth`; the shipped model in `{}` never saw scene(s) {} (training, \
             model selection and calibration). Total time {:.0} s.",
            args.scenes
                .iter()
                .map(usize::to_string)
                .collect::<Vec<_>>()
                .join(", "),
            args.seed,
            args.frames,
            args.render_size.0,
            args.render_size.1,
            shipped::DIR,
            args.scenes
                .iter()
                .filter(|&&s| shipped::held_out(args.seed, s))
                .map(usize::to_string)
                .collect::<Vec<_>>()
                .join(", "),
            eval.seconds
        ),
    };
    let segments = match (&args.root.segments.segments, args.kind) {
        (Some(s), _) => s.clone(),
        (None, Some(kind)) => kind.segments().to_vec(),
        (None, None) => DatasetKind::Tum.segments().to_vec(),
    };
    ReportContext {
        source,
        segments,
        steps: steps.line(),
        board,
    }
}

/// Runs the whole demo; prints each run's line and each step's duration as it goes (unless
/// `--quiet`).
///
/// # Errors
/// Rendering, loading, model or output errors, naming the file; `--dataset-root` without
/// `--kind` or the other way round; no scene; a `--size` a CAT does not take.
pub fn run_demo(args: &DemoArgs) -> Result<Evaluation> {
    let start = Instant::now();
    let mut steps = Steps::default();
    let data = args.dataset_root.as_deref().unwrap_or(&args.data);
    let output = Columns::output("demo", args.force, data, Some(&args.cat));
    output.check_dir(&args.out)?;
    let columns = Columns::new(
        Some(&args.cat),
        true,
        args.size,
        !args.tracker.no_refine,
        args.tracker.depth,
    )?;
    let (plans, labelled, held_out_notes) = plans(args, &mut steps)?;
    output.claim_dir(&args.out)?;
    let opts = columns.options(&args.root.segments, &args.out, false);
    let quiet = args.quiet;
    let mut notes = columns.notes.clone();
    notes.extend(held_out_notes);
    let total = plans.len() * DEMO_CONDITIONS.len() * columns.variants.len();
    let mut done = 0;
    let mut last = Instant::now();
    let eval = evaluate_plans(
        &plans,
        &opts,
        labelled,
        notes,
        start,
        |seq, cond, v, cell| {
            let dt = last.elapsed().as_secs_f64();
            last = Instant::now();
            steps.add(&format!("track {seq}"), dt);
            done += 1;
            if quiet {
                return;
            }
            let vo = &cell.vo.metrics;
            println!(
                "[{done}/{total}, {:4.0} s] {seq} {cond:>12} {:>11}: VO {:6.2} % before 1st loss, {:6.2} % whole run | reloc {}",
                start.elapsed().as_secs_f64(),
                v.name(),
                vo.paper.tracked_before_loss_percent,
                vo.tracked_percent,
                cell.reloc.as_ref().map_or("n/a".into(), |r| format!(
                    "{:6.2} % before 1st loss, {:6.2} % whole run",
                    r.metrics.paper.tracked_before_loss_percent, r.metrics.tracked_percent
                ))
            );
        },
    )?;
    let report = Instant::now();
    write_report(
        &args.out,
        &eval,
        &context(args, &eval, &steps, columns.int8_at_model_size()),
    )?;
    steps.add("report", report.elapsed().as_secs_f64());
    if !quiet {
        println!("step durations: {}", steps.line());
    }
    Ok(eval)
}

/// Runs `host-sim demo` and prints the tables.
///
/// # Errors
/// As [`run_demo`].
pub fn run(args: &DemoArgs) -> Result<()> {
    print_tables(&run_demo(args)?, "report", &args.out.join("report.md"));
    Ok(())
}
