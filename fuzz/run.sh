#!/usr/bin/env bash
# A long fuzz run of one target of memocc_io::fuzzing (fuzz/README.md lists them): seed
# fuzz/corpus/<target>/ with the CI harness's seeds (real files from ../shared/data and
# fixtures), then run cargo-fuzz (nightly) on it. Crashes land in fuzz/artifacts/<target>/.
#   fuzz/run.sh npy 600                 # ten minutes
#   fuzz/run.sh bank 120 -jobs=2        # more libFuzzer options after the time
set -euo pipefail
cd "$(dirname "$0")/.."
target=${1:?usage: fuzz/run.sh <target> [seconds] [libFuzzer options...]}
seconds=${2:-600}
shift $(($# < 2 ? $# : 2))
MEMOCC_FUZZ_CORPUS="$PWD/fuzz/corpus" MEMOCC_FUZZ_INPUTS=0 cargo test --release -q -p memocc-io --test fuzz_readers "fuzz_$target" >/dev/null
cd fuzz
exec cargo +nightly fuzz run "$target" -- -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 "$@"
