//! Sets the cfgs that pick the Cortex-M inline assembly:
//!
//! * `cat_int8_dsp_asm` for Armv7E-M targets (`thumbv7em-*`: Cortex-M4 and
//!   M7, which always have the DSP extension), where the DSP backend uses
//!   its inline-assembly instructions (`src/kernels/dsp/asm.rs`);
//! * `cat_int8_mve_asm` for Armv8-M Mainline targets (`thumbv8m.main-*`)
//!   built for a core with the M-profile Vector Extension (`-C
//!   target-cpu=cortex-m55` or `cortex-m85`, or `-C target-feature=+mve`),
//!   where the Helium backend uses its inline assembly
//!   (`src/kernels/mve/asm.rs`); the Cortex-M33 and M35P of the same
//!   targets have no MVE.
//!
//! Every other target runs the instructions' portable definitions. Stable
//! Rust does not expose the Arm `dsp` and `mve` target features to `cfg`, so
//! the target name (and the flags) decide.
use std::env;

fn main() {
    println!("cargo::rustc-check-cfg=cfg(cat_int8_dsp_asm)");
    println!("cargo::rustc-check-cfg=cfg(cat_int8_mve_asm)");
    println!("cargo::rerun-if-changed=build.rs");
    println!("cargo::rerun-if-env-changed=CARGO_ENCODED_RUSTFLAGS");
    let target = env::var("TARGET").unwrap_or_default();
    let arch = env::var("CARGO_CFG_TARGET_ARCH").unwrap_or_default();
    if arch == "arm" && target.starts_with("thumbv7em") {
        println!("cargo::rustc-cfg=cat_int8_dsp_asm");
    }
    let flags = env::var("CARGO_ENCODED_RUSTFLAGS").unwrap_or_default();
    let mve = flags.split('\u{1f}').any(|f| {
        f.ends_with("target-cpu=cortex-m55")
            || f.ends_with("target-cpu=cortex-m85")
            || (f.contains("target-feature=") && f.contains("+mve"))
    });
    if arch == "arm" && target.starts_with("thumbv8m.main") && mve {
        println!("cargo::rustc-cfg=cat_int8_mve_asm");
    }
}
