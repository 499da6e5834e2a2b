"""A loopback stand-in for the Hugging Face hub (tests, benchmarks, air-gapped dry runs).

:class:`StandInHub` is a small HTTP server on ``127.0.0.1`` that answers the requests
``huggingface_hub.hf_hub_download`` makes, the way huggingface.co answers them:

* ``HEAD``/``GET /{owner}/{name}/resolve/{revision}/{filename}``:

  - LFS files (weights): ``302`` to a CDN-like ``/_lfs/{sha256}`` URL on the same server,
    with ``X-Repo-Commit``, ``X-Linked-Etag`` (the sha256), ``X-Linked-Size`` and the
    pointer's ``ETag``; the client then downloads from the ``Location``;
  - small (non-LFS) files: ``200`` with ``ETag`` (git blob sha1), ``X-Repo-Commit``,
    ``Content-Length``;
  - unknown repo: ``401`` ``X-Error-Code: RepoNotFound``; unknown revision: ``404``
    ``RevisionNotFound``; unknown file: ``404`` ``EntryNotFound`` (with ``X-Repo-Commit``).

* ``GET /_lfs/{sha256}`` (with ``Range: bytes=N-`` resume) and ``GET /files/{name}`` (plain
  URLs, for ``torch.hub`` downloads).

Every request is recorded in :attr:`StandInHub.requests` (method, path, user agent), so a
test can assert that offline mode sent nothing. Point ``HF_ENDPOINT`` at :attr:`url`;
``huggingface_hub`` reads its ``HF_*`` variables once, at import, so set them before it
is imported, or call :func:`reload_hub_settings` after changing them.

Example::

    hub = StandInHub().start()
    hub.add_file("timm/vit_base_patch32_clip_224.openai", "model.safetensors", path)
    os.environ["HF_ENDPOINT"] = hub.url
    reload_hub_settings()
    ...
    hub.stop()
"""

from __future__ import annotations

import hashlib
import importlib
import re
import threading
from dataclasses import dataclass
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import unquote, urlsplit

_RESOLVE = re.compile(r"^/(?P<repo>[^/]+/[^/]+)/resolve/(?P<rev>[^/]+)/(?P<file>.+)$")
_CHUNK = 1 << 20


@dataclass(frozen=True)
class _File:
    path: Path
    size: int
    sha256: str
    lfs: bool


_Answer = tuple[int, dict[str, str], "_File | None"]


@dataclass(frozen=True)
class Request:
    """One request the stand-in received."""

    method: str
    path: str
    user_agent: str


def _git_blob_sha1(data: bytes) -> str:
    return hashlib.sha1(b"blob %d\0" % len(data) + data).hexdigest()


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(_CHUNK):
            digest.update(chunk)
    return digest.hexdigest()


def reload_hub_settings() -> None:
    """Make ``huggingface_hub`` re-read ``HF_ENDPOINT``, ``HF_HOME``, ``HF_HUB_OFFLINE``, ...

    The library reads these environment variables once, when ``huggingface_hub.constants``
    is imported; this re-executes that module (its users read ``constants.X`` at call time).
    """
    import huggingface_hub.constants

    importlib.reload(huggingface_hub.constants)


class StandInHub:
    """Serve files under hub repo ids on a loopback port (see the module docstring).

    Args:
        host: interface to bind (loopback only by default).
    """

    def __init__(self, host: str = "127.0.0.1") -> None:
        self._host = host
        self._repos: dict[str, dict[str, _File]] = {}
        self._blobs: dict[str, _File] = {}
        self._plain: dict[str, _File] = {}
        self._server: ThreadingHTTPServer | None = None
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self.requests: list[Request] = []

    # --- content ---------------------------------------------------------------------
    @staticmethod
    def commit(repo_id: str) -> str:
        """The (fixed) 40-hex commit of ``repo_id``'s ``main``."""
        return hashlib.sha1(repo_id.encode()).hexdigest()

    def add_file(self, repo_id: str, filename: str, path: str | Path, *, lfs: bool = True) -> None:
        """Serve the local file ``path`` as ``repo_id/filename`` (LFS-style by default)."""
        path = Path(path)
        entry = _File(path, path.stat().st_size, _sha256(path), lfs)
        self._repos.setdefault(repo_id, {})[filename] = entry
        self._blobs[entry.sha256] = entry

    def add_repo(self, repo_id: str) -> None:
        """Declare an (empty) repo: its missing files answer 404 EntryNotFound, not 401."""
        self._repos.setdefault(repo_id, {})

    def add_url(self, name: str, path: str | Path) -> str:
        """Serve ``path`` at a plain URL (``{url}/files/{name}``) and return that URL."""
        path = Path(path)
        self._plain[name] = _File(path, path.stat().st_size, _sha256(path), False)
        return f"{self.url}/files/{name}"

    # --- server ----------------------------------------------------------------------
    @property
    def url(self) -> str:
        """``http://127.0.0.1:PORT`` (what ``HF_ENDPOINT`` should be)."""
        if self._server is None:
            raise RuntimeError("StandInHub is not running; call start()")
        host, port = self._server.server_address[:2]
        return f"http://{host}:{port}"  # type: ignore[str-bytes-safe]  # AF_INET: a str host

    def start(self) -> StandInHub:
        """Start serving on a free port (idempotent)."""
        if self._server is None:
            self._server = ThreadingHTTPServer((self._host, 0), _handler(self))
            self._server.daemon_threads = True
            self._thread = threading.Thread(target=self._server.serve_forever, daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving and close the port: later requests get "connection refused"."""
        if self._server is not None:
            self._server.shutdown()
            self._server.server_close()
            if self._thread is not None:
                self._thread.join(timeout=5)
            self._server = self._thread = None

    def __enter__(self) -> StandInHub:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _record(self, request: Request) -> None:
        with self._lock:
            self.requests.append(request)

    # --- routing -----------------------------------------------------------------------
    def _resolve(self, repo: str, rev: str, filename: str) -> _Answer:
        """Status, headers and body file for a ``resolve`` request."""
        if repo not in self._repos:
            return 401, {"X-Error-Code": "RepoNotFound", "X-Error-Message": "no such repo"}, None
        commit = self.commit(repo)
        if rev not in ("main", commit):
            return 404, {"X-Error-Code": "RevisionNotFound", "X-Error-Message": "bad rev"}, None
        entry = self._repos[repo].get(filename)
        headers = {"X-Repo-Commit": commit}
        if entry is None:
            headers.update({"X-Error-Code": "EntryNotFound", "X-Error-Message": "Entry not found"})
            return 404, headers, None
        if entry.lfs:
            pointer = (
                f"version https://git-lfs.github.com/spec/v1\noid sha256:{entry.sha256}\n"
                f"size {entry.size}\n"
            ).encode()
            headers.update(
                {
                    "Location": f"{self.url}/_lfs/{entry.sha256}",
                    "ETag": f'"{_git_blob_sha1(pointer)}"',
                    "X-Linked-Etag": f'"{entry.sha256}"',
                    "X-Linked-Size": str(entry.size),
                }
            )
            return 302, headers, None
        headers["ETag"] = f'"{_git_blob_sha1(entry.path.read_bytes())}"'
        return 200, headers, entry


def _handler(hub: StandInHub) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.0"  # one request per connection: stop() really stops

        def log_message(self, format: str, *args: object) -> None:  # noqa: A002 - quiet
            return None

        def do_HEAD(self) -> None:  # noqa: N802 - http.server naming
            self._answer(body=False)

        def do_GET(self) -> None:  # noqa: N802
            self._answer(body=True)

        def _answer(self, body: bool) -> None:
            path = unquote(urlsplit(self.path).path)
            hub._record(Request(self.command, path, self.headers.get("User-Agent", "")))
            status, headers, entry = 404, {"X-Error-Code": "EntryNotFound"}, None
            if (m := _RESOLVE.match(path)) is not None:
                status, headers, entry = hub._resolve(m["repo"], m["rev"], m["file"])
            elif path.startswith("/_lfs/") and path[6:] in hub._blobs:
                status, headers, entry = 200, {}, hub._blobs[path[6:]]
            elif path.startswith("/files/") and path[7:] in hub._plain:
                status, headers, entry = 200, {}, hub._plain[path[7:]]
            self._send(status, headers, entry, body)

        def _send(
            self, status: int, headers: dict[str, str], entry: _File | None, body: bool
        ) -> None:
            start = 0
            rng = self.headers.get("Range", "")
            if entry is not None and status == 200 and (m := re.match(r"bytes=(\d+)-$", rng)):
                start = min(int(m[1]), entry.size)
                status = 206
                headers["Content-Range"] = f"bytes {start}-{entry.size - 1}/{entry.size}"
            length = entry.size - start if entry is not None else 0
            self.send_response(status)
            for key, value in headers.items():
                self.send_header(key, value)
            self.send_header("Content-Length", str(length))
            if entry is not None:
                self.send_header("Content-Type", "application/octet-stream")
                self.send_header("Accept-Ranges", "bytes")
            self.end_headers()
            if body and entry is not None:
                with open(entry.path, "rb") as f:
                    f.seek(start)
                    while chunk := f.read(_CHUNK):
                        self.wfile.write(chunk)

    return Handler
