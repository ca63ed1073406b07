//! Workspace-level integration tests live in `tests/tests/`; this library holds their shared helpers.
#![deny(missing_docs)]

/// Running Cortex-M7 images in QEMU (`mps2-an500`, `-icount shift=0`: SysTick counts are
/// proportional to executed instructions), with semihosting for their input and output.
pub mod qemu {
    use std::path::{Path, PathBuf};
    use std::process::Command;

    /// The workspace root.
    pub fn workspace() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .parent()
            .expect("tests/ sits in the workspace")
            .to_path_buf()
    }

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
    /// whether it exited with success, and its standard output.
    pub fn run(elf: &Path, cwd: &Path) -> (bool, String) {
        let out = Command::new("timeout")
            .args([
                "300",
                "qemu-system-arm",
                "-machine",
                "mps2-an500",
                "-cpu",
                "cortex-m7",
                "-icount",
                "shift=0",
            ])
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
        (
            out.status.success(),
            String::from_utf8_lossy(&out.stdout).into_owned(),
        )
    }
}
