"""Moved to :mod:`lift3d_rl.reporting.catalog`; this alias stays for one release
(``python -m lift3d_rl.catalog`` still prints the catalogue)."""

import sys

from lift3d_rl.reporting.catalog import *  # noqa: F403
from lift3d_rl.reporting.catalog import main

if __name__ == "__main__":
    sys.exit(main())
