"""MkDocs hook: the generated parts of the site's navigation.

API reference: one page per package and top-level module of ``lift3d_rl``.

The pages are generated, not written: every package or module directly under
``src/lift3d_rl`` gets ``api/<name>.md`` holding mkdocstrings' ``::: lift3d_rl.<name>``
(with its submodules), and the nav entry ``API reference`` lists them, so a new module
appears in the reference without anyone editing ``mkdocs.yml``.

Results: the nav entry ``Results`` lists every ``docs/results/<YYYY-MM-DD>-<name>.md``,
newest first.
"""

from __future__ import annotations

import re
from pathlib import Path

from mkdocs.structure.files import File

SRC = Path(__file__).resolve().parents[2] / "src" / "lift3d_rl"
# package data and the test helpers, not API
SKIP = {"conf", "testing", "__pycache__"}


def api_modules() -> list[str]:
    """The top-level packages and modules of lift3d_rl, sorted."""
    names = []
    for path in sorted(SRC.iterdir()):
        if path.name in SKIP or path.name.startswith(("_", ".")):
            continue
        if path.is_dir() and (path / "__init__.py").is_file():
            names.append(path.name)
        elif path.suffix == ".py":
            names.append(path.stem)
    return names


def _page(name: str) -> str:
    return f"# lift3d_rl.{name}\n\n::: lift3d_rl.{name}\n"


def _index() -> str:
    lines = ["# API reference", "",
             "Generated from the docstrings (mkdocstrings), one page per package or top-level "
             "module; a package's page includes its submodules.", "",
             "- [lift3d_rl](lift3d_rl.md): the package's facade"]
    lines += [f"- [lift3d_rl.{name}]({name}.md)" for name in api_modules()]
    return "\n".join(lines) + "\n"


def result_pages() -> list[str]:
    """docs/results/<YYYY-MM-DD>-<name>.md, newest first."""
    folder = SRC.parents[1] / "docs" / "results"
    return sorted((p.name for p in folder.glob("[0-9]*-*.md")), reverse=True)


def on_config(config, **kwargs):
    results = [{"Overview": "results/index.md"}]
    results += [{name[:-3]: f"results/{name}"} for name in result_pages()]
    pages = [{"Overview": "api/index.md"}, {"lift3d_rl": "api/lift3d_rl.md"}]
    pages += [{f"lift3d_rl.{name}": f"api/{name}.md"} for name in api_modules()]
    for item in config["nav"] or []:
        if isinstance(item, dict) and "API reference" in item:
            item["API reference"] = pages
        if isinstance(item, dict) and item.get("Results") == "results/index.md":
            item["Results"] = results
    return config


def on_files(files, config, **kwargs):
    generated = {"api/index.md": _index(),
                 "api/lift3d_rl.md": "# lift3d_rl\n\n::: lift3d_rl\n    options:\n"
                                     "      show_submodules: false\n"}
    generated |= {f"api/{name}.md": _page(name) for name in api_modules()}
    for uri, content in generated.items():
        files.append(File.generated(config, uri, content=content))
    return files


# the docstrings cross-reference in Sphinx's roles (``:func:`name```), which Markdown leaves
# as text: the API pages show the name as code, without the role
_ROLE = re.compile(r":(?:py:)?(?:func|class|mod|meth|data|attr|exc|obj|const):(<code>)~?")


def on_page_content(html, page, **kwargs):
    if page.file.src_uri.startswith("api/"):
        html = _ROLE.sub(r"\1", html)
    return html
