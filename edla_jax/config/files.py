"""Reading a TOML file into a dict, with one-line errors naming the file."""

from __future__ import annotations

import tomllib
from pathlib import Path

from .errors import ConfigError

__all__ = ["read_toml"]


def read_toml(path: str | Path) -> dict:
    """Read a TOML file into a dict; raises :class:`ConfigError` naming the file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise ConfigError(path, None, f"cannot read the file ({err.strerror or err})") from None
    except UnicodeDecodeError:
        raise ConfigError(path, None, "expected a UTF-8 TOML text file") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(path, None, f"not valid TOML ({err})") from None
