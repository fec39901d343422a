//! The demo model bundle compiled into the binary (`assets/demo/bundle/`, see
//! `assets/demo/README.md` for what it is trained on and the command that reproduces it).
//!
//! [`demo_bundle_dir`] writes the embedded files once to a cache folder named after their
//! SHA-256 (`$UNIGESTURE_CACHE`, else `$XDG_CACHE_HOME/unigesture`, else `~/.cache/unigesture`,
//! else the system temp dir; then `demo-bundle-<hash>`), each file atomically and
//! `bundle.json` last, so concurrent runs and interrupted writes are safe; a folder whose files
//! already have the right sizes is reused. [`Bundle::load`] then reads it like any bundle:
//! one loading path for embedded and user bundles.

use std::path::PathBuf;

use sha2::{Digest, Sha256};

use crate::{Bundle, GenerateError, Generator};

mod files {
    include!(concat!(env!("OUT_DIR"), "/embedded_bundle.rs"));
}

/// The embedded files `(relative path, bytes)`; empty when the crate was built without
/// `assets/demo/bundle`.
pub fn files() -> &'static [(&'static str, &'static [u8])] {
    files::FILES
}

/// Whether this build carries the demo bundle.
pub fn available() -> bool {
    files().iter().any(|(p, _)| *p == "bundle.json")
}

/// SHA-256 over every (path, bytes) pair, hex.
pub fn digest() -> String {
    let mut h = Sha256::new();
    for (p, b) in files() {
        h.update((p.len() as u64).to_le_bytes());
        h.update(p.as_bytes());
        h.update((b.len() as u64).to_le_bytes());
        h.update(b);
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

/// Total size of the embedded bundle in bytes.
pub fn size_bytes() -> usize {
    files().iter().map(|(_, b)| b.len()).sum()
}

fn cache_root() -> PathBuf {
    if let Some(p) = std::env::var_os("UNIGESTURE_CACHE") {
        return PathBuf::from(p);
    }
    if let Some(p) = std::env::var_os("XDG_CACHE_HOME") {
        return PathBuf::from(p).join("unigesture");
    }
    if let Some(p) = std::env::var_os("HOME") {
        return PathBuf::from(p).join(".cache/unigesture");
    }
    std::env::temp_dir().join("unigesture")
}

/// The folder holding the demo bundle's files (written on first use; module docs).
pub fn demo_bundle_dir() -> Result<PathBuf, GenerateError> {
    if !available() {
        return Err(GenerateError::Bundle {
            dir: PathBuf::from("assets/demo/bundle"),
            problem: "this binary was built without the embedded demo bundle (the folder was missing at build time); \
                      pass --model DIR or rebuild from a full checkout"
                .into(),
        });
    }
    let dir = cache_root().join(format!("demo-bundle-{}", &digest()[..16]));
    write_bundle_to(&dir)?;
    Ok(dir)
}

/// Write the embedded files under `dir` (skipping files already there with the right size;
/// `bundle.json` last).
pub fn write_bundle_to(dir: &std::path::Path) -> Result<(), GenerateError> {
    let mut last = None;
    for (rel, bytes) in files() {
        if *rel == "bundle.json" {
            last = Some(*bytes);
            continue;
        }
        write_if_needed(&dir.join(rel), bytes)?;
    }
    match last {
        Some(b) => write_if_needed(&dir.join("bundle.json"), b),
        None => Err(GenerateError::Bundle { dir: dir.to_path_buf(), problem: "this binary has no embedded demo bundle".into() }),
    }
}

fn write_if_needed(path: &std::path::Path, bytes: &[u8]) -> Result<(), GenerateError> {
    if std::fs::metadata(path).map(|m| m.len() == bytes.len() as u64).unwrap_or(false) {
        return Ok(());
    }
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(|e| unigesture_io::IoError::new(parent, e))?;
    }
    unigesture_io::write_atomic(path, bytes)?;
    Ok(())
}

/// The embedded demo bundle, loaded (flex CPU device).
pub fn demo_bundle() -> Result<Bundle, GenerateError> {
    demo_bundle_on(&burn::prelude::Device::flex())
}

/// The embedded demo bundle, loaded onto `device`.
pub fn demo_bundle_on(device: &burn::prelude::Device) -> Result<Bundle, GenerateError> {
    Ok(Bundle::load(&demo_bundle_dir()?, device)?)
}

/// A generator on the embedded demo bundle (label "embedded demo bundle <hash>"), flex CPU device.
pub fn demo_generator() -> Result<Generator, GenerateError> {
    demo_generator_on(&burn::prelude::Device::flex())
}

/// [`demo_generator`] on `device`.
pub fn demo_generator_on(device: &burn::prelude::Device) -> Result<Generator, GenerateError> {
    let mut g = Generator::new_on(demo_bundle_on(device)?, device)?;
    g.label = format!("embedded demo bundle {}", &digest()[..16]);
    Ok(g)
}

/// The demo bundle read from memory ([`unigesture_io::memory`]), without writing the cache
/// folder: for targets without a file system (the WebAssembly build). The same files, the same
/// [`Bundle::load`].
pub fn demo_bundle_in_memory(device: &burn::prelude::Device) -> Result<Bundle, GenerateError> {
    if !available() {
        return Err(GenerateError::Bundle {
            dir: PathBuf::from("assets/demo/bundle"),
            problem: "this build has no embedded demo bundle".into(),
        });
    }
    let root = PathBuf::from(format!("/embedded/demo-bundle-{}", &digest()[..16]));
    unigesture_io::memory::mount(&root, files());
    Ok(Bundle::load(&root, device)?)
}
