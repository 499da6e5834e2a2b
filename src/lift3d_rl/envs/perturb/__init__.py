"""Perturbed evaluation: the scene, camera and sensor changed in controlled, seeded ways.

Factors (each off by default, configured under ``eval.perturb``, see
:class:`~lift3d_rl.config.PerturbConfig`; several can be combined):

* ``camera`` -- the camera orbited about its target by azimuth / elevation / distance
  offsets, fixed or drawn per episode; the cloud uses the moved pose (``pose: true``) or
  the unmoved one (``pose: nominal``, a calibration error). :mod:`.camera`
* ``noise`` -- depth-sensor noise before back-projection (``preset: realsense``). :mod:`.noise`
* ``lighting`` -- light intensity, colour and direction, table and background colours or
  materials (RGB only: depth renders are unaffected). :mod:`.scene`
* ``distractors`` -- primitive shapes on the table away from the task objects, added by
  MuJoCo model editing; visual only. :mod:`.distractors`
* ``layout`` -- object and goal positions from a widened range (MetaWorld). :mod:`.layout`

Every draw comes from ``(eval.perturb.seed, the episode's layout seed)``: one evaluation
seed always gets the same scene, in any worker. :func:`perturbed_factory` wraps an env
factory; :func:`~lift3d_rl.training.evaluate.evaluate` uses it when ``eval.perturb`` is set
and records :func:`describe` in its results.
"""

from __future__ import annotations

from lift3d_rl.envs.perturb.apply import (
    active_factors,
    describe,
    perturb_env,
    perturb_problems,
    perturbed_factory,
)
from lift3d_rl.envs.perturb.camera import CameraOrbit, orbit
from lift3d_rl.envs.perturb.noise import DEPTH_NOISE_PRESETS, DepthNoise, add_depth_noise
from lift3d_rl.envs.perturb.scene import ScenePerturbation

__all__ = [
    "DEPTH_NOISE_PRESETS",
    "CameraOrbit",
    "DepthNoise",
    "ScenePerturbation",
    "active_factors",
    "add_depth_noise",
    "describe",
    "orbit",
    "perturb_env",
    "perturb_problems",
    "perturbed_factory",
]
