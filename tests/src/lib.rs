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
    /// whether it exited with success, and the bytes it wrote to standard output.
    pub fn run_bytes(elf: &Path, cwd: &Path) -> (bool, Vec<u8>) {
        run_on(&["-machine", "mps2-an500", "-cpu", "cortex-m7"], elf, cwd)
    }

    /// [`run_bytes`] on another machine: `machine` are QEMU's `-machine` (and `-cpu`)
    /// arguments, for example `["-machine", "mps3-an547"]` (a Cortex-M55).
    pub fn run_on(machine: &[&str], elf: &Path, cwd: &Path) -> (bool, Vec<u8>) {
        let out = Command::new("timeout")
            .args(["300", "qemu-system-arm"])
            .args(machine)
            .args(["-icount", "shift=0"])
            .args([
                "-nographic",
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

    /// [`run_bytes`] with the output as text.
    pub fn run(elf: &Path, cwd: &Path) -> (bool, String) {
        let (ok, out) = run_bytes(elf, cwd);
        (ok, String::from_utf8_lossy(&out).into_owned())
    }
}
