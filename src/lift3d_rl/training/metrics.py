"""Moved to :mod:`lift3d_rl.metrics` (the ground floor); this alias stays for one release."""

from lift3d_rl.metrics import *  # noqa: F403
from lift3d_rl.metrics import task_metric, task_metric_names  # noqa: F401
