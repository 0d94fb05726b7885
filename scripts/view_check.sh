#!/usr/bin/env bash
# The viewer check by hand: starts Xvfb on a free display, runs `miprad view` on the Cornell box
# until 8 shots are on screen, lets it write its screenshot and exit, renders the same state with
# `miprad render`, and compares the two PNGs. Then (with xwd installed) it runs the viewer again,
# captures the real X window with xwd once the solve has stopped, and compares that too.
# Everything runs with the validation layer on; any message fails the run.
#
#   scripts/view_check.sh [OUT_DIR]      (default target/view-check; needs xvfb, optional x11-apps)
#
# Expected: both comparisons identical (the viewer presents the bytes `render` writes: same solve,
# same renderer, same tone map; the swapchain copy does not convert). Up to 1 level is accepted for
# the view/render pair, which python3 measures if the files differ.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-target/view-check}
mkdir -p "$out"
command -v Xvfb >/dev/null || { echo "view_check: Xvfb is not installed (apt-get install xvfb)" >&2; exit 1; }
cargo build --release --quiet
bin=target/release/miprad
scene=scenes/cornell/cornell.obj
size=(--width 256 --height 256)

xvfb_pid=""
view_pid=""
cleanup() {
    [ -n "$view_pid" ] && kill "$view_pid" 2>/dev/null || true
    [ -n "$xvfb_pid" ] && kill "$xvfb_pid" 2>/dev/null || true
}
trap cleanup EXIT
for n in $(seq 90 140); do
    [ -e "/tmp/.X11-unix/X$n" ] || [ -e "/tmp/.X$n-lock" ] && continue
    Xvfb ":$n" -screen 0 800x600x24 -nolisten tcp >/dev/null 2>&1 &
    xvfb_pid=$!
    for _ in $(seq 100); do [ -e "/tmp/.X11-unix/X$n" ] && break; sleep 0.05; done
    if [ -e "/tmp/.X11-unix/X$n" ]; then export DISPLAY=":$n"; break; fi
    kill "$xvfb_pid" 2>/dev/null || true
    xvfb_pid=""
done
[ -n "$xvfb_pid" ] || { echo "view_check: could not start Xvfb" >&2; exit 1; }
echo "view_check: Xvfb on DISPLAY=$DISPLAY"

# Largest per-channel difference of two 8-bit RGB PNGs or an XWD dump and a PNG.
maxdiff() {
    python3 - "$1" "$2" <<'EOF'
import struct, sys, zlib
def png(p):
    d = open(p, 'rb').read(); i = 8; idat = b''
    while i < len(d):
        n, t = struct.unpack('>I4s', d[i:i + 8]); c = d[i + 8:i + 8 + n]; i += 12 + n
        if t == b'IHDR': w, h = struct.unpack('>II', c[:8])
        if t == b'IDAT': idat += c
    raw = zlib.decompress(idat); rows = []; prev = bytearray(w * 3)
    for y in range(h):
        f = raw[y * (w * 3 + 1)]; line = bytearray(raw[y * (w * 3 + 1) + 1:(y + 1) * (w * 3 + 1)])
        for x in range(w * 3):
            a = line[x - 3] if x >= 3 else 0; b = prev[x]; c = prev[x - 3] if x >= 3 else 0
            if f == 1: line[x] = (line[x] + a) & 255
            elif f == 2: line[x] = (line[x] + b) & 255
            elif f == 3: line[x] = (line[x] + (a + b) // 2) & 255
            elif f == 4:
                p = a + b - c; pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                line[x] = (line[x] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
        rows.append(bytes(line)); prev = line
    return w, h, b''.join(rows)
def xwd(p):
    d = open(p, 'rb').read(); h = struct.unpack('>25I', d[:100])
    w, hh, order, bpl = h[4], h[5], h[7], h[12]; off = h[0] + 12 * h[19]; px = bytearray()
    for y in range(hh):
        for x in range(w):
            v = struct.unpack('<I' if order == 0 else '>I', d[off + y * bpl + 4 * x:off + y * bpl + 4 * x + 4])[0]
            px += bytes([(v >> 16) & 255, (v >> 8) & 255, v & 255])
    return w, hh, bytes(px)
a = xwd(sys.argv[1]) if sys.argv[1].endswith('.xwd') else png(sys.argv[1]); b = png(sys.argv[2])
if a[:2] != b[:2]: print(f'sizes differ: {a[:2]} vs {b[:2]}'); sys.exit(1)
print(max(abs(x - y) for x, y in zip(a[2], b[2])))
EOF
}

echo "view_check: view until 8 shots are on screen"
"$bin" view "$scene" --shots 8 --exit-after-shots 8 --validate --screenshot "$out/view.png" "${size[@]}"
echo "view_check: render of the same state"
"$bin" render "$scene" --shots 8 --validate --supersample 1 -o "$out/render.png" "${size[@]}" >/dev/null
if cmp -s "$out/view.png" "$out/render.png"; then
    echo "view_check: view.png and render.png are identical"
elif command -v python3 >/dev/null; then
    d=$(maxdiff "$out/view.png" "$out/render.png")
    echo "view_check: view.png and render.png differ by up to $d levels"
    [ "$d" -le 1 ] || { echo "view_check: FAILED (more than 1 level)" >&2; exit 1; }
else
    echo "view_check: FAILED: view.png and render.png differ (install python3 to measure by how much)" >&2
    exit 1
fi

if command -v xwd >/dev/null; then
    echo "view_check: the live window, captured with xwd after the solve stops"
    rm -f "$out/live.png"
    "$bin" view "$scene" --shots 8 --validate --screenshot "$out/live.png" "${size[@]}" >"$out/view.log" 2>&1 &
    view_pid=$!
    for _ in $(seq 600); do [ -e "$out/live.png" ] && break; sleep 0.1; done
    [ -e "$out/live.png" ] || { cat "$out/view.log" >&2; echo "view_check: FAILED: no screenshot" >&2; exit 1; }
    window=$(grep -o 'X11 window 0x[0-9a-f]*' "$out/view.log" | awk '{print $3}')
    xwd -id "$window" -silent -out "$out/window.xwd"
    kill "$view_pid"; wait "$view_pid" 2>/dev/null || true; view_pid=""
    if command -v python3 >/dev/null; then
        d=$(maxdiff "$out/window.xwd" "$out/live.png")
        echo "view_check: X window vs its screenshot: max difference $d levels"
        [ "$d" = 0 ] || { echo "view_check: FAILED" >&2; exit 1; }
    else
        echo "view_check: window.xwd written (install python3 to compare it)"
    fi
else
    echo "view_check: xwd not installed (apt-get install x11-apps): live window capture skipped"
fi
echo "view_check: passed; images in $out"
