#!/usr/bin/env bash
# Where the Cornell box's bright seams along its polygons' edges come from: for the default
# solve and one change of setting at a time, the lit RMS against the path-traced reference
# (`render --difference`, the reference's noise taken out) and, per wall, the mean signed error
# of the reference's patches on the polygon's outer ring less that of its patches three or more
# patches in from the edge (points; positive: the edges are too bright). The reference is cached
# in CACHE_DIR (default target/reference-cache; a first run traces it, about two minutes).
#
#   bash scripts/edge_ring.sh [CACHE_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
cache=${1:-target/reference-cache}
cargo build --release --quiet
M=$PWD/target/release/miprad
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
printf '%-22s %8s %8s %8s %8s %8s %8s\n' setting "lit RMS" ceiling floor back left right
for a in "" "--near-receiver 0" "--no-closure" "--centre-shots" "--refine-links 2" \
    "--hemicube 512" "--near-shooter 0" "--accel plain"; do
    read -r -a flags <<<"$a"
    "$M" render scenes/cornell/cornell.obj -o "$out/c.png" --difference "$out/d.png" \
        --cache "$cache" --patch-errors "$out/p.csv" "${flags[@]}" >"$out/log" 2>&1 ||
        { echo "error: render ${a:-default} failed: $(tail -1 "$out/log")"; exit 1; }
    rms=$(sed -n 's/.*taken out in quadrature: RMS relative difference over lit patches \([0-9.]*\) %.*/\1/p' "$out/log")
    python3 - "$out/p.csv" "${a:-default}" "$rms" <<'PY'
import csv, collections, sys
rows = list(csv.DictReader(open(sys.argv[1])))
cells = []
for obj in ["ceiling", "floor", "back_wall", "left_wall", "right_wall"]:
    rs = [r for r in rows if r["object"] == obj and r["lit"] == "1"]
    level = max(int(r["level"]) for r in rs)
    n = 2 ** level
    ring = collections.defaultdict(list)
    for r in rs:
        if int(r["level"]) != level:
            continue
        x, y = int(r["x"]), int(r["y"])
        ring[min(x, y, n - 1 - x, n - 1 - y, 3)].append(float(r["signed_error"]))
    mean = {d: 100 * sum(v) / len(v) for d, v in ring.items()}
    cells.append(f"{mean[0] - mean[3]:+8.2f}")
print(f"{sys.argv[2]:<22} {sys.argv[3] + ' %':>8} " + " ".join(cells))
PY
done
