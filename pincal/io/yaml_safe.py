"""A strict, safe YAML loader for user files.

``yaml.safe_load`` already refuses Python object tags, but it accepts any
constructor later registered on ``yaml.SafeLoader`` (xacro registers
``!degrees``-style tags that *evaluate expressions*), silently keeps the last
of duplicated keys, and expands aliases. This loader:

* knows only the standard YAML tags (those registered at pincal import time,
  filtered to ``tag:yaml.org,2002:``), so tags added by other libraries do not
  apply;
* refuses duplicated mapping keys (a typo'd copy of a key is an error);
* refuses anchors and aliases (no "billion laughs" expansion);
* refuses documents larger than a size limit.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import yaml

from pincal.exceptions import InputError, MissingFileError

__all__ = ["load_yaml_file", "load_yaml_text", "dump_yaml", "MAX_YAML_BYTES"]

MAX_YAML_BYTES = 16 * 1024 * 1024


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader with only standard tags, no aliases, no duplicate keys."""


_StrictLoader.yaml_constructors = {
    tag: fn
    for tag, fn in yaml.SafeLoader.yaml_constructors.items()
    if tag is None or str(tag).startswith("tag:yaml.org,2002:")
}
_StrictLoader.yaml_multi_constructors = {}


def _compose_node(self: _StrictLoader, parent: Any, index: Any) -> Any:
    if self.check_event(yaml.AliasEvent):
        event = self.peek_event()
        raise yaml.constructor.ConstructorError(
            None, None, "aliases (*name) are not allowed in pincal files", event.start_mark
        )
    event = self.peek_event()
    if getattr(event, "anchor", None):
        raise yaml.constructor.ConstructorError(
            None, None, "anchors (&name) are not allowed in pincal files", event.start_mark
        )
    return yaml.SafeLoader.compose_node(self, parent, index)


def _construct_mapping(self: _StrictLoader, node: yaml.MappingNode, deep: bool = False) -> dict:
    seen: dict[Any, Any] = {}
    for key_node, _ in node.value:
        key = self.construct_object(key_node, deep=True)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                "while constructing a mapping",
                node.start_mark,
                f"duplicated key {key!r}",
                key_node.start_mark,
            )
        seen[key] = True
    return yaml.SafeLoader.construct_mapping(self, node, deep=deep)


_StrictLoader.compose_node = _compose_node  # type: ignore[method-assign]
_StrictLoader.construct_mapping = _construct_mapping  # type: ignore[method-assign]
_StrictLoader.yaml_constructors["tag:yaml.org,2002:map"] = lambda loader, node: loader.construct_mapping(
    node, deep=True
)


def load_yaml_text(text: str, *, source: str = "<string>") -> Any:
    """Parse YAML text strictly; errors name ``source`` and the line."""
    try:
        return yaml.load(text, Loader=_StrictLoader)  # noqa: S506 - strict safe loader
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark else ""
        problem = getattr(err, "problem", None) or str(err)
        context = getattr(err, "context", None)
        msg = f"invalid YAML{where}: {problem}"
        if context:
            msg += f" ({context})"
        raise InputError(msg, source=source) from None
    except RecursionError:
        raise InputError("YAML nesting is too deep", source=source) from None


def load_yaml_file(path: str | os.PathLike[str], *, max_bytes: int = MAX_YAML_BYTES) -> Any:
    """Read and strictly parse a YAML file."""
    p = Path(path)
    if not p.exists():
        raise MissingFileError(source=str(p))
    if p.is_dir():
        raise InputError("is a directory, expected a YAML file", source=str(p))
    size = p.stat().st_size
    if size > max_bytes:
        raise InputError(f"file is {size} bytes, above the {max_bytes} byte limit", source=str(p))
    from pincal.io.atomic import read_bytes

    raw = read_bytes(p)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise InputError(f"not UTF-8 text (byte {err.start})", source=str(p)) from None
    return load_yaml_text(text, source=str(p))


class _Dumper(yaml.SafeDumper):
    pass


def _float_repr(dumper: yaml.SafeDumper, value: float) -> yaml.ScalarNode:
    text = repr(float(value))
    if text in ("inf", "-inf", "nan"):
        text = {"inf": ".inf", "-inf": "-.inf", "nan": ".nan"}[text]
    return dumper.represent_scalar("tag:yaml.org,2002:float", text)


_Dumper.add_representer(float, _float_repr)


def _numpy_scalar(dumper: yaml.SafeDumper, value: Any) -> yaml.Node:
    import numpy as np

    if isinstance(value, np.floating):
        return _float_repr(dumper, float(value))
    if isinstance(value, np.integer):
        return dumper.represent_int(int(value))
    if isinstance(value, np.bool_):
        return dumper.represent_bool(bool(value))
    return dumper.represent_list(value.tolist())


def _register_numpy() -> None:
    import numpy as np

    for t in (np.float64, np.float32, np.int64, np.int32, np.bool_):
        _Dumper.add_representer(t, _numpy_scalar)
    _Dumper.add_representer(np.ndarray, _numpy_scalar)


_register_numpy()
_Dumper.ignore_aliases = lambda self, data: True  # type: ignore[method-assign]


def dump_yaml(data: Any) -> str:
    """YAML text with floats at full round-trip precision, no aliases, keys in order."""
    return yaml.dump(data, Dumper=_Dumper, sort_keys=False, default_flow_style=None, width=100)
