"""Choose MuJoCo's off-screen GL back-end before ``mujoco`` is first imported.

MuJoCo reads ``MUJOCO_GL`` once, when ``mujoco`` is imported, so the choice must be made
before anything (metaworld, gymnasium's MuJoCo envs, ...) imports it. The rules:

1. A user-set ``MUJOCO_GL`` is respected as it is.
2. Otherwise ``egl`` and then ``osmesa`` are probed, each in a subprocess with a timeout
   (a crashing or hanging driver cannot take the caller down). A back-end is accepted only
   if a tiny known scene renders with real content: finite, non-constant depth that is
   mostly nearer than the far plane, and a non-uniform RGB frame.
3. The choice is cached in-process and exported through ``os.environ`` (so worker
   processes inherit it without probing again); ``PYOPENGL_PLATFORM`` is set to match.
4. If nothing works, :class:`MujocoGLError` says what to install.
"""

from __future__ import annotations

import logging
import os
import subprocess
import sys
import warnings

__all__ = ["MujocoGLError", "configure_mujoco_gl", "probe_backend", "BACKENDS"]

logger = logging.getLogger(__name__)

BACKENDS: tuple[str, ...] = ("egl", "osmesa")
"""Head-less back-ends probed in order when ``MUJOCO_GL`` is unset."""

_PROBED_FLAG = "LIFT3D_RL_MUJOCO_GL_PROBED"
_chosen: str | None = None

# A lit box on a plane, seen from a fixed camera: depth must vary and stay near.
_PROBE_SCRIPT = r"""
import sys
import numpy as np
import mujoco
xml = '''<mujoco><worldbody>
<light pos="0 0 3" dir="0 0 -1"/>
<geom type="plane" size="1 1 0.1" rgba="0.2 0.3 0.8 1"/>
<geom type="box" pos="0 0 0.1" size="0.1 0.1 0.1" rgba="0.9 0.2 0.1 1"/>
<camera name="cam" pos="0 -0.8 0.8" xyaxes="1 0 0 0 0.7 0.7"/>
</worldbody></mujoco>'''
model = mujoco.MjModel.from_xml_string(xml)
data = mujoco.MjData(model)
mujoco.mj_forward(model, data)
r = mujoco.Renderer(model, 32, 32)
r.update_scene(data, camera="cam")
rgb = r.render().copy()
r.enable_depth_rendering()
r.update_scene(data, camera="cam")
depth = r.render().copy()
r.close()
far = model.vis.map.zfar * model.stat.extent
ok = (np.isfinite(depth).all() and depth.std() > 1e-3 and (depth < 0.5 * far).mean() > 0.5
      and rgb.reshape(-1, 3).std(0).max() > 1.0)
print("LIFT3D_GL_OK" if ok else "LIFT3D_GL_BAD depth=[%g, %g] rgb_std=%g"
      % (depth.min(), depth.max(), rgb.std()))
sys.exit(0 if ok else 3)
"""


class MujocoGLError(RuntimeError):
    """No working off-screen GL back-end for MuJoCo."""


def probe_backend(backend: str, timeout: float = 60.0) -> tuple[bool, str]:
    """Render a known scene with ``backend`` in a subprocess and check its content.

    Args:
        backend: a ``MUJOCO_GL`` value (``"egl"``, ``"osmesa"``, ``"glfw"``).
        timeout: seconds before the probe counts as failed (hanging drivers).

    Returns:
        ``(ok, detail)``; ``detail`` is the probe's last output line or the failure reason.
    """
    env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
    try:
        proc = subprocess.run(
            [sys.executable, "-c", _PROBE_SCRIPT],
            env=env,
            capture_output=True,
            text=True,
            timeout=timeout,
        )
    except subprocess.TimeoutExpired:
        return False, f"timed out after {timeout:.0f} s"
    lines = (proc.stdout + proc.stderr).strip().splitlines()
    detail = lines[-1] if lines else f"exit code {proc.returncode}"
    return proc.returncode == 0 and "LIFT3D_GL_OK" in proc.stdout, detail


def configure_mujoco_gl(timeout: float = 60.0) -> str:
    """Set ``MUJOCO_GL`` (and ``PYOPENGL_PLATFORM``) before MuJoCo is imported; idempotent.

    Args:
        timeout: per-back-end probe timeout in seconds.

    Returns:
        The back-end in use (``os.environ["MUJOCO_GL"]``).

    Raises:
        MujocoGLError: neither EGL nor OSMesa renders real content; the message names the
            system packages to install.
    """
    global _chosen
    if _chosen is not None:
        return _chosen
    user = os.environ.get("MUJOCO_GL")
    if user:
        # Respect the user's (or a parent process's probed) choice without probing.
        if os.environ.get(_PROBED_FLAG) != user:
            logger.info("MUJOCO_GL=%s set by the user; not probing", user)
        if user in BACKENDS:
            os.environ.setdefault("PYOPENGL_PLATFORM", user)
        _chosen = user
        return user
    if "mujoco" in sys.modules:
        warnings.warn(
            "mujoco was imported before lift3d_rl.envs.gl.configure_mujoco_gl(); its GL "
            "back-end is already fixed for this process. Call configure_mujoco_gl() (or "
            "import lift3d_rl.envs) before importing mujoco, metaworld or gymnasium's "
            "MuJoCo envs.",
            RuntimeWarning,
            stacklevel=2,
        )
    failures = []
    for backend in BACKENDS:
        ok, detail = probe_backend(backend, timeout=timeout)
        if ok:
            os.environ["MUJOCO_GL"] = backend
            os.environ["PYOPENGL_PLATFORM"] = backend
            os.environ[_PROBED_FLAG] = backend
            logger.info("MUJOCO_GL=%s chosen by probing", backend)
            _chosen = backend
            return backend
        failures.append(f"{backend}: {detail}")
    raise MujocoGLError(
        "No head-less MuJoCo GL back-end renders real content ("
        + "; ".join(failures)
        + "). Install EGL or OSMesa, e.g. `apt-get install libegl1 libosmesa6`, "
        "or set MUJOCO_GL explicitly (egl, osmesa or glfw)."
    )
