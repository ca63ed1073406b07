//! The command line as a whole: one option name per concept (`--cat` for a CAT model on
//! every command that takes one, `--affine` for the affine estimation, with or without
//! it), value enums for closed sets, and help texts that say
//! what the shipped model's card and training state say.

use clap::{CommandFactory, Parser};
use host_sim::commands::{Cli, Command};
use host_sim::pipeline::cat::shipped;
use std::path::Path;

fn parse(args: &[&str]) -> Result<Command, clap::Error> {
    let mut argv = vec!["host-sim"];
    argv.extend_from_slice(args);
    Cli::try_parse_from(argv).map(|c| c.command)
}

fn workspace_file(rel: &str) -> String {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(rel);
    std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn every_command_that_takes_a_model_calls_it_cat() {
    let seq = ["--dataset", "d"];
    for cmd in [
        vec!["vo", "--out", "o"],
        vec!["map", "--out", "m"],
        vec!["reloc", "--map", "m", "--out", "o"],
    ] {
        let mut with_cat = cmd.clone();
        with_cat.extend(seq);
        with_cat.extend(["--cat", "models/micro"]);
        assert!(parse(&with_cat).is_ok(), "{with_cat:?}");
        let mut with_affine = cmd.clone();
        with_affine.extend(seq);
        with_affine.push("--affine");
        assert!(parse(&with_affine).is_ok(), "{with_affine:?}");
        // Together: the CAT with the affine estimation on its output.
        with_cat.push("--affine");
        let variant = match parse(&with_cat) {
            Ok(Command::Vo(v)) => v.track.variant,
            Ok(Command::Map(m)) => m.track.variant,
            Ok(Command::Reloc(r)) => r.track.variant,
            other => panic!("{with_cat:?}: {other:?}"),
        };
        assert!(variant.affine && variant.cat.is_some(), "{with_cat:?}");
        let mut with_model = cmd.clone();
        with_model.extend(seq);
        with_model.extend(["--model", "models/micro"]);
        assert!(parse(&with_model).is_err(), "{with_model:?}");
    }
    for args in [
        vec!["demo", "--cat", "m"],
        vec![
            "tables",
            "--dataset-root",
            "r",
            "--kind",
            "ethl",
            "--out",
            "o",
            "--cat",
            "m",
        ],
        vec!["cat", "--cat", "m", "--in", "i", "--out", "o"],
        vec!["study", "quant", "--cat", "m"],
        vec![
            "quantize", "--cat", "m.catf", "--calib", "c", "--out", "m.cat8",
        ],
    ] {
        assert!(parse(&args).is_ok(), "{args:?}");
        let renamed: Vec<&str> = args
            .iter()
            .map(|a| if *a == "--cat" { "--model" } else { a })
            .collect();
        assert!(parse(&renamed).is_err(), "{renamed:?}");
    }
}

#[test]
fn closed_sets_are_value_enums_and_values_are_parsed_up_front() {
    let tables = |kind: &str| {
        parse(&[
            "tables",
            "--dataset-root",
            "r",
            "--kind",
            kind,
            "--out",
            "o",
        ])
    };
    for kind in ["ethl", "vkitti", "kitti"] {
        assert!(tables(kind).is_ok(), "{kind}");
    }
    // A TUM folder is one sequence, not a root of sequences.
    for kind in ["tum", "kiti"] {
        let e = tables(kind).unwrap_err().to_string();
        assert!(e.contains("ethl") && e.contains("vkitti"), "{kind}: {e}");
    }
    let quantize = |bits: &str| {
        parse(&[
            "quantize",
            "--cat",
            "m.catf",
            "--calib",
            "c",
            "--out",
            "o",
            "--weight-bits",
            bits,
        ])
    };
    for bits in ["8", "6", "4"] {
        assert!(quantize(bits).is_ok(), "{bits}");
    }
    assert!(quantize("5").is_err());
    // Sizes, cameras and condition lists fail when the command line is read.
    let e = parse(&["vo", "--dataset", "d", "--out", "o", "--size", "0x5"])
        .unwrap_err()
        .to_string();
    assert!(e.contains("sides must be positive"), "{e}");
    let e = parse(&["vo", "--dataset", "d", "--out", "o", "--camera", "1,2"])
        .unwrap_err()
        .to_string();
    assert!(e.contains("--camera"), "{e}");
    let e = parse(&["synth", "--out", "o", "--conditions", "static,noon"])
        .unwrap_err()
        .to_string();
    assert!(e.contains("unknown condition \"noon\""), "{e}");
}

/// The help of option `arg` of subcommand `path`.
fn help(path: &[&str], arg: &str) -> String {
    let mut cmd = Cli::command();
    cmd.build();
    let mut c = &cmd;
    for p in path {
        c = c.find_subcommand(p).unwrap();
    }
    let h = c
        .get_arguments()
        .find(|a| a.get_id() == arg)
        .and_then(|a| a.get_help())
        .map(|h| h.to_string());
    h.unwrap_or_else(|| panic!("{path:?} --{arg} has no help"))
}

#[test]
fn help_texts_say_what_the_model_card_says() {
    // The facts, against the training run's own record...
    let state: serde_json::Value =
        serde_json::from_str(&workspace_file("models/micro/state.json")).unwrap();
    let scene = |n: usize| format!("scene_{n:02}");
    let trained: Vec<String> = state["train_scenes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap().to_string())
        .collect();
    let want: Vec<String> = shipped::TRAIN_SCENES.iter().map(|&n| scene(n)).collect();
    assert_eq!(trained, want);
    assert_eq!(
        state["val_scene"],
        scene(shipped::VALIDATION_SCENE).as_str()
    );
    assert!(!trained.contains(&scene(shipped::HELD_OUT_SCENE)));
    // The demo's scenes are none the model saw in training, validation or calibration.
    for &s in &shipped::DEMO_SCENES {
        assert!(shipped::held_out(shipped::SEED, s), "scene {s}");
        assert!(!trained.contains(&scene(s)) && state["val_scene"] != scene(s).as_str());
        assert!(!shipped::CALIB_SCENES.contains(&s));
    }
    assert!(shipped::held_out(shipped::SEED + 1, 0) && !shipped::held_out(shipped::SEED, 0));
    // ... and against the card.
    let card = workspace_file("models/micro/README.md");
    for line in [
        format!("every scene but `{}`", scene(shipped::HELD_OUT_SCENE)),
        format!(
            "validated on the held-out `{}`",
            scene(shipped::VALIDATION_SCENE)
        ),
        format!(
            "Calibrated on the training scenes {} to {}",
            shipped::CALIB_SCENES[0],
            shipped::CALIB_SCENES[shipped::CALIB_SCENES.len() - 1]
        ),
        format!("--seed {}", shipped::SEED),
    ] {
        assert!(card.contains(&line), "the model card does not say {line:?}");
    }
    // The help texts are made from the facts.
    for (path, arg) in [
        (&["demo"][..], "scenes"),
        (&["study", "quant"][..], "scene"),
    ] {
        let h = help(path, arg);
        assert!(
            h.contains("0-2, 4, 6-10")
                && h.contains(&format!("never saw scene {}", shipped::HELD_OUT_SCENE))
                && h.contains(&format!("validated on scene {}", shipped::VALIDATION_SCENE)),
            "{path:?} --{arg}: {h}"
        );
    }
    let h = help(&["study", "quant"], "calib_scenes");
    assert!(h.contains("scenes 0-2"), "{h}");
}
