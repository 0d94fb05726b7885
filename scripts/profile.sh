#!/usr/bin/env bash
# Where a solve's long tail spends its time, by thread, by library and by function: a build
# with frame pointers and debug information (its own target directory, target/prof), a solve
# of FIRST shots saved, then `perf record` over the next SHOTS shots resumed from it (the weak
# shots that make up most of a converged solve; the start-up is in it once). Prints the
# samples by thread and library (llvmpipe-N: lavapipe's rasteriser threads; miprad: the main
# thread, which also runs lavapipe's vertex stage and binning, "[JIT]" being its generated
# code) and the main thread's functions with their callees included, over 1 % of all samples.
# Needs perf (Debian: linux-perf). perf.data stays in target/prof/run for `perf report`.
#
#   bash scripts/profile.sh [SCENE]      (default scenes/hall/hall.obj; FIRST=3000 SHOTS=1500)
set -euo pipefail
cd "$(dirname "$0")/.."
scene=${1:-scenes/hall/hall.obj}
first=${FIRST:-3000}
more=${SHOTS:-1500}
command -v perf > /dev/null || { echo "profile.sh: perf is not installed (Debian: apt-get install linux-perf)" >&2; exit 1; }
RUSTFLAGS="-C force-frame-pointers=yes" CARGO_PROFILE_RELEASE_DEBUG=1 \
    cargo build --release --quiet --target-dir target/prof \
    || { echo "profile.sh: the build failed" >&2; exit 1; }
bin=target/prof/release/miprad
out=target/prof/run
mkdir -p "$out"
"$bin" solve "$scene" --shots "$first" --save "$out/start.mrad" > "$out/start.log" 2>&1 \
    || { echo "profile.sh: the first solve failed (see $out/start.log)" >&2; exit 1; }
perf record -F 1999 --call-graph fp -o "$out/perf.data" \
    "$bin" solve "$scene" --resume "$out/start.mrad" --shots $((first + more)) > "$out/run.log" 2>&1 \
    || { echo "profile.sh: the profiled solve failed (see $out/run.log)" >&2; exit 1; }
echo "== $scene, shots $first to $((first + more)): samples by thread and library"
perf report -i "$out/perf.data" --no-children --sort comm,dso -g none 2> /dev/null \
    | grep -v '^#' | grep -v '^$' | head -12
echo "== the main thread's functions, callees included, over 1 % of all samples"
perf report -i "$out/perf.data" --children --comm miprad --sort sym -g none --percent-limit 1 2> /dev/null \
    | grep -v '^#' | grep -v '^$' | grep -v 'lang_start\|backtrace\|libc_start\|cli::\|\] main$' | head -30
