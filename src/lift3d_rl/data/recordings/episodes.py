"""Recorded (real-robot) episodes as the importers read them, and their checks.

:class:`RecordedEpisode` is what every importer (:mod:`lift3d_rl.data.lerobot.recordings`,
:mod:`lift3d_rl.data.recordings.dp3_zarr`) produces; :class:`ImportSettings` says how episodes
become a dataset; :func:`check_episode` finds every problem of one episode (lengths agree,
no NaN actions, the cameras' keys exist, depth units fit) *before* anything is written.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lift3d_rl.cameras import CameraRig, check_depth_units
from lift3d_rl.data.recordings.actions import ActionLayout
from lift3d_rl.data.storage import DatasetError

__all__ = ["SUITE", "ImportSettings", "LazyFrames", "RecordedEpisode", "RecordingError",
           "check_episode"]

SUITE = "real"  # metadata "suite" of imported recordings (no simulator behind them)


class RecordingError(DatasetError, ValueError):
    """A recording cannot be imported as it is (the message names the file and the fix)."""


class LazyFrames:
    """Frames read on demand, a block at a time: ``frames[a:b]`` is an array, time first.

    The importers give long recordings' depth, colour and clouds as these, so that an
    episode is never held in memory whole (:func:`~lift3d_rl.data.recordings.import_episodes`
    reads it block by block). ``np.asarray(frames)`` reads every frame.

    Args:
        length: the number of frames.
        read: ``read(start, stop)`` -> the frames ``start:stop`` as one array.
        frame_shape: the shape of one frame, when known before reading (else ``()``).

    Examples:
        >>> f = LazyFrames(5, lambda a, b: np.arange(a, b))
        >>> f.shape, f[1:3].tolist(), int(f[-1]), len(f)
        ((5,), [1, 2], 4, 5)
    """

    def __init__(self, length: int, read: Callable[[int, int], np.ndarray], *,
                 frame_shape: tuple[int, ...] = ()) -> None:
        self.length = int(length)
        self._read = read
        self.shape = (self.length, *frame_shape)

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, index: int | slice) -> np.ndarray:
        if isinstance(index, (int, np.integer)):  # one frame, as an array's [t] gives it
            t = int(index) + (self.length if index < 0 else 0)
            if not 0 <= t < self.length:
                raise IndexError(f"frame {int(index)} of {self.length}")
            return self._read(t, t + 1)[0]
        if not isinstance(index, slice) or index.step not in (None, 1):
            raise TypeError(f"LazyFrames reads one frame [t] or contiguous slices [a:b]; "
                            f"got {index!r}")
        start, stop, _ = index.indices(self.length)
        return self._read(start, max(start, stop))

    def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
        out = self._read(0, self.length)
        return out if dtype is None else out.astype(dtype)


# An array or LazyFrames (typed as Any until every consumer of RecordedEpisode, the LeRobot
# exporter among them, takes LazyFrames: they read them with np.asarray or slices).
Frames = Any


@dataclass
class RecordedEpisode:
    """One recorded episode as an importer reads it (numpy, time first).

    Attributes:
        index: the episode's id in the source dataset.
        source: the file(s) it came from (named in error messages).
        action: ``(T, A)`` recorded actions.
        state: ``(T, S)`` robot state (proprioception), or None.
        depth: ``{camera name: (T, H, W)}`` depth as stored (units: the calibration's), an
            array or :class:`LazyFrames`.
        rgb: ``{camera name: (T, H, W, 3)}`` uint8, optional (array or :class:`LazyFrames`).
        point_cloud: ``(T, P, 3 or 6)`` clouds already made (DP3 zarr), used when no depth
            (array or :class:`LazyFrames`).
        point_rgb: ``(T, P, 3)`` float32 colour in ``[0, 1]`` of each point of
            ``point_cloud`` (DP3's 6-channel clouds; array or :class:`LazyFrames`), or None:
            no colour recorded.
        task: the task text.
    """

    index: int
    source: str
    action: np.ndarray
    state: np.ndarray | None = None
    depth: dict[str, Frames] = field(default_factory=dict)
    rgb: dict[str, Frames] = field(default_factory=dict)
    point_cloud: Frames | None = None
    point_rgb: Frames | None = None
    task: str = ""

    @property
    def length(self) -> int:
        return int(self.action.shape[0])


@dataclass
class ImportSettings:
    """How recordings become a dataset (shared by every importer's command line).

    Attributes:
        num_points: points per cloud after FPS.
        crop_low, crop_high: world-frame crop box (metres; the calibration's frame), or
            None: no crop (only invalid and out-of-range depth is dropped).
        actions: the recorded action columns
            (:class:`~lift3d_rl.data.recordings.actions.ActionLayout`).
        normalization: action normalisation the stats define (``zscore``, ``minmax``,
            ``none``); rotation columns are never rescaled.
        val_episodes: episodes held out for validation (seeded choice), or None for
            ``val_fraction``.
        val_fraction: fraction held out when ``val_episodes`` is None (at least one of two
            or more episodes).
        val_episode_ids: hold out exactly these source episodes (overrides both).
        seed: seeds the held-out choice.
        store_depth: also keep the metric depth ``(T, H, W)`` of the first camera.
        store_pixels: also keep the RGB frames ``(T, H, W, 3)`` uint8 of the first camera
            (DP3 zarr: ``data/img``) as ``pixels``.
        task: dataset name (default: the first episode's task text, else the source name).
        fps_method: :data:`~lift3d_rl.envs.transforms.FPS_METHODS` entry.
    """

    num_points: int = 1024
    crop_low: list[float] | None = None
    crop_high: list[float] | None = None
    actions: ActionLayout = field(default_factory=ActionLayout)
    normalization: str = "zscore"
    val_episodes: int | None = None
    val_fraction: float = 0.1
    val_episode_ids: list[int] | None = None
    seed: int = 0
    store_depth: bool = False
    store_pixels: bool = False
    task: str | None = None
    fps_method: str = "bucket"



def check_episode(ep: RecordedEpisode, calibration: CameraRig | None,
                   layout: ActionLayout, cal_file: str | None) -> None:
    """Every problem of one episode, raised before anything is written."""
    where = f"episode {ep.index} ({ep.source})"
    if ep.action.ndim != 2 or ep.length == 0:
        raise RecordingError(f"{where}: actions must be (T, A) with T >= 1; got "
                             f"{ep.action.shape}")
    lengths = {"action": ep.length}
    if ep.state is not None:
        lengths["state"] = int(ep.state.shape[0])
    for name, arr in {**ep.depth, **{f"{k} rgb": v for k, v in ep.rgb.items()}}.items():
        lengths[f"{name} frames" if " rgb" not in name else name] = int(arr.shape[0])
    if ep.point_cloud is not None:
        lengths["point_cloud"] = int(ep.point_cloud.shape[0])
    if ep.point_rgb is not None:
        if ep.point_cloud is None or ep.point_rgb.shape != ep.point_cloud.shape[:-1] + (3,):
            raise RecordingError(
                f"{where}: point colours {tuple(ep.point_rgb.shape)} do not match its "
                f"points {None if ep.point_cloud is None else tuple(ep.point_cloud.shape)}; "
                "each point needs one (r, g, b)")
    if len(set(lengths.values())) > 1:
        raise RecordingError(
            f"{where}: its streams disagree in length ({', '.join(f'{k} {v}' for k, v in lengths.items())}); "  # noqa: E501
            "every frame needs its action and state: re-export the episode, or drop it")
    bad = np.flatnonzero(~np.isfinite(np.asarray(ep.action, dtype=np.float64)).all(1))
    if bad.size:
        raise RecordingError(f"{where}: NaN/inf actions at frames {bad[:5].tolist()}"
                             f"{' ...' if bad.size > 5 else ''}; repair or drop those frames "
                             "before importing (nothing was written)")
    if ep.state is not None and not np.isfinite(ep.state).all():
        raise RecordingError(f"{where}: NaN/inf robot state; repair it before importing")
    try:
        layout.check(ep.action, source=where)
    except ValueError as err:
        raise RecordingError(str(err)) from None
    if ep.point_cloud is None:
        if calibration is None:
            raise RecordingError(f"{where}: depth needs a calibration file (--calibration)")
        missing = [c.name for c in calibration.cameras if c.name not in ep.depth]
        if missing:
            raise RecordingError(
                f"{where}: no depth for camera(s) {missing} of {cal_file or 'the calibration'} "
                f"(recorded: {sorted(ep.depth)}); set each camera's `key` to its dataset feature")
        for cal in calibration.cameras:
            check_depth_units(ep.depth[cal.name][: min(ep.length, 8)], cal, source=where,
                              calibration_file=cal_file)

