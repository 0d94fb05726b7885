#!/usr/bin/env bash
# Side by side with a peer on the same llvmpipe: ands/lightmapper (an OpenGL hemicube lightmap
# baker, https://github.com/ands/lightmapper) bakes its example's gazebo (731 triangles) at
# hemisphere sizes 64, 128 and 256, and `miprad solve` shoots 200 shots at R = 64, 128 and 256
# on the same model with a ground quad and a light added. Prints the peer's hemispheres per
# second and our shots per second, and their ratio.
#
#   LIGHTMAPPER_DIR=path/to/a/lightmapper/checkout bash scripts/peer_bench.sh
#
# OURS_ARGS (default empty) is added to our solves, e.g. `--batch 16`: several
# shots to a submission, as the peer draws many hemispheres to a framebuffer.
# Needs (not installed by setup.sh, which only installs what the tests need): libglfw3-dev,
# libgl1-mesa-dev, libgl1-mesa-dri, gcc, python3, Xvfb. The example is interactive; the script
# compiles a copy (bench.c) that bakes once per size with a hidden window, counts lmBegin's
# hemisphere sides (five a hemisphere) and times the bake loop between two glFinish calls.
set -euo pipefail
cd "$(dirname "$0")/.."
read -r -a ours_args <<<"${OURS_ARGS:-}"
: "${LIGHTMAPPER_DIR:?set LIGHTMAPPER_DIR to a checkout of ands/lightmapper}"
cargo build --release --quiet
M=$PWD/target/release/miprad
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cp -r "$LIGHTMAPPER_DIR/lightmapper.h" "$LIGHTMAPPER_DIR/example" "$work/"
cd "$work/example"
python3 - <<'EOF'
s = open('example.c').read()
def sub(old, new):
    global s
    assert old in s, old
    s = s.replace(old, new)
sub('#include "glad/glad.h"\n#include "GLFW/glfw3.h"',
    '#define GL_GLEXT_PROTOTYPES\n#define GLFW_INCLUDE_GLCOREARB\n#include <GLFW/glfw3.h>')
sub('static int bake(scene_t *scene)\n{', 'static int bake(scene_t *scene, int size)\n{')
sub('\t\t64,               // hemisphere resolution', '\t\tsize,             // hemisphere resolution')
sub('\twhile (lmBegin(ctx, vp, view, projection))',
    '\tlong sides = 0;\n\tglFinish();\n\tdouble t0 = glfwGetTime();\n\twhile (lmBegin(ctx, vp, view, projection))')
sub('\t\tlmEnd(ctx);\n\t}\n',
    '\t\tlmEnd(ctx);\n\t\tsides++;\n\t}\n\tglFinish();\n\tdouble t1 = glfwGetTime();\n'
    '\tprintf("\\npeer %d %ld %.3f\\n", size, sides / 5, t1 - t0);\n\tfflush(stdout);\n')
sub('\tif (lmImageSaveTGAf("result.tga", data, w, h, 4, 1.0f))\n\t\tprintf("Saved result.tga\\n");\n', '')
sub('\tgladLoadGLLoader((GLADloadproc)glfwGetProcAddress);\n', '')
sub('\tglfwWindowHint(GLFW_SAMPLES, 4);\n', '\tglfwWindowHint(GLFW_VISIBLE, GLFW_FALSE);\n')
sub('\twhile (!glfwWindowShouldClose(window))\n\t{\n\t\tmainLoop(window, &scene);\n\t}',
    '\tfor (int i = 1; i < argc; i++)\n\t\tbake(&scene, atoi(argv[i]));')
s = s.replace('bake(scene);', 'bake(scene, 64);')
open('bench.c', 'w').write(s)
# Our scene: the same triangles (white), a 4 x 4 ground at the model's foot, a 1 x 1 light 2 above.
lines = open('gazebo.obj').read().splitlines()
vs = [l for l in lines if l.startswith('v ')]
fs = ['f ' + ' '.join(p.split('/')[0] for p in l.split()[1:]) for l in lines if l.startswith('f ')]
n, y = len(vs), min(float(l.split()[2]) for l in vs)
out = ['mtllib ours.mtl', 'o gazebo', 'usemtl white'] + vs + fs
out += ['o ground', 'usemtl grey'] + [f'v {x} {y} {z}' for x, z in [(-2, -2), (2, -2), (2, 2), (-2, 2)]]
out += [f'f {n + 1} {n + 4} {n + 3} {n + 2}', 'o light', 'usemtl lamp']
out += [f'v {x} 2 {z}' for x, z in [(-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)]]
out += [f'f {n + 5} {n + 6} {n + 7} {n + 8}']
open('ours.obj', 'w').write('\n'.join(out) + '\n')
open('ours.mtl', 'w').write('newmtl white\nKd 0.7 0.7 0.7\nnewmtl grey\nKd 0.5 0.5 0.5\n'
                            'newmtl lamp\nKd 0 0 0\nKe 10 10 10\n')
EOF
gcc -O2 -std=gnu99 -o lmbench bench.c -lglfw -lGL -lm
peer=$(xvfb-run -a -s "-screen 0 1280x1024x24" ./lmbench 64 128 256 2>/dev/null | tr '\r' '\n' | grep '^peer ')
printf '%-6s %14s %14s %8s\n' R "peer hemi/s" "ours shots/s" ratio
for r in 64 128 256; do
    read -r _ _ hemis secs < <(grep "^peer $r " <<<"$peer")
    t=$("$M" solve ours.obj --hemicube "$r" --hemicube-min "$r" --shots 200 "${ours_args[@]}" 2>/dev/null |
        sed -n 's/.* in \([0-9.]*\) s$/\1/p' | head -1)
    awk -v r="$r" -v h="$hemis" -v s="$secs" -v t="$t" \
        'BEGIN { p = h / s; o = 200 / t; printf "%-6s %14.0f %14.0f %8.2f\n", r, p, o, o / p }'
done
