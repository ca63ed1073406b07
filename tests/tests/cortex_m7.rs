//! cat-int8's kernels on a Cortex-M7: builds `cat-int8/m7` and runs it in QEMU
//! (`mps2-an500`, `-icount shift=0`). On the target it checks the DSP backend's inline
//! assembly against the instructions' portable definitions, every optimised backend against
//! the reference on random layers and on the shipped micro model (bytes and saturation
//! counts), and counts the instructions of each layer of one micro inference per backend
//! and the stack it used; this test requires every check to pass and prints the instruction
//! counts by layer type.
//!
//! Needs `qemu-system-arm` and the `thumbv7em-none-eabihf` target, like `firmware.rs`.

use std::collections::BTreeMap;
use std::process::Command;
use tests::qemu::{available, run};
use tests::workspace;

/// One `stage` line: backend, layer type, MACs, normalisation and convolution instructions.
struct Stage {
    backend: String,
    kind: &'static str,
    macs: f64,
    norm: f64,
    conv: f64,
}

fn parse_stage(line: &str) -> Stage {
    // stage <backend> <s> <Down|Up> <c>x<h>x<w> -> <c>x<h>x<w> k<kh>x<kw> macs <n> norm <i> conv <i>
    let f: Vec<&str> = line.split_whitespace().collect();
    assert_eq!(f.len(), 14, "{line}");
    let kind = match (f[3], f[7]) {
        ("Down", "k4x4") => "conv 4x4 s2",
        ("Down", _) => "innermost conv",
        ("Up", "k4x4") => "transposed conv 4x4 s2",
        ("Up", _) => "innermost transposed conv",
        _ => panic!("unknown stage: {line}"),
    };
    let number = |i: usize| -> f64 { f[i].parse().unwrap_or_else(|_| panic!("{line}")) };
    Stage {
        backend: f[1].to_string(),
        kind,
        macs: number(9),
        norm: number(11),
        conv: number(13),
    }
}

#[test]
fn dsp_kernels_on_cortex_m7_match_the_reference() {
    if !available() {
        return;
    }
    let dir = workspace().join("cat-int8/m7");
    let status = Command::new(env!("CARGO"))
        .args(["build", "--release", "--quiet"])
        .current_dir(&dir)
        .status()
        .expect("cargo runs");
    assert!(status.success(), "cat-int8/m7 build failed");
    let elf = workspace().join("target/thumbv7em-none-eabihf/release/cat-int8-m7");
    let (ok, out) = run(&elf, &dir);
    assert!(ok, "cat-int8-m7 failed on the Cortex-M7:\n{out}");
    let has = |prefix: &str| {
        out.lines()
            .any(|l| l.starts_with(prefix) && l.ends_with("ok"))
    };
    for line in [
        "instructions ",
        "conformance fast ",
        "conformance dsp ",
        "model reference ",
        "model fast ",
        "model dsp ",
    ] {
        assert!(has(line), "no `{line}... ok` line:\n{out}");
    }
    assert!(out.lines().any(|l| l == "done"), "{out}");

    // Instructions by layer type, per backend.
    let stages: Vec<Stage> = out
        .lines()
        .filter(|l| l.starts_with("stage "))
        .map(parse_stage)
        .collect();
    let totals: BTreeMap<String, f64> = out
        .lines()
        .filter_map(|l| l.strip_prefix("total "))
        .map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            (f[0].to_string(), f[1].parse().expect("instruction count"))
        })
        .collect();
    assert_eq!(totals.len(), 3, "{out}");
    let kinds = [
        "conv 4x4 s2",
        "innermost conv",
        "innermost transposed conv",
        "transposed conv 4x4 s2",
    ];
    println!("micro CAT on the Cortex-M7 (QEMU -icount), M instructions per frame (instructions per MAC):");
    println!(
        "{:<28}{:>18}{:>18}{:>18}",
        "layer type", "reference", "fast", "dsp"
    );
    let cell = |backend: &str, pick: &dyn Fn(&Stage) -> bool, per_mac: bool| {
        let chosen = stages.iter().filter(|s| s.backend == backend && pick(s));
        let (instructions, macs) = chosen.fold((0.0, 0.0), |(i, m), s| (i + s.conv, m + s.macs));
        if per_mac {
            format!("{:.2} ({:.2})", instructions / 1e6, instructions / macs)
        } else {
            format!("{:.2}", instructions / 1e6)
        }
    };
    for kind in kinds {
        let row: Vec<String> = ["reference", "fast", "dsp"]
            .iter()
            .map(|b| cell(b, &|s: &Stage| s.kind == kind, true))
            .collect();
        println!("{kind:<28}{:>18}{:>18}{:>18}", row[0], row[1], row[2]);
    }
    let norms: Vec<f64> = ["reference", "fast", "dsp"]
        .iter()
        .map(|b| {
            stages
                .iter()
                .filter(|s| s.backend == *b)
                .map(|s| s.norm)
                .sum()
        })
        .collect();
    println!(
        "{:<28}{:>18.2}{:>18.2}{:>18.2}",
        "instance norm + activation",
        norms[0] / 1e6,
        norms[1] / 1e6,
        norms[2] / 1e6
    );
    let total = |b: &str| totals[b] / 1e6;
    let stack: BTreeMap<&str, &str> = out
        .lines()
        .filter_map(|l| l.strip_prefix("stack "))
        .filter_map(|l| l.split_once(' '))
        .collect();
    assert_eq!(stack.len(), 3, "{out}");
    println!(
        "{:<28}{:>18.2}{:>18.2}{:>18.2}",
        "whole inference",
        total("reference"),
        total("fast"),
        total("dsp")
    );
    println!(
        "{:<28}{:>18}{:>18}{:>18}",
        "stack used (bytes)", stack["reference"], stack["fast"], stack["dsp"]
    );
    println!(
        "dsp: {:.2} M instructions per frame, {:.1}x fewer than reference, {:.1} CAT frames/s at 480 MHz and 1 instruction/cycle",
        total("dsp"),
        total("reference") / total("dsp"),
        480.0 / total("dsp")
    );
}
