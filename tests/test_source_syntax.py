"""Every Python file of the repository compiles without a warning on the running Python.

Python 3.12 turned an invalid escape sequence in a plain string (``"\\ "``, ``"\\d"``) from a
DeprecationWarning, raised only when a file is first compiled (a cached .pyc hides it),
into a SyntaxWarning printed on every fresh import; a later Python makes it a SyntaxError.
The suite runs on 3.11 and 3.12, so the check compiles the sources itself with every
warning turned into an error.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = ("src", "tests", "recipes", "scripts", "benchmarks", "integrations")


def _sources() -> list[Path]:
    return sorted(p for folder in FOLDERS for p in (ROOT / folder).rglob("*.py"))


def compile_warnings(source: str, filename: str) -> list[str]:
    """The warnings (or the syntax error) compiling ``source`` raises, as readable lines."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            compile(source, filename, "exec", dont_inherit=True)
        except (SyntaxError, SyntaxWarning, DeprecationWarning) as err:
            line = getattr(err, "lineno", None)
            return [f"{filename}:{line}: {type(err).__name__}: {err}"]
    return []


def test_the_check_sees_an_invalid_escape_sequence() -> None:
    bad = 'def f():\n    """a ``ModuleList``\\ s of blocks"""\n'
    assert compile_warnings(bad, "bad.py"), "an invalid escape sequence must be reported"
    assert compile_warnings(bad.replace('"""a', 'r"""a'), "good.py") == []


def test_every_source_file_compiles_without_warnings() -> None:
    files = _sources()
    assert len(files) > 50, f"found only {len(files)} Python files under {FOLDERS}"
    problems = [msg for path in files
                for msg in compile_warnings(path.read_text(encoding="utf-8"),
                                            str(path.relative_to(ROOT)))]
    if problems:
        pytest.fail("fix these (a raw string r\"...\" or a doubled backslash):\n"
                    + "\n".join(problems))
