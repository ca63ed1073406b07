//! Puts the board's `memory.x` (`boards/<board>/memory.x`, by cargo feature) on the linker
//! search path and copies the model blob and the keyframe map that the firmware embeds
//! into `OUT_DIR`:
//! - `CAT_FIRMWARE_MODEL` (default `../models/micro/model.cat8`): the int8 CAT blob;
//! - `CAT_FIRMWARE_MAP` (optional): a map from `host-sim map`; without it the image holds
//!   an empty map and relocalization mode reports that there is none.
//!
//! Both are checked by the firmware at boot (a corrupt blob or map is reported and halts).
//!
//! `CAT_FIRMWARE_PANIC_SELFTEST=1` builds an image that panics right after the board is
//! set up (cfg `panic_selftest`), for the test of the panic handler;
//! `CAT_FIRMWARE_PANIC_SELFTEST=fault` one that executes an undefined instruction there
//! (cfg `fault_selftest`: a HardFault), for the test of the fault handler;
//! `CAT_FIRMWARE_PANIC_SELFTEST=stack` one that recurses until its stack overflows there
//! (cfg `stack_selftest`), for the test of the stack guard.
//!
//! `CAT_FIRMWARE_UART_STALL=START_MS,LEN_MS` (QEMU board) builds an image whose autopilot
//! UART takes no bytes from `START_MS` for `LEN_MS` milliseconds of board time, for the
//! test of the transmit queue's drops (`OUT_DIR/uart_stall.rs`).
//!
//! `CAT_FIRMWARE_CAMERA_FAULTS=I,J,...` (QEMU board) builds an image whose camera drops
//! frames `I, J, ...` of the stream with a transient error, for the test of the
//! application's retries (`OUT_DIR/camera_faults.rs`).
use std::{env, fs, path::PathBuf};

fn main() {
    let out = PathBuf::from(env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    let board = if env::var_os("CARGO_FEATURE_STM32H743").is_some() {
        "stm32h743"
    } else if env::var_os("CARGO_FEATURE_QEMU_MPS3_AN547").is_some() {
        "qemu-mps3-an547"
    } else {
        "qemu-mps2-an500"
    };
    let memory = format!("boards/{board}/memory.x");
    fs::copy(&memory, out.join("memory.x")).expect("each board has its memory.x");
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed={memory}");
    println!("cargo:rustc-check-cfg=cfg(panic_selftest)");
    println!("cargo:rustc-check-cfg=cfg(fault_selftest)");
    println!("cargo:rustc-check-cfg=cfg(stack_selftest)");
    println!("cargo:rerun-if-env-changed=CAT_FIRMWARE_PANIC_SELFTEST");
    match env::var("CAT_FIRMWARE_PANIC_SELFTEST").as_deref() {
        Ok("1") => println!("cargo:rustc-cfg=panic_selftest"),
        Ok("fault") => println!("cargo:rustc-cfg=fault_selftest"),
        Ok("stack") => println!("cargo:rustc-cfg=stack_selftest"),
        _ => {}
    }
    println!("cargo:rerun-if-env-changed=CAT_FIRMWARE_UART_STALL");
    let stall = match env::var("CAT_FIRMWARE_UART_STALL") {
        Ok(v) if !v.is_empty() => {
            let ms: Vec<u64> = v
                .split(',')
                .map(|w| w.trim().parse().ok())
                .collect::<Option<_>>()
                .filter(|w: &Vec<u64>| w.len() == 2)
                .unwrap_or_else(|| {
                    panic!("firmware: CAT_FIRMWARE_UART_STALL={v:?} is not START_MS,LEN_MS")
                });
            format!("Some(({}, {}))", ms[0], ms[1])
        }
        _ => "None".into(),
    };
    fs::write(
        out.join("uart_stall.rs"),
        format!(
            "/// The UART test stall window (start, length) in ms of board time.
const UART_STALL_MS: Option<(u64, u64)> = {stall};
"
        ),
    )
    .expect("OUT_DIR is writable");
    println!("cargo:rerun-if-env-changed=CAT_FIRMWARE_CAMERA_FAULTS");
    let faults: Vec<u32> = match env::var("CAT_FIRMWARE_CAMERA_FAULTS") {
        Ok(v) if !v.is_empty() => v
            .split(',')
            .map(|w| w.trim().parse().ok())
            .collect::<Option<_>>()
            .unwrap_or_else(|| {
                panic!("firmware: CAT_FIRMWARE_CAMERA_FAULTS={v:?} is not a list of frame indices")
            }),
        _ => Vec::new(),
    };
    fs::write(
        out.join("camera_faults.rs"),
        format!(
            "/// The frames the QEMU camera drops as a transient error (`CAT_FIRMWARE_CAMERA_FAULTS`).
const CAMERA_FAULTS: &[u32] = &{faults:?};
"
        ),
    )
    .expect("OUT_DIR is writable");
    println!("cargo:rerun-if-env-changed=CAT_FIRMWARE_MODEL");
    println!("cargo:rerun-if-env-changed=CAT_FIRMWARE_MAP");
    let model =
        env::var("CAT_FIRMWARE_MODEL").unwrap_or_else(|_| "../models/micro/model.cat8".into());
    println!("cargo:rerun-if-changed={model}");
    let bytes = fs::read(&model)
        .unwrap_or_else(|e| panic!("firmware: cannot read the model blob {model}: {e}"));
    fs::write(out.join("model.cat8"), bytes).expect("OUT_DIR is writable");
    let map = match env::var("CAT_FIRMWARE_MAP") {
        Ok(path) => {
            println!("cargo:rerun-if-changed={path}");
            fs::read(&path).unwrap_or_else(|e| panic!("firmware: cannot read the map {path}: {e}"))
        }
        Err(_) => Vec::new(),
    };
    fs::write(out.join("map.bin"), map).expect("OUT_DIR is writable");
}
