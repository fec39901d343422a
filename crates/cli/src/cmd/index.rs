//! `unigesture index DIR`: the takes of a BEAT folder, their parts, speaker, type,
//! emotion and split, and the problems found.

use std::collections::BTreeMap;
use std::path::PathBuf;
use unigesture_data::{index_dir, Part, Split, SplitScheme};

#[derive(clap::Args)]
pub struct Args {
    /// A BEAT folder (e.g. beat_english_v0.2.1), searched recursively.
    pub dir: PathBuf,
    /// Split scheme: `beat` (BEAT's own, by speech id) or `paper` (8:1:1, hash-ordered).
    #[arg(long, default_value = "beat")]
    pub split: SplitScheme,
    /// Print JSON (takes, splits, problems) instead of the table.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let index = index_dir(&args.dir)?;
    let splits = index.splits(args.split);
    if args.json {
        let takes: Vec<serde_json::Value> = index
            .takes
            .iter()
            .zip(&splits)
            .map(|(t, s)| {
                serde_json::json!({
                    "take": t.id.to_string(),
                    "speaker": t.id.speaker,
                    "speaker_name": t.id.name,
                    "type": t.id.take_type,
                    "language": format!("{:?}", t.id.language()),
                    "emotion": t.id.emotion().map(|e| e.name()),
                    "split": s.name(),
                    "files": t,
                    "missing": t.missing().iter().map(|p| p.ext()).collect::<Vec<_>>(),
                })
            })
            .collect();
        let problems: Vec<String> = index.problems.iter().map(|p| p.to_string()).collect();
        let out = serde_json::json!({
            "root": index.root,
            "scheme": args.split.to_string(),
            "takes": takes,
            "problems": problems,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    println!("{:<28} {:>3} {:<10} {:<12} {:<10} {:<6} parts", "take", "spk", "type", "emotion", "language", "split");
    for (t, s) in index.takes.iter().zip(&splits) {
        let kind = match t.id.take_type {
            0 => "speech".to_string(),
            1 => "conversation".to_string(),
            n => format!("type {n}"),
        };
        let parts: Vec<&str> =
            Part::ALL.iter().map(|p| if t.get(*p).is_some() { p.ext() } else { "-" }).collect();
        println!(
            "{:<28} {:>3} {:<10} {:<12} {:<10} {:<6} {}",
            t.id.to_string(),
            t.id.speaker,
            kind,
            t.id.emotion().map(|e| e.name()).unwrap_or("-"),
            format!("{:?}", t.id.language()),
            s.name(),
            parts.join(" ")
        );
    }
    let mut per_split: BTreeMap<Split, usize> = BTreeMap::new();
    for s in &splits {
        *per_split.entry(*s).or_default() += 1;
    }
    let mut speakers: Vec<u32> = index.takes.iter().map(|t| t.id.speaker).collect();
    speakers.dedup();
    let complete = index.takes.iter().filter(|t| t.missing().is_empty()).count();
    println!(
        "\n{} takes ({} complete) from {} speakers under {}; split '{}': train {}, val {}, test {}",
        index.takes.len(),
        complete,
        speakers.len(),
        index.root.display(),
        args.split,
        per_split.get(&Split::Train).unwrap_or(&0),
        per_split.get(&Split::Val).unwrap_or(&0),
        per_split.get(&Split::Test).unwrap_or(&0),
    );
    if index.problems.is_empty() {
        println!("no problems found");
    } else {
        println!("{} problems:", index.problems.len());
        for p in &index.problems {
            println!("  {p}");
        }
    }
    Ok(())
}
