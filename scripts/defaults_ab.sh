#!/usr/bin/env bash
# Convergence with the default settings against an older build's best flags, side by side on
# the same machine: the room and the hall to 1 % (old: --overshoot --until 0.01, its best
# choice; new: no flags at all), and a closed unit cube of reflectance 0.99 and emission 1
# (exact B = 100) to --until 1e-3 (old: only its first SHOTS_CUBE shots, timed per shot, since
# it needs about 15,000; new: to the end). Runs alternate old and new, REPS times each, and the
# medians and new/old ratios are printed. Times are the solver's own clock from the JSON report.
#
#   scripts/defaults_ab.sh OLD_MIPRAD NEW_MIPRAD [REPS]
#
# OLD_MIPRAD is a release binary of the older commit, e.g.
#   git worktree add --detach /tmp/old REV && (cd /tmp/old && cargo build --release)
#   scripts/defaults_ab.sh /tmp/old/target/release/miprad target/release/miprad
set -euo pipefail
old=${1:?usage: scripts/defaults_ab.sh OLD_MIPRAD NEW_MIPRAD [REPS]}
new=${2:?usage: scripts/defaults_ab.sh OLD_MIPRAD NEW_MIPRAD [REPS]}
reps=${3:-1}
shots_cube=${SHOTS_CUBE:-1500}
for b in "$old" "$new"; do
    [ -x "$b" ] || { echo "error: $b is not an executable miprad" >&2; exit 1; }
done
here=$(cd "$(dirname "$0")/.." && pwd)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

# The closed cube: six outward-numbered faces seen from inside.
mkdir -p "$work/cube"
cat > "$work/cube/cube.mtl" <<'EOF'
newmtl w
Kd 0.99 0.99 0.99
Ke 1 1 1
EOF
cat > "$work/cube/cube.obj" <<'EOF'
mtllib cube.mtl
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
v 0 0 1
v 1 0 1
v 1 1 1
v 0 1 1
usemtl w
o floor
f 1 2 3 4
o ceiling
f 5 8 7 6
o front
f 1 5 6 2
o back
f 4 3 7 8
o left
f 1 4 8 5
o right
f 2 6 7 3
EOF

run() { # label binary report args...
    local label=$1 bin=$2 report=$3
    shift 3
    if ! "$bin" solve "$@" --report "$report" > "$report.log" 2>&1; then
        echo "error: $label failed: $(tail -n 1 "$report.log")" >&2
        exit 1
    fi
}

for i in $(seq 1 "$reps"); do
    for side in old new; do
        bin=$old
        [ "$side" = new ] && bin=$new
        for scene in room hall; do
            if [ "$side" = old ]; then flags=(--overshoot --until 0.01); else flags=(); fi
            run "$side $scene" "$bin" "$work/$side-$scene-$i.json" \
                "$here/scenes/$scene/$scene.obj" "${flags[@]}"
        done
        if [ "$side" = old ]; then flags=(--until 1e-3 --shots "$shots_cube"); else flags=(--until 1e-3); fi
        run "$side cube" "$bin" "$work/$side-cube-$i.json" "$work/cube/cube.obj" "${flags[@]}"
    done
done

python3 - "$work" "$reps" <<'EOF'
import json, statistics, sys
work, reps = sys.argv[1], int(sys.argv[2])
def load(side, scene):
    return [json.load(open(f"{work}/{side}-{scene}-{i}.json")) for i in range(1, reps + 1)]
def med(xs):
    return statistics.median(xs)
def first_below(r, f):
    h = next((x for x in r["history"] if x["unshot_fraction"] <= f), None)
    return (h["index"] + 1, h["time_s"]) if h else (None, float("nan"))
print("| scene | old (best flags) | new (no flags) | new / old time | new at unshot 1 % | new / old, to unshot 1 % |")
print("| --- | --- | --- | --- | --- | --- |")
for scene in ["room", "hall"]:
    o, n = load("old", scene), load("new", scene)
    to, tn = med([r["timing_s"]["total"] for r in o]), med([r["timing_s"]["total"] for r in n])
    so, sn = o[0]["shots"], n[0]["shots"]
    uo, un = o[0]["unshot_fraction"], n[0]["unshot_fraction"]
    est = n[0].get("stop", {}).get("error_estimate", [float("nan")] * 3)
    n1, t1 = first_below(n[0], 0.01)
    t1 = med([first_below(r, 0.01)[1] for r in n])
    print(f"| {scene} | {so} shots, unshot {uo:.4f}, {to:.1f} s | {sn} shots, unshot {un:.4f}, "
          f"estimate {max(est):.4f}, {tn:.1f} s | {tn / to:.2f} | shot {n1}, {t1:.1f} s | {t1 / to:.2f} |")
o, n = load("old", "cube"), load("new", "cube")
per_o = med([r["timing_s"]["total"] / r["shots"] for r in o])
tn = med([r["timing_s"]["total"] for r in n])
faces = [f["mean_radiosity"][0] for f in n[0]["objects"]]
worst = max(abs(b / 100.0 - 1.0) for b in faces)
print(f"| cube rho 0.99, --until 1e-3 | {per_o * 1e3:.1f} ms a shot over its first {o[0]['shots']} "
      f"shots | {n[0]['shots']} shots, {tn:.1f} s ({tn / n[0]['shots'] * 1e3:.1f} ms a shot), "
      f"worst face off by {worst * 100:.3f} % | per shot {tn / n[0]['shots'] / per_o:.2f} | - | - |")
EOF
