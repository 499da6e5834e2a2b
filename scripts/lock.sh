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
#
# Beside another package (a constraints file for installing lift3d_rl into its environment):
#   PYTHON=python3.12 LIFT3D_LOCK_WITH='lerobot[dataset]==0.6.1' \
#     LIFT3D_TORCH='torch==2.11.0 torchvision==0.26.0' \
#     LIFT3D_LOCK_FILE=requirements/lerobot-0.6.1-py3.12.txt bash scripts/lock.sh
# resolves this package and LIFT3D_LOCK_WITH in one pip run (so LIFT3D_LOCK_WITH's own pins hold)
# and writes every version, that package's included, to LIFT3D_LOCK_FILE.
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${PYTHON:-python3}"
run_tests=1
[ "${1:-}" = "--no-test" ] && run_tests=0

ver="$($PY -c 'import sys; print(f"{sys.version_info[0]}.{sys.version_info[1]}")')"
arch="$(uname -m)"
lock="${LIFT3D_LOCK_FILE:-requirements/lock-py${ver}-${arch}.txt}"
with="${LIFT3D_LOCK_WITH:-}"
read -r -a with_args <<< "$with"  # split on spaces, never glob (extras have [])
venv="${LIFT3D_LOCK_VENV:-${TMPDIR:-/tmp}/lift3d_rl-lock-venv}"
source scripts/torch_pair.sh

rm -rf "$venv"
"$PY" -m venv "$venv"
"$venv/bin/python" -m pip install -q --upgrade pip
"$venv/bin/python" -m pip install -q $TORCH
"$venv/bin/python" -m pip install -q -e ".[dev]" $TORCH "${with_args[@]}"
"$venv/bin/python" -m pip check
tmp="$lock.tmp"
{
    if [ -n "$with" ]; then
        echo "# Versions that agree with $with (Python $ver, $arch): a constraints file for"
        echo "# installing lift3d_rl into an environment that has it, without breaking its pins"
        echo "# (pip does not keep the pins of packages already installed; these were resolved"
        echo "# together with it, and \`pip check\` was clean). In that environment:"
        echo "#   pip install -c $lock -e \".[real,serve]\"   # \".[dev]\" to run the tests"
        echo "#   pip check"
        echo "# Written by scripts/lock.sh on $(date -u +%Y-%m-%d) (LIFT3D_LOCK_WITH='$with',"
        echo "# LIFT3D_TORCH='$TORCH'); see there to refresh it."
    else
        echo "# The exact versions the test suite passed with (Python $ver, $arch)."
        echo "# Written by scripts/lock.sh on $(date -u +%Y-%m-%d); scripts/install.sh installs from it."
    fi
    "$venv/bin/python" -m pip freeze --exclude-editable | LC_ALL=C sort -f
} > "$tmp"
mv "$tmp" "$lock"
echo "wrote $lock ($(grep -vc '^#' "$lock") packages)"
if [ "$run_tests" = 1 ]; then
    # the README's test command, in the fresh environment
    "$venv/bin/python" -m pytest -q
fi
