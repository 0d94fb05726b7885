#!/usr/bin/env bash
# Links refined where their factor varies (`--refine-links K`), against K = 0 (the mip
# selection's links, the default): the Cornell box at the default stop and converged
# (--tolerance 0.001), per patch against the path-traced reference (`render --difference`,
# noise taken out; $PATHS paths a patch, default 16,384, cached in $CACHE) and, when the
# path tracer's image of the default view is in $CACHE/cornell-pt2048.exr (scripts/image_error.sh
# makes it), as an image over 8 x 8-pixel blocks (`render --compare`). Then the room at its
# default stop against its level-0 reference. Prints shots, time and error per run; writes
# the difference images to $OUT (default target/refine-links).
set -euo pipefail
cd "$(dirname "$0")/.."
CACHE=${CACHE:-target/image-cache}
OUT=${OUT:-target/refine-links}
PATHS=${PATHS:-16384}
KS=${KS:-0 3}
mkdir -p "$CACHE" "$OUT"
cargo build --release --quiet
M=target/release/miprad
SCENE=scenes/cornell/cornell.obj
TRACED="$CACHE/cornell-pt2048.exr"
for stop in "" "--tolerance 0.001"; do
    for k in $KS; do
        tag="cornell-k$k${stop:+-converged}"
        echo "cornell ${stop:-default stop}, --refine-links $k:"
        "$M" render "$SCENE" -o "$OUT/$tag.png" --refine-links "$k" $stop \
            --difference "$OUT/$tag-d.png" --reference-paths "$PATHS" --cache "$CACHE" |
            grep -E '^([0-9]+ shots|the path-traced|object means)'
        if [ -f "$TRACED" ]; then
            "$M" render "$SCENE" -o "$OUT/$tag.exr" --refine-links "$k" $stop \
                --compare "$TRACED" | grep -E '^compared'
        fi
    done
done
for k in $KS; do
    echo "room, --refine-links $k:"
    "$M" render scenes/room/room.obj -o "$OUT/room-k$k.png" --refine-links "$k" \
        --difference "$OUT/room-k$k-d.png" --reference-level 0 --reference-paths "$PATHS" \
        --cache "$CACHE" | grep -E '^([0-9]+ shots|the path-traced|object means)'
done
