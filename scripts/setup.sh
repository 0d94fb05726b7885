#!/usr/bin/env bash
# Installs what miprad needs on Debian 12, as root: Vulkan on the CPU (lavapipe), the loader,
# the validation layer, and Debian's shaderc/glslang/SPIRV-Tools archives that build.rs's shader
# compiler links against. Idempotent: does nothing when everything is present.
set -euo pipefail
# The viewer test runs the window under Xvfb and captures it with xwd (x11-apps); winit
# loads the X client libraries at run time; procps gives the test its `kill` (SIGTERM to Xvfb).
packages=(mesa-vulkan-drivers libvulkan1 vulkan-validationlayers libshaderc-dev glslang-dev spirv-tools libstdc++-12-dev pkg-config
    procps xvfb x11-apps xdotool libx11-6 libx11-xcb1 libxcursor1 libxrandr2 libxi6 libxkbcommon-x11-0)
missing=()
for p in "${packages[@]}"; do
    if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed'; then
        missing+=("$p")
    fi
done
if [ ${#missing[@]} -eq 0 ]; then
    exit 0
fi
echo "setup: installing ${missing[*]}" >&2
if [ "$(id -u)" -ne 0 ]; then
    echo "setup: missing packages ${missing[*]}; run this script as root (or install them with apt-get)" >&2
    exit 1
fi
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
