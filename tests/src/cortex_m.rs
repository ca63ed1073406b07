//! The Cortex-M kernel programs (`cat-int8/m7` on a Cortex-M7, `cat-int8/m55` on a
//! Cortex-M55): building one, running it in QEMU, and reading its output lines (listed in
//! the program's `main.rs`) into checks and the instructions-by-layer-type table.

use crate::qemu;
use crate::workspace;
use std::collections::BTreeMap;
use std::process::Command;

/// One `stage` line: backend, layer type, MACs, normalisation and convolution instructions.
#[derive(Clone, Debug, PartialEq)]
pub struct Stage {
    /// The backend's name.
    pub backend: String,
    /// The layer type.
    pub kind: &'static str,
    /// Multiply-accumulates of the convolution.
    pub macs: f64,
    /// Instructions of the normalisation before it.
    pub norm: f64,
    /// Instructions of the convolution.
    pub conv: f64,
}

/// The layer types of the table, in its order.
pub const KINDS: [&str; 4] = [
    "conv 4x4 s2",
    "innermost conv",
    "innermost transposed conv",
    "transposed conv 4x4 s2",
];

/// Parses a `stage` line.
///
/// # Panics
/// On a line that is not one.
pub fn parse_stage(line: &str) -> Stage {
    // stage <backend> <s> <Down|Up> <c>x<h>x<w> -> <c>x<h>x<w> k<kh>x<kw> macs <n> norm <i> conv <i>
    let f: Vec<&str> = line.split_whitespace().collect();
    assert_eq!(f.len(), 14, "{line}");
    let kind = match (f[3], f[7]) {
        ("Down", "k4x4") => KINDS[0],
        ("Down", _) => KINDS[1],
        ("Up", "k4x4") => KINDS[3],
        ("Up", _) => KINDS[2],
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

/// Builds the program in `cat-int8/<program>` (its `.cargo/config.toml` picks the target)
/// and runs its image `target/<target>/release/cat-int8-<program>` in QEMU with the
/// `machine` arguments; returns its output.
///
/// # Panics
/// If the build fails or the program reports a failure.
pub fn build_and_run(program: &str, target: &str, machine: &[&str]) -> String {
    let dir = workspace().join("cat-int8").join(program);
    let status = Command::new(env!("CARGO"))
        .args(["build", "--release", "--quiet"])
        .current_dir(&dir)
        .status()
        .expect("cargo runs");
    assert!(status.success(), "cat-int8/{program} build failed");
    let elf = workspace().join(format!("target/{target}/release/cat-int8-{program}"));
    let (ok, out) = qemu::run_on(machine, &elf, &dir, None);
    let out = String::from_utf8_lossy(&out).into_owned();
    assert!(ok, "cat-int8-{program} failed:\n{out}");
    out
}

/// Checks that the program's output has every `ok` line for `checked` (the backends run
/// on the conformance layers) and `all` (those run on the micro model), and `done`;
/// prints the instructions by layer type of each of `all` and returns the whole
/// inference's instructions and multiply-accumulates per backend.
///
/// # Panics
/// On a missing line.
pub fn report(
    out: &str,
    core: &str,
    checked: &[&str],
    all: &[&str],
) -> BTreeMap<String, (f64, f64)> {
    let has = |prefix: &str| {
        out.lines()
            .any(|l| l.starts_with(prefix) && l.ends_with("ok"))
    };
    assert!(
        has("instructions "),
        "no `instructions ... ok` line:\n{out}"
    );
    for b in checked {
        assert!(
            has(&format!("conformance {b} ")),
            "no conformance line for {b}:\n{out}"
        );
    }
    for b in all {
        assert!(has(&format!("model {b} ")), "no model line for {b}:\n{out}");
    }
    assert!(out.lines().any(|l| l == "done"), "{out}");
    let stages: Vec<Stage> = out
        .lines()
        .filter(|l| l.starts_with("stage "))
        .map(parse_stage)
        .collect();
    // total <backend> <instructions> instructions <macs> macs
    let totals: BTreeMap<String, (f64, f64)> = out
        .lines()
        .filter_map(|l| l.strip_prefix("total "))
        .map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            let number = |i: usize| -> f64 { f[i].parse().expect("a count") };
            (f[0].to_string(), (number(1), number(3)))
        })
        .collect();
    let stack: BTreeMap<&str, &str> = out
        .lines()
        .filter_map(|l| l.strip_prefix("stack "))
        .filter_map(|l| l.split_once(' '))
        .collect();
    assert_eq!(totals.len(), all.len(), "{out}");
    assert_eq!(stack.len(), all.len(), "{out}");
    println!(
        "micro CAT on the {core} (QEMU -icount), M instructions per frame (instructions per MAC):"
    );
    let row = |label: &str, cells: Vec<String>| {
        let cells: String = cells.iter().map(|c| format!("{c:>18}")).collect();
        println!("{label:<28}{cells}");
    };
    row("layer type", all.iter().map(|b| b.to_string()).collect());
    for kind in KINDS {
        row(
            kind,
            all.iter()
                .map(|b| {
                    let chosen = stages.iter().filter(|s| s.backend == *b && s.kind == kind);
                    let (i, m) = chosen.fold((0.0, 0.0), |(i, m), s| (i + s.conv, m + s.macs));
                    format!("{:.2} ({:.2})", i / 1e6, i / m)
                })
                .collect(),
        );
    }
    row(
        "instance norm + activation",
        all.iter()
            .map(|b| {
                let n: f64 = stages
                    .iter()
                    .filter(|s| s.backend == *b)
                    .map(|s| s.norm)
                    .sum();
                format!("{:.2}", n / 1e6)
            })
            .collect(),
    );
    row(
        "whole inference",
        all.iter()
            .map(|b| {
                let (i, m) = totals[*b];
                format!("{:.2} ({:.2})", i / 1e6, i / m)
            })
            .collect(),
    );
    row(
        "stack used (bytes)",
        all.iter().map(|b| stack[*b].to_string()).collect(),
    );
    totals
}
