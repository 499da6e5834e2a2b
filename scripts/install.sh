#!/usr/bin/env bash
# Installs lift3d_rl and everything it needs on a fresh Debian/Ubuntu machine (CPU is fine),
# into the virtual environment .venv.
#   - apt: EGL and OSMesa software GL for MuJoCo's offscreen rendering
#   - pip: torch/torchvision first (pinned so the resolver never pulls another build),
#          then the package with its dev extra, every version from the lock file
#          (requirements/lock-py<ver>-<arch>.txt, refreshed by scripts/lock.sh);
#          `pip check` must be clean.
set -euo pipefail
cd "$(dirname "$0")/.."
# Everything goes into a virtual environment of its own (default .venv in the checkout; set
# LIFT3D_VENV to put it elsewhere): the locked versions never replace packages that other
# software on the machine depends on, and `pip check` then speaks for this project alone.
VENV="${LIFT3D_VENV:-.venv}"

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

source scripts/need_disk.sh
if [ ! -x "$VENV/bin/python" ]; then
    # torch's CUDA wheels from PyPI make the venv ~8 GiB; pip unpacks them in $TMPDIR first
    need_disk "$VENV" 9 "install.sh (a new venv at $VENV)"
    need_disk "${TMPDIR:-/tmp}" 3 "install.sh (pip's unpacking in ${TMPDIR:-/tmp})"
    "${PYTHON:-python3}" -m venv "$VENV"
fi
PY="$VENV/bin/python"
$PY -m pip install -q --upgrade pip

source scripts/torch_pair.sh
# Exactly the versions the suite was tested with, where a lock exists for this Python and machine
# (scripts/lock.sh refreshes it); elsewhere the ranges in pyproject.toml.
ver="$($PY -c 'import sys; print(f"{sys.version_info[0]}.{sys.version_info[1]}")')"
lock="requirements/lock-py${ver}-$(uname -m).txt"
CONSTRAINTS=""
if [ -f "$lock" ]; then
    CONSTRAINTS="-c $lock"
else
    echo "install.sh: no $lock: installing the newest versions within pyproject's ranges (untested combination)" >&2
fi
$PY -m pip install -q $CONSTRAINTS $TORCH
$PY -m pip install -q $CONSTRAINTS -e ".[dev]" $TORCH
$PY -m pip check
$PY -c "import lift3d_rl, torchrl, tensordict, metaworld, mujoco, timm, peft; print('lift3d_rl', lift3d_rl.__version__, 'torchrl', torchrl.__version__, 'mujoco', mujoco.__version__)"
echo "installed into $VENV: run things with $VENV/bin/python (or 'source $VENV/bin/activate')"
