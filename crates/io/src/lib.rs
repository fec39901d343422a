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

#[cfg(test)]
mod tests {
    use super::*;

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
