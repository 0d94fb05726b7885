#!/usr/bin/env bash
# The Cornell box three ways, 256 x 256 each, into docs/: our default solve
# (cornell-ours.png), the CPU reference through the same renderer (cornell-reference.png: level
# 3 with 16 x 16 receiver points, own error about 0.4 % RMS) and the false-colour relative difference between them
# (cornell-difference.png: red where ours is brighter, blue where darker, full colour at 20 %,
# grey where the reference is dark and the measure does not count; the bar below runs from
# -20 % to +20 %). Prints the RMS relative difference over the lit patches, the figure the
# README quotes. The reference is computed once (minutes on lavapipe's machine) and cached in
# $CACHE (default target/reference-cache).
set -euo pipefail
cd "$(dirname "$0")/.."
CACHE=${CACHE:-target/reference-cache}
mkdir -p "$CACHE"
cargo build --release --quiet
M=target/release/miprad
SCENE=scenes/cornell/cornell.obj
SIZE=(--width 256 --height 256 --cache "$CACHE" --reference-level 3 --reference-points 16)
"$M" render "$SCENE" --reference -o docs/cornell-reference.png "${SIZE[@]}" | grep -E '^(reference|wrote)'
"$M" render "$SCENE" -o docs/cornell-ours.png --difference docs/cornell-difference.png "${SIZE[@]}" |
    grep -E '^(stopped|reference|difference|object|wrote)'
