#!/usr/bin/env bash
# LeRobot's own reader over lift3d_rl's LeRobot exports: write them with this checkout's
# lift3d_rl ($PYTHON, default python3), then open and iterate them in the LeRobot 0.6.1
# venv (scripts/lerobot_venv.sh builds it; set LIFT3D_LEROBOT_VENV to use another).
#   scripts/check_with_lerobot.sh [LAYOUT...]    (default: all; e.g. v3.0_video v2.1_png)
# WORK_DIR (env) keeps the exports and LeRobot's log; default: a temporary directory.
set -euo pipefail
HERE=$(cd "$(dirname "$0")" && pwd)
LEROBOT_PY=$("$HERE/lerobot_venv.sh" --print-python)
if [[ -n "${WORK_DIR:-}" ]]; then WORK=$WORK_DIR; else WORK=$(mktemp -d); trap 'rm -rf "$WORK"' EXIT; fi
"${PYTHON:-python3}" "$HERE/check_with_lerobot.py" make "$WORK/exports" "$@"
# LeRobot's encoders and decoders chatter on stderr; its verdict is on stdout
"$LEROBOT_PY" "$HERE/check_with_lerobot.py" check "$WORK/exports" 2>"$WORK/lerobot.log" || {
  rc=$?; echo "(LeRobot's log: $WORK/lerobot.log)"; tail -20 "$WORK/lerobot.log"; trap - EXIT; exit $rc; }
