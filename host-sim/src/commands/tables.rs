//! `host-sim tables`: the paper's Table I (visual odometry) and Table II (relocalization
//! against a map made in the canonical condition) for every sequence and condition under a
//! dataset root, without and with the CAT.
//!
//! ```text
//! host-sim tables --dataset-root data/ethl --kind ethl --cat models/micro --out out/ethl
//! ```
//!
//! # What is evaluated
//! | `--kind` | sequences (see the reader) | conditions | map made in (`--canonical`) |
//! |---|---|---|---|
//! | `ethl` | `ROOT/SEQ/COND` or `ROOT/SEQ_COND` ([`crate::data::ethl`]) | the five ETHL ones found | `static` |
//! | `vkitti` | 1.3.1 or 2.0 ([`crate::data::vkitti`]) | every condition folder | `overcast` (the paper's) |
//! | `kitti` | `ROOT/sequences/XX` ([`crate::data::kitti`]) | `clone` (as recorded), `light`, `dark` | `clone` |
//!
//! Columns: without CAT; with `--affine` the per-frame affine brightness baseline; with
//! `--cat` the float CAT (`model.catf`) and the int8 CAT (`model.cat8`, the firmware's
//! engine and, on ETHL, the firmware's tracker preset), whichever the model folder has (or
//! the one file named); with both, also the int8 CAT with the affine estimation on its
//! output. Each column runs at its own working size: without CAT and affine
//! at the paper's 256x192, each CAT at its model's input size (the tables' notes say
//! which); `--size` sets one size for every column (which a CAT must take). Segment
//! lengths are the dataset's (`--segments` overrides them).
//!
//! Conditions are opened and checked against each other first, and what fails is skipped
//! and noted ([`crate::data::plan`]); only when nothing at all can be evaluated is it an
//! error. The runs are made by [`crate::eval::dataset`] and the tables formatted by
//! [`crate::report::tables`].
//!
//! # Output
//! `OUT/table1_vo.md`, `OUT/table1_vo.csv`, `OUT/table2_reloc.md`, `OUT/table2_reloc.csv`,
//! and per run `OUT/runs/SEQ/VARIANT/COND/{vo,reloc}/` (see [`crate::runs`]).

use super::track::{working_size, SegmentArgs};
use super::TrackerArgs;
use crate::convert::parse_size;
use crate::data::{discover, DatasetKind, Selection, SequencePlan};
use crate::eval::dataset::{evaluate_plans, Evaluation, RunOptions};
use crate::pipeline::{load_cats, Cat, Precision, Variant};
use crate::report::tables::{format_tables, write_tables};
use crate::runs::output::{ForceArg, Output};
use crate::Result;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Options of `host-sim tables`.
#[derive(clap::Args, Debug, Clone)]
pub struct TablesArgs {
    /// Dataset root: an ETHL folder of sequences, a Virtual KITTI root (1.3.1 or 2.0), or a
    /// KITTI odometry root (holding `sequences/` and `poses/`).
    #[arg(long)]
    pub dataset_root: PathBuf,
    /// Layout of the root.
    #[arg(long, value_enum)]
    pub kind: DatasetKind,
    /// CAT model: a folder with `model.catf` and/or `model.cat8` (for example models/micro),
    /// or one `.catf` or `.cat8` file.
    #[arg(long)]
    pub cat: Option<PathBuf>,
    /// Also the classical baseline, per-frame affine brightness estimation (and, with
    /// `--cat`, the int8 CAT with it).
    #[arg(long)]
    pub affine: bool,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// `--no-refine`, `--depth`.
    #[command(flatten)]
    pub tracker: TrackerArgs,
    /// Working size WxH of every column (default: each column its own: 256x192 without CAT
    /// and affine, the model's input size for a CAT).
    #[arg(long, value_parser = parse_size)]
    pub size: Option<(usize, usize)>,
    /// Which sequences and conditions, and how they are evaluated.
    #[command(flatten)]
    pub root: RootOptions,
    /// Writing into a folder of others' files.
    #[command(flatten)]
    pub force: ForceArg,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}

/// How the sequences under a dataset root are evaluated (`tables` and `demo --dataset-root`).
#[derive(clap::Args, Debug, Clone, Default)]
pub struct RootOptions {
    /// Condition the relocalization map is made in (default: the paper's canonical one:
    /// ETHL static, Virtual KITTI overcast, KITTI clone).
    #[arg(long)]
    pub canonical: Option<String>,
    /// Only these conditions, comma separated (the canonical one is always kept).
    #[arg(long, value_delimiter = ',')]
    pub conditions: Option<Vec<String>>,
    /// Use only the first N frames of each sequence.
    #[arg(long)]
    pub max_frames: Option<usize>,
    /// Segment lengths of the errors.
    #[command(flatten)]
    pub segments: SegmentArgs,
}

impl RootOptions {
    /// The sequences and conditions these options select.
    pub fn selection(&self) -> Selection {
        Selection {
            canonical: self.canonical.clone(),
            conditions: self.conditions.clone(),
            max_frames: self.max_frames,
        }
    }

    /// Every sequence of `kind` under `root` these options select, planned; the plans'
    /// notes are printed.
    ///
    /// # Errors
    /// As [`discover`].
    pub fn discover(&self, root: &Path, kind: DatasetKind) -> Result<Vec<SequencePlan>> {
        let plans = discover(root, kind, &self.selection())?;
        for n in plans.iter().flat_map(|p| &p.notes) {
            eprintln!("note: {n}");
        }
        Ok(plans)
    }
}

/// Everything an evaluation over plans needs besides the plans: models, columns and their
/// working sizes.
pub struct Columns {
    /// The CAT models.
    pub cats: Vec<Cat>,
    /// The variants (columns).
    pub variants: Vec<Variant>,
    /// The working size of each variant.
    pub sizes: Vec<(usize, usize)>,
    /// Models that were left out, and the working sizes.
    pub notes: Vec<String>,
    /// A CAT's poses refined on the frames' own images ([`RunOptions::refine`]).
    pub refine: bool,
    /// The depth residual in every column ([`RunOptions::depth`]).
    pub depth: bool,
}

impl Columns {
    /// Without CAT, the affine baseline when `affine`, and the models of `cat`; each at its
    /// working size ([`working_size`]: `size` for all when given, else the paper's 256x192
    /// without a CAT and the model's input size with one).
    ///
    /// The CAT columns' odometry and relocalization refine their poses on the frames' own
    /// images unless `refine` is false (`--no-refine`); every column aligns on the frames'
    /// depth too when `depth` (`--depth`).
    ///
    /// # Errors
    /// As [`load_cats`]; a `size` a CAT does not take.
    pub fn new(
        cat: Option<&Path>,
        affine: bool,
        size: Option<(usize, usize)>,
        refine: bool,
        depth: bool,
    ) -> Result<Columns> {
        let (cats, mut notes) = match cat {
            Some(m) => load_cats(m)?,
            None => (Vec::new(), Vec::new()),
        };
        for n in &notes {
            eprintln!("note: {n}");
        }
        let variants = Variant::columns(affine, &cats);
        let sizes = variants
            .iter()
            .map(|v| {
                working_size(
                    size,
                    cats.iter().find(|c| Some(c.precision()) == v.precision()),
                )
            })
            .collect::<Result<Vec<_>>>()?;
        let each: Vec<String> = variants
            .iter()
            .zip(&sizes)
            .map(|(v, s)| format!("{} at {}x{}", v.name(), s.0, s.1))
            .collect();
        notes.push(format!(
            "working sizes: {}{}",
            each.join(", "),
            match size {
                Some(_) => " (`--size`)",
                None => " (the paper's 256x192 without a CAT, the model's input size with one)",
            }
        ));
        if !cats.is_empty() {
            notes.push(if refine {
                "the CAT columns' odometry and mapping refine each tracked pose on the frame's own image (`tracker_core::Config::refine`; `--no-refine`: the CAT's own poses), and relocalization refines on the frames' points the map keeps".into()
            } else {
                "the CAT columns' own poses (`--no-refine`: no refinement on the frames' images)".into()
            });
        }
        if depth {
            notes.push("every column aligns its finest level on the frames' depth too (`--depth`, `tracker_core::Config::depth_residual`), and a frame whose depth agrees is tracked at a photometric inlier ratio down to 0.25 (depth-confirmed, `tracker_core::vo`): not the paper's photometric tracker".into());
        }
        Ok(Columns {
            cats,
            variants,
            sizes,
            notes,
            refine,
            depth,
        })
    }

    /// Whether the int8 CAT's column runs at the model's input size, as the board does
    /// (not at a whole multiple of it, [`crate::pipeline::guided`]); true without one.
    pub fn int8_at_model_size(&self) -> bool {
        let int8 = Some(Precision::Int8);
        let model = self.cats.iter().find(|c| Some(c.precision()) == int8);
        self.variants
            .iter()
            .zip(&self.sizes)
            .filter(|(v, _)| v.precision() == int8)
            .all(|(_, s)| model.is_none_or(|c| c.size() == *s))
    }

    /// The outputs of `command` reading `data` and the model of these columns' `cat`.
    pub fn output(command: &str, force: ForceArg, data: &Path, cat: Option<&Path>) -> Output {
        let out = Output::new(command, force.force).reading(data);
        match cat {
            Some(c) => out.reading(c),
            None => out,
        }
    }

    /// How [`evaluate_plans`] runs these columns into `out/runs`.
    pub fn options<'a>(
        &'a self,
        segments: &'a SegmentArgs,
        out: &Path,
        bars: bool,
    ) -> RunOptions<'a> {
        RunOptions {
            variants: &self.variants,
            cats: &self.cats,
            sizes: &self.sizes,
            segments: segments.segments.as_deref(),
            runs: out.join("runs"),
            bars,
            refine: self.refine,
            depth: self.depth,
        }
    }
}

/// Runs `host-sim tables` and writes the tables; returns what they show.
///
/// # Errors
/// Bad options; a root without sequences of the kind; a model that cannot be loaded; no
/// condition that could be evaluated; tracking and output errors. Each names the file.
pub fn run_tables(args: &TablesArgs) -> Result<Evaluation> {
    let start = Instant::now();
    let output = Columns::output(
        "tables",
        args.force,
        &args.dataset_root,
        args.cat.as_deref(),
    );
    output.check_dir(&args.out)?;
    let columns = Columns::new(
        args.cat.as_deref(),
        args.affine,
        args.size,
        !args.tracker.no_refine,
        args.tracker.depth,
    )?;
    let plans = args.root.discover(&args.dataset_root, args.kind)?;
    output.claim_dir(&args.out)?;
    let opts = columns.options(&args.root.segments, &args.out, !args.quiet);
    let eval = evaluate_plans(
        &plans,
        &opts,
        true,
        columns.notes.clone(),
        start,
        |_, _, _, _| {},
    )?;
    write_tables(&args.out, &format_tables(&eval))?;
    Ok(eval)
}

/// Prints the tables of `eval` and where `what` (the tables or the report) was written.
pub fn print_tables(eval: &Evaluation, what: &str, written: &Path) {
    let t = format_tables(eval);
    println!("\n{}\n{}", t.vo_md, t.reloc_md);
    println!(
        "{what}: {} ({:.0} s in all)",
        written.display(),
        eval.seconds
    );
}

/// Runs `host-sim tables` and prints the tables.
///
/// # Errors
/// As [`run_tables`].
pub fn run(args: &TablesArgs) -> Result<()> {
    print_tables(&run_tables(args)?, "tables", &args.out);
    Ok(())
}
