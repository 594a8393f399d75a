"""The one error of the config layer: a config that cannot be used, in one line."""

from __future__ import annotations

from pathlib import Path

__all__ = ["ConfigError"]


class ConfigError(Exception):
    """A config that cannot be used; ``str(err)`` is the one-line message."""

    def __init__(self, path: str | Path, key: str | None, expected: str):
        self.path, self.key, self.expected = str(path), key, expected
        where = f"{self.path}: key '{key}'" if key else self.path
        super().__init__(f"{where}: {expected}")
