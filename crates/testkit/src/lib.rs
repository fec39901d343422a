//! The workspace's one rule for a test that needs something from outside the repository (a
//! Debian package's files, a tool on the `PATH`, weights downloaded by `.ci/run`):
//!
//! - when it is there, the test runs;
//! - when it is missing, the test prints `SKIP <test>: <why>` to stderr (past the harness's
//!   output capture, so it shows in every run) and returns (passes);
//! - under `CI=true` or `UNIGESTURE_REQUIRE_TOOLS=1` a missing input fails the test instead, so
//!   a CI run whose install broke cannot pass without testing.
//!
//! `<test>` is the running test's name (the test harness names each test's thread after it).
//! Every test that depends on something external goes through [`missing`] (directly or via
//! [`file`], [`env_file`], [`tool`]); nothing else in the workspace may skip a test.

#![forbid(unsafe_code)]

pub mod fuzz;

use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Whether a missing external input fails the test: `CI` is `true`/`1`, or
/// `UNIGESTURE_REQUIRE_TOOLS` is `1`/`true`.
pub fn strict() -> bool {
    let on = |var: &str| std::env::var(var).is_ok_and(|v| matches!(v.trim().to_ascii_lowercase().as_str(), "1" | "true" | "yes"));
    on("CI") || on("UNIGESTURE_REQUIRE_TOOLS")
}

/// The running test's name (its thread's name under the test harness).
pub fn test_name() -> String {
    std::thread::current().name().unwrap_or("<unnamed test>").to_string()
}

/// The external input described by `why` is missing: print `SKIP <test>: <why>`, or panic
/// when [`strict`]. The caller returns (skips) after this.
#[track_caller]
pub fn missing(why: impl std::fmt::Display) {
    let test = test_name();
    if strict() {
        panic!("{test}: {why} (CI=true or UNIGESTURE_REQUIRE_TOOLS=1: a missing external input fails the test)");
    }
    // Straight to the process's stderr, past the test harness's output capture, so the line
    // shows in a plain `cargo test` run (and `.ci/run` counts it).
    use std::io::Write as _;
    let _ = writeln!(std::io::stderr().lock(), "SKIP {test}: {why}");
}

/// `path` if it exists; otherwise [`missing`] with `"<path> absent (<how>)"` and `None`.
/// `how` says how to get it, e.g. `"apt-get install assimp-testmodels"`.
#[track_caller]
pub fn file(path: impl AsRef<Path>, how: &str) -> Option<PathBuf> {
    let path = path.as_ref();
    if path.exists() {
        return Some(path.to_path_buf());
    }
    missing(format!("{} absent ({how})", path.display()));
    None
}

/// The existing file named by environment variable `var`; otherwise [`missing`] (unset, or set
/// to a path that does not exist) and `None`.
#[track_caller]
pub fn env_file(var: &str, how: &str) -> Option<PathBuf> {
    match std::env::var_os(var) {
        None => {
            missing(format!("{var} is not set ({how})"));
            None
        }
        Some(p) => {
            let p = PathBuf::from(p);
            if p.exists() {
                Some(p)
            } else {
                missing(format!("{var}={} does not exist ({how})", p.display()));
                None
            }
        }
    }
}

/// Whether `program probe_args…` starts and exits with success; otherwise [`missing`] and
/// `false`.
#[track_caller]
pub fn tool<S: AsRef<OsStr>>(program: &str, probe_args: &[S], how: &str) -> bool {
    match Command::new(program).args(probe_args).output() {
        Ok(o) if o.status.success() => true,
        Ok(o) => {
            missing(format!("`{program}` is installed but its probe failed ({}; {how})", o.status));
            false
        }
        Err(e) => {
            missing(format!("`{program}` cannot be run: {e} ({how})"));
            false
        }
    }
}

pub mod browser;
pub mod serve;
