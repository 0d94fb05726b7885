#!/usr/bin/env bash
# The depth pre-pass against one pass and against the floor shader: per-shot raster time (the
# GPU timestamps around the whole render pass, `per_shot_s.raster` of the JSON report) on the
# room (16 shots) and the hall (32 shots) at R 256, three modes interleaved, RUNS runs each:
#   new   = default (depth pre-pass, then the analytic shader at depth EQUAL)
#   old   = --no-depth-prepass (the analytic shader on every rasterised fragment)
#   floor = --floor-shader (one pass, a trivial ID-only shader: the timing floor)
# Prints each run, the mean of the runs and each mode's least time over the runs (the run
# least disturbed by other work on a shared machine), with ratios. Timings move by 10-20 % and
# more under load: compare the ratios of one run of this script, not numbers across runs.
#
#   bash scripts/prepass_bench.sh            (RUNS=2 by default; MIPRAD=path to use another binary)
set -euo pipefail
cd "$(dirname "$0")/.."
runs=${RUNS:-2}
bin=${MIPRAD:-target/release/miprad}
if [[ -z ${MIPRAD:-} ]]; then
    cargo build --release --quiet
fi
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT

for scene in room hall; do
    shots=16
    [[ $scene == hall ]] && shots=32
    for run in $(seq "$runs"); do
        for mode in new old floor; do
            case $mode in
                new) flag=() ;;
                old) flag=(--no-depth-prepass) ;;
                floor) flag=(--floor-shader) ;;
            esac
            "$bin" solve "scenes/$scene/$scene.obj" --shots "$shots" --hemicube 256 \
                --hemicube-min 256 "${flag[@]}" --report "$out/$scene-$mode-$run.json" >/dev/null 2>&1
        done
    done
done

python3 - "$out" "$runs" <<'EOF'
import json, sys
out, runs = sys.argv[1], int(sys.argv[2])
modes = ["new", "old", "floor"]
print(f"{'per-shot raster, ms (R 256)':<33}{'new':>8} {'old':>8} {'floor':>8}   {'old/new':>7} {'new/floor':>9} {'old/floor':>9}")
for scene in ["room", "hall"]:
    total = {m: 0.0 for m in modes}
    least = {m: float("inf") for m in modes}
    for run in range(1, runs + 1):
        t = {}
        for m in modes:
            with open(f"{out}/{scene}-{m}-{run}.json") as f:
                t[m] = json.load(f)["per_shot_s"]["raster"] * 1e3
            total[m] += t[m]
            least[m] = min(least[m], t[m])
        print(f"{scene:>5} {f'run {run}':<27}{t['new']:8.2f} {t['old']:8.2f} {t['floor']:8.2f}"
              f"   {t['old'] / t['new']:7.2f} {t['new'] / t['floor']:9.2f} {t['old'] / t['floor']:9.2f}")
    for label, t in [(f"mean of {runs}", {m: total[m] / runs for m in modes}), (f"least of {runs}", least)]:
        print(f"{scene:>5} {label:<27}{t['new']:8.2f} {t['old']:8.2f} {t['floor']:8.2f}"
              f"   {t['old'] / t['new']:7.2f} {t['new'] / t['floor']:9.2f} {t['old'] / t['floor']:9.2f}")
EOF
