//! The skip rule itself, run in a child process of this test binary under each environment.

use std::process::Command;

const CHILD: &str = "UNIGESTURE_TESTKIT_CHILD";

/// Runs only as the child of `missing_skips_or_fails`: asks for a file that does not exist.
#[test]
fn child_asks_for_an_absent_file() {
    if std::env::var_os(CHILD).is_none() {
        return; // not a skip: this test is the parent's probe and does nothing on its own
    }
    let got = unigesture_testkit::file("/nonexistent/unigesture-testkit/probe.bin", "it never exists");
    assert!(got.is_none());
    println!("child returned");
}

fn child(env: &[(&str, &str)]) -> (bool, String) {
    let mut cmd = Command::new(std::env::current_exe().unwrap());
    cmd.args(["--exact", "child_asks_for_an_absent_file", "--nocapture", "--test-threads", "1"])
        .env(CHILD, "1")
        .env_remove("CI")
        .env_remove("UNIGESTURE_REQUIRE_TOOLS");
    for (k, v) in env {
        cmd.env(k, v);
    }
    let out = cmd.output().unwrap();
    (out.status.success(), format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr)))
}

#[test]
fn missing_skips_or_fails() {
    let (ok, text) = child(&[]);
    assert!(ok, "{text}");
    assert!(
        text.contains("SKIP child_asks_for_an_absent_file: /nonexistent/unigesture-testkit/probe.bin absent (it never exists)"),
        "{text}"
    );
    assert!(text.contains("child returned"), "{text}");
    for env in [[("CI", "true")], [("UNIGESTURE_REQUIRE_TOOLS", "1")]] {
        let (ok, text) = child(&env);
        assert!(!ok, "{env:?}: a missing input must fail the test\n{text}");
        assert!(text.contains("probe.bin absent") && !text.contains("child returned"), "{env:?}: {text}");
        assert!(!text.contains("SKIP"), "{env:?}: {text}");
    }
    let (ok, text) = child(&[("CI", "false"), ("UNIGESTURE_REQUIRE_TOOLS", "0")]);
    assert!(ok && text.contains("SKIP"), "{text}");
}

#[test]
fn present_inputs_pass_through() {
    let me = std::env::current_exe().unwrap();
    assert_eq!(unigesture_testkit::file(&me, "-"), Some(me.clone()));
    assert!(unigesture_testkit::tool(me.to_str().unwrap(), &["--list"], "-"));
}
