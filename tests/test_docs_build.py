"""The documentation site builds with ``mkdocs build --strict``: every warning is an error.

That covers the pages' links and anchors (between pages, into the generated API
reference), the nav, and the API reference itself: mkdocstrings renders every package and
module of ``src/lift3d_rl`` from its docstrings (read statically by griffe, nothing is
imported), and a docstring griffe cannot parse (an ``Args:`` entry naming no parameter of
the signature, an undescribed ``Raises:`` entry, ...) is a warning, so it fails here.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_site_builds_without_a_warning(tmp_path):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(ROOT / "src"), os.environ.get("PYTHONPATH", "")]))
    out = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--config-file",
         str(ROOT / "mkdocs.yml"), "--site-dir", str(tmp_path / "site")],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    log = out.stdout + out.stderr
    assert out.returncode == 0, f"mkdocs build --strict failed:\n{log[-6000:]}"
    assert "WARNING" not in log, log[-6000:]
    site = tmp_path / "site"
    for page in ("index.html", "architecture/index.html", "results/index.html",
                 "api/index.html", "api/envs/index.html", "api/training/index.html"):
        assert (site / page).is_file(), f"the site has no {page}"
    # the API reference is rendered from the docstrings, not left as a directive
    envs = (site / "api/envs/index.html").read_text(encoding="utf-8")
    assert "make_env" in envs and ":::" not in envs
