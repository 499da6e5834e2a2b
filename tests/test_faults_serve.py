"""The policy server under a hostile trial: what a client sends can neither read a file,
exhaust memory, skip the API key, come from a web page, nor get a bad array past unnamed.

Loopback only (127.0.0.1, port 0); every wait is bounded.
"""

from __future__ import annotations

import builtins
import io
import os
import struct

import msgpack
import numpy as np
import pytest
from deploy_helpers import write_checkpoint
from openpi_wire import OpenpiStyleClient
from websockets.exceptions import ConnectionClosed, ConnectionClosedError, InvalidStatus
from websockets.sync.client import connect

from lift3d_rl.deploy import load_policy
from lift3d_rl.serve.client import (
    API_KEY_ENV,
    PolicyClient,
    PolicyServerError,
    ServerGoneError,
    packb,
    unpackb,
)
from lift3d_rl.serve.server import PolicyServer, message_limit

pytestmark = pytest.mark.mujoco


@pytest.fixture(scope="module")
def policy(tmp_path_factory):
    run = write_checkpoint("pointnet", tmp_path_factory.mktemp("faults_serve") / "run", seed=2)
    return load_policy(run, torch_threads=1)


@pytest.fixture(scope="module")
def server(policy):
    with PolicyServer(policy, host="127.0.0.1", port=0) as srv:
        yield srv


@pytest.fixture
def obs(policy):
    """The run's camera looking at a table plane at z = 0.1 m (inside the crop box)."""
    cal = policy.metadata()["calibration"]
    k, pose = np.array(cal["intrinsics"]), np.array(cal["camera_to_world"])
    v, u = np.mgrid[0:cal["height"], 0:cal["width"]]
    rays = np.stack([(u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1], np.ones(u.shape)], -1)
    depth = (0.1 - pose[2, 3]) / (rays @ pose[:3, :3].T)[..., 2]  # opencv axes, z-depth
    return {"depth": np.where(depth > 0, depth, 0).astype(np.float32),
            "robot_state": np.array([0.0, 0.6, 0.2, 1.0], np.float32)}


def _raw(url: str, **kw):
    ws = connect(url, open_timeout=60, compression=None, max_size=None, proxy=None,
                 **kw).__enter__()
    assert "observation" in unpackb(ws.recv(timeout=60))
    return ws


@pytest.fixture
def opened(monkeypatch, tmp_path):
    """Records every file the process opens under the watched names, and refuses to open
    them (a planted bug must not read /dev/zero until memory runs out)."""
    secret = tmp_path / "calibration.json"
    secret.write_text('{"width": "TOP-SECRET-LINE"}\n')
    watched, seen = {str(secret), "/dev/zero", "/etc/passwd"}, []

    def guard(real):
        def wrapper(file, *args, **kwargs):
            name = os.fsdecode(file) if isinstance(file, str | bytes | os.PathLike) else ""
            if name in watched:
                seen.append(name)
                raise PermissionError(f"the test forbids opening {name}")
            return real(file, *args, **kwargs)
        return wrapper

    monkeypatch.setattr(io, "open", guard(io.open))
    monkeypatch.setattr(builtins, "open", guard(builtins.open))
    monkeypatch.setattr(os, "open", guard(os.open))
    return secret, seen


def test_a_calibration_names_no_file(server, obs, opened):
    """A calibration given as a path (ours and openpi's convention, str and bytes, or a
    path inside the map) is refused without opening anything; no reply quotes a file."""
    secret, seen = opened
    with PolicyClient(server.url, timeout=60) as client:
        for path in (str(secret), "/dev/zero", "/etc/passwd"):
            with pytest.raises(PolicyServerError, match="calibration must be a map of values"
                               ".*reads no file") as err:
                client.act(obs, calibration=path)
            assert "TOP-SECRET" not in str(err.value) and "root:" not in str(err.value)
        with pytest.raises(PolicyServerError) as err:
            client.act(obs, calibration={**client.metadata["calibration"],
                                         "camera_to_world": "/etc/passwd"})
        assert err.value.kind == "ObservationError" and "root:" not in err.value.message
        ws = _raw(server.url)
        try:
            ws.send(msgpack.packb({"type": "act", "observation": {}, "calibration": b"/dev/zero"}))
            assert "reads no file" in unpackb(ws.recv(timeout=30))["message"]
        finally:
            ws.close()
        openpi = OpenpiStyleClient(server.url)
        try:
            with pytest.raises(RuntimeError, match="reads no file"):
                openpi.infer({**obs, "calibration": str(secret)})
        finally:
            openpi.close()
        assert client.act(obs, calibration=client.metadata["calibration"])["action"].shape == (4,)
    assert seen == []


def test_the_message_size_is_bounded_by_the_runs_observation(server, policy, obs):
    """The bound: max_batch robots' 64x64 frames; eight robots' float64 depth fits, one
    byte more than the bound closes the connection (1009), and a frame announcing 3 GiB
    is refused from its header, before any payload."""
    limit = server.max_message_bytes
    assert limit == message_limit(policy.metadata(), 8) == 8 * 64 * 64 * 24 + 64 * 1024
    with PolicyClient(server.url, timeout=60) as client:
        assert client.metadata["server"]["max_message_bytes"] == limit
        eight = {"depth": np.zeros((8, 64, 64)), "robot_state": np.zeros((8, 4)),
                 "rgb": np.zeros((8, 64, 64, 3), np.uint8)}
        assert len(packb({"type": "act", "observation": eight,
                          "calibration": client.metadata["calibration"]})) < limit
        with pytest.raises(PolicyServerError, match=r"MessageTooBig: .* takes at most "
                                                    f"{limit}"):
            client.act({"depth": np.zeros((4000, 4000), np.float32)})
        assert client.health()["status"] == "ok"  # nothing was sent: still connected
    ws = _raw(server.url)
    ws.send(b"\x00" * (limit + 1))
    with pytest.raises(ConnectionClosedError) as err:
        ws.recv(timeout=30)
    assert err.value.rcvd.code == 1009 and "exceeds limit" in err.value.rcvd.reason
    ws = _raw(server.url)
    header = bytes([0x82, 0x80 | 127]) + struct.pack("!Q", 3 * 2**30) + b"mask"
    ws.socket.sendall(header)  # and nothing else: the server must not wait for 3 GiB
    with pytest.raises(ConnectionClosed) as err:
        ws.recv(timeout=30)
    assert err.value.rcvd is not None and err.value.rcvd.code == 1009
    with PolicyClient(server.url, timeout=60) as client:
        assert client.act(obs)["action"].shape == (4,)


def test_message_limit_follows_the_metadata():
    two = {"observation": {"depth": {"cameras": {"a": {"shape": [48, 64]},
                                                 "b": {"shape": [30, 40]}}}}, "num_points": 64}
    assert message_limit(two, 1) == (48 * 64 + 30 * 40) * 24 + 64 * 1024
    clouds = {"observation": {"depth": {"required": False}}, "num_points": 512}
    assert message_limit(clouds, 2) == 2 * 16 * 2**20 + 64 * 1024
    with pytest.raises(ValueError, match="max_batch must be at least 1"):
        message_limit(two, 0)


def test_the_api_key_is_required_and_checked(policy, obs, monkeypatch):
    monkeypatch.delenv(API_KEY_ENV, raising=False)
    with PolicyServer(policy, host="127.0.0.1", port=0, api_key="right-key") as keyed:
        with pytest.raises(PolicyServerError, match=r"HTTP 401.*needs an API key.*"
                                                    "Authorization: Api-Key") as err:
            PolicyClient(keyed.url, timeout=30)
        assert err.value.kind == "Unauthorized"
        with pytest.raises(PolicyServerError, match="HTTP 403.*wrong API key") as err:
            PolicyClient(keyed.url, timeout=30, api_key="wrong-key")
        assert err.value.kind == "Forbidden"
        for headers, status in (({}, 401), ({"Authorization": "Bearer right-key"}, 403),
                                ({"Authorization": "Api-Key right-keyX"}, 403)):
            with pytest.raises(InvalidStatus) as raw:
                connect(keyed.url, open_timeout=30, proxy=None,
                        additional_headers=headers).__enter__()
            assert raw.value.response.status_code == status
            assert raw.value.response.body.startswith(b"refused: ")
        with pytest.raises(InvalidStatus):  # openpi's client without the key
            OpenpiStyleClient(keyed.url)
        monkeypatch.setenv(API_KEY_ENV, "right-key")
        with PolicyClient(keyed.url, timeout=30) as client:  # the key from the environment
            assert client.metadata["server"]["api_key"] is True
            assert client.act(obs)["action"].shape == (4,)
        openpi = OpenpiStyleClient(keyed.url, api_key="right-key")
        try:
            assert openpi.infer(obs)["actions"].shape == (1, 4)
        finally:
            openpi.close()
        import urllib.request

        with urllib.request.urlopen(keyed.url.replace("ws:", "http:") + "/healthz",
                                    timeout=30) as reply:
            assert reply.status == 200  # health needs no key, as openpi's server


def test_a_web_page_is_refused_unless_its_origin_is_allowed(policy, obs):
    """Any Origin header (a browser page) not allowed with --allow-origin: 403."""
    with PolicyServer(policy, host="127.0.0.1", port=0, api_key="k",
                      allow_origins=["http://localhost:3000"]) as srv:
        auth = {"Authorization": "Api-Key k"}
        for origin in ("http://evil.example", "null", "http://localhost:3001"):
            with pytest.raises(InvalidStatus) as err:
                connect(srv.url, open_timeout=30, proxy=None, origin=origin,
                        additional_headers=auth).__enter__()
            assert err.value.response.status_code == 403
            assert b"--allow-origin" in err.value.response.body
        ws = _raw(srv.url, origin="http://localhost:3000", additional_headers=auth)
        ws.send(packb({"type": "act", "observation": obs}))
        assert unpackb(ws.recv(timeout=60))["action"].shape == (4,)
        ws.close()


def _array_map(data: bytes, dtype: str, shape: list) -> dict:
    return {b"__ndarray__": True, b"data": data, b"dtype": dtype, b"shape": shape}


@pytest.mark.parametrize(("array", "says"), [
    (_array_map(b"\0" * 100, "<f4", [64, 64]),
     "field 'observation.depth': dtype '<f4' and shape [64, 64] need 16384 bytes of data; "
     "got 100"),
    (_array_map(b"\0" * 8, "|O", [1]), "field 'observation.depth': dtype '|O' is not sent"),
    (_array_map(b"\0" * 16, "<c8", [2]), "field 'observation.depth': dtype '<c8' is not sent"),
    (_array_map(b"\0" * 4, "float-ish", [1]), "field 'observation.depth': unknown dtype"),
    (_array_map(b"\0" * 4, "<f4", [-1]), "field 'observation.depth': shape must be a list"),
    (_array_map(b"\0" * 4, "<f4", "64x64"), "field 'observation.depth': shape must be a list"),
    ({b"__ndarray__": True, b"dtype": "<f4", b"shape": [1]},
     "field 'observation.depth': an array map lacks 'data'"),
])
def test_a_bad_array_is_named_by_its_field(server, array, says):
    """Not 'not a msgpack message': the field, what its dtype and shape need, what came."""
    ws = _raw(server.url)
    try:
        ws.send(packb({"type": "health"}))
        unpackb(ws.recv(timeout=30))
        ws.send(msgpack.packb({"type": "act", "observation": {"depth": array}}))
        reply = unpackb(ws.recv(timeout=30))
        assert reply["type"] == "error" and reply["error"] == "WireError"
        assert says in reply["message"] and "not a msgpack" not in reply["message"]
    finally:
        ws.close()
    openpi = OpenpiStyleClient(server.url)  # openpi's convention: the same words, as text
    try:
        openpi.ws.send(msgpack.packb({"depth": array}))
        reply = openpi.ws.recv(timeout=30)
        assert isinstance(reply, str) and reply.startswith("WireError: ")
        assert says.replace("observation.", "") in reply
    finally:
        openpi.close()


def test_a_restarted_server_is_said_and_the_client_reconnects(policy, obs):
    """No raw ConnectionClosedOK: the call that meets the closed connection says the server
    went away; the next one reconnects (a new episode)."""
    first = PolicyServer(policy, host="127.0.0.1", port=0).start()
    client = PolicyClient(first.url, timeout=30)
    try:
        assert client.act(obs)["action"].shape == (4,)
        first.shutdown()
        with pytest.raises(ServerGoneError, match="closed the connection.*stopped or "
                                                  "restarted.*next request reconnects"):
            client.act(obs)
        with pytest.raises(ServerGoneError, match="no policy server answers"):
            client.act(obs)  # nothing listens yet
        with PolicyServer(policy, host="127.0.0.1", port=first.port):
            assert client.act(obs)["action"].shape == (4,)  # reconnected
            assert client.health()["connections"] == 1
    finally:
        client.close()
