# Sourced by the scripts that compare solves with the path-traced reference patch by patch
# (edge_ring.sh, edge_rows.sh, block_bands.sh): builds the release binary, makes a scratch
# folder $out (removed on exit), and defines `patch_errors SCENE CACHE LABEL [FLAGS...]`, which
# renders SCENE with `--difference` against the reference cached in CACHE, leaves the per-patch
# errors in $out/p.csv and the report in $out/r.json, and prints the lit RMS with the
# reference's noise taken out (percent). A failed render stops the script with one `error:`
# line naming LABEL. With MIPRAD set to a binary (another revision's build, to compare), that
# binary runs instead and nothing is built.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/../.."
if [[ -n "${MIPRAD:-}" ]]; then
    M=$MIPRAD
else
    cargo build --release --quiet
    M=$PWD/target/release/miprad
fi
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT

patch_errors() {
    local scene=$1 cache=$2 label=$3
    shift 3
    "$M" render "$scene" -o "$out/image.png" --difference "$out/d.png" --cache "$cache" \
        --patch-errors "$out/p.csv" --report "$out/r.json" "$@" >"$out/log" 2>&1 ||
        { echo "error: render $label failed: $(tail -1 "$out/log")" >&2; exit 1; }
    sed -n 's/.*taken out in quadrature: RMS relative difference over lit patches \([0-9.]*\) %.*/\1/p' "$out/log"
}
