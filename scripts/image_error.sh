#!/usr/bin/env bash
# The Cornell box's default view (512 x 512) against a path tracer's image of it: the path
# tracer renders it once with $PATHS paths a pixel (default 2,048: about 12 minutes on two cores,
# a block noise of about 0.55 %; 256 paths give 1.5 % in under a minute) and keeps it in $CACHE
# (default target/image-cache); then the default solve is rendered at 1, 2 (render's default)
# and 4 samples a pixel, and each image compared over 8 x 8-pixel blocks of luminance
# (`render --compare`: blocks holding the light, dark ones and those on the view's outline left
# out). Prints one comparison line per sampling, and writes each comparison's block map
# ($CACHE/map-K.png: red where ours is brighter, blue darker, full colour at 10 %, grey left out).
set -euo pipefail
cd "$(dirname "$0")/.."
CACHE=${CACHE:-target/image-cache}
PATHS=${PATHS:-2048}
mkdir -p "$CACHE"
cargo build --release --quiet
M=target/release/miprad
SCENE=scenes/cornell/cornell.obj
TRACED="$CACHE/cornell-pt$PATHS.exr"
if [ ! -f "$TRACED" ]; then
    "$M" render "$SCENE" --path-traced "$PATHS" -o "$TRACED" | grep -E '^(path|wrote)'
fi
for k in 1 2 4; do
    echo "--supersample $k:"
    "$M" render "$SCENE" -o "$CACHE/ours-$k.exr" --supersample "$k" --compare "$TRACED" \
        --compare-map "$CACHE/map-$k.png" --difference-scale 0.1 | grep -E '^(image|compared)'
done
