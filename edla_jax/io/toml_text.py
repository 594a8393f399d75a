"""TOML text of a config table: what a command writes for the user to paste into a config.

A small writer for the values a config holds (strings, booleans, integers, finite
floats, lists of those, nested tables), so a written table reads back with
:func:`tomllib.loads` to the same values; the project reads TOML but needs no TOML-writing
dependency for this.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from typing import Any

__all__ = ["toml_text"]

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(key: str) -> str:
    return key if _BARE_KEY.match(key) else json.dumps(key)


def _value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"no finite TOML value for {value!r}")
        # repr is the shortest text that reads back as the same float (and valid TOML).
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # a TOML basic string: the same escapes as JSON
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{ " + ", ".join(f"{_key(k)} = {_value(v)}" for k, v in value.items()) + " }"
    raise TypeError(f"no TOML value for {type(value).__name__}")


def toml_text(name: str, table: Mapping[str, Any], comment: str = "") -> str:
    """The table ``table`` as TOML text under ``[name]``, its sub-tables as ``[name.sub]``
    (``comment``: lines put first, each as a ``#`` comment)."""
    lines = [f"# {line}".rstrip() for line in comment.splitlines()]

    def emit(prefix: str, t: Mapping[str, Any]) -> None:
        lines.append(f"[{prefix}]")
        subs = {k: v for k, v in t.items() if isinstance(v, Mapping)}
        for k, v in t.items():
            if k not in subs and v is not None:
                lines.append(f"{_key(k)} = {_value(v)}")
        for k, v in subs.items():
            emit(f"{prefix}.{_key(k)}", v)

    emit(_key(name), table)
    return "\n".join(lines) + "\n"
