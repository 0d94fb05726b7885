#!/usr/bin/env bash
# The white Cornell box's corners (scenes/white: every wall white, so its corners pass light
# back and forth in every channel): for the default solve and each SETTING, the lit RMS against
# the path-traced reference (`render --difference`, the reference's noise taken out), the
# solve's shots, and the mean signed error (points) of two places, each less the ceiling's
# interior (patches three or more from its edges): the ceiling's four patches by the left
# wall's front end, and the left wall's top four patches at the front. An overshoot's debts paid
# through the wrong transport left both 20 % dark. The reference is cached in CACHE_DIR
# (default target/reference-cache; a first run traces it, about two minutes).
#
#   bash scripts/white_corners.sh [CACHE_DIR [SETTING...]]
source "$(dirname "$0")/lib/patch_errors.sh"
cache=${1:-target/reference-cache}
settings=("${@:2}")
[[ ${#settings[@]} -gt 0 ]] || settings=("" "--accel plain")
printf '%-24s %8s %7s %15s %15s\n' setting "lit RMS" shots "ceiling corner" "left wall top"
for a in "${settings[@]}"; do
    read -r -a flags <<<"$a"
    rms=$(patch_errors scenes/white/white.obj "$cache" "${a:-default}" "${flags[@]}")
    python3 - "$out/p.csv" "$out/r.json" "${a:-default}" "$rms" <<'PY'
import csv, json, sys
rows = list(csv.DictReader(open(sys.argv[1])))
report = json.load(open(sys.argv[2]))
def mean(obj, keep):
    v = [100 * float(r["signed_error"]) for r in rows
         if r["object"] == obj and r["lit"] == "1" and r["level"] == "4"
         and keep(int(r["x"]), int(r["y"]))]
    return sum(v) / len(v)
interior = mean("ceiling", lambda x, y: 3 <= x <= 12 and 3 <= y <= 12)
# The ceiling's x runs front to back, y from the left wall; the left wall's x runs front to
# back, y up.
corner = mean("ceiling", lambda x, y: y == 0 and x <= 3) - interior
top = mean("left_wall", lambda x, y: y == 15 and x <= 3) - interior
print(f"{sys.argv[3]:<24} {sys.argv[4] + ' %':>8} {report['shots']:>7} {corner:>+15.2f} {top:>+15.2f}")
PY
done
