//! `host-sim tables` and `host-sim demo --dataset-root` on small fixtures written by
//! `host-sim synth --layout ...` in each dataset's layout (ETHL nested and flat, Virtual
//! KITTI 2.0, KITTI odometry stereo): the tables exist, parse, have a row per evaluated
//! condition, bold marks the best value; bad input is skipped and noted or is an error
//! naming the file.

use host_sim::commands::demo::{run_demo, DemoArgs};
use host_sim::commands::tables::{run_tables, RootOptions, TablesArgs};
use host_sim::commands::track::SegmentArgs;
use host_sim::data::synth::{synthesize_layout, Condition, Layout, SynthConfig};
use host_sim::data::DatasetKind;
use host_sim::eval::dataset::Evaluation;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use tests::workspace;

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("cat-tables-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Scene 5 (never seen by the shipped model) in `layout`, 12 frames.
fn fixture(root: &Path, layout: Layout, conditions: &str, size: (usize, usize)) {
    synthesize_layout(
        &SynthConfig {
            out: root.to_path_buf(),
            scenes: 1,
            first_scene: 5,
            frames: 12,
            width: size.0,
            height: size.1,
            seed: 1,
            conditions: Condition::parse_list(conditions).unwrap(),
            depth_noise: false,
            quiet: true,
        },
        layout,
    )
    .unwrap();
}

fn args(root: &Path, kind: DatasetKind, out: &Path) -> TablesArgs {
    TablesArgs {
        dataset_root: root.to_path_buf(),
        kind,
        cat: None,
        affine: false,
        out: out.to_path_buf(),
        size: Some((128, 96)),
        tracker: Default::default(),
        root: RootOptions {
            // The fixtures are ~0.2 m long: segments that fit.
            segments: SegmentArgs {
                segments: Some(vec![0.05, 0.1]),
            },
            ..RootOptions::default()
        },
        force: Default::default(),
        quiet: true,
    }
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// A parsed CSV table: `(sequence, condition, metric)` -> one value per variant.
type Csv = BTreeMap<(String, String, String), Vec<Option<f64>>>;

fn parse_csv(text: &str, variants: &[&str]) -> Csv {
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let mut want = vec!["sequence", "condition", "metric"];
    want.extend(variants);
    assert_eq!(header, want);
    let mut out = Csv::new();
    for l in lines {
        let f: Vec<&str> = l.split(',').collect();
        assert_eq!(f.len(), header.len(), "{l}");
        let vals = f[3..]
            .iter()
            .map(|v| (!v.is_empty()).then(|| v.parse::<f64>().unwrap()))
            .collect();
        let key = (f[0].to_string(), f[1].to_string(), f[2].to_string());
        assert!(out.insert(key, vals).is_none(), "duplicate row {l}");
    }
    out
}

/// The tables' metrics and whether higher is better, as the tables' docs give them.
const METRICS: [(&str, bool); 7] = [
    ("tracked_before_loss_percent", true),
    ("tracked_percent", true),
    ("within_gt_percent", true),
    ("paper_trans_err_percent", false),
    ("paper_rot_err_1e-2_deg_per_m", false),
    ("segment_trans_err_percent", false),
    ("segment_rot_err_1e-2_deg_per_m", false),
];

/// Checks a Markdown table against its CSV: same rows, values rounded to two decimals, and
/// bold exactly on the best value of each metric (highest frames tracked, lowest errors).
/// Returns the `(sequence, condition)` of its rows.
fn check_markdown(md: &str, csv: &Csv, n: usize) -> Vec<(String, String)> {
    let mut rows = Vec::new();
    for line in md.lines() {
        if !line.starts_with("| ") || line.starts_with("| sequence |") {
            continue;
        }
        let cells: Vec<&str> = line.trim_matches('|').split('|').map(str::trim).collect();
        assert_eq!(cells.len(), 2 + METRICS.len() * n, "{line}");
        let (seq, cond) = (cells[0].to_string(), cells[1].to_string());
        for (g, (metric, higher)) in METRICS.iter().enumerate() {
            let vals = &csv[&(seq.clone(), cond.clone(), metric.to_string())];
            let best = vals
                .iter()
                .flatten()
                .copied()
                .fold(None, |b: Option<f64>, v| {
                    Some(b.map_or(v, |b| if *higher { b.max(v) } else { b.min(v) }))
                });
            for (k, cell) in cells[2 + g * n..2 + (g + 1) * n].iter().enumerate() {
                let bold = cell.starts_with("**") && cell.ends_with("**");
                let shown = cell.trim_matches('*');
                let want = vals[k].map_or("n/a".to_string(), |v| format!("{v:.2}"));
                assert_eq!(shown, want, "{line}: {metric} column {k}");
                assert_eq!(
                    bold,
                    vals[k].is_some() && vals[k] == best,
                    "{line}: {metric} column {k} (best {best:?})"
                );
            }
        }
        rows.push((seq, cond));
    }
    rows
}

/// Reads both tables of `out` and checks them; returns the rows of Table I and Table II
/// (without the summary rows).
fn check_tables(out: &Path, variants: &[&str]) -> [Vec<(String, String)>; 2] {
    for f in host_sim::report::tables::TABLE_FILES {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let rows = |md: &str, csv: &str| {
        let csv = parse_csv(&read(&out.join(csv)), variants);
        let rows = check_markdown(&read(&out.join(md)), &csv, variants.len());
        // Every Markdown row has its CSV rows and nothing else is in the CSV.
        assert_eq!(csv.len(), METRICS.len() * rows.len());
        // Summary rows (mean, worst) come only with several sequences.
        let summary = |r: &&(String, String)| r.0 == "mean" || r.0 == "worst";
        let sequences: std::collections::BTreeSet<&String> =
            rows.iter().filter(|r| !summary(r)).map(|r| &r.0).collect();
        assert_eq!(rows.iter().any(|r| summary(&r)), sequences.len() > 1);
        rows.into_iter()
            .filter(|r| r.0 != "mean" && r.0 != "worst")
            .collect()
    };
    [
        rows("table1_vo.md", "table1_vo.csv"),
        rows("table2_reloc.md", "table2_reloc.csv"),
    ]
}

fn row(seq: &str, cond: &str) -> (String, String) {
    (seq.to_string(), cond.to_string())
}

fn all_notes(e: &Evaluation) -> String {
    let mut v = e.notes.clone();
    for s in &e.sequences {
        v.extend(s.notes.iter().cloned());
    }
    v.join("\n")
}

/// ETHL: the nested layout `host-sim synth` writes (with an alias folder name) and a flat
/// sequence without its canonical condition (VO only), with the int8 CAT from its file.
#[test]
fn ethl_tables_nested_and_flat_with_the_int8_cat() {
    let tmp = temp("ethl");
    let root = tmp.join("ethl");
    fixture(&root, Layout::Tum, "static,global,local_global", (160, 120));
    // A flat sequence `syn2_COND` with only global and local_global: no map.
    for (from, to) in [("global", "syn2_global"), ("local_global", "syn2_loc_glo")] {
        copy_dir(&root.join("scene_05").join(from), &root.join(to));
    }
    let out = tmp.join("out");
    let mut a = args(&root, DatasetKind::Ethl, &out);
    a.cat = Some(workspace().join("models/micro/model.cat8"));
    a.size = None;
    let e = run_tables(&a).unwrap();
    assert_eq!(e.sequences.len(), 2);
    let [vo, reloc] = check_tables(&out, &["without CAT", "int8 CAT"]);
    assert_eq!(
        vo,
        [
            row("scene_05", "static"),
            row("scene_05", "global"),
            row("scene_05", "local+global"),
            row("syn2", "global"),
            row("syn2", "local+global"),
        ]
    );
    assert_eq!(reloc, vo[..3]);
    let md = read(&out.join("table2_reloc.md"));
    assert!(md.contains("map made in `static`"), "{md}");
    assert!(
        md.contains("syn2: no usable `static` condition") && md.contains("relocalization skipped"),
        "{md}"
    );
    // The canonical condition tracks without CAT, and every run wrote its files.
    let csv = parse_csv(
        &read(&out.join("table1_vo.csv")),
        &["without CAT", "int8 CAT"],
    );
    let tracked = &csv[&("scene_05".into(), "static".into(), "tracked_percent".into())];
    assert_eq!(tracked[0], Some(100.0));
    for f in ["vo/metrics.json", "reloc/trajectory.txt"] {
        let p = out.join("runs/scene_05/cat-int8/global").join(f);
        assert!(p.is_file(), "{}", p.display());
    }
    std::fs::remove_dir_all(&tmp).unwrap();
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        if e.path().is_dir() {
            copy_dir(&e.path(), &to.join(e.file_name()));
        } else {
            std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
        }
    }
}

/// Removes frame `id`'s images and extrinsic line from a Virtual KITTI 2.0 condition.
fn drop_vkitti_frame(cond: &Path, id: u32) {
    for f in [
        format!("frames/rgb/Camera_0/rgb_{id:05}.png"),
        format!("frames/depth/Camera_0/depth_{id:05}.png"),
    ] {
        let p = cond.join(f);
        // The depth images of a scene are hard links: removing one name keeps the others.
        std::fs::remove_file(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    }
    let ext = cond.join("extrinsic.txt");
    let text = read(&ext);
    let kept: Vec<&str> = text
        .lines()
        .filter(|l| !l.starts_with(&format!("{id} 0 ")))
        .collect();
    assert_eq!(kept.len(), text.lines().count() - 1);
    std::fs::write(&ext, kept.join("\n") + "\n").unwrap();
}

/// Virtual KITTI 2.0: a frame missing inside one condition is left out of all (noted), a
/// truncated condition ("mismatched frame counts") and one with an unreadable calibration
/// are skipped (noted, naming the file); the rest is evaluated against `overcast`.
#[test]
fn vkitti_tables_skip_and_report_bad_conditions() {
    let tmp = temp("vkitti");
    let root = tmp.join("vkitti");
    fixture(
        &root,
        Layout::Vkitti,
        "static,global,local,flashlight",
        (160, 120),
    );
    let scene = root.join("Scene05");
    drop_vkitti_frame(&scene.join("global"), 5);
    drop_vkitti_frame(&scene.join("local"), 11);
    std::fs::remove_file(scene.join("flashlight/intrinsic.txt")).unwrap();
    let out = tmp.join("out");
    let e = run_tables(&args(&root, DatasetKind::Vkitti, &out)).unwrap();
    let [vo, reloc] = check_tables(&out, &["without CAT"]);
    let want = [row("Scene05", "overcast"), row("Scene05", "global")];
    assert_eq!(vo, want);
    assert_eq!(reloc, want);
    let notes = all_notes(&e);
    assert!(
        notes.contains("Scene05/global: 1 frame(s) missing (5): left out of every condition"),
        "{notes}"
    );
    assert!(
        notes.contains("Scene05/local skipped: mismatched frame counts")
            && notes.contains("has 11 frames"),
        "{notes}"
    );
    assert!(
        notes.contains("Scene05/flashlight skipped") && notes.contains("flashlight/intrinsic.txt"),
        "{notes}"
    );
    // The notes are in the tables, and the 11 common frames were tracked everywhere.
    let md = read(&out.join("table1_vo.md"));
    assert!(
        md.contains("Notes:") && md.contains("mismatched frame counts"),
        "{md}"
    );
    assert!(md.contains("`Scene05`: 11 frames"), "{md}");
    let json = read(&out.join("runs/Scene05/plain/global/vo/metrics.json"));
    assert!(json.contains("\"frames_total\": 11"), "{json}");
    std::fs::remove_dir_all(&tmp).unwrap();
}

/// KITTI odometry: stereo sequences with the affine Light and Dark conditions; a sequence
/// with a broken `calib.txt` and one without poses are skipped (noted); with nothing left
/// it is an error naming the calibration.
#[test]
fn kitti_tables_light_dark_and_a_broken_calibration() {
    let tmp = temp("kitti");
    let root = tmp.join("kitti");
    fixture(&root, Layout::Kitti, "static", (320, 120));
    copy_dir(&root.join("sequences/05"), &root.join("sequences/06"));
    std::fs::copy(root.join("poses/05.txt"), root.join("poses/06.txt")).unwrap();
    let calib = root.join("sequences/06/calib.txt");
    std::fs::write(&calib, "P0: 1 0 0\n").unwrap();
    // A sequence without ground truth (as 11-21 are).
    copy_dir(&root.join("sequences/05"), &root.join("sequences/07"));
    let out = tmp.join("out");
    let mut a = args(&root, DatasetKind::Kitti, &out);
    a.size = Some((160, 64));
    let e = run_tables(&a).unwrap();
    let [vo, reloc] = check_tables(&out, &["without CAT"]);
    let want = [row("05", "clone"), row("05", "light"), row("05", "dark")];
    assert_eq!(vo, want);
    assert_eq!(reloc, want);
    let notes = all_notes(&e);
    assert!(
        notes.contains("06/clone skipped") && notes.contains("sequences/06/calib.txt:1"),
        "{notes}"
    );
    assert!(
        notes.contains("07/clone skipped") && notes.contains("poses/07.txt: no ground truth"),
        "{notes}"
    );
    assert!(read(&out.join("table2_reloc.md")).contains("map made in `clone`"));
    // Stereo VO tracks the recorded images.
    let csv = parse_csv(&read(&out.join("table1_vo.csv")), &["without CAT"]);
    let t = &csv[&("05".into(), "clone".into(), "tracked_percent".into())];
    assert_eq!(t[0], Some(100.0));
    // Only the broken sequence: an error that names the calibration file.
    std::fs::remove_dir_all(root.join("sequences/05")).unwrap();
    let err = run_tables(&a).unwrap_err().to_string();
    assert!(
        err.contains("nothing could be evaluated") && err.contains("sequences/06/calib.txt"),
        "{err}"
    );
    // A root of another kind lists what it holds.
    let err = run_tables(&args(&root, DatasetKind::Vkitti, &out))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("no vkitti sequence") && err.contains("poses"),
        "{err}"
    );
    std::fs::remove_dir_all(&tmp).unwrap();
}

/// `host-sim demo --dataset-root`: every variant (without CAT, affine, float and int8 CAT,
/// int8 CAT + affine), tables with a sequence column, plots named by sequence and the
/// report.
#[test]
fn demo_on_a_dataset_root() {
    let tmp = temp("demo-root");
    let root = tmp.join("vkitti");
    fixture(&root, Layout::Vkitti, "static,global", (160, 120));
    let args = DemoArgs {
        data: tmp.join("unused"),
        out: tmp.join("out"),
        cat: workspace().join("models/micro"),
        scenes: vec![5],
        seed: 1,
        frames: 12,
        render_size: (160, 120),
        size: None,
        tracker: Default::default(),
        dataset_root: Some(root),
        kind: Some(DatasetKind::Vkitti),
        root: RootOptions {
            segments: SegmentArgs {
                segments: Some(vec![0.05, 0.1]),
            },
            ..RootOptions::default()
        },
        force: Default::default(),
        quiet: true,
    };
    let e = run_demo(&args).unwrap();
    let names: Vec<&str> = e.variants.iter().map(|v| v.name()).collect();
    assert_eq!(
        names,
        [
            "without CAT",
            "affine",
            "float CAT",
            "int8 CAT",
            "int8 CAT + affine"
        ]
    );
    let [vo, reloc] = check_tables(&args.out, &names);
    let want = [row("Scene05", "overcast"), row("Scene05", "global")];
    assert_eq!(vo, want);
    assert_eq!(reloc, want);
    for f in [
        "report.md",
        "Scene05_cat_panel.png",
        "Scene05_vo_global_top.png",
        "Scene05_reloc_overcast_trans.png",
        "Scene05_reloc_global_rot.png",
    ] {
        assert!(args.out.join(f).is_file(), "{f} missing");
    }
    assert!(!args.data.exists(), "nothing rendered");
    let report = read(&args.out.join("report.md"));
    assert!(
        report.contains("(vkitti)") && report.contains("over 0.05, 0.1 m"),
        "{report}"
    );
    assert!(
        report.contains("![](Scene05_vo_global_top.png)"),
        "{report}"
    );
    std::fs::remove_dir_all(&tmp).unwrap();
}
