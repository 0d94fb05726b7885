#!/usr/bin/env bash
# What each of the error control's defaults costs: the default solve of a scene, and the same
# with one default turned back to the paper's method at a time, timed alternately with an older
# build's default solve on this machine (only the ratios of one run compare), and each solve's
# lit RMS against the path-traced reference (the first round's solution, `render --solution
# --difference`).
#
#   bash scripts/default_cost.sh OLD_MIPRAD [NEW_MIPRAD] [CACHE_DIR]
#
# OLD_MIPRAD is a release binary of the older commit, e.g.
#   git worktree add --detach /tmp/old REV && (cd /tmp/old && cargo build --release)
# NEW_MIPRAD defaults to target/release/miprad. CACHE_DIR (default: a temporary folder) holds
# the reference; computing it takes about four minutes on the Cornell box, so keep one.
# SCENE (default scenes/cornell/cornell.obj), RUNS (default 3) rounds; each round runs the old
# build and every setting, the old first in odd rounds and last in even ones. Times are the
# report's `timing_s.total` (the solve loop; loading and set-up not in it). Prints one row a
# setting: shots, median time, time over the old build's median, lit RMS less the reference's
# noise, and the worst object mean against the reference. SETTINGS (default: the default and each
# default turned off alone) is a list of settings separated by ";", e.g.
#   SETTINGS="; --near-shooter 1; --near-shooter 1 --refine-strong 0"   ("" is the default).
set -euo pipefail
cd "$(dirname "$0")/.."
old=${1:?usage: scripts/default_cost.sh OLD_MIPRAD [NEW_MIPRAD] [CACHE_DIR]}
new=${2:-target/release/miprad}
scene=${SCENE:-scenes/cornell/cornell.obj}
runs=${RUNS:-3}
for b in "$old" "$new"; do
    [ -x "$b" ] || { echo "error: $b is not an executable miprad" >&2; exit 1; }
done
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cache=${3:-$work/cache}
mkdir -p "$cache"

each_off="; --refine-strong 0; --near-shooter 0; --strong-shooter 0; --near-receiver 0"
each_off+="; --no-closure; --centre-shots"
IFS=';' read -r -a flags <<<"${SETTINGS:-$each_off}"

solve() { # label binary report args...
    local label=$1 bin=$2 report=$3
    shift 3
    if ! "$bin" solve "$scene" "$@" --report "$report" > "$report.log" 2>&1; then
        echo "error: $label failed: $(tail -n 1 "$report.log")" >&2
        exit 1
    fi
}

for i in $(seq 1 "$runs"); do
    [ $((i % 2)) -eq 1 ] && solve old "$old" "$work/old-$i.json"
    for k in "${!flags[@]}"; do
        read -r -a f <<<"${flags[$k]}"
        # The first round keeps each solution for its error, rendered from it below.
        [ "$i" -eq 1 ] && f+=(--save "$work/s$k.mrad")
        solve "setting '${flags[$k]}'" "$new" "$work/s$k-$i.json" "${f[@]}"
    done
    [ $((i % 2)) -eq 0 ] && solve old "$old" "$work/old-$i.json"
    echo "round $i of $runs done" >&2
done

for k in "${!flags[@]}"; do
    if ! "$new" render "$scene" --solution "$work/s$k.mrad" -o "$work/img.png" \
        --difference "$work/diff.png" --cache "$cache" > "$work/s$k.diff" 2>&1; then
        echo "error: render of setting '${flags[$k]}' failed: $(tail -n 1 "$work/s$k.diff")" >&2
        exit 1
    fi
done

python3 - "$work" "$runs" "${flags[@]}" <<'EOF'
import json, re, statistics, sys
work, runs, flags = sys.argv[1], int(sys.argv[2]), sys.argv[3:]
def times(side):
    rs = [json.load(open(f"{work}/{side}-{i}.json")) for i in range(1, runs + 1)]
    return rs[0]["shots"], [r["timing_s"]["total"] for r in rs]
shots, t = times("old")
t_old = statistics.median(t)
print(f"old build: {shots} shots, {t_old:.2f} s (rounds: {' / '.join(f'{x:.2f}' for x in t)})")
print("| setting | shots | time s (rounds) | over old | lit RMS less noise | worst object |")
print("| --- | --- | --- | --- | --- | --- |")
for k, f in enumerate(flags):
    n = f"s{k}"
    shots, t = times(n)
    text = open(f"{work}/{n}.diff").read()
    m = re.search(r"taken out in quadrature: RMS relative difference over lit patches "
                  r"([0-9.]+) %", text)
    lit = m.group(1) + " %" if m else "-"
    m = re.search(r"channels summed; worst ([0-9.]+) %", text)
    worst = m.group(1) + " %" if m else "-"
    med = statistics.median(t)
    rounds = " / ".join(f"{x:.2f}" for x in t)
    label = f"`{f.strip()}`" if f.strip() else "default"
    print(f"| {label} | {shots} | {med:.2f} ({rounds}) | {med / t_old:.2f}x | {lit} | {worst} |")
EOF
