"""The command-line tools: one convention (:mod:`lift3d_rl.console`), each a console script.

Every ``[project.scripts]`` entry of pyproject.toml names a ``main(argv=None) -> int`` that
imports, and whose module answers ``--help`` with status 0 through ``python -m`` (the
other spelling every tool keeps). Read from pyproject rather than from an installed
environment: an editable install made before an entry was added does not have it yet.
"""

from __future__ import annotations

import importlib
import inspect
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from lift3d_rl import console

REPO = Path(__file__).resolve().parents[1]
SCRIPTS: dict[str, str] = tomllib.loads((REPO / "pyproject.toml").read_text())["project"][
    "scripts"]


def _target(spec: str):
    module, _, attr = spec.partition(":")
    return module, getattr(importlib.import_module(module), attr)


def test_the_console_scripts_are_the_argparse_tools():
    assert set(SCRIPTS) == {"lift3d-catalog", "lift3d-check-official", "lift3d-frames-lerobot",
                            "lift3d-import-lerobot", "lift3d-import-zarr", "lift3d-serve"}
    assert all(name.startswith("lift3d-") for name in SCRIPTS)


@pytest.mark.parametrize("script", sorted(SCRIPTS))
def test_every_console_script_resolves_to_a_main_taking_argv(script):
    module, main = _target(SCRIPTS[script])
    assert callable(main) and main.__name__ == "main", module
    argv = inspect.signature(main).parameters["argv"]
    assert argv.default is None and argv.kind is inspect.Parameter.POSITIONAL_OR_KEYWORD
    source = inspect.getsource(sys.modules[module])
    assert 'if __name__ == "__main__":\n    raise SystemExit(main())' in source, module
    assert f'"{script}"' in source, f"{module} builds no parser named {script}"


@pytest.mark.parametrize("script", sorted(SCRIPTS))
def test_help_exits_0_through_python_m(script):
    module = SCRIPTS[script].partition(":")[0].removesuffix(".__main__")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO / "src"),
                                                         os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True,
                         text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.startswith(f"usage: {script} ")
    assert f"python -m {module}" in out.stdout


def test_a_user_error_is_one_line_on_stderr_and_status_2(capsys):
    assert console.fail(ValueError("no such file")) == console.USAGE == 2
    captured = capsys.readouterr()
    assert captured.err == "error: no such file\n" and captured.out == ""
    console.emit("result\n")
    assert capsys.readouterr().out == "result\n"


def test_a_bad_command_line_exits_2_with_usage_on_stderr(capsys):
    from lift3d_rl.reporting import catalog

    with pytest.raises(SystemExit) as exit_:
        catalog.main(["--no-such-option"])
    assert exit_.value.code == 2
    assert capsys.readouterr().err.startswith("usage: lift3d-catalog ")


@pytest.mark.parametrize("module", ["lift3d_rl.serve.__main__", "lift3d_rl.data.frames.lerobot"])
def test_a_missing_input_is_status_2_and_one_error_line(module, tmp_path, capsys):
    """A run or dataset that is not there: ``error: ...`` on stderr, nothing on stdout, no
    traceback (the server and the frames converter raised one before the convention)."""
    main = importlib.import_module(module).main
    assert main([str(tmp_path / "nothing")]) == console.USAGE
    captured = capsys.readouterr()
    assert captured.err.startswith("error: ") and "Traceback" not in captured.err
    assert captured.out == ""


@pytest.mark.mujoco
def test_a_malformed_calibration_file_is_status_2_and_one_error_line(tmp_path, capsys):
    """``lift3d-serve RUN --calibration FILE`` with a file that is no camera: the cameras'
    :class:`~lift3d_rl.cameras.CalibrationError` as one line, no traceback, no server."""
    from deploy_helpers import write_checkpoint

    from lift3d_rl.serve.__main__ import main

    run = write_checkpoint("lift3d", tmp_path / "run")
    bad = tmp_path / "bad.yaml"
    bad.write_text("fx: -3\nfy: banana\n")
    assert main([str(run), "--calibration", str(bad), "--port", "0"]) == console.USAGE
    captured = capsys.readouterr()
    assert captured.err.startswith("error: ") and captured.err.count("\n") == 1
    assert "bad.yaml" in captured.err and "Traceback" not in captured.err
