#!/usr/bin/env bash
# Build (or reuse) ONE Python 3.12 venv, outside the clone, with LeRobot 0.6.1 (or, with
# LIFT3D_LEROBOT_VERSION=0.7.1, a second one with LeRobot 0.7.1) and
# lift3d_rl's dependencies (versions from requirements/lerobot-0.6.1-py3.12.txt, which were
# resolved together with LeRobot's pins), for the interoperability checks
# (scripts/check_with_lerobot.sh, scripts/make_lerobot_golden.py) and the LeRobot policy
# plugin's tests (integrations/lerobot/tests, run from tests/test_lerobot_plugin.py).
# LeRobot pins other torch/numpy/huggingface-hub versions than lift3d_rl's own lock and
# needs Python >= 3.12, so it lives in its own venv and is never imported by the library.
#
# Neither lift3d_rl nor the plugin is installed there: callers put this clone's `src` and
# `integrations/lerobot/src` on PYTHONPATH (and, for LeRobot's plugin discovery, a stub
# dist-info: integrations/lerobot/tests/plugin_env.py), so a venv reused by several clones
# never runs an old one's code. (PYTHONPATH wins over a stale editable .pth as well.)
#
#   scripts/lerobot_venv.sh                          # build or reuse; prints the venv's path
#   scripts/lerobot_venv.sh --print-python           # its python: any LeRobot 0.6.1 venv
#   scripts/lerobot_venv.sh --print-python --plugin  # one that also has lift3d_rl's deps
#   LIFT3D_LEROBOT_VERSION=0.7.1 scripts/lerobot_venv.sh [...]   # the same for LeRobot 0.7.1
#
# Where: $LIFT3D_LEROBOT_VENV, else the first existing of ~/.cache/lift3d_rl/lerobot-0.6.1-lift3d,
# /opt/lift3d_rl/venvs/lerobot-lift3d (with lift3d_rl's dependencies), then (LeRobot only,
# enough for the reader checks) ~/.cache/lift3d_rl/lerobot-0.6.1, /opt/lift3d_rl/venvs/lerobot-0.6.1;
# a new one goes to ~/.cache/lift3d_rl/lerobot-0.6.1-lift3d.
# Which Python 3.12: $LIFT3D_PYTHON312, else python3.12 on PATH, else pyenv's 3.12.
# Measured: 762 s to build (a shared 2-core machine, downloads included), 6.3 GB, pip check
# clean. LeRobot 0.7.1 (/opt/lift3d_rl/venvs/lerobot-0.7.1-lift3d, ~/.cache/lift3d_rl/
# lerobot-0.7.1-lift3d): the same pins and constraints less LeRobot's own (every one is inside
# 0.7.1's ranges; torchcodec pinned to torch 2.11's 0.11, as 0.7.1 allows up to 0.17),
# 101-128 s from a local wheel mirror, 6.3 GB, pip check clean. Nothing builds it by
# default; the plugin tests run in it when it exists (tests/test_lerobot_plugin.py), for the
# port to 0.7 (the plugin's pin is still <0.7: integrations/lerobot/README.md).
# The torch wheel comes from the default index (CUDA build); set
# PIP_EXTRA_INDEX_URL / PIP_INDEX_URL (e.g. https://download.pytorch.org/whl/cpu) for a
# smaller CPU-only one.
set -euo pipefail
HERE=$(cd "$(dirname "$0")" && pwd)
ROOT=$(dirname "$HERE")

WANT=${LIFT3D_LEROBOT_VERSION:-0.6.1}
[[ "$WANT" == 0.6.1 || "$WANT" == 0.7.1 ]] || { echo "LIFT3D_LEROBOT_VERSION: 0.6.1 or 0.7.1, not $WANT" >&2; exit 1; }
BUILD="$([[ $WANT == 0.6.1 ]] || echo "LIFT3D_LEROBOT_VERSION=$WANT ")scripts/lerobot_venv.sh"
PINS=(
  "lerobot[dataset]==$WANT"
  "torch==2.11.0" "torchvision==0.26.0" "torchcodec==0.11.1" "numpy==2.2.6" "av==15.1.0"
  "datasets==4.8.5" "pandas==2.3.3" "pyarrow==26.0.1" "huggingface-hub==1.33.0"
)
CONSTRAINTS="$ROOT/requirements/lerobot-0.6.1-py3.12.txt"  # for 0.7.1: less its lerobot line
FULL=("$HOME/.cache/lift3d_rl/lerobot-$WANT-lift3d"
      "/opt/lift3d_rl/venvs/lerobot-$([[ $WANT == 0.6.1 ]] || echo "$WANT-")lift3d")
BARE=("$HOME/.cache/lift3d_rl/lerobot-$WANT" "/opt/lift3d_rl/venvs/lerobot-$WANT")

has_lerobot() {  # quick: the installed version, no torch import
  [[ -x "$1/bin/python" ]] && "$1/bin/python" -c \
    "import importlib.metadata as m, sys; sys.exit(m.version('lerobot') != '$WANT')" 2>/dev/null
}
has_lift3d_deps() {  # quick: lift3d_rl's own dependencies (and pytest) are installed
  [[ -x "$1/bin/python" ]] && "$1/bin/python" -c "
import importlib.metadata as m
for d in ('torchrl', 'tensordict', 'timm', 'fpsample', 'diffusers', 'hydra-core', 'pytest'):
    m.version(d)" 2>/dev/null
}

pick_venv() {  # $1: "plugin" to need lift3d_rl's deps
  if [[ -n "${LIFT3D_LEROBOT_VENV:-}" ]]; then echo "$LIFT3D_LEROBOT_VENV"; return; fi
  local d
  for d in "${FULL[@]}"; do
    if has_lerobot "$d" && has_lift3d_deps "$d"; then echo "$d"; return; fi
  done
  if [[ "${1:-}" != "plugin" ]]; then
    for d in "${BARE[@]}"; do
      if has_lerobot "$d"; then echo "$d"; return; fi
    done
  fi
  echo "${FULL[0]}"
}

matches() {  # the venv has LeRobot $WANT, lift3d_rl's deps and a consistent set of packages
  [[ -x "$1/bin/python" ]] && has_lift3d_deps "$1" &&
    "$1/bin/python" - "$WANT" <<'PY' >/dev/null 2>&1
import sys
import lerobot, av, torchrl, tensordict  # noqa: F401
from lerobot.datasets.lerobot_dataset import LeRobotDataset  # noqa: F401
assert lerobot.__version__ == sys.argv[1], lerobot.__version__
assert "libx265" in av.codecs_available
PY
}

if [[ "${1:-}" == "--print-python" ]]; then
  MODE=${2:-}; [[ "$MODE" == "--plugin" ]] && MODE=plugin
  VENV=$(pick_venv "$MODE")
  has_lerobot "$VENV" || { echo "no LeRobot $WANT venv at $VENV: run $BUILD" >&2; exit 1; }
  if [[ "$MODE" == "plugin" ]] && ! has_lift3d_deps "$VENV"; then
    echo "the LeRobot $WANT venv at $VENV lacks lift3d_rl's dependencies (the plugin tests need them): run $BUILD" >&2; exit 1
  fi
  echo "$VENV/bin/python"; exit 0
fi
VENV=$(pick_venv plugin)
if matches "$VENV"; then
  echo "reusing $VENV (lerobot $WANT + lift3d_rl's dependencies, $(du -sh "$VENV" | cut -f1))"
  echo "$VENV"; exit 0
fi
if [[ -e "$VENV" ]]; then
  echo "$VENV exists but is not a working LeRobot $WANT + lift3d_rl venv; remove it (rm -rf '$VENV') or set LIFT3D_LEROBOT_VENV" >&2
  exit 1
fi
PY312=${LIFT3D_PYTHON312:-$(command -v python3.12 || true)}
# a pyenv shim of a version that is not selected is on PATH but does not run
[[ -n "$PY312" ]] && ! "$PY312" -c "import sys" >/dev/null 2>&1 && PY312=""
if [[ -z "$PY312" ]] && command -v pyenv >/dev/null; then
  V=$(pyenv versions --bare | grep -E '^3\.12' | tail -1 || true)
  [[ -n "$V" ]] && PY312="$(pyenv root)/versions/$V/bin/python"
fi
[[ -x "${PY312:-}" ]] || { echo "LeRobot $WANT needs Python >= 3.12: install it or set LIFT3D_PYTHON312" >&2; exit 1; }
source "$HERE/need_disk.sh"
need_disk "$VENV" 10 "lerobot_venv.sh (LeRobot's venv with lift3d_rl's dependencies at $VENV, ~6.3 GiB)"
start=$(date +%s)
mkdir -p "$(dirname "$VENV")"
# venvs are not relocatable, so it is built in place; a failed build is removed again
trap 'rc=$?; [[ $rc -ne 0 ]] && rm -rf "$VENV"; exit $rc' EXIT
"$PY312" -m venv "$VENV"
"$VENV/bin/python" -m pip install -q --upgrade pip
"$VENV/bin/python" -m pip install -q "${PINS[@]}"
# lift3d_rl's dependencies at versions that agree with LeRobot's pins: install the clone
# (not editable) with the constraints, then remove lift3d_rl itself, keeping its deps
# (from a copy of the sources: setuptools writes build/ and an egg-info into the tree)
SRC_COPY=$(mktemp -d)
cp -r "$ROOT/pyproject.toml" "$ROOT/src" "$SRC_COPY/"
[[ -f "$ROOT/README.md" ]] && cp "$ROOT/README.md" "$SRC_COPY/"
grep -v '^lerobot==' "$CONSTRAINTS" > "$SRC_COPY/constraints.txt"  # LeRobot is installed above
"$VENV/bin/python" -m pip install -q -c "$SRC_COPY/constraints.txt" "$SRC_COPY[real,serve]" "pytest==9.2.0"
rm -rf "$SRC_COPY"
"$VENV/bin/python" -m pip uninstall -q -y lift3d_rl
"$VENV/bin/python" -m pip check
matches "$VENV" || { echo "built $VENV but LeRobot $WANT or lift3d_rl's dependencies do not import there" >&2; exit 1; }
echo "built $VENV in $(( $(date +%s) - start )) s, $(du -sh "$VENV" | cut -f1)"
echo "$VENV"
