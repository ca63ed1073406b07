//! Every variant over every planned condition of a dataset: what the paper's Tables I and
//! II show ([`Evaluation`]), for `host-sim tables` and the demo.
//!
//! Per sequence ([`run_sequence`]): a map per variant, made in the canonical condition
//! from that variant's images (the mapping run is also that variant's VO run of the
//! canonical condition: the same tracker on the same input); then per condition and variant visual odometry and
//! relocalization against that variant's map, each run written under
//! `RUNS/VARIANT/COND/{vo,reloc}/` ([`crate::runs`]) and reported ([`RunReport`]).
//!
//! Each variant runs at its own working size ([`RunOptions::sizes`]): a condition is
//! loaded once per distinct size, and a variant's map is made at its size. The maps of the
//! variants, and the runs of one condition, run in parallel (results in column order, the
//! same as one by one), so the per-frame times in their `metrics.json` include the other
//! runs' load: time single runs with `host-sim vo` or `reloc`.

use super::run::{report_run, RunReport};
use crate::data::image::GrayImage;
use crate::data::plan::{ConditionPlan, SequencePlan};
use crate::data::reader::load_for_evaluation;
use crate::data::LoadedSequence;
use crate::pipeline::{Cat, MapFile, Pipeline, Track, TrackerInput, Variant};
use crate::progress::Progress;
use crate::{Error, Result};
use rayon::prelude::*;
use std::path::PathBuf;
use std::time::Instant;

/// Which of the paper's two tables.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Task {
    /// Table I: visual odometry.
    Vo,
    /// Table II: relocalization against the canonical map.
    Reloc,
}

impl Task {
    /// Both, in table order.
    pub const ALL: [Task; 2] = [Task::Vo, Task::Reloc];

    /// Folder and file-name part of its runs (`vo`, `reloc`).
    pub fn name(self) -> &'static str {
        match self {
            Task::Vo => "vo",
            Task::Reloc => "reloc",
        }
    }
}

/// Results of one variant on one condition.
#[derive(Clone, Debug)]
pub struct Cell {
    /// Visual odometry.
    pub vo: RunReport,
    /// Relocalization against the canonical map (`None` when the sequence has no map).
    pub reloc: Option<RunReport>,
}

impl Cell {
    /// The report of `task`, when that run was made.
    pub fn get(&self, task: Task) -> Option<&RunReport> {
        match task {
            Task::Vo => Some(&self.vo),
            Task::Reloc => self.reloc.as_ref(),
        }
    }
}

/// The results of every variant on the conditions of one sequence.
#[derive(Clone, Debug)]
pub struct SequenceResult {
    /// Sequence name.
    pub name: String,
    /// The condition the map was made in, when there was one.
    pub canonical: Option<String>,
    /// Conditions evaluated (rows), canonical first.
    pub conditions: Vec<String>,
    /// `cells[condition][variant]`.
    pub cells: Vec<Vec<Cell>>,
    /// Per condition: the middle frame's input, each CAT's output and (with a map) the
    /// canonical condition's same frame.
    pub panel: Vec<(String, Vec<GrayImage>)>,
    /// What was skipped and why (the plan's notes and the runs').
    pub notes: Vec<String>,
}

/// The results of a whole evaluation: what the tables show.
#[derive(Clone, Debug)]
pub struct Evaluation {
    /// Variants evaluated (columns).
    pub variants: Vec<Variant>,
    /// Sequences evaluated.
    pub sequences: Vec<SequenceResult>,
    /// Notes that concern no single sequence (models left out, ...).
    pub notes: Vec<String>,
    /// Whether the tables have a sequence column (the demo's rendered scene has none).
    pub labelled: bool,
    /// Seconds of the whole run.
    pub seconds: f64,
}

impl Evaluation {
    /// The notes under the tables: per sequence what was evaluated (with a sequence
    /// column), then every skip.
    pub fn notes(&self) -> Vec<String> {
        let mut out = self.notes.clone();
        for s in &self.sequences {
            if self.labelled {
                let frames = s.cells.first().and_then(|r| r.first()).map(|c| {
                    let m = &c.vo.metrics;
                    format!("{} frames, {:.2} m", m.frames_total, m.path_length_m)
                });
                out.push(format!(
                    "`{}`: {}; {}",
                    s.name,
                    frames.unwrap_or_else(|| "nothing evaluated".into()),
                    s.canonical
                        .as_ref()
                        .map_or("no map".to_string(), |c| format!("map made in `{c}`"))
                ));
            }
            out.extend(s.notes.iter().cloned());
        }
        out
    }
}

/// How [`run_sequence`] runs.
pub struct RunOptions<'a> {
    /// Columns.
    pub variants: &'a [Variant],
    /// The models of the CAT variants.
    pub cats: &'a [Cat],
    /// Working size of each variant, in the order of `variants`.
    pub sizes: &'a [(usize, usize)],
    /// Segment lengths (m), or the dataset's.
    pub segments: Option<&'a [f64]>,
    /// Folder of the runs (`VARIANT/COND/{vo,reloc}` below it).
    pub runs: PathBuf,
    /// Progress bars for loading and for the runs.
    pub bars: bool,
    /// A CAT's poses refined on the frames' own images where the pipeline does so
    /// ([`Pipeline::refining`]).
    pub refine: bool,
    /// The depth residual in every column ([`Pipeline::with_depth`]).
    pub depth: bool,
}

impl RunOptions<'_> {
    /// The pipeline of `variant` on `seq` with these options.
    fn pipeline(&self, variant: Variant, seq: &LoadedSequence) -> Result<Pipeline<'_>> {
        let p = Pipeline::for_sequence(variant, self.cats, seq)?;
        Ok(p.refining(self.refine).with_depth(self.depth))
    }
}

/// A condition loaded at each working size of the variants.
struct Loaded(Vec<((usize, usize), LoadedSequence)>);

impl Loaded {
    /// Loads condition `c` at each distinct size of `opts.sizes`.
    fn load(c: &ConditionPlan, opts: &RunOptions<'_>) -> Result<Loaded> {
        let mut out: Vec<((usize, usize), LoadedSequence)> = Vec::new();
        for &size in opts.sizes {
            if out.iter().all(|(s, _)| *s != size) {
                let seq = load_for_evaluation(&c.spec, c.keep.as_deref(), size, !opts.bars)?;
                out.push((size, seq));
            }
        }
        Ok(Loaded(out))
    }

    /// The condition at `size` (one of the sizes it was loaded at).
    fn at(&self, size: (usize, usize)) -> &LoadedSequence {
        &self
            .0
            .iter()
            .find(|(s, _)| *s == size)
            .expect("loaded at every variant's size")
            .1
    }
}

/// The size of the panel's images: the first CAT variant's (what the CAT sees), else the
/// first variant's.
fn panel_size(opts: &RunOptions<'_>) -> (usize, usize) {
    opts.variants
        .iter()
        .position(|v| v.in_cat_panel())
        .map_or(opts.sizes[0], |k| opts.sizes[k])
}

/// A variant's run in the canonical condition: its map, and the input and visual
/// odometry that made it (the canonical condition's VO run, not made again).
struct Canonical<'s> {
    map: MapFile,
    input: TrackerInput<'s>,
    track: Track,
}

/// One map per variant of `opts`, made in the canonical condition `canonical` (named
/// `name`) from that variant's images at its size.
///
/// # Errors
/// Tracking and map errors.
fn canonical_maps<'s>(
    canonical: &'s Loaded,
    name: &str,
    opts: &RunOptions<'_>,
) -> Result<Vec<Canonical<'s>>> {
    opts.variants
        .par_iter()
        .zip(opts.sizes)
        .map(|(&v, &size)| {
            let canonical = canonical.at(size);
            let p = opts.pipeline(v, canonical)?;
            let input = p.input(canonical)?;
            let (bytes, track) = p.map(&input, true)?;
            let map = MapFile {
                path: opts.runs.join(v.slug()).join(name).join("map"),
                bytes,
            };
            Ok(Canonical { map, input, track })
        })
        .collect()
}

/// Every variant of `opts` on condition `cond` (loaded as `loaded`): visual odometry, and
/// relocalization against the variant's map of `maps` when there are maps. In the
/// canonical condition (`is_canonical`) the input and VO run of `maps` are used. Returns
/// the row of cells and the panel (the middle frame's input and each CAT's output).
///
/// # Errors
/// Tracking, map and output errors, naming the file.
fn run_condition(
    cond: &str,
    loaded: &Loaded,
    maps: &[Canonical<'_>],
    is_canonical: bool,
    opts: &RunOptions<'_>,
    mut on_cell: impl FnMut(&str, Variant, &Cell),
) -> Result<(Vec<Cell>, Vec<GrayImage>)> {
    let first = loaded.at(panel_size(opts));
    let mid = first.frames.len() / 2;
    let mut row = Vec::new();
    let mut panel = vec![first.frames[mid].gray.clone()];
    // Every variant's two runs are independent: they run in parallel, and are reported
    // in column order.
    let cells: Vec<Result<(Cell, Option<GrayImage>)>> = opts
        .variants
        .par_iter()
        .enumerate()
        .map(|(k, &v)| {
            let seq = loaded.at(opts.sizes[k]);
            let segments = opts.segments.unwrap_or(seq.kind.segments());
            let p = opts.pipeline(v, seq)?;
            let made = maps.get(k).filter(|_| is_canonical);
            let own;
            let input = match made {
                Some(c) => &c.input,
                None => {
                    own = p.input(seq)?;
                    &own
                }
            };
            let dir = opts.runs.join(v.slug()).join(cond);
            let label = |task: Task| format!("{} {} {cond}", task.name(), v.name());
            let (vo, reloc) = rayon::join(
                || {
                    let vo = |track: &Track| {
                        report_run(&dir.join("vo"), &label(Task::Vo), track, seq, segments)
                    };
                    match made {
                        Some(c) => vo(&c.track),
                        None => vo(&p.vo(input, true)?),
                    }
                },
                || {
                    maps.get(k)
                        .map(|c| {
                            let track = p.reloc(input, &c.map, true)?;
                            let dir = dir.join("reloc");
                            report_run(&dir, &label(Task::Reloc), &track, seq, segments)
                        })
                        .transpose()
                },
            );
            let image = v.in_cat_panel().then(|| input.image(mid).clone());
            Ok((
                Cell {
                    vo: vo?,
                    reloc: reloc?,
                },
                image,
            ))
        })
        .collect();
    for (cell, &v) in cells.into_iter().zip(opts.variants) {
        let (cell, image) = cell?;
        panel.extend(image);
        on_cell(cond, v, &cell);
        row.push(cell);
    }
    Ok((row, panel))
}

/// Runs every variant of `opts` on every condition of `plan` (see the module docs).
/// `on_cell(condition, variant, cell)` is called after each. A condition that fails to
/// load is skipped and noted.
///
/// # Errors
/// Tracking, map and output errors, naming the file.
pub fn run_sequence(
    plan: &SequencePlan,
    opts: &RunOptions<'_>,
    mut on_cell: impl FnMut(&str, Variant, &Cell),
) -> Result<SequenceResult> {
    let mut notes = plan.notes.clone();
    let skip = |notes: &mut Vec<String>, c: &ConditionPlan, e: Error| {
        let line = format!("{}/{} skipped: {e}", plan.name, c.name);
        eprintln!("note: {line}");
        notes.push(line);
    };
    let load = |c: &ConditionPlan| Loaded::load(c, opts);
    let steps = plan.conditions.len() * opts.variants.len();
    let bar = Progress::new(format!("{}: tracking", plan.name), steps as u64, !opts.bars);
    let canonical = match plan.canonical {
        Some(k) => match load(&plan.conditions[k]) {
            Ok(s) => Some((k, s)),
            Err(e) => {
                skip(&mut notes, &plan.conditions[k], e);
                notes.push(format!("{}: no map: relocalization skipped", plan.name));
                None
            }
        },
        None => None,
    };
    let maps = match &canonical {
        Some((k, c)) => canonical_maps(c, &plan.conditions[*k].name, opts)?,
        None => Vec::new(),
    };
    let mut result = SequenceResult {
        name: plan.name.clone(),
        canonical: canonical
            .as_ref()
            .map(|(k, _)| plan.conditions[*k].name.clone()),
        conditions: Vec::new(),
        cells: Vec::new(),
        panel: Vec::new(),
        notes: Vec::new(),
    };
    for (ci, cond) in plan.conditions.iter().enumerate() {
        let loaded;
        let seq = match &canonical {
            Some((k, s)) if *k == ci => s,
            _ if plan.canonical == Some(ci) => {
                // The canonical condition failed to load: noted above.
                bar.inc(opts.variants.len() as u64);
                continue;
            }
            _ => match load(cond) {
                Ok(s) => {
                    loaded = s;
                    &loaded
                }
                Err(e) => {
                    skip(&mut notes, cond, e);
                    bar.inc(opts.variants.len() as u64);
                    continue;
                }
            },
        };
        let is_canonical = canonical.as_ref().is_some_and(|(k, _)| *k == ci);
        let (row, mut panel) =
            run_condition(&cond.name, seq, &maps, is_canonical, opts, |c, v, cell| {
                bar.inc(1);
                on_cell(c, v, cell)
            })?;
        if let Some((_, c)) = &canonical {
            let c = c.at(panel_size(opts));
            panel.push(c.frames[c.frames.len() / 2].gray.clone());
        }
        result.panel.push((cond.name.clone(), panel));
        result.conditions.push(cond.name.clone());
        result.cells.push(row);
    }
    bar.finish();
    result.notes = notes;
    Ok(result)
}

/// Runs every planned sequence into one evaluation. `labelled`: the tables get a sequence
/// column and each sequence's runs go to `opts.runs/SEQ` (else straight into `opts.runs`,
/// for a single sequence). `on_cell(sequence, condition, variant, cell)` is called after
/// each run.
///
/// # Errors
/// As [`run_sequence`]; [`Error::Invalid`] listing the notes when no condition of any
/// sequence could be evaluated.
pub fn evaluate_plans(
    plans: &[SequencePlan],
    opts: &RunOptions<'_>,
    labelled: bool,
    notes: Vec<String>,
    start: Instant,
    mut on_cell: impl FnMut(&str, &str, Variant, &Cell),
) -> Result<Evaluation> {
    let mut sequences = Vec::new();
    for plan in plans {
        let o = RunOptions {
            runs: if labelled {
                opts.runs.join(&plan.name)
            } else {
                opts.runs.clone()
            },
            ..*opts
        };
        sequences.push(run_sequence(plan, &o, |c, v, cell| {
            on_cell(&plan.name, c, v, cell)
        })?);
    }
    let eval = Evaluation {
        variants: opts.variants.to_vec(),
        sequences,
        notes,
        labelled,
        seconds: start.elapsed().as_secs_f64(),
    };
    if eval.sequences.iter().all(|s| s.conditions.is_empty()) {
        let notes: Vec<String> = eval.notes().iter().map(|n| format!("  {n}")).collect();
        return Err(Error::Invalid(format!(
            "nothing could be evaluated:\n{}",
            notes.join("\n")
        )));
    }
    Ok(eval)
}
