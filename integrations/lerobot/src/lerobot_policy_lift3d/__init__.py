"""LeRobot policy plugin: lift3d_rl's Lift3D, PointNet and DP3 policies inside LeRobot.

LeRobot (``register_third_party_plugins``) imports this package in every command, so it
only registers the configurations (``--policy.type=lift3d | lift3d_pointnet | lift3d_dp3``)
and the processor step (``lift3d_depth_to_cloud``, which a saved ``policy_preprocessor.json``
names) and the env config (``--env.type=lift3d_metaworld``, :mod:`.env_config`): the model
code (:mod:`.modeling_lift3d`) is imported by LeRobot's factory when a policy is built,
lift3d_rl's cloud code when the step first runs, the simulator when ``lerobot-eval`` makes
the envs (:mod:`.env_gym`).
"""

from lerobot_policy_lift3d.configuration_lift3d import (  # noqa: F401  (registers them)
    Lift3DConfig,
    Lift3DDP3Config,
    Lift3DPointNetConfig,
)
from lerobot_policy_lift3d.env_config import Lift3DMetaWorldEnv  # noqa: F401  (registers it)
from lerobot_policy_lift3d.processor_lift3d import Lift3DDepthToCloudStep  # noqa: F401  (registers it)

__version__ = "0.1.0"
__all__ = ["Lift3DConfig", "Lift3DDP3Config", "Lift3DDepthToCloudStep", "Lift3DMetaWorldEnv",
           "Lift3DPointNetConfig",
           "__version__"]
