//! The output rule of every command that writes (`host_sim::runs::output`): never into
//! what it reads, never into a folder of others' files without `--force`, nothing deleted,
//! and nothing written for a run that cannot be evaluated.

use clap::Parser;
use host_sim::commands::{run, Cli};
use host_sim::data::synth::{ensure_rendered, synthesize, Condition, SynthConfig, RENDER_MARKER};
use std::path::{Path, PathBuf};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("host-sim-rule-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs the command line `args`; the error's text.
fn host_sim(args: &[&str]) -> Result<(), String> {
    let mut argv = vec!["host-sim"];
    argv.extend_from_slice(args);
    let cli = Cli::try_parse_from(argv).map_err(|e| e.to_string())?;
    run(&cli.command).map_err(|e| e.to_string())
}

/// A small rendered sequence: `root/scene_00/static`.
fn sequence(root: &Path) -> PathBuf {
    synthesize(&SynthConfig {
        out: root.to_path_buf(),
        scenes: 1,
        frames: 8,
        width: 128,
        height: 96,
        conditions: vec![Condition::parse("static").unwrap()],
        quiet: true,
        ..SynthConfig::default()
    })
    .unwrap();
    root.join("scene_00/static")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn vo_and_reloc_never_write_into_the_dataset_they_read() {
    let root = tmp("dataset");
    let d = sequence(&root);
    let gt = std::fs::read(d.join("groundtruth.txt")).unwrap();
    let args = ["--dataset", s(&d), "--size", "128x96", "--quiet"];
    for out in [d.clone(), d.join("results"), root.clone()] {
        for force in [false, true] {
            let mut a = vec!["vo", "--out", s(&out)];
            a.extend_from_slice(&args);
            if force {
                a.push("--force");
            }
            let e = host_sim(&a).unwrap_err();
            assert!(e.contains("which host-sim vo reads"), "{e}");
        }
    }
    let mut a = vec!["reloc", "--map", "m.bin", "--out", s(&d)];
    a.extend_from_slice(&args);
    let e = host_sim(&a).unwrap_err();
    assert!(e.contains("which host-sim reloc reads"), "{e}");
    assert_eq!(std::fs::read(d.join("groundtruth.txt")).unwrap(), gt);
    assert!(!d.join("results").exists() && !d.join(".host-sim-vo").exists());
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn a_folder_of_others_files_needs_force_and_keeps_them() {
    let root = tmp("others");
    let d = sequence(&root.join("data"));
    let out = root.join("mine");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("notes.txt"), "keep me").unwrap();
    std::fs::write(out.join("groundtruth.txt"), "my own ground truth").unwrap();
    let vo = |force: bool| {
        let mut a = vec!["vo", "--dataset", s(&d), "--size", "128x96", "--quiet"];
        a.extend_from_slice(&["--out", s(&out)]);
        if force {
            a.push("--force");
        }
        host_sim(&a)
    };
    let e = vo(false).unwrap_err();
    assert!(e.contains("not empty") && e.contains("--force"), "{e}");
    assert_eq!(
        std::fs::read_to_string(out.join("groundtruth.txt")).unwrap(),
        "my own ground truth"
    );
    vo(true).unwrap();
    assert_eq!(
        std::fs::read_to_string(out.join("notes.txt")).unwrap(),
        "keep me"
    );
    assert!(out.join("trajectory.txt").is_file() && out.join(".host-sim-vo").is_file());
    // Marked now: the same command writes again without --force; another one does not.
    vo(false).unwrap();
    let e = host_sim(&[
        "reloc",
        "--dataset",
        s(&d),
        "--map",
        "m.bin",
        "--out",
        s(&out),
        "--quiet",
    ])
    .unwrap_err();
    assert!(e.contains("not written by host-sim reloc"), "{e}");
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn synth_does_not_overwrite_a_dataset_root() {
    // A KITTI root of someone else's: `synth --layout kitti` would write poses/00.txt.
    let root = tmp("kitti");
    std::fs::create_dir_all(root.join("poses")).unwrap();
    std::fs::write(root.join("poses/00.txt"), "the real poses").unwrap();
    for layout in ["kitti", "vkitti", "tum"] {
        let e = host_sim(&[
            "synth",
            "--out",
            s(&root),
            "--layout",
            layout,
            "--scenes",
            "1",
            "--frames",
            "2",
            "--size",
            "32x24",
            "--quiet",
        ])
        .unwrap_err();
        assert!(e.contains("not written by host-sim synth"), "{e}");
    }
    assert_eq!(
        std::fs::read_to_string(root.join("poses/00.txt")).unwrap(),
        "the real poses"
    );
    assert!(!root.join("sequences").exists());
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn files_are_replaced_only_when_of_the_commands_kind() {
    let root = tmp("files");
    let d = sequence(&root.join("data"));
    let report = root.join("report.json");
    std::fs::write(&report, "{\"mine\": 1}").unwrap();
    let gt = d.join("groundtruth.txt");
    let est = root.join("est.txt");
    std::fs::copy(&gt, &est).unwrap();
    let eval = |json: &Path, force: bool| {
        let mut a = vec!["eval", "--gt", s(&gt), "--est", s(&est), "--json", s(json)];
        if force {
            a.push("--force");
        }
        host_sim(&a)
    };
    let e = eval(&report, false).unwrap_err();
    assert!(e.contains("not a file host-sim eval writes"), "{e}");
    assert_eq!(std::fs::read_to_string(&report).unwrap(), "{\"mine\": 1}");
    // Onto the ground truth it reads: refused, --force or not.
    let before = std::fs::read(&gt).unwrap();
    let e = eval(&gt, true).unwrap_err();
    assert!(e.contains("which host-sim eval reads"), "{e}");
    assert_eq!(std::fs::read(&gt).unwrap(), before);
    // Its own report is replaced without --force.
    let fresh = root.join("fresh.json");
    eval(&fresh, false).unwrap();
    eval(&fresh, false).unwrap();
    // map --out over a file that is not a map.
    let e = host_sim(&[
        "map",
        "--dataset",
        s(&d),
        "--size",
        "128x96",
        "--out",
        s(&report),
        "--quiet",
    ])
    .unwrap_err();
    assert!(e.contains("not a file host-sim map writes"), "{e}");
    assert_eq!(std::fs::read_to_string(&report).unwrap(), "{\"mine\": 1}");
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn tables_and_demo_refuse_outputs_inside_what_they_read() {
    let root = tmp("tables");
    sequence(&root.join("data"));
    let data = root.join("data");
    let inside = data.join("tables");
    for command in ["tables", "demo"] {
        let e = host_sim(&[
            command,
            "--dataset-root",
            s(&data),
            "--kind",
            "ethl",
            "--out",
            s(&inside),
            "--quiet",
        ])
        .unwrap_err();
        assert!(
            e.contains(&format!("which host-sim {command} reads")),
            "{e}"
        );
    }
    assert!(!inside.exists());
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn a_run_without_ground_truth_writes_nothing() {
    let root = tmp("nogt");
    let d = sequence(&root.join("data"));
    std::fs::remove_file(d.join("groundtruth.txt")).unwrap();
    let out = root.join("run");
    let e = host_sim(&[
        "vo",
        "--dataset",
        s(&d),
        "--size",
        "128x96",
        "--out",
        s(&out),
        "--quiet",
    ])
    .unwrap_err();
    assert!(e.contains("no ground truth"), "{e}");
    assert!(!out.exists(), "nothing written");
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn the_render_cache_marker_is_written_only_after_a_complete_render() {
    let root = tmp("cache");
    let scene = ensure_rendered(&root, 3, 1, 4, (32, 24), false, true).unwrap();
    let marker = scene.join(RENDER_MARKER);
    assert!(marker.is_file());
    // A render of other parameters that fails half-way (a folder where a frame file of
    // the `global` condition goes) must not leave the old marker claiming a complete one.
    let frame = scene
        .join("global/rgb")
        .join(host_sim::data::synth::frame_file_name(5));
    std::fs::create_dir_all(&frame).unwrap();
    assert!(ensure_rendered(&root, 3, 1, 8, (32, 24), false, true).is_err());
    assert!(
        !marker.exists(),
        "a crashed render left {}",
        marker.display()
    );
    std::fs::remove_dir_all(&frame).unwrap();
    ensure_rendered(&root, 3, 1, 8, (32, 24), false, true).unwrap();
    assert!(marker.is_file());
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn bad_synth_options_leave_no_folder_behind() {
    let root = tmp("synth-options");
    let out = root.join("new");
    for bad in [["--frames", "0"], ["--scenes", "0"]] {
        let e = host_sim(&["synth", "--out", s(&out), bad[0], bad[1], "--quiet"]).unwrap_err();
        assert!(e.contains("at least 1"), "{e}");
        assert!(!out.exists(), "{bad:?} left {}", out.display());
    }
    std::fs::remove_dir_all(&root).unwrap();
}
