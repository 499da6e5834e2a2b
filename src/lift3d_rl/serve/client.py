"""The robot side of ``python -m lift3d_rl.serve``: numpy + websockets + msgpack, nothing else.

This file imports nothing from lift3d_rl (nor torch), so it also works copied on its own
into a ROS node or a robot's Python. It also holds the wire format both ends use.

Wire format (openpi's ``msgpack_numpy``, so openpi's client and ours read the same bytes):
every message is one binary websocket frame holding a msgpack map. A numpy array travels
as the map ``{b"__ndarray__": True, b"data": <bytes>, b"dtype": "<f4", b"shape": [H, W]}``
and a numpy scalar as ``{b"__npgeneric__": True, b"data": <number>, b"dtype": "<i8"}``
(*bytes* keys; maps with the same keys as strings are read too). Only bool, integer and
float dtypes travel. :func:`unpackb` checks every array (a known dtype, a shape of
non-negative integers, exactly ``prod(shape) * itemsize`` bytes) and names the field of a
bad one (:class:`WireError`).

Examples:
    >>> from lift3d_rl.serve.client import PolicyClient  # doctest: +SKIP
    >>> client = PolicyClient("ws://127.0.0.1:8000", api_key=None)  # doctest: +SKIP
    >>> client.metadata["observation"]["depth"]["shape"]  # doctest: +SKIP
    [224, 224]
    >>> client.reset()  # doctest: +SKIP
    >>> out = client.act({"depth": depth, "robot_state": state})  # doctest: +SKIP
    >>> out["action"], out["physical"]["ee_displacement"]  # doctest: +SKIP
"""

from __future__ import annotations

import math
import os
from typing import Any

import msgpack
import numpy as np

__all__ = [
    "API_KEY_ENV",
    "PolicyClient",
    "PolicyServerError",
    "ServerGoneError",
    "WireError",
    "packb",
    "unpackb",
]

API_KEY_ENV = "LIFT3D_SERVE_API_KEY"  # the key both ends read when none is passed
_ARRAY, _SCALAR = "__ndarray__", "__npgeneric__"
_KINDS = {"b": "bool", "i": "int", "u": "uint", "f": "float"}
_MAX_NESTING = 32  # maps and lists inside each other (a real message needs ~5)
_MAX_DIMS = 32  # numpy's own limit is 64
_MESSAGE_TOO_BIG = 1009  # websocket close code


class PolicyServerError(RuntimeError):
    """The server answered a request with an error (its type and message)."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(f"{kind}: {message}")
        self.kind, self.message = kind, message


class ServerGoneError(PolicyServerError):
    """The connection to the server is gone (it stopped, restarted or refused a message);
    the next request reconnects, with a new episode state."""


class WireError(ValueError):
    """Bytes that are not a message of this wire format (names the field and the fix)."""


# -- encoding ---------------------------------------------------------------------------
def _dtype_ok(dtype: np.dtype) -> bool:
    return dtype.kind in _KINDS and dtype.shape == () and dtype.fields is None


def _pack(obj: Any) -> Any:
    """msgpack's ``default`` hook: numpy arrays and scalars as openpi packs them."""
    if isinstance(obj, np.ndarray | np.generic) and not _dtype_ok(obj.dtype):
        raise TypeError(f"cannot send numpy values of dtype {obj.dtype}; expected one of "
                        f"{sorted(_KINDS.values())}")
    if isinstance(obj, np.ndarray):
        obj = np.ascontiguousarray(obj)
        return {b"__ndarray__": True, b"data": obj.tobytes(), b"dtype": obj.dtype.str,
                b"shape": list(obj.shape)}
    if isinstance(obj, np.generic):
        return {b"__npgeneric__": True, b"data": obj.item(), b"dtype": obj.dtype.str}
    if hasattr(obj, "__array__") and not isinstance(obj, list | tuple | dict):
        return _pack(np.asarray(obj))  # e.g. a torch tensor on the CPU
    raise TypeError(f"cannot send a {type(obj).__name__}: send dicts, lists, numbers, "
                    "strings, None and numpy arrays")


def packb(obj: Any) -> bytes:
    """msgpack bytes of ``obj`` (dicts, lists, numbers, strings, None, numpy arrays)."""
    return msgpack.packb(obj, default=_pack, use_bin_type=True)


# -- decoding ---------------------------------------------------------------------------
def _where(path: str) -> str:
    return f"field {path!r}" if path else "the message"


def _entry(obj: dict, name: str, path: str) -> Any:
    for key in (name.encode(), name):
        if key in obj:
            return obj[key]
    raise WireError(f"{_where(path)}: an array map lacks {name!r} (openpi's msgpack_numpy "
                    "layout: __ndarray__, data, dtype, shape)")


def _dtype(obj: dict, path: str) -> np.dtype:
    name = _entry(obj, "dtype", path)
    if isinstance(name, bytes):
        name = name.decode("ascii", "replace")
    if not isinstance(name, str) or len(name) > 16:
        raise WireError(f"{_where(path)}: dtype must be a numpy dtype string such as '<f4'; "
                        f"got {str(name)[:40]!r}")
    try:
        dtype = np.dtype(name)
    except (TypeError, ValueError):
        raise WireError(f"{_where(path)}: unknown dtype {name!r}; expected a numpy dtype "
                        "string such as '<f4', '<u2' or '|u1'") from None
    if not _dtype_ok(dtype):
        raise WireError(f"{_where(path)}: dtype {name!r} is not sent over the wire; expected "
                        f"one of {sorted(_KINDS.values())} (e.g. '<f4', '<u2', '|b1')")
    return dtype


def _array(obj: dict, path: str) -> np.ndarray:
    dtype = _dtype(obj, path)
    data, shape = _entry(obj, "data", path), _entry(obj, "shape", path)
    if not isinstance(data, bytes):
        raise WireError(f"{_where(path)}: array data must be msgpack bin bytes; got "
                        f"{type(data).__name__}")
    if (not isinstance(shape, list) or len(shape) > _MAX_DIMS
            or not all(isinstance(n, int) and not isinstance(n, bool) and n >= 0
                       for n in shape)):
        raise WireError(f"{_where(path)}: shape must be a list of at most {_MAX_DIMS} "
                        f"non-negative integers; got {str(shape)[:80]}")
    need = math.prod(shape) * dtype.itemsize
    if len(data) != need:
        raise WireError(f"{_where(path)}: dtype {dtype.str!r} and shape {shape} need {need} "
                        f"bytes of data; got {len(data)}")
    return np.frombuffer(data, dtype=dtype).reshape(shape)


def _scalar(obj: dict, path: str) -> np.generic:
    dtype, data = _dtype(obj, path), _entry(obj, "data", path)
    if not isinstance(data, bool | int | float):
        raise WireError(f"{_where(path)}: a numpy scalar's data must be a number; got "
                        f"{type(data).__name__}")
    try:
        return dtype.type(data)
    except (OverflowError, ValueError, TypeError):
        raise WireError(f"{_where(path)}: {data!r} does not fit dtype {dtype.str!r}") from None


def _decode(obj: Any, path: str, depth: int) -> Any:
    if isinstance(obj, None | bool | int | float | str | bytes):
        return obj
    if depth >= _MAX_NESTING:
        raise WireError(f"{_where(path)}: nested deeper than {_MAX_NESTING} levels")
    if isinstance(obj, list):
        return [_decode(v, f"{path}[{i}]", depth + 1) for i, v in enumerate(obj)]
    if isinstance(obj, dict):
        if _ARRAY in obj or _ARRAY.encode() in obj:
            return _array(obj, path)
        if _SCALAR in obj or _SCALAR.encode() in obj:
            return _scalar(obj, path)
        out = {}
        for key, value in obj.items():
            if not isinstance(key, str | bytes):
                raise WireError(f"{_where(path)}: map keys must be strings; got "
                                f"{type(key).__name__}")
            name = key if isinstance(key, str) else key.decode("utf-8", "replace")
            out[key] = _decode(value, f"{path}.{name}" if path else name, depth + 1)
        return out
    raise WireError(f"{_where(path)}: unsupported msgpack value of type {type(obj).__name__}")


def unpackb(data: bytes) -> Any:
    """Inverse of :func:`packb`; also reads openpi's ``msgpack_numpy`` bytes (arrays come
    back read-only: copy to modify).

    Raises:
        WireError: not msgpack, or an array map with a bad dtype, shape or data length
            (the message names the field).
    """
    try:
        tree = msgpack.unpackb(data, raw=False, strict_map_key=False)
    except Exception as err:  # noqa: BLE001  (msgpack raises several types)
        raise WireError(f"not a msgpack message ({type(err).__name__}); send "
                        "lift3d_rl.serve.client.packb bytes") from None
    return _decode(tree, "", 0)


# -- the client -------------------------------------------------------------------------
class PolicyClient:
    """A connection to a policy server; one episode state per connection.

    Args:
        url: ``ws://host:port`` of ``python -m lift3d_rl.serve``.
        timeout: seconds to wait for the connection and for each reply.
        api_key: the server's ``--api-key``, sent as ``Authorization: Api-Key <key>``
            (default: the ``LIFT3D_SERVE_API_KEY`` environment variable, if set).

    Attributes:
        metadata: what the policy expects and returns (the server sends it on connect):
            observation keys with shapes, dtypes and units, the run's calibration, the
            action's bounds and meaning, chunking, and under ``server`` the largest
            message it takes.

    If the server goes away (stopped, restarted), the request that finds out raises
    :class:`ServerGoneError` and the next one reconnects: a new connection is a new
    episode (DP3's observation history and chunk start again), so call :meth:`reset`.
    """

    def __init__(self, url: str = "ws://127.0.0.1:8000", *, timeout: float = 60.0,
                 api_key: str | None = None) -> None:
        self.url, self.timeout = url, timeout
        self._api_key = api_key if api_key is not None else os.environ.get(API_KEY_ENV)
        self._ws: Any = None
        self.metadata: dict[str, Any] = {}
        self._connect()

    def _connect(self) -> None:
        from websockets.exceptions import InvalidStatus, WebSocketException
        from websockets.sync.client import connect

        headers = {"Authorization": f"Api-Key {self._api_key}"} if self._api_key else None
        try:
            # held open across calls: websockets 17 deprecates a connect() outside a `with`
            # block; entering it opens and returns the connection in websockets 15 to 17 alike
            ws = connect(self.url, open_timeout=self.timeout, compression=None, max_size=None,
                         proxy=None, additional_headers=headers).__enter__()
        except InvalidStatus as err:
            status = err.response.status_code
            body = (err.response.body or b"").decode("utf-8", "replace").strip()[:500]
            kind = {401: "Unauthorized", 403: "Forbidden"}.get(status, f"HTTP{status}")
            raise PolicyServerError(kind, f"{self.url} refused the connection (HTTP "
                                          f"{status}): {body}") from None
        except (OSError, TimeoutError, WebSocketException) as err:
            raise ServerGoneError("ServerUnreachable", (
                f"no policy server answers at {self.url} ({type(err).__name__}: {err}); "
                "start one with python -m lift3d_rl.serve RUN")) from None
        self._ws = ws
        first = self._receive()
        # the bare metadata map (servers before the openpi convention wrapped it)
        self.metadata = (first["metadata"] if first.get("type") == "metadata"
                         and isinstance(first.get("metadata"), dict) else first)

    def _gone(self, err: Exception) -> ServerGoneError:
        rcvd = getattr(err, "rcvd", None)
        code, reason = (rcvd.code, rcvd.reason) if rcvd is not None else (None, "")
        self._ws = None
        if code == _MESSAGE_TOO_BIG:
            return ServerGoneError("MessageTooBig", (
                f"the server refused the message and closed the connection ({reason}); "
                f"it takes at most {self._limit()} bytes (metadata['server']): send fewer "
                "robots per request, or start the server with a larger --max-batch"))
        return ServerGoneError("ServerGone", (
            f"the policy server at {self.url} closed the connection (close code {code}"
            f"{': ' + reason if reason else ''}): it stopped or restarted, and this "
            "connection's episode state (observation history, action chunk) is gone. The "
            "next request reconnects; call reset() to start the episode again"))

    def _limit(self) -> int | None:
        server = self.metadata.get("server")
        return server.get("max_message_bytes") if isinstance(server, dict) else None

    def _receive(self) -> Any:
        from websockets.exceptions import ConnectionClosed

        try:
            data = self._ws.recv(timeout=self.timeout)
        except ConnectionClosed as err:
            raise self._gone(err) from None
        except TimeoutError:
            self._ws.close()  # a late reply would answer the next request
            self._ws = None
            raise PolicyServerError("Timeout", f"no reply from {self.url} within "
                                               f"{self.timeout} s; the next request "
                                               "reconnects") from None
        if isinstance(data, str):  # the openpi convention's error frame
            kind, sep, message = data.partition(": ")
            raise PolicyServerError(kind if sep and " " not in kind else "ServerError",
                                    message if sep and " " not in kind else data)
        reply = unpackb(data)
        if not isinstance(reply, dict):
            raise PolicyServerError("ProtocolError", f"the server sent a {type(reply).__name__}, "
                                                     "not a map")
        if reply.get("type") == "error":
            raise PolicyServerError(str(reply.get("error", "Error")), str(reply.get("message", "")))
        return reply

    def request(self, kind: str, **fields: Any) -> dict[str, Any]:
        """Send ``{"type": kind, **fields}``; returns the reply (raises on an error reply).

        Raises:
            PolicyServerError: the server's error reply, or a message larger than the
                server takes (nothing is sent).
            ServerGoneError: the connection is gone; the next request reconnects.
        """
        from websockets.exceptions import ConnectionClosed

        payload = packb({"type": kind, **fields})
        if self._ws is None:
            self._connect()  # the server went away before: one new connection
        limit = self._limit()
        if limit is not None and len(payload) > limit:
            raise PolicyServerError("MessageTooBig", (
                f"this {kind} request is {len(payload)} bytes; the server takes at most "
                f"{limit} (metadata['server']['max_message_bytes']): send fewer robots per "
                "request, or start the server with a larger --max-batch"))
        try:
            self._ws.send(payload)
        except ConnectionClosed as err:
            raise self._gone(err) from None
        return self._receive()

    def act(self, observation: dict[str, Any], *, calibration: dict[str, Any] | None = None,
            accept_calibration: bool | None = None) -> dict[str, Any]:
        """The action for one observation: ``{"action", "actions", "physical", "chunk", ...}``.

        Args:
            observation: ``depth`` (H, W) or ``point_cloud`` (M, 3), ``robot_state`` (S,),
                optional ``rgb`` (H, W, 3) uint8; a leading batch dimension for B robots.
            calibration: this frame's camera as a dict of values (``width``, ``height``,
                ``intrinsics`` 3x3, ``camera_to_world`` 4x4, ``convention``,
                ``depth_scale``); the server reads no file. Default: the server's.
            accept_calibration: run with a calibration that differs from the run's.

        Returns:
            ``action`` (A,), ``actions`` (H, A): the actions from this step on (``actions[0]``
            is ``action``; H = 1 unless the policy predicts chunks), ``physical``,
            ``chunk``, ``chunk_step``, ``num_valid_points``, ``server_ms``.
        """
        return self.request("act", observation=observation, calibration=calibration,
                            accept_calibration=accept_calibration)

    def reset(self, which: list[int] | None = None) -> dict[str, Any]:
        """Start a new episode (all robots, or the batch rows ``which``)."""
        return self.request("reset", which=which)

    def health(self) -> dict[str, Any]:
        """``{"status": "ok", "uptime_s", "requests", "connections", ...}``."""
        return self.request("health")

    def get_metadata(self) -> dict[str, Any]:
        """The metadata again (also in :attr:`metadata`)."""
        return self.request("metadata")["metadata"]

    def close(self) -> None:
        if self._ws is not None:
            self._ws.close()
            self._ws = None

    def __enter__(self) -> PolicyClient:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
