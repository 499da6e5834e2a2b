"""``python -m lift3d_rl.serve``: a robot-side client drives MetaWorld through the server.

Loopback only (127.0.0.1, port 0); every wait is bounded.
"""

from __future__ import annotations

import dataclasses
import os
import re
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from deploy_helpers import evaluate_recorded, write_checkpoint

from lift3d_rl import keys
from lift3d_rl.deploy import DeployedPolicy, load_policy
from lift3d_rl.serve.client import PolicyClient, PolicyServerError, packb, unpackb
from lift3d_rl.serve.server import PolicyServer

ROOT = Path(__file__).resolve().parents[1]


def test_client_needs_neither_torch_nor_the_simulator():
    """The client module imports (and round-trips arrays) with torch made unimportable."""
    code = (
        "import sys\n"
        "class Block:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] in ('torch', 'tensordict', 'torchrl', 'mujoco'):\n"
        "            raise ImportError('blocked: ' + name)\n"
        "sys.meta_path.insert(0, Block())\n"
        "import numpy as np\n"
        "from lift3d_rl.serve.client import PolicyClient, packb, unpackb\n"
        "a = {'depth': np.arange(6, dtype=np.float32).reshape(2, 3), 'n': np.int64(3),\n"
        "     'c': None, 'm': {'x': np.ones(2, dtype=np.uint16)}}\n"
        "b = unpackb(packb(a))\n"
        "assert b['depth'].dtype == np.float32 and (b['depth'] == a['depth']).all()\n"
        "assert b['n'] == 3 and b['c'] is None and b['m']['x'].dtype == np.uint16\n"
        "assert not any(m.split('.')[0] == 'torch' for m in sys.modules)\n"
        "print('ok')\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "src"),
                                                        os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-3000:]


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """A Lift3D run, its recorded collector evaluation, and a server on loopback."""
    run = write_checkpoint("lift3d", tmp_path_factory.mktemp("serve") / "run", seed=1)
    result, log = evaluate_recorded(run)
    with PolicyServer(load_policy(run, torch_threads=1), host="127.0.0.1", port=0) as server:
        yield run, result, log, server


@pytest.mark.mujoco
def test_a_client_drives_an_episode_as_in_process_evaluation(served):
    from lift3d_rl.envs import make_env

    run, result, log, server = served
    policy = load_policy(run)
    ep = result["episodes"][0]
    env_cfg = dataclasses.replace(policy.env_cfg, keep_depth=True,
                                  terminate_on_success=policy.config.eval.stop_on_success)
    env = make_env(env_cfg, episode_seeds=[ep["seed"]])
    expected = [r["action"] for r in log if "action" in r][: ep["length"]]
    actions, success = [], False
    with PolicyClient(server.url, timeout=120) as client:
        assert client.metadata["observation"]["depth"]["shape"] == [64, 64]
        assert client.metadata["action"]["groups"][0]["name"] == "ee_displacement"
        client.reset()
        td = env.reset()
        try:
            for _ in range(env_cfg.max_episode_steps):  # the robot's control loop
                out = client.act({"depth": td[keys.DEPTH].numpy(),
                                  "robot_state": td[keys.ROBOT_STATE].numpy()})
                actions.append(out["action"])
                td[keys.ACTION] = torch.from_numpy(out["action"].copy())
                td = env.step(td)["next"]
                success |= bool(td[keys.SUCCESS].item())
                if td["done"].item():
                    break
        finally:
            env.close()
        assert client.health()["status"] == "ok"
    assert len(actions) == ep["length"] and success == ep["success"]
    for got, want in zip(actions, expected, strict=True):
        assert np.array_equal(got, want)
    assert set(out) >= {"action", "physical", "chunk", "num_valid_points", "server_ms"}


def _raw(url: str):
    from websockets.sync.client import connect

    ws = connect(url, open_timeout=60, compression=None, max_size=None,
                 proxy=None).__enter__()
    assert "observation" in unpackb(ws.recv(timeout=60))  # the bare metadata map
    return ws


@pytest.mark.mujoco
def test_malformed_requests_get_error_replies_and_serving_goes_on(served):
    _, _, log, server = served
    ws = _raw(server.url)
    try:
        ws.send(packb({"type": "health"}))  # from here on the server knows the convention
        assert unpackb(ws.recv(timeout=60))["status"] == "ok"
        rec = log[0]
        for message, kind in [(b"\xc1\x00garbage", "not a msgpack message"),
                              ("a text frame", "text frame"),
                              (packb([1, 2]), "a request is a map"),
                              (packb({"type": "fly"}), "unknown request type 'fly'"),
                              (packb({"type": "act", "observation": {"depth": np.zeros(3)}}),
                               "ObservationError"),
                              (packb({"type": "act", "observation": {}, "extra": 1}),
                               "unknown act fields"),
                              (packb({"type": "act", "observation": {"depth": rec["depth"],
                                                                     "robot_state": rec[
                                                                         "robot_state"]},
                                      "calibration": "/etc/passwd"}), "reads no file")]:
            ws.send(message)
            reply = unpackb(ws.recv(timeout=60))
            assert reply["type"] == "error", reply
            assert kind in reply["message"] or kind == reply["error"], reply
        ws.send(packb({"type": "health"}))
        assert unpackb(ws.recv(timeout=60))["status"] == "ok"
        rec = log[0]
        ws.send(packb({"type": "act", "observation": {"depth": rec["depth"],
                                                      "robot_state": rec["robot_state"]}}))
        assert unpackb(ws.recv(timeout=60))["action"].shape == (4,)
        ws.send(packb({"type": "reset"}))
        unpackb(ws.recv(timeout=60))
        ws.send(packb({"type": "act", "observation": {
            "depth": np.stack([rec["depth"]] * 2),
            "robot_state": np.stack([rec["robot_state"]] * 2)}}))
        assert unpackb(ws.recv(timeout=60))["actions"].shape == (2, 1, 4)
        ws.send(packb({"type": "reset", "which": [5]}))  # a robot the batch does not have
        reply = unpackb(ws.recv(timeout=60))
        assert reply["error"] == "ValueError" and "reset which=[5]" in reply["message"]
    finally:
        ws.close()
    ws = _raw(server.url)  # a first message that names no convention: a text frame
    try:
        ws.send(b"\xc1\x00garbage")
        assert ws.recv(timeout=60).startswith("WireError: not a msgpack message")
    finally:
        ws.close()
    with PolicyClient(server.url, timeout=60) as client, pytest.raises(
            PolicyServerError, match=r"ObservationError: .*lacks 'robot_state'"):
        client.act({"depth": log[0]["depth"]})


@pytest.mark.mujoco
def test_a_policy_that_raises_gets_an_error_reply_and_serving_goes_on(served, monkeypatch):
    """An internal error is an error reply (ours: raised as PolicyServerError; openpi's:
    a text frame, which its client raises), never an act reply."""
    from openpi_wire import OpenpiStyleClient

    _, _, log, server = served
    obs = {"depth": log[0]["depth"], "robot_state": log[0]["robot_state"]}

    def broken(self, observation, **kwargs):
        raise RuntimeError("the GPU fell off the bus")

    with PolicyClient(server.url, timeout=60) as client:
        monkeypatch.setattr(DeployedPolicy, "act", broken)
        with pytest.raises(PolicyServerError, match="the GPU fell off the bus") as err:
            client.act(obs)
        assert err.value.kind == "RuntimeError"
        openpi = OpenpiStyleClient(server.url)
        try:
            with pytest.raises(RuntimeError, match="Error in inference server:\n"
                                                   "RuntimeError: .*the GPU fell off"):
                openpi.infer(obs)
            monkeypatch.undo()
            assert openpi.infer(obs)["actions"].shape == (1, 4)  # the same connection serves
        finally:
            openpi.close()
        assert client.act(obs)["action"].shape == (4,)
        assert client.health()["status"] == "ok"


def test_our_wire_format_is_openpis_in_both_directions():
    """Arrays and numpy scalars packed by openpi's rules decode here, and ours decode with
    openpi's rules (bytes keys), dtypes and shapes kept."""
    import openpi_wire

    value = {"depth": np.arange(12, dtype=np.float32).reshape(3, 4), "n": np.int64(7),
             "f": np.float32(0.5), "ok": np.bool_(True), "big": np.arange(3, dtype=">u2"),
             "nested": {"x": [np.zeros((0, 3)), None, "text", 1.5]}}
    for got in (unpackb(openpi_wire.packb(value)), openpi_wire.unpackb(packb(value))):
        assert got["depth"].dtype == np.float32 and np.array_equal(got["depth"], value["depth"])
        assert got["n"] == 7 and got["n"].dtype == np.int64
        assert got["f"].dtype == np.float32 and got["ok"] == np.bool_(True)
        assert got["big"].dtype == np.dtype(">u2") and got["big"].tolist() == [0, 1, 2]
        assert got["nested"]["x"][0].shape == (0, 3) and got["nested"]["x"][1:] == [
            None, "text", 1.5]
    raw = __import__("msgpack").unpackb(packb({"a": np.ones(2)}))
    assert set(raw["a"]) == {b"__ndarray__", b"data", b"dtype", b"shape"}


def test_actions_start_at_the_current_step_of_each_robots_chunk():
    from lift3d_rl.deploy import ActResult
    from lift3d_rl.serve.server import _actions

    chunk = np.arange(2 * 4 * 3, dtype=np.float32).reshape(2, 4, 3)
    out = ActResult(action=chunk[[0, 1], [1, 2]], physical={}, chunk=chunk,
                    chunk_step=np.array([[1], [2]]))
    np.testing.assert_array_equal(_actions(out), np.stack([chunk[0, 1:3], chunk[1, 2:4]]))
    one = ActResult(action=chunk[0, 3], physical={}, chunk=chunk[0], chunk_step=np.array([3]))
    np.testing.assert_array_equal(_actions(one), chunk[0, 3:])
    single = ActResult(action=np.ones((2, 3), np.float32), physical={})
    assert _actions(single).shape == (2, 1, 3)


@pytest.fixture(scope="module")
def dp3_served(tmp_path_factory):
    """A DP3 run (history of 2 observations, chunks of 4 actions) and its server."""
    run = write_checkpoint("dp3", tmp_path_factory.mktemp("serve_dp3") / "run", seed=1)
    with PolicyServer(load_policy(run, seed=3, torch_threads=1), host="127.0.0.1",
                      port=0) as server:
        yield server


def _cloud_obs(seed: int) -> dict:
    rng = np.random.default_rng(seed)
    cloud = rng.uniform([-0.5, 0.4, 0.05], [0.5, 0.9, 0.3], (128, 3)).astype(np.float32)
    return {"point_cloud": cloud, "robot_state": rng.uniform(-0.1, 0.1, 4).astype(np.float32)}


@pytest.mark.mujoco
def test_each_connection_has_its_own_episode(dp3_served):
    """Two robots on one DP3 server: B's first reply starts its own chunk, and A's reset
    leaves B's episode where it was."""
    with PolicyClient(dp3_served.url, timeout=120) as a, \
            PolicyClient(dp3_served.url, timeout=120) as b:
        assert [int(a.act(_cloud_obs(t))["chunk_step"][0]) for t in range(2)] == [0, 1]
        first_b = b.act(_cloud_obs(10))
        assert int(first_b["chunk_step"][0]) == 0
        np.testing.assert_array_equal(first_b["actions"], first_b["chunk"])
        a.reset()
        second_b = b.act(_cloud_obs(11))
        assert int(second_b["chunk_step"][0]) == 1  # B's chunk goes on
        np.testing.assert_array_equal(second_b["action"], first_b["chunk"][1])
        assert int(a.act(_cloud_obs(2))["chunk_step"][0]) == 0  # A started again
        assert int(b.act(_cloud_obs(12))["chunk_step"][0]) == 2


@pytest.mark.mujoco
def test_openpi_clients_get_the_rest_of_the_chunk_and_episodes_by_connection(dp3_served):
    from openpi_wire import OpenpiStyleClient

    client = OpenpiStyleClient(dp3_served.url)
    try:
        assert client.metadata["chunk"]["action_steps"] == 4
        first = client.infer(_cloud_obs(0))
        assert first["actions"].shape == (4, 4) and int(first["chunk_step"][0]) == 0
        second = client.infer(_cloud_obs(1))  # one control step later: 3 actions left
        np.testing.assert_array_equal(second["actions"], first["actions"][1:])
        np.testing.assert_array_equal(second["actions"][0], second["action"])
        assert "infer_ms" in second["server_timing"]
        again = client.infer({**_cloud_obs(2), "reset": True})
        assert int(again["chunk_step"][0]) == 0 and again["actions"].shape == (4, 4)
    finally:
        client.close()
    fresh = OpenpiStyleClient(dp3_served.url)  # a new connection: a new episode
    try:
        assert int(fresh.infer(_cloud_obs(3))["chunk_step"][0]) == 0
    finally:
        fresh.close()


@pytest.mark.mujoco
def test_an_openpi_style_client_infers_the_in_process_action(served):
    """openpi's wire format with an API key: bare metadata, a bare observation in,
    ``actions`` (1, A) equal to ``DeployedPolicy.act`` on the same frame."""
    from openpi_wire import OpenpiStyleClient

    run, _, log, server = served
    rec = log[3]
    obs = {"depth": rec["depth"], "robot_state": rec["robot_state"]}
    want = served[3].policy.session().act(obs)  # in-process, an episode of its own
    with PolicyServer(server.policy, host="127.0.0.1", port=0, api_key="k3y") as keyed:
        client = OpenpiStyleClient(keyed.url, api_key="k3y")
        try:
            assert client.metadata["num_points"] == 128 and "type" not in client.metadata
            out = client.infer(obs)
            assert "type" not in out and out["actions"].shape == (1, 4)
            np.testing.assert_array_equal(out["actions"][0], want.action)
            np.testing.assert_array_equal(out["physical"]["ee_displacement"],
                                          want.physical["ee_displacement"])
            assert out["num_valid_points"].tolist() == want.num_valid_points.tolist()
            client.reset()  # openpi's reset sends nothing: the connection goes on
            np.testing.assert_array_equal(client.infer(obs)["actions"][0], want.action)
        finally:
            client.close()


@pytest.mark.mujoco
def test_a_dropped_client_does_not_stop_the_server(served):
    _, _, log, server = served
    rec = log[0]
    request = packb({"type": "act", "observation": {"depth": rec["depth"],
                                                    "robot_state": rec["robot_state"]}})
    for _ in range(2):  # a request sent, then the socket torn down without a close frame
        ws = _raw(server.url)
        ws.send(request)
        ws.socket.shutdown(socket.SHUT_RDWR)
        ws.socket.close()
    with PolicyClient(server.url, timeout=60) as client:
        assert client.health()["status"] == "ok"
        assert client.act({"depth": rec["depth"], "robot_state": rec["robot_state"]})[
            "action"].shape == (4,)


@pytest.mark.mujoco
def test_the_command_line_serves_a_run_directory(served):
    """``python -m lift3d_rl.serve RUN`` (API key from the environment): an ``act`` and an
    openpi-style ``infer`` through it give the in-process ``DeployedPolicy.act`` action on
    the same frame; ``GET /healthz`` answers 200."""
    import urllib.request

    from openpi_wire import OpenpiStyleClient

    run, _, log, _ = served
    rec = log[2]
    obs = {"depth": rec["depth"], "robot_state": rec["robot_state"]}
    want = served[3].policy.session().act(obs)  # in-process, an episode of its own
    env = {**os.environ, "LIFT3D_SERVE_API_KEY": "s3cret",
           "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.Popen([sys.executable, "-m", "lift3d_rl.serve", str(run), "--port", "0",
                             "--torch-threads", "1"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    try:
        url, lines, deadline = None, [], time.monotonic() + 240
        while url is None and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            match = re.search(r"serving on (ws://\S+)", line)
            url = match.group(1) if match else None
        assert url, "".join(lines)[-3000:]
        assert "an API key" in lines[-1]
        with PolicyClient(url, timeout=60, api_key="s3cret") as client:
            assert client.health()["checkpoint"].endswith("best.pt")
            client.reset()
            out = client.act(obs)
        np.testing.assert_array_equal(out["action"], want.action)
        np.testing.assert_array_equal(out["physical"]["ee_displacement"],
                                      want.physical["ee_displacement"])
        openpi = OpenpiStyleClient(url, api_key="s3cret")
        try:
            np.testing.assert_array_equal(openpi.infer(obs)["actions"], want.action[None])
        finally:
            openpi.close()
        health = url.replace("ws://", "http://") + "/healthz"
        with urllib.request.urlopen(health, timeout=30) as reply:
            assert reply.status == 200 and reply.read() == b"OK\n"
    finally:
        proc.terminate()
        proc.wait(timeout=30)
