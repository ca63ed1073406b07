//! The `--dataset` option of every tracking command, and loading any supported dataset into
//! the same in-memory sequence.
//!
//! # Forms
//! | text | dataset | reader |
//! |---|---|---|
//! | `tum:DIR` or a bare `DIR` | a TUM RGB-D layout folder (also what `host-sim synth` writes) | [`crate::data::tum`] |
//! | `ethl:ROOT/SEQ/COND` or `ethl:DIR` | ETHL (Park et al. 2017), e.g. `ethl:data/ethl/ethl1/global` | [`crate::data::ethl`] |
//! | `vkitti:ROOT/SEQ/COND` | Virtual KITTI 1.3.1 (`0001/clone`) or 2.0 (`Scene01/clone`) | [`crate::data::vkitti`] |
//! | `kitti:ROOT/SEQ[@COND]` | KITTI odometry stereo, e.g. `kitti:data/kitti/05@dark` | [`crate::data::kitti`] |
//!
//! A text whose part before the first `:` is not a word of lowercase letters (such as a path
//! with a colon further on) is a TUM folder; an unknown word such as `vkiti:` is a usage
//! error unless a file of that exact name exists.
//! The KITTI condition is the paper's affine change `I' = clamp(a I + b)`: `@clone`
//! (`a` 1, `b` 0), `@light` (1.5, 0.1), `@dark` (0.8, -0.2), or numbers `@a,b`.
//!
//! # Opening
//! [`DatasetSpec::open`] gives the sequence behind the reader trait
//! ([`crate::data::reader::SequenceReader`]); [`crate::data::reader::load_dataset`] loads
//! it at the working size, the same way for every dataset.

use crate::data::camera::Camera;
use crate::data::kind::DatasetKind;
use crate::data::reader::SequenceReader;
use crate::data::stereo::StereoParams;
use crate::data::tum::{Sequence, SequenceOptions};
use crate::data::{ethl, kitti, vkitti};
use crate::{Error, Result};
use std::fmt;
use std::path::{Path, PathBuf};

/// A dataset sequence named on the command line (see the module docs for the forms).
#[derive(Clone, Debug, PartialEq)]
pub enum DatasetSpec {
    /// A TUM RGB-D layout folder.
    Tum(PathBuf),
    /// An ETHL condition folder, or `ROOT/SEQ/COND` resolved by [`ethl::resolve`].
    Ethl(PathBuf),
    /// A Virtual KITTI sequence in one condition.
    Vkitti {
        /// The dataset root (holding `vkitti_1.3.1_rgb/...` or `Scene01/...`).
        root: PathBuf,
        /// Sequence (`0001`, ... or `Scene01`, ...).
        seq: String,
        /// Condition (`clone`, `morning`, `overcast`, `sunset`, `fog`, `rain`, `15-deg-left`, ...).
        cond: String,
    },
    /// A KITTI odometry sequence, optionally under an affine brightness change.
    Kitti {
        /// The dataset root (holding `sequences/` and `poses/`).
        root: PathBuf,
        /// Sequence number as in the folder name (`00` ..= `21`).
        seq: String,
        /// `(a, b)` of `I' = clamp(a I + b, 0, 1)`, or `None` for the images as they are.
        affine: Option<(f32, f32)>,
    },
}

fn usage_forms() -> &'static str {
    "expected tum:DIR, ethl:ROOT/SEQ/COND, vkitti:ROOT/SEQ/COND, kitti:ROOT/SEQ[@light|@dark|@clone|@a,b] \
     or a TUM folder"
}

fn nonempty<'a>(text: &str, rest: &'a str) -> Result<&'a str> {
    if rest.is_empty() {
        return Err(Error::Usage(format!(
            "--dataset {text:?}: no path; {}",
            usage_forms()
        )));
    }
    Ok(rest)
}

/// Splits `ROOT/SEQ` into the root (`.` when absent) and the last component.
fn split_last(text: &str, path: &Path, what: &str) -> Result<(PathBuf, String)> {
    let name = path
        .file_name()
        .and_then(|s| s.to_str())
        .filter(|s| !s.is_empty())
        .ok_or_else(|| {
            Error::Usage(format!(
                "--dataset {text:?}: {} has no {what} name; {}",
                path.display(),
                usage_forms()
            ))
        })?;
    let root = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    Ok((root, name.to_string()))
}

impl DatasetSpec {
    /// Parses the `--dataset` text (see the module docs).
    ///
    /// # Errors
    /// [`Error::Usage`] naming the text: an empty path, a missing sequence or condition, an
    /// unknown KITTI condition, an unknown dataset prefix.
    pub fn parse(text: &str) -> Result<DatasetSpec> {
        if text.is_empty() {
            return Err(Error::Usage(format!(
                "--dataset is empty; {}",
                usage_forms()
            )));
        }
        let prefixed = text
            .split_once(':')
            .filter(|(k, _)| k.len() >= 2 && k.bytes().all(|b| b.is_ascii_lowercase()));
        let Some((kind, rest)) = prefixed else {
            return Ok(DatasetSpec::Tum(PathBuf::from(text)));
        };
        match kind {
            "tum" => Ok(DatasetSpec::Tum(PathBuf::from(nonempty(text, rest)?))),
            "ethl" => Ok(DatasetSpec::Ethl(PathBuf::from(nonempty(text, rest)?))),
            "vkitti" => {
                let path = Path::new(nonempty(text, rest)?);
                let (rest, cond) = split_last(text, path, "condition")?;
                if rest == Path::new(".") && path.parent().is_none_or(|p| p.as_os_str().is_empty())
                {
                    return Err(Error::Usage(format!(
                        "--dataset {text:?}: expected vkitti:ROOT/SEQ/COND, e.g. vkitti:data/vkitti/0001/clone"
                    )));
                }
                let (root, seq) = split_last(text, &rest, "sequence")?;
                Ok(DatasetSpec::Vkitti { root, seq, cond })
            }
            "kitti" => {
                let rest = nonempty(text, rest)?;
                let (path, affine) = match rest.rsplit_once('@') {
                    Some((p, c)) => (p, Some(parse_affine(text, c)?)),
                    None => (rest, None),
                };
                let (root, seq) = split_last(text, Path::new(nonempty(text, path)?), "sequence")?;
                Ok(DatasetSpec::Kitti { root, seq, affine })
            }
            other => {
                if Path::new(text).exists() {
                    Ok(DatasetSpec::Tum(PathBuf::from(text)))
                } else {
                    Err(Error::Usage(format!(
                        "--dataset {text:?}: unknown dataset kind {other:?}; {}",
                        usage_forms()
                    )))
                }
            }
        }
    }

    /// The dataset family.
    pub fn kind(&self) -> DatasetKind {
        match self {
            DatasetSpec::Tum(_) => DatasetKind::Tum,
            DatasetSpec::Ethl(_) => DatasetKind::Ethl,
            DatasetSpec::Vkitti { .. } => DatasetKind::Vkitti,
            DatasetSpec::Kitti { .. } => DatasetKind::Kitti,
        }
    }

    /// Opens the sequence with its reader: lists and checks its frames, reads its
    /// calibration and ground truth. `camera` overrides the stored images' intrinsics
    /// (`--camera`); `stereo` is KITTI's block matching.
    ///
    /// # Errors
    /// Everything the reader reports, naming the file (and line): missing folders or
    /// conditions (listing the ones that exist), missing frames, malformed lists, poses or
    /// calibration, a first frame of the wrong size or type; [`Error::Usage`] for
    /// `--camera` with KITTI and for bad stereo parameters.
    pub fn open(
        &self,
        camera: Option<Camera>,
        stereo: &StereoParams,
    ) -> Result<Box<dyn SequenceReader>> {
        Ok(match self {
            DatasetSpec::Tum(dir) => Box::new(Sequence::open(
                dir,
                &SequenceOptions {
                    camera,
                    ..SequenceOptions::default()
                },
            )?),
            DatasetSpec::Ethl(path) => Box::new(ethl::open(path, camera)?),
            DatasetSpec::Vkitti { root, seq, cond } => {
                Box::new(vkitti::VkittiSequence::open(root, seq, cond, camera)?)
            }
            DatasetSpec::Kitti { root, seq, affine } => {
                if camera.is_some() {
                    return Err(Error::Usage(
                        "--camera does not apply to KITTI: intrinsics and baseline come from the sequence's calib.txt"
                            .into(),
                    ));
                }
                stereo.validate()?;
                let mut s = kitti::KittiSequence::open(root, seq, *affine)?;
                s.stereo = *stereo;
                Box::new(s)
            }
        })
    }
}

fn parse_affine(text: &str, cond: &str) -> Result<(f32, f32)> {
    if let Some(ab) = kitti::affine_condition(cond) {
        return Ok(ab);
    }
    let bad = || {
        Error::Usage(format!(
            "--dataset {text:?}: unknown KITTI condition {cond:?}; expected clone, light, dark or a,b (I' = a I + b)"
        ))
    };
    let (a, b) = cond.split_once(',').ok_or_else(bad)?;
    let (a, b): (f32, f32) = (
        a.trim().parse().map_err(|_| bad())?,
        b.trim().parse().map_err(|_| bad())?,
    );
    if !(a.is_finite() && b.is_finite() && a > 0.0) {
        return Err(bad());
    }
    Ok((a, b))
}

impl fmt::Display for DatasetSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DatasetSpec::Tum(p) => write!(f, "tum:{}", p.display()),
            DatasetSpec::Ethl(p) => write!(f, "ethl:{}", p.display()),
            DatasetSpec::Vkitti { root, seq, cond } => {
                write!(f, "vkitti:{}", root.join(seq).join(cond).display())
            }
            DatasetSpec::Kitti { root, seq, affine } => {
                write!(f, "kitti:{}", root.join(seq).display())?;
                match affine {
                    Some((a, b)) => write!(f, "@{a},{b}"),
                    None => Ok(()),
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_every_form() {
        assert_eq!(
            DatasetSpec::parse("data/seq").unwrap(),
            DatasetSpec::Tum("data/seq".into())
        );
        assert_eq!(
            DatasetSpec::parse("tum:/a/b").unwrap(),
            DatasetSpec::Tum("/a/b".into())
        );
        assert_eq!(
            DatasetSpec::parse("ethl:r/ethl1/global").unwrap(),
            DatasetSpec::Ethl("r/ethl1/global".into())
        );
        assert_eq!(
            DatasetSpec::parse("vkitti:/d/vk/0001/clone/").unwrap(),
            DatasetSpec::Vkitti {
                root: "/d/vk".into(),
                seq: "0001".into(),
                cond: "clone".into()
            }
        );
        assert_eq!(
            DatasetSpec::parse("vkitti:0001/sunset").unwrap(),
            DatasetSpec::Vkitti {
                root: ".".into(),
                seq: "0001".into(),
                cond: "sunset".into()
            }
        );
        assert_eq!(
            DatasetSpec::parse("kitti:/k/05@dark").unwrap(),
            DatasetSpec::Kitti {
                root: "/k".into(),
                seq: "05".into(),
                affine: Some((0.8, -0.2))
            }
        );
        assert_eq!(
            DatasetSpec::parse("kitti:/k/05@1.2,-0.05").unwrap(),
            DatasetSpec::Kitti {
                root: "/k".into(),
                seq: "05".into(),
                affine: Some((1.2, -0.05))
            }
        );
        assert_eq!(
            DatasetSpec::parse("kitti:/k/00").unwrap().to_string(),
            "kitti:/k/00"
        );
        // A path with a colon that is not a dataset prefix.
        assert_eq!(
            DatasetSpec::parse("/x/a:b").unwrap(),
            DatasetSpec::Tum("/x/a:b".into())
        );
        assert_eq!(
            DatasetSpec::parse("kitti:/k/05").unwrap().kind(),
            DatasetKind::Kitti
        );
    }

    #[test]
    fn bad_specs_are_usage_errors() {
        for (text, want) in [
            ("", "empty"),
            ("ethl:", "no path"),
            ("vkitti:clone", "vkitti:ROOT/SEQ/COND"),
            ("kitti:/k/05@dim", "unknown KITTI condition"),
            ("kitti:/k/05@-1,0", "unknown KITTI condition"),
            ("kitti:@light", "no path"),
            ("vkiti:/nowhere/0001/clone", "unknown dataset kind"),
        ] {
            let e = DatasetSpec::parse(text).unwrap_err();
            assert!(matches!(e, Error::Usage(_)), "{text}: {e}");
            assert!(e.to_string().contains(want), "{text}: {e}");
        }
    }
}
