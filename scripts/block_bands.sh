#!/usr/bin/env bash
# The bands on the Cornell box's blocks: for the default solve and a few changes of setting,
# the lit RMS against the path-traced reference (`render --difference`, the reference's noise
# taken out), the solve's shots and time, and per block face the row-to-row and column-to-column
# jumps of the reference patches' signed error (the RMS of the differences between neighbouring
# rows' (columns') mean signed error, points; the reference's own noise puts about 0.17 points
# in each). A step every coarse link leaves shows as a jump. The reference is cached in CACHE_DIR
# (default target/reference-cache; a first run traces it, about two minutes).
#
#   bash scripts/block_bands.sh [CACHE_DIR [SETTING...]]
#
# Each SETTING is one string of flags (e.g. "--refine-strong 0"); without any, the default and
# the three changes below.
source "$(dirname "$0")/lib/patch_errors.sh"
cache=${1:-target/reference-cache}
settings=("${@:2}")
[[ ${#settings[@]} -gt 0 ]] || settings=("" "--refine-strong 0" "--refine-links 1" "--refine-links 2")
for a in "${settings[@]}"; do
    read -r -a flags <<<"$a"
    rms=$(patch_errors scenes/cornell/cornell.obj "$cache" "${a:-default}" "${flags[@]}")
    python3 - "$out/p.csv" "$out/r.json" "${a:-default}" "$rms" <<'PY'
import csv, json, math, sys
rows = list(csv.DictReader(open(sys.argv[1])))
report = json.load(open(sys.argv[2]))
cells = []
for obj in ["short_block", "tall_block"]:
    for p in sorted({int(r["polygon"]) for r in rows if r["object"] == obj}):
        rs = [r for r in rows if int(r["polygon"]) == p and r["lit"] == "1"]
        level = max(int(r["level"]) for r in rs)
        g = {(int(r["x"]), int(r["y"])): float(r["signed_error"]) for r in rs if int(r["level"]) == level}
        if len(g) < 200:  # a face the light and its bounces barely reach
            continue
        def jumps(axis):
            means = []
            for i in range(2 ** level):
                v = [e for k, e in g.items() if k[axis] == i]
                if v:
                    means.append(sum(v) / len(v))
            d = [b - a for a, b in zip(means, means[1:])]
            return 100 * math.sqrt(sum(x * x for x in d) / len(d))
        cells.append(f"{obj.split('_')[0]} {p}: {jumps(1):.2f} / {jumps(0):.2f}")
print(f"{sys.argv[3]:<18} lit RMS {sys.argv[4]} %, {report['shots']} shots, "
      f"{report['timing_s']['total']:.2f} s; rows / columns: " + ", ".join(cells))
PY
done
