#!/usr/bin/env bash
# The Cornell box three ways, 256 x 256 each, into docs/: our default solve
# (cornell-ours.png), the CPU reference through the same renderer (cornell-reference.png: the
# default, path-traced at level 4 with 16,384 paths per patch and more until its noise over the
# lit patches is at most 0.5 %) and the false-colour relative difference between them
# (cornell-difference.png: red where ours is brighter, blue where darker, full colour at 20 %,
# grey where the reference is dark and the measure does not count; the bar below runs from
# -20 % to +20 %). Prints the RMS relative difference over the lit patches, the figure the
# README quotes (with the reference's noise taken out), and every object's mean against the
# reference and against a path tracer's object means. The reference is computed once (about
# half a minute on two idle cores) and cached in $CACHE (default target/reference-cache).
set -euo pipefail
cd "$(dirname "$0")/.."
CACHE=${CACHE:-target/reference-cache}
mkdir -p "$CACHE"
cargo build --release --quiet
M=target/release/miprad
SCENE=scenes/cornell/cornell.obj
SIZE=(--width 256 --height 256 --cache "$CACHE")
"$M" render "$SCENE" --reference -o docs/cornell-reference.png "${SIZE[@]}" | grep -E '^(reference|wrote)'
"$M" render "$SCENE" -o docs/cornell-ours.png --difference docs/cornell-difference.png "${SIZE[@]}" \
    --object-paths 200000 | grep -E '^(stopped|reference|difference|the path|object|path|  [a-z_0-9]+ +ours|wrote)'
