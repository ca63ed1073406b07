//! Export to the float model file (`.catf`) of `cat-int8`, which its quantizer reads.
//!
//! `cat-int8` stores a network stage by stage in execution order (down levels
//! `0..L`, then up levels `L-1..=0`), each stage as the normalisation's scales and
//! shifts (none for stage 0), the weights and the biases, with PyTorch's layouts
//! (`Conv2d` `[out][in][rows][cols]`, `ConvTranspose2d` `[in][out][rows][cols]`). Burn
//! keeps the same layouts, so export is a copy in that order.

use super::model::UNet;
use crate::{Error, Result};
use burn::tensor::Tensor;
use cat_int8::float::FloatModel;
use cat_int8::UNetConfig;
use std::path::Path;

pub use crate::pipeline::cat::FLOAT_FILE;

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
/// An invalid configuration, or a tensor of the wrong size.
pub fn to_float_model(model: &UNet, net: &UNetConfig) -> Result<FloatModel> {
    let mut f = FloatModel::zeros(*net)
        .map_err(|e| Error::Invalid(format!("network configuration for cat-int8: {e}")))?;
    let l = net.levels as usize;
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
pub fn export(model: &UNet, net: &UNetConfig, path: &Path) -> Result<()> {
    to_float_model(model, net)?
        .write(path)
        .map_err(|e| Error::format(path, None, e.to_string()))
}
