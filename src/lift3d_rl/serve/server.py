"""A websocket policy server that our client and openpi's ``WebsocketClientPolicy`` both drive.

Transport: websockets, one msgpack map per binary frame, numpy arrays as openpi's
``msgpack_numpy`` packs them (:mod:`lift3d_rl.serve.client` describes the bytes). On
connect the server sends the **bare metadata map** (what :meth:`DeployedPolicy.metadata`
says, plus ``server``: the protocol, ``max_message_bytes``, ``max_batch``). Each
connection then has its own episode state (:meth:`DeployedPolicy.session`: observation
history, action chunk) over the one loaded model; forwards run one at a time. Two
conventions share the port, told apart by each message:

* **Ours** (:class:`~lift3d_rl.serve.client.PolicyClient`): a map with a ``"type"``:

  - ``{"type": "act", "observation": {...}, "calibration": {...} | None,
    "accept_calibration": bool | None}`` -> ``{"type": "act", "action", "actions",
    "physical", "chunk", "chunk_step", "num_valid_points", "server_ms"}``;
  - ``{"type": "reset", "which": [rows] | None}`` -> ``{"type": "reset"}``;
  - ``{"type": "health"}`` -> ``{"type": "health", "status": "ok", "uptime_s", ...}``;
  - ``{"type": "metadata"}`` -> ``{"type": "metadata", "metadata": ...}``.

  A request that cannot be served gets ``{"type": "error", "request", "error": <kind>,
  "message"}`` (a binary frame) and the connection stays open.

* **openpi's** (``openpi_client.WebsocketClientPolicy``, unchanged): a map without
  ``"type"`` is an observation (``depth`` or ``point_cloud``, ``rgb``, ``robot_state``,
  optionally ``calibration``, ``accept_calibration`` and ``reset``). The reply is the bare
  map of ``act`` (no ``type``) whose ``actions`` is the ``(H, A)`` chunk from this step
  on (``actions[0]`` is ``action``; ``H = 1`` for single-step policies), plus openpi's
  ``server_timing``. An error is a *text* frame ``"<kind>: <message>"``, which openpi's
  client raises. openpi's ``reset()`` sends nothing: a new connection is a new episode,
  and ``"reset": True`` in an observation starts one before acting. A DP3 policy keeps an
  observation history, so infer at every control step and execute ``actions[0]``.

What a client can send is bounded: values only (a calibration is a map of values, never a
file name: the server opens no file a client names), messages up to ``max_message_bytes``
(the run's largest observation times ``max_batch``, plus slack; larger ones close the
connection with code 1009; at most 4 are queued per connection), an optional API key
(``Authorization: Api-Key <key>``; 401 without it, 403 with another), and no browser
page: a request carrying an ``Origin`` header that is not explicitly allowed is refused
with 403. ``GET /healthz`` answers 200
``OK`` without a key, as openpi's server does.
"""

from __future__ import annotations

import hmac
import logging
import threading
import time
from collections.abc import Mapping, Sequence
from http import HTTPStatus
from typing import Any

import numpy as np

from lift3d_rl.deploy.observation import OBSERVATION_KEYS
from lift3d_rl.deploy.policy import ActResult, DeployedPolicy
from lift3d_rl.serve.client import WireError, packb, unpackb

__all__ = ["HEALTH_PATH", "PROTOCOL", "PolicyServer", "message_limit"]

log = logging.getLogger(__name__)

PROTOCOL = "lift3d_rl.serve/2 (type-envelope and openpi bare maps; msgpack_numpy arrays)"
HEALTH_PATH = "/healthz"

# errors a client causes: reported by class name, no traceback in the server log
_CLIENT_ERRORS = (ValueError, TypeError, KeyError)
_ACT_FIELDS = ("observation", "calibration", "accept_calibration")
_BARE_FIELDS = ("calibration", "accept_calibration", "reset")  # beside the observation

# the message size bound: per pixel a float64 depth value, uint8 RGB, or a float64 xyz point
_BYTES_PER_PIXEL = 3 * 8
_SLACK = 64 * 1024  # envelope, calibration, robot state, msgpack framing
_UNKNOWN_FRAME = 16 * 2**20  # per robot, when the metadata names no image size


def _pixels(metadata: Mapping[str, Any]) -> int | None:
    """Pixels of one observation's depth frames (all cameras), from the metadata."""
    depth = metadata.get("observation", {}).get("depth", {})
    cameras = depth.get("cameras")
    shapes = ([c.get("shape") for c in cameras.values()] if isinstance(cameras, Mapping)
              else [depth.get("shape")])
    total = 0
    for shape in shapes:
        if not (isinstance(shape, list | tuple) and len(shape) == 2
                and all(isinstance(n, int) and n > 0 for n in shape)):
            return None
        total += shape[0] * shape[1]
    return total


def message_limit(metadata: Mapping[str, Any], max_batch: int = 8) -> int:
    """The largest message a client may send: ``max_batch`` robots' observations.

    One robot's observation is at most its depth frames as float64 plus RGB, or a float64
    cloud of as many points as pixels (or ``num_points``): 24 bytes per pixel, plus slack.
    Without an image size in the metadata (clouds only), 16 MiB per robot.
    """
    if max_batch < 1:
        raise ValueError(f"max_batch must be at least 1; got {max_batch}")
    pixels = _pixels(metadata)
    points = int(metadata.get("num_points") or 0)
    one = (_UNKNOWN_FRAME if pixels is None
           else max(pixels, points) * _BYTES_PER_PIXEL)
    return max_batch * one + _SLACK


def _actions(out: ActResult) -> np.ndarray:
    """``(..., H, A)``: the actions from this step on (``[..., 0, :]`` is ``out.action``)."""
    if out.chunk is None or out.chunk_step is None:
        return out.action[..., None, :]
    steps = np.asarray(out.chunk_step).reshape(out.chunk.shape[:-2])
    horizon = out.chunk.shape[-2] - int(steps.max())
    if steps.ndim == 0:
        return out.chunk[int(steps):int(steps) + horizon]
    return np.stack([c[int(s):int(s) + horizon] for c, s in zip(out.chunk, steps, strict=True)])


def _value_calibration(value: Any) -> Any:
    """A calibration from the wire: a map of values or None, never a file name."""
    if value is None or isinstance(value, Mapping):
        return value
    if isinstance(value, str | bytes):
        raise ValueError(
            "calibration must be a map of values (width, height, intrinsics, "
            "camera_to_world, convention, depth_scale; see metadata['calibration']); the "
            "server reads no file a client names: load the file on your side and send its "
            "values, or start the server with --calibration FILE")
    raise ValueError(f"calibration must be a map of values or None; got {type(value).__name__}")


def _flag(value: Any, name: str) -> bool:
    if not isinstance(value, bool | np.bool_):
        raise ValueError(f"{name} must be true or false; got {str(value)[:40]!r}")
    return bool(value)


class PolicyServer:
    """Serve ``policy`` over websockets on ``host:port`` (``port=0``: any free port).

    Args:
        policy: a loaded policy (:func:`lift3d_rl.deploy.load_policy`).
        host: interface to listen on (``127.0.0.1``: this machine only; ``0.0.0.0``: all).
        port: TCP port.
        api_key: when set, connections must send ``Authorization: Api-Key <api_key>``.
        allow_origins: ``Origin`` header values accepted (browser pages); any other
            ``Origin`` is refused. Clients that are not browsers send none.
        max_batch: robots per request the message size bound allows.
        max_message_bytes: the bound itself (default: :func:`message_limit`).

    Examples:
        >>> with PolicyServer(policy, port=0) as server:  # doctest: +SKIP
        ...     client = PolicyClient(server.url)
    """

    def __init__(self, policy: DeployedPolicy, host: str = "127.0.0.1", port: int = 8000, *,
                 api_key: str | None = None, allow_origins: Sequence[str] = (),
                 max_batch: int = 8, max_message_bytes: int | None = None) -> None:
        from websockets.sync.server import serve

        if api_key is not None and not api_key.strip():
            raise ValueError("api_key is empty: pass a non-empty key, or None for no key")
        self.policy = policy
        self.api_key = api_key
        self.allow_origins = tuple(allow_origins)
        self.max_batch = int(max_batch)
        self.max_message_bytes = (message_limit(policy.metadata(), self.max_batch)
                                  if max_message_bytes is None else int(max_message_bytes))
        if self.max_message_bytes < 1:
            raise ValueError(f"max_message_bytes must be positive; got {max_message_bytes}")
        self.started = time.monotonic()
        self.requests = 0
        self._count_lock = threading.Lock()
        self._server = serve(self._handle, host, port, compression=None,
                             max_size=self.max_message_bytes, max_queue=4,
                             process_request=self._process_request)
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

    # -- the HTTP handshake: health, browsers, key ------------------------------------------
    def _process_request(self, connection: Any, request: Any) -> Any:
        """``GET /healthz``: 200; a foreign ``Origin``: 403; no or a wrong key: 401 / 403."""
        if request.path.split("?", 1)[0] == HEALTH_PATH:
            return connection.respond(HTTPStatus.OK, "OK\n")
        origins = request.headers.get_all("Origin")
        if origins and (len(origins) > 1 or origins[0] not in self.allow_origins):
            log.warning("refused a connection with Origin %r", origins[0][:100])
            return connection.respond(HTTPStatus.FORBIDDEN, (
                f"refused: the request carries Origin {origins[0][:100]!r}, i.e. it comes from "
                "a web page, and no page may drive the robot unless the server allows its "
                "origin (python -m lift3d_rl.serve ... --allow-origin ORIGIN)\n"))
        if self.api_key is None:
            return None
        auth = request.headers.get_all("Authorization")
        if not auth:
            response = connection.respond(HTTPStatus.UNAUTHORIZED, (
                "refused: this server needs an API key; send the header 'Authorization: "
                "Api-Key <key>' (PolicyClient(url, api_key=...) or the LIFT3D_SERVE_API_KEY "
                "environment variable; openpi: WebsocketClientPolicy(..., api_key=...))\n"))
            response.headers["WWW-Authenticate"] = 'Api-Key realm="lift3d_rl.serve"'
            return response
        scheme, _, key = auth[0].partition(" ")
        if scheme != "Api-Key" or not hmac.compare_digest(key.strip().encode(),
                                                          self.api_key.encode()):
            log.warning("refused a connection with a wrong API key")
            return connection.respond(HTTPStatus.FORBIDDEN, (
                "refused: wrong API key (the header must read 'Authorization: Api-Key <key>' "
                "with the server's --api-key)\n"))
        return None

    # -- one connection ----------------------------------------------------------------
    def metadata(self, session: DeployedPolicy) -> dict[str, Any]:
        """The policy's metadata plus what this server takes (sent first on connect)."""
        return {**session.metadata(), "server": {
            "protocol": PROTOCOL, "max_message_bytes": self.max_message_bytes,
            "max_batch": self.max_batch, "api_key": self.api_key is not None,
            "episodes": "one per connection; reset request, or 'reset': true in a bare "
                        "observation (openpi clients)"}}

    def _handle(self, ws: Any) -> None:
        from websockets.exceptions import ConnectionClosed

        try:
            peer = ws.remote_address
        except OSError:  # already gone
            return
        session = self.policy.session()  # this connection's own episode state
        bare: bool | None = None  # the convention this client speaks, once known
        try:
            ws.send(packb(self.metadata(session)))
            while True:
                reply, bare = self._reply(session, ws.recv(), bare)
                ws.send(reply)
        except ConnectionClosed:
            log.info("client %s left", peer)

    def _reply(self, session: DeployedPolicy, message: Any,
               bare: bool | None) -> tuple[bytes | str, bool | None]:
        """The frame answering ``message`` (bytes, or text for openpi's errors)."""
        with self._count_lock:
            self.requests += 1
        kind = None
        try:
            if isinstance(message, str):
                raise WireError("text frame: send msgpack bytes (lift3d_rl.serve.client.packb)")
            request = unpackb(message)
            if not isinstance(request, dict):
                raise WireError('a request is a map: {"type": act | reset | health | '
                                "metadata, ...}, or an observation map (openpi's convention)")
            bare = not isinstance(request.get("type"), str)
            if bare:
                kind = "infer"
                return packb(self._infer(session, request)), bare
            kind = request["type"]
            return packb({"type": kind, **self._serve(session, kind, request)}), bare
        except _CLIENT_ERRORS as err:
            error, text = type(err).__name__, str(err)
        except Exception as err:  # noqa: BLE001  (a bug: report it, keep serving)
            log.exception("request %r failed", kind)
            error, text = type(err).__name__, f"internal server error: {err}"
        if bare is not False:  # openpi's client raises on a text frame; ours too
            return f"{error}: {text}", bare
        return packb({"type": "error", "request": kind, "error": error, "message": text}), bare

    def _act(self, session: DeployedPolicy, observation: Any, calibration: Any,
             accept: Any) -> dict[str, Any]:
        if accept is not None:
            accept = _flag(accept, "accept_calibration")
        start = time.perf_counter()
        out = session.act(observation or {}, calibration=_value_calibration(calibration),
                          accept_calibration=accept)
        ms = (time.perf_counter() - start) * 1e3
        return {"action": out.action, "actions": _actions(out), "physical": out.physical,
                "chunk": out.chunk, "chunk_step": out.chunk_step,
                "num_valid_points": out.num_valid_points, "server_ms": ms}

    def _infer(self, session: DeployedPolicy, request: dict) -> dict[str, Any]:
        """openpi's convention: the bare observation in, the bare act reply out."""
        unknown = sorted(str(k) for k in set(request) - {*OBSERVATION_KEYS, *_BARE_FIELDS})
        if unknown:
            raise ValueError(f"unknown observation keys {unknown}; expected some of "
                             f"{[*OBSERVATION_KEYS, *_BARE_FIELDS]} (see the metadata)")
        if _flag(request.get("reset", False), "reset"):
            session.reset()
        obs = {k: v for k, v in request.items() if k in OBSERVATION_KEYS}
        out = self._act(session, obs, request.get("calibration"),
                        request.get("accept_calibration"))
        return {**out, "server_timing": {"infer_ms": out["server_ms"]}}

    def _serve(self, session: DeployedPolicy, kind: str, request: dict) -> dict[str, Any]:
        if kind == "act":
            extra = sorted(str(k) for k in set(request) - {"type", *_ACT_FIELDS})
            if extra:
                raise ValueError(f"unknown act fields {extra}; expected {list(_ACT_FIELDS)}")
            return self._act(session, request.get("observation"), request.get("calibration"),
                             request.get("accept_calibration"))
        if kind == "reset":
            which = request.get("which")
            try:
                session.reset(which)
            except IndexError as err:  # a row the batch does not have
                raise ValueError(f"reset which={str(which)[:80]}: {err}; give row indices of "
                                 "the batch (or a (B,) bool mask), or None for all") from None
            return {}
        if kind == "health":
            return {"status": "ok", "uptime_s": time.monotonic() - self.started,
                    "requests": self.requests, "connections": len(self._server.connections),
                    "checkpoint": str(self.policy.checkpoint), "device": str(self.policy.device)}
        if kind == "metadata":
            return {"metadata": self.metadata(session)}
        raise ValueError(f"unknown request type {kind!r}; expected act, reset, health or metadata")
