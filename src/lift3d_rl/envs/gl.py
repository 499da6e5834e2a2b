"""Choose MuJoCo's off-screen GL back-end where an env or a renderer is built.

Nothing here runs at import: the env builders (``make_raw_metaworld``, ``make_raw_adroit``)
and the renderers (:class:`~lift3d_rl.envs.transforms.MujocoDepthRender`,
:class:`~lift3d_rl.data.frames.sim.SceneRenderer`) call :func:`configure_mujoco_gl` just
before they need GL, so ``import mujoco`` (which ``torchrl.envs`` does) may come first.
The rules:

1. A user-set ``MUJOCO_GL`` is respected as it is.
2. Otherwise ``egl`` and then ``osmesa`` are probed, each in a subprocess with a timeout
   (a crashing or hanging driver cannot take the caller down). A back-end is accepted only
   if a tiny known scene renders with real content: finite, non-constant depth that is
   mostly nearer than the far plane, and a non-uniform RGB frame.
3. The choice is cached in-process and exported through ``os.environ`` (so worker
   processes inherit it without probing again); ``PYOPENGL_PLATFORM`` is set to match.
4. If nothing works, :class:`MujocoGLError` says what to install.

Why a late choice works: of the three readers of these variables, two read them late and
one is re-pointed here.

- gymnasium's ``OffScreenViewer`` (``env.render()`` of MetaWorld and Adroit) reads
  ``MUJOCO_GL`` when the viewer is created and imports ``mujoco.egl`` / ``mujoco.osmesa``
  then.
- PyOpenGL picks its platform (``PYOPENGL_PLATFORM``) at its first import, which
  ``mujoco.egl`` / ``mujoco.osmesa`` do when a context is first made; ``import mujoco``
  with ``MUJOCO_GL`` unset imports only ``mujoco.glfw``, which does not import PyOpenGL.
  If PyOpenGL was imported earlier on another platform, :func:`configure_mujoco_gl`
  raises :class:`MujocoGLError` naming the fix.
- ``mujoco.Renderer`` takes its context class from ``mujoco.gl_context.GLContext``, which
  ``import mujoco`` binds from ``MUJOCO_GL`` (``glfw`` when unset, which fails without a
  display). :func:`configure_mujoco_gl` re-binds it (and ``mujoco.GLContext``) to the
  chosen back-end's class when mujoco was imported first, exactly as ``import mujoco``
  would have with ``MUJOCO_GL`` set.
"""

from __future__ import annotations

import importlib
import logging
import os
import subprocess
import sys

__all__ = ["MujocoGLError", "configure_mujoco_gl", "probe_backend", "BACKENDS"]

logger = logging.getLogger(__name__)

BACKENDS: tuple[str, ...] = ("egl", "osmesa")
"""Head-less back-ends probed in order when ``MUJOCO_GL`` is unset."""

_PROBED_FLAG = "LIFT3D_RL_MUJOCO_GL_PROBED"
_CONTEXT_MODULES = {"egl": "mujoco.egl", "osmesa": "mujoco.osmesa", "glfw": "mujoco.glfw"}
"""``MUJOCO_GL`` value -> the module whose ``GLContext`` ``import mujoco`` binds for it."""
_PYOPENGL_PLATFORMS = {"egl": ("egl", {"EGLPlatform", "LinuxPlatform"}),
                       "osmesa": ("osmesa", {"OSMesaPlatform"})}
"""Back-end -> the ``PYOPENGL_PLATFORM`` its context needs, and the PyOpenGL platform
classes that serve it (PyOpenGL 4's ``LinuxPlatform`` does GLX and EGL; 3.x has
``EGLPlatform``)."""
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
    """Choose ``MUJOCO_GL`` (and ``PYOPENGL_PLATFORM``) and point mujoco at it; idempotent.

    Call it where GL is about to be needed (building an env or a renderer); it may run
    after ``import mujoco``.

    Args:
        timeout: per-back-end probe timeout in seconds.

    Returns:
        The back-end in use (``os.environ["MUJOCO_GL"]``).

    Raises:
        MujocoGLError: neither EGL nor OSMesa renders real content (the message names the
            system packages to install), or PyOpenGL was already imported on a platform
            the chosen back-end cannot use.
    """
    global _chosen
    if _chosen is None:
        _chosen = _choose(timeout)
    _bind_mujoco_context(_chosen)
    return _chosen


def _choose(timeout: float) -> str:
    user = os.environ.get("MUJOCO_GL")
    if user:
        # Respect the user's (or a parent process's probed) choice without probing.
        if os.environ.get(_PROBED_FLAG) != user:
            logger.info("MUJOCO_GL=%s set by the user; not probing", user)
        if user in BACKENDS:
            os.environ.setdefault("PYOPENGL_PLATFORM", user)
        return user
    failures = []
    for backend in BACKENDS:
        ok, detail = probe_backend(backend, timeout=timeout)
        if ok:
            os.environ["MUJOCO_GL"] = backend
            os.environ["PYOPENGL_PLATFORM"] = backend
            os.environ[_PROBED_FLAG] = backend
            logger.info("MUJOCO_GL=%s chosen by probing", backend)
            return backend
        failures.append(f"{backend}: {detail}")
    raise MujocoGLError(
        "No head-less MuJoCo GL back-end renders real content ("
        + "; ".join(failures)
        + "). Install EGL or OSMesa, e.g. `apt-get install libegl1 libosmesa6`, "
        "or set MUJOCO_GL explicitly (egl, osmesa or glfw)."
    )


def _bind_mujoco_context(backend: str) -> None:
    """Make ``mujoco.Renderer`` use ``backend``'s context when mujoco was imported first.

    Nothing is imported when mujoco is not imported yet: it will read ``MUJOCO_GL`` itself.
    Values other than egl/osmesa/glfw (``disable``, ``cgl``, ...) are left to mujoco.
    """
    module = _CONTEXT_MODULES.get(backend.lower())
    gl_context = sys.modules.get("mujoco.gl_context")
    if module is None or gl_context is None:
        return
    current = getattr(gl_context, "GLContext", None)
    if current is not None and current.__module__ == module:
        return
    _check_pyopengl_platform(backend)
    try:
        context_class = importlib.import_module(module).GLContext
    except ImportError as err:  # e.g. PYOPENGL_PLATFORM set to another platform
        raise MujocoGLError(f"cannot use MUJOCO_GL={backend}: {err}") from err
    gl_context.GLContext = context_class  # type: ignore[attr-defined]
    mujoco = sys.modules.get("mujoco")
    if mujoco is not None:
        mujoco.GLContext = context_class  # type: ignore[attr-defined]
    logger.info("mujoco was imported before the GL choice; its GLContext is now %s", module)


def _check_pyopengl_platform(backend: str) -> None:
    """Raise if PyOpenGL was imported on a platform ``backend``'s context cannot use."""
    platform = sys.modules.get("OpenGL.platform")
    if backend not in _PYOPENGL_PLATFORMS or platform is None:
        return
    wanted, serving = _PYOPENGL_PLATFORMS[backend]
    loaded = type(getattr(platform, "PLATFORM", None)).__name__
    if loaded not in serving:
        raise MujocoGLError(
            f"PyOpenGL was imported on its {loaded} platform before MuJoCo's GL back-end "
            f"was chosen ({backend}); PyOpenGL fixes its platform at its first import. Set "
            f"MUJOCO_GL={backend} and PYOPENGL_PLATFORM={wanted} in the environment (or "
            "call lift3d_rl.envs.gl.configure_mujoco_gl() before importing OpenGL)."
        )
