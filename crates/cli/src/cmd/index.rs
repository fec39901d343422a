//! `unigesture index DIR`: the takes of a BEAT folder, their parts, speaker, type,
//! emotion and split, and the problems found.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::Write as _;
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
    let mut o = String::new();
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
        return emit(&serde_json::to_string_pretty(&out)?);
    }
    let _ = writeln!(o, "{:<28} {:>3} {:<10} {:<12} {:<10} {:<6} parts", "take", "spk", "type", "emotion", "language", "split");
    for (t, s) in index.takes.iter().zip(&splits) {
        let kind = match t.id.take_type {
            0 => "speech".to_string(),
            1 => "conversation".to_string(),
            n => format!("type {n}"),
        };
        let parts: Vec<&str> = Part::ALL.iter().map(|p| if t.get(*p).is_some() { p.ext() } else { "-" }).collect();
        let _ = writeln!(
            o,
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
    let _ = writeln!(
        o,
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
        let _ = writeln!(o, "no problems found");
    } else {
        let _ = writeln!(o, "{} problems:", index.problems.len());
        for p in &index.problems {
            let _ = writeln!(o, "  {p}");
        }
    }
    emit(&o)
}

/// Print `text`; a reader that closed the pipe early (`| head`) is not an error.
fn emit(text: &str) -> anyhow::Result<()> {
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|_| out.write_all(b"\n")).and_then(|_| out.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        r => Ok(r?),
    }
}
