"""Free-space checks before large writes, and one clear error when a disk fills up.

Writers call :func:`check_free_space` with the bytes they are about to write (plus a
margin) before they start, and wrap the write in :func:`disk_full_guard` so that a disk
that fills up anyway (another process writing, a quota) surfaces as one
:class:`DiskFullError` naming the directory, the sizes and the fix, instead of
``basic_ios::clear: iostream error`` or ``[Errno 28]`` from deep inside a library.

Examples:
    >>> check_free_space(".", 10 * MB, what="the dataset", option="data.root")
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
from collections.abc import Iterator
from pathlib import Path

__all__ = ["MB", "DiskFullError", "check_free_space", "disk_full_guard", "free_bytes"]

MB = 1 << 20
_FULL_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG})
# How torch.save reports a failed write (it does not keep the errno).
_FULL_MESSAGES = ("iostream error", "file write failed", "no space left", "disk quota")


class DiskFullError(OSError):
    """Not enough free space for a write (before it started, or while writing)."""


def existing_ancestor(path: str | os.PathLike) -> Path:
    """``path`` or its nearest ancestor that exists (where a new file would be created)."""
    p = Path(path).absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def free_bytes(path: str | os.PathLike) -> int:
    """Bytes available to this user on the filesystem that holds (or would hold) ``path``."""
    return shutil.disk_usage(existing_ancestor(path)).free


def _mb(n: float) -> str:
    return f"{n / MB:.1f} MB"


def check_free_space(path: str | os.PathLike, need: int, *, what: str, option: str,
                     margin: int = 8 * MB, margin_fraction: float = 0.01) -> None:
    """Raise unless ``need`` bytes plus a margin are free where ``path`` lives.

    Args:
        path: file or directory to be written (need not exist yet).
        need: bytes about to be written.
        what: what is written, for the message ("the dataset", "checkpoint last.pt").
        option: the config option that moves it elsewhere ("data.root", "run_dir").
        margin: fixed extra bytes (file-system blocks, metadata, temp files).
        margin_fraction: extra fraction of ``need``.

    Raises:
        DiskFullError: "need X MB (+ Y MB margin), Z MB free on <dir>".
    """
    extra = margin + int(need * margin_fraction)
    where = existing_ancestor(path)
    free = free_bytes(where)
    if need + extra > free:
        raise DiskFullError(
            errno.ENOSPC,
            f"not enough disk space for {what}: need {_mb(need)} (+ {_mb(extra)} margin), "
            f"{_mb(free)} free on {where}. Free some space or point {option} at another disk; "
            "nothing was written",
        )


def is_disk_full(err: BaseException, free: int | None = None, need: int | None = None) -> bool:
    """Whether ``err`` (an ``OSError`` or torch's ``RuntimeError``) means the disk is full.

    An ``OSError`` says so by its errno. torch's ``RuntimeError`` keeps only a message
    ("iostream error", "file write failed"); it counts when ``free < need`` (if known).
    """
    chain: list[BaseException] = []
    e: BaseException | None = err
    while e is not None and len(chain) < 8:  # torch's writer masks the first error on exit
        chain.append(e)
        e = e.__cause__ or e.__context__
    if any(isinstance(e, OSError) and e.errno in _FULL_ERRNOS for e in chain):
        return True
    if not any(m in str(e).lower() for e in chain for m in _FULL_MESSAGES):
        return False
    return free is None or need is None or free < need


@contextlib.contextmanager
def disk_full_guard(path: str | os.PathLike, *, what: str, option: str,
                    need: int | None = None, kept: str = "nothing was replaced") -> Iterator[None]:
    """Turn a full-disk failure inside the block into one :class:`DiskFullError`.

    Args:
        path: what the block writes (for the message).
        what: as in :func:`check_free_space`.
        option: as in :func:`check_free_space`.
        need: bytes the block writes, if known.
        kept: what is still intact (e.g. "the previous last.pt is intact").
    """
    try:
        yield
    except DiskFullError:
        raise
    except (OSError, RuntimeError) as err:
        where = existing_ancestor(Path(path).parent)
        free = free_bytes(where)
        if not is_disk_full(err, free, need):
            raise
        size = f" ({_mb(need)})" if need is not None else ""
        raise DiskFullError(
            errno.ENOSPC,
            f"the disk filled up while writing {what}{size} to {path}: {_mb(free)} "
            f"free on {where}. The partial output was removed and {kept}. Free some space or "
            f"point {option} at another disk ({type(err).__name__}: {err})",
        ) from err
