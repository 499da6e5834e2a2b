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
from lift3d_rl.deploy import load_policy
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

    ws = connect(url, open_timeout=60, compression=None, max_size=None, proxy=None)
    assert unpackb(ws.recv(timeout=60))["type"] == "metadata"
    return ws


@pytest.mark.mujoco
def test_malformed_requests_get_error_replies_and_serving_goes_on(served):
    _, _, log, server = served
    ws = _raw(server.url)
    try:
        for message, kind in [(b"\xc1\x00garbage", "not a msgpack message"),
                              ("a text frame", "text frame"),
                              (packb([1, 2]), 'a map with a "type"'),
                              (packb({"type": "fly"}), "unknown request type 'fly'"),
                              (packb({"type": "act", "observation": {"depth": np.zeros(3)}}),
                               "ObservationError"),
                              (packb({"type": "act", "observation": {}, "extra": 1}),
                               "unknown act fields")]:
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
    finally:
        ws.close()
    with PolicyClient(server.url, timeout=60) as client, pytest.raises(
            PolicyServerError, match=r"ObservationError: .*lacks 'robot_state'"):
        client.act({"depth": log[0]["depth"]})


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
    run = served[0]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "src"),
                                                        os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.Popen([sys.executable, "-m", "lift3d_rl.serve", str(run), "--port", "0"],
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
        with PolicyClient(url, timeout=60) as client:
            assert client.health()["checkpoint"].endswith("best.pt")
            assert client.get_metadata()["num_points"] == client.metadata["num_points"]
    finally:
        proc.terminate()
        proc.wait(timeout=30)
