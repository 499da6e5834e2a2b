"""Loggers through ``torchrl.record.loggers``: CSV, wandb (offline without credentials), none.

Independently of the backend, :class:`MetricsCSV` writes the run directory's
``metrics.csv`` (one row per logged epoch, one column per metric name), which the plot
and the tests read.
"""

from __future__ import annotations

import csv
import math
import netrc
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from lift3d_rl.atomic import atomic_path
from lift3d_rl.config import LoggerConfig
from lift3d_rl.training import metrics as M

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


def make_logger(cfg: LoggerConfig, run_dir: str | os.PathLike,
                run_id: str | None = None) -> Any | None:
    """A torchrl logger for ``cfg.backend`` writing under ``run_dir``, or ``None``.

    wandb runs offline (files under ``run_dir/wandb``) unless credentials are configured;
    the mode is passed to ``wandb.init`` directly, so ``WANDB_MODE`` is not changed for
    the rest of the process (``WandbLogger(offline=True)`` would set it globally).

    Args:
        cfg: ``backend`` ("csv" | "wandb" | "none"), ``project``, ``exp_name``.
        run_dir: the run directory (CSV scalars go to ``run_dir/logs``, wandb files to
            ``run_dir/wandb``).
        run_id: wandb run id to continue (a resumed run logs into the same wandb run).

    Raises:
        ValueError: for an unknown backend (lists the valid ones).
    """
    if cfg.backend not in BACKENDS:
        raise ValueError(f"unknown logger.backend {cfg.backend!r}; expected one of {BACKENDS}")
    run_dir = Path(run_dir)
    if cfg.backend == "none":
        return None
    if cfg.backend == "csv":
        from torchrl.record.loggers import CSVLogger

        return CSVLogger(exp_name=cfg.exp_name, log_dir=str(run_dir / "logs"))
    from torchrl.record.loggers import WandbLogger

    return WandbLogger(exp_name=cfg.exp_name, offline=False, save_dir=str(run_dir),
                       project=cfg.project, id=run_id, mode=wandb_mode(),
                       log_env_packages=False)


def log_metrics(logger: Any | None, values: Mapping[str, float], step: int) -> None:
    """Log the finite scalars of ``values`` at ``step`` (no-op without a logger)."""
    if logger is None:
        return
    for name, value in values.items():
        if isinstance(value, int | float) and math.isfinite(value):
            logger.log_scalar(name, float(value), step=step)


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
