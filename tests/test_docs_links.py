"""Every document the README, the docs and the docstrings cite ships with the project."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# a relative path to a markdown file: `docs/x.md`, (docs/x.md), notes/x.md, ...
_CITED = re.compile(r"(?<![\w/.:-])((?:[\w.-]+/)+[\w.-]+\.md)\b")


def _sources() -> list[Path]:
    files = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    for folder in ("src", "recipes", "benchmarks"):
        files += sorted((ROOT / folder).rglob("*.py"))
    return files


def test_every_cited_markdown_file_exists():
    missing = []
    for path in _sources():
        for cited in _CITED.findall(path.read_text(encoding="utf-8")):
            if cited.startswith(("http", "www.")):
                continue
            if not ((ROOT / cited).is_file() or (path.parent / cited).is_file()):
                missing.append(f"{path.relative_to(ROOT)} cites {cited}")
    assert not missing, "\n".join(missing)


def test_the_docs_the_readme_relies_on_are_linked():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    for doc in ("docs/official-differences.md", "docs/reference-run.md"):
        assert (ROOT / doc).is_file()
        assert doc in readme, f"the README does not link {doc}"
