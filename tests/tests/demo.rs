//! End to end: a shortened `host-sim demo` (few frames, small render) writes the report,
//! the tables parse, every run has a row, and the canonical condition tracks.

use host_sim::commands::demo::{run_demo, DemoArgs};
use host_sim::data::synth::DEMO_CONDITIONS as CONDITIONS;
use tests::workspace;

#[test]
fn short_demo_writes_a_parseable_report() {
    let tmp = std::env::temp_dir().join(format!("cat-demo-{}", std::process::id()));
    let args = DemoArgs {
        data: tmp.join("data"),
        out: tmp.join("out"),
        cat: workspace().join("models/micro"),
        scene: 5,
        seed: 1,
        frames: 24,
        render_size: (160, 120),
        dataset_root: None,
        kind: None,
        root: Default::default(),
        quiet: true,
    };
    let result = run_demo(&args).unwrap();
    for f in [
        "report.md",
        "table1_vo.md",
        "table1_vo.csv",
        "table2_reloc.md",
        "table2_reloc.csv",
        "cat_panel.png",
        "vo_global_top.png",
        "reloc_static_trans.png",
    ] {
        assert!(args.out.join(f).is_file(), "{f} missing");
    }
    // Every CSV row: condition, metric, then one number (or empty for n/a) per variant.
    for table in ["table1_vo.csv", "table2_reloc.csv"] {
        let text = std::fs::read_to_string(args.out.join(table)).unwrap();
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        assert_eq!(
            header.len(),
            2 + result.variants.len(),
            "{table}: {header:?}"
        );
        let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
        assert_eq!(rows.len(), 3 * CONDITIONS.len(), "{table}");
        for r in &rows {
            assert_eq!(r.len(), header.len(), "{table}: {r:?}");
            for v in &r[2..] {
                assert!(v.is_empty() || v.parse::<f64>().is_ok(), "{table}: {v:?}");
            }
        }
        let static_tracked = rows
            .iter()
            .find(|r| r[0] == "static" && r[1] == "tracked_percent")
            .unwrap();
        let plain: f64 = static_tracked[2].parse().unwrap();
        assert!(
            plain > 90.0,
            "{table}: canonical condition tracked only {plain} %"
        );
    }
    // The Markdown tables have the same shape.
    let md = std::fs::read_to_string(args.out.join("table1_vo.md")).unwrap();
    let rows = md
        .lines()
        .filter(|l| l.starts_with("| ") && !l.starts_with("| condition"))
        .count();
    assert_eq!(rows, CONDITIONS.len());
    std::fs::remove_dir_all(&tmp).unwrap();
}
