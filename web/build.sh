#!/usr/bin/env bash
# Build the page: the wasm of this crate, then its JS bindings into web/pkg/. Needs the
# wasm32-unknown-unknown target and wasm-bindgen-cli of exactly the wasm-bindgen
# version in web/Cargo.lock:
#   cargo install wasm-bindgen-cli --version "$(web/build.sh --bindgen-version)"
# Serve web/ over http (python3 -m http.server -d web) and open index.html in a browser
# with WebGPU.
set -euo pipefail
cd "$(dirname "$0")"
version=$(awk '/^name = "wasm-bindgen"$/ { getline; gsub(/[^0-9.]/, ""); print; exit }' Cargo.lock)
if [[ "${1:-}" == --bindgen-version ]]; then
    echo "$version"
    exit 0
fi
if ! wasm-bindgen --version 2>/dev/null | grep -qx "wasm-bindgen $version"; then
    echo "web/build.sh: needs wasm-bindgen-cli $version (cargo install wasm-bindgen-cli --version $version)" >&2
    exit 1
fi
cargo build --release --target wasm32-unknown-unknown
target_dir=${CARGO_TARGET_DIR:-target}
wasm-bindgen --target web --no-typescript --out-dir pkg "$target_dir/wasm32-unknown-unknown/release/memocc_web.wasm"
echo "web/pkg: $(du -sh pkg | cut -f1)"
