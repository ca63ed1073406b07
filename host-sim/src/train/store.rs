//! The model folder: `net.json` (the configuration) and burnpack weights.
//!
//! ```text
//! MODEL/net.json      # {"net": NetConfig, "canonical": "static"}
//! MODEL/model.bpk     # the best weights (by validation loss)
//! MODEL/model.catf    # the same, as cat-int8's float model
//! MODEL/last.bpk      # the last epoch's weights      } for --resume
//! MODEL/last-optim.bpk# the last epoch's Adam state   }
//! MODEL/state.json    # epochs done, best so far, the loss log
//! MODEL/loss.csv      # the loss curve
//! MODEL/psnr.csv      # PSNR per condition on the held-out scene
//! ```

use super::model::{NetConfig, UNet};
use crate::{Error, Result};
use burn::store::{BurnpackStore, ModuleSnapshot};
use burn::tensor::Device;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// File of the network configuration in a model folder.
pub const NET_FILE: &str = "net.json";
/// File of the best weights in a model folder.
pub const MODEL_FILE: &str = "model.bpk";

/// What `net.json` holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NetFile {
    /// The network.
    pub net: NetConfig,
    /// The canonical condition it was trained towards.
    pub canonical: String,
}

/// A model folder.
#[derive(Clone, Debug)]
pub struct ModelDir {
    /// The folder.
    pub dir: PathBuf,
}

impl ModelDir {
    /// The folder `dir`.
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        ModelDir { dir: dir.into() }
    }

    /// Path of `name` inside the folder.
    pub fn file(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    /// Reads `net.json`.
    ///
    /// # Errors
    /// Missing or malformed file, or an invalid configuration, naming the file.
    pub fn read_net(&self) -> Result<NetFile> {
        let p = self.file(NET_FILE);
        let text = std::fs::read_to_string(&p).map_err(|e| Error::io(&p, e))?;
        let f: NetFile = serde_json::from_str(&text)
            .map_err(|e| Error::format(&p, Some(e.line()), e.to_string()))?;
        f.net
            .validate()
            .map_err(|e| Error::format(&p, None, e.to_string()))?;
        Ok(f)
    }

    /// Writes `net.json` (creating the folder).
    ///
    /// # Errors
    /// A failed write.
    pub fn write_net(&self, f: &NetFile) -> Result<()> {
        std::fs::create_dir_all(&self.dir).map_err(|e| Error::io(&self.dir, e))?;
        let p = self.file(NET_FILE);
        let text = serde_json::to_string_pretty(f).map_err(|e| Error::Invalid(e.to_string()))?;
        std::fs::write(&p, text + "\n").map_err(|e| Error::io(&p, e))
    }

    /// Loads the configuration and the best weights on `device`.
    ///
    /// # Errors
    /// As [`ModelDir::read_net`] and [`load_model`].
    pub fn load(&self, device: &Device) -> Result<(NetFile, UNet)> {
        let f = self.read_net()?;
        let m = load_model(&f.net, &self.file(MODEL_FILE), device)?;
        Ok((f, m))
    }
}

/// Writes the weights of `model` to `path` (burnpack), replacing the file.
///
/// # Errors
/// A failed write, naming the file.
pub fn save_model(model: &UNet, path: &Path) -> Result<()> {
    let mut store = BurnpackStore::from_file(path)
        .auto_extension(false)
        .overwrite(true);
    model
        .save_into(&mut store)
        .map_err(|e| Error::format(path, None, format!("cannot save the model: {e}")))
}

/// Reads weights for a `cfg` network from `path` onto `device`.
///
/// # Errors
/// An unreadable file, or one whose tensors do not match `cfg` (missing, extra or of
/// the wrong shape), naming the file.
pub fn load_model(cfg: &NetConfig, path: &Path, device: &Device) -> Result<UNet> {
    if !path.is_file() {
        return Err(Error::io(
            path,
            std::io::Error::new(std::io::ErrorKind::NotFound, "no such model file"),
        ));
    }
    let mut model = UNet::new(cfg, 0, device)?;
    let mut store = BurnpackStore::from_file(path).auto_extension(false);
    let r = model
        .load_from(&mut store)
        .map_err(|e| Error::format(path, None, format!("cannot load the model: {e}")))?;
    if !r.is_success() || !r.unused.is_empty() || !r.missing.is_empty() {
        return Err(Error::format(
            path,
            None,
            format!(
                "weights do not match the network: {} errors, missing {:?}, unused {:?}",
                r.errors.len(),
                r.missing.iter().map(|m| &m.0).collect::<Vec<_>>(),
                r.unused
            ),
        ));
    }
    Ok(model)
}
