//! The "GT vs GT" row is the ceiling a model can reach: the ground truth fed through the path a
//! model's output takes scores exactly that row (tests/common). A few seconds.

mod common;

use unigesture_data::synth::{synth_take, write_take, SynthRules};
use unigesture_data::{Split, SplitScheme, TakeId, SPEAKERS};
use unigesture_eval::eval::{load_split, EvalSet};
use unigesture_eval::metrics::Seq;
use unigesture_eval::system::LatentEncoder;

/// A stand-in for the FGD encoder: per 16-frame window (stride 8) the mean and the mean
/// absolute frame-to-frame change of four coordinates.
struct WindowStats;

impl LatentEncoder for WindowStats {
    fn latent_dim(&self) -> usize {
        8
    }
    fn encode(&self, p: &Seq) -> Result<Vec<f64>, unigesture_eval::system::EncodeError> {
        let cols = [0, 1, 3 * 20 + 1, 3 * 40 + 2];
        let mut out = Vec::new();
        let mut s = 0;
        while s + 16 <= p.frames() {
            for &c in &cols {
                out.push((s..s + 16).map(|t| p.row(t)[c]).sum::<f64>() / 16.0);
            }
            for &c in &cols {
                out.push((s + 1..s + 16).map(|t| (p.row(t)[c] - p.row(t - 1)[c]).abs()).sum::<f64>() / 15.0);
            }
            s += 8;
        }
        Ok(out)
    }
}

#[test]
fn ground_truth_through_the_model_path_scores_the_ceiling() {
    let tmp = tempfile::tempdir().unwrap();
    let rules = SynthRules::default();
    // BEAT split: takes 1 and 2 are test, 9 and 10 train.
    for spk in &SPEAKERS[..2] {
        for id in [1, 2, 9, 10] {
            let take = synth_take(&rules, &TakeId::new(spk.id, spk.name, 0, id, id), 5.0, 3);
            write_take(&tmp.path().join(spk.id.to_string()), &take, &rules).unwrap();
        }
    }
    let (test, skipped) = load_split(tmp.path(), SplitScheme::Beat, Split::Test, 30.0, None).unwrap();
    assert!(skipped.is_empty(), "{skipped:?}");
    assert_eq!(test.len(), 4);
    let (train, _) = load_split(tmp.path(), SplitScheme::Beat, Split::Train, 30.0, None).unwrap();
    let train: Vec<Seq> = train.into_iter().map(|t| t.positions).collect();
    let set = EvalSet::new(test, &train, Some(Box::new(WindowStats))).unwrap();
    let (oracle, gt) = common::oracle_and_gt_rows(&set);
    common::assert_ceiling(&oracle, &gt, true);
}
