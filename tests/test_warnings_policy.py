"""The test run's warning policy (pyproject's ``filterwarnings``): a deprecation that our
own code raises or triggers is an error, so no old name or deprecated call can hide."""

from __future__ import annotations

import importlib
import warnings

import pytest


def test_a_deprecation_in_a_test_is_an_error():
    with pytest.raises(DeprecationWarning, match="old name"):
        warnings.warn("old name", DeprecationWarning, stacklevel=1)
    with pytest.raises(PendingDeprecationWarning, match="old name"):
        warnings.warn("old name", PendingDeprecationWarning, stacklevel=1)


def test_a_deprecation_attributed_to_the_package_is_an_error():
    # warn_explicit attributes the warning to a lift3d_rl module, as a stacklevel that
    # points into the package does (a deprecated third-party call made by our code)
    with pytest.raises(DeprecationWarning, match="deprecated call"):
        warnings.warn_explicit("deprecated call", DeprecationWarning, "geometry.py", 1,
                               module="lift3d_rl.geometry")


@pytest.mark.parametrize("old", ["lift3d_rl.catalog", "lift3d_rl.results", "lift3d_rl.multitask",
                                 "lift3d_rl.validate", "lift3d_rl.training.metrics"])
def test_the_aliases_of_moved_modules_are_gone(old):
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module(old)
