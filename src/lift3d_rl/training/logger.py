"""Loggers: the run's ``metrics.csv`` always, wandb through ``torchrl.record.loggers``.

Whatever the backend, :class:`MetricsCSV` writes the run directory's ``metrics.csv``
(one row per logged epoch, one column per metric name, with a header), which the plot,
``recipes/summarize.py`` and the tests read. ``logger.backend=csv`` is that file alone
(TorchRL's ``CSVLogger`` would add one header-less file per metric under ``logs/``, a
second copy of the same numbers); ``wandb`` adds a wandb run (offline without
credentials) named ``<task>-<camera>-<method>-s<seed>`` with the resolved config, the
scalars, and the pictures (:func:`log_media`: success-curve plot, evaluation videos, a
3D point-cloud sample per evaluation).
"""

from __future__ import annotations

import csv
import math
import netrc
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from lift3d_rl import metrics as M
from lift3d_rl.atomic import atomic_path
from lift3d_rl.config import LoggerConfig
from lift3d_rl.viz import height_colours

BACKENDS = ("csv", "wandb", "none")


def wandb_mode() -> str:
    """``"online"`` when wandb credentials are configured, else ``"offline"``.

    Credentials: ``WANDB_API_KEY`` or an ``api.wandb.ai`` entry in ``~/.netrc``. An
    explicit ``WANDB_MODE`` in the environment wins.
    """
    if os.environ.get("WANDB_MODE"):
        return os.environ["WANDB_MODE"]
    if os.environ.get("WANDB_API_KEY"):
        return "online"
    try:
        rc = netrc.netrc(os.environ.get("NETRC"))  # None -> ~/.netrc
        if any("wandb" in host for host in rc.hosts):
            return "online"
    except (FileNotFoundError, netrc.NetrcParseError, OSError):
        pass
    return "offline"


def run_name(cfg: Any) -> str:
    """``<task>-<camera>-<method>-s<seed>`` (e.g. ``assembly-corner2-pointnet-s0``).

    The method is ``policy.method`` (method presets set it), else the encoder's name;
    configs without an env or a policy (stage 1) use ``logger.exp_name`` and the backbone.
    """
    def text(v: Any) -> str:
        return "+".join(map(str, v)) if isinstance(v, list | tuple) else str(v)

    parts: list[str] = []
    env, policy = getattr(cfg, "env", None), getattr(cfg, "policy", None)
    if env is not None:
        parts += [text(env.task), text(env.camera)]
    if policy is not None:
        parts.append(policy.method or policy.encoder.name)
    else:
        parts.append(cfg.logger.exp_name)
        backbone = getattr(getattr(cfg, "mae", None), "backbone", None)
        if backbone:
            parts.append(str(backbone))
    parts.append(f"s{cfg.seed}")
    return "-".join(p for p in parts if p and p != "None")


def make_logger(cfg: LoggerConfig, run_dir: str | os.PathLike,
                run_id: str | None = None, *, config: Mapping[str, Any] | None = None,
                name: str | None = None) -> Any | None:
    """A torchrl logger for ``cfg.backend`` writing under ``run_dir``, or ``None``.

    ``csv`` and ``none`` return ``None``: the loop's ``metrics.csv`` is the CSV log.
    wandb runs offline (files under ``run_dir/wandb``) unless credentials are configured;
    the mode is passed to ``wandb.init`` directly, so ``WANDB_MODE`` is not changed for
    the rest of the process (``WandbLogger(offline=True)`` would set it globally).

    Args:
        cfg: ``backend`` ("csv" | "wandb" | "none"), ``project``, ``exp_name`` (the wandb
            group, so a sweep's runs sit together).
        run_dir: the run directory (wandb files go to ``run_dir/wandb``).
        run_id: wandb run id to continue (a resumed run logs into the same wandb run).
        config: the resolved run config, stored as the wandb run's config (filter runs by
            ``env.task``, ``env.camera``, ``policy.method``, ``seed``, ...).
        name: the wandb run's display name (default ``cfg.exp_name``; see :func:`run_name`).

    Raises:
        ValueError: for an unknown backend (lists the valid ones).
    """
    if cfg.backend not in BACKENDS:
        raise ValueError(f"unknown logger.backend {cfg.backend!r}; expected one of {BACKENDS}")
    run_dir = Path(run_dir)
    if cfg.backend in ("none", "csv"):
        return None
    from torchrl.record.loggers import WandbLogger

    return WandbLogger(exp_name=name or cfg.exp_name, offline=False, save_dir=str(run_dir),
                       project=cfg.project, id=run_id, mode=wandb_mode(),
                       log_env_packages=False, group=cfg.exp_name,
                       settings=wandb_settings(),
                       config=dict(config) if config is not None else None)


def point_cloud_colours(points: np.ndarray) -> np.ndarray:
    """``(N, 3)`` uint8 colours of a cloud by height (z), blue (low) to yellow (high)."""
    return height_colours(np.asarray(points, dtype=np.float32)[:, 2])


def _wandb_value(value: Any) -> Any:
    """A wandb media object for ``value``; ``None`` for what has no wandb form."""
    import wandb

    if isinstance(value, np.ndarray | torch.Tensor):
        pts = np.asarray(value.detach().cpu() if isinstance(value, torch.Tensor) else value,
                         dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] not in (3, 6):
            raise ValueError(f"a point-cloud picture is (N, 3) or (N, 6); got {pts.shape}")
        if pts.shape[1] == 3:  # colour by height, wandb's xyzrgb layout
            pts = np.concatenate([pts, point_cloud_colours(pts)], axis=1)
        return wandb.Object3D(pts)
    path = Path(value)
    if not path.is_file():
        return None
    if path.suffix.lower() in (".png", ".jpg", ".jpeg"):
        return wandb.Image(str(path))
    if path.suffix.lower() in (".mp4", ".gif", ".webm"):
        return wandb.Video(str(path), format=path.suffix[1:].lower())
    return None


def log_media(logger: Any | None, media: Mapping[str, Any], step: int) -> None:
    """Log pictures at ``step`` when the logger shows them (wandb); else a no-op.

    Args:
        logger: a :func:`make_logger` logger (or ``None``).
        media: ``{name: value}``; a value is a point cloud (``(N, 3)`` array or tensor,
            coloured by height; ``(N, 6)`` xyz + rgb 0-255) -> ``wandb.Object3D``, or the
            path of a PNG/JPEG (``wandb.Image``) or MP4/GIF (``wandb.Video``). Missing
            files are skipped.
    """
    from torchrl.record.loggers import WandbLogger

    if not media or not isinstance(logger, WandbLogger):
        return
    payload = {k: v for k, v in ((k, _wandb_value(v)) for k, v in media.items())
               if v is not None}
    if payload:
        logger.log_metrics(payload, step=step)


def wandb_settings() -> Any:
    """``wandb.Settings(quiet=True)``: no per-run banner and summary table on the console
    (the loop prints its own summary lines)."""
    import wandb

    return wandb.Settings(quiet=True)


def log_metrics(logger: Any | None, values: Mapping[str, float], step: int) -> None:
    """Log the finite scalars of ``values`` at ``step`` (no-op without a logger), in one
    call where the logger takes several at once (one wandb history row per epoch)."""
    if logger is None:
        return
    scalars = {name: float(value) for name, value in values.items()
               if isinstance(value, int | float) and math.isfinite(value)}
    logger.log_metrics(scalars, step=step)  # torchrl's Logger (one log_scalar each by default)


class MetricsCSV:
    """``metrics.csv``: columns ``epoch, step`` + the objective's metric names.

    The whole file is rewritten (temp file + rename) on every row so a crash never
    leaves a half-written line; rows are also kept in memory (``rows``) for the plot
    and for resumption.

    Args:
        path: the CSV file.
        rows: rows already written (a resumed run).
        columns: column names (default ``epoch, step`` + :data:`metrics.ALL_METRICS`).
    """

    def __init__(self, path: str | os.PathLike, rows: list[dict[str, Any]] | None = None,
                 columns: tuple[str, ...] | None = None) -> None:
        self.path = Path(path)
        self.rows: list[dict[str, Any]] = [dict(r) for r in rows or []]
        self.columns = columns or (M.EPOCH, M.STEP, *M.ALL_METRICS)

    def append(self, row: Mapping[str, Any]) -> None:
        unknown = set(row) - set(self.columns)
        if unknown:
            raise ValueError(f"unknown metric names {sorted(unknown)}; add them to metrics.py")
        self.rows.append(dict(row))
        self.write()

    def write(self) -> None:
        with atomic_path(self.path) as tmp, open(tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=self.columns, restval="")
            writer.writeheader()
            writer.writerows(self.rows)


def read_metrics_csv(path: str | os.PathLike) -> list[dict[str, float]]:
    """Rows of a ``metrics.csv`` with empty cells dropped and numbers parsed."""
    with open(path, newline="") as f:
        return [{k: float(v) for k, v in row.items() if v != ""} for row in csv.DictReader(f)]


def close_logger(logger: Any | None) -> None:
    """Finish a wandb run (flushes its files); a no-op for ``None``."""
    experiment = getattr(logger, "experiment", None)
    if experiment is not None and hasattr(experiment, "finish"):
        experiment.finish()
