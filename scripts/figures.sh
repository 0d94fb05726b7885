#!/usr/bin/env bash
# Reproduces the README's "Measured figures" and "Leaving out" tables: every solve command the
# README names, one after another (run it on an otherwise idle machine; timings move 10-20 %
# between runs on shared machines). Prints each run's timing table and left-out counts; the
# JSON reports stay in $OUT (default figures-out/).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-figures-out}
mkdir -p "$OUT"
cargo build --release --quiet
M=target/release/miprad
run() {
    local name=$1
    shift
    echo "== $name: miprad $*"
    "$M" "$@" --report "$OUT/$name.json" >/dev/null
}
run room-adaptive solve scenes/room/room.obj --shots 16
run room-256 solve scenes/room/room.obj --shots 16 --hemicube 256 --hemicube-min 256
run hall-adaptive solve scenes/hall/hall.obj --shots 32
run hall-256 solve scenes/hall/hall.obj --shots 32 --hemicube 256 --hemicube-min 256
run cornell-1pc solve scenes/cornell/cornell.obj
# What cutting elongated quads costs: the same with every polygon kept whole.
run room-256-whole solve scenes/room/room.obj --shots 16 --hemicube 256 --hemicube-min 256 --max-aspect 0
run hall-256-whole solve scenes/hall/hall.obj --shots 32 --hemicube 256 --hemicube-min 256 --max-aspect 0
for i in 1 2; do
    run "room-256-floor-$i" solve scenes/room/room.obj --shots 16 --hemicube 256 --hemicube-min 256 --floor-shader
    run "room-256-real-$i" solve scenes/room/room.obj --shots 16 --hemicube 256 --hemicube-min 256
    run "hall-256-floor-$i" solve scenes/hall/hall.obj --shots 32 --hemicube 256 --hemicube-min 256 --floor-shader
    run "hall-256-real-$i" solve scenes/hall/hall.obj --shots 32 --hemicube 256 --hemicube-min 256
done
for s in cornell room hall; do
    run "$s-leave-out" solve "scenes/$s/$s.obj" --shots 32
    run "$s-no-leave-out" solve "scenes/$s/$s.obj" --shots 32 --no-leave-out
done

# One table row per report: the README's columns.
python3 - "$OUT" <<'PY'
import json, pathlib, sys
out = pathlib.Path(sys.argv[1])
print("| run | shots | polygons (cut) | leaves | total | per shot | raster | readback | decode | update | push-pull | raster total | draws culled | vertices not drawn |")
print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
for f in sorted(out.glob("*.json"), key=lambda p: p.stat().st_mtime):
    r = json.loads(f.read_text())
    p, t, sc = r["per_shot_s"], r["timing_s"], r["scene"]
    culled = next((x for x in r["left_out"] if x["kind"] == "culled_draws"), {})
    ms = lambda s: f"{s * 1e3:.2f} ms"
    print(f"| {f.stem} | {r['shots']:,} | {sc['polygons']:,} ({sc['split_polygons']} of {sc['source_polygons']:,}) | {sc['leaves']:,} | {t['total']:.3f} s | {p['total'] * 1e3:.1f} ms | {ms(p['raster'])} | {ms(p['readback'])} | {ms(p['decode'])} | {ms(p['update'])} | {ms(p['push_pull'])} | {t['raster'] * 1e3:.1f} ms | {culled.get('count', 0):,} | {int(culled.get('saved') or 0):,} |")
PY
