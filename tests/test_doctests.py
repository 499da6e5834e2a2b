"""The docstring examples of the point-cloud transforms, the perturbations and the DP3
windows run as tests: an example that no longer holds (e.g. a reversed history) fails.

Every module under ``lift3d_rl.envs.transforms`` and ``lift3d_rl.envs.perturb``, and
``lift3d_rl.data.sequences``, is searched; each docstring with examples is one test. The
examples see their module's names plus ``torch``, ``np`` and ``TensorDict``.
"""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import numpy as np
import pytest
import torch
from tensordict import TensorDict

PACKAGES = ("lift3d_rl.cameras", "lift3d_rl.envs.transforms", "lift3d_rl.envs.perturb")
MODULES = ("lift3d_rl.data.sequences",)
# examples that need a built MuJoCo env (a MetaWorld scene) to run
NEEDS_AN_ENV = {"lift3d_rl.envs.transforms.depth.MujocoDepthRender"}
# docstrings that must be found (a discovery that finds nothing must not pass)
EXPECTED = {
    "lift3d_rl.cameras.calibration",
    "lift3d_rl.cameras.pinhole",
    "lift3d_rl.cameras.rig",
    "lift3d_rl.data.sequences",
    "lift3d_rl.envs.transforms.crop.CropBox",
    "lift3d_rl.envs.transforms.history.ObservationHistory",
    "lift3d_rl.envs.transforms.sampling.FarthestPointSample",
    "lift3d_rl.envs.perturb.noise.DepthNoise",
}
GLOBS = {"torch": torch, "np": np, "TensorDict": TensorDict}
FLAGS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE


def _module_names() -> list[str]:
    names = list(MODULES)
    for package in PACKAGES:
        pkg = importlib.import_module(package)
        names.append(package)
        names += [f"{package}.{m.name}" for m in pkgutil.iter_modules(pkg.__path__)]
    return sorted(set(names))


def _doctests() -> dict[str, doctest.DocTest]:
    found: dict[str, doctest.DocTest] = {}
    finder = doctest.DocTestFinder()
    for name in _module_names():
        module = importlib.import_module(name)
        for test in finder.find(module, extraglobs=GLOBS):
            # re-exports are found again under the package: keep the defining module's
            if test.examples and test.name not in found:
                found[test.name] = test
    return found


DOCTESTS = _doctests()


def test_the_examples_are_found():
    assert EXPECTED <= set(DOCTESTS), sorted(EXPECTED - set(DOCTESTS))
    assert NEEDS_AN_ENV <= set(DOCTESTS)  # the skip list names real docstrings


@pytest.mark.parametrize("name", sorted(DOCTESTS))
def test_docstring_examples(name):
    if name in NEEDS_AN_ENV:
        pytest.skip("the example renders a built MuJoCo env")
    test = DOCTESTS[name]
    test.globs = {**test.globs}  # each run starts from the module's names
    runner = doctest.DocTestRunner(optionflags=FLAGS)
    report: list[str] = []
    runner.run(test, out=report.append)
    assert runner.failures == 0, "".join(report)
