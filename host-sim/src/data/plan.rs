//! Which frames of a dataset are evaluated together: the same frames in every condition of
//! a sequence ([`ConditionFrames`], [`pair_conditions`]), a sequence's conditions checked
//! against its canonical one ([`SequencePlan`]), and every sequence of a dataset root
//! ([`discover`]).
//!
//! # Checks and skips
//! Every condition is opened first. A condition the reader rejects (missing folder, missing
//! images, unreadable calibration, ...) is skipped with the reader's error, which names the
//! file. When the sequence has its canonical condition, every other condition must span the
//! same frames (first and last frame identifier, see [`pair_conditions`]): one that does not
//! ("mismatched frame counts") is skipped; frames missing inside the span of some condition
//! are left out of every condition. A sequence without its canonical condition gets visual
//! odometry only. Each skip is noted in the plan; nothing here is fatal.

use crate::data::camera::Camera;
use crate::data::kind::DatasetKind;
use crate::data::spec::DatasetSpec;
use crate::data::stereo::StereoParams;
use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// The frames of one sequence in one condition, by an identifier that is the same for the
/// same frame in every condition of the sequence: the frame number (Virtual KITTI, KITTI)
/// or the colour timestamp in microseconds (TUM layout, ETHL).
#[derive(Clone, Debug, PartialEq)]
pub struct ConditionFrames {
    /// The condition's name (the spec as given).
    pub condition: String,
    /// The folder the frames were listed from.
    pub source: PathBuf,
    /// Frame identifiers, increasing.
    pub ids: Vec<u64>,
}

impl ConditionFrames {
    /// Lists the frames of `spec` without loading any image beyond what opening checks.
    ///
    /// # Errors
    /// As [`DatasetSpec::open`].
    pub fn of(spec: &DatasetSpec, camera: Option<Camera>) -> Result<ConditionFrames> {
        let reader = spec.open(camera, &StereoParams::default())?;
        Ok(ConditionFrames {
            condition: spec.to_string(),
            source: reader.opened().dir.to_path_buf(),
            ids: reader.frame_ids(),
        })
    }

    /// Position of frame `id` in this condition.
    pub fn index_of(&self, id: u64) -> Option<usize> {
        self.ids.binary_search(&id).ok()
    }
}

/// The frames shared by several conditions of one sequence (training pairs, teach and repeat).
#[derive(Clone, Debug, PartialEq)]
pub struct Pairing {
    /// Identifiers present in every condition, increasing.
    pub ids: Vec<u64>,
    /// Per condition, the identifiers it lacks (they are left out of `ids`); only
    /// conditions that lack some are listed.
    pub skipped: Vec<(String, Vec<u64>)>,
}

/// Pairs the same frames across conditions.
///
/// Conditions of one sequence show the same trajectory, so they must span the same frames:
/// when their first or last identifiers differ (a truncated or different sequence), that is
/// an error naming both. Frames missing inside the common span of some condition are left
/// out of every condition and reported in [`Pairing::skipped`].
///
/// # Errors
/// [`Error::Invalid`] for no conditions, a condition without frames, or mismatched spans.
pub fn pair_conditions(sets: &[ConditionFrames]) -> Result<Pairing> {
    let first = sets
        .first()
        .ok_or_else(|| Error::Invalid("pairing conditions: none given".into()))?;
    for s in sets {
        if s.ids.is_empty() {
            return Err(Error::Invalid(format!(
                "{}: condition {} has no frames",
                s.source.display(),
                s.condition
            )));
        }
    }
    let span = |s: &ConditionFrames| (s.ids[0], s.ids[s.ids.len() - 1]);
    for s in &sets[1..] {
        if span(s) != span(first) {
            return Err(Error::Invalid(format!(
                "mismatched frame counts between conditions: {} ({}) has {} frames ({} ..= {}), \
                 {} ({}) has {} frames ({} ..= {})",
                first.condition,
                first.source.display(),
                first.ids.len(),
                span(first).0,
                span(first).1,
                s.condition,
                s.source.display(),
                s.ids.len(),
                span(s).0,
                span(s).1
            )));
        }
    }
    let mut all: Vec<u64> = sets.iter().flat_map(|s| s.ids.iter().copied()).collect();
    all.sort_unstable();
    all.dedup();
    let mut skipped = Vec::new();
    for s in sets {
        let missing: Vec<u64> = all
            .iter()
            .copied()
            .filter(|&id| s.index_of(id).is_none())
            .collect();
        if !missing.is_empty() {
            skipped.push((s.condition.clone(), missing));
        }
    }
    let ids = all
        .into_iter()
        .filter(|&id| sets.iter().all(|s| s.index_of(id).is_some()))
        .collect();
    Ok(Pairing { ids, skipped })
}

/// One condition of a sequence, ready to load.
#[derive(Clone, Debug, PartialEq)]
pub struct ConditionPlan {
    /// Its name in the tables.
    pub name: String,
    /// Where it is.
    pub spec: DatasetSpec,
    /// The positions (in the reader's frame order) of the frames to track, or all.
    pub keep: Option<Vec<usize>>,
}

/// The conditions of one sequence that can be evaluated, after the checks of the module
/// docs.
#[derive(Clone, Debug, PartialEq)]
pub struct SequencePlan {
    /// Sequence name.
    pub name: String,
    /// The conditions that passed, canonical first.
    pub conditions: Vec<ConditionPlan>,
    /// Index into `conditions` of the canonical one (the map), when there is one.
    pub canonical: Option<usize>,
    /// What was skipped and why.
    pub notes: Vec<String>,
}

fn id_list(ids: &[u64]) -> String {
    let shown: Vec<String> = ids.iter().take(5).map(u64::to_string).collect();
    let more = if ids.len() > 5 { ", ..." } else { "" };
    format!("{}{more}", shown.join(", "))
}

impl SequencePlan {
    /// Opens every condition of sequence `name` and checks them against the canonical
    /// condition `canonical` (see the module docs); `max_frames` keeps only the first N
    /// frames. Nothing here is fatal: what fails is left out and noted.
    pub fn new(
        name: &str,
        conditions: Vec<(String, DatasetSpec)>,
        canonical: &str,
        max_frames: Option<usize>,
    ) -> SequencePlan {
        let mut notes = Vec::new();
        let mut listed: Vec<(String, DatasetSpec, ConditionFrames)> = Vec::new();
        for (cond, spec) in conditions {
            match ConditionFrames::of(&spec, None) {
                Ok(mut f) => {
                    f.condition = cond.clone();
                    listed.push((cond, spec, f));
                }
                Err(e) => notes.push(format!("{name}/{cond} skipped: {e}")),
            }
        }
        if let Some(k) = listed.iter().position(|(c, ..)| c == canonical) {
            let first = listed.remove(k);
            listed.insert(0, first);
        } else {
            notes.push(format!(
                "{name}: no usable `{canonical}` condition to make the map in: relocalization skipped"
            ));
            let conditions = listed
                .into_iter()
                .map(|(name, spec, f)| ConditionPlan {
                    name,
                    spec,
                    keep: max_frames.map(|n| (0..n.min(f.ids.len())).collect()),
                })
                .collect();
            return SequencePlan {
                name: name.to_string(),
                conditions,
                canonical: None,
                notes,
            };
        }
        // Conditions spanning other frames than the canonical one are left out.
        let mut kept = vec![listed.remove(0)];
        for l in listed {
            match pair_conditions(&[kept[0].2.clone(), l.2.clone()]) {
                Ok(_) => kept.push(l),
                Err(e) => notes.push(format!("{name}/{} skipped: {e}", l.0)),
            }
        }
        let frames: Vec<ConditionFrames> = kept.iter().map(|k| k.2.clone()).collect();
        let mut ids = match pair_conditions(&frames) {
            Ok(p) => {
                for (cond, missing) in &p.skipped {
                    notes.push(format!(
                        "{name}/{cond}: {} frame(s) missing ({}): left out of every condition of {name}",
                        missing.len(),
                        id_list(missing)
                    ));
                }
                p.ids
            }
            Err(e) => {
                notes.push(format!("{name} skipped: {e}"));
                Vec::new()
            }
        };
        if let Some(n) = max_frames {
            ids.truncate(n);
        }
        let conditions = if ids.is_empty() {
            Vec::new()
        } else {
            kept.into_iter()
                .map(|(cond, spec, f)| ConditionPlan {
                    name: cond,
                    spec,
                    keep: Some(ids.iter().filter_map(|&id| f.index_of(id)).collect()),
                })
                .collect()
        };
        SequencePlan {
            name: name.to_string(),
            canonical: (!conditions.is_empty()).then_some(0),
            conditions,
            notes,
        }
    }
}

/// Which sequences and conditions of a dataset root are evaluated.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Selection {
    /// Condition the relocalization map is made in (default: the kind's canonical one).
    pub canonical: Option<String>,
    /// Only these conditions (the canonical one is always kept); all when `None`.
    pub conditions: Option<Vec<String>>,
    /// Use only the first N frames of each sequence.
    pub max_frames: Option<usize>,
}

/// Every sequence of kind `kind` under `root` with its conditions (listed by
/// [`DatasetKind::sequences`]), planned with [`SequencePlan::new`]; the canonical condition
/// is `select.canonical` or the kind's.
///
/// # Errors
/// A root that is not of this kind or holds no sequence (listing what it holds); a
/// `--conditions` name no sequence has; `--max-frames 0`.
pub fn discover(root: &Path, kind: DatasetKind, select: &Selection) -> Result<Vec<SequencePlan>> {
    if select.max_frames == Some(0) {
        return Err(Error::Usage("--max-frames must be at least 1".into()));
    }
    let canonical = kind.condition_name(select.canonical.as_deref().unwrap_or(kind.canonical()));
    let listed = kind.sequences(root)?;
    if listed.is_empty() {
        return Err(Error::Usage(format!(
            "{}: no {} sequence found; it holds: {}",
            root.display(),
            kind.name(),
            crate::data::holds(root)
        )));
    }
    let wanted: Option<Vec<String>> = select
        .conditions
        .as_ref()
        .map(|list| list.iter().map(|c| kind.condition_name(c.trim())).collect());
    if let Some(w) = &wanted {
        let mut found: Vec<&str> = listed
            .iter()
            .flat_map(|(_, cs)| cs.iter().map(|(c, _)| c.as_str()))
            .collect();
        found.sort_unstable();
        found.dedup();
        if let Some(bad) = w.iter().find(|c| !found.contains(&c.as_str())) {
            return Err(Error::Usage(format!(
                "--conditions: no sequence under {} has {bad:?}; conditions found: {}",
                root.display(),
                found.join(", ")
            )));
        }
    }
    Ok(listed
        .into_iter()
        .map(|(seq, conds)| {
            let conds = conds
                .into_iter()
                .filter(|(c, _)| *c == canonical || wanted.as_ref().is_none_or(|w| w.contains(c)))
                .collect();
            SequencePlan::new(&seq, conds, &canonical, select.max_frames)
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::{ethl, kitti, vkitti};

    #[test]
    fn id_lists_are_shortened() {
        assert_eq!(id_list(&[1, 2, 3, 4, 5, 6]), "1, 2, 3, 4, 5, ...");
        assert_eq!(id_list(&[7]), "7");
    }

    fn frames(cond: &str, ids: &[u64]) -> ConditionFrames {
        ConditionFrames {
            condition: cond.into(),
            source: PathBuf::from(format!("/d/{cond}")),
            ids: ids.to_vec(),
        }
    }

    #[test]
    fn pairing_skips_holes_and_rejects_other_spans() {
        let p = pair_conditions(&[
            frames("clone", &[0, 1, 2, 3, 4]),
            frames("sunset", &[0, 1, 3, 4]),
            frames("fog", &[0, 1, 2, 3, 4]),
        ])
        .unwrap();
        assert_eq!(p.ids, vec![0, 1, 3, 4]);
        assert_eq!(p.skipped, vec![("sunset".to_string(), vec![2])]);
        let e = pair_conditions(&[frames("clone", &[0, 1, 2, 3]), frames("rain", &[0, 1, 2])])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("mismatched frame counts")
                && e.contains("/d/rain")
                && e.contains("3 frames"),
            "{e}"
        );
        assert!(pair_conditions(&[]).is_err());
        assert!(pair_conditions(&[frames("a", &[])]).is_err());
    }

    fn touch(p: &Path) {
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, "").unwrap();
    }

    /// The readers' listings: every layout, sorted, ETHL's nested folder before a flat one.
    #[test]
    fn discovery_lists_every_layout() {
        let tmp = std::env::temp_dir().join(format!("host-sim-discover-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&tmp);
        // ETHL: nested `syn1/{static,loc_glo}`, flat `syn1_global`, `syn1_static` (shadowed
        // by the nested one), `real_flash`, and folders that are no condition.
        let e = tmp.join("ethl");
        for f in [
            "syn1/static/rgb.txt",
            "syn1/loc_glo/rgb.txt",
            "syn1/notes/rgb.txt",
            "syn1_global/associations.txt",
            "syn1_static/rgb.txt",
            "real_flash/rgb.txt",
            "my_seq/rgb.txt",
        ] {
            touch(&e.join(f));
        }
        std::fs::create_dir_all(e.join("empty")).unwrap();
        let found = ethl::sequences(&e).unwrap();
        assert_eq!(
            found,
            vec![
                (
                    "real".to_string(),
                    vec![("flashlight", e.join("real_flash"))]
                ),
                (
                    "syn1".to_string(),
                    vec![
                        ("static", e.join("syn1/static")),
                        ("global", e.join("syn1_global")),
                        ("local+global", e.join("syn1/loc_glo")),
                    ]
                ),
            ]
        );
        // Virtual KITTI 1.3.1 and 2.0.
        let v1 = tmp.join("v1");
        for d in ["0002/clone", "0001/sunset", "0001/clone"] {
            std::fs::create_dir_all(v1.join("vkitti_1.3.1_rgb").join(d)).unwrap();
        }
        let want = |v: &[(&str, &[&str])]| -> Vec<(String, Vec<String>)> {
            v.iter()
                .map(|(s, c)| (s.to_string(), c.iter().map(|c| c.to_string()).collect()))
                .collect()
        };
        assert_eq!(
            vkitti::sequences(&v1).unwrap(),
            want(&[("0001", &["clone", "sunset"]), ("0002", &["clone"])])
        );
        let v2 = tmp.join("v2");
        for d in [
            "Scene01/overcast/frames",
            "Scene01/fog/frames",
            "Scene01/notes",
        ] {
            std::fs::create_dir_all(v2.join(d)).unwrap();
        }
        std::fs::create_dir_all(v2.join("textgt")).unwrap();
        assert_eq!(
            vkitti::sequences(&v2).unwrap(),
            want(&[("Scene01", &["fog", "overcast"])])
        );
        // KITTI, and the errors for roots that are not there.
        let k = tmp.join("kitti");
        for d in ["sequences/05", "sequences/00"] {
            std::fs::create_dir_all(k.join(d)).unwrap();
        }
        assert_eq!(kitti::sequences(&k).unwrap(), vec!["00", "05"]);
        let e = kitti::sequences(&v2).unwrap_err().to_string();
        assert!(e.contains("v2/sequences") && e.contains("Scene01"), "{e}");
        assert!(ethl::sequences(&tmp.join("none")).is_err());
        assert!(vkitti::sequences(&tmp.join("none")).is_err());
        let opts = Selection {
            max_frames: Some(0),
            ..Selection::default()
        };
        assert!(discover(&k, DatasetKind::Kitti, &opts).is_err());
        let opts = Selection {
            conditions: Some(vec!["noon".into()]),
            ..Selection::default()
        };
        let e = discover(&v1, DatasetKind::Vkitti, &opts)
            .unwrap_err()
            .to_string();
        assert!(e.contains("\"noon\"") && e.contains("clone, sunset"), "{e}");
        std::fs::remove_dir_all(&tmp).unwrap();
    }
}
