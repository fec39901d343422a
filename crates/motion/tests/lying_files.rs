//! Files that lie, read through `Bvh::read` so the messages carry the real path.

use unigesture_motion::bvh::{Bvh, BvhWarningKind};
use unigesture_motion::skeleton::beat_bvh;

/// A BEAT-skeleton take with `rows` frame rows whose header claims `declared`.
fn beat_text(rows: usize, declared: usize) -> String {
    let mut b = beat_bvh();
    let base = b.frame(1).to_vec();
    b.motion = (0..rows).flat_map(|f| base.iter().map(move |v| v + f as f64 * 0.01)).collect();
    b.frames = rows;
    b.to_bvh_string().replace(&format!("Frames: {rows}\n"), &format!("Frames: {declared}\n"))
}

#[test]
fn beat_header_claims_7669_frames_holds_957() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("2_scott_0_1_1.bvh");
    std::fs::write(&p, beat_text(957, 7669).replace('\n', "\r\n")).unwrap();
    let (b, w) = Bvh::read(&p).unwrap();
    assert_eq!(b.frames, 957);
    assert_eq!(b.motion.len(), 957 * 228);
    assert_eq!(w.len(), 1);
    assert_eq!(w[0].kind, BvhWarningKind::FrameCountMismatch { declared: 7669, found: 957 });
    let msg = w[0].to_string();
    assert!(msg.contains("2_scott_0_1_1.bvh:") && msg.contains("7669") && msg.contains("957"), "{msg}");
}

#[test]
fn truncated_download_keeps_complete_rows() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("cut.bvh");
    let text = beat_text(20, 20);
    // Cut in the middle of the last row, and also mid-number.
    let cut = text.len() - 700;
    std::fs::write(&p, &text[..cut]).unwrap();
    let (b, w) = Bvh::read(&p).unwrap();
    assert_eq!(b.frames, 19);
    assert!(w.iter().any(|w| matches!(w.kind, BvhWarningKind::TruncatedLastRow { expected: 228, .. })));
    assert!(w.iter().any(|w| w.kind == BvhWarningKind::FrameCountMismatch { declared: 20, found: 19 }));
}

#[test]
fn corrupt_files_are_errors_with_path_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let text = beat_text(5, 5);
    let lines: Vec<&str> = text.lines().collect();
    let motion = lines.iter().position(|l| *l == "MOTION").unwrap();
    let first_row = motion + 4; // 1-based line number of the first frame row
    let cases: Vec<(String, usize, &str)> = vec![
        // Text instead of a number in the second row.
        (text.replacen(&lines[first_row].to_string(), &lines[first_row].replacen("0.", "x.", 1), 1), first_row + 1, "not a number"),
        // A row in the middle missing values.
        (text.replacen(lines[first_row - 1], "1 2 3", 1), first_row, "has 3 values"),
        // Broken hierarchy: an OFFSET with two numbers.
        (text.replacen("OFFSET 0.000000 6.269896 -2.264934", "OFFSET 0.000000 6.269896", 1), 8, "OFFSET has 2 of 3"),
        // Unclosed hierarchy.
        (lines[..100].join("\n"), 100, "end of"),
    ];
    for (i, (t, line, needle)) in cases.into_iter().enumerate() {
        let p = dir.path().join(format!("bad{i}.bvh"));
        std::fs::write(&p, t).unwrap();
        let e = Bvh::read(&p).unwrap_err();
        let msg = e.to_string();
        assert!(msg.starts_with(&format!("{}:{line}:", p.display())), "{msg}");
        assert!(msg.contains(needle), "{msg} lacks {needle}");
        assert_eq!(e.line(), Some(line));
    }
    // Binary garbage (an MP3 header) and a missing file.
    let p = dir.path().join("song.bvh");
    std::fs::write(&p, [0x49u8, 0x44, 0x33, 0x04, 0x00, 0xff, 0xfb, 0x90]).unwrap();
    let msg = Bvh::read(&p).unwrap_err().to_string();
    assert!(msg.contains("song.bvh") && msg.contains("not UTF-8"), "{msg}");
    let msg = Bvh::read(dir.path().join("nope.bvh")).unwrap_err().to_string();
    assert!(msg.contains("nope.bvh"), "{msg}");
}

#[test]
fn mutated_bvh_files_never_panic_and_errors_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("mutated.bvh");
    let valid = beat_text(8, 8);
    let n = unigesture_testkit::fuzz::cases(300);
    let (ok, bad) = unigesture_testkit::fuzz::never_panics(valid.as_bytes(), 1, n, |bytes| {
        std::fs::write(&p, bytes).unwrap();
        match Bvh::read(&p) {
            Ok((b, _)) => {
                assert!(b.motion.iter().all(|v| v.is_finite()), "a non-finite channel value was accepted");
                true
            }
            Err(e) => {
                assert!(e.to_string().contains("mutated.bvh"), "{e}");
                false
            }
        }
    });
    eprintln!("BVH: {n} mutated files, {ok} read, {bad} refused");
    assert!(ok > 0 && bad > 0, "{ok} read, {bad} refused");
}
