"""Reading a TOML file into a dict, with one-line errors naming the file."""

from __future__ import annotations

import tomllib
from pathlib import Path

from .errors import ConfigError

__all__ = ["MAX_NESTING_DEPTH", "read_toml"]

#: The deepest nesting of tables and arrays a config may have (the shipped configs nest
#: at most 5 levels, counting the file's top table).
MAX_NESTING_DEPTH = 16


def read_toml(path: str | Path) -> dict:
    """Read a TOML file into a dict; raises :class:`ConfigError` naming the file (and the
    key, for nesting deeper than :data:`MAX_NESTING_DEPTH`)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise ConfigError(path, None, f"cannot read the file ({err.strerror or err})") from None
    except UnicodeDecodeError as err:
        raise ConfigError(path, None, f"expected a UTF-8 TOML text file (byte {err.start} is not UTF-8)") from None
    if not text.strip():
        raise ConfigError(path, None, "the file is empty; expected a TOML config")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(path, None, f"not valid TOML ({err})") from None
    except RecursionError:
        raise ConfigError(path, None, f"nested more than {MAX_NESTING_DEPTH} levels deep") from None
    deep = _too_deep(data, (), 0)
    if deep is not None:
        raise ConfigError(path, ".".join(deep) or None, f"nested more than {MAX_NESTING_DEPTH} levels deep")
    return data


def _too_deep(value, key: tuple[str, ...], depth: int) -> tuple[str, ...] | None:
    """The key of the first value nested deeper than :data:`MAX_NESTING_DEPTH`, or None."""
    if depth > MAX_NESTING_DEPTH:
        return key
    if isinstance(value, dict):
        items = ((str(k), v) for k, v in value.items())
    elif isinstance(value, list):
        items = ((str(i), v) for i, v in enumerate(value))
    else:
        return None
    for name, item in items:
        found = _too_deep(item, (*key, name), depth + 1)
        if found is not None:
            return found
    return None
