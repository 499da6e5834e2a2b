"""MUJOCO_GL selection: the user's value wins, probes decide otherwise, clear failure."""

from __future__ import annotations

import pytest

from lift3d_rl.envs import gl


@pytest.fixture
def fresh_gl(monkeypatch):
    """Forget the in-process choice and restore the GL environment variables afterwards."""
    monkeypatch.setattr(gl, "_chosen", None)
    for var in ("MUJOCO_GL", "PYOPENGL_PLATFORM", gl._PROBED_FLAG):
        monkeypatch.delenv(var, raising=False)
    for name in ("mujoco", "mujoco.gl_context"):  # restored afterwards
        monkeypatch.delitem(gl.sys.modules, name, raising=False)
    return monkeypatch


def test_user_value_is_respected_without_probing(fresh_gl):
    fresh_gl.setenv("MUJOCO_GL", "osmesa")

    def no_probe(*args, **kwargs):
        raise AssertionError("must not probe when MUJOCO_GL is set")

    fresh_gl.setattr(gl, "probe_backend", no_probe)
    assert gl.configure_mujoco_gl() == "osmesa"
    assert gl.os.environ["PYOPENGL_PLATFORM"] == "osmesa"


def test_falls_back_to_osmesa_and_exports_the_choice(fresh_gl):
    calls = []

    def fake_probe(backend, timeout=60.0):
        calls.append(backend)
        return backend == "osmesa", "ok" if backend == "osmesa" else "EGLError"

    fresh_gl.setattr(gl, "probe_backend", fake_probe)
    assert gl.configure_mujoco_gl() == "osmesa"
    assert calls == ["egl", "osmesa"]
    assert gl.os.environ["MUJOCO_GL"] == "osmesa"  # inherited by worker processes
    assert gl.configure_mujoco_gl() == "osmesa" and calls == ["egl", "osmesa"]  # cached


def test_no_working_backend_names_what_to_install(fresh_gl):
    fresh_gl.setattr(gl, "probe_backend", lambda backend, timeout=60.0: (False, "no library"))
    with pytest.raises(gl.MujocoGLError, match="apt-get install libegl1 libosmesa6"):
        gl.configure_mujoco_gl()


def test_rebinds_the_renderer_context_when_mujoco_was_imported_first(fresh_gl):
    """``import mujoco`` with MUJOCO_GL unset binds glfw's context; the late choice re-binds."""
    import types

    gl_context = types.ModuleType("mujoco.gl_context")
    glfw_context = type("GLContext", (), {"__module__": "mujoco.glfw"})
    gl_context.GLContext = glfw_context
    fake_mujoco = types.ModuleType("mujoco")
    fake_mujoco.GLContext = glfw_context
    osmesa = types.ModuleType("mujoco.osmesa")
    osmesa.GLContext = type("GLContext", (), {"__module__": "mujoco.osmesa"})
    for name, module in (("mujoco", fake_mujoco), ("mujoco.gl_context", gl_context),
                         ("mujoco.osmesa", osmesa)):
        fresh_gl.setitem(gl.sys.modules, name, module)
    fresh_gl.delitem(gl.sys.modules, "OpenGL.platform", raising=False)
    fresh_gl.setattr(gl, "probe_backend", lambda backend, timeout=60.0: (backend == "osmesa", ""))
    assert gl.configure_mujoco_gl() == "osmesa"
    assert gl_context.GLContext is osmesa.GLContext and fake_mujoco.GLContext is osmesa.GLContext


def test_pyopengl_on_another_platform_names_the_fix(fresh_gl):
    import types

    gl_context = types.ModuleType("mujoco.gl_context")
    gl_context.GLContext = type("GLContext", (), {"__module__": "mujoco.glfw"})
    fresh_gl.setitem(gl.sys.modules, "mujoco.gl_context", gl_context)
    linux = type("LinuxPlatform", (), {})
    fresh_gl.setitem(gl.sys.modules, "OpenGL.platform", types.SimpleNamespace(PLATFORM=linux()))
    fresh_gl.setenv("MUJOCO_GL", "osmesa")
    with pytest.raises(gl.MujocoGLError, match="PYOPENGL_PLATFORM=osmesa"):
        gl.configure_mujoco_gl()


@pytest.mark.mujoco
def test_real_probe_accepts_a_working_backend_and_rejects_a_bogus_one():
    ok, detail = gl.probe_backend("not-a-backend", timeout=60)
    assert not ok and "not-a-backend" in detail
    results = [gl.probe_backend(b, timeout=60)[0] for b in gl.BACKENDS]
    assert any(results)
