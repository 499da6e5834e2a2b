"""Imported recordings read back: :func:`load_real_dataset` and :class:`RecordingSetup`.

:func:`load_real_dataset` reads a dataset (checksums verified) as a :class:`RealDataset`,
with the :class:`~lift3d_rl.config.EnvConfig` its encoders need and the
:class:`~lift3d_rl.envs.EnvSpecs` its policies are built for: no simulator is involved.
:class:`RecordingSetup` is what a policy trained on it needs on the robot (cameras, crop,
points, action layout and stats); training stores it in every checkpoint.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict

from lift3d_rl import keys
from lift3d_rl.cameras import CameraRig
from lift3d_rl.config import EnvConfig
from lift3d_rl.data.recordings.actions import ActionLayout, ActionStats
from lift3d_rl.data.recordings.clouds import CloudBuilder, sample_recorded_cloud
from lift3d_rl.data.recordings.episodes import SUITE, RecordingError
from lift3d_rl.data.storage import (
    METADATA_FILE,
    DatasetError,
    DatasetNotFoundError,
    load_split_dir,
    read_metadata,
    verify_files,
)
from lift3d_rl.envs.suite import EnvSpecs

__all__ = ["SETUP_VERSION", "RealDataset", "RecordingSetup", "load_real_dataset"]


@dataclass
class RealDataset:
    """An imported dataset loaded for training (see :func:`load_real_dataset`).

    Attributes:
        path: its directory.
        meta: its metadata.
        train, val: the splits (``val`` has batch size 0 when none was held out).
        layout: the recorded action layout.
        stats: per-dimension action stats of the training split.
    """

    path: Path
    meta: dict[str, Any]
    train: TensorDict
    val: TensorDict
    layout: ActionLayout
    stats: ActionStats

    def env_config(self) -> EnvConfig:
        """The :class:`EnvConfig` the encoders read (points, workspace box; no simulator).

        Every field a suite would fill in is set from the dataset, so no suite default is
        read; ``suite`` only has to name a registered suite and is not used otherwise.
        """
        m = self.meta
        state_dim = (m["specs"]["robot_state"]["shape"] or [0])[0]
        return EnvConfig(suite="metaworld", task=m["task"], camera=m["camera"],
                         num_points=int(m["num_points"]), crop_low=list(m["crop_low"]),
                         crop_high=list(m["crop_high"]),
                         max_episode_steps=int(m["max_episode_steps"]),
                         robot_state_indices=list(range(state_dim)),
                         image_size=int(self.train.get(keys.DEPTH).shape[-1])
                         if keys.DEPTH in self.train.keys() else 224)

    def specs(self) -> Any:
        return EnvSpecs.from_dict(self.meta["specs"])

    def setup(self) -> RecordingSetup:
        """What a policy trained on this dataset needs to act on new frames."""
        return RecordingSetup.from_meta(self.meta, self.path)


SETUP_VERSION = 1


@dataclass(frozen=True)
class RecordingSetup:
    """An imported recording's setup: what a policy trained on it needs on the robot.

    Training stores it in every checkpoint (:func:`~lift3d_rl.training.offline.train_offline`),
    so a run deploys without its dataset: :meth:`cloud_builder` turns new depth frames
    into clouds with the importer's own :class:`CloudBuilder` (same cameras, units, crop,
    point count and FPS method), :meth:`sample_points` does the same for recorded clouds,
    and the action layout and stats give the actions their physical meaning.

    Attributes:
        task: the dataset's name.
        frame: the frame of the clouds (``world``: the robot base; ``camera``; for recorded
            clouds what ``--frame`` said).
        calibration: every camera (intrinsics, pose, depth units and range), or None for
            recordings made of clouds.
        num_points: points per cloud.
        crop_low, crop_high: the importer's crop box (None: no crop was given).
        workspace_low, workspace_high: the box the ``workspace`` point normalisation maps
            to ``[-1, 1]^3`` (the crop box, or the training clouds' padded bounds).
        fps_method: the importer's FPS method.
        layout: the recorded action columns.
        stats: the training split's per-dimension action stats.
        action_names: names of the training representation's dimensions.
        specs: the policy's sizes (:meth:`~lift3d_rl.envs.EnvSpecs.to_dict` layout).
        state_key: the recorded robot-state feature (None: unknown or no state).
        source: where the recording came from (format, path, ...).
        dataset: the dataset directory at training time (for messages only).
    """

    task: str
    frame: str
    calibration: CameraRig | None
    num_points: int
    crop_low: list[float] | None
    crop_high: list[float] | None
    workspace_low: list[float]
    workspace_high: list[float]
    fps_method: str
    layout: ActionLayout
    stats: ActionStats
    action_names: list[str]
    specs: dict[str, Any]
    state_key: str | None = None
    source: dict[str, Any] = field(default_factory=dict)
    dataset: str = ""

    @classmethod
    def from_meta(cls, meta: dict[str, Any], path: str | os.PathLike = "") -> RecordingSetup:
        """From an imported dataset's metadata."""
        given = bool(meta.get("crop_given", True))
        cal = meta.get("calibration")
        source = dict(meta.get("source") or {})
        return cls(
            task=str(meta["task"]), frame=str(meta.get("frame", "unknown")),
            calibration=None if cal is None else CameraRig.from_dict(
                cal, source=f"the calibration of {path or meta['task']}"),
            num_points=int(meta["num_points"]),
            crop_low=[float(v) for v in meta["crop_low"]] if given else None,
            crop_high=[float(v) for v in meta["crop_high"]] if given else None,
            workspace_low=[float(v) for v in meta["crop_low"]],
            workspace_high=[float(v) for v in meta["crop_high"]],
            fps_method=str(meta.get("settings", {}).get("fps_method", "bucket")),
            layout=ActionLayout.from_dict(meta["actions"]["layout"]),
            stats=ActionStats.from_dict(meta["actions"]["stats"]),
            action_names=[str(n) for n in meta["actions"]["names"]],
            specs=meta["specs"], state_key=source.get("state_key"), source=source,
            dataset=str(path))

    def to_dict(self) -> dict[str, Any]:
        """Plain containers (JSON, a checkpoint payload)."""
        return {
            "version": SETUP_VERSION, "task": self.task, "frame": self.frame,
            "calibration": None if self.calibration is None else self.calibration.to_dict(),
            "num_points": self.num_points, "crop_low": self.crop_low, "crop_high": self.crop_high,
            "workspace_low": self.workspace_low, "workspace_high": self.workspace_high,
            "fps_method": self.fps_method, "layout": self.layout.to_dict(),
            "stats": self.stats.to_dict(), "action_names": list(self.action_names),
            "specs": self.specs, "state_key": self.state_key, "source": self.source,
            "dataset": self.dataset}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RecordingSetup:
        """Inverse of :meth:`to_dict`.

        Raises:
            DatasetError: a setup written by a newer lift3d_rl.
        """
        version = d.get("version")
        if version != SETUP_VERSION:
            raise DatasetError(f"recording setup version {version!r}; this lift3d_rl reads "
                               f"version {SETUP_VERSION} (upgrade lift3d_rl)")
        cal = d.get("calibration")
        return cls(
            task=d["task"], frame=d["frame"],
            calibration=None if cal is None else CameraRig.from_dict(
                cal, source=f"the recorded calibration of {d['task']}"),
            num_points=int(d["num_points"]), crop_low=d["crop_low"], crop_high=d["crop_high"],
            workspace_low=d["workspace_low"], workspace_high=d["workspace_high"],
            fps_method=d["fps_method"], layout=ActionLayout.from_dict(d["layout"]),
            stats=ActionStats.from_dict(d["stats"]), action_names=list(d["action_names"]),
            specs=d["specs"], state_key=d.get("state_key"), source=dict(d.get("source") or {}),
            dataset=str(d.get("dataset", "")))

    def env_specs(self) -> Any:
        return EnvSpecs.from_dict(self.specs)

    def cloud_builder(self, calibration: CameraRig | None = None) -> CloudBuilder:
        """The importer's :class:`CloudBuilder` for these cameras (or ``calibration``'s)."""
        cal = calibration if calibration is not None else self.calibration
        if cal is None:
            raise RecordingError(f"{self.task} was recorded as point clouds, without a camera "
                                 "calibration: give point clouds, or a calibration")
        return CloudBuilder(cal, self.num_points, crop_low=self.crop_low,
                            crop_high=self.crop_high, fps_method=self.fps_method)

    def sample_points(self, points: np.ndarray | torch.Tensor
                      ) -> tuple[torch.Tensor, torch.Tensor]:
        """A ready cloud ``(P, 3)`` as the importer samples recorded clouds."""
        return sample_recorded_cloud(points, self.num_points, crop_low=self.crop_low,
                                     crop_high=self.crop_high, fps_method=self.fps_method)


def _not_a_dataset(path: Path, command: str) -> str | None:
    """What ``path`` is when it is a directory but no imported dataset (else None)."""
    if (path / METADATA_FILE).exists() or not path.is_dir():
        return None
    name = path.name or "recording"
    if (path / "meta" / "info.json").is_file():
        return (f"{path} is a raw LeRobot recording, not an imported dataset: import it first "
                f"with python -m lift3d_rl.data.lerobot.recordings {path} --calibration CAL.yaml "
                f"--out data/real/{name} (see its --help), then train with "
                f"dataset=data/real/{name}")
    if (path / ".zgroup").exists() or (path / "zarr.json").exists():
        return (f"{path} is a zarr buffer (DP3), not an imported dataset: import it first "
                f"with python -m lift3d_rl.data.recordings.dp3_zarr {path} --out data/real/{name}, "
                f"then train with dataset=data/real/{name}")
    if (path / "checkpoints").is_dir() or (path / "config.yaml").is_file():
        return (f"{path} is a training run directory (checkpoints/, config.yaml), not a "
                "dataset: give dataset= the imported dataset (its config.yaml names the one "
                f"it was trained on); to continue that run use resume={path}")
    return (f"{path} holds no {METADATA_FILE}: it is not a dataset imported by lift3d_rl. "
            f"Give dataset= the --out of an import ({command})")


def load_real_dataset(path: str | os.PathLike, *, verify: bool = True) -> RealDataset:
    """Read an imported dataset (checksums verified with ``verify``).

    Raises:
        DatasetNotFoundError: nothing at ``path`` (the message names the importers).
        DatasetCorruptedError: incomplete, damaged or another format version.
        DatasetError: a directory that is not an imported dataset (a raw LeRobot recording,
            a zarr buffer, a run directory: the message says which and what to do; it
            never advises deleting it).
    """
    path = Path(path)
    command = ("python -m lift3d_rl.data.lerobot.recordings SRC --calibration CAL --out "
               f"{path} (or lift3d_rl.data.recordings.dp3_zarr)")
    if not (path / METADATA_FILE).exists() and not path.is_dir():
        raise DatasetNotFoundError(f"no imported dataset at {path}; import it first: {command}")
    what_it_is = _not_a_dataset(path, command)
    if what_it_is is not None:
        raise DatasetError(what_it_is)
    redo = f"import the recording again, to this --out with --overwrite: {command} --overwrite"
    meta = read_metadata(path, command=command, what="imported dataset", redo=redo)
    if meta.get("suite") != SUITE or "actions" not in meta:
        raise DatasetError(f"{path} is a {meta.get('suite')!r} demonstration dataset, not an "
                           "imported recording; train on it with recipes/bc_metaworld.py")
    verify_files(path, meta, verify=verify,
                 redo=f"it was damaged after it was written: import again over it: {command} "
                 "--overwrite")
    train = load_split_dir(path, "train").clone()
    val = (load_split_dir(path, "val").clone() if "val" in meta["splits"]
           else train[:0].clone())
    return RealDataset(path, meta, train, val, ActionLayout.from_dict(meta["actions"]["layout"]),
                       ActionStats.from_dict(meta["actions"]["stats"]))
