//! Small file-system helpers shared by every crate that writes user files (and, in
//! [`raster`], the canvas the PNG charts are drawn on; [`alloc`]: the allocator setting).
//!
//! The one guarantee: a file written through [`write_atomic`] or [`AtomicFile`]
//! is either the complete new content or the old file untouched. Content goes
//! to a temporary sibling (`.name.tmp-<pid>`), is flushed and synced, then
//! renamed over the destination, so a crash, a Ctrl-C or an error half-way
//! never leaves a truncated checkpoint or output behind.

pub mod alloc;
pub mod memory;
pub mod raster;

use std::fs::{self, File};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

/// An I/O failure together with the file it concerns.
///
/// The OS error is part of the message (not a `source()`), so an error chain printed with
/// `{:#}` names it once.
#[derive(Debug, thiserror::Error)]
#[error("{}: {error}", path.display())]
pub struct IoError {
    pub path: PathBuf,
    pub error: io::Error,
}

impl IoError {
    pub fn new(path: impl Into<PathBuf>, error: io::Error) -> Self {
        Self { path: path.into(), error }
    }
}

/// Read a whole file (or a [`memory`]-mounted one), naming it in the error.
pub fn read(path: &Path) -> Result<Vec<u8>, IoError> {
    if let Some(b) = memory::lookup(path) {
        return Ok(b.to_vec());
    }
    fs::read(path).map_err(|e| IoError::new(path, e))
}

/// Read a whole UTF-8 file (or a [`memory`]-mounted one), naming it in the error.
pub fn read_to_string(path: &Path) -> Result<String, IoError> {
    if let Some(b) = memory::lookup(path) {
        return String::from_utf8(b.to_vec()).map_err(|e| IoError::new(path, io::Error::new(io::ErrorKind::InvalidData, e)));
    }
    fs::read_to_string(path).map_err(|e| IoError::new(path, e))
}

/// Whether `path` is a file on disk or [`memory`]-mounted.
pub fn is_file(path: &Path) -> bool {
    memory::lookup(path).is_some() || path.is_file()
}

/// Write `bytes` to `path` atomically (temp file + rename). Parent folders are created.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), IoError> {
    let mut f = AtomicFile::create(path)?;
    f.write_all(bytes).map_err(|e| IoError::new(path, e))?;
    f.commit()
}

/// A file being written; it appears at its destination only on [`AtomicFile::commit`].
/// Dropped without commit, the temporary file is removed and the destination is untouched.
pub struct AtomicFile {
    dest: PathBuf,
    tmp: PathBuf,
    writer: Option<BufWriter<File>>,
}

impl AtomicFile {
    pub fn create(dest: &Path) -> Result<Self, IoError> {
        if let Some(parent) = dest.parent().filter(|p| !p.as_os_str().is_empty()) {
            fs::create_dir_all(parent).map_err(|e| IoError::new(parent, e))?;
        }
        let name = dest.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "out".into());
        let tmp = dest.with_file_name(format!(".{name}.tmp-{}", std::process::id()));
        let file = File::create(&tmp).map_err(|e| IoError::new(&tmp, e))?;
        Ok(Self { dest: dest.to_path_buf(), tmp, writer: Some(BufWriter::new(file)) })
    }

    /// The final destination.
    pub fn path(&self) -> &Path {
        &self.dest
    }

    /// Flush, sync and rename into place.
    pub fn commit(mut self) -> Result<(), IoError> {
        let writer = self.writer.take().expect("writer present until commit");
        let file = writer.into_inner().map_err(|e| IoError::new(&self.tmp, e.into_error()))?;
        file.sync_all().map_err(|e| IoError::new(&self.tmp, e))?;
        drop(file);
        fs::rename(&self.tmp, &self.dest).map_err(|e| IoError::new(&self.dest, e))
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.writer.as_mut().expect("writer present until commit").write(buf)
    }
    fn flush(&mut self) -> io::Result<()> {
        self.writer.as_mut().expect("writer present until commit").flush()
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.writer.take().is_some() {
            let _ = fs::remove_file(&self.tmp);
        }
    }
}

/// A folder being written; it replaces its destination only on [`AtomicDir::commit`], so a
/// failure, or a kill before the commit, leaves what was there before whole. Written beside the
/// destination (`.NAME.partial-PID-N`, the same file system, so the renames are atomic);
/// dropped without commit, the partial folder is removed. The commit is two renames (the old
/// folder aside, the new one in): a kill between them leaves the old one whole beside the
/// destination, as `.NAME.partial-PID-N.old`.
pub struct AtomicDir {
    dest: PathBuf,
    staging: PathBuf,
    /// The outermost folder `create` made (the staging folder or a parent of it): removed when
    /// dropped without commit, so a failed write leaves no empty folders behind.
    created: PathBuf,
    committed: bool,
}

impl AtomicDir {
    /// A new empty staging folder for `dest`. A `dest` that exists and is not a folder is an error.
    pub fn create(dest: &Path) -> Result<Self, IoError> {
        use std::sync::atomic::{AtomicUsize, Ordering};
        static NEXT: AtomicUsize = AtomicUsize::new(0);
        if dest.exists() && !dest.is_dir() {
            return Err(IoError::new(dest, io::Error::new(io::ErrorKind::AlreadyExists, "exists and is not a folder")));
        }
        let name = dest.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "out".into());
        let staging = dest.with_file_name(format!(".{name}.partial-{}-{}", std::process::id(), NEXT.fetch_add(1, Ordering::Relaxed)));
        let _ = fs::remove_dir_all(&staging);
        let created = staging.ancestors().take_while(|p| !p.as_os_str().is_empty() && !p.exists()).last().unwrap_or(&staging).to_path_buf();
        fs::create_dir_all(&staging).map_err(|e| IoError::new(&staging, e))?;
        Ok(Self { dest: dest.to_path_buf(), staging, created, committed: false })
    }

    /// Where to write the folder's contents until commit.
    pub fn path(&self) -> &Path {
        &self.staging
    }

    /// The final destination.
    pub fn dest(&self) -> &Path {
        &self.dest
    }

    /// Move the staging folder into place; an earlier folder at the destination is moved aside
    /// first and removed after (put back if the move fails).
    pub fn commit(mut self) -> Result<(), IoError> {
        let old = self
            .staging
            .with_file_name(format!("{}.old", self.staging.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default()));
        let had_old = self.dest.exists();
        if had_old {
            fs::rename(&self.dest, &old).map_err(|e| IoError::new(&self.dest, e))?;
        }
        if let Err(e) = fs::rename(&self.staging, &self.dest) {
            if had_old {
                let _ = fs::rename(&old, &self.dest);
            }
            return Err(IoError::new(&self.dest, e));
        }
        self.committed = true;
        if had_old {
            fs::remove_dir_all(&old).map_err(|e| IoError::new(&old, e))?;
        }
        Ok(())
    }
}

impl Drop for AtomicDir {
    fn drop(&mut self) {
        if !self.committed {
            let _ = fs::remove_dir_all(&self.created);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_folder_replaces_its_destination_only_on_commit() {
        let dir = tempfile::tempdir().unwrap();
        let dest = dir.path().join("bundle");
        write_atomic(&dest.join("a.json"), b"old").unwrap();
        {
            let d = AtomicDir::create(&dest).unwrap();
            write_atomic(&d.path().join("a.json"), b"new but abandoned").unwrap();
            write_atomic(&d.path().join("part/b.bin"), b"x").unwrap();
        }
        assert_eq!(fs::read(dest.join("a.json")).unwrap(), b"old");
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1, "partial folder removed");
        let d = AtomicDir::create(&dest).unwrap();
        write_atomic(&d.path().join("c.json"), b"new").unwrap();
        assert_eq!(d.dest(), dest);
        d.commit().unwrap();
        assert_eq!(fs::read(dest.join("c.json")).unwrap(), b"new");
        assert!(!dest.join("a.json").exists(), "the old folder's files are gone, not merged");
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1, "old folder removed");
        // abandoned under folders it made: they go too
        drop(AtomicDir::create(&dir.path().join("made/for/it")).unwrap());
        assert!(!dir.path().join("made").exists());
        // a new destination; a destination that is a file is refused
        let fresh = dir.path().join("deep/new");
        let d = AtomicDir::create(&fresh).unwrap();
        write_atomic(&d.path().join("x"), b"1").unwrap();
        d.commit().unwrap();
        assert_eq!(fs::read(fresh.join("x")).unwrap(), b"1");
        write_atomic(&dir.path().join("file"), b"f").unwrap();
        assert!(AtomicDir::create(&dir.path().join("file")).is_err());
    }

    #[test]
    fn uncommitted_write_leaves_old_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.txt");
        write_atomic(&p, b"old").unwrap();
        {
            let mut f = AtomicFile::create(&p).unwrap();
            f.write_all(b"new but abandoned").unwrap();
        }
        assert_eq!(fs::read(&p).unwrap(), b"old");
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1, "temp file removed");
        write_atomic(&p, b"new").unwrap();
        assert_eq!(fs::read(&p).unwrap(), b"new");
    }

    #[test]
    fn error_names_the_file() {
        let e = read(Path::new("/nonexistent/x.bvh")).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/x.bvh"));
    }
}
