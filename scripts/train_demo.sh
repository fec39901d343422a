#!/usr/bin/env bash
# Train the demo model bundle: tiny presets on a synthetic BEAT-format corpus.
# About 32 minutes on 2 cores with a release binary (assets/demo/README.md has the parts), most of
# it the body's 20000 steps and the student's 4000 distillation steps.
#
#   scripts/train_demo.sh [OUT]        # default OUT = target/demo
#   SMOKE=1 scripts/train_demo.sh      # a few steps each, to check the pipeline (seconds)
#   BIN=target/release/unigesture scripts/train_demo.sh   # with a binary already built
#   DISTILL=0 scripts/train_demo.sh    # without the 2-step student, the default sampler (DISTILL=N: N distillation steps, default 4000)
#   SPEECH=DIR scripts/train_demo.sh   # also on a speech corpus (scripts/speech_corpus.sh DIR; docs/experiments/real-voices.md)
#
# Writes OUT/beat (corpus; with SPEECH also OUT/speech_beat and OUT/mix, both), OUT/cache (mel), OUT/cache_body (mel+ahead=0.6), OUT/runs/{face,body,vqvae_gt,vqvae,fgd} (and
# runs/body_distilled with DISTILL), OUT/bundle_gt (the paper's recipe: the VQ-VAE trained on the
# ground truth only), OUT/rollouts (that bundle's own B̂, F̂ for the training takes, from its
# default sampler) and the bundle OUT/bundle (its VQ-VAE trained on the rollouts beside the
# ground truth).
# Deterministic: the same commit and seeds give the same bundle.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${1:-target/demo}"
SEED="${SEED:-0}"
[[ -n "${BIN:-}" ]] || cargo build -p unigesture-cli
BIN="${BIN:-${CARGO_TARGET_DIR:-target}/debug/unigesture}"

if [[ "${SMOKE:-0}" == 1 ]]; then
  SPK=2 TAKES=4 SECS=8
  FACE=20 BODY=20 VQ=20 VQ_RO=20 FGD=20
  DISTILL="${DISTILL:+20}"
else
  SPK=4 TAKES=60 SECS=30
  FACE=3000 BODY=20000 VQ=1500 VQ_RO=3000 FGD=1000
  DISTILL="${DISTILL:-4000}"
fi

# The audio guidance λ the bundle samples with (the body is trained with its audio dropped from 15 %
# of the windows: scripts/demo_body.json's audio_mask_prob; eval --audio-guidance chose 0.5)
AG="${AG:-0.5}"

# --voices take: every take in a new voice, so that the face and body follow speech, not a voice;
# --gesture-timing synchronous: strokes on their stressed vowel, which the beat-consistency score
# can read (the ground truth's BC is above the out-of-sync take's; crates/data/src/synth/mod.rs)
$BIN synth --out "$OUT/beat" --speakers "$SPK" --takes "$TAKES" --seconds "$SECS" --seed "$SEED" --voices take --gesture-timing synchronous
corpus="$OUT/beat"
if [[ -n "${SPEECH:-}" ]]; then
  # Speech with phone timings (scripts/speech_corpus.sh): faces from the phones, bodies from the
  # prosody, its voices on the formant corpus's speaker slots; both corpora in one folder of
  # links (their take ids never collide up to 73 formant takes a speaker: crates/data/src/synth/speech.rs)
  $BIN synth --speech "$SPEECH" --fold-speakers "$SPK" --out "$OUT/speech_beat" --seed "$SEED" --gesture-timing synchronous
  rm -rf "$OUT/mix"
  for part in beat speech_beat; do
    for d in "$OUT/$part"/*/; do
      mkdir -p "$OUT/mix/$(basename "$d")"
      for f in "$d"*; do ln -s "$(realpath "$f")" "$OUT/mix/$(basename "$d")/"; done
    done
  done
  corpus="$OUT/mix"
fi
$BIN prepare --data "$corpus" --out "$OUT/cache" --audio-features mel --split beat --fps 30
# The body reads 0.6 s of audio ahead of every frame (features `mel+ahead=0.6`, its own cache) with
# a 32-wide audio projection (scripts/demo_body.json: the tiny preset with audio_latent_dim 32 and
# audio_mask_prob 0.15; widths 0 = the cache's): a chunk's attention sees no audio past its last
# frame, and gestures start before their syllable (crates/features/src/ahead.rs has the ablation)
$BIN prepare --data "$corpus" --out "$OUT/cache_body" --audio-features mel+ahead=0.6 --split beat --fps 30
common=(--cache "$OUT/cache" --config tiny --seed "$SEED")
body=(--cache "$OUT/cache_body" --seed "$SEED")
# The face takes each take's emotion beside its speaker (BEAT's labels, from the speech id): the
# synth's emotions set face offsets (a smile, raised or lowered brows) that a new voice's audio
# does not tell (assets/demo/README.md); `generate --emotion` picks one, neutral by default
$BIN train face  "${common[@]}" --emotion-styles --out "$OUT/runs/face"  --max-steps "$FACE"
$BIN train body  "${body[@]}" --config scripts/demo_body.json --out "$OUT/runs/body"  --max-steps "$BODY"
$BIN train vqvae "${common[@]}" --out "$OUT/runs/vqvae_gt" --max-steps "$VQ"
$BIN train fgd   "${common[@]}" --out "$OUT/runs/fgd"   --max-steps "$FGD"
distilled=()
if [[ -n "${DISTILL:-}" && "${DISTILL:-0}" != 0 ]]; then
  # the student learns the teacher's audio-guided DDIM-50 sample (2 plain evaluations per chunk)
  $BIN train distill "${body[@]}" --config tiny --teacher "$OUT/runs/body" --audio-guidance "$AG" \
    --out "$OUT/runs/body_distilled" --max-steps "$DISTILL"
  distilled=(--distilled "$OUT/runs/body_distilled")
fi
# The fusion trained on what it reads at generation: the networks' own output for the training
# takes (the bundle's default sampler, the student when there is one, at audio guidance λ; no
# fusion), reconstructed beside the ground truth (assets/demo/README.md).
# --face-from-generator: the output face is the face generator's F̂ (the fusion gives the body):
# the VQ-VAE's face reconstruction is coarser than F̂ (assets/demo/README.md)
bundle=(--face "$OUT/runs/face" --body "$OUT/runs/body" --fgd "$OUT/runs/fgd" "${distilled[@]}" --ddim-steps 10 --audio-guidance "$AG" --face-from-generator)
$BIN train bundle "${bundle[@]}" --vqvae "$OUT/runs/vqvae_gt" --out "$OUT/bundle_gt"
$BIN train rollouts --model "$OUT/bundle_gt" --cache "$OUT/cache" --out "$OUT/rollouts" --quiet
$BIN train vqvae "${common[@]}" --rollouts "$OUT/rollouts" --out "$OUT/runs/vqvae" --max-steps "$VQ_RO"
# The student is the bundle's default sampler; --ddim-steps 10 is what `--sampler ddim` runs
$BIN train bundle "${bundle[@]}" --vqvae "$OUT/runs/vqvae" --out "$OUT/bundle"
echo "demo bundle: $OUT/bundle"
