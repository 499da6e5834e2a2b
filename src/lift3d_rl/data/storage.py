"""On-disk layout of demonstration datasets: memory-mapped TensorDicts + metadata.

A dataset is one directory per (suite, task, camera, point count, image size)::

    <root>/[<suite>/]<task>_<camera>_<num_points>pts_<image_size>px/
        metadata.json          # task, camera, seeds per split, counts, settings, specs,
                               # checksums
        train/                 # TensorDict.memmap() directory, batch_size [T_total]
        val/                   # same layout (absent when val_episodes == 0)

(MetaWorld datasets sit directly under ``<root>``, other suites in ``<root>/<suite>/``:
MetaWorld and Adroit both have a ``hammer``.) The metadata records the env's action and
robot-state specs (``specs``), and loading with the specs of the env/policy to train
checks them (:func:`check_specs`).

Everything is written into a hidden temporary sibling directory and renamed into place
only once every file and the metadata (``"complete": true``) are on disk, so an
interrupted collection never leaves a directory that loads. No pickles: tensors are raw
``.memmap`` files described by tensordict's ``meta.json``, and the metadata is JSON.

Which output directories may be written, or replaced, is
:mod:`lift3d_rl.data.storage_guard`'s to say.

Full disks: the free space is checked before anything is written (the split sizes plus a
margin), and the tensor files are filled with ordinary ``write`` calls rather than
through memory maps, so a disk that fills up anyway raises one
:class:`~lift3d_rl.disk.DiskFullError` (a write through a memory map would kill the
process with SIGBUS) and the temporary directory is removed.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import uuid
from collections.abc import Collection, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
from tensordict import MemoryMappedTensor, TensorDict, TensorDictBase

from lift3d_rl.config import DataConfig, EnvConfig
from lift3d_rl.data.signature import (
    collect_command,
    data_signature,
    env_signature,
    field_default,
    jsonable,
)
from lift3d_rl.disk import check_free_space, disk_full_guard

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

__all__ = [
    "FORMAT_VERSION", "METADATA_FILE", "REMAKE_ADVICE", "SPLITS", "DatasetCorruptedError",
    "DatasetError", "DatasetMismatchError", "DatasetNotFoundError", "check_dataset",
    "check_specs", "collect_command", "data_signature", "env_signature", "is_complete",
    "read_metadata", "remake_advice", "reuse_complete", "verify_files", "write_dataset",
]

log = logging.getLogger(__name__)

FORMAT_VERSION = 2
# What each format version changed (named in the error for an older dataset).
FORMAT_CHANGES = {
    2: "the simulator's state vector is stored as 'privileged_state' (was 'observation')",
}
METADATA_FILE = "metadata.json"
SPLITS = ("train", "val")
_TMP_MARK = ".tmp-"


class DatasetError(RuntimeError):
    """Base class of every demonstration-dataset error."""


class DatasetNotFoundError(DatasetError, FileNotFoundError):
    """No dataset directory for the requested configuration."""


class DatasetCorruptedError(DatasetError):
    """The directory exists but is incomplete, unreadable or fails its checksums."""


class DatasetMismatchError(DatasetError):
    """The dataset was collected with settings other than the requested ones."""


def _data_files(root: Path) -> list[Path]:
    return sorted(
        p
        for p in root.rglob("*")
        if p.is_file() and p.relative_to(root).as_posix() != METADATA_FILE
    )


def _file_sizes(root: Path) -> dict[str, int]:
    """``{relative posix path: size in bytes}`` of every file under ``root`` but the metadata."""
    return {p.relative_to(root).as_posix(): p.stat().st_size for p in _data_files(root)}


def _hash_files(root: Path) -> dict[str, str]:
    """``{relative posix path: sha256}`` of every file under ``root`` but the metadata."""
    out = {}
    for path in _data_files(root):
        digest = hashlib.sha256()
        with path.open("rb") as f:
            for chunk in iter(lambda: f.read(1 << 22), b""):
                digest.update(chunk)
        out[path.relative_to(root).as_posix()] = digest.hexdigest()
    return out


def _remove_stale_tmp_dirs(path: Path) -> None:
    """Delete temporary dirs of ``path`` left by collections whose process is gone."""
    for tmp in path.parent.glob(f".{path.name}{_TMP_MARK}*"):
        pid_text = tmp.name.rsplit(_TMP_MARK, 1)[-1].split("-", 1)[0]
        if pid_text.isdigit() and int(pid_text) != os.getpid() and _pid_alive(int(pid_text)):
            continue
        shutil.rmtree(tmp, ignore_errors=True)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def split_nbytes(td: TensorDictBase) -> int:
    """Bytes of every tensor in ``td`` (what its ``.memmap`` files take on disk)."""
    return sum(v.numel() * v.element_size() for v in td.values(True, True)
               if isinstance(v, torch.Tensor))


def _write_split(td: TensorDictBase, prefix: Path) -> None:
    """Write ``td`` in tensordict's memmap layout without writing through a memory map.

    ``memmap_like`` lays out the directory (``meta.json`` files and sparse ``.memmap``
    files of the right sizes); the bytes then go in with plain writes and an ``fsync``,
    so a full disk raises ``ENOSPC`` here instead of SIGBUS on a page fault.
    """
    like = td.memmap_like(prefix=prefix, num_threads=0)
    files = [(key, Path(v.filename)) for key, v in like.items(True, True)
             if isinstance(v, MemoryMappedTensor)]
    del like  # unmap before writing: nothing of the sparse files was touched
    for key, filename in files:
        flat = td.get(key).detach().cpu().contiguous().reshape(-1)
        with open(filename, "r+b") as f:
            f.write(flat.view(torch.uint8).numpy().data)
            f.flush()
            os.fsync(f.fileno())


def write_dataset(
    path: str | os.PathLike, splits: Mapping[str, TensorDictBase], metadata: Mapping[str, Any],
    *, option: str = "data.root",
) -> Path:
    """Write splits + metadata atomically: temp directory first, then rename.

    Args:
        path: final dataset directory (replaced if it exists).
        splits: ``{"train": td, "val": td}``; each td has batch_size ``[T_total]``.
        metadata: JSON-serialisable description; ``files`` (sha256 per file),
            ``format_version`` and ``complete`` are added here.
        option: the option that moves ``path`` elsewhere (named by a full-disk error).

    Returns:
        ``path`` as a ``Path``.

    Raises:
        DiskFullError: less free space than the splits need plus a margin (checked before
            writing), or the disk filled up while writing (the temporary directory is
            removed; an existing dataset at ``path`` is left as it was).
    """
    path = Path(path)
    unknown = set(splits) - set(SPLITS)
    if unknown:
        raise ValueError(f"unknown split names {sorted(unknown)}; expected a subset of {SPLITS}")
    path.parent.mkdir(parents=True, exist_ok=True)
    _remove_stale_tmp_dirs(path)
    need = sum(split_nbytes(td) for td in splits.values())
    what = f"dataset {path.name}"
    check_free_space(path.parent, need, what=what, option=option)
    tmp = path.parent / f".{path.name}{_TMP_MARK}{os.getpid()}-{uuid.uuid4().hex[:8]}"
    kept = f"the existing {path} is unchanged" if path.exists() else "no dataset was created"
    try:
        with disk_full_guard(tmp, what=what, option=option, need=need, kept=kept):
            tmp.mkdir()
            for name in SPLITS:
                if name in splits:
                    _write_split(splits[name], tmp / name)
            meta = dict(metadata)
            meta.update(
                format_version=FORMAT_VERSION,
                files=_hash_files(tmp),
                file_sizes=_file_sizes(tmp),
                complete=True,
            )
            (tmp / METADATA_FILE).write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
        _replace_dir(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return path


def _replace_dir(src: Path, dst: Path) -> None:
    """Move ``src`` to ``dst``; an existing ``dst`` is moved aside first, then deleted."""
    if dst.exists():
        old = dst.parent / f".{dst.name}{_TMP_MARK}{os.getpid()}-old-{uuid.uuid4().hex[:8]}"
        os.replace(dst, old)
        os.replace(src, dst)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(src, dst)


REMAKE_ADVICE = ("make it again the way it was made (its collect command with overwrite=true, or "
           "its import command with --overwrite: either replaces only this dataset), or to "
           "another path to keep this copy")


def remake_advice(command: str) -> str:
    """What an error about a broken dataset that ``command`` makes tells the user to do.

    The collect and import commands rebuild an incomplete or damaged dataset of ours in
    place; the user is never told to delete anything (it may be their only copy).
    """
    return (f"make it again with: {command} (it rebuilds this dataset in place), or with "
            "another data.root to keep this copy")


def read_metadata(
    path: str | os.PathLike, *, command: str | None = None, what: str = "demonstration dataset",
    versions: Collection[int] = (FORMAT_VERSION,), redo: str | None = None,
) -> dict[str, Any]:
    """Read ``metadata.json`` of a complete dataset.

    Args:
        path: dataset directory.
        command: collect command quoted in error messages.
        what: what the dataset is, for error messages.
        versions: the format versions accepted (frame datasets, which hold no state
            vector, read versions 1 and 2).
        redo: what the errors tell the user to do (default: make it again with ``command``,
            which rebuilds it in place, or elsewhere to keep this copy; pass another for
            data that cannot be made again by a command). Never advise deleting it: it may
            be the only copy of someone's data.

    Raises:
        DatasetNotFoundError: ``path`` does not exist.
        DatasetCorruptedError: no/unreadable metadata, not marked complete, or another
            format version.
    """
    path = Path(path)
    if redo is None:
        redo = (remake_advice(command) if command else REMAKE_ADVICE)
    if not path.is_dir():
        hint = f"collect it with: {command}" if command else "collect it first"
        raise DatasetNotFoundError(f"no {what} at {path}; {hint}")
    try:
        meta = json.loads((path / METADATA_FILE).read_text())
    except FileNotFoundError as err:
        raise DatasetCorruptedError(f"{path} has no {METADATA_FILE} (incomplete); {redo}") from err
    except (OSError, ValueError) as err:
        raise DatasetCorruptedError(
            f"{path}/{METADATA_FILE} is unreadable ({err}); {redo}"
        ) from err
    if not isinstance(meta, dict) or meta.get("complete") is not True:
        raise DatasetCorruptedError(f"{path} is not marked complete; {redo}")
    found = meta.get("format_version")
    if found not in versions:
        since = [f"version {v}: {c}" for v, c in sorted(FORMAT_CHANGES.items())
                 if isinstance(found, int) and v > found and v <= FORMAT_VERSION]
        changes = f" ({'; '.join(since)})" if since else ""
        raise DatasetCorruptedError(
            f"{path} has format version {found!r}, this library reads {FORMAT_VERSION}"
            f"{changes}; {redo}"
        )
    return meta


def is_complete(path: str | os.PathLike) -> bool:
    """Whether ``path`` holds a dataset marked complete (metadata only, no checksums)."""
    try:
        read_metadata(path)
    except DatasetError:
        return False
    return True


def check_dataset(
    path: str | os.PathLike,
    env_cfg: EnvConfig,
    data_cfg: DataConfig,
    *,
    verify: bool = True,
) -> dict[str, Any]:
    """Check that ``path`` is complete, intact and matches the requested configs.

    Args:
        path: dataset directory.
        env_cfg: requested env settings (task, camera, point count, size, crop, ...).
        data_cfg: requested dataset settings (episode counts, seed starts, ...).
        verify: also recompute every file's sha256 against the metadata (file sizes
            are always checked).

    Returns:
        The metadata dict.

    Raises:
        DatasetNotFoundError: no dataset at ``path``.
        DatasetCorruptedError: a file fails its size or checksum.
        DatasetMismatchError: the dataset was made with other settings.
    """
    path = Path(path)
    command = collect_command(env_cfg, data_cfg)
    meta = read_metadata(path, command=command)
    diffs = _signature_diffs(meta.get("env", {}), env_signature(env_cfg), "env", EnvConfig)
    diffs += _signature_diffs(
        meta.get("data", {}), data_signature(data_cfg), "data", DataConfig
    )
    if diffs:
        raise DatasetMismatchError(
            f"dataset {path} was collected with other settings: {'; '.join(diffs)}. Either "
            "use the dataset's settings, or use a fresh data.root (the dataset is collected "
            f"there), or recollect it in place (replacing it): {command} overwrite=true"
        )
    verify_files(path, meta, verify=verify, redo=remake_advice(command))
    return meta


def reuse_complete(path: Path, env_cfg: EnvConfig, data_cfg: DataConfig, *, redo: str) -> bool:
    """Whether the dataset at ``path`` is complete and made with these configs (reuse it),
    or must be (re)built: missing, or incomplete/corrupted (logged, with ``redo``).

    Raises:
        DatasetMismatchError: a complete dataset with other settings is there (never
            overwritten without being asked).
    """
    if not path.exists():
        return False
    try:
        check_dataset(path, env_cfg, data_cfg, verify=False)
    except DatasetMismatchError:
        raise
    except DatasetError:
        log.warning("dataset %s is incomplete or corrupted; %s", path, redo)
        return False
    log.info("dataset %s is complete; reusing it", path)
    return True


def verify_files(
    path: str | os.PathLike, meta: Mapping[str, Any], *, verify: bool = True, redo: str = ""
) -> None:
    """Check the files under ``path`` against the sizes (and sha256) in ``meta``.

    Args:
        path: dataset directory written by :func:`write_dataset`.
        meta: its metadata (``file_sizes``, ``files``).
        verify: also recompute every checksum (sizes are always checked: torch maps a
            truncated file by silently re-extending it).
        redo: what the error message tells the user to do.

    Raises:
        DatasetCorruptedError: a file is missing, extra, or differs.
    """
    path = Path(path)
    checks: list[tuple[str, dict[str, Any], Any]] = [
        ("sizes", _file_sizes(path), meta.get("file_sizes", {}))]
    if verify:
        checks.append(("checksums", _hash_files(path), meta.get("files", {})))
    for what, actual, expected in checks:
        bad = sorted(k for k in set(actual) | set(expected) if actual.get(k) != expected.get(k))
        if bad:
            raise DatasetCorruptedError(
                f"{path} fails its file {what} ({len(bad)} files differ, e.g. {bad[:3]}); "
                f"{redo or REMAKE_ADVICE}"
            )


def _signature_diffs(
    stored: Mapping[str, Any], wanted: Mapping[str, Any], section: str,
    schema: type[DataclassInstance],
) -> list[str]:
    """Differences; a field a dataset predates counts as its default (e.g. ``env.suite``)."""
    return [
        f"{section}.{k}: dataset has {stored.get(k)!r}, requested {v!r}"
        for k, v in wanted.items()
        if stored.get(k, jsonable(field_default(schema, k))) != v
    ]


def check_specs(meta: Mapping[str, Any], specs: Any, path: str | os.PathLike) -> None:
    """Check that a dataset's recorded env specs match those of the env to train on.

    Args:
        meta: the dataset metadata (``specs`` written at collection/import time).
        specs: the :class:`~lift3d_rl.envs.EnvSpecs` of the env the policy is built for.
        path: the dataset directory (for the message).

    Raises:
        DatasetMismatchError: the action or robot-state shapes differ, or the dataset
            predates recorded specs (the message names the sizes and the fix).
    """
    stored = meta.get("specs")
    if stored is None:
        raise DatasetMismatchError(
            f"dataset {path} records no env specs (collected by an older lift3d_rl); "
            "collect it again with this lift3d_rl, to another data.root (this one is kept) "
            "or in place with overwrite=true (which replaces it)"
        )
    want, have = specs.to_dict(), stored
    diffs = [
        f"{name} shape: dataset {have[name]['shape']}, env {want[name]['shape']}"
        for name in ("action", "robot_state")
        if have.get(name, {}).get("shape") != want[name]["shape"]
    ]
    if diffs:
        raise DatasetMismatchError(
            f"dataset {path} does not fit the env the policy is built for ({'; '.join(diffs)}); "
            "the policy's action and state sizes come from the env's specs: train with the "
            "dataset's env settings (task, robot_state_indices) or recollect the dataset"
        )


def load_split_dir(path: str | os.PathLike, split: str) -> TensorDict:
    """Memory-map ``<path>/<split>`` (no checks; see :func:`check_dataset`)."""
    split_dir = Path(path) / split
    try:
        return TensorDict.load_memmap(split_dir)
    except Exception as err:  # tensordict raises various types on damaged dirs
        raise DatasetCorruptedError(
            f"cannot load split {split!r} from {split_dir} ({type(err).__name__}: {err}); "
            "the dataset is damaged: make it again (collect it with overwrite=true, or import "
            "it again with --overwrite)"
        ) from err
