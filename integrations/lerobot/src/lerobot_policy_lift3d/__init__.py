"""LeRobot policy plugin: lift3d_rl's Lift3D, PointNet and DP3 policies inside LeRobot.

LeRobot (``register_third_party_plugins``) imports this package in every command, so it
only registers the configurations (``--policy.type=lift3d | lift3d_pointnet | lift3d_dp3``)
and the processor step: the model code (:mod:`.modeling_lift3d`) and the processors
(:mod:`.processor_lift3d`) are imported by LeRobot's factory when a policy is built.
"""

from lerobot_policy_lift3d.configuration_lift3d import (  # noqa: F401  (registers them)
    Lift3DConfig,
    Lift3DDP3Config,
    Lift3DPointNetConfig,
)

__version__ = "0.1.0"
__all__ = ["Lift3DConfig", "Lift3DDP3Config", "Lift3DPointNetConfig", "__version__"]
