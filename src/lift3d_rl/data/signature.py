"""What identifies a demonstration dataset: its directory, its signature, the command
that makes it, and where its demonstrations come from.

The ground floor of :mod:`lift3d_rl.data`: the storage layer (:mod:`~lift3d_rl.data.storage`),
the sources (:mod:`~lift3d_rl.data.demos.collect`, :mod:`~lift3d_rl.data.demos.minari`) and the
dispatcher above them (:mod:`~lift3d_rl.data.demos.sources`) all read it, so none of them asks
another for a name or a command.
"""

from __future__ import annotations

import dataclasses
import re
import shlex
from pathlib import Path
from typing import TYPE_CHECKING, Any

from lift3d_rl.config import DataConfig, EnvConfig
from lift3d_rl.envs.suite import get_suite, resolve_env_config
from lift3d_rl.envs.transforms.fuse import camera_label

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

__all__ = [
    "SCRIPTED",
    "collect_command",
    "data_signature",
    "dataset_dir",
    "dataset_name",
    "demo_source",
    "download_command",
    "env_signature",
    "field_default",
    "import_command",
    "jsonable",
    "signature_overrides",
]

SCRIPTED = "scripted"
"""``data.source`` of demos rolled out by MetaWorld's scripted experts."""

# EnvConfig fields that do not change what a demo step stores.
_ENV_FIELDS_NOT_STORED = frozenset(
    {"device", "terminate_on_success", "render_rgb", "keep_depth"}  # store_* decide instead
)


_DATA_FIELDS_STORED = (
    "train_episodes",
    "val_episodes",
    "train_seed_start",
    "val_seed_start",
    "min_success_steps",
    "store_depth",
    "store_pixels",
    "source",
    "episode_steps",
)


def dataset_name(env_cfg: EnvConfig) -> str:
    """Directory name ``<task>_<camera>_<num_points>pts_<image_size>px``."""
    return (f"{env_cfg.task}_{camera_label(env_cfg.camera)}_{env_cfg.num_points}pts_"
            f"{env_cfg.image_size}px")  # several cameras (fused): corner+corner2


def dataset_dir(env_cfg: EnvConfig, data_cfg: DataConfig) -> Path:
    """Where the dataset for ``env_cfg`` lives under ``data_cfg.root``."""
    env_cfg = resolve_env_config(env_cfg)  # the suite's camera if None
    root = Path(data_cfg.root)
    if env_cfg.suite != field_default(EnvConfig, "suite"):
        root = root / env_cfg.suite
    return root / dataset_name(env_cfg)


def _override(value: Any) -> str:
    """A value as hydra's command-line grammar reads it (``true``, ``[1,2]``, ``null``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "null"
    if isinstance(value, list | tuple):
        return "[" + ",".join(_override(v) for v in value) + "]"
    if isinstance(value, str):
        return _hydra_string(value)
    return str(value)


def _hydra_string(text: str) -> str:
    """``text`` as one hydra value: as it is when plain, else single-quoted and escaped
    (non-ASCII letters, spaces, ``,`` ``=`` ``:`` ... are not allowed unquoted).

    Examples:
        >>> _hydra_string("data/demos"), _hydra_string("data/démos")
        ('data/demos', "'data/démos'")
    """
    if text and re.fullmatch(r"[A-Za-z0-9_./+-]+", text):
        return text
    escaped = re.sub(r"(\\*)'", lambda m: m.group(1) * 2 + "\\'", text)
    escaped = re.sub(r"(\\+)$", lambda m: m.group(1) * 2, escaped)
    return f"'{escaped}'"


def collect_command(env_cfg: EnvConfig, data_cfg: DataConfig) -> str:
    """The shell command that collects (or imports) exactly the dataset the two configs
    describe.

    Every field of the stored signature (:func:`env_signature`, :func:`data_signature`:
    crop box, state indices, seed starts, stored extras, ...) is spelled out, so running
    it yields a dataset that passes :func:`check_dataset` for these configs. Adroit
    datasets are imported from Minari (:func:`import_command`).
    """
    if env_cfg.suite == "adroit":
        return import_command(env_cfg, data_cfg)
    return "python recipes/collect_metaworld.py " + signature_overrides(env_cfg, data_cfg)


def signature_overrides(env_cfg: EnvConfig, data_cfg: DataConfig) -> str:
    """``env.<k>=<v> ... data.root=<root> data.<k>=<v> ...`` for every signature field,
    shell-quoted (the arguments of a collect or import command; ``env.suite`` is left to
    the recipe, which is per suite)."""
    sig = env_signature(env_cfg)
    first = [k for k in ("task", "camera", "num_points", "image_size") if k in sig]
    order = first + [k for k in sig if k not in first and k != "suite"]
    args = [f"env.{k}={_override(sig[k])}" for k in order]
    args.append(f"data.root={_override(str(data_cfg.root))}")
    args += [f"data.{k}={_override(v)}" for k, v in data_signature(data_cfg).items()]
    return " ".join(shlex.quote(a) for a in args)


def env_signature(env_cfg: EnvConfig) -> dict[str, Any]:
    """EnvConfig fields that determine the stored observations (JSON-friendly), with the
    suite's per-task defaults filled in (a ``None`` crop box is the suite's box)."""
    sig = dataclasses.asdict(resolve_env_config(env_cfg))
    skip = set(_ENV_FIELDS_NOT_STORED)
    if not sig.get("point_rgb", False):
        skip.add("fast_rgb")  # RGB style only matters for stored colours
    return {k: jsonable(v) for k, v in sorted(sig.items()) if k not in skip}


def data_signature(data_cfg: DataConfig) -> dict[str, Any]:
    """DataConfig fields that determine the dataset's content."""
    return {k: jsonable(getattr(data_cfg, k)) for k in _DATA_FIELDS_STORED}


def field_default(schema: type[DataclassInstance], name: str) -> Any:
    """The default of dataclass field ``name`` (what an older dataset's missing key meant)."""
    f = schema.__dataclass_fields__[name]
    return f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default


def jsonable(value: Any) -> Any:
    """``value`` as JSON stores it (tuples as lists, numpy floats as floats)."""
    if isinstance(value, tuple | list):
        return [jsonable(v) for v in value]
    if isinstance(value, float):
        return float(value)
    return value


def demo_source(env_cfg: EnvConfig, data_cfg: DataConfig) -> str:
    """``data.source``, else the suite's (``demos.source`` of ``envs/<suite>.yaml``), with
    ``{task}`` filled in: ``"scripted"`` or a Minari dataset id."""
    source = data_cfg.source or get_suite(env_cfg.suite).definition["demos"]["source"]
    return str(source).format(task=env_cfg.task)


def download_command(dataset_id: str) -> str:
    """The shell command that downloads a Minari dataset with minari's own client."""
    return f"minari download {dataset_id}"


def import_command(env_cfg: EnvConfig, data_cfg: DataConfig) -> str:
    """The shell commands that download and import exactly the dataset the configs describe."""
    return (
        f"{download_command(demo_source(env_cfg, data_cfg))} && "
        f"python recipes/import_adroit.py {signature_overrides(env_cfg, data_cfg)}"
    )
