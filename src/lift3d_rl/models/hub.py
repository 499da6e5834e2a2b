"""Pretrained-weight files from the Hugging Face hub (and one plain URL), cache first.

Every download goes through ``huggingface_hub.hf_hub_download`` (what timm itself uses), so
the usual variables apply as that library reads them, at import: ``HF_HOME`` /
``HF_HUB_CACHE`` (where the cache lives), ``HF_ENDPOINT`` (a mirror), ``HF_HUB_OFFLINE=1``
(never contact the hub), ``HF_TOKEN``. The cache is consulted first: a file that is
already there is used without any request, so a warm cache works offline and costs
nothing at build time. Missing files are downloaded once (hub file locks make concurrent
DDP ranks safe) and then reused.

When nothing works, :class:`WeightsUnavailableError` says which repo and files were tried,
why each failed (one line each, not the hub client's traceback) and the two ways out:
``policy.encoder.checkpoint=<file>`` or ``policy.encoder.pretrained=false``.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
from pathlib import Path

logger = logging.getLogger(__name__)

WAYS_OUT = (
    "policy.encoder.checkpoint=/path/to/weights  (a local file; no download)",
    "policy.encoder.pretrained=false  (random initialisation)",
)


class WeightsUnavailableError(RuntimeError):
    """Pretrained weights could not be found in the cache nor downloaded.

    Attributes:
        tried: ``(source, reason)`` for every file that was tried.
    """

    def __init__(self, message: str, tried: list[tuple[str, str]]) -> None:
        super().__init__(message)
        self.tried = tried


def _hub_settings() -> tuple[str, str, bool]:
    """``(endpoint, cache dir, offline)`` as ``huggingface_hub`` sees them now."""
    from huggingface_hub import constants

    return constants.ENDPOINT, constants.HF_HUB_CACHE, bool(constants.HF_HUB_OFFLINE)


def hub_offline() -> bool:
    """Whether ``HF_HUB_OFFLINE`` is set (as read by ``huggingface_hub``)."""
    return _hub_settings()[2]


def _root(err: BaseException) -> BaseException:
    """The innermost cause of an exception (e.g. the connection error under a hub error)."""
    while True:
        nxt = err.__cause__ or (None if err.__suppress_context__ else err.__context__)
        if nxt is None:
            return err
        err = nxt


def _short(err: BaseException, limit: int = 160) -> str:
    """``Type: first line`` of an exception, cut to ``limit`` characters."""
    lines = str(err).strip().splitlines()
    return f"{type(err).__name__}: {lines[0] if lines else ''}"[:limit]


def _reason(err: BaseException) -> str:
    """One line saying why a hub file could not be had."""
    from huggingface_hub import errors

    if isinstance(err, errors.LocalEntryNotFoundError):
        return f"not in the cache, and the hub could not be reached ({_short(_root(err))})"
    if isinstance(err, errors.GatedRepoError):
        return ("gated repo: accept its terms on the hub, then `hf auth login` (or set "
                "HF_TOKEN)")
    if isinstance(err, errors.RepositoryNotFoundError):
        return "repo not found (or private: `hf auth login`)"
    if isinstance(err, errors.EntryNotFoundError):
        return "no such file in the repo (404)"
    if isinstance(err, errors.HfHubHTTPError) and err.response is not None:
        return f"HTTP {err.response.status_code} from the hub"
    return _short(_root(err))


def unavailable(
    what: str, tried: list[tuple[str, str]], hints: Sequence[str] = ()
) -> WeightsUnavailableError:
    """Build the one error a user reads when weights cannot be had.

    Args:
        what: what was being loaded, e.g. ``"backbone 'clip_vit_b32' (timm ...openai)"``.
        tried: ``(source, reason)`` per file tried, in order.
        hints: extra ways out, listed before the two standard ones.
    """
    endpoint, cache, offline = _hub_settings()
    lines = [f"pretrained weights for {what} are not available:"]
    lines += [f"  - {source}: {reason}" for source, reason in tried]
    lines.append(
        f"  (hub {endpoint} [HF_ENDPOINT], cache {cache} [HF_HOME / HF_HUB_CACHE]"
        + (", HF_HUB_OFFLINE=1 is set" if offline else "")
        + ")"
    )
    lines.append("Ways out:")
    lines += [f"  {hint}" for hint in (*hints, *WAYS_OUT)]
    return WeightsUnavailableError("\n".join(lines), tried)


def hub_file(
    repo_id: str,
    filenames: Sequence[str],
    *,
    what: str,
    revision: str | None = None,
    hints: Sequence[str] = (),
) -> str:
    """Local path of the first of ``filenames`` in ``repo_id``: from the cache, else downloaded.

    The cache is tried for every name first (no request at all); then, unless
    ``HF_HUB_OFFLINE`` is set, the hub, name by name, skipping names the repo does not
    have (404) and stopping at the first error that would repeat (no network, repo not
    found, gated).

    Args:
        repo_id: ``owner/name`` on the hub.
        filenames: candidate files, in order of preference (e.g. ``model.safetensors``
            then ``pytorch_model.bin``).
        what: what is being loaded, for the error message.
        revision: branch, tag or commit (default ``main``).
        hints: extra ways out for the error message.

    Returns:
        The path of the file inside the hub cache (a symlink into ``blobs/``).

    Raises:
        WeightsUnavailableError: no candidate is cached and none could be downloaded.
    """
    from huggingface_hub import errors, hf_hub_download

    for filename in filenames:
        try:
            return hf_hub_download(repo_id, filename, revision=revision, local_files_only=True)
        except (errors.EntryNotFoundError, FileNotFoundError, ValueError):
            continue
    tried: list[tuple[str, str]] = []
    if hub_offline():
        tried = [(f"{repo_id}/{name}", "not in the cache (HF_HUB_OFFLINE=1)") for name in filenames]
        raise unavailable(what, tried, hints) from None
    for filename in filenames:
        try:
            path = hf_hub_download(repo_id, filename, revision=revision)
        except Exception as err:  # noqa: BLE001 - summarised into one error below
            tried.append((f"{repo_id}/{filename}", _reason(err)))
            missing_file = isinstance(err, errors.EntryNotFoundError) and not isinstance(
                err, (errors.LocalEntryNotFoundError, errors.RepositoryNotFoundError)
            )
            if not missing_file:
                break  # the next name would fail the same way (network, auth, repo)
            continue
        logger.info("downloaded %s/%s -> %s", repo_id, filename, path)
        return path
    raise unavailable(what, tried, hints) from None


def url_file(url: str, *, what: str, filename: str | None = None) -> str:
    """Local path of a plain-URL file in torch.hub's cache, downloaded once if missing.

    Used for weights that have a public copy outside the Hugging Face hub (R3M, hosted
    by TorchRL). The cache is ``$TORCH_HOME/hub/checkpoints`` (shared with
    ``torch.hub`` and TorchRL's ``R3MTransform``); ``HF_HUB_OFFLINE=1`` is honoured too:
    cache only, no request.

    Raises:
        WeightsUnavailableError: not cached and the download failed.
    """
    import torch.hub

    name = filename or os.path.basename(url)
    target = Path(torch.hub.get_dir()) / "checkpoints" / name
    if target.is_file():
        return str(target)
    if hub_offline():
        raise unavailable(what, [(url, f"not in the cache {target} (HF_HUB_OFFLINE=1)")]) from None
    target.parent.mkdir(parents=True, exist_ok=True)
    try:
        torch.hub.download_url_to_file(url, str(target), progress=True)  # temp file + rename
    except Exception as err:  # noqa: BLE001 - summarised into one error below
        raise unavailable(what, [(url, _short(err))]) from None
    return str(target)
