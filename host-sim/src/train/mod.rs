//! Training the CAT U-Net (paper Section IV) on the host, with burn: its Flex CPU
//! backend by default, its CUDA backend with the `cuda` feature and `--device cuda`
//! (see [`device`]).
//!
//! * [`model`]: the U-Net in burn, configured by `cat-int8`'s `UNetConfig` ([`NetPreset`]).
//! * [`data`]: pairs (any condition -> canonical) from `host-sim synth` scenes.
//! * [`trainer`]: leave-one-scene-out training with per-epoch validation, best
//!   checkpoint by validation loss, resume, loss curve, PSNR table.
//! * [`store`]: the model folder (`net.json` and burnpack weights), save and load.
//! * [`export`]: the `.catf` float model that `cat-int8` quantizes.
//!
//! Built only with the `train` feature (`cargo test -p host-sim --features train`), so
//! the default build stays free of burn. The `cuda` feature (which implies `train`) adds
//! burn's CUDA backend; training the `paper` configuration on a GPU machine:
//! `cargo run --release -p host-sim --features cuda -- train --data DIR --config paper
//! --device cuda --out models/paper`.

pub mod data;
pub mod export;
pub mod model;

pub mod store;
pub mod trainer;

pub use model::{NetPreset, UNet};
pub use store::{load_model, save_model, ModelDir};
pub use trainer::{train, Recipe, TrainOptions, TrainReport, STATE_FILE};

use crate::{Error, Result};
use burn::tensor::Device;

/// The compute device named by `--device`: `cpu` (burn's Flex backend, pure Rust, the
/// default and the tested one) or, in a build with the `cuda` feature, `cuda` or
/// `cuda:N` (the N-th NVIDIA GPU, through burn's CUDA backend; the driver is loaded at
/// run time). The training code is the same for both: burn's `Device` picks the backend.
///
/// # Errors
/// [`Error::Usage`] for an unknown device, `cuda` in a build without the `cuda`
/// feature, or a CUDA device that this machine does not have (no driver or no GPU).
pub fn device(name: &str) -> Result<Device> {
    match name {
        "cpu" | "flex" => Ok(Device::flex()),
        "cuda" => cuda(0),
        _ => match name.strip_prefix("cuda:").map(str::parse::<usize>) {
            Some(Ok(index)) => cuda(index),
            Some(Err(_)) => Err(Error::Usage(format!(
                "bad device {name:?}: expected `cuda:N` with a GPU number N"
            ))),
            None => Err(Error::Usage(format!(
                "unknown device {name:?}: expected `cpu` or `cuda` (or `cuda:N`)"
            ))),
        },
    }
}

/// CUDA device `index`, after checking that the driver and the GPU are there (burn
/// would panic on first use otherwise).
#[cfg(feature = "cuda")]
fn cuda(index: usize) -> Result<Device> {
    let found = Device::enumerate(burn::tensor::DeviceType::Cuda).len();
    if index >= found {
        return Err(Error::Usage(format!(
            "--device cuda:{index}: this machine has {found} CUDA device(s) (is the NVIDIA driver installed?)"
        )));
    }
    Ok(Device::cuda(index))
}

#[cfg(not(feature = "cuda"))]
fn cuda(_index: usize) -> Result<Device> {
    Err(Error::Usage(
        "--device cuda: host-sim was built without the `cuda` feature; rebuild with --features cuda"
            .into(),
    ))
}

#[cfg(test)]
mod tests {
    use super::device;

    fn error(name: &str) -> String {
        device(name)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default()
    }

    #[test]
    fn device_names_give_clear_errors() {
        assert!(device("cpu").is_ok() && device("flex").is_ok());
        for name in ["tpu", "CPU", "", "gpu"] {
            let e = error(name);
            assert!(
                e.contains("unknown device") && e.contains("`cuda`"),
                "{name}: {e}"
            );
        }
        let e = error("cuda:x");
        assert!(e.contains("cuda:N"), "{e}");
        for name in ["cuda", "cuda:0", "cuda:3"] {
            let e = error(name);
            if cfg!(feature = "cuda") {
                // A machine without the driver or with fewer GPUs: an error, not a panic.
                assert!(
                    device(name).is_ok() || e.contains("CUDA device"),
                    "{name}: {e}"
                );
            } else {
                assert!(
                    e.contains("without the `cuda` feature") && e.contains("--features cuda"),
                    "{name}: {e}"
                );
            }
        }
    }
}
