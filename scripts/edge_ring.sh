#!/usr/bin/env bash
# Where the Cornell box's bright seams along its polygons' edges come from: for the default
# solve and one change of setting at a time, the lit RMS against the path-traced reference
# (`render --difference`, the reference's noise taken out) and, per wall, the mean signed error
# of the reference's patches on the polygon's outer ring less that of its patches three or more
# patches in from the edge (points; positive: the edges are too bright). Patches beside a dark
# one (the ceiling's round the light, the floor's round the blocks' feet) are left out of both:
# they are partly dark, and their large relative errors would set the baseline. The reference is cached
# in CACHE_DIR (default target/reference-cache; a first run traces it, about two minutes).
#
#   bash scripts/edge_ring.sh [CACHE_DIR [SETTING...]]
#
# Each SETTING is one string of flags (e.g. "--accel plain"); without any, the default and
# the seven changes below.
source "$(dirname "$0")/lib/patch_errors.sh"
cache=${1:-target/reference-cache}
settings=("${@:2}")
[[ ${#settings[@]} -gt 0 ]] || settings=("" "--near-receiver 0" "--no-closure" "--centre-shots"
    "--refine-links 2" "--hemicube 512" "--near-shooter 0" "--accel plain")
printf '%-22s %8s %8s %8s %8s %8s %8s\n' setting "lit RMS" ceiling floor back left right
for a in "${settings[@]}"; do
    read -r -a flags <<<"$a"
    rms=$(patch_errors scenes/cornell/cornell.obj "$cache" "${a:-default}" "${flags[@]}")
    python3 - "$out/p.csv" "${a:-default}" "$rms" <<'PY'
import csv, collections, sys
rows = list(csv.DictReader(open(sys.argv[1])))
cells = []
for obj in ["ceiling", "floor", "back_wall", "left_wall", "right_wall"]:
    rs = [r for r in rows if r["object"] == obj and r["lit"] == "1"]
    level = max(int(r["level"]) for r in rs)
    n = 2 ** level
    lit = {(int(r["x"]), int(r["y"])) for r in rs if int(r["level"]) == level}
    ring = collections.defaultdict(list)
    for r in rs:
        if int(r["level"]) != level:
            continue
        x, y = int(r["x"]), int(r["y"])
        beside_dark = any((x + i, y + j) not in lit
                          for i in (-1, 0, 1) for j in (-1, 0, 1)
                          if 0 <= x + i < n and 0 <= y + j < n)
        if beside_dark:
            continue
        ring[min(x, y, n - 1 - x, n - 1 - y, 3)].append(float(r["signed_error"]))
    mean = {d: 100 * sum(v) / len(v) for d, v in ring.items()}
    cells.append(f"{mean[0] - mean[3]:+8.2f}")
print(f"{sys.argv[2]:<22} {sys.argv[3] + ' %':>8} " + " ".join(cells))
PY
done
