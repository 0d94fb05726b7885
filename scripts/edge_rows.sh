#!/usr/bin/env bash
# The rows of patches along an edge, in the smallest scene that shows them too bright:
# scenes/edge (a floor meeting a reflecting wall along an edge, lit by a small light facing
# the wall). For the default solve and a few changes of setting, the floor's mean signed error
# against the path-traced reference per row of patches, from the edge (row 0) outwards, points,
# and the lit RMS (the reference's noise taken out). The reference is cached in CACHE_DIR
# (default target/reference-cache; a first run traces it in about a second).
#
#   bash scripts/edge_rows.sh [CACHE_DIR [SETTING...]]
#
# Each SETTING is one string of flags (e.g. "--accel plain"); without any, the default and
# the five changes above.
source "$(dirname "$0")/lib/patch_errors.sh"
cache=${1:-target/reference-cache}
settings=("${@:2}")
[[ ${#settings[@]} -gt 0 ]] || settings=("" "--no-closure" "--accel plain" "--near-receiver 0" "--hemicube 512")
printf '%-18s %8s  %s\n' setting "lit RMS" "floor rows 0..7 from the edge"
for a in "${settings[@]}"; do
    read -r -a flags <<<"$a"
    rms=$(patch_errors scenes/edge/edge.obj "$cache" "${a:-default}" "${flags[@]}")
    python3 - "$out/p.csv" "${a:-default}" "$rms" <<'PY'
import csv, sys
rows = [r for r in csv.DictReader(open(sys.argv[1])) if r["object"] == "floor" and r["lit"] == "1"]
level = max(int(r["level"]) for r in rows)
# The floor's first edge runs from the corner along +z, away from the wall: `x` counts rows.
means = []
for i in range(8):
    v = [float(r["signed_error"]) for r in rows if int(r["level"]) == level and int(r["x"]) == i]
    means.append(100 * sum(v) / len(v))
print(f"{sys.argv[2]:<18} {sys.argv[3] + ' %':>8}  " + " ".join(f"{m:+.2f}" for m in means))
PY
done
