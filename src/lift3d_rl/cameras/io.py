"""The one reader and writer of calibration files: YAML or JSON, duplicate keys refused.

Every calibration file (a dataset's rig, a run's or a robot's one camera) is read by
:func:`read_mapping_file` and written by :func:`write_mapping_file`: JSON for a ``.json``
path, YAML otherwise (YAML reads JSON too). A key given twice in one mapping is an error
naming the file and line, not the last value silently kept (PyYAML and ``json`` would
keep it). Writes are atomic: a crash leaves the old file or the new one, never half.

Examples:
    >>> from pathlib import Path
    >>> read_mapping_file(Path("cam.yaml"), "fx: 605\\nfy: 604")
    {'fx': 605, 'fy': 604}
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from lift3d_rl.atomic import write_text_atomic

__all__ = ["DuplicateKeyError", "read_mapping_file", "write_mapping_file"]


class DuplicateKeyError(ValueError):
    """A YAML/JSON mapping names one key twice (the reader would keep only the last)."""


def _unique_pairs(source: str) -> Any:
    def hook(pairs: Sequence[tuple[str, Any]]) -> dict[str, Any]:
        seen: dict[str, Any] = {}
        for k, v in pairs:
            if k in seen:
                raise DuplicateKeyError(f"{source} names {k!r} twice in one mapping (only the "
                                        "last would be read): give each camera and field once")
            seen[k] = v
        return seen
    return hook


def _yaml_loader(source: str) -> Any:
    import yaml

    class UniqueKeyLoader(yaml.SafeLoader):
        """``yaml.SafeLoader`` that refuses duplicate keys (PyYAML keeps the last)."""

    def construct(loader: Any, node: Any, deep: bool = False) -> dict[Any, Any]:
        loader.flatten_mapping(node)
        out: dict[Any, Any] = {}
        for key_node, value_node in node.value:
            key = loader.construct_object(key_node, deep=deep)
            if key in out:
                raise DuplicateKeyError(
                    f"{source} line {key_node.start_mark.line + 1}: {key!r} appears twice in "
                    "one mapping (only the last would be read): give each camera and field "
                    "once")
            out[key] = loader.construct_object(value_node, deep=deep)
        return out

    UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, construct)
    return UniqueKeyLoader


def read_mapping_file(path: Path, text: str, *, fmt: str | None = None) -> Any:
    """Parse ``text`` of ``path`` as JSON or YAML, refusing duplicate keys.

    Args:
        path: the file (named in messages).
        text: its content.
        fmt: ``"json"`` or ``"yaml"``; default: JSON for a ``.json`` suffix, else YAML.

    Raises:
        DuplicateKeyError: a key given twice in one mapping.
        ValueError: not valid JSON/YAML (the message names the file).
    """
    if (fmt or ("json" if path.suffix.lower() == ".json" else "yaml")) == "json":
        try:
            return json.loads(text, object_pairs_hook=_unique_pairs(str(path)))
        except DuplicateKeyError:
            raise
        except ValueError as err:
            raise ValueError(f"{path} is not valid JSON: {err}") from err
    import yaml

    try:
        return yaml.load(text, Loader=_yaml_loader(str(path)))  # noqa: S506 (a SafeLoader)
    except DuplicateKeyError:
        raise
    except yaml.YAMLError as err:
        raise ValueError(f"{path} is not valid YAML: {err}") from err


def write_mapping_file(data: Mapping[str, Any], path: str | os.PathLike) -> Path:
    """Write ``data`` (plain lists, numbers and strings) as YAML, or JSON for a ``.json``
    path, atomically; returns the path."""
    path = Path(path)
    if path.suffix.lower() == ".json":
        text = json.dumps(data, indent=2) + "\n"
    else:
        import yaml

        text = yaml.safe_dump(dict(data), sort_keys=False)
    return write_text_atomic(text, path)
