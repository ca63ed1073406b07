//! `host-sim eval` end to end: files in a temporary folder, the real binary, its JSON.

use host_sim::data::trajectory::{write_tum, Stamped};
use host_sim::Pose;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// A fresh temporary folder for one test.
fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("host-sim-eval-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// `n` frames 1/64 m apart along z (exact in the files) at 20 Hz; the estimate is 2 % too long in every step.
fn write_pair(dir: &Path, n: usize, tracked: usize) -> (PathBuf, PathBuf) {
    let frame = |k: usize, scale: f64| Stamped {
        t: 100.0 + k as f64 * 0.05,
        pose: Pose::translation(0.0, 0.0, k as f64 / 64.0 * scale),
    };
    let gt: Vec<Stamped> = (0..n).map(|k| frame(k, 1.0)).collect();
    let est: Vec<Stamped> = (0..tracked).map(|k| frame(k, 1.02)).collect();
    let (gt_path, est_path) = (dir.join("gt.txt"), dir.join("est.txt"));
    write_tum(&gt_path, &gt).unwrap();
    write_tum(&est_path, &est).unwrap();
    (gt_path, est_path)
}

fn eval(args: &[&std::ffi::OsStr]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_host-sim"))
        .arg("eval")
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn eval_prints_and_writes_json() {
    let dir = temp_dir("json");
    let (gt, est) = write_pair(&dir, 200, 150);
    let json = dir.join("out.json");
    let out = eval(&[
        "--gt".as_ref(),
        gt.as_os_str(),
        "--est".as_ref(),
        est.as_os_str(),
        "--json".as_ref(),
        json.as_os_str(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("frames tracked      75.00 %"), "{stdout}");
    assert!(
        stdout.contains("trans. error        2.000 % of distance"),
        "{stdout}"
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    for key in [
        "frames_total",
        "frames_tracked",
        "tracked_percent",
        "est_poses",
        "est_unmatched",
        "path_length_m",
        "segment_lengths_m",
        "segments_used",
        "trans_err_percent",
        "rot_err_deg_per_m",
        "per_length",
        "ate_rmse_m",
        "ate_aligned_rmse_m",
        "rpe_delta",
        "rpe_pairs",
        "rpe_trans_rmse_m",
        "rpe_trans_mean_m",
        "rpe_rot_rmse_deg",
        "rpe_rot_mean_deg",
        "max_dt_s",
    ] {
        assert!(v.get(key).is_some(), "missing {key} in {v}");
    }
    assert_eq!(v["frames_total"], 200);
    assert_eq!(v["frames_tracked"], 150);
    assert_eq!(v["tracked_percent"], 75.0);
    assert!(
        (v["trans_err_percent"].as_f64().unwrap() - 2.0).abs() < 1e-4,
        "{v}"
    );
    let lengths: Vec<f64> = v["per_length"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l["length_m"].as_f64().unwrap())
        .collect();
    assert_eq!(lengths, [0.25, 0.5, 1.0, 2.0, 3.0]);
    // Tracked for 149 / 64 = 2.33 m: 22 segments of 2 m (128 steps), none of 3 m.
    assert_eq!(v["per_length"][3]["segments"], 22);
    assert_eq!(v["per_length"][4]["segments"], 0);
    assert!(v["per_length"][4]["trans_err_percent"].is_null());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn eval_without_segments_says_na_and_writes_null() {
    let dir = temp_dir("na");
    let (gt, est) = write_pair(&dir, 50, 50);
    let json = dir.join("out.json");
    let out = eval(&[
        "--gt".as_ref(),
        gt.as_os_str(),
        "--est".as_ref(),
        est.as_os_str(),
        "--segments".as_ref(),
        "25,50".as_ref(),
        "--json".as_ref(),
        json.as_os_str(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    assert!(stdout.contains("trans. error        n/a"), "{stdout}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!(
        v["trans_err_percent"].is_null() && v["rot_err_deg_per_m"].is_null(),
        "{v}"
    );
    assert_eq!(v["segment_lengths_m"], serde_json::json!([25.0, 50.0]));
    assert_eq!(v["tracked_percent"], 100.0);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn eval_errors_name_the_file() {
    let dir = temp_dir("errors");
    let (gt, est) = write_pair(&dir, 20, 20);
    let missing = dir.join("missing.txt");
    let stderr = |out: Output| {
        assert!(!out.status.success());
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let e = stderr(eval(&[
        "--gt".as_ref(),
        gt.as_os_str(),
        "--est".as_ref(),
        missing.as_os_str(),
    ]));
    assert!(e.contains("missing.txt"), "{e}");
    // Timestamps 10 s later than the ground truth's: nothing matches.
    let late = dir.join("late.txt");
    let text = std::fs::read_to_string(&est)
        .unwrap()
        .replace("\n10", "\n11");
    std::fs::write(&late, text).unwrap();
    let e = stderr(eval(&[
        "--gt".as_ref(),
        gt.as_os_str(),
        "--est".as_ref(),
        late.as_os_str(),
    ]));
    assert!(
        e.contains("late.txt") && e.contains("gt.txt") && e.contains("none of the"),
        "{e}"
    );
    let e = stderr(eval(&[
        "--gt".as_ref(),
        gt.as_os_str(),
        "--est".as_ref(),
        est.as_os_str(),
        "--segments".as_ref(),
        "1,-2".as_ref(),
    ]));
    assert!(e.contains("segment lengths must be positive"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}
