//! The ETHL illumination-change dataset (Park et al., "Illumination change robustness in
//! direct visual SLAM", ICRA 2017): TUM RGB-D layout folders, one per sequence and condition.
//!
//! # Finding the condition folder
//! `ethl:PATH` names either a condition folder itself or `ROOT/SEQ/COND`. A condition is
//! one of [`CONDITIONS`]; each has the folder-name aliases of [`condition_aliases`]
//! (`local+global` is `loc_glo` in the published archives, `flashlight` is `flash`, and
//! `static` is the bare sequence name). Tried in order, the first sequence folder wins:
//! 1. `PATH` itself, when it holds a colour list (see below);
//! 2. the nested layout `ROOT/SEQ/ALIAS`;
//! 3. the flat layout of the archives, `ROOT/SEQ_ALIAS` (`ethl1_global`, `real_flash`),
//!    and for `static` also `ROOT/SEQ` (`ethl1`).
//!
//! Otherwise it is an error that lists the folders tried and the conditions that do exist.
//!
//! # Inside a condition folder
//! `rgb/`, `depth/` (16-bit PNG, metres = value / 5000), and `groundtruth.txt` (TUM format,
//! camera to world, interpolated to each colour timestamp), with either
//! - `rgb.txt` and `depth.txt` (TUM lists): colour and depth are associated by nearest
//!   timestamp, as for TUM (the real sequences need it); or
//! - `associations.txt`, the output of TUM's `associate.py` as shipped with the archives:
//!   `t_rgb rgb_path t_depth depth_path` per line, `#` comments. Paths are relative to the
//!   folder; a bare file name is looked up in `rgb/` or `depth/`.
//!
//! # Synthetic or real
//! The camera is, in order of precedence: `--camera`; the folder's `camera.txt`; the
//! sequence name: names starting with `real` get the real camera (`ethl-real`: 538.7,
//! 540.7, 319.2, 233.6), names starting with `ethl` or `syn` (`ethl1`, `ethl2`, `syn1`)
//! the synthetic ICL-NUIM camera (`ethl-syn`: 481.20, **-480.00**, 319.50, 239.50). Any
//! other name is an error asking for `--camera`.
//!
//! The synthetic camera's negative `fy` is kept as it is: the images are not flipped, the
//! working-size intrinsics keep the sign (see [`crate::data::preprocess`]) and the tracker's
//! pinhole model projects with it, so poses stay in the ground truth's frame.

use crate::data::camera::{Camera, CALIBRATION_FILE};
use crate::data::image::{read_depth, read_rgb};
use crate::data::trajectory::read_tum;
use crate::data::tum::{
    interpolate, FrameEntry, Sequence, SequenceOptions, DEFAULT_MAX_GT_GAP, DEPTH_LIST,
    GROUNDTRUTH_FILE, RGB_LIST,
};
use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// The ETHL conditions, canonical (`static`) first.
pub const CONDITIONS: [&str; 5] = ["static", "local", "global", "local+global", "flashlight"];

/// The TUM `associate.py` output some ETHL folders ship instead of `rgb.txt`/`depth.txt`.
pub const ASSOCIATIONS_FILE: &str = "associations.txt";

/// Folder-name aliases of a condition (first: the canonical name), `None` if unknown.
pub fn condition_aliases(cond: &str) -> Option<&'static [&'static str]> {
    Some(match cond {
        "static" => &["static"],
        "local" => &["local"],
        "global" => &["global"],
        "local+global" | "loc_glo" | "local_global" | "locglo" => {
            &["local+global", "loc_glo", "local_global"]
        }
        "flashlight" | "flash" => &["flashlight", "flash"],
        _ => return None,
    })
}

/// The canonical name of a condition folder name or alias.
pub fn canonical_condition(name: &str) -> Option<&'static str> {
    condition_aliases(name).map(|a| a[0])
}

/// Which ETHL camera a sequence was taken with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EthlCamera {
    /// The ICL-NUIM synthetic camera (negative `fy`).
    Synthetic,
    /// The real RGB-D camera.
    Real,
}

impl EthlCamera {
    /// Recognises a sequence name (see the module docs).
    pub fn from_sequence_name(name: &str) -> Option<EthlCamera> {
        let n = name.to_ascii_lowercase();
        if n.starts_with("real") {
            Some(EthlCamera::Real)
        } else if n.starts_with("ethl") || n.starts_with("syn") {
            Some(EthlCamera::Synthetic)
        } else {
            None
        }
    }

    /// The published intrinsics (640 x 480).
    pub fn camera(self) -> Camera {
        let name = match self {
            EthlCamera::Synthetic => "ethl-syn",
            EthlCamera::Real => "ethl-real",
        };
        Camera::preset(name).unwrap_or_else(|| unreachable!("preset {name} exists"))
    }
}

/// A resolved condition folder.
#[derive(Clone, Debug, PartialEq)]
pub struct Resolved {
    /// The folder holding the lists and images.
    pub dir: PathBuf,
    /// Sequence name (`ethl1`, `real`, ...).
    pub seq: String,
    /// Canonical condition name, when the folder name tells it.
    pub condition: Option<&'static str>,
}

fn is_sequence_folder(dir: &Path) -> bool {
    [RGB_LIST, ASSOCIATIONS_FILE]
        .iter()
        .any(|f| dir.join(f).is_file())
}

fn name_of(p: &Path) -> String {
    p.file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Splits a flat folder name `SEQ_ALIAS` into sequence and condition (`SEQ` alone: static).
fn split_flat(name: &str) -> (String, Option<&'static str>) {
    for (i, _) in name.match_indices('_') {
        if let Some(c) = canonical_condition(&name[i + 1..]) {
            return (name[..i].to_string(), Some(c));
        }
    }
    if name.contains('_') {
        (name.to_string(), None)
    } else {
        (name.to_string(), Some("static"))
    }
}

/// The conditions of `seq` found under `root`, in both layouts (for error messages).
fn conditions_found(root: &Path, seq: &str) -> Vec<String> {
    let mut found = Vec::new();
    let mut scan = |dir: &Path, flat: bool| {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        let mut names: Vec<(String, PathBuf)> = entries
            .filter_map(|e| e.ok())
            .map(|e| (e.file_name().to_string_lossy().into_owned(), e.path()))
            .collect();
        names.sort();
        for (name, path) in names {
            if !is_sequence_folder(&path) {
                continue;
            }
            if flat {
                let (s, c) = split_flat(&name);
                if s == seq {
                    found.push(format!("{} ({})", c.unwrap_or("?"), path.display()));
                }
            } else {
                found.push(format!(
                    "{} ({})",
                    canonical_condition(&name).unwrap_or("?"),
                    path.display()
                ));
            }
        }
    };
    scan(&root.join(seq), false);
    scan(root, true);
    found
}

/// A sequence name and its `(condition, folder)` pairs.
pub type SequenceFolders = (String, Vec<(&'static str, PathBuf)>);

/// Every ETHL sequence and condition folder under `root`, in both layouts (see the module
/// docs): per sequence, sorted by name, its conditions in [`CONDITIONS`] order with their
/// folders. A condition found in both layouts keeps the nested folder, as [`resolve`] does.
/// Folders whose names tell no condition (and that hold none) are left out.
///
/// # Errors
/// [`Error::Usage`] when `root` is not a folder; I/O errors naming the folder.
pub fn sequences(root: &Path) -> Result<Vec<SequenceFolders>> {
    if !root.is_dir() {
        return Err(Error::Usage(format!(
            "{}: no such ETHL dataset root folder",
            root.display()
        )));
    }
    // (sequence, condition, folder, nested)
    let mut found: Vec<(String, &'static str, PathBuf, bool)> = Vec::new();
    for name in super::subfolders(root)? {
        let path = root.join(&name);
        if is_sequence_folder(&path) {
            if let (seq, Some(c)) = split_flat(&name) {
                found.push((seq, c, path, false));
            }
            continue;
        }
        for sub in super::subfolders(&path)? {
            let dir = path.join(&sub);
            if let Some(c) = canonical_condition(&sub).filter(|_| is_sequence_folder(&dir)) {
                found.push((name.clone(), c, dir, true));
            }
        }
    }
    let mut names: Vec<String> = found.iter().map(|f| f.0.clone()).collect();
    names.sort();
    names.dedup();
    Ok(names
        .into_iter()
        .map(|seq| {
            let conds = CONDITIONS
                .iter()
                .filter_map(|&c| {
                    let pick = |nested: bool| {
                        found
                            .iter()
                            .find(|f| f.0 == seq && f.1 == c && f.3 == nested)
                    };
                    pick(true).or_else(|| pick(false)).map(|f| (c, f.2.clone()))
                })
                .collect();
            (seq, conds)
        })
        .collect())
}

/// Finds the condition folder `path` names (see the module docs).
///
/// # Errors
/// [`Error::Usage`] for an unknown condition name, and for a condition without a folder,
/// listing the folders tried and the conditions that exist.
pub fn resolve(path: &Path) -> Result<Resolved> {
    if is_sequence_folder(path) {
        let name = name_of(path);
        let parent = path.parent().map(name_of).unwrap_or_default();
        return Ok(match canonical_condition(&name) {
            Some(c) if !parent.is_empty() => Resolved {
                dir: path.to_path_buf(),
                seq: parent,
                condition: Some(c),
            },
            _ => {
                let (seq, condition) = split_flat(&name);
                Resolved {
                    dir: path.to_path_buf(),
                    seq,
                    condition,
                }
            }
        });
    }
    let cond_name = name_of(path);
    let seq_path = path.parent().filter(|p| !p.as_os_str().is_empty());
    let seq = seq_path.map(name_of).unwrap_or_default();
    if seq.is_empty() {
        return Err(Error::Usage(format!(
            "ethl:{}: not an ETHL condition folder (no {RGB_LIST} or {ASSOCIATIONS_FILE}), and not ROOT/SEQ/COND",
            path.display()
        )));
    }
    let root = seq_path
        .and_then(Path::parent)
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let aliases = condition_aliases(&cond_name).ok_or_else(|| {
        Error::Usage(format!(
            "ethl:{}: unknown condition {cond_name:?}; ETHL conditions are {}",
            path.display(),
            CONDITIONS.join(", ")
        ))
    })?;
    let mut tried = Vec::new();
    for a in aliases {
        tried.push(root.join(&seq).join(a));
    }
    for a in aliases {
        tried.push(root.join(format!("{seq}_{a}")));
    }
    if aliases[0] == "static" {
        tried.push(root.join(&seq));
    }
    if let Some(dir) = tried.iter().find(|d| is_sequence_folder(d)) {
        return Ok(Resolved {
            dir: dir.clone(),
            seq,
            condition: Some(aliases[0]),
        });
    }
    let found = conditions_found(root, &seq);
    Err(Error::Usage(format!(
        "ethl:{}: no folder for condition {} of sequence {seq} (tried {}); conditions found: {}",
        path.display(),
        aliases[0],
        tried
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", "),
        if found.is_empty() {
            "none".to_string()
        } else {
            found.join(", ")
        }
    )))
}

/// Opens an ETHL condition (see the module docs) as a TUM-layout [`Sequence`].
///
/// # Errors
/// As [`resolve`]; an unrecognised sequence name without `--camera` or `camera.txt`; and
/// everything [`Sequence::open`] reports, or for `associations.txt`: malformed lines,
/// decreasing timestamps, missing images, a first frame of the wrong size, bad ground
/// truth, each naming the file and line.
pub fn open(path: &Path, camera: Option<Camera>) -> Result<Sequence> {
    let r = resolve(path)?;
    let has_calib = r.dir.join(CALIBRATION_FILE).is_file();
    let camera = match camera {
        Some(c) => Some(c),
        None if has_calib => None,
        None => Some(
            EthlCamera::from_sequence_name(&r.seq)
                .ok_or_else(|| {
                    Error::Usage(format!(
                        "{}: cannot tell a synthetic from a real ETHL sequence by the name {:?} \
                         (expected ethl*/syn* or real*) and there is no {CALIBRATION_FILE}; pass \
                         --camera ethl-syn or --camera ethl-real",
                        r.dir.display(),
                        r.seq
                    ))
                })?
                .camera(),
        ),
    };
    let opts = SequenceOptions {
        camera,
        ..SequenceOptions::default()
    };
    if r.dir.join(RGB_LIST).is_file() || r.dir.join(DEPTH_LIST).is_file() {
        return Sequence::open(&r.dir, &opts);
    }
    open_associations(&r.dir, camera)
}

/// Opens a folder listed by `associations.txt`.
fn open_associations(dir: &Path, camera: Option<Camera>) -> Result<Sequence> {
    let list = dir.join(ASSOCIATIONS_FILE);
    let text = std::fs::read_to_string(&list).map_err(|e| Error::io(&list, e))?;
    let mut frames: Vec<FrameEntry> = Vec::new();
    let resolve_image = |name: &str, sub: &str, line: usize| -> Result<PathBuf> {
        let direct = dir.join(name);
        if direct.is_file() {
            return Ok(direct);
        }
        let inside = dir.join(sub).join(name);
        if !name.contains('/') && inside.is_file() {
            return Ok(inside);
        }
        Err(Error::format(
            &list,
            Some(line),
            format!("{}: image file not found", direct.display()),
        ))
    };
    for (lineno, line) in super::content_lines(&text) {
        let fields: Vec<&str> = line.split_whitespace().collect();
        let [t_rgb, rgb, t_depth, depth] = fields[..] else {
            return Err(Error::format(
                &list,
                Some(lineno),
                format!(
                    "expected `t_rgb rgb_path t_depth depth_path`, found {} fields",
                    fields.len()
                ),
            ));
        };
        let stamp = |s: &str| -> Result<f64> {
            s.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| Error::format(&list, Some(lineno), format!("bad timestamp {s:?}")))
        };
        let (t, t_depth) = (stamp(t_rgb)?, stamp(t_depth)?);
        if frames.last().is_some_and(|f| t <= f.t) {
            return Err(Error::format(
                &list,
                Some(lineno),
                "colour timestamps must increase",
            ));
        }
        frames.push(FrameEntry {
            t,
            t_depth,
            rgb: resolve_image(rgb, "rgb", lineno)?,
            depth: resolve_image(depth, "depth", lineno)?,
            gt: None,
        });
    }
    let Some(first) = frames.first() else {
        return Err(Error::format(&list, None, "no frames listed"));
    };
    let mut camera = match camera {
        Some(c) => c,
        None => Camera::read(&dir.join(CALIBRATION_FILE))?,
    };
    let img = read_rgb(&first.rgb)?;
    let size = (img.width, img.height);
    camera.check_image_size(size, &first.rgb, "the camera intrinsics")?;
    camera.size = Some((size.0 as u32, size.1 as u32));
    let depth = read_depth(&first.depth)?;
    if (depth.width, depth.height) != size {
        return Err(Error::format(
            &first.depth,
            None,
            format!(
                "depth image is {}x{}, the colour images are {}x{}",
                depth.width, depth.height, size.0, size.1
            ),
        ));
    }
    let gt_path = dir.join(GROUNDTRUTH_FILE);
    if gt_path.exists() {
        let gt = read_tum(&gt_path)?;
        for f in &mut frames {
            f.gt = interpolate(&gt, f.t, DEFAULT_MAX_GT_GAP);
        }
    }
    Ok(Sequence {
        root: dir.to_path_buf(),
        camera,
        size,
        frames,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_aliases() {
        assert_eq!(canonical_condition("loc_glo"), Some("local+global"));
        assert_eq!(canonical_condition("flash"), Some("flashlight"));
        assert_eq!(canonical_condition("sunset"), None);
        assert_eq!(
            split_flat("ethl1_loc_glo"),
            ("ethl1".into(), Some("local+global"))
        );
        assert_eq!(
            split_flat("real_flash"),
            ("real".into(), Some("flashlight"))
        );
        assert_eq!(split_flat("ethl2"), ("ethl2".into(), Some("static")));
        assert_eq!(split_flat("my_seq"), ("my_seq".into(), None));
        assert_eq!(
            EthlCamera::from_sequence_name("ethl1"),
            Some(EthlCamera::Synthetic)
        );
        assert_eq!(
            EthlCamera::from_sequence_name("real_local"),
            Some(EthlCamera::Real)
        );
        assert_eq!(EthlCamera::from_sequence_name("office"), None);
        let syn = EthlCamera::Synthetic.camera();
        assert_eq!(
            (syn.fx, syn.fy, syn.size),
            (481.2, -480.0, Some((640, 480)))
        );
    }
}
