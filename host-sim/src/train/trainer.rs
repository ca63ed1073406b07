//! Leave-one-scene-out training of the CAT.
//!
//! Every epoch: the training pairs of all scenes but the held-out one are shuffled
//! (seeded per epoch, so a resumed run draws what an uninterrupted one would), cut by
//! shared random crops, and fed in batches to Adam (beta1 of the [`Recipe`], beta2 0.999,
//! epsilon 1e-8) on the [`loss`]: the mean squared error in `[-1, 1]` (the paper's L2),
//! optionally plus a term on the image gradients. Then the held-out scene's pairs (every
//! condition, identity included, at the network size) give the validation loss (the same
//! loss); the
//! weights with the lowest validation loss so far are `model.bpk` (the reference code
//! meant to do this but always kept epoch 1). The last epoch's weights and Adam state
//! are kept for `--resume`. At the end, [`psnr_table`] measures the best model on the
//! held-out scene.

use super::data::{batch, denormalise, load_scene, pairs, scene_dirs, Batch, Pair, Scene};
use super::export::{export, FLOAT_FILE};
use super::model::{validate, UNet};
use super::store::{load_model, save_model, ModelDir, NetFile, MODEL_FILE};
use crate::progress::Progress;
use crate::rng::Rng;
use crate::runs::write_atomically;
use crate::{Error, Result};
use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use cat_int8::quant::psnr_db;
use cat_int8::UNetConfig;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Adam's epsilon (burn's default is 1e-5; PyTorch's, used by the reference, 1e-8).
pub const ADAM_EPSILON: f32 = 1e-8;

/// The optimisation recipe: what `host-sim train --config` sets by default and the
/// flags override ([`NetPreset::recipe`](super::NetPreset::recipe)).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Recipe {
    /// Total epochs.
    pub epochs: usize,
    /// Pairs per batch.
    pub batch: usize,
    /// Adam learning rate.
    pub lr: f64,
    /// Adam's beta1 (the paper, after pix2pix: 0.5).
    pub beta1: f64,
    /// Weight of the image-gradient term of the [`loss`]; 0 is the paper's L2.
    pub grad_weight: f64,
}

/// Everything a training run needs.
#[derive(Clone, Debug)]
pub struct TrainOptions {
    /// Folder of scenes.
    pub data: PathBuf,
    /// Model folder to write.
    pub out: PathBuf,
    /// The network.
    pub net: UNetConfig,
    /// Innermost levels with dropout in training.
    pub dropout_levels: usize,
    /// Canonical condition.
    pub canonical: String,
    /// Held-out scene; `None`: the last one.
    pub val_scene: Option<String>,
    /// Total epochs.
    pub epochs: usize,
    /// Pairs per batch.
    pub batch: usize,
    /// Adam learning rate.
    pub lr: f64,
    /// Adam's beta1.
    pub beta1: f64,
    /// Weight of the image-gradient term of the [`loss`] (0: the paper's L2).
    pub grad_weight: f64,
    /// Seed.
    pub seed: u64,
    /// Load size of training frames over the network size (>= 1).
    pub aug_scale: f64,
    /// Keep every n-th training frame.
    pub frame_stride: usize,
    /// Keep every n-th validation frame.
    pub val_stride: usize,
    /// Continue from `out`'s last checkpoint.
    pub resume: bool,
    /// No progress bar.
    pub quiet: bool,
    /// Compute device (without autodiff; training adds it).
    pub device: Device,
}

/// One epoch of the loss curve.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpochLog {
    /// 1-based epoch.
    pub epoch: usize,
    /// Mean training loss over the epoch's pairs.
    pub train_loss: f64,
    /// Mean validation loss on the held-out scene.
    pub val_loss: f64,
    /// Seconds of this epoch (training and validation).
    pub seconds: f64,
    /// Milliseconds per training step.
    pub ms_per_step: f64,
}

/// The resumable state of a run (`state.json`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RunState {
    /// Every epoch done so far.
    pub log: Vec<EpochLog>,
    /// Epoch of `model.bpk` (0: none yet).
    pub best_epoch: usize,
    /// Its validation loss.
    pub best_val: f64,
    /// Held-out scene.
    pub val_scene: String,
    /// Training scenes.
    pub train_scenes: Vec<String>,
    /// The checkpoint files as they were when this state was written (checked on
    /// `--resume`; absent in a state written before any epoch or by an older version).
    #[serde(default)]
    pub checkpoint: Option<Checkpoint>,
}

/// The stamp of a checkpoint in `state.json`: the epoch and the size and CRC-32 of each
/// file, written after the files themselves.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    /// Epochs done when the files were written.
    pub epoch: usize,
    /// The files.
    pub files: Vec<FileSum>,
}

/// One file of a [`Checkpoint`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FileSum {
    /// File name in the model folder.
    pub name: String,
    /// Size in bytes.
    pub bytes: u64,
    /// CRC-32 ([`cat_int8::crc32`]) of the contents.
    pub crc32: u32,
}

impl FileSum {
    /// The size and checksum of file `name` of `md`.
    ///
    /// # Errors
    /// An unreadable file, naming it.
    fn of(md: &ModelDir, name: &str) -> Result<FileSum> {
        let path = md.file(name);
        let bytes = std::fs::read(&path).map_err(|e| Error::io(&path, e))?;
        Ok(FileSum {
            name: name.to_string(),
            bytes: bytes.len() as u64,
            crc32: cat_int8::crc32(&bytes),
        })
    }
}

impl Checkpoint {
    /// The stamp of `md`'s checkpoint files after `epoch` epochs (`model.bpk` too once
    /// there is a best epoch).
    ///
    /// # Errors
    /// An unreadable file, naming it.
    fn of(md: &ModelDir, epoch: usize, best_epoch: usize) -> Result<Checkpoint> {
        let mut names = vec![LAST_FILE, LAST_OPTIM_FILE];
        if best_epoch > 0 {
            names.push(MODEL_FILE);
        }
        let files = names
            .into_iter()
            .map(|n| FileSum::of(md, n))
            .collect::<Result<_>>()?;
        Ok(Checkpoint { epoch, files })
    }

    /// Checks that `state` (read from `state_path`) is stamped and that `md`'s files are
    /// the ones it was stamped with.
    ///
    /// # Errors
    /// [`Error::Format`] naming `state.json` for a missing stamp or one of another epoch,
    /// naming the file for one that is missing, resized or changed.
    fn verify(md: &ModelDir, state: &RunState, state_path: &Path) -> Result<()> {
        let Some(c) = &state.checkpoint else {
            return Err(Error::format(
                state_path,
                None,
                "no checkpoint stamp (epoch and checksums of the weight files): written by \
                 an older host-sim or by hand, so the weights cannot be trusted to match; \
                 train again without --resume into a new folder",
            ));
        };
        if c.epoch != state.log.len() {
            return Err(Error::format(
                state_path,
                None,
                format!(
                    "the checkpoint stamp is of epoch {} but the log has {} epochs",
                    c.epoch,
                    state.log.len()
                ),
            ));
        }
        for want in &c.files {
            let path = md.file(&want.name);
            let got = FileSum::of(md, &want.name)?;
            if got != *want {
                return Err(Error::format(
                    &path,
                    None,
                    format!(
                        "does not match the checkpoint of epoch {} in {}: {} bytes, CRC-32 \
                         {:08x}; expected {} bytes, CRC-32 {:08x} (a write cut off, or files \
                         of different epochs); cannot resume",
                        c.epoch,
                        state_path.display(),
                        got.bytes,
                        got.crc32,
                        want.bytes,
                        want.crc32
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// PSNR of one condition of the held-out scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConditionPsnr {
    /// Condition name.
    pub condition: String,
    /// Frames measured.
    pub frames: usize,
    /// PSNR (dB) of the input against the canonical frame.
    pub input: f64,
    /// PSNR (dB) of the network output against the canonical frame.
    pub output: f64,
}

/// What a run produced.
#[derive(Clone, Debug)]
pub struct TrainReport {
    /// The run's state (loss log, best epoch).
    pub state: RunState,
    /// PSNR table of the best model on the held-out scene.
    pub psnr: Vec<ConditionPsnr>,
}

impl TrainReport {
    /// A human-readable summary: best epoch and the PSNR table.
    pub fn summary(&self) -> String {
        let s = &self.state;
        let mut out = format!(
            "held-out scene {}; best epoch {} (validation loss {:.6})\n",
            s.val_scene, s.best_epoch, s.best_val
        );
        out += &psnr_text(&self.psnr);
        out
    }
}

/// The PSNR table as text (one condition a line).
pub fn psnr_text(rows: &[ConditionPsnr]) -> String {
    let mut out = String::from("condition      frames  PSNR in (dB)  PSNR out (dB)\n");
    for r in rows {
        let _ = writeln!(
            out,
            "{:<14} {:>6}  {:>12.2}  {:>13.2}",
            r.condition, r.frames, r.input, r.output
        );
    }
    out
}

/// `(width, height)` of `net`.
fn net_size(net: &UNetConfig) -> (usize, usize) {
    (net.width as usize, net.height as usize)
}

/// A flat `N x C x H x W` array as a tensor.
fn tensor(v: Vec<f32>, n: usize, c: usize, (w, h): (usize, usize), device: &Device) -> Tensor<4> {
    Tensor::from_data(TensorData::new(v, [n, c, h, w]), device)
}

/// Runs `model` (inference) on normalised `N x C x H x W` data, returning the output
/// the same way.
pub fn infer(model: &UNet, x: Vec<f32>, n: usize, net: &UNetConfig, device: &Device) -> Vec<f32> {
    let t = tensor(x, n, net.in_channels as usize, net_size(net), device);
    to_vec(model.forward(t))
}

fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .as_slice::<f32>()
        .map(<[f32]>::to_vec)
        .unwrap_or_default()
}

/// The training loss of `out` against `target` (`N x C x H x W`, in `[-1, 1]`): the mean
/// squared error `mean(e^2)` of `e = out - target` (the paper's L2), plus, with
/// `grad_weight = w > 0`, `w * (mean(dx(e)^2) + mean(dy(e)^2)) / 2`, where `dx` and `dy`
/// are differences of horizontally and vertically adjacent pixels: the error of the
/// image gradients, which direct tracking follows. A scalar tensor.
pub fn loss(out: Tensor<4>, target: Tensor<4>, grad_weight: f64) -> Tensor<1> {
    let e = out - target;
    let l2 = e.clone().square().mean();
    let [_, _, h, w] = e.dims();
    if grad_weight == 0.0 || h < 2 || w < 2 {
        return l2;
    }
    let dx = e.clone().narrow(3, 1, w - 1) - e.clone().narrow(3, 0, w - 1);
    let dy = e.clone().narrow(2, 1, h - 1) - e.narrow(2, 0, h - 1);
    let grad = dx.square().mean() + dy.square().mean();
    l2 + grad.mul_scalar(grad_weight / 2.0)
}

/// The [`loss`] of `model` on `pairs` (inference, in batches of `batch`), the mean over
/// the batches weighted by their sizes.
pub fn validation_loss(
    model: &UNet,
    scenes: &[Scene],
    pairs: &[Pair],
    net: &UNetConfig,
    batch_size: usize,
    grad_weight: f64,
    device: &Device,
) -> f64 {
    let mut sum = 0.0f64;
    let mut count = 0usize;
    for chunk in pairs.chunks(batch_size.max(1)) {
        let Batch { x, y, n } = batch(scenes, chunk, net_size(net), None);
        let x = tensor(x, n, net.in_channels as usize, net_size(net), device);
        let y = tensor(y, n, net.out_channels as usize, net_size(net), device);
        let l = loss(model.forward(x), y, grad_weight);
        sum += f64::from(l.into_scalar::<f32>()) * n as f64;
        count += n;
    }
    sum / count.max(1) as f64
}

/// One Adam step on a batch with the [`loss`] of `grad_weight`; returns the batch loss
/// before the step.
///
/// `model` must live on an autodiff device.
#[allow(clippy::too_many_arguments)]
pub fn train_step(
    model: UNet,
    optim: &mut ModuleOptimizer,
    lr: f64,
    grad_weight: f64,
    Batch { x, y, n }: Batch,
    net: &UNetConfig,
    rng: &mut Rng,
    device: &Device,
) -> (UNet, f64) {
    let x = tensor(x, n, net.in_channels as usize, net_size(net), device);
    let y = tensor(y, n, net.out_channels as usize, net_size(net), device);
    let out = model.forward_train(x, rng);
    let loss = loss(out, y, grad_weight);
    let value = f64::from(loss.clone().into_scalar::<f32>());
    let grads = GradientsParams::from_grads(loss.backward(), &model);
    (optim.step(lr, model, grads), value)
}

/// A fresh Adam for the CAT: `beta1`, beta2 0.999, epsilon [`ADAM_EPSILON`].
pub fn adam(beta1: f64) -> ModuleOptimizer {
    AdamConfig::new()
        .with_beta_1(beta1 as f32)
        .with_epsilon(ADAM_EPSILON)
        .init()
}

/// Per-condition PSNR of the inputs and of `model`'s outputs against the canonical
/// frames of scene `dir`, at the network size. The input is compared with the output's
/// channels (gray: its luma); MSE is over all pixels of all frames of a condition, the
/// output is the network's float output mapped to `[0, 1]`.
///
/// # Errors
/// As [`load_scene`].
pub fn psnr_table(
    model: &UNet,
    dir: &Path,
    net: &UNetConfig,
    canonical: &str,
    stride: usize,
    device: &Device,
) -> Result<Vec<ConditionPsnr>> {
    let size = net_size(net);
    let (cin, cout) = (net.in_channels as usize, net.out_channels as usize);
    let sc = load_scene(dir, canonical, size, cin, cout, stride)?;
    let as_out = if cin == cout {
        None
    } else {
        Some(load_scene(dir, canonical, size, cout, cout, stride)?)
    };
    let scenes = std::slice::from_ref(&sc);
    let mut rows = Vec::new();
    for (c, name) in sc.conditions.iter().enumerate() {
        let (mut se_in, mut se_out, mut n) = (0.0f64, 0.0f64, 0usize);
        let frames: Vec<Pair> = (0..sc.targets.len())
            .map(|frame| Pair {
                scene: 0,
                condition: c,
                frame,
            })
            .collect();
        for chunk in frames.chunks(16) {
            let Batch { x, y, n: len } = batch(scenes, chunk, size, None);
            let out = infer(model, x, len, net, device);
            for (o, t) in out.iter().zip(&y) {
                se_out += f64::from(denormalise(*o) - denormalise(*t)).powi(2);
            }
            n += y.len();
        }
        for p in &frames {
            let inp = match &as_out {
                Some(s) => &s.inputs[c][p.frame],
                None => &sc.inputs[c][p.frame],
            };
            for (a, b) in inp.data.iter().zip(&sc.targets[p.frame].data) {
                se_in += ((f64::from(*a) - f64::from(*b)) / 255.0).powi(2);
            }
        }
        rows.push(ConditionPsnr {
            condition: name.clone(),
            frames: frames.len(),
            input: psnr_db(se_in / n.max(1) as f64, 1.0),
            output: psnr_db(se_out / n.max(1) as f64, 1.0),
        });
    }
    Ok(rows)
}

fn write_text(path: &Path, text: &str) -> Result<()> {
    write_atomically(path, text.as_bytes())
}

fn loss_csv(log: &[EpochLog]) -> String {
    let mut s = String::from("epoch,train_loss,val_loss,seconds,ms_per_step\n");
    for e in log {
        let _ = writeln!(
            s,
            "{},{:.6},{:.6},{:.1},{:.1}",
            e.epoch, e.train_loss, e.val_loss, e.seconds, e.ms_per_step
        );
    }
    s
}

fn psnr_csv(rows: &[ConditionPsnr]) -> String {
    let mut s = String::from("condition,frames,psnr_input_db,psnr_output_db\n");
    for r in rows {
        let _ = writeln!(
            s,
            "{},{},{:.3},{:.3}",
            r.condition, r.frames, r.input, r.output
        );
    }
    s
}

/// The scenes of a leave-one-scene-out run: folders, names, and the held-out one.
struct Split {
    dirs: Vec<PathBuf>,
    names: Vec<String>,
    val: usize,
}

impl Split {
    /// The scenes of `opts.data`, holding out `opts.val_scene` (default: the last).
    fn of(opts: &TrainOptions) -> Result<Split> {
        let dirs = scene_dirs(&opts.data)?;
        let names: Vec<String> = dirs
            .iter()
            .map(|d| {
                d.file_name()
                    .unwrap_or_default()
                    .to_string_lossy()
                    .into_owned()
            })
            .collect();
        if dirs.len() < 2 {
            return Err(Error::Usage(format!(
                "{}: leave-one-scene-out needs at least 2 scenes, found {}",
                opts.data.display(),
                dirs.len()
            )));
        }
        let val = match &opts.val_scene {
            Some(v) => names.iter().position(|n| n == v).ok_or_else(|| {
                Error::Usage(format!(
                    "validation scene {v:?} is not in {} (scenes: {})",
                    opts.data.display(),
                    names.join(", ")
                ))
            })?,
            None => dirs.len() - 1,
        };
        Ok(Split { dirs, names, val })
    }

    /// The training scenes at the augmentation size, and the held-out scene at the network
    /// size.
    fn load(&self, opts: &TrainOptions) -> Result<(Vec<Scene>, [Scene; 1])> {
        let net = &opts.net;
        let size = net_size(net);
        let aug = (
            ((size.0 as f64 * opts.aug_scale).round() as usize).max(size.0),
            ((size.1 as f64 * opts.aug_scale).round() as usize).max(size.1),
        );
        let (cin, cout) = (net.in_channels as usize, net.out_channels as usize);
        let mut train = Vec::new();
        for (i, d) in self.dirs.iter().enumerate() {
            if i != self.val {
                train.push(load_scene(
                    d,
                    &opts.canonical,
                    aug,
                    cin,
                    cout,
                    opts.frame_stride,
                )?);
            }
        }
        let val = load_scene(
            &self.dirs[self.val],
            &opts.canonical,
            size,
            cin,
            cout,
            opts.val_stride,
        )?;
        Ok((train, [val]))
    }
}

/// The model, optimizer and run state to train from: `out`'s last checkpoint with
/// `--resume`, else a fresh seeded network (and `net.json` written).
fn start(
    opts: &TrainOptions,
    md: &ModelDir,
    split: &Split,
    train_scenes: &[Scene],
    ad: &Device,
) -> Result<(UNet, ModuleOptimizer, RunState)> {
    let (net, dropout) = (opts.net, opts.dropout_levels);
    if opts.resume {
        let f = md.read_net()?;
        if f.net != net || f.dropout_levels != dropout {
            return Err(Error::Usage(format!(
                "{}: the checkpoint is for another network configuration",
                md.file("net.json").display()
            )));
        }
        let state_path = md.file(STATE_FILE);
        let text = std::fs::read_to_string(&state_path).map_err(|e| Error::io(&state_path, e))?;
        let state: RunState = serde_json::from_str(&text)
            .map_err(|e| Error::format(&state_path, Some(e.line()), e.to_string()))?;
        Checkpoint::verify(md, &state, &state_path)?;
        let model = load_model(&net, dropout, &md.file(LAST_FILE), ad)?;
        let last_optim = md.file(LAST_OPTIM_FILE);
        let optim = adam(opts.beta1).load(&last_optim).map_err(|e| {
            Error::format(&last_optim, None, format!("cannot load the optimizer: {e}"))
        })?;
        return Ok((model, optim, state));
    }
    md.write_net(&NetFile {
        net,
        dropout_levels: dropout,
        canonical: opts.canonical.clone(),
    })?;
    let state = RunState {
        best_val: f64::INFINITY,
        val_scene: split.names[split.val].clone(),
        train_scenes: train_scenes.iter().map(|s| s.name.clone()).collect(),
        ..RunState::default()
    };
    Ok((
        UNet::new(&net, dropout, opts.seed, ad)?,
        adam(opts.beta1),
        state,
    ))
}

/// One epoch: the shuffled training pairs in batches, then the validation loss. Returns
/// the trained model and the epoch's log line.
#[allow(clippy::too_many_arguments)]
fn run_epoch(
    opts: &TrainOptions,
    epoch: usize,
    mut model: UNet,
    optim: &mut ModuleOptimizer,
    state: &RunState,
    (train_scenes, train_pairs): (&[Scene], &[Pair]),
    (val, val_pairs): (&[Scene], &[Pair]),
    ad: &Device,
) -> Result<(UNet, EpochLog)> {
    let t0 = Instant::now();
    let size = net_size(&opts.net);
    let steps = train_pairs.len().div_ceil(opts.batch);
    let mut rng = Rng::stream(opts.seed, epoch as u64 + 1);
    let mut order = train_pairs.to_vec();
    rng.shuffle(&mut order);
    let label = match state.log.last() {
        Some(l) => format!(
            "epoch {}/{} (last: train {:.4} val {:.4})",
            epoch + 1,
            opts.epochs,
            l.train_loss,
            l.val_loss
        ),
        None => format!("epoch {}/{}", epoch + 1, opts.epochs),
    };
    let bar = Progress::new(label, steps as u64, opts.quiet);
    let (mut sum, mut count) = (0.0f64, 0usize);
    for chunk in order.chunks(opts.batch) {
        let b = batch(train_scenes, chunk, size, Some(&mut rng));
        let loss;
        (model, loss) = train_step(
            model,
            optim,
            opts.lr,
            opts.grad_weight,
            b,
            &opts.net,
            &mut rng,
            ad,
        );
        if !loss.is_finite() {
            return Err(Error::Invalid(format!(
                "training diverged at epoch {}: loss {loss}",
                epoch + 1
            )));
        }
        sum += loss * chunk.len() as f64;
        count += chunk.len();
        bar.inc(1);
    }
    bar.finish();
    let train_s = t0.elapsed().as_secs_f64();
    let val_loss = validation_loss(
        &model.valid(),
        val,
        val_pairs,
        &opts.net,
        opts.batch,
        opts.grad_weight,
        &opts.device,
    );
    let log = EpochLog {
        epoch: epoch + 1,
        train_loss: sum / count.max(1) as f64,
        val_loss,
        seconds: t0.elapsed().as_secs_f64(),
        ms_per_step: train_s * 1000.0 / steps.max(1) as f64,
    };
    Ok((model, log))
}

/// File of the last epoch's weights (for `--resume`).
const LAST_FILE: &str = "last.bpk";
/// File of the last epoch's Adam state (for `--resume`).
const LAST_OPTIM_FILE: &str = "last-optim.bpk";
/// File of the run state (written last each epoch, stamped with a [`Checkpoint`]).
pub const STATE_FILE: &str = "state.json";

/// Trains a CAT as `opts` says, writing the model folder `opts.out`: per epoch (see the
/// module docs) the best weights by validation loss, the last weights and Adam state,
/// `state.json` and `loss.csv`; at the end `psnr.csv` and the exported `model.catf`.
///
/// # Errors
/// Bad options (zero batch or epochs, beta1 outside `[0, 1)`, a negative or non-finite
/// gradient weight, `aug_scale < 1`, unknown validation scene, fewer
/// than two scenes), unreadable data, a failed write, or a checkpoint that does not
/// match on `--resume`.
pub fn train(opts: &TrainOptions) -> Result<TrainReport> {
    validate(&opts.net, opts.dropout_levels)?;
    if opts.batch == 0 || opts.epochs == 0 {
        return Err(Error::Usage("batch and epochs must be positive".into()));
    }
    if !(0.0..1.0).contains(&opts.beta1) {
        return Err(Error::Usage(format!(
            "Adam's beta1 must be in [0, 1), got {}",
            opts.beta1
        )));
    }
    if !(opts.grad_weight >= 0.0 && opts.grad_weight.is_finite()) {
        return Err(Error::Usage(format!(
            "the gradient loss weight must be finite and at least 0, got {}",
            opts.grad_weight
        )));
    }
    if !(opts.aug_scale >= 1.0 && opts.aug_scale <= 4.0) {
        return Err(Error::Usage(format!(
            "augmentation scale must be in [1, 4], got {}",
            opts.aug_scale
        )));
    }
    let split = Split::of(opts)?;
    let (train_scenes, val) = split.load(opts)?;
    let (train_pairs, val_pairs) = (pairs(&train_scenes), pairs(&val));
    let md = ModelDir::new(&opts.out);
    let ad = opts.device.clone().autodiff();
    let (mut model, mut optim, mut state) = start(opts, &md, &split, &train_scenes, &ad)?;
    let start_epoch = state.log.len();
    let run_start = Instant::now();
    for epoch in start_epoch..opts.epochs {
        let log;
        (model, log) = run_epoch(
            opts,
            epoch,
            model,
            &mut optim,
            &state,
            (&train_scenes, &train_pairs),
            (&val, &val_pairs),
            &ad,
        )?;
        if log.val_loss < state.best_val {
            state.best_val = log.val_loss;
            state.best_epoch = epoch + 1;
            save_model(&model.valid(), &md.file(MODEL_FILE))?;
        }
        save_model(&model, &md.file(LAST_FILE))?;
        let last_optim = md.file(LAST_OPTIM_FILE);
        let optim_bytes = optim
            .into_bytes()
            .map_err(|err| Error::format(&last_optim, None, format!("cannot save: {err}")))?;
        write_atomically(&last_optim, &optim_bytes)?;
        let done = epoch + 1 - start_epoch;
        let left =
            run_start.elapsed().as_secs_f64() / done as f64 * (opts.epochs - epoch - 1) as f64;
        if !opts.quiet {
            eprintln!(
                "epoch {}: train loss {:.6}, validation loss {:.6}{} ({:.0} s, {:.0} ms/step, about {:.0} s left)",
                log.epoch,
                log.train_loss,
                log.val_loss,
                if state.best_epoch == log.epoch { " (best)" } else { "" },
                log.seconds,
                log.ms_per_step,
                left
            );
        }
        state.log.push(log);
        // state.json last, stamped with what the files above hold.
        state.checkpoint = Some(Checkpoint::of(&md, state.log.len(), state.best_epoch)?);
        let json =
            serde_json::to_string_pretty(&state).map_err(|e| Error::Invalid(e.to_string()))?;
        write_text(&md.file(STATE_FILE), &(json + "\n"))?;
        write_text(&md.file("loss.csv"), &loss_csv(&state.log))?;
    }
    let best = load_model(&opts.net, 0, &md.file(MODEL_FILE), &opts.device)?;
    let psnr = psnr_table(
        &best,
        &split.dirs[split.val],
        &opts.net,
        &opts.canonical,
        opts.val_stride,
        &opts.device,
    )?;
    write_text(&md.file("psnr.csv"), &psnr_csv(&psnr))?;
    export(&best, &opts.net, &md.file(FLOAT_FILE))?;
    Ok(TrainReport { state, psnr })
}
