"""Moved to :mod:`lift3d_rl.envs.task_list` (one name per module: the training side is
:mod:`lift3d_rl.training.multitask`); this alias stays for one release."""

from lift3d_rl.envs.task_list import *  # noqa: F403
from lift3d_rl.envs.task_list import __all__  # noqa: F401
