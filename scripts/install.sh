#!/usr/bin/env bash
# Installs lift3d_rl and everything it needs on a fresh Debian/Ubuntu machine (CPU is fine).
#   - apt: EGL and OSMesa software GL for MuJoCo's offscreen rendering
#   - pip: torch/torchvision first (pinned so the resolver never pulls another build),
#          then the package with its dev extra.
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${PYTHON:-python3}"

if command -v apt-get >/dev/null 2>&1; then
    SUDO=""
    if [ "$(id -u)" != "0" ] && command -v sudo >/dev/null 2>&1; then SUDO="sudo"; fi
    need=""
    for pkg in libegl1 libgl1 libgl1-mesa-dri libosmesa6; do
        dpkg -s "$pkg" >/dev/null 2>&1 || need="$need $pkg"
    done
    if [ -n "$need" ]; then
        export DEBIAN_FRONTEND=noninteractive
        $SUDO apt-get update -q
        $SUDO apt-get install -y -q --no-install-recommends $need
    fi
fi

# torch and torchvision must be a matching pair (timm needs torchvision).
case "$(uname -m)" in
    x86_64) TORCH="torch==2.14.1 torchvision==0.29.1" ;;
    aarch64) TORCH="torch==2.9.1 torchvision==0.24.1" ;;
    *) TORCH="torch torchvision" ;;
esac
$PY -m pip install -q $TORCH
$PY -m pip install -q -e ".[dev]" $TORCH
$PY -c "import lift3d_rl, torchrl, tensordict, metaworld, mujoco, timm, peft; print('lift3d_rl', lift3d_rl.__version__, 'torchrl', torchrl.__version__, 'mujoco', mujoco.__version__)"
