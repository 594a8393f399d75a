"""Mutated configs for the fuzz tests: a hypothesis strategy that damages a shipped config
the ways a user (or another program) does, and the judge of what the command line made of it.

A mutant starts from one of ``configs/*.toml`` and goes through up to three layers of
damage, each drawn by hypothesis so that a failure shrinks to a small reproducer:

- structured, on the parsed tables: a key deleted; a value of the wrong type; NaN, inf,
  a negative, zero, a huge or a tiny number (in a scalar or in one element of a list or a
  table row); a list emptied, cut, lengthened or reversed; a value copied from another key
  (inconsistent pairs: lower above upper, lengths that do not match); a key renamed with a
  control character or a newline; an unknown key; a value nested 500 levels deep;
- textual, on the TOML text: a line duplicated (duplicate keys and tables), characters
  deleted or inserted (syntax damage), the file cut short, 500 levels of brackets;
- bytes: bytes that are not UTF-8, or an empty file.

What must come of every mutant (:func:`judge`): exit status 2 with messages on stderr, one
line each, each naming the file and either a dotted key that is in the mutant or in the
schema, or the file itself; or acceptance. Anything else (a traceback, another exit
status, a message over several lines, a key that names nothing) is a bug.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

from hypothesis import strategies as st

from helpers import CONFIGS

__all__ = ["SEEDS", "Mutant", "judge", "mutants", "schema_names", "to_toml", "write_mutant"]

#: The configs mutants start from: every shipped one (entry, guided, dispersion, robust,
#: batch, phased, table-driven and launch configs), so every command's tables are reached.
SEEDS = sorted(CONFIGS.glob("*.toml"))
_TEXT = {p.name: p.read_text(encoding="utf-8") for p in SEEDS}
_DATA = {p.name: tomllib.loads(t) for p, t in ((p, _TEXT[p.name]) for p in SEEDS)}

#: How deep the deep-nesting mutations nest (far past the parser's and the validation's limits).
DEEP = 500

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


class Raw(str):
    """TOML text written as it is (a value too deep for a recursive writer)."""


@dataclass(frozen=True)
class Mutant:
    seed: str  # the shipped config it started from
    data: bytes  # the file's bytes
    classes: tuple[str, ...]  # what was done to it, for the report
    tables: dict | None  # the parsed mutant where it is valid TOML (for naming checks)

    def __repr__(self) -> str:  # what a failing example prints: enough to write the file again
        return f"Mutant(seed={self.seed!r}, classes={self.classes!r}, data={self.data!r})"


# --------------------------------------------------------------------------------------
# A small TOML writer (tomllib only reads): tables as [headers], arrays of tables as
# [[headers]], everything else inline, so that line-level damage hits one key at a time.


def _key(k: str) -> str:
    return k if _BARE_KEY.fullmatch(k) else _string(k)


def _string(s: str) -> str:
    out = ['"']
    for c in s:
        if c == '"':
            out.append('\\"')
        elif c == "\\":
            out.append("\\\\")
        elif ord(c) < 0x20 or ord(c) == 0x7F:
            out.append(f"\\u{ord(c):04x}")
        else:
            out.append(c)
    out.append('"')
    return "".join(out)


def _value(v) -> str:
    if isinstance(v, Raw):
        return str(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    return _string(str(v))  # dates and times: not in any config


def _is_table_array(v) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def to_toml(tables: dict) -> str:
    """``tables`` as TOML text."""
    lines: list[str] = []

    def emit(table: dict, prefix: tuple[str, ...]):
        subs = []
        for k, v in table.items():
            if (isinstance(v, dict) and not isinstance(v, Raw)) or _is_table_array(v):
                subs.append((k, v))
            else:
                lines.append(f"{_key(k)} = {_value(v)}")
        for k, v in subs:
            name = ".".join(_key(p) for p in (*prefix, k))
            if isinstance(v, dict):
                lines.append(f"\n[{name}]")
                emit(v, (*prefix, k))
            else:
                for item in v:
                    lines.append(f"\n[[{name}]]")
                    emit(item, (*prefix, k))

    emit(tables, ())
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------
# Structured mutations.


def _paths(node, prefix=()) -> list[tuple]:
    """Every path (dict keys and list indices) below ``node``."""
    out = []
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for k, v in items:
        out.append((*prefix, k))
        out.extend(_paths(v, (*prefix, k)))
    return out


def _get(node, path):
    for p in path:
        node = node[p]
    return node


def _copy(node):
    if isinstance(node, dict):
        return {k: _copy(v) for k, v in node.items()}
    if isinstance(node, list):
        return [_copy(v) for v in node]
    return node


def _numbers(x) -> list:
    """Replacements for a number: the non-finite ones, the signs and sizes that bounds
    must refuse, the integers that overflow int32/int64, and values near the scale of ``x``."""
    scale = float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) else 1.0
    return [math.nan, math.inf, -math.inf, 0, 0.0, -0.0, -1, -scale, scale * 1e6, scale * 1e-6, 1e308, -1e308,
            1e-308, 5e-324, 2**31, 2**63, 10**30, -(2**63), scale + 1.0, scale * 2.0, scale / 2.0]


_WRONG_TYPES = ["", "x", "1.0", "nan", True, False, [], [[]], {}, {"x": 1}, 1, 1.5, "é\u202e", "a\x00b"]


def _deep_list() -> Raw:
    return Raw("[" * DEEP + "1" + "]" * DEEP)


def _deep_table() -> Raw:
    return Raw("{a = " * DEEP + "1" + "}" * DEEP)


@st.composite
def _replacement(draw, old):
    """A new value for ``old``."""
    kind = draw(st.sampled_from(["number", "wrong_type", "deep", "list"] if isinstance(old, list)
                                else ["number", "wrong_type", "deep"]))
    if kind == "number":
        return "number", draw(st.sampled_from(_numbers(old)))
    if kind == "wrong_type":
        return "wrong_type", draw(st.sampled_from(_WRONG_TYPES))
    if kind == "deep":
        return "deep_nesting", draw(st.sampled_from([_deep_list(), _deep_table()]))
    op = draw(st.sampled_from(["empty", "cut", "lengthen", "reverse", "scalar"]))
    if op == "empty":
        return "list_empty", []
    if op == "cut":
        return "list_cut", old[:-1]
    if op == "lengthen":
        return "list_lengthen", old + old[-1:] if old else [1.0]
    if op == "reverse":
        return "list_reverse", old[::-1]
    return "list_scalar", old[0] if old else 0.0


@st.composite
def _structured(draw, tables: dict) -> tuple[dict, str]:
    """``tables`` with one structured mutation, and its class."""
    tables = _copy(tables)
    paths = _paths(tables)
    if not paths:
        return {"x": 1}, "unknown_key"
    path = draw(st.sampled_from(paths))
    parent, key = _get(tables, path[:-1]), path[-1]
    action = draw(st.sampled_from(["delete", "replace", "replace", "replace", "copy", "rename", "unknown"]))
    if action == "delete":
        del parent[key]
        return tables, "deleted_key"
    if action == "replace":
        cls, new = draw(_replacement(parent[key]))
        parent[key] = new
        return tables, cls
    if action == "copy":  # an inconsistent value: another key's value in this one's place
        source = draw(st.sampled_from(paths))
        parent[key] = _copy(_get(tables, source)) if source[: len(path)] != path else parent[key]
        return tables, "inconsistent"
    container = parent if isinstance(parent, dict) else _get(tables, path[:-2]) if len(path) > 1 else tables
    if not isinstance(container, dict):
        container = tables
    if action == "rename" and isinstance(parent, dict):
        bad = key + draw(st.sampled_from(["\n", "\r\n", "\x00", "\x07", "\x1b[31m", "\t", "\u2028", " "]))
        parent[bad] = parent.pop(key)
        return tables, "control_key"
    name = draw(st.sampled_from(["sampels", "mass", "x\ny", "model_", "\x7f", "." * 3, "vehicle"]))
    container[name] = draw(st.sampled_from([1.0, "x", {"a": 1}, [1, 2]]))
    return tables, "unknown_key"


# --------------------------------------------------------------------------------------
# Text and byte mutations.


@st.composite
def _text_damage(draw, text: str) -> tuple[str, str]:
    lines = text.split("\n")
    op = draw(st.sampled_from(["duplicate_line", "duplicate_line", "delete_chars", "insert_chars", "truncate",
                               "deep_brackets", "deep_header", "swap_lines"]))
    if op == "duplicate_line":  # a duplicate key, or a duplicate [table]
        candidates = [i for i, line in enumerate(lines) if line.strip() and not line.lstrip().startswith("#")]
        i = draw(st.sampled_from(candidates or [0]))
        j = draw(st.integers(0, len(lines)))
        lines.insert(j, lines[i])
        return "\n".join(lines), "duplicate_key"
    if op == "swap_lines":
        i, j = draw(st.integers(0, len(lines) - 1)), draw(st.integers(0, len(lines) - 1))
        lines[i], lines[j] = lines[j], lines[i]
        return "\n".join(lines), "toml_syntax"
    if op == "deep_brackets":
        return f"deep = {_deep_list()}\n" + text, "deep_nesting"
    if op == "deep_header":
        return text + "\n[" + ".".join(["a"] * DEEP) + "]\nx = 1\n", "deep_nesting"
    at = draw(st.integers(0, len(text)))
    if op == "truncate":
        return text[:at], "toml_syntax"
    if op == "delete_chars":
        n = draw(st.integers(1, 8))
        return text[:at] + text[at + n:], "toml_syntax"
    junk = draw(st.sampled_from(["[", "]", "=", '"', "'''", "{", "}", ",", "#", "\n", "\x00", "\x0c", ".", "[[",
                                 "= =", "\\", "\ud7ff", "\u2029", "\t"]))
    return text[:at] + junk + text[at:], "toml_syntax"


@st.composite
def _byte_damage(draw, data: bytes) -> tuple[bytes, str]:
    op = draw(st.sampled_from(["non_utf8", "non_utf8", "empty", "latin1"]))
    if op == "empty":
        return draw(st.sampled_from([b"", b"   \n\n", b"\xef\xbb\xbf", b"# only a comment\n"])), "empty_file"
    if op == "latin1":
        return data.decode("utf-8", "replace").replace("e", "\xe9", 1).encode("latin-1", "replace"), "non_utf8"
    at = draw(st.integers(0, len(data)))
    junk = draw(st.sampled_from([b"\xff", b"\xfe\xff", b"\xc0\xaf", b"\xed\xa0\x80", b"\x80", b"\xf8\x88\x80\x80\x80"]))
    return data[:at] + junk + data[at:], "non_utf8"


@st.composite
def _mild(draw, tables: dict) -> tuple[dict, str]:
    """``tables`` with one change that a validation may well accept: a number rescaled,
    zeroed or negated, a key deleted, a list reordered (the mutants that are flown)."""
    tables = _copy(tables)
    numbers = [p for p in _paths(tables) if isinstance(_get(tables, p), (int, float))
               and not isinstance(_get(tables, p), bool)]
    path = draw(st.sampled_from(numbers or _paths(tables)))
    parent, key = _get(tables, path[:-1]), path[-1]
    if isinstance(parent, dict) and draw(st.integers(0, 4)) == 0:
        del parent[key]
        return tables, "deleted_key"
    old = parent[key]
    scale = float(old) if isinstance(old, (int, float)) and not isinstance(old, bool) else 1.0
    new = draw(st.sampled_from([0.0, -scale, scale * 2.0, scale / 2.0, scale * 10.0, scale + 1.0, scale * 1e3]))
    parent[key] = int(new) if isinstance(old, int) and not isinstance(old, bool) and new == int(new) else new
    return tables, "number"


@st.composite
def mutants(draw, seeds=None, mild: bool = False) -> Mutant:
    """A mutated config (see the module's docstring); ``mild``: one or two changes of
    :func:`_mild` only, no text or byte damage."""
    seed = draw(st.sampled_from([p.name for p in (seeds or SEEDS)]))
    tables, classes = _DATA[seed], []
    if mild:
        for _ in range(draw(st.integers(1, 2))):
            tables, cls = draw(_mild(tables))
            classes.append(cls)
        return Mutant(seed, to_toml(tables).encode("utf-8"), tuple(classes), tables)
    for _ in range(draw(st.integers(0, 3))):
        tables, cls = draw(_structured(tables))
        classes.append(cls)
    text = to_toml(tables) if classes else _TEXT[seed]
    if not classes or draw(st.integers(0, 3)) == 0:
        text, cls = draw(_text_damage(text))
        classes.append(cls)
    data = text.encode("utf-8", "surrogatepass")
    if draw(st.integers(0, 9)) == 0:
        data, cls = draw(_byte_damage(data))
        classes.append(cls)
    try:
        parsed = tomllib.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError, RecursionError):
        parsed = None
    return Mutant(seed, data, tuple(classes), parsed)


def write_mutant(mutant: Mutant, folder: Path) -> Path:
    """Write ``mutant`` into ``folder`` as a config whose relative file names (the CSV
    tables beside the shipped configs) still resolve."""
    data = folder / "data"
    if not data.exists():
        data.symlink_to(CONFIGS / "data", target_is_directory=True)
    path = folder / "mutant.toml"
    path.write_bytes(mutant.data)
    return path


# --------------------------------------------------------------------------------------
# Judging the command line's answer.


def schema_names() -> set[str]:
    """Every key name the config schemas know (each pydantic field and alias of
    ``edla_jax.config``)."""
    import importlib
    import pkgutil

    import pydantic

    import edla_jax.config

    # The package imports its modules on first use: import every one, defining each schema.
    for module in pkgutil.iter_modules(edla_jax.config.__path__):
        importlib.import_module(f"edla_jax.config.{module.name}")

    names, todo = set(), [pydantic.BaseModel]
    while todo:
        cls = todo.pop()
        todo.extend(cls.__subclasses__())
        if cls.__module__.startswith("edla_jax."):
            for name, field in cls.model_fields.items():
                names.add(name)
                if field.alias:
                    names.add(field.alias)
    return names


def _unresolved(tables, key: str) -> str:
    """The part of a dotted key that names no path in ``tables``: "" when all of it does.
    A key of a table may itself hold dots and brackets (``dispersion.vary``'s keys are
    config keys), and a list item is written ``stages.1`` or ``stages[1]``."""
    node, rest = tables, key
    while rest:
        if isinstance(node, dict):
            names = sorted((k for k in node if rest == k or rest.startswith((k + ".", k + "["))), key=len)
            if not names:
                return rest
            node, rest = node[names[-1]], rest[len(names[-1]):].lstrip(".")
        elif isinstance(node, list):
            m = re.match(r"\[(\d+)\]|(\d+)(?=$|[.\[])", rest)
            if m is None or int(m[1] or m[2]) >= len(node):
                return rest
            node, rest = node[int(m[1] or m[2])], rest[m.end():].lstrip(".")
        else:
            return rest
    return ""


def _printable(text: str) -> str:
    """A key as the messages print it: control characters escaped, as ``\\n``."""
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii") for c in text)


def _printable_keys(node):
    if isinstance(node, dict):
        return {_printable(str(k)): _printable_keys(v) for k, v in node.items()}
    if isinstance(node, list):
        return [_printable_keys(v) for v in node]
    return node


_LINE = re.compile(r"^edla-jax: error: (?P<file>.+?)(: key '(?P<key>.*?)')?: (?P<what>.+)$")


def judge(rc: int, out: str, err: str, path: Path, mutant: Mutant, names: set[str]) -> str:
    """``"rejected"`` or ``"accepted"``; an AssertionError says what is wrong."""
    assert "Traceback" not in err and "Traceback" not in out, err[-3000:]
    if rc == 0:
        return "accepted"
    assert rc == 2, f"exit status {rc}: {err[-2000:]}"
    lines = err.rstrip("\n").split("\n")
    assert lines and lines[0], "exit 2 without a message"
    for line in lines:
        m = _LINE.match(line)
        assert m is not None, f"not a one-line error naming the file: {line!r}"
        assert m["file"] == str(path), line
        assert not re.search(r"one of:?\s*(\)|$)", line), f"an empty list of what was expected: {line!r}"
        key = m["key"]
        if key is None:
            continue  # about the file itself (empty, not UTF-8, not TOML)
        assert key.strip(), line
        if mutant.tables is None:
            continue  # a key from the parser (the too-deep nesting of a valid-looking file)
        rest = _unresolved(_printable_keys(mutant.tables), key)
        # The key is in the mutant, or what is left of it is keys of the schema (a required
        # key that is missing, a key that another names) below a part that is.
        parts = [p for p in re.split(r"[.\[\]]", rest) if p]
        assert all(p in names or p.isdigit() for p in parts), (
            f"the key {key!r} names nothing in the mutant or the schema: {line!r}")
    return "rejected"
