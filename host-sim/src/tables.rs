//! `host-sim tables`: the paper's Table I (visual odometry) and Table II (relocalization
//! against a map made in the canonical condition) for every sequence and condition under a
//! dataset root, without and with the CAT. The demo ([`crate::demo`]) runs the same code:
//! the variants ([`Variant`]), a sequence's conditions checked against each other
//! ([`SequencePlan`]), every variant run over them ([`run_sequence`]) and the tables
//! formatted ([`format_tables`]).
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
//! engine), whichever the model folder has (or the one file named). With a CAT the working
//! size is the model's input size, otherwise `--size` (the paper's 256x192 by default).
//! Segment lengths are the dataset's (`--segments` overrides them).
//!
//! # Checks and skips
//! Every condition is opened first. A condition the reader rejects (missing folder, missing
//! images, unreadable calibration, ...) is skipped with the reader's error, which names the
//! file. When the sequence has its canonical condition, every other condition must span the
//! same frames (first and last frame identifier, see [`pair_conditions`]): one that does not
//! ("mismatched frame counts") is skipped; frames missing inside the span of some condition
//! are left out of every condition. A sequence without its canonical condition gets Table I
//! rows only. Each skip is printed and listed in the tables' notes; only when nothing at all
//! can be evaluated is it an error.
//!
//! # Output
//! `OUT/table1_vo.md`, `OUT/table1_vo.csv`, `OUT/table2_reloc.md`, `OUT/table2_reloc.csv`,
//! and per run `OUT/runs/SEQ/VARIANT/COND/{vo,reloc}/` (`trajectory.txt`,
//! `groundtruth.txt`, `frames.csv`, `metrics.json`). CSV columns: `sequence`, `condition`,
//! `metric` (`tracked_percent`, `trans_err_percent`, `rot_err_1e-2_deg_per_m`), then one
//! column per variant (empty for n/a). In the Markdown the best value of each row and
//! metric is bold (most frames tracked, smallest errors; ties are all bold).

use crate::cat::{Cat, Precision};
use crate::convert::parse_size;
use crate::data::image::GrayImage;
use crate::data::spec::{
    load_dataset, pair_conditions, ConditionFrames, DatasetKind, DatasetSpec, LoadOptions,
};
use crate::data::tum::Frame;
use crate::data::{ethl, kitti, vkitti};
use crate::progress::Progress;
use crate::reloc::{build_map, run_reloc};
use crate::vo::{run_vo, write_run, LoadedSequence, RunSummary};
use crate::{Error, Result};
use rayon::prelude::*;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;
use tracker_core::{Config, Gray};

/// The paper's working size (without a CAT, whose input size wins).
pub const PAPER_SIZE: (usize, usize) = (256, 192);

/// Options of `host-sim tables`.
#[derive(clap::Args, Debug, Clone)]
pub struct TablesArgs {
    /// Dataset root: an ETHL folder of sequences, a Virtual KITTI root (1.3.1 or 2.0), or a
    /// KITTI odometry root (holding `sequences/` and `poses/`).
    #[arg(long)]
    pub dataset_root: PathBuf,
    /// Layout of the root: ethl, vkitti or kitti.
    #[arg(long, value_parser = parse_kind)]
    pub kind: DatasetKind,
    /// CAT model: a folder with `model.catf` and/or `model.cat8` (for example models/micro),
    /// or one `.catf` or `.cat8` file.
    #[arg(long)]
    pub cat: Option<PathBuf>,
    /// Also the classical baseline: per-frame affine brightness estimation.
    #[arg(long)]
    pub affine: bool,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Working size WxH (default: the model's input size with --cat, else 256x192).
    #[arg(long, value_parser = parse_size)]
    pub size: Option<(usize, usize)>,
    /// Which sequences and conditions, and how they are evaluated.
    #[command(flatten)]
    pub root: RootOptions,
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
    /// Segment lengths (m) of the errors, comma separated (default: the dataset's: ETHL
    /// 0.25,0.5,1,2,3; Virtual KITTI 25,50,100,200,300; KITTI 100,200,400,600,800).
    #[arg(long, value_delimiter = ',')]
    pub segments: Option<Vec<f64>>,
}

/// Parses `--kind`.
///
/// # Errors
/// [`Error::Usage`] for anything but `ethl`, `vkitti` and `kitti`.
pub fn parse_kind(text: &str) -> Result<DatasetKind> {
    match text {
        "ethl" => Ok(DatasetKind::Ethl),
        "vkitti" => Ok(DatasetKind::Vkitti),
        "kitti" => Ok(DatasetKind::Kitti),
        _ => Err(Error::Usage(format!(
            "--kind {text:?}: expected ethl, vkitti or kitti"
        ))),
    }
}

/// The paper's canonical condition of a dataset: ETHL `static`, Virtual KITTI `overcast`,
/// KITTI `clone` (the images as recorded).
pub fn default_canonical(kind: DatasetKind) -> &'static str {
    match kind {
        DatasetKind::Tum | DatasetKind::Ethl => "static",
        DatasetKind::Vkitti => "overcast",
        DatasetKind::Kitti => "clone",
    }
}

/// One way of feeding frames to the tracker.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Variant {
    /// The frames as they are.
    Plain,
    /// The frames with per-frame affine brightness estimation.
    Affine,
    /// The float CAT's output.
    FloatCat,
    /// The int8 CAT's output.
    Int8Cat,
}

impl Variant {
    /// Column name in the tables.
    pub fn name(self) -> &'static str {
        match self {
            Variant::Plain => "without CAT",
            Variant::Affine => "affine",
            Variant::FloatCat => "float CAT",
            Variant::Int8Cat => "int8 CAT",
        }
    }

    /// Folder name of its runs.
    pub fn slug(self) -> &'static str {
        match self {
            Variant::Plain => "plain",
            Variant::Affine => "affine",
            Variant::FloatCat => "cat-float",
            Variant::Int8Cat => "cat-int8",
        }
    }

    /// Whether the variant tracks a CAT's output.
    pub fn is_cat(self) -> bool {
        matches!(self, Variant::FloatCat | Variant::Int8Cat)
    }

    /// The columns of a table: without CAT, the affine baseline when `affine`, then the
    /// CATs of `cats`.
    pub fn columns(affine: bool, cats: &[(Variant, Cat)]) -> Vec<Variant> {
        let mut v = vec![Variant::Plain];
        if affine {
            v.push(Variant::Affine);
        }
        v.extend(cats.iter().map(|(c, _)| *c));
        v
    }

    /// The tracker configuration of this variant on top of the dataset's preset.
    pub fn config(self, preset: Config) -> Config {
        let mut cfg = preset;
        cfg.align.affine = self == Variant::Affine;
        cfg
    }
}

/// The gray images a variant tracks, for every frame of `seq`: the frames' own, or the
/// output of the variant's CAT in `cats`.
///
/// # Errors
/// [`Error::Invalid`] when the frames do not fit the model.
pub fn variant_grays(
    seq: &LoadedSequence,
    variant: Variant,
    cats: &[(Variant, Cat)],
) -> Result<Vec<GrayImage>> {
    match cats.iter().find(|(v, _)| *v == variant) {
        None => Ok(seq.frames.iter().map(|f| f.gray.clone()).collect()),
        Some((_, cat)) => seq.frames.par_iter().map(|f| cat.apply(&f.rgb)).collect(),
    }
}

/// The loaded CAT variants.
pub type Cats = Vec<(Variant, Cat)>;

/// Loads the CAT variants of `model`: a folder gives the float CAT (`model.catf`) and the
/// int8 CAT (`model.cat8`), each that fails to load being left out with a note; a `.catf`
/// or `.cat8` file gives that one.
///
/// # Errors
/// A model file (named directly) that cannot be read; models of different input sizes;
/// any other file name.
pub fn load_cats(model: &Path) -> Result<(Cats, Vec<String>)> {
    let ext = model.extension().and_then(|e| e.to_str());
    let mut cats = Vec::new();
    let mut notes = Vec::new();
    match ext {
        Some("catf") => cats.push((
            Variant::FloatCat,
            Cat::load_file(model, Precision::Float)?,
        )),
        Some("cat8") => cats.push((Variant::Int8Cat, Cat::load_file(model, Precision::Int8)?)),
        _ if model.is_file() => {
            return Err(Error::Usage(format!(
                "{}: a CAT model is a folder (with model.catf and/or model.cat8), a .catf or a .cat8 file",
                model.display()
            )))
        }
        _ => {
            for (variant, precision) in [
                (Variant::FloatCat, Precision::Float),
                (Variant::Int8Cat, Precision::Int8),
            ] {
                match Cat::load(model, precision) {
                    Ok(c) => cats.push((variant, c)),
                    Err(e) => notes.push(format!("{} skipped: {e}", variant.name())),
                }
            }
        }
    }
    if let [(_, a), (_, b)] = &cats[..] {
        if a.size() != b.size() {
            return Err(Error::Invalid(format!(
                "{}: the float model takes {}x{}, the int8 model {}x{}",
                model.display(),
                a.size().0,
                a.size().1,
                b.size().0,
                b.size().1
            )));
        }
    }
    Ok((cats, notes))
}

/// One condition of a sequence, ready to load.
#[derive(Clone, Debug, PartialEq)]
pub struct ConditionPlan {
    /// Its name in the tables.
    pub name: String,
    /// Where it is.
    pub spec: DatasetSpec,
    /// The positions (in the reader's frame order) of the frames to track, or all.
    pub keep: Option<Vec<usize>>,
}

/// The conditions of one sequence that can be evaluated, after the checks of the module
/// docs.
#[derive(Clone, Debug, PartialEq)]
pub struct SequencePlan {
    /// Sequence name.
    pub name: String,
    /// The conditions that passed, canonical first.
    pub conditions: Vec<ConditionPlan>,
    /// Index into `conditions` of the canonical one (the map), when there is one.
    pub canonical: Option<usize>,
    /// What was skipped and why.
    pub notes: Vec<String>,
}

fn id_list(ids: &[u64]) -> String {
    let shown: Vec<String> = ids.iter().take(5).map(u64::to_string).collect();
    let more = if ids.len() > 5 { ", ..." } else { "" };
    format!("{}{more}", shown.join(", "))
}

impl SequencePlan {
    /// Opens every condition of sequence `name` and checks them against the canonical
    /// condition `canonical` (see the module docs); `max_frames` keeps only the first N
    /// frames. Nothing here is fatal: what fails is left out and noted.
    pub fn new(
        name: &str,
        conditions: Vec<(String, DatasetSpec)>,
        canonical: &str,
        max_frames: Option<usize>,
    ) -> SequencePlan {
        let mut notes = Vec::new();
        let mut listed: Vec<(String, DatasetSpec, ConditionFrames)> = Vec::new();
        for (cond, spec) in conditions {
            match ConditionFrames::of(&spec, None) {
                Ok(mut f) => {
                    f.condition = cond.clone();
                    listed.push((cond, spec, f));
                }
                Err(e) => notes.push(format!("{name}/{cond} skipped: {e}")),
            }
        }
        if let Some(k) = listed.iter().position(|(c, ..)| c == canonical) {
            let first = listed.remove(k);
            listed.insert(0, first);
        } else {
            notes.push(format!(
                "{name}: no usable `{canonical}` condition to make the map in: relocalization skipped"
            ));
            let conditions = listed
                .into_iter()
                .map(|(name, spec, f)| ConditionPlan {
                    name,
                    spec,
                    keep: max_frames.map(|n| (0..n.min(f.ids.len())).collect()),
                })
                .collect();
            return SequencePlan {
                name: name.to_string(),
                conditions,
                canonical: None,
                notes,
            };
        }
        // Conditions spanning other frames than the canonical one are left out.
        let mut kept = vec![listed.remove(0)];
        for l in listed {
            match pair_conditions(&[kept[0].2.clone(), l.2.clone()]) {
                Ok(_) => kept.push(l),
                Err(e) => notes.push(format!("{name}/{} skipped: {e}", l.0)),
            }
        }
        let frames: Vec<ConditionFrames> = kept.iter().map(|k| k.2.clone()).collect();
        let mut ids = match pair_conditions(&frames) {
            Ok(p) => {
                for (cond, missing) in &p.skipped {
                    notes.push(format!(
                        "{name}/{cond}: {} frame(s) missing ({}): left out of every condition of {name}",
                        missing.len(),
                        id_list(missing)
                    ));
                }
                p.ids
            }
            Err(e) => {
                notes.push(format!("{name} skipped: {e}"));
                Vec::new()
            }
        };
        if let Some(n) = max_frames {
            ids.truncate(n);
        }
        let conditions = if ids.is_empty() {
            Vec::new()
        } else {
            kept.into_iter()
                .map(|(cond, spec, f)| ConditionPlan {
                    name: cond,
                    spec,
                    keep: Some(ids.iter().filter_map(|&id| f.index_of(id)).collect()),
                })
                .collect()
        };
        SequencePlan {
            name: name.to_string(),
            canonical: (!conditions.is_empty()).then_some(0),
            conditions,
            notes,
        }
    }
}

/// Every sequence of kind `kind` under `root` with its conditions (see the module docs),
/// planned with [`SequencePlan::new`]; the canonical condition is `opts.canonical` or the
/// dataset's.
///
/// # Errors
/// A root that is not of this kind or holds no sequence (listing what it holds); a
/// `--conditions` name no sequence has.
pub fn discover(root: &Path, kind: DatasetKind, opts: &RootOptions) -> Result<Vec<SequencePlan>> {
    let norm = |c: &str| -> String {
        match kind {
            DatasetKind::Ethl => ethl::canonical_condition(c).unwrap_or(c).to_string(),
            _ => c.to_string(),
        }
    };
    if opts.max_frames == Some(0) {
        return Err(Error::Usage("--max-frames must be at least 1".into()));
    }
    let canonical = norm(opts.canonical.as_deref().unwrap_or(default_canonical(kind)));
    let listed: Vec<(String, Vec<(String, DatasetSpec)>)> = match kind {
        DatasetKind::Ethl => ethl::sequences(root)?
            .into_iter()
            .map(|(seq, conds)| {
                let conds = conds
                    .into_iter()
                    .map(|(c, dir)| (c.to_string(), DatasetSpec::Ethl(dir)))
                    .collect();
                (seq, conds)
            })
            .collect(),
        DatasetKind::Vkitti => vkitti::sequences(root)?
            .into_iter()
            .map(|(seq, conds)| {
                let conds = conds
                    .into_iter()
                    .map(|cond| {
                        let spec = DatasetSpec::Vkitti {
                            root: root.to_path_buf(),
                            seq: seq.clone(),
                            cond: cond.clone(),
                        };
                        (cond, spec)
                    })
                    .collect();
                (seq, conds)
            })
            .collect(),
        DatasetKind::Kitti => kitti::sequences(root)?
            .into_iter()
            .map(|seq| {
                let conds = kitti::CONDITIONS
                    .iter()
                    .map(|&c| {
                        let spec = DatasetSpec::Kitti {
                            root: root.to_path_buf(),
                            seq: seq.clone(),
                            affine: (c != "clone").then(|| kitti::affine_condition(c)).flatten(),
                        };
                        (c.to_string(), spec)
                    })
                    .collect();
                (seq, conds)
            })
            .collect(),
        DatasetKind::Tum => return Err(Error::Usage(
            "--kind: expected ethl, vkitti or kitti (a TUM folder is one sequence: use --dataset)"
                .into(),
        )),
    };
    if listed.is_empty() {
        let has = crate::data::subfolders(root).unwrap_or_default();
        return Err(Error::Usage(format!(
            "{}: no {} sequence found; it holds: {}",
            root.display(),
            kind.name(),
            if has.is_empty() {
                "nothing".to_string()
            } else {
                has.join(", ")
            }
        )));
    }
    let wanted: Option<Vec<String>> = opts
        .conditions
        .as_ref()
        .map(|list| list.iter().map(|c| norm(c.trim())).collect());
    if let Some(w) = &wanted {
        let mut found: Vec<&str> = listed
            .iter()
            .flat_map(|(_, cs)| cs.iter().map(|(c, _)| c.as_str()))
            .collect();
        found.sort_unstable();
        found.dedup();
        if let Some(bad) = w.iter().find(|c| !found.contains(&c.as_str())) {
            return Err(Error::Usage(format!(
                "--conditions: no sequence under {} has {bad:?}; conditions found: {}",
                root.display(),
                found.join(", ")
            )));
        }
    }
    Ok(listed
        .into_iter()
        .map(|(seq, conds)| {
            let conds = conds
                .into_iter()
                .filter(|(c, _)| *c == canonical || wanted.as_ref().is_none_or(|w| w.contains(c)))
                .collect();
            SequencePlan::new(&seq, conds, &canonical, opts.max_frames)
        })
        .collect())
}

/// Results of one variant on one condition.
#[derive(Clone, Debug)]
pub struct Cell {
    /// Visual odometry.
    pub vo: RunSummary,
    /// Relocalization against the canonical map (`None` when the sequence has no map).
    pub reloc: Option<RunSummary>,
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

/// How [`run_sequence`] runs.
pub struct RunOptions<'a> {
    /// Columns.
    pub variants: &'a [Variant],
    /// The models of the CAT variants.
    pub cats: &'a [(Variant, Cat)],
    /// Working size.
    pub size: (usize, usize),
    /// Segment lengths (m), or the dataset's.
    pub segments: Option<&'a [f64]>,
    /// Folder of the runs (`VARIANT/COND/{vo,reloc}` below it).
    pub runs: PathBuf,
    /// Progress bars for loading and for the runs.
    pub bars: bool,
}

/// Loads one planned condition: its kept frames, with ground truth.
fn load_condition(c: &ConditionPlan, size: (usize, usize), bars: bool) -> Result<LoadedSequence> {
    // KITTI has ground truth for all frames or none: do not match stereo for nothing.
    if let DatasetSpec::Kitti { root, seq, .. } = &c.spec {
        let poses = kitti::poses_file(root, seq);
        if !poses.is_file() {
            return Err(Error::Invalid(format!(
                "{}: no ground truth to evaluate against",
                poses.display()
            )));
        }
    }
    let mut opts = LoadOptions::new(size);
    opts.quiet = !bars;
    opts.max_frames = c
        .keep
        .as_ref()
        .map(|k| k.iter().max().map_or(0, |&m| m + 1));
    let mut seq = load_dataset(&c.spec, &opts)?;
    if let Some(keep) = &c.keep {
        let mut all: Vec<Option<Frame>> = seq.frames.into_iter().map(Some).collect();
        seq.frames = keep
            .iter()
            .filter_map(|&i| all.get_mut(i).and_then(Option::take))
            .collect();
    }
    if seq.frames.is_empty() {
        return Err(Error::Invalid(format!(
            "{}: no frames to track",
            seq.root.display()
        )));
    }
    if seq.groundtruth().is_empty() {
        return Err(Error::Invalid(format!(
            "{}: no ground truth to evaluate against",
            seq.root.display()
        )));
    }
    Ok(seq)
}

/// Runs every variant of `opts` on every condition of `plan`: a map per variant from the
/// canonical condition (that variant's images), then per condition VO and relocalization
/// against that map, written under `opts.runs`. `on_cell(condition, variant, cell)` is
/// called after each. A condition that fails to load is skipped and noted.
///
/// # Errors
/// Tracking, map and output errors, naming the file.
pub fn run_sequence(
    plan: &SequencePlan,
    opts: &RunOptions<'_>,
    mut on_cell: impl FnMut(&str, Variant, &Cell),
) -> Result<SequenceResult> {
    let cats = opts.cats;
    let mut notes = plan.notes.clone();
    let skip = |notes: &mut Vec<String>, c: &ConditionPlan, e: Error| {
        let line = format!("{}/{} skipped: {e}", plan.name, c.name);
        eprintln!("note: {line}");
        notes.push(line);
    };
    let steps = plan.conditions.len() * opts.variants.len();
    let bar = Progress::new(format!("{}: tracking", plan.name), steps as u64, !opts.bars);
    let canonical = match plan.canonical {
        Some(k) => match load_condition(&plan.conditions[k], opts.size, opts.bars) {
            Ok(s) => Some((k, s)),
            Err(e) => {
                skip(&mut notes, &plan.conditions[k], e);
                notes.push(format!("{}: no map: relocalization skipped", plan.name));
                None
            }
        },
        None => None,
    };
    // One map per variant, made in the canonical condition from that variant's images.
    let mut maps = Vec::new();
    if let Some((_, c)) = &canonical {
        for &v in opts.variants {
            let grays = variant_grays(c, v, cats)?;
            let (bytes, _) =
                build_map(c, v.config(c.config()), |i| Gray::U8(&grays[i].data), true)?;
            maps.push(bytes);
        }
    }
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
            _ => match load_condition(cond, opts.size, opts.bars) {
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
        let mid = seq.frames.len() / 2;
        let mut row = Vec::new();
        let mut panel = vec![seq.frames[mid].gray.clone()];
        for (k, &v) in opts.variants.iter().enumerate() {
            let grays = variant_grays(seq, v, cats)?;
            if v.is_cat() {
                panel.push(grays[mid].clone());
            }
            let dir = opts.runs.join(v.slug()).join(&cond.name);
            let cfg = v.config(seq.config());
            let segments = opts.segments.unwrap_or(seq.kind.segments());
            let gray = |i: usize| Gray::U8(&grays[i].data);
            let vo = run_vo(seq, cfg, gray, true, |_| Ok(()))?;
            let vo = write_run(
                &dir.join("vo"),
                &format!("vo {} {}", v.name(), cond.name),
                seq,
                &vo,
                segments,
            )?;
            let reloc = match maps.get(k) {
                Some(map) => {
                    let (rl, _) = run_reloc(seq, &dir.join("map"), map, cfg, gray, true)?;
                    Some(write_run(
                        &dir.join("reloc"),
                        &format!("reloc {} {}", v.name(), cond.name),
                        seq,
                        &rl,
                        segments,
                    )?)
                }
                None => None,
            };
            let cell = Cell { vo, reloc };
            on_cell(&cond.name, v, &cell);
            row.push(cell);
            bar.inc(1);
        }
        if let Some((_, c)) = &canonical {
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

/// Which of the paper's two tables.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Task {
    /// Table I: visual odometry.
    Vo,
    /// Table II: relocalization against the canonical map.
    Reloc,
}

impl Task {
    fn pick(self, c: &Cell) -> Option<&RunSummary> {
        match self {
            Task::Vo => Some(&c.vo),
            Task::Reloc => c.reloc.as_ref(),
        }
    }
}

/// A table column: CSV name, value, display scale, and whether higher is better.
type Metric = (&'static str, fn(&RunSummary) -> Option<f64>, f64, bool);

/// The three metric columns of a table: frames tracked (higher is better) and the two
/// errors (lower is better).
const METRICS: [Metric; 3] = [
    (
        "tracked_percent",
        |s| Some(s.metrics.tracked_percent),
        1.0,
        true,
    ),
    (
        "trans_err_percent",
        |s| s.metrics.trans_err_percent,
        1.0,
        false,
    ),
    (
        "rot_err_1e-2_deg_per_m",
        |s| s.metrics.rot_err_deg_per_m,
        100.0,
        false,
    ),
];

fn fmt_opt(v: Option<f64>, scale: f64) -> String {
    v.map_or("n/a".into(), |v| format!("{:.2}", v * scale))
}

/// A CSV field, quoted when it holds a comma, quote or line break.
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// The notes under the tables: per sequence what was evaluated, then every skip.
fn notes(eval: &Evaluation) -> Vec<String> {
    let mut out = eval.notes.clone();
    for s in &eval.sequences {
        if eval.labelled {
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

/// One of the paper's tables as Markdown (best in bold, notes below) and CSV.
pub fn table(eval: &Evaluation, task: Task, title: &str) -> (String, String) {
    let vs = &eval.variants;
    let mut md = format!("### {title}\n\n|");
    let mut csv = String::new();
    if eval.labelled {
        md += " sequence |";
        csv += "sequence,";
    }
    md += " condition |";
    csv += "condition,metric";
    for group in [
        "frames tracked (%)",
        "trans. err. (% dist.)",
        "rot. err. (1e-2 deg/m)",
    ] {
        for v in vs {
            let _ = write!(md, " {group}: {} |", v.name());
        }
    }
    for v in vs {
        let _ = write!(csv, ",{}", v.name());
    }
    csv.push('\n');
    md += if eval.labelled {
        "\n|---|---|"
    } else {
        "\n|---|"
    };
    md += &"---|".repeat(3 * vs.len());
    md.push('\n');
    for s in &eval.sequences {
        for (cond, row) in s.conditions.iter().zip(&s.cells) {
            let runs: Vec<Option<&RunSummary>> = row.iter().map(|c| task.pick(c)).collect();
            if runs.iter().all(Option::is_none) {
                continue;
            }
            let mut lead = String::new();
            if eval.labelled {
                let _ = write!(md, "| {} ", s.name);
                lead = format!("{},", csv_field(&s.name));
            }
            let _ = write!(md, "| {cond} |");
            for (name, get, scale, higher) in &METRICS {
                let vals: Vec<Option<f64>> = runs.iter().map(|r| r.and_then(get)).collect();
                let best = vals
                    .iter()
                    .flatten()
                    .copied()
                    .fold(None, |b: Option<f64>, v| {
                        Some(b.map_or(v, |b| if *higher { b.max(v) } else { b.min(v) }))
                    });
                let _ = write!(csv, "{lead}{},{name}", csv_field(cond));
                for v in &vals {
                    let s = fmt_opt(*v, *scale);
                    let is_best = v.is_some() && *v == best;
                    let _ = write!(md, " {} |", if is_best { format!("**{s}**") } else { s });
                    let _ = write!(
                        csv,
                        ",{}",
                        v.map_or(String::new(), |v| format!("{}", v * scale))
                    );
                }
                csv.push('\n');
            }
            md.push('\n');
        }
    }
    let notes = notes(eval);
    if !notes.is_empty() {
        md += "\nNotes:\n\n";
        for n in notes {
            let _ = writeln!(md, "- {n}");
        }
    }
    (md, csv)
}

/// Both tables of an evaluation.
#[derive(Clone, Debug, PartialEq)]
pub struct Tables {
    /// Table I (visual odometry) as Markdown.
    pub vo_md: String,
    /// Table I as CSV.
    pub vo_csv: String,
    /// Table II (relocalization) as Markdown.
    pub reloc_md: String,
    /// Table II as CSV.
    pub reloc_csv: String,
}

/// Formats Tables I and II; Table II's title names the map's condition.
pub fn format_tables(eval: &Evaluation) -> Tables {
    let mut maps: Vec<&str> = eval
        .sequences
        .iter()
        .filter_map(|s| s.canonical.as_deref())
        .collect();
    maps.sort_unstable();
    maps.dedup();
    let title = match maps[..] {
        [one] => format!("Table II: relocalization against a map made in `{one}`"),
        _ => "Table II: relocalization against a map made in the canonical condition".into(),
    };
    let (vo_md, vo_csv) = table(eval, Task::Vo, "Table I: visual odometry");
    let (reloc_md, reloc_csv) = table(eval, Task::Reloc, &title);
    Tables {
        vo_md,
        vo_csv,
        reloc_md,
        reloc_csv,
    }
}

/// File names of the tables inside the output folder.
pub const TABLE_FILES: [&str; 4] = [
    "table1_vo.md",
    "table1_vo.csv",
    "table2_reloc.md",
    "table2_reloc.csv",
];

/// Writes the four table files into `out`.
///
/// # Errors
/// I/O errors naming the file.
pub fn write_tables(out: &Path, t: &Tables) -> Result<()> {
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    for (name, text) in TABLE_FILES
        .iter()
        .zip([&t.vo_md, &t.vo_csv, &t.reloc_md, &t.reloc_csv])
    {
        let path = out.join(name);
        std::fs::write(&path, text).map_err(|e| Error::io(&path, e))?;
    }
    Ok(())
}

/// The working size: the model's input size when there is a model (a different `--size` is
/// an error), else `size` or the paper's.
///
/// # Errors
/// [`Error::Usage`] for a `--size` the model does not take.
pub fn working_size(
    size: Option<(usize, usize)>,
    cats: &[(Variant, Cat)],
) -> Result<(usize, usize)> {
    match (size, cats.first()) {
        (Some(s), Some((_, c))) if s != c.size() => Err(Error::Usage(format!(
            "--size {}x{}: the CAT takes {}x{} (leave --size out to use it)",
            s.0,
            s.1,
            c.size().0,
            c.size().1
        ))),
        (_, Some((_, c))) => Ok(c.size()),
        (Some(s), None) => Ok(s),
        (None, None) => Ok(PAPER_SIZE),
    }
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
        return Err(Error::Invalid(format!(
            "nothing could be evaluated:\n{}",
            notes_text(&eval)
        )));
    }
    Ok(eval)
}

fn notes_text(eval: &Evaluation) -> String {
    notes(eval)
        .iter()
        .map(|n| format!("  {n}"))
        .collect::<Vec<_>>()
        .join("\n")
}

/// Runs `host-sim tables` and writes the tables; returns what they show.
///
/// # Errors
/// Bad options; a root without sequences of the kind; a model that cannot be loaded; no
/// condition that could be evaluated; tracking and output errors. Each names the file.
pub fn run_tables(args: &TablesArgs) -> Result<Evaluation> {
    let start = Instant::now();
    let (cats, notes) = match &args.cat {
        Some(m) => {
            let (cats, notes) = load_cats(m)?;
            if cats.is_empty() {
                return Err(Error::Usage(format!(
                    "--cat {}: no model loaded: {}",
                    m.display(),
                    notes.join("; ")
                )));
            }
            (cats, notes)
        }
        None => (Vec::new(), Vec::new()),
    };
    for n in &notes {
        eprintln!("note: {n}");
    }
    let size = working_size(args.size, &cats)?;
    let plans = discover(&args.dataset_root, args.kind, &args.root)?;
    for n in plans.iter().flat_map(|p| &p.notes) {
        eprintln!("note: {n}");
    }
    let variants = Variant::columns(args.affine, &cats);
    let opts = RunOptions {
        variants: &variants,
        cats: &cats,
        size,
        segments: args.root.segments.as_deref(),
        runs: args.out.join("runs"),
        bars: !args.quiet,
    };
    let eval = evaluate_plans(&plans, &opts, true, notes, start, |_, _, _, _| {})?;
    write_tables(&args.out, &format_tables(&eval))?;
    Ok(eval)
}

/// Runs `host-sim tables` and prints the tables.
///
/// # Errors
/// As [`run_tables`].
pub fn run(args: &TablesArgs) -> Result<()> {
    let eval = run_tables(args)?;
    let t = format_tables(&eval);
    println!("{}\n{}", t.vo_md, t.reloc_md);
    println!(
        "tables: {} ({:.0} s in all)",
        args.out.display(),
        eval.seconds
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinds_and_canonical_conditions() {
        assert_eq!(parse_kind("vkitti").unwrap(), DatasetKind::Vkitti);
        assert!(matches!(parse_kind("tum"), Err(Error::Usage(_))));
        assert_eq!(default_canonical(DatasetKind::Ethl), "static");
        assert_eq!(default_canonical(DatasetKind::Vkitti), "overcast");
        assert_eq!(default_canonical(DatasetKind::Kitti), "clone");
        assert_eq!(csv_field("a,b"), "\"a,b\"");
        assert_eq!(csv_field("plain"), "plain");
        assert_eq!(id_list(&[1, 2, 3, 4, 5, 6]), "1, 2, 3, 4, 5, ...");
    }

    fn touch(p: &Path) {
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, "").unwrap();
    }

    /// The readers' listings: every layout, sorted, ETHL's nested folder before a flat one.
    #[test]
    fn discovery_lists_every_layout() {
        let tmp = std::env::temp_dir().join(format!("host-sim-discover-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&tmp);
        // ETHL: nested `syn1/{static,loc_glo}`, flat `syn1_global`, `syn1_static` (shadowed
        // by the nested one), `real_flash`, and folders that are no condition.
        let e = tmp.join("ethl");
        for f in [
            "syn1/static/rgb.txt",
            "syn1/loc_glo/rgb.txt",
            "syn1/notes/rgb.txt",
            "syn1_global/associations.txt",
            "syn1_static/rgb.txt",
            "real_flash/rgb.txt",
            "my_seq/rgb.txt",
        ] {
            touch(&e.join(f));
        }
        std::fs::create_dir_all(e.join("empty")).unwrap();
        let found = ethl::sequences(&e).unwrap();
        assert_eq!(
            found,
            vec![
                (
                    "real".to_string(),
                    vec![("flashlight", e.join("real_flash"))]
                ),
                (
                    "syn1".to_string(),
                    vec![
                        ("static", e.join("syn1/static")),
                        ("global", e.join("syn1_global")),
                        ("local+global", e.join("syn1/loc_glo")),
                    ]
                ),
            ]
        );
        // Virtual KITTI 1.3.1 and 2.0.
        let v1 = tmp.join("v1");
        for d in ["0002/clone", "0001/sunset", "0001/clone"] {
            std::fs::create_dir_all(v1.join("vkitti_1.3.1_rgb").join(d)).unwrap();
        }
        let want = |v: &[(&str, &[&str])]| -> Vec<(String, Vec<String>)> {
            v.iter()
                .map(|(s, c)| (s.to_string(), c.iter().map(|c| c.to_string()).collect()))
                .collect()
        };
        assert_eq!(
            vkitti::sequences(&v1).unwrap(),
            want(&[("0001", &["clone", "sunset"]), ("0002", &["clone"])])
        );
        let v2 = tmp.join("v2");
        for d in [
            "Scene01/overcast/frames",
            "Scene01/fog/frames",
            "Scene01/notes",
        ] {
            std::fs::create_dir_all(v2.join(d)).unwrap();
        }
        std::fs::create_dir_all(v2.join("textgt")).unwrap();
        assert_eq!(
            vkitti::sequences(&v2).unwrap(),
            want(&[("Scene01", &["fog", "overcast"])])
        );
        // KITTI, and the errors for roots that are not there.
        let k = tmp.join("kitti");
        for d in ["sequences/05", "sequences/00"] {
            std::fs::create_dir_all(k.join(d)).unwrap();
        }
        assert_eq!(kitti::sequences(&k).unwrap(), vec!["00", "05"]);
        let e = kitti::sequences(&v2).unwrap_err().to_string();
        assert!(e.contains("v2/sequences") && e.contains("Scene01"), "{e}");
        assert!(ethl::sequences(&tmp.join("none")).is_err());
        assert!(vkitti::sequences(&tmp.join("none")).is_err());
        let opts = RootOptions {
            max_frames: Some(0),
            ..RootOptions::default()
        };
        assert!(discover(&k, DatasetKind::Kitti, &opts).is_err());
        let opts = RootOptions {
            conditions: Some(vec!["noon".into()]),
            ..RootOptions::default()
        };
        let e = discover(&v1, DatasetKind::Vkitti, &opts)
            .unwrap_err()
            .to_string();
        assert!(e.contains("\"noon\"") && e.contains("clone, sunset"), "{e}");
        std::fs::remove_dir_all(&tmp).unwrap();
    }
}
