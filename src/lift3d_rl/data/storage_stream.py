"""Write a dataset block by block, with memory bounded by one block: :class:`StreamedDataset`.

:func:`~lift3d_rl.data.storage.write_dataset` takes whole splits in memory; an importer of
long recordings cannot hold them (a 480x640 episode of 2,000 frames is ~5 GB of depth).
:class:`StreamedDataset` takes each episode as a sequence of small TensorDict blocks and
appends their bytes to per-episode staging files inside the dataset's hidden temporary
directory; :meth:`StreamedDataset.finish` then lays out each split in tensordict's memmap
layout (``memmap_like`` of a zero-strided template: no memory) and fills its files by
copying the staged episodes in split order, 4 MB at a time. The result is the layout,
checksums and metadata :func:`~lift3d_rl.data.storage.write_dataset` writes, renamed into
place only when complete; on any error the temporary directory is removed and an existing
dataset at the path is left as it was. Free space is checked before every block, and a
disk that fills anyway raises one :class:`~lift3d_rl.disk.DiskFullError`.
"""

from __future__ import annotations

import json
import os
import shutil
import uuid
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import torch
from tensordict import MemoryMappedTensor, TensorDict, TensorDictBase

from lift3d_rl.data.storage import (
    _TMP_MARK,
    FORMAT_VERSION,
    METADATA_FILE,
    SPLITS,
    _file_sizes,
    _hash_files,
    _remove_stale_tmp_dirs,
    _replace_dir,
    split_nbytes,
)
from lift3d_rl.disk import check_free_space, disk_full_guard

__all__ = ["StreamedDataset"]

_COPY_BYTES = 4 << 20
Key = str | tuple[str, ...]


class StreamedDataset:
    """A dataset directory written episode by episode, block by block (a context manager).

    Args:
        path: the final dataset directory (replaced on :meth:`finish` if it exists; check
            first that it may be, with :func:`~lift3d_rl.data.storage_guard.check_output_dir`).
        option: the option that moves ``path`` elsewhere (named by full-disk errors).

    Examples:
        >>> import tempfile
        >>> root = Path(tempfile.mkdtemp())
        >>> with StreamedDataset(root / "ds") as out:
        ...     for t0 in (0, 2):
        ...         out.append(0, TensorDict({"x": torch.arange(t0, t0 + 2.0)}, [2]))
        ...     _ = out.finish({"train": [0]}, {"task": "demo"})
        >>> TensorDict.load_memmap(root / "ds" / "train").get("x").tolist()
        [0.0, 1.0, 2.0, 3.0]
    """

    def __init__(self, path: str | os.PathLike, *, option: str = "--out") -> None:
        self.path = Path(path)
        self.option = option
        self.lengths: dict[int, int] = {}
        self._spec: dict[Key, tuple[tuple[int, ...], torch.dtype]] | None = None
        self._done = False
        self.tmp = self.path.parent / (f".{self.path.name}{_TMP_MARK}{os.getpid()}-"
                                       f"{uuid.uuid4().hex[:8]}")
        self._staging = self.tmp / ".staging"
        self._what = f"dataset {self.path.name}"
        self._kept = (f"the existing {self.path} is unchanged" if self.path.exists()
                      else "no dataset was created")

    def __enter__(self) -> StreamedDataset:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        _remove_stale_tmp_dirs(self.path)
        self._staging.mkdir(parents=True)
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if not self._done:
            shutil.rmtree(self.tmp, ignore_errors=True)

    @property
    def keys_info(self) -> dict[str, dict[str, Any]]:
        """``{"a.b": {"shape": per-step shape, "dtype": "float32"}}`` of the stored keys."""
        return {".".join(k) if isinstance(k, tuple) else k:
                {"shape": list(shape), "dtype": str(dtype).removeprefix("torch.")}
                for k, (shape, dtype) in sorted((self._spec or {}).items(), key=lambda kv:
                                                str(kv[0]))}

    def _staged(self, episode: int, i: int) -> Path:
        return self._staging / str(episode) / f"{i}.bin"

    def append(self, episode: int, block: TensorDictBase) -> None:
        """Append ``block`` (batch ``[n]``, time first) to ``episode``'s steps.

        Every block of every episode must have the same keys, per-step shapes and dtypes.
        """
        spec = {k: (tuple(v.shape[1:]), v.dtype) for k, v in block.items(True, True)
                if isinstance(v, torch.Tensor)}
        if self._spec is None:
            self._spec = spec
        elif spec != self._spec:
            raise ValueError(f"episode {episode}: a block's keys, shapes or dtypes {spec} differ "
                             f"from the first block's {self._spec}")
        need = split_nbytes(block)
        check_free_space(self.tmp, need, what=self._what, option=self.option)
        (self._staging / str(episode)).mkdir(exist_ok=True)
        with disk_full_guard(self.tmp, what=self._what, option=self.option, need=need,
                             kept=self._kept):
            for i, key in enumerate(self._spec):
                flat = block.get(key).detach().cpu().contiguous().reshape(-1)
                with open(self._staged(episode, i), "ab") as f:
                    f.write(flat.view(torch.uint8).numpy().data)
        self.lengths[episode] = self.lengths.get(episode, 0) + int(block.batch_size[0])

    def finish(self, splits: Mapping[str, Sequence[int]], metadata: Mapping[str, Any]) -> Path:
        """Lay out the splits (``{"train": [episode, ...], ...}``, in order), add checksums,
        sizes, ``format_version`` and ``complete`` to ``metadata``, and rename into place."""
        unknown = set(splits) - set(SPLITS)
        if unknown or self._spec is None:
            raise ValueError(f"unknown split names {sorted(unknown)} (expected a subset of "
                             f"{SPLITS}), or nothing was appended")
        with disk_full_guard(self.tmp, what=self._what, option=self.option, kept=self._kept):
            for name, episodes in splits.items():
                self._write_split(name, episodes)
            shutil.rmtree(self._staging)
            meta = dict(metadata)
            meta.update(format_version=FORMAT_VERSION, files=_hash_files(self.tmp),
                        file_sizes=_file_sizes(self.tmp), complete=True)
            (self.tmp / METADATA_FILE).write_text(json.dumps(meta, indent=2, sort_keys=True)
                                                  + "\n")
        _replace_dir(self.tmp, self.path)
        self._done = True
        return self.path

    def _write_split(self, name: str, episodes: Sequence[int]) -> None:
        """One split's memmap layout, filled from the staged episodes (then removed)."""
        assert self._spec is not None
        n = sum(self.lengths[e] for e in episodes)
        template = TensorDict({}, batch_size=[n])
        for key, (shape, dtype) in self._spec.items():  # zero-strided: takes no memory
            template.set(key, torch.zeros((), dtype=dtype).expand(n, *shape))
        like = template.memmap_like(prefix=self.tmp / name, num_threads=0)
        files = [Path(like.get(key).filename) for key in self._spec
                 if isinstance(like.get(key), MemoryMappedTensor)]
        del like  # unmap before writing: plain writes, so a full disk is ENOSPC, not SIGBUS
        for i, filename in enumerate(files):
            with open(filename, "r+b") as f:
                for e in episodes:
                    staged = self._staged(e, i)
                    with open(staged, "rb") as g:
                        shutil.copyfileobj(g, f, _COPY_BYTES)
                    staged.unlink()
                f.flush()
                os.fsync(f.fileno())
