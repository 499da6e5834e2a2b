"""The robot side of ``python -m lift3d_rl.serve``: numpy + websockets + msgpack, nothing else.

This file imports nothing from lift3d_rl (nor torch), so it also works copied on its own
into a ROS node or a robot's Python. Messages are msgpack maps; numpy arrays travel as
``{"__ndarray__": True, "data": bytes, "dtype": str, "shape": list}`` (the openpi
convention).

Examples:
    >>> from lift3d_rl.serve.client import PolicyClient  # doctest: +SKIP
    >>> client = PolicyClient("ws://127.0.0.1:8000")  # doctest: +SKIP
    >>> client.metadata["observation"]["depth"]["shape"]  # doctest: +SKIP
    [224, 224]
    >>> client.reset()  # doctest: +SKIP
    >>> out = client.act({"depth": depth, "robot_state": state})  # doctest: +SKIP
    >>> out["action"], out["physical"]["ee_displacement"]  # doctest: +SKIP
"""

from __future__ import annotations

from typing import Any

import msgpack
import numpy as np

__all__ = ["PolicyClient", "PolicyServerError", "packb", "unpackb"]


class PolicyServerError(RuntimeError):
    """The server answered a request with an error (its type and message)."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(f"{kind}: {message}")
        self.kind, self.message = kind, message


def _encode(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind not in "biuf":  # bool, int, uint, float
            raise TypeError(f"cannot send a numpy array of dtype {obj.dtype}")
        obj = np.ascontiguousarray(obj)
        return {"__ndarray__": True, "data": obj.tobytes(), "dtype": obj.dtype.str,
                "shape": list(obj.shape)}
    if isinstance(obj, np.generic):
        return obj.item()
    if hasattr(obj, "__array__") and not isinstance(obj, list | tuple | dict):
        return _encode(np.asarray(obj))  # e.g. a torch tensor on the CPU
    return obj


def _decode(obj: dict) -> Any:
    if obj.get("__ndarray__") is True:
        return np.frombuffer(obj["data"], dtype=np.dtype(obj["dtype"])).reshape(obj["shape"])
    return obj


def packb(obj: Any) -> bytes:
    """msgpack bytes of ``obj`` (dicts, lists, numbers, strings, numpy arrays)."""
    return msgpack.packb(obj, default=_encode, use_bin_type=True)


def unpackb(data: bytes) -> Any:
    """Inverse of :func:`packb` (arrays come back read-only; copy to modify)."""
    return msgpack.unpackb(data, object_hook=_decode, raw=False)


class PolicyClient:
    """A connection to a policy server; one episode state per connection.

    Args:
        url: ``ws://host:port`` of ``python -m lift3d_rl.serve``.
        timeout: seconds to wait for the connection and for each reply.

    Attributes:
        metadata: what the policy expects and returns (the server sends it on connect):
            observation keys with shapes, dtypes and units, the run's calibration, the
            action's bounds and meaning, chunking.
    """

    def __init__(self, url: str = "ws://127.0.0.1:8000", *, timeout: float = 60.0) -> None:
        from websockets.sync.client import connect

        self.url, self.timeout = url, timeout
        self._ws = connect(url, open_timeout=timeout, compression=None, max_size=None,
                           proxy=None)
        self.metadata: dict[str, Any] = self._receive()["metadata"]

    def _receive(self) -> Any:
        data = self._ws.recv(timeout=self.timeout)
        if isinstance(data, str):
            raise PolicyServerError("ProtocolError", f"the server sent text: {data[:200]!r}")
        reply = unpackb(data)
        if isinstance(reply, dict) and reply.get("type") == "error":
            raise PolicyServerError(reply.get("error", "Error"), reply.get("message", ""))
        return reply

    def request(self, kind: str, **fields: Any) -> dict[str, Any]:
        """Send ``{"type": kind, **fields}``; returns the reply (raises on an error reply)."""
        self._ws.send(packb({"type": kind, **fields}))
        return self._receive()

    def act(self, observation: dict[str, Any], *, calibration: dict[str, Any] | None = None,
            accept_calibration: bool | None = None) -> dict[str, Any]:
        """The action for one observation: ``{"action", "physical", "chunk", ...}``.

        Args:
            observation: ``depth`` (H, W) or ``point_cloud`` (M, 3), ``robot_state`` (S,),
                optional ``rgb`` (H, W, 3) uint8; a leading batch dimension for B robots.
            calibration: this frame's camera (``width``, ``height``, ``intrinsics`` 3x3,
                ``camera_to_world`` 4x4, ``convention``, ``depth_scale``); default: the
                server's.
            accept_calibration: run with a calibration that differs from the run's.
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
        self._ws.close()

    def __enter__(self) -> PolicyClient:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
