"""Which output directories a dataset may be written to: nothing of the user's is destroyed.

An importer's ``--out`` (or a stream's path) may not be, contain or lie inside the
recording it reads, and ``--overwrite`` replaces only an empty directory or a dataset that
:func:`~lift3d_rl.data.storage.write_dataset` wrote (:func:`is_our_dataset`): never a
recording, a run, or anyone's other files.
"""

from __future__ import annotations

import json
import os
from collections.abc import Collection
from pathlib import Path

from lift3d_rl.data.storage import FORMAT_VERSION, METADATA_FILE, DatasetError

__all__ = ["check_output_dir", "is_our_dataset"]


def is_our_dataset(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a directory written by
    :func:`~lift3d_rl.data.storage.write_dataset`: its ``metadata.json`` is a JSON object
    with our integer ``format_version`` and a ``files`` checksum table.

    Only such a directory may be replaced when asked to (``--overwrite``); anything else at
    an output path (a recording, a thesis, a run) is never deleted.
    """
    path = Path(path)
    try:
        meta = json.loads((path / METADATA_FILE).read_text())
    except (OSError, ValueError):
        return False
    return (isinstance(meta, dict) and isinstance(meta.get("format_version"), int)
            and 1 <= meta["format_version"] <= FORMAT_VERSION
            and isinstance(meta.get("files"), dict))


def check_output_dir(dst: str | os.PathLike, *, sources: Collection[str | os.PathLike] = (),
                     overwrite: bool = False, option: str = "--out") -> None:
    """Refuse an output directory whose writing would destroy something of the user's.

    Args:
        dst: the dataset directory about to be written.
        sources: what is read to make it (a recording): ``dst`` may be neither one of them,
            nor inside one, nor contain one (symlinks resolved).
        overwrite: whether an existing ``dst`` may be replaced: only an (empty directory or)
            dataset of ours (:func:`is_our_dataset`) ever is.
        option: the option that names ``dst`` (for the messages).

    Raises:
        DatasetError: ``dst`` overlaps a source, is a link or a file, or is a non-empty
            directory that is not one of our datasets.
        FileExistsError: ``dst`` exists and ``overwrite`` is false.
    """
    dst = Path(dst)
    target = dst.resolve()
    for src in sources:
        s = Path(src).resolve()
        if target == s or s in target.parents or target in s.parents:
            how = ("is" if target == s else "is inside" if s in target.parents
                   else "contains")
            raise DatasetError(
                f"{option} {dst} {how} the recording being imported ({s}): writing there "
                f"would replace the recording. Pick an {option} outside it (nothing was written)")
    if not dst.exists() and not dst.is_symlink():
        return
    if not overwrite:
        raise FileExistsError(f"{dst} already exists; pass --overwrite to replace it (or pick "
                              f"another {option})")
    if dst.is_symlink() or not dst.is_dir():
        kind = "a symbolic link" if dst.is_symlink() else "a file"
        raise DatasetError(f"{option} {dst} is {kind}, not a dataset directory; --overwrite "
                           f"replaces only a dataset written by lift3d_rl. Pick another "
                           f"{option} (nothing was deleted)")
    if not is_our_dataset(dst) and any(dst.iterdir()):
        raise DatasetError(
            f"{option} {dst} is a non-empty directory that is not a dataset written by "
            f"lift3d_rl (no {METADATA_FILE} of format version <= {FORMAT_VERSION}); "
            f"--overwrite replaces only such a dataset, never other files. Pick another "
            f"{option}, or empty that directory yourself (nothing was deleted)")
