"""Recorded (real-robot) episodes -> the project's demonstration format (public names).

The importers (:mod:`lift3d_rl.data.import_lerobot`, :mod:`lift3d_rl.data.import_zarr`)
read their format into :class:`RecordedEpisode` objects; everything after that is shared,
one module per step, and every public name imports from here:

* :mod:`~lift3d_rl.data.real_episodes`: :class:`RecordedEpisode`, :class:`ImportSettings`,
  :class:`RecordingError` and the per-episode checks (lengths agree, no NaN actions, the
  cameras' keys exist, depth units fit), run *before* anything is written.
* :mod:`~lift3d_rl.data.real_clouds`: :class:`CloudBuilder` (each camera's depth to
  metres, :class:`~lift3d_rl.envs.transforms.DepthToPointCloud` with the calibrated
  camera and crop box, fusion, :class:`~lift3d_rl.envs.transforms.FarthestPointSample`)
  and :func:`sample_recorded_cloud` / :func:`sample_recorded_points` (with each point's
  colour) for clouds recorded as points. The encoders then
  normalise the clouds exactly as for simulator demos (workspace box or unit sphere).
* :mod:`~lift3d_rl.data.real_import`: :func:`import_episodes` (actions converted by
  :mod:`lift3d_rl.data.actions`, stats of the training split, written atomically by
  :func:`~lift3d_rl.data.storage.write_dataset` with the collected demos' keys).
* :mod:`~lift3d_rl.data.real_cli`: the importers' shared command line
  (:func:`run_importer`, :func:`resolve_calibration`).
* :mod:`~lift3d_rl.data.real_dataset`: :func:`load_real_dataset` reads a dataset back
  (checksums verified) as a :class:`RealDataset`, with the
  :class:`~lift3d_rl.config.EnvConfig` its encoders need and the
  :class:`~lift3d_rl.envs.EnvSpecs` its policies are built for (no simulator), and
  :class:`RecordingSetup`, what a policy trained on it needs on the robot.
"""

from __future__ import annotations

from lift3d_rl.data.real_cli import (
    add_common_args,
    describe,
    positive_float,
    resolve_calibration,
    run_importer,
    settings_from_args,
)
from lift3d_rl.data.real_clouds import CloudBuilder, sample_recorded_cloud, sample_recorded_points
from lift3d_rl.data.real_dataset import (
    SETUP_VERSION,
    RealDataset,
    RecordingSetup,
    load_real_dataset,
)
from lift3d_rl.data.real_episodes import (
    SUITE,
    ImportSettings,
    LazyFrames,
    RecordedEpisode,
    RecordingError,
)
from lift3d_rl.data.real_import import import_episodes

__all__ = [
    "SETUP_VERSION",
    "SUITE",
    "CloudBuilder",
    "ImportSettings",
    "LazyFrames",
    "RealDataset",
    "RecordedEpisode",
    "RecordingError",
    "RecordingSetup",
    "add_common_args",
    "describe",
    "import_episodes",
    "load_real_dataset",
    "positive_float",
    "resolve_calibration",
    "run_importer",
    "sample_recorded_cloud",
    "sample_recorded_points",
    "settings_from_args",
]
