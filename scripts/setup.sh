#!/usr/bin/env bash
# Installs what miprad needs on Debian 12, as root: Vulkan on the CPU (lavapipe), the loader,
# the validation layer, and Debian's shaderc/glslang/SPIRV-Tools archives that build.rs's shader
# compiler links against; node, npm and the Khronos glTF validator for the export's test.
# Idempotent: does nothing when everything is present.
set -euo pipefail
# The viewer test runs the window under Xvfb and captures it with xwd (x11-apps); winit
# loads the X client libraries at run time; procps gives the test its `kill` (SIGTERM to Xvfb).
packages=(mesa-vulkan-drivers libvulkan1 vulkan-validationlayers libshaderc-dev glslang-dev spirv-tools libstdc++-12-dev pkg-config
    procps xvfb x11-apps xdotool libx11-6 libx11-xcb1 libxcursor1 libxrandr2 libxi6 libxkbcommon-x11-0)
# `miprad export`'s validator test runs the Khronos glTF validator (npm gltf-validator) with
# node: Debian's nodejs and npm where no node is installed.
if ! command -v node >/dev/null 2>&1; then
    packages+=(nodejs)
fi
if ! command -v npm >/dev/null 2>&1; then
    packages+=(npm)
fi
missing=()
for p in "${packages[@]}"; do
    if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed'; then
        missing+=("$p")
    fi
done
if [ ${#missing[@]} -gt 0 ]; then
    echo "setup: installing ${missing[*]}" >&2
    if [ "$(id -u)" -ne 0 ]; then
        echo "setup: missing packages ${missing[*]}; run this script as root (or install them with apt-get)" >&2
        exit 1
    fi
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

# The glTF validator, pinned, into target/gltf-validator (where tests/solution.rs looks).
validator_version=2.0.0-dev.3.10
validator_dir="$(cd "$(dirname "$0")/.." && pwd)/target/gltf-validator"
installed=$(node -p "try { require('$validator_dir/node_modules/gltf-validator/package.json').version } catch (e) { '' }" 2>/dev/null || true)
if [ "$installed" != "$validator_version" ]; then
    echo "setup: installing gltf-validator@$validator_version into $validator_dir" >&2
    mkdir -p "$validator_dir"
    npm install --silent --no-audit --no-fund --prefix "$validator_dir" "gltf-validator@$validator_version" >/dev/null
fi
