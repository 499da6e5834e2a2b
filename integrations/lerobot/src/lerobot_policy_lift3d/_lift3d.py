"""Every lift3d_rl name the plugin's model and processor code uses, imported in one place.

(The light config module imports ``lift3d_rl.config``'s dataclasses itself; the env
config module none.) When
lift3d_rl moves a module, this is the file to change.
"""

from __future__ import annotations

from lift3d_rl import keys
from lift3d_rl.cameras import CameraCalibration, CameraRig
from lift3d_rl.config import EnvConfig
from lift3d_rl.data.recordings import CloudBuilder
from lift3d_rl.models.policy import make_policy

__all__ = ["CameraCalibration", "CameraRig", "CloudBuilder", "EnvConfig", "keys",
           "make_policy"]

# the converter (convert.py): our checkpoints, recording setups and simulator runs' envs
from lift3d_rl.config import OfflineBCConfig  # noqa: E402
from lift3d_rl.data.recordings import RecordingSetup  # noqa: E402
from lift3d_rl.data.recordings.actions import (  # noqa: E402
           STATS_BUFFER,
           ActionLayout,
           ActionStats,
           attach_action_stats,
)
from lift3d_rl.deploy.offline import is_offline_payload  # noqa: E402
from lift3d_rl.envs.suite import EnvSpecs, resolve_env_config  # noqa: E402
from lift3d_rl.runs.checkpoint import DEPLOYMENT, load_checkpoint, save_checkpoint  # noqa: E402
from lift3d_rl.runs.config import bc_config_from_dict, offline_config_from_dict  # noqa: E402
from lift3d_rl.runs.rundir import checkpoint_file  # noqa: E402

__all__ += ["DEPLOYMENT", "STATS_BUFFER", "ActionLayout", "ActionStats", "EnvSpecs",
            "OfflineBCConfig", "RecordingSetup", "attach_action_stats", "bc_config_from_dict",
            "checkpoint_file", "is_offline_payload", "load_checkpoint",
            "offline_config_from_dict", "resolve_env_config", "save_checkpoint"]

# the env behind --env.type=lift3d_metaworld (env_gym.py): our TorchRL stack
from lift3d_rl.envs.stack import task_gym  # noqa: E402
from lift3d_rl.envs.suite import make_env  # noqa: E402

__all__ += ["make_env", "task_gym"]
