//! Export to the float model file (`.catf`) of `cat-int8`, which its quantizer reads.
//!
//! `cat-int8` stores a network stage by stage in execution order (down levels
//! `0..L`, then up levels `L-1..=0`), each stage as the normalisation's scales and
//! shifts (none for stage 0), the weights and the biases, with PyTorch's layouts
//! (`Conv2d` `[out][in][rows][cols]`, `ConvTranspose2d` `[in][out][rows][cols]`). Burn
//! keeps the same layouts, so export is a copy in that order.

use super::model::{NetConfig, UNet};
use crate::{Error, Result};
use burn::tensor::Tensor;
use cat_int8::float::FloatModel;
use cat_int8::UNetConfig;
use std::path::Path;

/// File of the exported float model in a model folder.
pub const FLOAT_FILE: &str = "model.catf";

impl NetConfig {
    /// The same network as a `cat-int8` configuration (dropout is training-only and
    /// has no counterpart).
    ///
    /// # Errors
    /// [`Error::Invalid`] when a field does not fit `cat-int8`'s limits.
    pub fn to_int8(&self) -> Result<UNetConfig> {
        let too_big = |what: &str| Error::Invalid(format!("{what} does not fit cat-int8"));
        let mut c = UNetConfig::paper();
        c.levels = u8::try_from(self.levels).map_err(|_| too_big("levels"))?;
        c.base_features = u16::try_from(self.base_features).map_err(|_| too_big("features"))?;
        c.feature_cap = u16::try_from(self.feature_cap).map_err(|_| too_big("feature cap"))?;
        c.in_channels = u8::try_from(self.in_channels).map_err(|_| too_big("channels"))?;
        c.out_channels = u8::try_from(self.out_channels).map_err(|_| too_big("channels"))?;
        c.height = u16::try_from(self.height).map_err(|_| too_big("height"))?;
        c.width = u16::try_from(self.width).map_err(|_| too_big("width"))?;
        let (kh, kw) = self.innermost_kernel;
        c.innermost_kernel = (
            u8::try_from(kh).map_err(|_| too_big("kernel"))?,
            u8::try_from(kw).map_err(|_| too_big("kernel"))?,
        );
        c.validate()
            .map_err(|e| Error::Invalid(format!("network configuration for cat-int8: {e}")))?;
        Ok(c)
    }
}

fn copy<const D: usize>(dst: &mut [f32], t: Tensor<D>) -> Result<()> {
    let data = t.into_data().convert::<f32>();
    let src = data
        .as_slice::<f32>()
        .map_err(|e| Error::Invalid(format!("export: {e:?}")))?;
    if src.len() != dst.len() {
        return Err(Error::Invalid(format!(
            "export: tensor of {} values for a slot of {}",
            src.len(),
            dst.len()
        )));
    }
    dst.copy_from_slice(src);
    Ok(())
}

/// `model` (a `net` network) as a `cat-int8` float model.
///
/// # Errors
/// A configuration `cat-int8` does not accept, or a tensor of the wrong size.
pub fn to_float_model(model: &UNet, net: &NetConfig) -> Result<FloatModel> {
    let cfg = net.to_int8()?;
    let mut f = FloatModel::zeros(cfg)
        .map_err(|e| Error::Invalid(format!("network configuration for cat-int8: {e}")))?;
    let l = net.levels;
    let stages = f.stages_mut();
    if stages.len() != 2 * l || model.down.len() != l || model.up.len() != l {
        return Err(Error::Invalid("export: stage count does not match".into()));
    }
    for (s, stage) in stages.iter_mut().enumerate() {
        let (norm, weight, bias) = if s < l {
            let d = &model.down[s];
            (d.norm.as_ref(), d.conv.weight.val(), d.conv.bias.as_ref())
        } else {
            let u = &model.up[2 * l - 1 - s];
            (Some(&u.norm), u.conv.weight.val(), u.conv.bias.as_ref())
        };
        match (norm, stage.norm_mut()) {
            (Some(n), Some(dst)) => {
                let (g, b) = n
                    .gamma
                    .as_ref()
                    .zip(n.beta.as_ref())
                    .ok_or_else(|| Error::Invalid("export: norm without affine".into()))?;
                copy(dst.gamma_mut(), g.val())?;
                copy(dst.beta_mut(), b.val())?;
            }
            (None, None) => {}
            _ => return Err(Error::Invalid(format!("export: stage {s} norm mismatch"))),
        }
        copy(stage.weight_mut(), weight)?;
        match bias {
            Some(b) => copy(stage.bias_mut(), b.val())?,
            None => stage.bias_mut().fill(0.0),
        }
    }
    Ok(f)
}

/// Writes `model` as a `.catf` file at `path`.
///
/// # Errors
/// As [`to_float_model`], or a failed write naming the file.
pub fn export(model: &UNet, net: &NetConfig, path: &Path) -> Result<()> {
    to_float_model(model, net)?
        .write(path)
        .map_err(|e| Error::format(path, None, e.to_string()))
}
