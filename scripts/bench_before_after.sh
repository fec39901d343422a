#!/usr/bin/env bash
# CPU speed before and after a change, in one run: builds the training-step bench
# (crates/train/benches/train_step.rs) and the pipeline bench (crates/generate/benches/
# pipeline.rs) at REV and at the working tree, runs them in the order before, after, after,
# before (so that a drift of the machine's speed over the run falls on both sides alike) and
# prints each figure beside its counterpart with the ratio after / before (ms per step: below 1
# is faster; seconds of animation per second: above 1 is faster).
#
#   scripts/bench_before_after.sh [REV]     # default REV: f0b82a1, the last commit before the
#                                           # backends restructuring (tracker issue 11)
#   STEPS=20 scripts/bench_before_after.sh  # training steps per figure (default 20)
#
# Both benches exist at REV with the same measurements (only formatting changed since). The
# pipeline's tiny row runs each tree's own embedded demo bundle: the same architecture, other
# weights when the bundle was retrained; its speed does not depend on the weights. The paper row
# runs random weights of the paper's sizes in both. REV is checked out in a temporary git
# worktree; both builds share one target directory (CARGO_TARGET_DIR, default target/), so the
# dependencies build once.
set -euo pipefail
cd "$(dirname "$0")/.."
REV="${1:-f0b82a1}"
export STEPS="${STEPS:-20}"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$PWD/target}"
out=$(mktemp -d)
old="$out/tree"
git worktree add --detach --quiet "$old" "$REV"
trap 'git worktree remove --force "$old"; rm -rf "$out"' EXIT

# The bench executables of one tree, by name: `cargo bench --no-run` lists them as JSON.
build() { # DIR PKG BENCH -> path of the executable
  (cd "$1" && cargo bench --quiet --no-run -p "$2" --bench "$3" --message-format=json) |
    python3 -c 'import json,sys
for l in sys.stdin:
    m = json.loads(l)
    if m.get("reason") == "compiler-artifact" and m.get("executable") and m["target"]["name"] == sys.argv[1]:
        print(m["executable"])' "$3" | tail -n 1
}
# Each side's tree, and each bench's package folder (crates/NAME, package unigesture-NAME) and
# bench target.
declare -A root=([before]="$old" [after]="$PWD") label=([before]="$REV" [after]="working tree")
declare -A crate=([train]=train [pipeline]=generate) target=([train]=train_step [pipeline]=pipeline)
declare -A exe
for side in before after; do
  for b in train pipeline; do
    exe[$side.$b]=$(build "${root[$side]}" "unigesture-${crate[$b]}" "${target[$b]}")
  done
done

run() { # SIDE BENCH: from its package's folder, as `cargo bench` does
  echo "== $1 (${label[$1]}): $2" >&2
  (cd "${root[$1]}/crates/${crate[$2]}" && "${exe[$1.$2]}" --bench) | tee "$out/$1.$2.txt" >&2
}
run before train
run after train
run after pipeline
run before pipeline

# One line per figure: the training benches' "bare …" / "full loop …" ms per step and the
# pipeline's "s anim / s compute" per sampler and configuration, matched by their label.
python3 - "$out" "$REV" <<'EOF'
import re, sys
d = sys.argv[1]
def figures(side):
    rows = {}
    for line in open(f"{d}/{side}.train.txt"):
        m = re.match(r"(\w+)\s+(\w+)\s+batch\s+(\d+): bare\s+([\d.]+) ms/step, full loop\s+([\d.]+)", line)
        if m:
            net, preset, batch, bare, full = m.groups()
            rows[f"train {net} {preset} b{batch} bare ms/step"] = (float(bare), "ms")
            rows[f"train {net} {preset} b{batch} full ms/step"] = (float(full), "ms")
    config = None
    for line in open(f"{d}/{side}.pipeline.txt"):
        m = re.match(r"== (\w+)", line)
        if m:
            config = m.group(1)
        m = re.match(r"\s+(ddim-\d+)\s+[\d.]+ s\s+([\d.]+) s anim / s compute", line)
        if m and config:
            rows[f"pipeline {config} {m.group(1)} anim s/s"] = (float(m.group(2)), "rate")
        m = re.match(r"\s+peak (\w+): .* \(([\d.]+) s anim / s\): VmHWM ([\d.]+) MiB", line)
        if m:
            rows[f"pipeline {m.group(1)} 600 s anim s/s"] = (float(m.group(2)), "rate")
            rows[f"pipeline {m.group(1)} 600 s VmHWM MiB"] = (float(m.group(3)), "ms")
    return rows
a, b = figures("before"), figures("after")
print(f"\nbefore: {sys.argv[2]}, after: the working tree. ms/step and MiB: below 1x is better; anim s/s: above 1x is faster")
print(f"{'figure':44} {'before':>10} {'after':>10} {'after/before':>13}")
for k in a:
    if k in b:
        print(f"{k:44} {a[k][0]:10.2f} {b[k][0]:10.2f} {b[k][0] / a[k][0]:12.3f}x")
missing = sorted(set(a) ^ set(b))
if missing:
    print("only on one side:", ", ".join(missing))
EOF
