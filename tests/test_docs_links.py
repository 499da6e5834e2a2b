"""Every document the README, the docs and the docstrings cite ships with the project, and
every relative link of the README and of the docs pages resolves (file and heading)."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
# a relative path to a markdown file: `docs/x.md`, (docs/x.md), notes/x.md, ...
_CITED = re.compile(r"(?<![\w/.:-])((?:[\w.-]+/)+[\w.-]+\.md)\b")
# a Markdown link or image: [text](target) / ![alt](target)
_LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
_FENCE = re.compile(r"^```.*?^```", re.S | re.M)
_CODE = re.compile(r"``.*?``|`[^`\n]*`", re.S)
# pages docs/hooks/api_pages.py generates at build time (tests/test_docs_build.py checks them)
GENERATED = DOCS / "api"


def _pages() -> list[Path]:
    return [ROOT / "README.md", *sorted(DOCS.rglob("*.md"))]


def _sources() -> list[Path]:
    files = _pages()
    for folder in ("src", "recipes", "benchmarks"):
        files += sorted((ROOT / folder).rglob("*.py"))
    return files


def _prose(text: str) -> str:
    """The text outside code blocks and code spans (where links are links)."""
    return _CODE.sub("", _FENCE.sub("", text))


def _slug(heading: str) -> str:
    """The anchor MkDocs (Python-Markdown's toc) gives a heading."""
    from markdown.extensions.toc import slugify

    return slugify(re.sub(r"[`*]", "", heading), "-")


def _anchors(path: Path) -> set[str]:
    text = _FENCE.sub("", path.read_text(encoding="utf-8"))
    return {_slug(m.group(1)) for m in re.finditer(r"^#{1,6}\s+(.*?)\s*#*$", text, re.M)}


def test_every_cited_markdown_file_exists():
    missing = []
    for path in _sources():
        for cited in _CITED.findall(path.read_text(encoding="utf-8")):
            if cited.startswith(("http", "www.")):
                continue
            if (path.parent / cited).resolve().is_relative_to(GENERATED):
                continue
            if not ((ROOT / cited).is_file() or (path.parent / cited).is_file()):
                missing.append(f"{path.relative_to(ROOT)} cites {cited}")
    assert not missing, "\n".join(missing)


def test_every_relative_link_resolves():
    broken = []
    for path in _pages():
        for target in _LINK.findall(_prose(path.read_text(encoding="utf-8"))):
            if re.match(r"[a-z][a-z0-9+.-]*:", target):  # https:, mailto:, ...
                continue
            file, _, anchor = target.partition("#")
            dest = (path.parent / file).resolve() if file else path
            where = f"{path.relative_to(ROOT)} links {target}"
            if dest.is_relative_to(GENERATED):
                continue
            if not dest.exists():
                broken.append(f"{where}: no such file")
            elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
                broken.append(f"{where}: no heading with that anchor")
    assert not broken, "\n".join(broken)


def test_the_parser_sees_links_anchors_and_code():
    text = "[a](x.md#b-c) `[not](y.md)` ``[nor](z.md)``\n```md\n[in](code.md)\n```\n"
    assert _LINK.findall(_prose(text)) == ["x.md#b-c"]
    assert _slug("The `paper` preset: *why*") == "the-paper-preset-why"


def test_the_readme_links_the_docs():
    """The README is the front door: it links the docs' entry pages, and every docs page is
    reachable from the README or from docs/index.md."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    for doc in ("docs/index.md", "docs/getting-started.md", "docs/official-differences.md",
                "docs/reference-run.md", "docs/results/index.md"):
        assert (ROOT / doc).is_file()
        assert f"]({doc}" in readme, f"the README does not link {doc}"
    linked = {(ROOT / t.partition("#")[0]).resolve() for t in _LINK.findall(readme)}
    for index in (DOCS / "index.md", DOCS / "results" / "index.md"):
        linked |= {(index.parent / t.partition("#")[0]).resolve()
                   for t in _LINK.findall(index.read_text(encoding="utf-8"))}
    unlinked = [p.relative_to(ROOT).as_posix() for p in sorted(DOCS.rglob("*.md"))
                if p.resolve() not in linked and p.parent.name != "hooks"]
    assert not unlinked, f"docs pages that neither the README nor an index links: {unlinked}"


def test_results_pages_are_dated_and_name_their_command():
    """docs/results/<YYYY-MM-DD>-<name>.md: one measurement each, with the command that
    reproduces it in a code block before the numbers."""
    pages = sorted((DOCS / "results").glob("*.md"))
    assert len(pages) > 5
    for page in pages:
        if page.name == "index.md":
            continue
        assert re.fullmatch(r"\d{4}-\d{2}-\d{2}-[a-z0-9-]+\.md", page.name), page.name
        text = page.read_text(encoding="utf-8")
        assert "Reproduce with:" in text and "```bash\n" in text, f"{page.name}: no command"
