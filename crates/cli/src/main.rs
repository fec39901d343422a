//! `unigesture`: speech in, full-body 3D animation (BEAT skeleton + ARKit face) out.
//!
//! This binary is a thin shell: each subcommand lives in `cmd/<name>.rs`, parses
//! its arguments with clap and calls the library crates; errors are formatted here
//! with `anyhow`, never unwrapped.

#![forbid(unsafe_code)]

mod cmd;

use clap::{Parser, Subcommand};

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser)]
#[command(name = "unigesture", version, about = "Speech to full-body 3D animation (UnifiedGesture-F)", long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Generate a speech-like sample and animate it with the embedded demo model.
    Demo(cmd::demo::Args),
    /// Animate speech audio: BVH, face JSON, ARKit CSV, glTF, HTML viewer.
    Generate(cmd::generate::Args),
    /// Animate speech as it arrives (microphone, file, stdin) and send it to VMC, Live Link, WebSocket.
    Live(cmd::live::Args),
    /// Index a BEAT folder: takes, missing parts, speakers, emotions, splits.
    Index(cmd::index::Args),
    /// Write a synthetic corpus in BEAT's exact layout and formats.
    Synth(cmd::synth::Args),
    /// Print what a BVH, face JSON or audio file holds and the problems found.
    Inspect(cmd::inspect::Args),
    /// Compute audio features (built-in or a pretrained encoder) into safetensors.
    Features(cmd::features::Args),
    /// Build a training cache: windows, features and normalisation stats.
    Prepare(cmd::prepare::Args),
    /// Train one network (face, body, vqvae, fgd) from a prepared cache.
    Train(cmd::train::Args),
    /// Evaluate a model bundle on a dataset split and write report.md / report.json.
    Eval(cmd::eval::Args),
    /// Score predicted motion files against ground truth.
    Metrics(cmd::metrics::Args),
    /// Score faces against the phone tiers of recordings: lip closure, vowels, blinks, channels.
    Lipsync(cmd::lipsync::Args),
}

fn main() -> std::process::ExitCode {
    unigesture_io::alloc::keep_freed_memory();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo(a) => cmd::demo::run(a),
        Command::Generate(a) => cmd::generate::run(a),
        Command::Live(a) => cmd::live::run(a),
        Command::Index(a) => cmd::index::run(a),
        Command::Synth(a) => cmd::synth::run(a),
        Command::Inspect(a) => cmd::inspect::run(a),
        Command::Features(a) => cmd::features::run(a),
        Command::Prepare(a) => cmd::prepare::run(a),
        Command::Train(a) => cmd::train::run(a),
        Command::Eval(a) => cmd::eval::run(a),
        Command::Metrics(a) => cmd::metrics::run(a),
        Command::Lipsync(a) => cmd::lipsync::run(a),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", cmd::report(&e));
            std::process::ExitCode::FAILURE
        }
    }
}
