"""What there is to choose from: suites, tasks, cameras, methods, encoders, backbones, heads.

``lift3d-catalog`` (or ``python -m lift3d_rl.reporting.catalog``, ``python recipes/list.py``)
prints it; each section comes from the registry the code itself uses (benchmark YAMLs,
``ENCODERS``, ``BACKBONES``, ``HEADS``, the method presets under ``recipes/conf/method``),
so the list cannot drift from what a run accepts. Nothing heavy is imported (no MuJoCo, no weights).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from lift3d_rl import console
from lift3d_rl.envs.benchmark import BENCHMARKS, load_benchmark
from lift3d_rl.models.backbones import BACKBONES
from lift3d_rl.models.encoders import ENCODERS
from lift3d_rl.models.heads import HEADS

SECTIONS = ("suites", "methods", "encoders", "backbones", "heads")
METHOD_DIR = Path(__file__).resolve().parents[3] / "recipes" / "conf" / "method"


def suites() -> list[dict[str, Any]]:
    """Per suite: name, title, cameras, and its tasks by group (``{group: [tasks]}``)."""
    out = []
    for name in BENCHMARKS:
        b = load_benchmark(name)
        grouped = {g: list(ts) for g, ts in b["groups"].items()}
        rest = [t for t in b.get("tasks", []) if not any(t in ts for ts in grouped.values())]
        if rest:
            grouped["other"] = rest
        out.append({"name": name, "title": b["title"], "cameras": list(b["cameras"]),
                    "groups": grouped})
    return out


def _first_comment(text: str, width: int = 64) -> str:
    """The preset's first comment line, cut to ``width`` characters."""
    for line in text.splitlines():
        line = line.strip()
        if line.startswith("#") and "@package" not in line:
            line = line.lstrip("# ").strip()
            return line if len(line) <= width else line[: width - 3].rstrip() + "..."
    return ""


def methods(method_dir: str | os.PathLike = METHOD_DIR) -> list[dict[str, str]]:
    """The method presets (``+method=<name>``): name, encoder, backbone, first comment line."""
    import yaml

    out = []
    for path in sorted(Path(method_dir).glob("*.yaml")):
        text = path.read_text()
        enc = ((yaml.safe_load(text) or {}).get("policy") or {}).get("encoder") or {}
        out.append({"name": path.stem, "encoder": str(enc.get("name", "")),
                    "backbone": str(enc.get("backbone", "") or ""),
                    "about": _first_comment(text)})
    return out


def encoders() -> list[str]:
    """``policy.encoder.name`` values."""
    return list(ENCODERS)


def backbones() -> dict[str, dict[str, str]]:
    """``policy.encoder.backbone`` values per encoder family, with a description."""
    from lift3d_rl.models.encoders.image import R3M_ARCHS, VC1_ARCHS, _vit_backbones

    return {
        "lift3d": {k: v.description for k, v in BACKBONES.items()},
        "image_vit": {k: v.description for k, v in _vit_backbones().items()},
        "r3m": {k: (a.url or "random init") for k, a in R3M_ARCHS.items()},
        "vc1": {k: ("/".join(a.hub) if a.hub else "random init") for k, a in VC1_ARCHS.items()},
    }


def heads() -> list[str]:
    """``policy.head.name`` values."""
    return list(HEADS)


def render(sections: tuple[str, ...] = SECTIONS,
           method_dir: str | os.PathLike = METHOD_DIR) -> str:
    """The listing as text, one block per section."""
    lines: list[str] = []
    if "suites" in sections:
        for s in suites():
            lines.append(f"suite {s['name']} ({s['title']})  env.suite={s['name']}")
            lines.append(f"  cameras (env.camera): {', '.join(s['cameras'])}")
            for group, tasks in s["groups"].items():
                lines.append(f"  {group} ({len(tasks)}): {', '.join(tasks)}")
            lines.append("")
    if "methods" in sections:
        lines.append("methods (+method=<name>, recipes/conf/method/):")
        rows = methods(method_dir) if Path(method_dir).is_dir() else []
        if not rows:
            lines.append(f"  (no presets found in {method_dir}: run from a source checkout)")
        width = max((len(r["name"]) for r in rows), default=0)
        for r in rows:
            what = "/".join(x for x in (r["encoder"], r["backbone"]) if x)
            lines.append(f"  {r['name']:<{width}}  {what:<28} {r['about']}".rstrip())
        lines.append("")
    if "encoders" in sections:
        lines.append(f"encoders (policy.encoder.name): {', '.join(encoders())}")
        lines.append("")
    if "backbones" in sections:
        lines.append("backbones (policy.encoder.backbone), per encoder:")
        for family, table in backbones().items():
            lines.append(f"  {family}:")
            width = max(len(k) for k in table)
            lines += [f"    {k:<{width}}  {v}" for k, v in table.items()]
        lines.append("")
    if "heads" in sections:
        lines.append(f"heads (policy.head.name): {', '.join(heads())}")
        lines.append("")
    return "\n".join(lines).rstrip() + "\n"


def main(argv: Sequence[str] | None = None, *,
         method_dir: str | os.PathLike = METHOD_DIR) -> int:
    """``lift3d-catalog [SECTION ...]``: print the catalogue (all sections by default)."""
    parser = console.command_parser(
        "lift3d-catalog", "lift3d_rl.reporting.catalog",
        "List the benchmark's suites, tasks and cameras, the method presets, "
        "encoders, backbones and heads.")
    parser.add_argument("sections", nargs="*", metavar="SECTION",
                        help=f"any of {', '.join(SECTIONS)} (default: all)")
    args = parser.parse_args(argv)
    unknown = [s for s in args.sections if s not in SECTIONS]
    if unknown:
        parser.error(f"unknown section(s) {unknown}; expected any of {list(SECTIONS)}")
    console.emit(render(tuple(args.sections) or SECTIONS, method_dir))
    return console.OK


if __name__ == "__main__":
    raise SystemExit(main())
