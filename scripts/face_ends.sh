#!/usr/bin/env bash
# Gradients across the Cornell box's block faces: for the default solve and each SETTING, the
# lit RMS against the path-traced reference (`render --difference`, the reference's noise taken
# out), the solve's shots, and per block face the mean signed error (points) of the four rows of
# reference patches at the face's first vertical edge less that of the four at its last (rows
# run along the face's width; each row averages its 16 patches up the face). The short block's
# front face (polygon 8) came out 3.1 points darker at its end by the green wall's front corner
# of the floor than at its other end. The reference is cached in CACHE_DIR (default
# target/reference-cache; a first run traces it, about two minutes).
#
#   bash scripts/face_ends.sh [CACHE_DIR [SETTING...]]
source "$(dirname "$0")/lib/patch_errors.sh"
cache=${1:-target/reference-cache}
settings=("${@:2}")
[[ ${#settings[@]} -gt 0 ]] || settings=("" "--near-shooter 0" "--shooter-size 0.03")
for a in "${settings[@]}"; do
    read -r -a flags <<<"$a"
    rms=$(patch_errors scenes/cornell/cornell.obj "$cache" "${a:-default}" "${flags[@]}")
    python3 - "$out/p.csv" "$out/r.json" "${a:-default}" "$rms" <<'PY'
import csv, json, sys
rows = list(csv.DictReader(open(sys.argv[1])))
report = json.load(open(sys.argv[2]))
cells = []
for obj in ["short_block", "tall_block"]:
    for p in sorted({int(r["polygon"]) for r in rows if r["object"] == obj}):
        rs = [r for r in rows if int(r["polygon"]) == p]
        level = max(int(r["level"]) for r in rs)
        n = 2 ** level
        g = {(int(r["x"]), int(r["y"])): 100 * float(r["signed_error"])
             for r in rs if int(r["level"]) == level and r["lit"] == "1"}
        def row(y):
            v = [g[(x, y)] for x in range(n) if (x, y) in g]
            return sum(v) / len(v) if v else 0.0
        ends = sum(row(y) for y in range(4)) / 4 - sum(row(y) for y in range(n - 4, n)) / 4
        cells.append(f"{p}: {ends:+.2f}")
print(f"{sys.argv[3]:<24} lit RMS {sys.argv[4]} %, {report['shots']} shots; first less last rows: "
      + ", ".join(cells))
PY
done
