"""A websocket policy server (openpi's transport: msgpack maps with numpy payloads).

Each connection gets its own episode state (:meth:`DeployedPolicy.session`: observation
history and action chunk) over the one loaded model; forwards run one at a time. The
server first sends ``{"type": "metadata", "metadata": ...}``, then answers each request:

* ``{"type": "act", "observation": {...}, "calibration": {...} | None,
  "accept_calibration": bool | None}`` -> ``{"type": "act", "action", "physical",
  "chunk", "chunk_step", "num_valid_points", "server_ms"}``;
* ``{"type": "reset", "which": [rows] | None}`` -> ``{"type": "reset"}``;
* ``{"type": "health"}`` -> ``{"type": "health", "status": "ok", "uptime_s", ...}``;
* ``{"type": "metadata"}`` -> ``{"type": "metadata", "metadata": ...}``.

A request that cannot be served (not msgpack, not a map, an unknown type, a bad
observation) gets ``{"type": "error", "error": <kind>, "message": ...}`` and the
connection stays open; a client that drops does not affect the others.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

from lift3d_rl.deploy.policy import DeployedPolicy
from lift3d_rl.serve.client import packb, unpackb

__all__ = ["PolicyServer"]

log = logging.getLogger(__name__)

# errors a client causes: reported by class name, no traceback in the server log
_CLIENT_ERRORS = (ValueError, TypeError, KeyError)


class PolicyServer:
    """Serve ``policy`` over websockets on ``host:port`` (``port=0``: any free port).

    Args:
        policy: a loaded policy (:func:`lift3d_rl.deploy.load_policy`).
        host: interface to listen on (``127.0.0.1``: this machine only; ``0.0.0.0``: all).
        port: TCP port.

    Examples:
        >>> with PolicyServer(policy, port=0) as server:  # doctest: +SKIP
        ...     client = PolicyClient(server.url)
    """

    def __init__(self, policy: DeployedPolicy, host: str = "127.0.0.1", port: int = 8000) -> None:
        from websockets.sync.server import serve

        self.policy = policy
        self.started = time.monotonic()
        self.requests = 0
        self._count_lock = threading.Lock()
        self._server = serve(self._handle, host, port, compression=None, max_size=None)
        self.host = host
        self.port = int(self._server.socket.getsockname()[1])
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    # -- lifecycle --------------------------------------------------------------------
    def serve_forever(self) -> None:
        """Serve until :meth:`shutdown` (or Ctrl-C)."""
        self._server.serve_forever()

    def start(self) -> PolicyServer:
        """Serve in a background thread; returns ``self``."""
        self._thread = threading.Thread(target=self.serve_forever, name="policy-server",
                                        daemon=True)
        self._thread.start()
        return self

    def shutdown(self) -> None:
        self._server.shutdown()
        if self._thread is not None:
            self._thread.join(timeout=10)

    def __enter__(self) -> PolicyServer:
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.shutdown()

    # -- one connection ----------------------------------------------------------------
    def _handle(self, ws: Any) -> None:
        from websockets.exceptions import ConnectionClosed

        try:
            peer = ws.remote_address
        except OSError:  # already gone
            return
        session = self.policy.session()
        try:
            ws.send(packb({"type": "metadata", "metadata": session.metadata()}))
            while True:
                message = ws.recv()
                ws.send(packb(self._reply(session, message)))
        except ConnectionClosed:
            log.info("client %s left", peer)

    def _reply(self, session: DeployedPolicy, message: Any) -> dict[str, Any]:
        with self._count_lock:
            self.requests += 1
        kind = None
        try:
            if isinstance(message, str):
                raise ValueError("text frame: send msgpack bytes (lift3d_rl.serve.client.packb)")
            try:
                request = unpackb(message)
            except Exception as err:  # noqa: BLE001  (msgpack raises several types)
                raise ValueError(f"not a msgpack message ({type(err).__name__})") from None
            if not isinstance(request, dict) or not isinstance(request.get("type"), str):
                raise ValueError('a request is a map with a "type": act, reset, health or '
                                 "metadata")
            kind = request["type"]
            return {"type": kind, **self._serve(session, kind, request)}
        except _CLIENT_ERRORS as err:
            return {"type": "error", "request": kind, "error": type(err).__name__,
                    "message": str(err)}
        except Exception as err:  # noqa: BLE001  (a bug: report it, keep serving)
            log.exception("request %r failed", kind)
            return {"type": "error", "request": kind, "error": type(err).__name__,
                    "message": str(err)}

    def _serve(self, session: DeployedPolicy, kind: str, request: dict) -> dict[str, Any]:
        if kind == "act":
            extra = sorted(set(request) - {"type", "observation", "calibration",
                                           "accept_calibration"})
            if extra:
                raise ValueError(f"unknown act fields {extra}")
            start = time.perf_counter()
            out = session.act(request.get("observation") or {},
                              calibration=request.get("calibration"),
                              accept_calibration=request.get("accept_calibration"))
            return {"action": out.action, "physical": out.physical, "chunk": out.chunk,
                    "chunk_step": out.chunk_step, "num_valid_points": out.num_valid_points,
                    "server_ms": (time.perf_counter() - start) * 1e3}
        if kind == "reset":
            session.reset(request.get("which"))
            return {}
        if kind == "health":
            return {"status": "ok", "uptime_s": time.monotonic() - self.started,
                    "requests": self.requests, "connections": len(self._server.connections),
                    "checkpoint": str(self.policy.checkpoint), "device": str(self.policy.device)}
        if kind == "metadata":
            return {"metadata": session.metadata()}
        raise ValueError(f"unknown request type {kind!r}; expected act, reset, health or metadata")
