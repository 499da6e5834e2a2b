"""List what a run can be given: suites with their tasks and cameras, method presets,
encoders, backbones and heads.

    python recipes/list.py                 # everything
    python recipes/list.py suites methods  # some sections

The same as ``python -m lift3d_rl.reporting.catalog``; read from the registries the code uses.
"""

from __future__ import annotations

import sys
from pathlib import Path

from lift3d_rl.reporting.catalog import main

METHOD_DIR = Path(__file__).resolve().parent / "conf" / "method"

if __name__ == "__main__":
    sys.exit(main(method_dir=METHOD_DIR))
