//! `unigesture eval` on a small test split where a baseline cannot be built: the out-of-sync
//! baseline ("another take of the same speaker") needs a speaker with two takes. With none,
//! the report is written without that row and its notes say why; with one such speaker, the
//! row is there and the take without a partner is named in the row's notes.
//!
//! The model is the embedded demo bundle (assets/demo/bundle, trained on the synthetic corpus);
//! the takes are synthetic (crates/data `synth`), 6 s each, BEAT split scheme (take 0_1 and 0_2
//! test, 0_9 train).

use std::path::{Path, PathBuf};

use unigesture_data::synth::{synth_take, write_take, SynthRules};
use unigesture_data::{TakeId, SPEAKERS};
use unigesture_eval::eval::report::Report;
use unigesture_eval::eval::run::{run, EvalConfig};
use unigesture_generate::Sampler;

const OTHER_TAKE: &str = "other take (out of sync)";

fn demo_bundle() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/demo/bundle")
}

/// A corpus in `root` with, per speaker index, the given take numbers (`n` → take `0_n`).
fn corpus(root: &Path, takes: &[(usize, &[u32])]) {
    let rules = SynthRules::default();
    for &(s, ids) in takes {
        let spk = &SPEAKERS[s];
        for &id in ids {
            let take = synth_take(&rules, &TakeId::new(spk.id, spk.name, 0, id, id), 6.0, 5);
            write_take(&root.join(spk.id.to_string()), &take, &rules).unwrap();
        }
    }
}

fn evaluate(root: &Path) -> (Report, String, serde_json::Value) {
    let mut ec = EvalConfig::new(vec![demo_bundle()], root.join("beat"), root.join("report"));
    ec.samplers = vec![Sampler::ddim(2, 0.0)];
    std::fs::create_dir_all(root.join("report")).unwrap();
    let (report, _) = run(&ec, &mut |_| {}).unwrap();
    let md = std::fs::read_to_string(root.join("report/report.md")).unwrap();
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(root.join("report/report.json")).unwrap()).unwrap();
    (report, md, json)
}

fn labels(r: &Report) -> Vec<&str> {
    r.systems.iter().map(|s| s.label.as_str()).collect()
}

#[test]
fn no_speaker_with_two_test_takes_leaves_the_out_of_sync_row_out_with_a_note() {
    let tmp = tempfile::tempdir().unwrap();
    corpus(&tmp.path().join("beat"), &[(0, &[1, 9]), (1, &[1, 9])]);
    let (report, md, json) = evaluate(tmp.path());
    assert_eq!(report.takes.len(), 2, "{:?}", report.takes);
    let l = labels(&report);
    assert!(!l.contains(&OTHER_TAKE), "{l:?}");
    for b in ["GT vs GT", "mean pose", "time-reversed GT", "matched noise"] {
        assert!(l.contains(&b), "{b} missing from {l:?}");
    }
    assert_eq!(report.notes.len(), 1, "{:?}", report.notes);
    let note = &report.notes[0];
    assert!(note.contains(OTHER_TAKE) && note.contains("no speaker has two takes"), "{note}");
    assert!(md.contains("## Notes") && md.contains(note.as_str()), "{md}");
    assert!(!md.contains(&format!("| {OTHER_TAKE} |")), "{md}");
    assert_eq!(json["notes"][0].as_str(), Some(note.as_str()));
}

#[test]
fn a_speaker_with_one_test_take_is_left_out_of_the_out_of_sync_row() {
    let tmp = tempfile::tempdir().unwrap();
    corpus(&tmp.path().join("beat"), &[(0, &[1, 2, 9]), (1, &[1, 9])]);
    let (report, md, _) = evaluate(tmp.path());
    assert_eq!(report.takes.len(), 3, "{:?}", report.takes);
    assert!(report.notes.is_empty(), "{:?}", report.notes);
    let other = report.systems.iter().find(|s| s.label == OTHER_TAKE).expect("the out-of-sync row");
    // the first speaker's two takes, each scored against the other; the second speaker's named
    assert_eq!(other.summary.takes, 2);
    let lone = format!("{}_{}_0_1_1", SPEAKERS[1].id, SPEAKERS[1].name);
    assert!(other.summary.notes.iter().any(|n| n.contains(&lone) && n.contains("no other take")), "{:?}", other.summary.notes);
    assert!(md.contains(&format!("| {OTHER_TAKE} |")), "{md}");
}
