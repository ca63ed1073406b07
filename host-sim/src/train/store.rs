//! The model folder: `net.json` (the configuration) and burnpack weights.
//!
//! ```text
//! MODEL/net.json      # {"net": {...}, "canonical": "static"} (see NetFile)
//! MODEL/model.bpk     # the best weights (by validation loss)
//! MODEL/model.catf    # the same, as cat-int8's float model
//! MODEL/last.bpk      # the last epoch's weights      } for --resume
//! MODEL/last-optim.bpk# the last epoch's Adam state   }
//! MODEL/state.json    # epochs done, best so far, the loss log
//! MODEL/loss.csv      # the loss curve
//! MODEL/psnr.csv      # PSNR per condition on the held-out scene
//! ```

use super::model::{validate, UNet};
use crate::runs::write_atomically;
use crate::{Error, Result};
use burn::store::{BurnpackStore, ModuleSnapshot};
use burn::tensor::Device;
use cat_int8::UNetConfig;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// File of the network configuration in a model folder.
pub const NET_FILE: &str = "net.json";
/// File of the best weights in a model folder.
pub const MODEL_FILE: &str = "model.bpk";

/// What `net.json` holds: the network, its dropout in training and its canonical
/// condition.
///
/// In the file: `{"net": {"levels", "base_features", "feature_cap", "in_channels",
/// "out_channels", "height", "width", "innermost_kernel": [rows, cols], "dropout_levels",
/// "residual"}, "canonical"}`; `"residual": true` only for a residual output (absent:
/// false, so the files of earlier models read as before and theirs are written the same).
#[derive(Clone, Debug, PartialEq)]
pub struct NetFile {
    /// The network.
    pub net: UNetConfig,
    /// Innermost levels with dropout in training.
    pub dropout_levels: usize,
    /// The canonical condition it was trained towards.
    pub canonical: String,
}

/// The JSON form of [`NetFile`] (the fields of [`UNetConfig`] and the dropout levels).
#[derive(Serialize, Deserialize)]
struct NetJson {
    net: NetFields,
    canonical: String,
}

#[derive(Serialize, Deserialize)]
struct NetFields {
    levels: u8,
    base_features: u16,
    feature_cap: u16,
    in_channels: u8,
    out_channels: u8,
    height: u16,
    width: u16,
    innermost_kernel: (u8, u8),
    dropout_levels: usize,
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    residual: bool,
}

impl From<&NetFile> for NetJson {
    fn from(f: &NetFile) -> Self {
        let n = &f.net;
        NetJson {
            net: NetFields {
                levels: n.levels,
                base_features: n.base_features,
                feature_cap: n.feature_cap,
                in_channels: n.in_channels,
                out_channels: n.out_channels,
                height: n.height,
                width: n.width,
                innermost_kernel: n.innermost_kernel,
                dropout_levels: f.dropout_levels,
                residual: n.residual,
            },
            canonical: f.canonical.clone(),
        }
    }
}

impl From<NetJson> for NetFile {
    fn from(j: NetJson) -> Self {
        let f = j.net;
        let mut net = UNetConfig::paper();
        net.levels = f.levels;
        net.base_features = f.base_features;
        net.feature_cap = f.feature_cap;
        net.in_channels = f.in_channels;
        net.out_channels = f.out_channels;
        net.height = f.height;
        net.width = f.width;
        net.innermost_kernel = f.innermost_kernel;
        net.residual = f.residual;
        NetFile {
            net,
            dropout_levels: f.dropout_levels,
            canonical: j.canonical,
        }
    }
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
        let f: NetFile = serde_json::from_str::<NetJson>(&text)
            .map_err(|e| Error::format(&p, Some(e.line()), e.to_string()))?
            .into();
        validate(&f.net, f.dropout_levels).map_err(|e| Error::format(&p, None, e.to_string()))?;
        Ok(f)
    }

    /// Writes `net.json` (creating the folder).
    ///
    /// # Errors
    /// A failed write.
    pub fn write_net(&self, f: &NetFile) -> Result<()> {
        std::fs::create_dir_all(&self.dir).map_err(|e| Error::io(&self.dir, e))?;
        let p = self.file(NET_FILE);
        let text = serde_json::to_string_pretty(&NetJson::from(f))
            .map_err(|e| Error::Invalid(e.to_string()))?;
        write_atomically(&p, (text + "\n").as_bytes())
    }

    /// Loads the configuration and the best weights on `device`.
    ///
    /// # Errors
    /// As [`ModelDir::read_net`] and [`load_model`].
    pub fn load(&self, device: &Device) -> Result<(NetFile, UNet)> {
        let f = self.read_net()?;
        let m = load_model(&f.net, f.dropout_levels, &self.file(MODEL_FILE), device)?;
        Ok((f, m))
    }
}

/// Writes the weights of `model` to `path` (burnpack), replacing the file atomically
/// ([`write_atomically`]: a temporary file, fsync, rename, folder fsync).
///
/// # Errors
/// A failed write, naming the file.
pub fn save_model(model: &UNet, path: &Path) -> Result<()> {
    let cannot = |e: &dyn std::fmt::Display| {
        Error::format(path, None, format!("cannot save the model: {e}"))
    };
    let mut store = BurnpackStore::from_bytes(None);
    model.save_into(&mut store).map_err(|e| cannot(&e))?;
    let bytes = store.get_bytes().map_err(|e| cannot(&e))?;
    write_atomically(path, &bytes)
}

/// Reads weights for a `cfg` network (with dropout on `dropout_levels` levels in
/// training) from `path` onto `device`.
///
/// # Errors
/// An unreadable file, or one whose tensors do not match `cfg` (missing, extra or of
/// the wrong shape), naming the file.
pub fn load_model(
    cfg: &UNetConfig,
    dropout_levels: usize,
    path: &Path,
    device: &Device,
) -> Result<UNet> {
    if !path.is_file() {
        return Err(Error::io(
            path,
            std::io::Error::new(std::io::ErrorKind::NotFound, "no such model file"),
        ));
    }
    let mut model = UNet::new(cfg, dropout_levels, 0, device)?;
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
