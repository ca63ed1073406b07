//! `host-sim demo`: the paper's claim on data the project makes itself. Renders a scene
//! the shipped CAT never saw under every illumination condition, runs visual odometry and
//! relocalization (against a map made in the canonical condition) without the CAT, with
//! affine brightness compensation, with the float CAT and with the int8 CAT (the board's
//! pipeline: the firmware's engine and tracker preset), and writes the paper's Tables I and
//! II, plots and a `report.md`.
//!
//! With `--dataset-root ROOT --kind ethl|vkitti|kitti` the same runs, tables, plots and
//! report cover every sequence and condition of a dataset root instead (found and checked
//! as `host-sim tables` does, see [`crate::commands::tables`]); the tables then have a
//! sequence column and the plots are named `SEQ_...`.

use super::tables::{print_tables, Columns, RootOptions};
use crate::convert::parse_size;
use crate::data::synth::{ensure_rendered, DEMO_CONDITIONS};
use crate::data::{DatasetKind, DatasetSpec, SequencePlan};
use crate::eval::dataset::{evaluate_plans, Evaluation};
use crate::pipeline::cat::shipped;
use crate::report::demo::{write_report, ReportContext};
use crate::{Error, Result};
use std::path::PathBuf;
use std::time::Instant;

/// Options of `host-sim demo`.
#[derive(clap::Args, Debug, Clone)]
pub struct DemoArgs {
    /// Folder where the rendered scene is cached between runs.
    #[arg(long, default_value = "data/demo")]
    pub data: PathBuf,
    /// Report folder.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// CAT model: a folder with `model.catf` and `model.cat8` (the shipped micro CAT by
    /// default), or one `.catf` or `.cat8` file.
    #[arg(long, default_value = shipped::DIR)]
    pub cat: PathBuf,
    /// Scene index to render.
    #[arg(long, default_value_t = shipped::HELD_OUT_SCENE, help = scene_help())]
    pub scene: usize,
    /// Seed of the synthetic dataset.
    #[arg(long, default_value_t = shipped::SEED)]
    pub seed: u64,
    /// Frames of the sequence.
    #[arg(long, default_value_t = 300)]
    pub frames: usize,
    /// Rendered size (the working size is the model's input size).
    #[arg(long, default_value = "320x240", value_parser = parse_size)]
    pub render_size: (usize, usize),
    /// Evaluate the sequences of this dataset root instead of the rendered scene.
    #[arg(long, requires = "kind")]
    pub dataset_root: Option<PathBuf>,
    /// Layout of --dataset-root.
    #[arg(long, value_enum, requires = "dataset_root")]
    pub kind: Option<DatasetKind>,
    /// With --dataset-root: which sequences and conditions, and how.
    #[command(flatten)]
    pub root: RootOptions,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}

fn scene_help() -> String {
    format!("Scene index to render ({})", shipped::scenes_help())
}

/// The plans of the demo: the rendered scene (rendered unless cached), or every sequence
/// of `--dataset-root`; and whether the tables get a sequence column.
fn plans(args: &DemoArgs) -> Result<(Vec<SequencePlan>, bool)> {
    match (&args.dataset_root, args.kind) {
        (None, None) => {
            let scene_dir = ensure_rendered(
                &args.data,
                args.scene,
                args.seed,
                args.frames,
                args.render_size,
                args.quiet,
            )?;
            let conditions = DEMO_CONDITIONS
                .iter()
                .map(|c| (c.to_string(), DatasetSpec::Tum(scene_dir.join(c))))
                .collect();
            let name = format!("scene_{:02}", args.scene);
            let plan = SequencePlan::new(&name, conditions, DEMO_CONDITIONS[0], None);
            Ok((vec![plan], false))
        }
        (Some(root), Some(kind)) => Ok((args.root.discover(root, kind)?, true)),
        _ => Err(Error::Usage("--dataset-root and --kind go together".into())),
    }
}

/// The report's first paragraph and segment lengths.
fn context(args: &DemoArgs, eval: &Evaluation, size: (usize, usize)) -> ReportContext {
    let source = match (&args.dataset_root, args.kind) {
        (Some(root), Some(kind)) => format!(
            "Every sequence and condition found under `{}` ({}), with the model in `{}`; \
             tracking at {}x{}. Total time {:.0} s.",
            root.display(),
            kind.name(),
            args.cat.display(),
            size.0,
            size.1,
            eval.seconds
        ),
        _ => format!(
            "Scene {} of seed {} ({} frames), rendered by `host-sim synth` and never seen by the model in `{}`; \
             tracking at the model's working size. Total time {:.0} s.",
            args.scene,
            args.seed,
            args.frames,
            args.cat.display(),
            eval.seconds
        ),
    };
    let segments = match (&args.root.segments.segments, args.kind) {
        (Some(s), _) => s.clone(),
        (None, Some(kind)) => kind.segments().to_vec(),
        (None, None) => DatasetKind::Tum.segments().to_vec(),
    };
    ReportContext { source, segments }
}

/// Runs the whole demo.
///
/// # Errors
/// Rendering, loading, model or output errors, naming the file; `--dataset-root` without
/// `--kind` or the other way round.
pub fn run_demo(args: &DemoArgs) -> Result<Evaluation> {
    let start = Instant::now();
    let columns = Columns::new(Some(&args.cat), true)?;
    let size = columns.cats[0].size();
    let (plans, labelled) = plans(args)?;
    let opts = columns.options(size, &args.root.segments, &args.out, false);
    let quiet = args.quiet;
    let eval = evaluate_plans(
        &plans,
        &opts,
        labelled,
        columns.notes.clone(),
        start,
        |seq, cond, v, cell| {
            if quiet {
                return;
            }
            let prefix = if labelled {
                format!("{seq} ")
            } else {
                String::new()
            };
            let vo = &cell.vo.metrics;
            println!(
                "{prefix}{cond:>12} {:>11}: VO {:6.2} % tracked, {:>6} % dist | reloc {}",
                v.name(),
                vo.tracked_percent,
                vo.trans_err_percent
                    .map_or("n/a".into(), |t| format!("{t:.2}")),
                cell.reloc.as_ref().map_or("n/a".into(), |r| format!(
                    "{:6.2} % tracked",
                    r.metrics.tracked_percent
                ))
            );
        },
    )?;
    write_report(&args.out, &eval, &context(args, &eval, size))?;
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
