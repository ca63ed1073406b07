//! The dataset families and what each one fixes: its name, its canonical condition (where
//! relocalization maps are made), the paper's segment lengths of its errors, its tracker
//! preset, and how the sequences and conditions under one of its roots are found.
//!
//! | kind | canonical condition | segments (m) | tracker preset |
//! |---|---|---|---|
//! | `tum` | `static` | 0.25, 0.5, 1, 2, 3 | [`Config::ethl`] |
//! | `ethl` | `static` | 0.25, 0.5, 1, 2, 3 | [`Config::ethl`] |
//! | `vkitti` | `overcast` | 25, 50, 100, 200, 300 | [`Config::vkitti`] |
//! | `kitti` | `clone` (the images as recorded) | 100, 200, 400, 600, 800 | [`Config::kitti`] with the sequence's `fx * baseline` |
//!
//! The indoor RGB-D kinds (`tum`, `ethl`) are what the board runs on: their
//! [`DatasetKind::board_preset`] is the firmware's [`Config::embedded`] (the same pyramid and
//! thresholds as [`Config::ethl`], with point caps that fit a Cortex-M7's RAM).

use crate::data::reader::DepthKind;
use crate::data::spec::DatasetSpec;
use crate::data::{ethl, kitti, vkitti};
use crate::{Error, Result};
use std::path::Path;
use tracker_core::Config;

/// Segment lengths of the paper's ETHL tables (m); also used for the TUM layout.
pub const ETHL_SEGMENTS_M: [f64; 5] = [0.25, 0.5, 1.0, 2.0, 3.0];
/// Segment lengths of the paper's Virtual KITTI tables (m).
pub const VKITTI_SEGMENTS_M: [f64; 5] = [25.0, 50.0, 100.0, 200.0, 300.0];
/// Segment lengths of the KITTI odometry benchmark as the paper uses them (m).
pub const KITTI_SEGMENTS_M: [f64; 5] = [100.0, 200.0, 400.0, 600.0, 800.0];

/// A family of datasets (`--kind`, and the prefix of `--dataset`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum DatasetKind {
    /// TUM RGB-D layout: one sequence a folder (what `host-sim synth` writes); not a root
    /// of sequences, so not a `--kind`.
    #[value(skip)]
    Tum,
    /// ETHL (Park et al. 2017): indoor RGB-D, five lighting conditions.
    Ethl,
    /// Virtual KITTI 1.3.1 or 2.0: synthetic driving, RGB-D, weather and time of day.
    Vkitti,
    /// KITTI odometry: stereo driving, with the paper's affine `light` and `dark`.
    Kitti,
}

/// A sequence under a dataset root with its conditions, each as a loadable spec.
pub type SequenceConditions = (String, Vec<(String, DatasetSpec)>);

impl DatasetKind {
    /// Every kind.
    pub const ALL: [DatasetKind; 4] = [
        DatasetKind::Tum,
        DatasetKind::Ethl,
        DatasetKind::Vkitti,
        DatasetKind::Kitti,
    ];

    /// Lowercase name, as in `--kind` and the `--dataset` prefix.
    pub const fn name(self) -> &'static str {
        match self {
            DatasetKind::Tum => "tum",
            DatasetKind::Ethl => "ethl",
            DatasetKind::Vkitti => "vkitti",
            DatasetKind::Kitti => "kitti",
        }
    }

    /// The paper's canonical condition: ETHL (and TUM) `static`, Virtual KITTI `overcast`,
    /// KITTI `clone` (the images as recorded).
    pub const fn canonical(self) -> &'static str {
        match self {
            DatasetKind::Tum | DatasetKind::Ethl => "static",
            DatasetKind::Vkitti => "overcast",
            DatasetKind::Kitti => "clone",
        }
    }

    /// The paper's segment lengths for this dataset (m).
    pub const fn segments(self) -> &'static [f64] {
        match self {
            DatasetKind::Tum | DatasetKind::Ethl => &ETHL_SEGMENTS_M,
            DatasetKind::Vkitti => &VKITTI_SEGMENTS_M,
            DatasetKind::Kitti => &KITTI_SEGMENTS_M,
        }
    }

    /// The tracker preset: [`Config::ethl`] for TUM and ETHL, [`Config::vkitti`], and
    /// [`Config::kitti`] with the sequence's `fx * baseline` when the depth is disparity.
    pub const fn preset(self, depth: DepthKind) -> Config {
        match (self, depth) {
            (_, DepthKind::Disparity { fx_baseline }) => Config::kitti(fx_baseline),
            (DatasetKind::Vkitti, DepthKind::Metric) => Config::vkitti(),
            _ => Config::ethl(),
        }
    }

    /// The preset the firmware runs on this kind of data, when it runs on it: the indoor
    /// RGB-D kinds get [`Config::embedded`], the driving datasets none.
    pub const fn board_preset(self) -> Option<Config> {
        match self {
            DatasetKind::Tum | DatasetKind::Ethl => Some(Config::embedded()),
            DatasetKind::Vkitti | DatasetKind::Kitti => None,
        }
    }

    /// The name of condition `name` in this dataset's tables: ETHL folder aliases
    /// (`loc_glo`, `flash`, ...) become the canonical names, other kinds keep the name.
    pub fn condition_name(self, name: &str) -> String {
        match self {
            DatasetKind::Ethl => ethl::canonical_condition(name).unwrap_or(name).to_string(),
            _ => name.to_string(),
        }
    }

    /// Every sequence under `root` with its conditions, as the kind's reader lists them:
    /// ETHL nested or flat folders ([`ethl::sequences`]), Virtual KITTI condition folders
    /// ([`vkitti::sequences`]), and KITTI sequences in each of [`kitti::CONDITIONS`].
    ///
    /// # Errors
    /// A root that is not of this kind (listing what it holds, from the readers);
    /// [`Error::Usage`] for [`DatasetKind::Tum`], whose folder is one sequence.
    pub fn sequences(self, root: &Path) -> Result<Vec<SequenceConditions>> {
        let listed = match self {
            DatasetKind::Ethl => ethl::sequences(root)?
                .into_iter()
                .map(|(seq, conds)| {
                    let conds = conds
                        .into_iter()
                        .map(|(c, dir)| (c.to_string(), DatasetSpec::Ethl(dir)))
                        .collect();
                    (seq, conds)
                })
                .collect(),
            DatasetKind::Vkitti => vkitti::sequences(root)?
                .into_iter()
                .map(|(seq, conds)| {
                    let conds = conds
                        .into_iter()
                        .map(|cond| {
                            let spec = DatasetSpec::Vkitti {
                                root: root.to_path_buf(),
                                seq: seq.clone(),
                                cond: cond.clone(),
                            };
                            (cond, spec)
                        })
                        .collect();
                    (seq, conds)
                })
                .collect(),
            DatasetKind::Kitti => kitti::sequences(root)?
                .into_iter()
                .map(|seq| {
                    let conds = kitti::CONDITIONS
                        .iter()
                        .map(|&c| {
                            let spec = DatasetSpec::Kitti {
                                root: root.to_path_buf(),
                                seq: seq.clone(),
                                affine: (c != "clone").then(|| kitti::affine_condition(c)).flatten(),
                            };
                            (c.to_string(), spec)
                        })
                        .collect();
                    (seq, conds)
                })
                .collect(),
            DatasetKind::Tum => {
                return Err(Error::Usage(
                    "--kind: expected ethl, vkitti or kitti (a TUM folder is one sequence: use --dataset)"
                        .into(),
                ))
            }
        };
        Ok(listed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::ValueEnum;

    #[test]
    fn kinds_own_their_facts() {
        assert_eq!(DatasetKind::Ethl.canonical(), "static");
        assert_eq!(DatasetKind::Vkitti.canonical(), "overcast");
        assert_eq!(DatasetKind::Kitti.canonical(), "clone");
        assert_eq!(DatasetKind::Ethl.preset(DepthKind::Metric), Config::ethl());
        assert_eq!(
            DatasetKind::Vkitti.preset(DepthKind::Metric),
            Config::vkitti()
        );
        let k = DatasetKind::Kitti.preset(DepthKind::Disparity { fx_baseline: 190.0 });
        assert_eq!(k, Config::kitti(190.0));
        assert_eq!(DatasetKind::Kitti.segments(), &KITTI_SEGMENTS_M);
        assert_eq!(DatasetKind::Vkitti.segments()[0], 25.0);
        assert_eq!(DatasetKind::Tum.segments(), &ETHL_SEGMENTS_M);
        assert_eq!(DatasetKind::Ethl.board_preset(), Some(Config::embedded()));
        assert_eq!(DatasetKind::Kitti.board_preset(), None);
        assert_eq!(DatasetKind::Ethl.condition_name("loc_glo"), "local+global");
        assert_eq!(DatasetKind::Vkitti.condition_name("loc_glo"), "loc_glo");
        // `--kind` takes the roots of sequences only, by the names of `name()`.
        let names: Vec<String> = DatasetKind::value_variants()
            .iter()
            .filter_map(|k| k.to_possible_value().map(|v| v.get_name().to_string()))
            .collect();
        assert_eq!(names, ["ethl", "vkitti", "kitti"]);
        for k in DatasetKind::value_variants() {
            assert_eq!(DatasetKind::from_str(k.name(), false), Ok(*k));
        }
        assert!(DatasetKind::from_str("tum", false).is_err());
    }
}
