#!/usr/bin/env bash
# Phone tiers for the real recordings of Debian's pocketsphinx-testdata (LibriVox readings and
# spoken card names), written to crates/eval/tests/fixtures/lipsync/ for the lip-sync tests.
# The recordings themselves are not committed: the tests read them from the Debian package,
# and fixtures/lipsync/SOURCES.md records each file's sha256, which the tests check.
#
# Needs: Debian `pocketsphinx-testdata` (0.8+5prealpha+1-15), python3 (3.11: the pinned wheel's
# hash is of its cp311 build). Installs the aligner, PyPI pocketsphinx 5.1.1 (BSD-2-Clause), in
# a venv outside the repository ($ALIGN_VENV, default /tmp/unigesture-align).
set -euo pipefail
cd "$(dirname "$0")/.."
data=/usr/share/pocketsphinx/test/data
out=crates/eval/tests/fixtures/lipsync
venv=${ALIGN_VENV:-/tmp/unigesture-align}

[ -d "$data/librivox" ] || { echo "align_testdata: $data/librivox is missing: apt-get install pocketsphinx-testdata" >&2; exit 1; }
req=$(mktemp)
echo "pocketsphinx==5.1.1 --hash=sha256:bb8fd0fc7fb08dd8f85da21f5121f34ebf4186a5bee91ce85e2d358e69a448bf" >"$req"
[ -x "$venv/bin/python" ] || python3 -m venv "$venv"
"$venv/bin/pip" install -q --disable-pip-version-check --no-deps --require-hashes -r "$req" ||
  { echo "align_testdata: could not install pocketsphinx 5.1.1 with the pinned hash (python3 must be 3.11)" >&2; exit 1; }

# The recordings must be the ones the manifest names.
while read -r sum file; do
  echo "$sum  $data/$file" | sha256sum -c --quiet - ||
    { echo "align_testdata: $data/$file differs from the manifest (package pocketsphinx-testdata changed?)" >&2; exit 1; }
done < <(sed -n 's/^| `\([0-9a-f]\{64\}\)` | `\([^`]*\)` .*/\1 \2/p' "$out/SOURCES.md")

status=0
"$venv/bin/python" scripts/align_phones.py "$data/librivox/transcription" "$data/librivox" "$out" || status=1
"$venv/bin/python" scripts/align_phones.py "$data/cards/cards.transcription" "$data/cards" "$out" || status=1
exit $status
