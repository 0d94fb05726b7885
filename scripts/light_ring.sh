#!/usr/bin/env bash
# How much of the Cornell box's lit error sits in the ceiling's patches round the light: the
# light hangs 0.1 mm below the ceiling, the ceiling above it is dark, and the patches that
# straddle that dark footprint's edge are partly dark, with relative errors of tens of percent
# that move with every change of link level. For the default solve and one change of setting at
# a time: the lit RMS against the path-traced reference (raw, channels summed per patch, as
# `--patch-errors` writes it) with and without the ceiling's lit patches beside a dark one, and
# the mean signed error of those patches (points). The reference is cached in CACHE_DIR
# (default target/reference-cache; a first run traces it, about two minutes).
#
#   bash scripts/light_ring.sh [CACHE_DIR [SETTING...]]
#
# Each SETTING is one string of flags; without any, the default and the first finer step of
# the budget's knobs that rose there.
source "$(dirname "$0")/lib/patch_errors.sh"
cache=${1:-target/reference-cache}
settings=("${@:2}")
[[ ${#settings[@]} -gt 0 ]] || settings=("" "--hemicube-min 128" "--hemicube 512" "--lod-bias 0"
    "--near-receiver 0.125")
printf '%-24s %12s %14s %10s\n' setting "lit RMS raw" "less the ring" "ring mean"
for a in "${settings[@]}"; do
    read -r -a flags <<<"$a"
    patch_errors scenes/cornell/cornell.obj "$cache" "${a:-default}" "${flags[@]}" >/dev/null
    python3 - "$out/p.csv" "${a:-default}" <<'PY'
import csv, sys
rows = list(csv.DictReader(open(sys.argv[1])))
ceiling = [r for r in rows if r["object"] == "ceiling"]
dark = {(int(r["x"]), int(r["y"])) for r in ceiling if r["lit"] != "1"}
def beside(r):
    x, y = int(r["x"]), int(r["y"])
    return any((x + i, y + j) in dark for i in (-1, 0, 1) for j in (-1, 0, 1))
lit = [r for r in rows if r["lit"] == "1"]
ring = [r for r in ceiling if r["lit"] == "1" and beside(r)]
area = sum(float(r["area"]) for r in lit)
sq = lambda rs: sum(float(r["area"]) * float(r["signed_error"]) ** 2 for r in rs)
mean = sum(float(r["area"]) * float(r["signed_error"]) for r in ring) / sum(float(r["area"]) for r in ring)
print(f"{sys.argv[2]:<24} {100 * (sq(lit) / area) ** .5:10.2f} % {100 * ((sq(lit) - sq(ring)) / area) ** .5:12.2f} % {100 * mean:+10.2f}")
PY
done
