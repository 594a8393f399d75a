"""The one error of the config layer: a config that cannot be used, in one line."""

from __future__ import annotations

from pathlib import Path

__all__ = ["ConfigError"]


class ConfigError(Exception):
    """A config that cannot be used; ``str(err)`` is the one-line message of its first
    problem, :attr:`others` the further problems found in the same pass (each a
    :class:`ConfigError` of its own), :meth:`lines` all of them, one line each."""

    def __init__(self, path: str | Path, key: str | None, expected: str, others: tuple[ConfigError, ...] = ()):
        self.path, self.key, self.expected = str(path), key, expected
        self.others = tuple(others)
        where = f"{_printable(self.path)}: key '{_printable(key)}'" if key else _printable(self.path)
        super().__init__(f"{where}: {_printable(expected)}")

    def lines(self) -> list[str]:
        """Every problem's one-line message, the first first."""
        return [str(self), *(str(other) for other in self.others)]


def _printable(text: str) -> str:
    """``text`` with its control characters (a newline in a key, say) escaped, so the
    message stays one line."""
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii") for c in str(text))
