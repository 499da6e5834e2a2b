"""Recorded (real-robot) episodes -> the project's demonstration format (public names).

The importers (:mod:`lift3d_rl.data.lerobot.recordings`, :mod:`lift3d_rl.data.recordings.dp3_zarr`)
read their format into :class:`RecordedEpisode` objects; everything after that is shared,
one module per step, and every public name imports from here:

* :mod:`~lift3d_rl.data.recordings.episodes`: :class:`RecordedEpisode`, :class:`ImportSettings`,
  :class:`RecordingError` and the per-episode checks (lengths agree, no NaN actions, the
  cameras' keys exist, depth units fit), run *before* anything is written.
* :mod:`~lift3d_rl.data.recordings.clouds`: :class:`CloudBuilder` (each camera's depth to
  metres, :class:`~lift3d_rl.envs.transforms.DepthToPointCloud` with the calibrated
  camera and crop box, fusion, :class:`~lift3d_rl.envs.transforms.FarthestPointSample`)
  and :func:`sample_recorded_cloud` / :func:`sample_recorded_points` (with each point's
  colour) for clouds recorded as points. The encoders then
  normalise the clouds exactly as for simulator demos (workspace box or unit sphere).
* :mod:`~lift3d_rl.data.recordings.importer`: :func:`import_episodes` (actions converted by
  :mod:`lift3d_rl.data.recordings.actions`, stats of the training split, written atomically by
  :func:`~lift3d_rl.data.storage.write_dataset` with the collected demos' keys).
* :mod:`~lift3d_rl.data.recordings.cli`: the importers' shared command line
  (:func:`run_importer`, :func:`resolve_calibration`).
* :mod:`~lift3d_rl.data.recordings.dataset`: :func:`load_real_dataset` reads a dataset back
  (checksums verified) as a :class:`RealDataset`, with the
  :class:`~lift3d_rl.config.EnvConfig` its encoders need and the
  :class:`~lift3d_rl.envs.EnvSpecs` its policies are built for (no simulator), and
  :class:`RecordingSetup`, what a policy trained on it needs on the robot.
"""

from __future__ import annotations

from lift3d_rl.data.recordings.cli import (
    add_common_args,
    describe,
    positive_float,
    resolve_calibration,
    run_importer,
    settings_from_args,
)
from lift3d_rl.data.recordings.clouds import (
    CloudBuilder,
    sample_recorded_cloud,
    sample_recorded_points,
)
from lift3d_rl.data.recordings.dataset import (
    SETUP_VERSION,
    RealDataset,
    RecordingSetup,
    load_real_dataset,
)
from lift3d_rl.data.recordings.episodes import (
    SUITE,
    ImportSettings,
    LazyFrames,
    RecordedEpisode,
    RecordingError,
)
from lift3d_rl.data.recordings.importer import import_episodes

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
