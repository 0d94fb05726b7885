#!/usr/bin/env bash
# Solve once, render many: VIEWS (default 16) views of the Cornell box from one saved solution
# (one `solve --save`, then one `render --solution --camera-path`) against VIEWS separate
# `render --camera` runs, each of which solves again. Prints the times, their ratio, and
# whether each view from the solution is byte-identical to its separate run (it should be:
# the same default solve is deterministic on one device). Uses target/release/miprad (run
# `cargo build --release` first) or $MIPRAD; extra arguments go to every solve and render.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
bin="${MIPRAD:-$root/target/release/miprad}"
scene="$root/scenes/cornell/cornell.obj"
views="${VIEWS:-16}"
out="$(mktemp -d)"
trap 'rm -rf "$out"' EXIT

run() {
    "$@" >/dev/null 2>"$out/stderr" || { cat "$out/stderr" >&2; exit 1; }
}
now() { date +%s.%N; }

# Cameras on an arc in front of the open box (-30 to +30 degrees about its centre), looking at
# the centre: the published camera's distance and field of view.
awk -v n="$views" 'BEGIN {
    for (i = 0; i < n; i++) {
        a = (n > 1 ? -30 + 60 * i / (n - 1) : 0) * atan2(0, -1) / 180
        printf "%.6f,0.273,%.6f, 0.278,0.273,0.28, 0,1,0, 39.3\n", 0.278 + 1.08 * sin(a), 0.28 - 1.08 * cos(a)
    }
}' >"$out/path.txt"

t0=$(now)
run "$bin" solve "$scene" --save "$out/cornell.mrad" "$@"
t1=$(now)
run "$bin" render "$scene" --solution "$out/cornell.mrad" --camera-path "$out/path.txt" -o "$out/many.png" "$@"
t2=$(now)
i=0
while IFS= read -r camera; do
    i=$((i + 1))
    run "$bin" render "$scene" --camera "$camera" -o "$out/single-$i.png" "$@"
done <"$out/path.txt"
t3=$(now)

same=0
for j in $(seq 1 "$views"); do
    if cmp -s "$out/many-$(printf %04d "$j").png" "$out/single-$j.png"; then
        same=$((same + 1))
    fi
done
awk -v a="$t0" -v b="$t1" -v c="$t2" -v d="$t3" -v n="$views" -v same="$same" 'BEGIN {
    solve = b - a; many = c - b; separate = d - c
    printf "solve once (--save):            %7.2f s\n", solve
    printf "%2d views from the solution:     %7.2f s\n", n, many
    printf "%2d separate render runs:        %7.2f s\n", n, separate
    printf "ratio separate / (solve + views): %.1f\n", separate / (solve + many)
    printf "ratio separate / views alone:     %.1f\n", separate / many
    printf "views identical to their separate run: %d of %d\n", same, n
}'
