"""A test client written to openpi's wire format (``openpi_client``), not our client's code.

It does what ``openpi_client.msgpack_numpy`` and ``WebsocketClientPolicy`` do on the wire:
arrays packed as maps with *bytes* keys (``b"__ndarray__"``, ``b"data"``, ``b"dtype"``,
``b"shape"``; ``b"__npgeneric__"`` for numpy scalars), msgpack's defaults for everything
else (``use_bin_type=True`` packing, ``raw=False`` unpacking, an ``object_hook`` that looks
only for the bytes keys); connect with ``compression=None, max_size=None`` and
``Authorization: Api-Key <key>`` when a key is given; the first message is the bare
metadata map; ``infer`` sends the bare observation and raises on a text frame; ``reset``
sends nothing.
"""

from __future__ import annotations

from typing import Any

import msgpack
import numpy as np


def pack_array(obj: Any) -> Any:
    if isinstance(obj, np.ndarray | np.generic) and obj.dtype.kind in ("V", "O", "c"):
        raise ValueError(f"Unsupported dtype: {obj.dtype}")
    if isinstance(obj, np.ndarray):
        return {b"__ndarray__": True, b"data": obj.tobytes(), b"dtype": obj.dtype.str,
                b"shape": obj.shape}
    if isinstance(obj, np.generic):
        return {b"__npgeneric__": True, b"data": obj.item(), b"dtype": obj.dtype.str}
    return obj


def unpack_array(obj: dict) -> Any:
    if b"__ndarray__" in obj:
        return np.ndarray(buffer=obj[b"data"], dtype=np.dtype(obj[b"dtype"]),
                          shape=obj[b"shape"])
    if b"__npgeneric__" in obj:
        return np.dtype(obj[b"dtype"]).type(obj[b"data"])
    return obj


def packb(obj: Any) -> bytes:
    return msgpack.Packer(default=pack_array).pack(obj)


def unpackb(data: bytes) -> Any:
    return msgpack.unpackb(data, object_hook=unpack_array)


class OpenpiStyleClient:
    """``WebsocketClientPolicy(host, port, api_key)`` as seen on the wire."""

    def __init__(self, url: str, api_key: str | None = None) -> None:
        from websockets.sync.client import connect

        headers = {"Authorization": f"Api-Key {api_key}"} if api_key else None
        # proxy=None only keeps a proxy variable of the test machine out of the loopback test
        self.ws = connect(url, compression=None, max_size=None, additional_headers=headers,
                          proxy=None, open_timeout=60).__enter__()
        self.metadata = unpackb(self.ws.recv(timeout=60))

    def infer(self, obs: dict) -> dict:
        self.ws.send(packb(obs))
        response = self.ws.recv(timeout=120)
        if isinstance(response, str):
            raise RuntimeError(f"Error in inference server:\n{response}")
        return unpackb(response)

    def reset(self) -> None:
        pass

    def close(self) -> None:
        self.ws.close()
