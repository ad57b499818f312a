#!/usr/bin/env bash
# Build the page, serve web/ on localhost, and check in headless Chromium that it maps
# the demo room and draws it (test.mjs). Needs what build.sh needs, plus node/npm and
# Debian's chromium (apt-get install chromium).
set -euo pipefail
cd "$(dirname "$0")"
./build.sh
[[ -d node_modules/playwright-core ]] || npm ci --no-audit --no-fund
port=${MEMOCC_WEB_PORT:-8917}
python3 -m http.server "$port" --bind 127.0.0.1 >/dev/null 2>&1 &
server=$!
trap 'kill "$server"' EXIT
for _ in $(seq 50); do
    curl -sf -o /dev/null "http://127.0.0.1:$port/index.html" && break
    sleep 0.1
done
node test.mjs "http://127.0.0.1:$port/index.html"
