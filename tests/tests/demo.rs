//! End to end: a shortened `host-sim demo` (two held-out scenes, few frames, small render)
//! writes the report, the tables parse with a row per scene and condition plus the mean and
//! worst rows, every run has its files (lost frames checked against ground truth), and the
//! canonical condition tracks.

use host_sim::commands::demo::{run_demo, DemoArgs};
use host_sim::data::synth::DEMO_CONDITIONS as CONDITIONS;
use host_sim::report::tables::METRICS;
use std::path::Path;
use tests::workspace;

/// A quiet demo of the shipped model on `scenes` of seed 1, rendered and written under
/// `tmp`.
fn demo_args(
    tmp: &Path,
    scenes: Vec<usize>,
    frames: usize,
    render_size: (usize, usize),
    size: Option<(usize, usize)>,
) -> DemoArgs {
    DemoArgs {
        data: tmp.join("data"),
        out: tmp.join("out"),
        cat: workspace().join("models/micro"),
        scenes,
        seed: 1,
        frames,
        render_size,
        size,
        tracker: Default::default(),
        dataset_root: None,
        kind: None,
        root: Default::default(),
        force: Default::default(),
        quiet: true,
    }
}

#[test]
fn short_demo_writes_a_parseable_report() {
    let tmp = std::env::temp_dir().join(format!("cat-demo-{}", std::process::id()));
    let args = demo_args(&tmp, vec![5, 11], 20, (160, 120), None);
    let result = run_demo(&args).unwrap();
    for f in [
        "report.md",
        "table1_vo.md",
        "table1_vo.csv",
        "table2_reloc.md",
        "table2_reloc.csv",
        "scene_05_cat_panel.png",
        "scene_11_vo_global_top.png",
        "scene_05_reloc_static_trans.png",
    ] {
        assert!(args.out.join(f).is_file(), "{f} missing");
    }
    // Every CSV row: sequence, condition, metric, then one number (or empty for n/a) per
    // variant; a row per scene, the mean and the worst.
    for table in ["table1_vo.csv", "table2_reloc.csv"] {
        let text = std::fs::read_to_string(args.out.join(table)).unwrap();
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        assert_eq!(
            header.len(),
            3 + result.variants.len(),
            "{table}: {header:?}"
        );
        let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
        assert_eq!(rows.len(), 4 * METRICS.len() * CONDITIONS.len(), "{table}");
        for r in &rows {
            assert_eq!(r.len(), header.len(), "{table}: {r:?}");
            for v in &r[3..] {
                assert!(v.is_empty() || v.parse::<f64>().is_ok(), "{table}: {v:?}");
            }
        }
        for seq in ["scene_05", "scene_11", "worst"] {
            let static_tracked = rows
                .iter()
                .find(|r| r[0] == seq && r[1] == "static" && r[2] == "tracked_before_loss_percent")
                .unwrap();
            let plain: f64 = static_tracked[3].parse().unwrap();
            assert!(
                plain > 90.0,
                "{table}: {seq}: canonical condition tracked only {plain} %"
            );
        }
    }
    // The Markdown tables have the same shape.
    let md = std::fs::read_to_string(args.out.join("table1_vo.md")).unwrap();
    let rows = md
        .lines()
        .filter(|l| l.starts_with("| ") && !l.starts_with("| sequence"))
        .count();
    assert_eq!(rows, 4 * CONDITIONS.len());
    // Each run: the ground-truth check covers the lost frames, which are listed; the
    // keyframes are written; the columns ran at their own sizes.
    let runs = args.out.join("runs/scene_05");
    for (variant, size) in [
        ("plain", [256, 192]),
        ("cat-int8", [128, 96]),
        ("cat-int8-affine", [128, 96]),
    ] {
        let dir = runs.join(variant).join("flashlight/reloc");
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json")).unwrap())
                .unwrap();
        assert!(
            json["metrics"]["gt_check"]["lost_within"].is_u64(),
            "{json}"
        );
        let lost = json["lost_frames"].as_array().unwrap().len() as u64;
        assert_eq!(
            lost,
            json["metrics"]["frames_total"].as_u64().unwrap()
                - json["metrics"]["frames_tracked"].as_u64().unwrap()
        );
        assert_eq!(json["size"], serde_json::json!(size), "{variant}");
        assert!(dir.join("keyframes.txt").is_file());
    }
    // Column `name` of a run's `frames.csv` (`run`: "vo" or "reloc").
    let run_column = |variant: &str, cond: &str, run: &str, name: &str| -> Vec<f64> {
        let csv =
            std::fs::read_to_string(runs.join(variant).join(cond).join(run).join("frames.csv"))
                .unwrap();
        let mut lines = csv.lines();
        let k = lines
            .next()
            .unwrap()
            .split(',')
            .position(|c| c == name)
            .unwrap();
        lines
            .map(|l| l.split(',').nth(k).unwrap().parse().unwrap())
            .collect()
    };
    let column = |variant: &str, cond: &str, name: &str| run_column(variant, cond, "vo", name);
    // The int8 CAT's column with the affine estimation estimates a gain; the one without
    // keeps it at 1.
    assert!(column("cat-int8", "global", "gain")
        .iter()
        .all(|&g| g == 1.0));
    assert!(column("cat-int8-affine", "global", "gain")
        .iter()
        .any(|&g| g != 1.0));
    // A CAT's poses are refined on the frames in the canonical light, the frames' own
    // never (they are the tracked image), and metrics.json counts the refined frames.
    assert!(column("plain", "static", "refined")
        .iter()
        .all(|&r| r == 0.0));
    let refined = column("cat-int8", "static", "refined");
    let count = refined.iter().filter(|&&r| r == 1.0).count();
    assert!(
        2 * count > refined.len(),
        "{count} of {} refined",
        refined.len()
    );
    let json: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(runs.join("cat-int8/static/vo/metrics.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(json["refined_frames"], serde_json::json!(count));
    // Relocalization too, against the raw-image points the map kept.
    let refined = run_column("cat-int8", "static", "reloc", "refined");
    let count = refined.iter().filter(|&&r| r == 1.0).count();
    assert!(
        2 * count > refined.len(),
        "relocalization: {count} of {} refined",
        refined.len()
    );
    assert!(run_column("plain", "static", "reloc", "refined")
        .iter()
        .all(|&r| r == 0.0));
    let report = std::fs::read_to_string(args.out.join("report.md")).unwrap();
    for want in [
        "## Verdicts",
        "worst sequence",
        "Beside the paper (different data)",
        "paper: with CAT",
        "Step durations: render scene_05",
        "without CAT at 256x192",
        "relocalization, int8 CAT + affine, `global`",
    ] {
        assert!(report.contains(want), "{want}: {report}");
    }
    std::fs::remove_dir_all(&tmp).unwrap();
}

/// `--size 256x192` with the 128x96 model: every column runs at 256x192 (the CAT's output
/// carried up by the guided filter), the report says so, and the canonical condition
/// tracks through the CAT.
#[test]
fn a_demo_at_twice_the_models_size_carries_the_cat_up() {
    let tmp = std::env::temp_dir().join(format!("cat-demo-2x-{}", std::process::id()));
    let args = demo_args(&tmp, vec![5], 12, (256, 192), Some((256, 192)));
    run_demo(&args).unwrap();
    let run = args.out.join("runs/cat-int8/static/vo");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(json["size"], serde_json::json!([256, 192]), "{json}");
    assert_eq!(
        json["metrics"]["frames_tracked"], json["metrics"]["frames_total"],
        "{json}"
    );
    let report = std::fs::read_to_string(args.out.join("report.md")).unwrap();
    assert!(
        report.contains("carried up to the working size by a guided filter"),
        "{report}"
    );
    assert!(
        !report.contains("int8 CAT: the board's pipeline"),
        "{report}"
    );
    std::fs::remove_dir_all(&tmp).unwrap();
}
