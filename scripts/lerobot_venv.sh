#!/usr/bin/env bash
# Build (or reuse) a Python 3.12 venv with LeRobot 0.6.1, outside the clone, for the
# interoperability checks (scripts/check_with_lerobot.sh, scripts/make_lerobot_golden.py).
# LeRobot pins other torch/numpy/huggingface-hub versions than lift3d_rl and needs
# Python >= 3.12, so it lives in its own venv and is never imported by the library.
#
#   scripts/lerobot_venv.sh                 # build or reuse; prints the venv's path
#   scripts/lerobot_venv.sh --print-python  # only print its python (fails if not built)
#
# Where: $LIFT3D_LEROBOT_VENV, else the first existing of ~/.cache/lift3d_rl/lerobot-0.6.1
# and /opt/lift3d_rl/venvs/lerobot-0.6.1, else a new one at ~/.cache/lift3d_rl/lerobot-0.6.1.
# Which Python 3.12: $LIFT3D_PYTHON312, else python3.12 on PATH, else pyenv's 3.12.
# The torch wheel comes from the default index (CUDA build, ~5.5 GB in all); set
# PIP_EXTRA_INDEX_URL / PIP_INDEX_URL (e.g. https://download.pytorch.org/whl/cpu) for a
# smaller CPU-only one.
set -euo pipefail

PINS=(
  "lerobot[dataset]==0.6.1"
  "torch==2.11.0" "torchvision==0.26.0" "numpy==2.2.6" "av==15.1.0"
  "datasets==4.8.5" "pandas==2.3.3" "pyarrow==26.0.1" "huggingface-hub==1.33.0"
)
WANT=0.6.1

pick_venv() {
  if [[ -n "${LIFT3D_LEROBOT_VENV:-}" ]]; then echo "$LIFT3D_LEROBOT_VENV"; return; fi
  for d in "$HOME/.cache/lift3d_rl/lerobot-$WANT" "/opt/lift3d_rl/venvs/lerobot-$WANT"; do
    if [[ -x "$d/bin/python" ]]; then echo "$d"; return; fi
  done
  echo "$HOME/.cache/lift3d_rl/lerobot-$WANT"
}

matches() {  # the venv has LeRobot $WANT and a consistent set of packages
  [[ -x "$1/bin/python" ]] &&
    "$1/bin/python" - "$WANT" <<'PY' >/dev/null 2>&1
import sys
import lerobot, av  # noqa: F401
from lerobot.datasets.lerobot_dataset import LeRobotDataset  # noqa: F401
assert lerobot.__version__ == sys.argv[1], lerobot.__version__
assert "libx265" in av.codecs_available
PY
}

VENV=$(pick_venv)
if [[ "${1:-}" == "--print-python" ]]; then  # quick: the installed version, no torch import
  "$VENV/bin/python" -c "import importlib.metadata as m, sys; sys.exit(m.version('lerobot') != '$WANT')" \
    2>/dev/null || { echo "no LeRobot $WANT venv at $VENV: run scripts/lerobot_venv.sh" >&2; exit 1; }
  echo "$VENV/bin/python"; exit 0
fi
if matches "$VENV"; then
  echo "reusing $VENV (lerobot $WANT, $(du -sh "$VENV" | cut -f1))"
  echo "$VENV"; exit 0
fi
if [[ -e "$VENV" ]]; then
  echo "$VENV exists but is not a working LeRobot $WANT venv; remove it (rm -rf '$VENV') or set LIFT3D_LEROBOT_VENV" >&2
  exit 1
fi
PY312=${LIFT3D_PYTHON312:-$(command -v python3.12 || true)}
if [[ -z "$PY312" ]] && command -v pyenv >/dev/null; then
  V=$(pyenv versions --bare | grep -E '^3\.12' | tail -1 || true)
  [[ -n "$V" ]] && PY312="$(pyenv root)/versions/$V/bin/python"
fi
[[ -x "${PY312:-}" ]] || { echo "LeRobot $WANT needs Python >= 3.12: install it or set LIFT3D_PYTHON312" >&2; exit 1; }
source "$(dirname "$0")/need_disk.sh"
need_disk "$VENV" 8 "lerobot_venv.sh (LeRobot's venv at $VENV, ~5.4 GiB)"
start=$(date +%s)
mkdir -p "$(dirname "$VENV")"
# venvs are not relocatable, so it is built in place; a failed build is removed again
trap 'rc=$?; [[ $rc -ne 0 ]] && rm -rf "$VENV"; exit $rc' EXIT
"$PY312" -m venv "$VENV"
"$VENV/bin/python" -m pip install -q --upgrade pip
"$VENV/bin/python" -m pip install -q "${PINS[@]}"
"$VENV/bin/python" -m pip check
matches "$VENV" || { echo "built $VENV but LeRobot $WANT does not import there" >&2; exit 1; }
echo "built $VENV in $(( $(date +%s) - start )) s, $(du -sh "$VENV" | cut -f1)"
echo "$VENV"
