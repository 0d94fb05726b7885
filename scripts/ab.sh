#!/usr/bin/env bash
# Old against new: builds two revisions and times them alternately on this machine, so that
# both see the same load (timings on a shared machine move by 10-20 % and more; only the
# ratios of one run of this script compare).
#
#   bash scripts/ab.sh [OLD_REV] [NEW_REV]
#
# OLD_REV defaults to HEAD~1; NEW_REV to the working tree as it is (built in place into
# target/). A revision is checked out into a git worktree under target/ab/ (old/, new/) and built
# with its own target directory (target/ab/old-target, new-target), kept between runs so that the
# next build is incremental; a fresh one starts from a copy of target/release.
#
# Each of RUNS rounds (default 3) runs both binaries, old first in odd rounds and new first in
# even ones, and measures
#   (a) the solve time to unshot UNTIL (default 0.01) of emitted on scenes/room (and
#       scenes/hall with HALL=1): `solve --until UNTIL`, the report's `timing_s.total` (the solve
#       loop: scene loading and set-up not in it) and its shot count;
#   (b) per-shot raster and whole-shot time at R 256: `solve --hemicube 256 --hemicube-min 256
#       --shots SHOTS` (default 16), the report's `per_shot_s.raster` and `per_shot_s.total`;
#   (c) the floor ratio: (b)'s raster over the same with `--floor-shader` (a trivial ID-only
#       fragment shader: the pass's cost without the analytic form factor).
# OLD_ARGS (default empty) is added to the old binary's (a) solves: e.g. `--overshoot` for a
# build whose best acceleration was not its default.
# OLD_PATCH (default none) is a patch file applied to the old checkout before it is built: e.g.
# scripts/ab/ffc47f1-stop-per-leaf.patch gives ffc47f1 today's stop (unshot power counted per
# leaf), so that (a) stops both builds by the same count.
# Prints every round, then the medians and new/old. Fails with one line if a revision does not
# resolve or a build or a run fails (the build's log is kept under target/ab/).
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
runs=${RUNS:-3}
until_f=${UNTIL:-0.01}
shots=${SHOTS:-16}
hall=${HALL:-0}
read -r -a old_args <<<"${OLD_ARGS:-}"
old_patch=${OLD_PATCH:-}
[[ -n $old_patch ]] && old_patch=$(realpath "$old_patch")
ab=$root/target/ab
mkdir -p "$ab"

die() {
    echo "ab.sh: $*" >&2
    exit 1
}

old_rev=${1:-HEAD~1}
new_rev=${2:-}
old_sha=$(git rev-parse --verify --quiet "$old_rev^{commit}") || die "no such revision: $old_rev"
if [[ -n $new_rev ]]; then
    new_sha=$(git rev-parse --verify --quiet "$new_rev^{commit}") || die "no such revision: $new_rev"
fi

# build ROLE SHA: checks SHA out into target/ab/ROLE and builds it; prints the binary's path.
build() {
    local role=$1 sha=$2 src=$ab/$1 tgt=$ab/$1-target log=$ab/$1-build.log
    if [[ ! -e $src/.git ]]; then
        rm -rf "$src"
        # --force: the path may still be registered from a worktree deleted by hand.
        git worktree add --force --detach --quiet "$src" "$sha" >"$log" 2>&1 ||
            die "cannot check out $sha into $src (see $log)"
    else
        git -C "$src" checkout --detach --quiet --force "$sha" >"$log" 2>&1 ||
            die "cannot check out $sha in $src (see $log)"
    fi
    if [[ $role == old && -n $old_patch ]]; then
        git -C "$src" apply "$old_patch" >>"$log" 2>&1 || die "cannot apply $old_patch to $sha (see $log)"
    fi
    if [[ ! -d $tgt/release && -d $root/target/release ]]; then
        mkdir -p "$tgt"
        cp -a "$root/target/release" "$tgt/release"
    fi
    echo "building $role ($(git rev-parse --short "$sha")) in $src ..." >&2
    (cd "$src" && CARGO_TARGET_DIR=$tgt cargo build --release --quiet) >>"$log" 2>&1 ||
        die "building $role ($(git rev-parse --short "$sha")) failed; see $log"
    echo "$tgt/release/miprad"
}

old_bin=$(build old "$old_sha")
old_label=$(git rev-parse --short "$old_sha")
[[ -n $old_patch ]] && old_label+=" + $(basename "$old_patch")"
if [[ -n $new_rev ]]; then
    new_bin=$(build new "$new_sha")
    new_label=$(git rev-parse --short "$new_sha")
else
    log=$ab/new-build.log
    echo "building new (working tree) ..." >&2
    cargo build --release --quiet >"$log" 2>&1 || die "building the working tree failed; see $log"
    new_bin=$root/target/release/miprad
    new_label="working tree"
    [[ -z $(git status --porcelain --untracked-files=no) ]] && new_label="$(git rev-parse --short HEAD) (working tree)"
fi

out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
scenes=(room)
[[ $hall == 1 ]] && scenes+=(hall)

# measure SIDE ROUND: every solve of one round with SIDE's binary.
measure() {
    local side=$1 round=$2 bin
    [[ $side == old ]] && bin=$old_bin || bin=$new_bin
    local s extra=()
    [[ $side == old ]] && extra=("${old_args[@]}")
    for s in "${scenes[@]}"; do
        "$bin" solve "scenes/$s/$s.obj" --until "$until_f" "${extra[@]}" --report "$out/$side-$round-until-$s.json" \
            >"$out/log" 2>&1 || die "$side: solve --until on $s failed: $(grep -m1 '^error' "$out/log" || tail -1 "$out/log")"
    done
    for mode in analytic floor; do
        local flag=()
        [[ $mode == floor ]] && flag=(--floor-shader)
        "$bin" solve scenes/room/room.obj --hemicube 256 --hemicube-min 256 --shots "$shots" \
            "${flag[@]}" --report "$out/$side-$round-$mode.json" >"$out/log" 2>&1 ||
            die "$side: solve at R 256 ($mode) failed: $(grep -m1 '^error' "$out/log" || tail -1 "$out/log")"
    done
}

for round in $(seq "$runs"); do
    if ((round % 2)); then order=(old new); else order=(new old); fi
    for side in "${order[@]}"; do
        echo "round $round/$runs: $side" >&2
        measure "$side" "$round"
    done
done

python3 - "$out" "$runs" "$old_label" "$new_label" "$until_f" "$shots" "${scenes[@]}" <<'EOF'
import json, statistics, sys
out, runs, old, new, until, shots, scenes = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4], sys.argv[5], sys.argv[6], sys.argv[7:]
def report(side, r, what):
    with open(f"{out}/{side}-{r}-{what}.json") as f:
        return json.load(f)
rows = []  # (label, unit, per-round values old, new)
for s in scenes:
    t = {side: [report(side, r, f"until-{s}")["timing_s"]["total"] for r in range(1, runs + 1)] for side in ("old", "new")}
    n = {side: [report(side, r, f"until-{s}")["shots"] for r in range(1, runs + 1)] for side in ("old", "new")}
    rows.append((f"(a) {s}: solve to unshot {until}, s", t["old"], t["new"]))
    rows.append((f"(a) {s}: shots to unshot {until}", n["old"], n["new"]))
per = lambda side, mode, key: [report(side, r, mode)["per_shot_s"][key] * 1e3 for r in range(1, runs + 1)]
rows.append((f"(b) room R 256: raster per shot, ms", per("old", "analytic", "raster"), per("new", "analytic", "raster")))
rows.append((f"(b) room R 256: whole shot, ms", per("old", "analytic", "total"), per("new", "analytic", "total")))
rows.append((f"(c) room R 256: raster, floor shader, ms", per("old", "floor", "raster"), per("new", "floor", "raster")))
ratio = lambda side: [a / b for a, b in zip(per(side, "analytic", "raster"), per(side, "floor", "raster"))]
rows.append((f"(c) room R 256: analytic / floor raster", ratio("old"), ratio("new")))
import os
old_args = os.environ.get("OLD_ARGS", "")
old_note = f" (its solves to unshot with {old_args})" if old_args else ""
print(f"old = {old}{old_note}, new = {new}; {runs} rounds alternating, {shots} shots at R 256; medians (each round)")
print(f"{'':<42}{'old':>10}{'new':>10}{'new/old':>9}   rounds old | new")
for label, o, n in rows:
    mo, mn = statistics.median(o), statistics.median(n)
    fmt = (lambda v: f"{v:.0f}") if all(float(v).is_integer() for v in o + n) else (lambda v: f"{v:.3g}")
    print(f"{label:<42}{fmt(mo):>10}{fmt(mn):>10}{mn / mo if mo else float('nan'):>9.3f}   "
          f"{' '.join(fmt(v) for v in o)} | {' '.join(fmt(v) for v in n)}")
EOF
