"""Every ```python block of README.md and of docs/**/*.md runs as written, each in a fresh
process.

A block runs in an empty temporary directory with this checkout's ``src`` on the path,
no ``MUJOCO_GL`` set (as in a user's new shell: the block itself must import things in
the order that picks the GL back-end) and the hub offline. It must exit 0 and print no
traceback (not even an "Exception ignored" at exit). A block that is genuinely long is
marked with ``<!-- readme-test: slow -->`` on the line before it and then runs under
``-m slow``; every block runs under some test. A block that appears word for word in two
documents (the README's example, repeated on its docs page) runs once, under the id of its
first place. Blocks of other languages (bash, yaml, text) are not run: the bash commands are
the recipes' and scripts' own, which their tests run.
"""

from __future__ import annotations

import dataclasses
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
# README.md first, then the documentation site's pages
DOCUMENTS = [README, *sorted((ROOT / "docs").rglob("*.md"))]
MARK = re.compile(r"^<!--\s*readme-test:\s*([\w\s,-]+?)\s*-->$")
TAGS = {"slow"}


@dataclasses.dataclass(frozen=True)
class Block:
    line: int  # 1-based line of the opening fence
    code: str
    tags: frozenset[str]
    where: str = ""  # "README.md:12", "docs/envs.md:40"


def python_blocks(text: str, name: str = "README.md") -> list[Block]:
    """The ```python blocks of a Markdown text, with the tags of a marker line right above."""
    lines = text.splitlines()
    blocks, i = [], 0
    while i < len(lines):
        if lines[i].strip() == "```python":
            start = i
            prev = next((lines[j].strip() for j in range(i - 1, -1, -1) if lines[j].strip()),
                        "")
            match = MARK.match(prev)
            tags = frozenset(t.strip() for t in match.group(1).split(",")) if match else frozenset()
            i += 1
            body = []
            while i < len(lines) and lines[i].strip() != "```":
                body.append(lines[i])
                i += 1
            if i == len(lines):
                raise ValueError(f"{name}:{start + 1}: python block never closed")
            blocks.append(Block(start + 1, "\n".join(body) + "\n", tags, f"{name}:{start + 1}"))
        i += 1
    return blocks


def all_blocks() -> list[Block]:
    """The python blocks of every document, each distinct code once (its first place)."""
    seen: dict[str, Block] = {}
    for path in DOCUMENTS:
        name = path.relative_to(ROOT).as_posix()
        for block in python_blocks(path.read_text(encoding="utf-8"), name):
            if block.code in seen:
                if block.tags != seen[block.code].tags:
                    raise ValueError(f"{block.where}: the same block as {seen[block.code].where} "
                                     "with other tags")
                continue
            seen[block.code] = block
    return list(seen.values())


BLOCKS = all_blocks()


def _params():
    return [pytest.param(b, id=b.where.replace("/", "-"),
                         marks=[pytest.mark.mujoco] + ([pytest.mark.slow] if "slow" in b.tags
                                                       else []))
            for b in BLOCKS]


def test_parser_finds_blocks_and_markers():
    text = ("a\n```python\nx = 1\n```\n<!-- readme-test: slow -->\n\n```python\ny = 2\n```\n"
            "```bash\nls\n```\n")
    blocks = python_blocks(text)
    assert [(b.line, b.code, b.tags, b.where) for b in blocks] == [
        (2, "x = 1\n", frozenset(), "README.md:2"),
        (7, "y = 2\n", frozenset({"slow"}), "README.md:7")]
    with pytest.raises(ValueError, match="docs/x.md:1: python block never closed"):
        python_blocks("```python\nx = 1\n", "docs/x.md")


def test_every_block_is_valid_python_with_known_tags():
    assert any(b.where.startswith("README.md:") for b in BLOCKS), "README.md lost its example"
    assert len(BLOCKS) >= 8, "the docs lost their python examples"
    for block in BLOCKS:
        compile(block.code, block.where, "exec")
        assert block.tags <= TAGS, f"{block.where}: unknown tags {block.tags - TAGS}"


def test_every_document_with_python_blocks_is_covered():
    """Each document's python blocks are all run (or are a copy of one run elsewhere)."""
    run = {b.code for b in BLOCKS}
    for path in DOCUMENTS:
        name = path.relative_to(ROOT).as_posix()
        for block in python_blocks(path.read_text(encoding="utf-8"), name):
            assert block.code in run, f"{block.where} is not run"


@pytest.mark.parametrize("block", _params())
def test_readme_block_runs_as_written(block: Block, tmp_path):
    env = {k: v for k, v in os.environ.items()
           if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM") and not k.startswith("LIFT3D_RL_")}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src"), env.get("PYTHONPATH", "")])
    env["HF_HUB_OFFLINE"] = "1"
    script = tmp_path / "block.py"
    script.write_text(block.code)
    out = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=1200)
    where = block.where
    assert out.returncode == 0, f"{where} failed:\n{out.stderr[-4000:]}"
    assert "Traceback" not in out.stderr, f"{where} printed a traceback:\n{out.stderr[-4000:]}"


def test_the_recipe_docstring_gives_the_readmes_quickstart_time():
    """``recipes/bc_metaworld.py``'s usage line quotes the time the README measured."""
    readme = (ROOT / "README.md").read_text()
    measured = re.search(r"the quickstart takes (\d+-\d+) minutes", readme)
    assert measured, "the README no longer states the quickstart's time"
    usage = next(line for line in (ROOT / "recipes" / "bc_metaworld.py").read_text().splitlines()
                 if "# quickstart" in line)
    stated = re.search(r"(\d+(?:-\d+)?) min", usage)
    assert stated and stated.group(1) == measured.group(1), (usage, measured.group(0))


def _setup_block(text: str) -> str:
    block = re.search(r"^## Set-up[^\n]*\n+```bash\n(.*?)^```", text, re.S | re.M)
    assert block, "no '## Set-up' section opening with a ```bash block"
    return block.group(1)


def test_the_setup_commands_are_the_same_everywhere():
    """The README's two set-up commands: CI runs its test command (``.ci/run``, after the
    "keep in sync" line), and the docs' pages that repeat them repeat them exactly."""
    commands = _setup_block(README.read_text())
    lines = [line.split("  #")[0].strip() for line in commands.splitlines()]
    assert len(lines) == 2 and lines[1] == ".venv/bin/python -m pytest -q", lines
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    marker = next(i for i, line in enumerate(ci) if "keep in sync with README.md" in line)
    assert ci[marker + 1].strip() == lines[1], (ci[marker + 1], lines[1])
    for page in ("docs/index.md", "docs/getting-started.md"):
        assert commands in (ROOT / page).read_text(), f"{page} does not repeat the set-up"
