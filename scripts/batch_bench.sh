#!/usr/bin/env bash
# Batches and drawing ahead against one shot at a time, on this machine, side by side.
#
#   bash scripts/batch_bench.sh [CACHE_DIR]
#
# Modes: `--no-draw-ahead` (one shot per submission, each chosen after the one before it is
# delivered: the paper's order), `--no-draw-ahead --batch 16` (up to 16 shooters of one state in
# the tiles of one attachment, one submission), the default (after a weak shot, the next chosen
# and submitted before the one drawn is taken) and `--batch 16` (both). Each of RUNS rounds (default 2) runs every mode, in a rotated order, on
# scenes/room and scenes/hall to unshot 1 % (`solve --until 0.01`, the report's
# `timing_s.total`, the solve loop, and its shot count), then prints the medians and each
# mode's time over the default's. Then the error each mode leaves: the Cornell box's default
# solve against its path-traced reference (`render --difference`, lit RMS with the reference's
# noise taken out, cached in CACHE_DIR, default target/reference-cache; the first run traces it,
# about two minutes), and the time of that solve.
set -euo pipefail
cd "$(dirname "$0")/.."
runs=${RUNS:-2}
cache=${1:-target/reference-cache}
cargo build --release --quiet
M=$PWD/target/release/miprad
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
modes=("--no-draw-ahead" "--no-draw-ahead --batch 16" "default" "--batch 16")
for round in $(seq 1 "$runs"); do
    for k in 0 1 2 3; do
        m=$(((k + round) % 4))
        read -r -a flags <<<"${modes[$m]/default/}"
        for s in room hall; do
            "$M" solve "scenes/$s/$s.obj" --until 0.01 "${flags[@]}" \
                --report "$out/$m-$round-$s.json" >"$out/log" 2>&1 ||
                { echo "error: solve $s ${modes[$m]} failed: $(tail -1 "$out/log")"; exit 1; }
        done
    done
done
for m in 0 1 2 3; do
    read -r -a flags <<<"${modes[$m]/default/}"
    "$M" render scenes/cornell/cornell.obj -o "$out/c.png" --difference "$out/d.png" \
        --cache "$cache" "${flags[@]}" >"$out/cornell-$m.txt" 2>&1 ||
        { echo "error: render cornell ${modes[$m]} failed: $(tail -1 "$out/cornell-$m.txt")"; exit 1; }
done
python3 - "$out" "$runs" "${modes[@]}" <<'EOF'
import json, re, statistics, sys
out, runs, modes = sys.argv[1], int(sys.argv[2]), sys.argv[3:]
rep = lambda m, r, s: json.load(open(f"{out}/{m}-{r}-{s}.json"))
print(f"{'mode':<26} {'room shots':>10} {'room s':>7} {'ratio':>6} {'hall shots':>10} {'hall s':>7} {'ratio':>6}")
base = {}
for m, name in enumerate(modes):
    row = f"{name:<26}"
    for s in ("room", "hall"):
        t = statistics.median(rep(m, r, s)["timing_s"]["total"] for r in range(1, runs + 1))
        n = rep(m, 1, s)["shots"]
        base.setdefault(s, t)
        row += f" {n:>10} {t:>7.2f} {base[s] / t:>6.2f}"
    print(row)
print("speed-up: the first mode's time over the mode's (above 1: faster); medians of", runs, "rounds")
print()
print(f"{'mode':<26} {'cornell shots':>13} {'solve s':>8} {'lit RMS less noise':>19} {'worst object':>13}")
for m, name in enumerate(modes):
    txt = open(f"{out}/cornell-{m}.txt").read()
    shots, secs = re.search(r"^(\d+) shots on .* in ([0-9.]+) s$", txt, re.M).groups()
    rms = re.search(r"taken out in quadrature: RMS relative difference over lit patches ([0-9.]+) %", txt).group(1)
    worst = re.search(r"worst ([0-9.]+) %", txt).group(1)
    print(f"{name:<26} {shots:>13} {secs:>8} {rms + ' %':>19} {worst + ' %':>13}")
EOF
