#!/usr/bin/env bash
# A training corpus of realistic speech with exact phone timings: 30 speakers of Debian's flite
# and festival voices reading Debian's fortunes, relabelled by one aligner (pocketsphinx 5.1.1),
# augmented (room, microphone, noise, level). scripts/speech_corpus.py says how.
#
#   scripts/speech_corpus.sh OUT [MINUTES]     # default 180 minutes; about 10x real time on 2 cores
#   unigesture synth --speech OUT --out BEAT   # then: faces and bodies in BEAT's layout
#
# Every source is pinned: a Debian package whose version or installed files differ from the
# table below stops the script with the package's name (install them with
# `apt-get install flite festival festvox-kallpc16k festvox-kdlpc16k festvox-us-slt-hts fortunes`);
# the aligner and numpy are installed by hash in a venv outside the repository ($ALIGN_VENV,
# default /tmp/unigesture-align; python3 must be 3.11, the wheels' build). OUT/SOURCES.md records
# what was used, with licences; OUT/MANIFEST.tsv each recording's voice, variant and augmentation.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${1:?usage: scripts/speech_corpus.sh OUT [MINUTES]}"
MINUTES="${2:-180}"
SEED="${SEED:-0}"
venv=${ALIGN_VENV:-/tmp/unigesture-align}

# package | version | sha256 of its installed files (sorted `sha256sum` lines of `dpkg -L`) | licence
sources="flite|2.2-5|c834b116f6bc2d84c26a6e68921cf3717d53d61f1a2c1d5adb3a5b148a549afe|flite's (BSD-like, CMU); a few of its tools GPL-2
libflite1|2.2-5|0d4d7fbbdc92621414fd7436d5b404f48fe54c1c2628dd24e8e7456530af7afd|flite's (BSD-like, CMU): the kal16, awb, rms and slt voices
festival|1:2.5.0-9|7af22d674adf997831513d09d04c5275fe02680cf680ff241b60cf5ef5cfec1e|X11-like (CSTR, University of Edinburgh)
festvox-kallpc16k|2.4-1|6ec51121df72775ac4dbb58eeb171f794b8f7605fc878c31867639a4f0733e41|X11-like (CSTR/CMU)
festvox-kdlpc16k|1.4.0-6.1|040c2d778049b1f66e5a0a499e8f6b5510c4ab668c49e7eca2be263e8b76b3ae|X11-like (CSTR/CMU)
festvox-us-slt-hts|0.2010.10.25-4|e725b266f914b3aca6d5c5ec63f8113f9f30cc0e0560b61c27afec59ecf536df|EST-2003 and BSD-3-Clause (CMU ARCTIC)
festlex-cmu|2.4-2|227be2ef8e7081be4a1df4a5a9265fbb4c0bab8021a5d3e504893619dc87cc91|X11-like (CMUdict)
festlex-poslex|2.4-1|4c27085421a9860ba7aef4d31c93abbf4aea04783c2f3157ba3a39290c76ef81|X11-like (CSTR)
fortunes-min|1:1.99.1-7.3|f76e4819d74c33fefdf674a8efef6d271d5e7e9a5e33f0ddf5a0dda3d9c28a0c|BSD-4-Clause (fortune-mod); the quotations are read as prompts, not shipped
fortunes|1:1.99.1-7.3|20f3fa1735bbd11b3f4b951106a0f13a95ad88ba28c48f1497731acab9383fbc|BSD-4-Clause (fortune-mod); the quotations are read as prompts, not shipped"

pkghash() { dpkg -L "$1" | sort | while read -r f; do [ -f "$f" ] && [ ! -L "$f" ] && sha256sum "$f"; done | sha256sum | cut -d' ' -f1; }
while IFS='|' read -r pkg ver sum _; do
  have=$(dpkg-query -W -f='${Version}' "$pkg" 2>/dev/null || true)
  [ -n "$have" ] || { echo "speech_corpus: Debian package $pkg is not installed (apt-get install $pkg)" >&2; exit 1; }
  [ "$have" = "$ver" ] || { echo "speech_corpus: Debian package $pkg is $have, the corpus is pinned to $ver" >&2; exit 1; }
  [ "$(pkghash "$pkg")" = "$sum" ] || { echo "speech_corpus: the installed files of Debian package $pkg $ver differ from the pinned hash" >&2; exit 1; }
done <<<"$sources"

req=$(mktemp)
cat >"$req" <<'EOF'
pocketsphinx==5.1.1 --hash=sha256:bb8fd0fc7fb08dd8f85da21f5121f34ebf4186a5bee91ce85e2d358e69a448bf
numpy==2.4.6 --hash=sha256:89cd468399cfd2504718f0ba50e410dca55a170b61a02ad92bb18c8a65186e93
EOF
[ -x "$venv/bin/python" ] || python3 -m venv "$venv"
"$venv/bin/pip" install -q --disable-pip-version-check --no-deps --require-hashes -r "$req" ||
  { echo "speech_corpus: could not install pocketsphinx 5.1.1 and numpy 2.4.6 with the pinned hashes (python3 must be 3.11)" >&2; exit 1; }

[ ! -e "$OUT" ] || { echo "speech_corpus: $OUT exists: remove it or name another folder" >&2; exit 1; }
tmp="$OUT.partial"
rm -rf "$tmp"
"$venv/bin/python" scripts/speech_corpus.py "$tmp" --minutes "$MINUTES" --seed "$SEED"
{
  echo "# Sources of this speech corpus (scripts/speech_corpus.sh, seed $SEED, $MINUTES minutes asked)"
  echo
  echo "| source | version | sha256 | licence |"
  echo "|---|---|---|---|"
  while IFS='|' read -r pkg ver sum lic; do echo "| Debian \`$pkg\` | $ver | \`$sum\` | $lic |"; done <<<"$sources"
  echo "| PyPI \`pocketsphinx\` (aligner, en-us model and dictionary) | 5.1.1 | \`bb8fd0fc7fb08dd8f85da21f5121f34ebf4186a5bee91ce85e2d358e69a448bf\` | BSD-2-Clause |"
  echo "| PyPI \`numpy\` | 2.4.6 | \`89cd468399cfd2504718f0ba50e410dca55a170b61a02ad92bb18c8a65186e93\` | BSD-3-Clause |"
  echo
  echo "Every licence above allows redistributing what is trained on the synthesised speech."
} >"$tmp/SOURCES.md"
mv "$tmp" "$OUT"
echo "speech_corpus: $OUT ($(tail -n +2 "$OUT/MANIFEST.tsv" | wc -l) recordings)"
