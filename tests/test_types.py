"""The type check: mypy over ``src/`` (settings and the few disabled codes, each with its
reason, in pyproject.toml ``[tool.mypy]``) must be clean, so the type hints stay true."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_mypy_is_clean_over_src():
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    run = subprocess.run(  # the [tool.mypy] section names the files and settings
        [sys.executable, "-m", "mypy", "--no-error-summary", "--cache-dir",
         str(ROOT / ".mypy_cache")],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=1200,
    )
    assert run.returncode == 0, f"mypy found type errors:\n{run.stdout}{run.stderr}"
