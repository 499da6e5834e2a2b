"""Moved to :mod:`lift3d_rl.reporting` (:mod:`~lift3d_rl.reporting.runs` and
:mod:`~lift3d_rl.reporting.tables`); this alias stays for one release."""

from lift3d_rl.reporting.runs import *  # noqa: F403
from lift3d_rl.reporting.tables import *  # noqa: F403
