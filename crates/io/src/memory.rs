//! Read-only files held in memory, under a folder path that need not exist on disk: how the
//! demo bundle compiled into a binary is read where there is no file system (the WebAssembly
//! build, crates/web). [`crate::read`], [`crate::read_to_string`] and [`crate::is_file`] look
//! here first, so every loader that reads through them (bundles, checkpoints, statistics) works
//! on mounted files unchanged: one loading path for files on disk and in memory.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::RwLock;

static MOUNTS: RwLock<BTreeMap<PathBuf, &'static [u8]>> = RwLock::new(BTreeMap::new());

/// Make `files` (paths relative to `root`, `/`-separated) readable under `root`. Mounting the
/// same path again replaces its bytes.
pub fn mount(root: &Path, files: &[(&str, &'static [u8])]) {
    let mut m = MOUNTS.write().unwrap_or_else(|e| e.into_inner());
    for (rel, bytes) in files {
        m.insert(root.join(rel), bytes);
    }
}

/// The bytes mounted at `path`, if any.
pub fn lookup(path: &Path) -> Option<&'static [u8]> {
    MOUNTS.read().unwrap_or_else(|e| e.into_inner()).get(path).copied()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mounted_files_read_through_the_crate_functions() {
        let root = Path::new("/nonexistent/unigesture-memory-test");
        mount(root, &[("a/b.json", b"{\"x\": 1}"), ("c.bin", &[1, 2, 3])]);
        assert_eq!(crate::read_to_string(&root.join("a/b.json")).unwrap(), "{\"x\": 1}");
        assert_eq!(crate::read(&root.join("c.bin")).unwrap(), vec![1, 2, 3]);
        assert!(crate::is_file(&root.join("c.bin")) && !crate::is_file(&root.join("d.bin")));
        let e = crate::read(&root.join("d.bin")).unwrap_err().to_string();
        assert!(e.contains("d.bin"), "{e}");
    }
}
