//! Writing files so that a reader never sees half of one.

use crate::{Error, Result};
use std::io::Write;
use std::path::Path;

/// Writes `bytes` to a temporary file beside `path`, syncs it, then renames it
/// over `path`. On any failure the temporary file is removed and `path` is
/// untouched.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let name = path.file_name().ok_or_else(|| Error::file(path, "not a file name"))?;
    let tmp = dir.join(format!(".{}.{}.tmp", name.to_string_lossy(), std::process::id()));
    let result = (|| -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::io(path, e));
    }
    Ok(())
}

/// Checks, before any long work, that a file can be written at `path` later
/// (a training run's checkpoint): not a directory, its parent directory made
/// and writable. Nothing is left behind.
pub fn check_writable_file(path: &Path, what: &str) -> Result<()> {
    if path.is_dir() {
        return Err(Error::file(
            path,
            format!(
                "is a directory; {what} is a file: give a file path such as {}",
                path.join("model.safetensors").display()
            ),
        ));
    }
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir)
        .map_err(|e| Error::file(dir, format!("cannot create the directory for {what}: {e}")))?;
    let probe = dir.join(format!(".percept-probe-{}.tmp", std::process::id()));
    std::fs::write(&probe, b"").map_err(|e| Error::file(dir, format!("cannot write {what} here: {e}")))?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// A set of files a run writes into one directory, all or nothing: they are
/// written into a staging directory (inside `dir` when it exists, else beside
/// it, so always on the same file system) and moved into `dir` by `commit`
/// only once every one of them is complete. A run that fails before the
/// commit (an error, a full disk) leaves `dir` as it was: the previous set
/// intact, or no directory at all; dropping an uncommitted set removes the
/// staging directory. Files of `dir` the run does not write are left alone.
pub struct OutputSet {
    dir: std::path::PathBuf,
    stage: std::path::PathBuf,
    fresh: bool,
    committed: bool,
}

impl OutputSet {
    /// Starts a set for `dir`, refusing a `dir` that exists but is not a directory.
    pub fn create(dir: &Path) -> Result<OutputSet> {
        let tag = format!(".percept-staging-{}", std::process::id());
        let (stage, fresh) = if dir.exists() {
            if !dir.is_dir() {
                return Err(Error::file(
                    dir,
                    "exists and is not a directory (the outputs go into a directory: give a new or an existing \
                        directory)",
                ));
            }
            (dir.join(tag), false)
        } else {
            let parent = dir.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
            std::fs::create_dir_all(parent).map_err(|e| Error::io(parent, e))?;
            let name = dir.file_name().ok_or_else(|| Error::file(dir, "not a directory name"))?;
            (parent.join(format!(".{}{tag}", name.to_string_lossy())), true)
        };
        if stage.exists() {
            std::fs::remove_dir_all(&stage).map_err(|e| Error::io(&stage, e))?;
        }
        std::fs::create_dir_all(&stage).map_err(|e| Error::io(&stage, e))?;
        Ok(OutputSet { dir: dir.to_path_buf(), stage, fresh, committed: false })
    }

    /// Where to write the file `rel` (a path relative to the set) now; its
    /// parent directories are created.
    pub fn path(&self, rel: impl AsRef<Path>) -> Result<std::path::PathBuf> {
        let p = self.stage.join(rel.as_ref());
        if let Some(parent) = p.parent() {
            std::fs::create_dir_all(parent).map_err(|e| Error::io(parent, e))?;
        }
        Ok(p)
    }

    /// Where the file `rel` will be once the set is committed.
    pub fn final_path(&self, rel: impl AsRef<Path>) -> std::path::PathBuf {
        self.dir.join(rel)
    }

    /// Moves every staged file into place. A new directory is renamed into
    /// place at once; into an existing one, every target is checked first
    /// (none may be a directory), then each file is renamed over its old
    /// version (renames within one file system need no space).
    pub fn commit(mut self) -> Result<()> {
        if self.fresh {
            std::fs::rename(&self.stage, &self.dir).map_err(|e| Error::io(&self.dir, e))?;
            self.committed = true;
            return Ok(());
        }
        let mut files = Vec::new();
        staged_files(&self.stage, Path::new(""), &mut files)?;
        for rel in &files {
            let target = self.dir.join(rel);
            if target.is_dir() {
                return Err(Error::file(
                    &target,
                    "is a directory; the run wrote a file of that name, so nothing was written",
                ));
            }
        }
        for rel in &files {
            let target = self.dir.join(rel);
            if let Some(parent) = target.parent() {
                std::fs::create_dir_all(parent).map_err(|e| Error::io(parent, e))?;
            }
            std::fs::rename(self.stage.join(rel), &target).map_err(|e| Error::io(&target, e))?;
        }
        self.committed = true;
        std::fs::remove_dir_all(&self.stage).map_err(|e| Error::io(&self.stage, e))
    }
}

impl Drop for OutputSet {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.stage);
        }
    }
}

/// The files under `root/rel`, as paths relative to `root`.
fn staged_files(root: &Path, rel: &Path, out: &mut Vec<std::path::PathBuf>) -> Result<()> {
    let dir = root.join(rel);
    let mut entries: Vec<_> = std::fs::read_dir(&dir)
        .map_err(|e| Error::io(&dir, e))?
        .collect::<std::io::Result<_>>()
        .map_err(|e| Error::io(&dir, e))?;
    entries.sort_by_key(|e| e.file_name());
    for e in entries {
        let r = rel.join(e.file_name());
        if e.path().is_dir() {
            staged_files(root, &r, out)?;
        } else {
            out.push(r);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("percept-fsutil-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn an_uncommitted_set_leaves_the_previous_one_and_a_committed_set_replaces_it() {
        let dir = scratch("set");
        let set = OutputSet::create(&dir).unwrap();
        write_atomic(&set.path("a.txt").unwrap(), b"one").unwrap();
        write_atomic(&set.path("sub/b.txt").unwrap(), b"one").unwrap();
        assert!(!dir.exists(), "nothing is visible before the commit");
        set.commit().unwrap();
        assert_eq!(std::fs::read(dir.join("sub/b.txt")).unwrap(), b"one");
        // A second run that fails after its first file: the old set stays whole.
        let set = OutputSet::create(&dir).unwrap();
        write_atomic(&set.path("a.txt").unwrap(), b"two").unwrap();
        drop(set);
        assert_eq!(std::fs::read(dir.join("a.txt")).unwrap(), b"one");
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 2, "the staging directory is gone");
        // A target that is a directory fails the commit before any file moves.
        std::fs::create_dir_all(dir.join("c.txt")).unwrap();
        let set = OutputSet::create(&dir).unwrap();
        write_atomic(&set.path("a.txt").unwrap(), b"three").unwrap();
        write_atomic(&set.path("c.txt").unwrap(), b"three").unwrap();
        assert!(set.commit().unwrap_err().to_string().contains("is a directory"));
        assert_eq!(std::fs::read(dir.join("a.txt")).unwrap(), b"one");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_set_refuses_an_existing_file_by_name() {
        let f = scratch("file");
        std::fs::write(&f, b"x").unwrap();
        let err = OutputSet::create(&f).err().unwrap().to_string();
        assert!(err.contains("exists and is not a directory") && err.contains("percept-fsutil-file"), "{err}");
        std::fs::remove_file(&f).unwrap();
    }
}
