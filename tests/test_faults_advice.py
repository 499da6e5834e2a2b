"""No error or warning tells the user to delete their data.

A dataset, a recording or a run may be someone's only copy: a message about it says what it
is and the non-destructive fix (make it again in place with the command's overwrite option,
or elsewhere to keep this copy), never "delete it". The scan reads every string literal of
the library and the recipes (docstrings excepted); the triggers check the messages users
see for broken datasets.
"""

from __future__ import annotations

import ast
import json
import re
from pathlib import Path

import pytest
from test_data_storage import make_demo_td

from lift3d_rl.data import storage, view
from lift3d_rl.data.storage import DatasetCorruptedError

ROOT = Path(__file__).resolve().parents[1]
ADVICE = re.compile(r"\b(delete|remove|erase|wipe)\b|\brm\s+-", re.IGNORECASE)


def _docstring_ids(tree: ast.AST) -> set[int]:
    ids = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            first = node.body[0] if node.body else None
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                ids.add(id(first.value))
    return ids


def advice_to_delete(path: Path, root: Path = ROOT) -> list[str]:
    """``file:line: text`` of each non-docstring string literal in ``path`` advising it."""
    tree = ast.parse(path.read_text(), filename=str(path))
    docs = _docstring_ids(tree)
    return sorted(f"{path.relative_to(root)}:{node.lineno}: {node.value.strip()[:80]!r}"
                  for node in ast.walk(tree)
                  if isinstance(node, ast.Constant) and isinstance(node.value, str)
                  and id(node) not in docs and ADVICE.search(node.value))


def test_the_scan_finds_advice_in_messages_and_not_in_docstrings(tmp_path):
    planted = tmp_path / "m.py"
    planted.write_text('"""Docstrings may say delete."""\n'
                       'def f(p):\n    raise ValueError(f"{p} is broken; delete it and re-run")\n'
                       'def g():\n    return "nothing was deleted, not even by rm -rf"\n')
    hits = advice_to_delete(planted, tmp_path)
    assert [h.split(": ")[0] for h in hits] == ["m.py:3", "m.py:5"]


def test_no_message_of_the_library_or_recipes_advises_deleting_anything():
    files = sorted((ROOT / "src").rglob("*.py")) + sorted((ROOT / "recipes").rglob("*.py"))
    assert len(files) > 100
    hits = [h for f in files for h in advice_to_delete(f)]
    assert not hits, "messages that advise deleting (say what it is and the non-destructive " \
        "fix instead):\n" + "\n".join(hits)


@pytest.fixture
def dataset(tmp_path):
    return storage.write_dataset(tmp_path / "demos", {"train": make_demo_td()},
                                 {"suite": "metaworld"})


def _break(path: Path, how: str) -> None:
    meta_file = path / storage.METADATA_FILE
    if how == "incomplete":
        meta_file.write_text(json.dumps({**json.loads(meta_file.read_text()), "complete": False}))
    elif how == "truncated":
        meta_file.write_text("{trunc")
    else:  # a flipped byte
        victim = next(p for p in sorted((path / "train").iterdir()) if p.stat().st_size)
        raw = bytearray(victim.read_bytes())
        raw[0] ^= 0xFF
        victim.write_bytes(bytes(raw))


@pytest.mark.parametrize("how", ["incomplete", "truncated"])
def test_a_broken_dataset_is_to_be_made_again_not_deleted(dataset, how):
    _break(dataset, how)
    for command in (None, "python recipes/collect_metaworld.py env.task=x"):
        with pytest.raises(DatasetCorruptedError) as err:
            storage.read_metadata(dataset, command=command)
        msg = str(err.value)
        assert not ADVICE.search(msg) and "again" in msg and "keep this copy" in msg
        assert (command or "overwrite") in msg
    with pytest.raises(DatasetCorruptedError) as err:
        view.load_episode(dataset, "train", 0)
    assert not ADVICE.search(str(err.value)) and "--overwrite" in str(err.value)
    assert dataset.is_dir()


def test_a_damaged_file_is_to_be_made_again_not_deleted(dataset):
    _break(dataset, "flipped")
    with pytest.raises(DatasetCorruptedError, match="checksums") as err:
        view.load_episode(dataset, "train", 0)
    assert not ADVICE.search(str(err.value)) and "damaged after it was written" in str(err.value)
    with pytest.raises(DatasetCorruptedError, match="checksums") as err:
        storage.verify_files(dataset, storage.read_metadata(dataset))
    assert not ADVICE.search(str(err.value)) and "keep this copy" in str(err.value)
