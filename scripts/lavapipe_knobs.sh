#!/usr/bin/env bash
# Two lavapipe (llvmpipe) knobs, measured on this machine:
#   (a) LP_NUM_THREADS=1 against 2 (the rasteriser's threads; the default is one per core):
#       per-shot raster and whole-shot time on scenes/room at R 256 and at R 64, `solve
#       --hemicube R --hemicube-min R --shots SHOTS` (default 16), the report's `per_shot_s`;
#   (b) GALLIVM_PERF=no_quad_lod against the default: llvmpipe takes one texture LOD per 2x2
#       quad by default (the top-left pixel's derivatives), which is the mip selection that links
#       receivers at levels. On the room (default settings, `--shots LOD_SHOTS`, default 64):
#       the report's `links_by_level` (links per quadtree level, with their mean level), the
#       per-shot raster, and how far the per-object radiosity of the two solutions lies apart;
#       on the Cornell box (BENCH=1, the default): `miprad bench --quick` with both, one cached
#       reference, and the final lit RMS error of every configuration against it. (b) runs
#       with Mesa's shader cache off (MESA_SHADER_CACHE_DISABLE=true), so that neither setting
#       can pick up code compiled under the other.
# Rounds alternate the order of the two settings; prints every round, the medians and the
# ratios. The machine may be shared: compare the ratios of one run of this script, not
# numbers across runs.
#
#   bash scripts/lavapipe_knobs.sh       (RUNS=3 SHOTS=16 LOD_SHOTS=64 BENCH=1; MIPRAD=binary)
set -euo pipefail
cd "$(dirname "$0")/.."
runs=${RUNS:-3}
shots=${SHOTS:-16}
lod_shots=${LOD_SHOTS:-64}
bench=${BENCH:-1}
bin=${MIPRAD:-target/release/miprad}
if [[ -z ${MIPRAD:-} ]]; then
    cargo build --release --quiet || { echo "lavapipe_knobs.sh: the build failed" >&2; exit 1; }
fi
# (b) compiles every shader afresh, so that no cached code of the other setting is used.
nocache=MESA_SHADER_CACHE_DISABLE=true
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT

run() { # NAME "VAR=VALUE ..." solve-args...: a solve with those variables set, its report in $out/NAME.json
    local name=$1 var=$2
    shift 2
    # shellcheck disable=SC2086 # the variables are words
    env $var "$bin" solve "$@" --report "$out/$name.json" >"$out/log" 2>&1 || {
        echo "lavapipe_knobs.sh: $var solve $* failed: $(grep -m1 '^error' "$out/log" || tail -1 "$out/log")" >&2
        exit 1
    }
}

for round in $(seq "$runs"); do
    if ((round % 2)); then order=(1 2); else order=(2 1); fi
    for t in "${order[@]}"; do
        for r in 256 64; do
            echo "round $round/$runs: LP_NUM_THREADS=$t R $r" >&2
            run "threads-$t-$r-$round" "LP_NUM_THREADS=$t" scenes/room/room.obj \
                --hemicube "$r" --hemicube-min "$r" --shots "$shots"
        done
    done
    if ((round % 2)); then order=(default no_quad_lod); else order=(no_quad_lod default); fi
    for m in "${order[@]}"; do
        echo "round $round/$runs: GALLIVM_PERF=$m" >&2
        v=GALLIVM_PERF=; [[ $m == no_quad_lod ]] && v=GALLIVM_PERF=no_quad_lod
        run "lod-$m-$round" "$v $nocache" scenes/room/room.obj --shots "$lod_shots"
    done
done

if [[ $bench == 1 ]]; then
    for m in default no_quad_lod; do
        echo "bench --quick, GALLIVM_PERF=$m" >&2
        v=GALLIVM_PERF=; [[ $m == no_quad_lod ]] && v=GALLIVM_PERF=no_quad_lod
        # shellcheck disable=SC2086
        env $v $nocache "$bin" bench scenes/cornell/cornell.obj --quick --out "$out/bench-$m" \
            --cache "$out/cache" >"$out/log" 2>&1 || {
            echo "lavapipe_knobs.sh: bench with $v failed: $(grep -m1 '^error' "$out/log" || tail -1 "$out/log")" >&2
            exit 1
        }
    done
fi

python3 - "$out" "$runs" "$shots" "$lod_shots" "$bench" <<'EOF'
import csv, json, statistics, sys
out, runs, shots, lod_shots, bench = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4], sys.argv[5] == "1"
rounds = range(1, runs + 1)
def rep(name):
    with open(f"{out}/{name}.json") as f:
        return json.load(f)
def show(label, a, b, unit=""):
    ma, mb = statistics.median(a), statistics.median(b)
    print(f"  {label:<34}{ma:>9.3f}{mb:>9.3f}{mb / ma:>8.3f}   rounds {' '.join(f'{v:.2f}' for v in a)} | {' '.join(f'{v:.2f}' for v in b)}")

print(f"(a) LP_NUM_THREADS, room, {shots} shots at R fixed; medians of {runs} rounds, ms per shot")
print(f"  {'':<34}{'1':>9}{'2':>9}{'2/1':>8}")
for r in (256, 64):
    for key, what in (("raster", "raster"), ("total", "whole shot")):
        show(f"R {r}: {what}", [rep(f"threads-1-{r}-{k}")["per_shot_s"][key] * 1e3 for k in rounds],
             [rep(f"threads-2-{r}-{k}")["per_shot_s"][key] * 1e3 for k in rounds])

print(f"\n(b) GALLIVM_PERF, room, default settings, {lod_shots} shots; medians of {runs} rounds")
print(f"  {'':<34}{'default':>9}{'no_quad':>9}{'ratio':>8}")
for key, what in (("raster", "raster, ms per shot"), ("total", "whole shot, ms")):
    show(what, [rep(f"lod-default-{k}")["per_shot_s"][key] * 1e3 for k in rounds],
         [rep(f"lod-no_quad_lod-{k}")["per_shot_s"][key] * 1e3 for k in rounds])
levels = {}
for m in ("default", "no_quad_lod"):
    hs = [tuple(rep(f"lod-{m}-{k}")["links_by_level"]) for k in rounds]
    same = all(h == hs[0] for h in hs)
    h = hs[0]
    n = sum(h)
    top = max(i for i, c in enumerate(h) if c) if n else 0
    mean = sum(i * c for i, c in enumerate(h)) / max(n, 1)
    levels[m] = h
    print(f"  links by level, {m:<12} {n:>7} links, mean level {mean:.3f}{'' if same else ' (rounds differ)'}: "
          + " ".join(f"{i}:{h[i]}" for i in range(top + 1)))
a, b = levels["default"], levels["no_quad_lod"]
moved = sum(abs(x - y) for x, y in zip(a, b)) / 2
print(f"  links changing level: at least {moved:.0f} of {sum(a)} ({100 * moved / max(sum(a), 1):.2f} %)")
d, q = rep("lod-default-1"), rep("lod-no_quad_lod-1")
diffs, area = 0.0, 0.0
worst = (0.0, "")
for x, y in zip(d["objects"], q["objects"]):
    bx, by = sum(x["mean_radiosity"]), sum(y["mean_radiosity"])
    rel = abs(by - bx) / bx if bx > 0 else 0.0
    diffs += x["area"] * rel
    area += x["area"]
    worst = max(worst, (rel, x["name"]))
print(f"  per-object mean radiosity, no_quad_lod against default: area-weighted {100 * diffs / area:.3f} %, "
      f"worst {100 * worst[0]:.3f} % ({worst[1]})")

if bench:
    def finals(m):
        last = {}
        with open(f"{out}/bench-{m}/results.csv") as f:
            for row in csv.DictReader(f):
                key = (row["variant"], row["hemicube_res"], row["lod_bias"], row["acos"])
                if key not in last or int(row["shots"]) >= int(last[key]["shots"]):
                    last[key] = row
        return last
    fd, fq = finals("default"), finals("no_quad_lod")
    print("\n(b) Cornell box, bench --quick (one reference): final lit RMS error, default -> no_quad_lod")
    ratios = []
    for key in sorted(fd):
        e0, e1 = float(fd[key]["lit_rms_rel_error"]), float(fq[key]["lit_rms_rel_error"])
        ratios.append(e1 / e0)
        print(f"  {' '.join(key):<28} {100 * e0:6.2f} % -> {100 * e1:6.2f} %  ({e1 / e0:.3f}x, shots {fd[key]['shots']} / {fq[key]['shots']})")
    print(f"  median ratio {statistics.median(ratios):.3f}, range {min(ratios):.3f}-{max(ratios):.3f}")
EOF
