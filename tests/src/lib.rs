//! Workspace-level integration tests live in `tests/tests/`; this library holds their shared helpers.
#![deny(missing_docs)]

use std::path::{Path, PathBuf};

/// The workspace root (where `models/` is).
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("the tests crate is inside the workspace")
        .to_path_buf()
}

pub mod cortex_m;

/// Running Cortex-M7 images in QEMU (`mps2-an500`, `-icount shift=0`: SysTick counts are
/// proportional to executed instructions), with semihosting for their input and output.
pub mod qemu {
    use std::path::Path;
    use std::process::Command;

    /// Whether `qemu-system-arm` is installed. Without it a test should say it is skipped,
    /// unless `CAT_REQUIRE_QEMU=1` (set by `scripts/test-all.sh`), which makes this panic.
    pub fn available() -> bool {
        let qemu = Command::new("qemu-system-arm")
            .arg("--version")
            .output()
            .is_ok();
        if !qemu {
            if std::env::var("CAT_REQUIRE_QEMU").as_deref() == Ok("1") {
                panic!("qemu-system-arm is required (CAT_REQUIRE_QEMU=1) but not installed");
            }
            println!("skipped: qemu-system-arm not installed (scripts/test-all.sh installs it)");
        }
        qemu
    }

    /// Runs the image `elf` in QEMU with `cwd` as the semihosting directory (at most 300 s);
    /// whether it exited with success, and the bytes it wrote to standard output. UART0
    /// (the firmware's autopilot link) goes to the file `uart0`, or nowhere, and the monitor
    /// nowhere, so that standard output carries only the semihosting log.
    pub fn run_bytes(elf: &Path, cwd: &Path, uart0: Option<&Path>) -> (bool, Vec<u8>) {
        run_on(
            &["-machine", "mps2-an500", "-cpu", "cortex-m7"],
            elf,
            cwd,
            uart0,
        )
    }

    /// [`run_bytes`] on another machine: `machine` are QEMU's `-machine` (and `-cpu`)
    /// arguments, for example `["-machine", "mps3-an547"]` (a Cortex-M55).
    pub fn run_on(
        machine: &[&str],
        elf: &Path,
        cwd: &Path,
        uart0: Option<&Path>,
    ) -> (bool, Vec<u8>) {
        let serial = uart0.map_or("null".into(), |p| format!("file:{}", p.display()));
        let out = Command::new("timeout")
            .args(["300", "qemu-system-arm"])
            .args(machine)
            .args(["-icount", "shift=0"])
            .args([
                "-nographic",
                "-monitor",
                "none",
                "-serial",
                &serial,
                "-semihosting-config",
                "enable=on,target=native",
                "-kernel",
            ])
            .arg(elf)
            .current_dir(cwd)
            .output()
            .expect("qemu runs");
        (out.status.success(), out.stdout)
    }

    /// [`run_bytes`] (UART0 discarded) with the output as text.
    pub fn run(elf: &Path, cwd: &Path) -> (bool, String) {
        let (ok, out) = run_bytes(elf, cwd, None);
        (ok, String::from_utf8_lossy(&out).into_owned())
    }
}

/// Building the firmware for a QEMU board, running it in QEMU and reading its defmt log.
pub mod firmware {
    use super::{qemu, workspace};
    use std::path::{Path, PathBuf};
    use std::process::Command;

    /// A QEMU board of the firmware: its cargo feature, its target and QEMU's machine.
    #[derive(Clone, Copy, Debug)]
    pub struct Board {
        /// The board's cargo feature.
        pub feature: &'static str,
        /// The Rust target it is built for.
        pub target: &'static str,
        /// QEMU's `-machine` (and `-cpu`) arguments.
        pub machine: &'static [&'static str],
    }

    /// The default board: `mps2-an500` (Cortex-M7).
    pub const MPS2: Board = Board {
        feature: "qemu-mps2-an500",
        target: "thumbv7em-none-eabihf",
        machine: &["-machine", "mps2-an500", "-cpu", "cortex-m7"],
    };

    /// The Cortex-M55 board: `mps3-an547` (the CAT on the Helium kernels).
    pub const MPS3: Board = Board {
        feature: "qemu-mps3-an547",
        target: "thumbv8m.main-none-eabihf",
        machine: &["-machine", "mps3-an547"],
    };

    impl Default for Board {
        fn default() -> Self {
            MPS2
        }
    }

    /// A self-test image (`CAT_FIRMWARE_PANIC_SELFTEST`): what it does right after boot.
    #[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
    pub enum SelfTest {
        /// None: the normal firmware.
        #[default]
        None,
        /// `1`: a panic.
        Panic,
        /// `fault`: an undefined instruction (a HardFault).
        Fault,
        /// `stack`: a recursion that overflows the stack (caught by its MPU guard).
        StackOverflow,
    }

    /// What a firmware image is built with (the defaults: board `mps2-an500`, the shipped
    /// model, no map).
    #[derive(Clone, Debug, Default)]
    pub struct Build<'a> {
        /// The board.
        pub board: Board,
        /// `CAT_FIRMWARE_MODEL`: the int8 model blob to embed.
        pub model: Option<&'a Path>,
        /// `CAT_FIRMWARE_MAP`: the keyframe map to embed.
        pub map: Option<&'a Path>,
        /// `CAT_FIRMWARE_PANIC_SELFTEST`: a self-test image.
        pub self_test: SelfTest,
        /// `CAT_FIRMWARE_CAMERA_FAULTS`: frames the QEMU camera drops (transient errors).
        pub camera_faults: &'a [u32],
        /// `CAT_FIRMWARE_UART_STALL`: a window (start, length; ms of board time) in which
        /// UART0 takes no bytes.
        pub uart_stall: Option<(u64, u64)>,
        /// Cargo features beside the board's.
        pub features: &'a [&'a str],
    }

    impl Build<'_> {
        /// Builds the image; returns the ELF path.
        ///
        /// # Panics
        /// When the build fails.
        pub fn run(&self) -> PathBuf {
            let mut features = vec![self.board.feature];
            features.extend_from_slice(self.features);
            let mut cmd = Command::new(env!("CARGO"));
            cmd.args(["build", "--release", "--quiet", "--no-default-features"])
                .args(["--features", &features.join(",")])
                .args(["--target", self.board.target])
                .current_dir(workspace().join("firmware"));
            cmd.env_remove("CAT_FIRMWARE_MODEL")
                .env_remove("CAT_FIRMWARE_MAP")
                .env("DEFMT_LOG", "info")
                .env(
                    "CAT_FIRMWARE_PANIC_SELFTEST",
                    match self.self_test {
                        SelfTest::None => "0",
                        SelfTest::Panic => "1",
                        SelfTest::Fault => "fault",
                        SelfTest::StackOverflow => "stack",
                    },
                )
                .env(
                    "CAT_FIRMWARE_CAMERA_FAULTS",
                    self.camera_faults
                        .iter()
                        .map(u32::to_string)
                        .collect::<Vec<_>>()
                        .join(","),
                )
                .env(
                    "CAT_FIRMWARE_UART_STALL",
                    self.uart_stall
                        .map_or(String::new(), |(a, b)| format!("{a},{b}")),
                );
            if let Some(m) = self.model {
                cmd.env("CAT_FIRMWARE_MODEL", m);
            }
            if let Some(m) = self.map {
                cmd.env("CAT_FIRMWARE_MAP", m);
            }
            assert!(
                cmd.status().expect("cargo runs").success(),
                "firmware build failed"
            );
            workspace().join(format!("target/{}/release/firmware", self.board.target))
        }
    }

    /// Builds the firmware with the given embedded model and map (and, with
    /// `panic_selftest`, an image that panics after boot); returns the ELF path.
    pub fn build(model: Option<&Path>, map: Option<&Path>, panic_selftest: bool) -> PathBuf {
        Build {
            model,
            map,
            self_test: if panic_selftest {
                SelfTest::Panic
            } else {
                SelfTest::None
            },
            ..Build::default()
        }
        .run()
    }

    /// The firmware's decoded defmt log: `(level, message)` per frame.
    pub struct Log(pub Vec<(&'static str, String)>);

    impl Log {
        /// Decodes QEMU's standard output (the defmt stream) with `elf`'s symbol table.
        ///
        /// # Panics
        /// When the ELF has no defmt table or the stream is malformed.
        pub fn decode(elf: &Path, bytes: &[u8]) -> Log {
            let image = std::fs::read(elf).expect("the firmware ELF is readable");
            let table = defmt_decoder::Table::parse(&image)
                .expect("the firmware's defmt table parses")
                .expect("the firmware has a defmt table");
            let mut decoder = table.new_stream_decoder();
            decoder.received(bytes);
            let mut frames = Vec::new();
            loop {
                match decoder.decode() {
                    Ok(f) => frames.push((
                        f.level().map_or("print", |l| l.as_str()),
                        f.display_message().to_string(),
                    )),
                    Err(defmt_decoder::DecodeError::UnexpectedEof) => break,
                    Err(defmt_decoder::DecodeError::Malformed) => {
                        panic!("malformed defmt frame after {frames:?}")
                    }
                }
            }
            Log(frames)
        }

        /// The `info` messages that start with `prefix`.
        pub fn info(&self, prefix: &str) -> Vec<&str> {
            self.0
                .iter()
                .filter(|(l, m)| *l == "info" && m.starts_with(prefix))
                .map(|(_, m)| m.as_str())
                .collect()
        }

        /// Whether an `error` message contains `what`.
        pub fn error(&self, what: &str) -> bool {
            self.0
                .iter()
                .any(|(l, m)| *l == "error" && m.contains(what))
        }
    }

    impl std::fmt::Display for Log {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            for (l, m) in &self.0 {
                writeln!(f, "{l:<5} {m}")?;
            }
            Ok(())
        }
    }

    /// The file in the run's folder that [`run_qemu`] writes the board's UART0 to (the
    /// autopilot link).
    pub const UART0_FILE: &str = "uart0.bin";

    /// Runs `elf` in QEMU in `cwd` ([`qemu::run_bytes`], UART0 to [`UART0_FILE`] in `cwd`)
    /// and decodes its log.
    ///
    /// # Panics
    /// When QEMU cannot be started or the log does not decode ([`Log::decode`]).
    pub fn run_qemu(elf: &Path, cwd: &Path) -> (bool, Log) {
        run_qemu_on(&MPS2, elf, cwd)
    }

    /// [`run_qemu`] on `board`'s machine.
    ///
    /// # Panics
    /// As [`run_qemu`].
    pub fn run_qemu_on(board: &Board, elf: &Path, cwd: &Path) -> (bool, Log) {
        let (ok, out) = qemu::run_on(board.machine, elf, cwd, Some(&cwd.join(UART0_FILE)));
        (ok, Log::decode(elf, &out))
    }

    /// Instructions per clock count, from the firmware's calibration loop.
    ///
    /// # Panics
    /// When the log has no calibration line.
    pub fn instructions_per_tick(out: &Log) -> f64 {
        let cal: Vec<f64> = out
            .info("calibrate ")
            .first()
            .map(|l| {
                l.split_whitespace()
                    .filter_map(|w| w.parse().ok())
                    .collect()
            })
            .unwrap_or_default();
        assert_eq!(cal.len(), 2, "no calibration line:\n{out}");
        cal[0] / cal[1]
    }
}

/// The rendered scene and the host side of the firmware tests: the host's own pipeline
/// (`host_sim::pipeline`) with the int8 CAT, whose tracker preset on this data is the
/// board's.
pub mod scene {
    use host_sim::data::synth::{synthesize, Condition, SynthConfig};
    use host_sim::data::{load_dataset, DatasetSpec, LoadOptions, LoadedSequence};
    use host_sim::pipeline::{Cat, FrameRecord, MapFile, Pipeline, Precision, Track, Variant};
    use std::path::Path;
    use tracker_core::{Config, Status};

    /// The firmware's frame width.
    pub const W: usize = 128;
    /// The firmware's frame height.
    pub const H: usize = 96;

    /// Loads a TUM-layout sequence at the firmware's size.
    ///
    /// # Panics
    /// When the sequence cannot be read.
    pub fn load(dir: &Path) -> LoadedSequence {
        load_dataset(
            &DatasetSpec::Tum(dir.to_path_buf()),
            &LoadOptions::new((W, H)),
        )
        .unwrap()
    }

    /// Renders `frames` frames of synthetic scene 5 (160x120, seed 1) under `static` (the
    /// map's condition) and `global` (the run's) into `dir/synth`, and loads both at the
    /// firmware's size.
    ///
    /// # Panics
    /// When rendering or loading fails.
    pub fn static_and_global(dir: &Path, frames: usize) -> (LoadedSequence, LoadedSequence) {
        let data = dir.join("synth");
        synthesize(&SynthConfig {
            out: data.clone(),
            scenes: 1,
            first_scene: 5,
            frames,
            width: 160,
            height: 120,
            seed: 1,
            conditions: vec![
                Condition::parse("static").unwrap(),
                Condition::parse("global").unwrap(),
            ],
            depth_noise: false,
            quiet: true,
        })
        .unwrap();
        (
            load(&data.join("scene_05/static")),
            load(&data.join("scene_05/global")),
        )
    }

    /// The shipped int8 CAT (`models/micro`), as the model list of a pipeline.
    ///
    /// # Panics
    /// When the model cannot be read.
    pub fn micro_cat() -> [Cat; 1] {
        [Cat::load(&super::workspace().join("models/micro"), Precision::Int8).unwrap()]
    }

    /// The host's int8 CAT pipeline on `seq`: the board's, with the firmware's tracker
    /// preset and its refinement of the CAT's poses on the frames (checked here).
    ///
    /// # Panics
    /// When `cats` has no int8 model, or the preset is not the firmware's.
    pub fn board<'c>(cats: &'c [Cat], seq: &LoadedSequence) -> Pipeline<'c> {
        let p = Pipeline::for_sequence(Variant::Int8Cat, cats, seq).unwrap();
        let mut board = Config::embedded();
        board.refine = true;
        assert_eq!(p.config, board, "the host's int8 pipeline");
        p
    }

    /// A keyframe map of `seq` made by the pipeline `p`, written to `dir/map.bin`.
    ///
    /// # Panics
    /// When mapping or writing fails.
    pub fn build_map(p: &Pipeline<'_>, seq: &LoadedSequence, dir: &Path) -> MapFile {
        let (bytes, _) = p.map(&p.input(seq).unwrap(), true).unwrap();
        let path = dir.join("map.bin");
        std::fs::write(&path, &bytes).unwrap();
        MapFile { path, bytes }
    }

    /// The firmware's `pose` log line for frame `i` (raw bits of the tracker's
    /// camera-to-world pose).
    pub fn pose_line(i: usize, r: &FrameRecord) -> String {
        let m = &r.camera_to_world.rotation.matrix.0;
        let t = r.camera_to_world.translation;
        let words: Vec<String> = m
            .iter()
            .flatten()
            .chain([t.x, t.y, t.z].iter())
            .map(|v| format!("{:08x}", v.to_bits()))
            .collect();
        let status = if r.status == Status::Tracked {
            "tracked"
        } else {
            "lost"
        };
        format!("pose {i} {status} {}", words.join(" "))
    }

    /// The `pose` lines of every frame of a host run.
    pub fn pose_lines(track: &Track) -> Vec<String> {
        track
            .records
            .iter()
            .enumerate()
            .map(|(i, r)| pose_line(i, r))
            .collect()
    }
}
