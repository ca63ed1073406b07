//! Sets `cat_int8_dsp_asm` for Armv7E-M targets (`thumbv7em-*`: Cortex-M4 and
//! M7, which always have the DSP extension), where the DSP backend uses its
//! inline-assembly instructions (`src/kernels/dsp/asm.rs`); every other
//! target runs their portable definitions. Stable Rust does not expose the
//! Arm `dsp` target feature to `cfg`, so the target name decides.
use std::env;

fn main() {
    println!("cargo::rustc-check-cfg=cfg(cat_int8_dsp_asm)");
    println!("cargo::rerun-if-changed=build.rs");
    let target = env::var("TARGET").unwrap_or_default();
    let arch = env::var("CARGO_CFG_TARGET_ARCH").unwrap_or_default();
    if arch == "arm" && target.starts_with("thumbv7em") {
        println!("cargo::rustc-cfg=cat_int8_dsp_asm");
    }
}
