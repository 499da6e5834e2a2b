#!/usr/bin/env bash
# Refreshes the lock file: the exact version of every package that the test suite was run with.
#
#   bash scripts/lock.sh            # newest versions within pyproject's ranges -> new lock, then the suite
#   bash scripts/lock.sh --no-test  # only write the lock
#
# Builds a fresh virtual environment (outside the clone), installs torch/torchvision and this package
# with its dev extra WITHOUT the old lock (so every range takes its newest release), checks it with
# `pip check`, writes requirements/lock-py<ver>-<arch>.txt, and runs the README's test command in that
# environment. Commit the new lock only when the suite passes: scripts/install.sh (and so CI)
# installs exactly what the lock says.
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${PYTHON:-python3}"
run_tests=1
[ "${1:-}" = "--no-test" ] && run_tests=0

ver="$($PY -c 'import sys; print(f"{sys.version_info[0]}.{sys.version_info[1]}")')"
arch="$(uname -m)"
lock="requirements/lock-py${ver}-${arch}.txt"
venv="${LIFT3D_LOCK_VENV:-${TMPDIR:-/tmp}/lift3d_rl-lock-venv}"
source scripts/torch_pair.sh

rm -rf "$venv"
"$PY" -m venv "$venv"
"$venv/bin/python" -m pip install -q --upgrade pip
"$venv/bin/python" -m pip install -q $TORCH
"$venv/bin/python" -m pip install -q -e ".[dev]" $TORCH
"$venv/bin/python" -m pip check
tmp="$lock.tmp"
{
    echo "# The exact versions the test suite passed with (Python $ver, $arch)."
    echo "# Written by scripts/lock.sh on $(date -u +%Y-%m-%d); scripts/install.sh installs from it."
    "$venv/bin/python" -m pip freeze --exclude-editable | LC_ALL=C sort -f
} > "$tmp"
mv "$tmp" "$lock"
echo "wrote $lock ($(grep -vc '^#' "$lock") packages)"
if [ "$run_tests" = 1 ]; then
    # the README's test command, in the fresh environment
    "$venv/bin/python" -m pytest -q
fi
