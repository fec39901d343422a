#!/usr/bin/env bash
# The demo bundle's face generator retrained on speech with phone timings beside the formant
# corpus it learnt from, into a copy of the bundle (the other parts kept).
#
#   scripts/train_speech_face.sh SPEECH [OUT]    # SPEECH: a folder scripts/speech_corpus.sh wrote
#   BIN=target/release/unigesture scripts/train_speech_face.sh SPEECH   # with a binary already built
#   STEPS=6000 scripts/train_speech_face.sh SPEECH                      # face training steps
#
# Writes OUT/speech_beat (the speech takes in BEAT's layout, the 30 voices on the bundle's four
# speaker slots: `synth --speech --fold-speakers 4`), OUT/formant (the demo's formant corpus,
# scripts/train_demo.sh's command), OUT/mix (both, as links), OUT/cache_mix, OUT/runs/face and
# OUT/bundle: assets/demo/bundle with its face/ replaced.
# The face is trained in the bundle's own face and body normalisation (the cache's stats/body.json
# and stats/face.json are the bundle's): the fusion reads the generator's face in that space.
set -euo pipefail
cd "$(dirname "$0")/.."
SPEECH="${1:?usage: scripts/train_speech_face.sh SPEECH [OUT]}"
OUT="${2:-target/speech_face}"
SEED="${SEED:-0}"
STEPS="${STEPS:-6000}"
[[ -n "${BIN:-}" ]] || cargo build -p unigesture-cli
BIN="${BIN:-${CARGO_TARGET_DIR:-target}/debug/unigesture}"
DEMO=assets/demo/bundle

[ -d "$OUT/speech_beat" ] || $BIN synth --speech "$SPEECH" --fold-speakers 4 --out "$OUT/speech_beat" --seed "$SEED" --gesture-timing synchronous
[ -d "$OUT/formant" ] || $BIN synth --out "$OUT/formant" --speakers 4 --takes 60 --seconds 30 --seed "$SEED" --voices take --gesture-timing synchronous
rm -rf "$OUT/mix"
for src in formant speech_beat; do
  for d in "$OUT/$src"/*/; do
    spk=$(basename "$d")
    mkdir -p "$OUT/mix/$spk"
    for f in "$d"*; do ln -s "$(realpath "$f")" "$OUT/mix/$spk/"; done
  done
done
[ -f "$OUT/cache_mix/meta.json" ] || $BIN prepare --data "$OUT/mix" --out "$OUT/cache_mix" --audio-features mel --split beat --fps 30
cp "$DEMO/stats/face.json" "$OUT/cache_mix/stats/face.json"
cp "$DEMO/stats/body.json" "$OUT/cache_mix/stats/body.json"
$BIN train face --cache "$OUT/cache_mix" --config tiny --seed "$SEED" --emotion-styles --out "$OUT/runs/face" --max-steps "$STEPS"

rm -rf "$OUT/bundle.partial"
cp -r "$DEMO" "$OUT/bundle.partial"
cp "$OUT/runs/face/config.json" "$OUT/runs/face/model.safetensors" "$OUT/bundle.partial/face/"
cp "$OUT/runs/face/stats/audio.json" "$OUT/bundle.partial/face/audio_stats.json"
rm -rf "$OUT/bundle"
mv "$OUT/bundle.partial" "$OUT/bundle"
echo "train_speech_face: $OUT/bundle"
