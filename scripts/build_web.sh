#!/usr/bin/env bash
# Writes the static site of crates/web into DIR (default target/web-site): index.html, the
# wasm-bindgen JavaScript glue and the .wasm module (the inference path with the embedded demo
# bundle). Needs the wasm32 target and wasm-bindgen-cli at the version of the wasm-bindgen
# crate in Cargo.lock:
#   rustup target add wasm32-unknown-unknown
#   cargo install wasm-bindgen-cli --version "$(awk '/^name = "wasm-bindgen"$/ {getline; print $3}' Cargo.lock | tr -d '"')"
# Serve DIR as static files (module scripts do not load from file://), e.g.
#   python3 -m http.server -d target/web-site 8000
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-target/web-site}"
profile="${PROFILE:-release}"
want=$(awk '/^name = "wasm-bindgen"$/ {getline; print $3}' Cargo.lock | tr -d '"')
have=$(wasm-bindgen --version 2>/dev/null | awk '{print $2}' || true)
if [ "$have" != "$want" ]; then
  echo "build_web: wasm-bindgen-cli $want is needed (found: ${have:-none}): cargo install wasm-bindgen-cli --version $want" >&2
  exit 1
fi
flag=$([ "$profile" = release ] && echo --release || echo "")
cargo build -p unigesture-web --lib --target wasm32-unknown-unknown $flag
dir=$([ "$profile" = release ] && echo release || echo debug)
mkdir -p "$out"
# a release site drops the function-name section (1.1 MB of 12.4; a panic's message stays)
names=$([ "$profile" = release ] && echo --remove-name-section || echo "")
wasm-bindgen --target web --no-typescript $names --out-dir "$out" "${CARGO_TARGET_DIR:-target}/wasm32-unknown-unknown/$dir/unigesture_web.wasm"
cp crates/web/site/index.html crates/web/site/worker.js "$out/"
ls -l "$out"
