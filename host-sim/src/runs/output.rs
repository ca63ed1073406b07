//! Where a command may write: the one output rule of every `host-sim` command that writes.
//!
//! # The rule
//! * Never into what the command reads: an output that is, lies inside or contains a
//!   dataset, model or file the command reads is refused (`--force` does not lift this).
//! * An output folder must be new, empty, or written before by the same command: the
//!   command writes a marker file `.host-sim-COMMAND` into the folder before anything
//!   else, and a folder holding other files without that marker is refused unless
//!   `--force` is given.
//! * An output file (a map, a model blob, a JSON report) may replace only a file of the
//!   kind the command writes (recognised by its first bytes), or any file with `--force`.
//! * Nothing is deleted: files of the names the command writes are replaced, nothing else
//!   in the folder is touched.
//! * `host-sim train` without `--resume` refuses any non-empty `--out`, marked or not
//!   (a finished model would be overwritten), unless `--force`; with `--resume` it writes
//!   into a folder it marked or one holding its checkpoint (`state.json`).

use crate::{Error, Result};
use std::io::Read as _;
use std::path::{Path, PathBuf};

/// The name of the marker file of `command`'s output folders: `.host-sim-COMMAND`.
pub fn marker_name(command: &str) -> String {
    format!(".host-sim-{command}")
}

/// The `--force` option of every command that writes.
#[derive(clap::Args, Debug, Clone, Copy, Default)]
pub struct ForceArg {
    /// Write into an output folder that holds files this command did not write, or over a
    /// file it did not write (files of the same names are replaced, nothing is deleted).
    #[arg(long)]
    pub force: bool,
}

/// `p` made absolute: its nearest existing ancestor, canonical, with the rest appended.
///
/// # Errors
/// An ancestor that cannot be canonicalised, naming it.
pub fn absolute(p: &Path) -> Result<PathBuf> {
    let mut base = p.to_path_buf();
    let mut rest = Vec::new();
    while !base.exists() {
        match (base.file_name(), base.parent()) {
            (Some(n), Some(parent)) => {
                rest.push(n.to_os_string());
                base = if parent.as_os_str().is_empty() {
                    PathBuf::from(".")
                } else {
                    parent.to_path_buf()
                };
            }
            _ => break,
        }
    }
    let mut out = base.canonicalize().map_err(|e| Error::io(&base, e))?;
    out.extend(rest.iter().rev());
    Ok(out)
}

/// What one command writes and reads: checks its outputs against the rule of the module
/// documentation.
#[derive(Clone, Debug)]
pub struct Output {
    command: String,
    reads: Vec<PathBuf>,
    force: bool,
}

impl Output {
    /// The outputs of `command` (its name on the command line), with `--force` or not.
    pub fn new(command: &str, force: bool) -> Output {
        Output {
            command: command.to_string(),
            reads: Vec::new(),
            force,
        }
    }

    /// Also reads `path` (a dataset, model or file): no output may overlap it.
    pub fn reading(mut self, path: impl Into<PathBuf>) -> Output {
        self.reads.push(path.into());
        self
    }

    /// Refuses an output `out` that is, lies in or contains a path the command reads.
    fn check_reads(&self, out: &Path) -> Result<()> {
        let o = absolute(out)?;
        for read in &self.reads {
            let r = absolute(read)?;
            let how = if o == r {
                "is"
            } else if o.starts_with(&r) {
                "lies inside"
            } else if r.starts_with(&o) {
                "contains"
            } else {
                continue;
            };
            return Err(Error::Usage(format!(
                "--out {}: {how} {}, which host-sim {} reads; write the output elsewhere",
                out.display(),
                read.display(),
                self.command
            )));
        }
        Ok(())
    }

    fn refuse_file(out: &Path) -> Result<()> {
        if out.exists() && !out.is_dir() {
            return Err(Error::Usage(format!(
                "--out {}: exists and is not a folder",
                out.display()
            )));
        }
        Ok(())
    }

    /// Creates `out` with the marker of this command (written before anything else).
    fn create_marked(&self, out: &Path) -> Result<()> {
        std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
        let marker = out.join(marker_name(&self.command));
        if !marker.is_file() {
            let text = format!("written by host-sim {}\n", self.command);
            std::fs::write(&marker, text).map_err(|e| Error::io(&marker, e))?;
        }
        Ok(())
    }

    /// Whether `out` is a folder with an entry besides this command's marker.
    fn non_empty(&self, out: &Path) -> Result<bool> {
        if !out.is_dir() {
            return Ok(false);
        }
        let marker = marker_name(&self.command);
        for entry in std::fs::read_dir(out).map_err(|e| Error::io(out, e))? {
            if entry.map_err(|e| Error::io(out, e))?.file_name() != marker.as_str() {
                return Ok(true);
            }
        }
        Ok(false)
    }

    /// Checks the output folder `out` against the rule and creates it with its marker
    /// (commands call [`Output::check_dir`] before their work, this before they write).
    ///
    /// # Errors
    /// As [`Output::check_dir`]; I/O errors naming the path.
    pub fn claim_dir(&self, out: &Path) -> Result<()> {
        self.check_dir(out)?;
        self.create_marked(out)
    }

    /// Checks the output folder `out` against the rule, writing nothing.
    ///
    /// # Errors
    /// [`Error::Usage`] for a folder that overlaps what the command reads, that is a file,
    /// or that holds files without this command's marker (without `--force`); I/O errors
    /// naming the path.
    pub fn check_dir(&self, out: &Path) -> Result<()> {
        self.check_reads(out)?;
        Self::refuse_file(out)?;
        let marker = marker_name(&self.command);
        if !self.force && !out.join(&marker).is_file() && self.non_empty(out)? {
            return Err(Error::Usage(format!(
                "--out {}: the folder is not empty and was not written by host-sim {} \
                 (no {marker}); choose an empty or new folder, or pass --force to write \
                 into it (files of the same names are replaced, nothing else is touched)",
                out.display(),
                self.command
            )));
        }
        Ok(())
    }

    /// As [`Output::claim_dir`], but any non-empty folder is refused without `--force`,
    /// marked or not, except one that holds `keep` (for `train --resume`: its checkpoint)
    /// when `keep` is given.
    ///
    /// # Errors
    /// As [`Output::claim_dir`].
    pub fn claim_fresh_dir(&self, out: &Path, keep: Option<&str>) -> Result<()> {
        self.check_fresh_dir(out, keep)?;
        self.create_marked(out)
    }

    /// The check of [`Output::claim_fresh_dir`], writing nothing.
    ///
    /// # Errors
    /// As [`Output::claim_dir`].
    pub fn check_fresh_dir(&self, out: &Path, keep: Option<&str>) -> Result<()> {
        self.check_reads(out)?;
        Self::refuse_file(out)?;
        if let Some(name) = keep {
            let marked = out.join(marker_name(&self.command)).is_file();
            if !self.force && !marked && !out.join(name).is_file() && self.non_empty(out)? {
                return Err(Error::Usage(format!(
                    "--out {}: the folder holds neither a checkpoint ({name}) nor the \
                     marker of host-sim {}; pass --force to write into it",
                    out.display(),
                    self.command
                )));
            }
        } else if !self.force && self.non_empty(out)? {
            return Err(Error::Usage(format!(
                "--out {}: the folder is not empty; host-sim {} would replace what it holds. \
                 Choose a new folder, resume with --resume, or pass --force",
                out.display(),
                self.command
            )));
        }
        Ok(())
    }

    /// Checks the output file `out` against the rule: it may replace an existing file only
    /// when `ours` accepts the file's first bytes (up to 64), or with `--force`.
    ///
    /// # Errors
    /// [`Error::Usage`] for a file that overlaps what the command reads, that is a folder,
    /// or that exists and is not of the kind the command writes (without `--force`); I/O
    /// errors naming the file.
    pub fn claim_file(&self, out: &Path, ours: impl Fn(&[u8]) -> bool) -> Result<()> {
        self.check_reads(out)?;
        if out.is_dir() {
            return Err(Error::Usage(format!(
                "--out {}: is a folder; name a file",
                out.display()
            )));
        }
        if out.exists() && !self.force {
            let mut head = Vec::with_capacity(64);
            std::fs::File::open(out)
                .and_then(|f| f.take(64).read_to_end(&mut head))
                .map_err(|e| Error::io(out, e))?;
            if !ours(&head) {
                return Err(Error::Usage(format!(
                    "{}: exists and is not a file host-sim {} writes; choose another name, \
                     or pass --force to replace it",
                    out.display(),
                    self.command
                )));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("host-sim-output-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn folders_of_others_and_the_dataset_are_refused() {
        let d = tmp("dirs");
        let data = d.join("data");
        std::fs::create_dir_all(&data).unwrap();
        std::fs::write(data.join("groundtruth.txt"), "1 0 0 0 0 0 0 1\n").unwrap();
        let vo = Output::new("vo", true).reading(&data);
        for out in [data.clone(), data.join("run"), d.clone()] {
            let e = vo.claim_dir(&out).unwrap_err().to_string();
            assert!(e.contains("which host-sim vo reads"), "{e}");
        }
        let other = d.join("other");
        std::fs::create_dir_all(&other).unwrap();
        std::fs::write(other.join("notes.txt"), "mine").unwrap();
        let strict = Output::new("vo", false).reading(&data);
        let e = strict.claim_dir(&other).unwrap_err().to_string();
        assert!(e.contains("not empty") && e.contains("--force"), "{e}");
        assert!(!other.join(marker_name("vo")).exists());
        vo.claim_dir(&other).unwrap();
        assert_eq!(
            std::fs::read_to_string(other.join("notes.txt")).unwrap(),
            "mine"
        );
        // Marked now: a second run needs no --force; another command's marker is not ours.
        strict.claim_dir(&other).unwrap();
        let e = Output::new("reloc", false)
            .claim_dir(&other)
            .unwrap_err()
            .to_string();
        assert!(e.contains("host-sim reloc"), "{e}");
        let fresh = d.join("new/deeper");
        strict.claim_dir(&fresh).unwrap();
        assert!(fresh.join(marker_name("vo")).is_file());
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn fresh_folders_and_files() {
        let d = tmp("fresh");
        let train = Output::new("train", false);
        train.claim_fresh_dir(&d.join("m"), None).unwrap();
        // Only the marker: still fresh. Marked and holding more: refused without --resume.
        train.claim_fresh_dir(&d.join("m"), None).unwrap();
        std::fs::write(d.join("m/net.json"), "{}").unwrap();
        let e = train
            .claim_fresh_dir(&d.join("m"), None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("--resume"), "{e}");
        train
            .claim_fresh_dir(&d.join("m"), Some("state.json"))
            .unwrap();
        let f = d.join("map.bin");
        std::fs::write(&f, b"not a map").unwrap();
        let map = Output::new("map", false);
        let e = map
            .claim_file(&f, |h| h.starts_with(b"CATMAP"))
            .unwrap_err();
        assert!(
            e.to_string().contains("not a file host-sim map writes"),
            "{e}"
        );
        std::fs::write(&f, b"CATMAP\0\0...").unwrap();
        map.claim_file(&f, |h| h.starts_with(b"CATMAP")).unwrap();
        let e = Output::new("eval", true)
            .reading(&f)
            .claim_file(&f, |_| true)
            .unwrap_err();
        assert!(e.to_string().contains("is"), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }
}
