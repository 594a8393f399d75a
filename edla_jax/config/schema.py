"""Validation of TOML tables by pydantic models, with one-line errors naming the key.

Every table of a config is a :class:`Table`: unknown keys are refused (a misspelt key
gets a "did you mean"), types are strict (a string is not a number and "yes" is not a
boolean), and :func:`validate_model` turns pydantic's errors into a
:class:`~edla_jax.config.ConfigError` naming the file, the dotted key and what was expected.
"""

from __future__ import annotations

import difflib
import types
import typing
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, PrivateAttr, ValidationError

from .errors import ConfigError

__all__ = [
    "MAX_BATCH_SIZE",
    "MAX_ITERATIONS",
    "MAX_RK4_STEPS",
    "MAX_SAMPLES",
    "MAX_SEED",
    "MAX_STEP_BUDGET",
    "BadValue",
    "FileConfig",
    "MissingFor",
    "Table",
    "validate_file",
    "validate_model",
]

# Resource bounds of the integer counts (docs/config.md, "Bounds"): far above any real
# use, low enough that a typo is refused up front instead of running out of time or
# memory (or past the int64 of the compiled programs).
#: Integration steps a flight may take (diffrax's step budget).
MAX_STEP_BUDGET = 10_000_000
#: Iterations of an optimiser (outer or inner).
MAX_ITERATIONS = 1_000_000
#: Samples of a dispersion or a robust validation.
MAX_SAMPLES = 1_000_000_000
#: Samples in one compiled batch (memory: each carries its state and outcomes).
MAX_BATCH_SIZE = 10_000_000
#: Fixed RK4 steps a sample may take over termination.max_time_s.
MAX_RK4_STEPS = 1_000_000
#: Random seeds: the 32-bit integers (jax.random.key).
MAX_SEED = 2**32 - 1


class Table(BaseModel):
    # strict: a string is not a number and "yes" is not a boolean (TOML has types; a
    # wrong one is an error, not something to coerce). Integers are accepted as floats.
    # TOML can spell nan and inf; no key of a config means either (an absent limit is an
    # absent key), so they are refused in every float, list element included.
    model_config = ConfigDict(extra="forbid", strict=True, validate_default=True, allow_inf_nan=False)


class FileConfig(Table):
    """The top table of a config file, knowing the file it was read from."""

    # A private attribute, so it is not a TOML key.
    _source: str = PrivateAttr("<memory>")

    @property
    def source(self) -> str:
        """The file the config was read from (``<memory>`` for a dict)."""
        return self._source


class MissingFor(ValueError):
    def __init__(self, key: str, condition: str):
        self.key = key
        super().__init__(f"missing; required for {condition}")


class BadValue(ValueError):
    def __init__(self, key: str, expected: str):
        self.key = key
        super().__init__(f"expected {expected}")


def _fields_of(model: type[BaseModel], loc: tuple) -> list[str]:
    """Field names of the table at ``loc`` (for 'did you mean' suggestions); ``loc``
    walks through fields, list items and the keys of string-keyed tables (such as
    ``dispersion.vary``'s entries)."""
    annotations: list = [model]
    for part in loc:
        annotations = [step for a in annotations for step in _step(a, part)]
        if not annotations:
            return []
    for annotation in annotations:
        for candidate in _alternatives(annotation):
            if isinstance(candidate, type) and issubclass(candidate, BaseModel):
                return list(candidate.model_fields)
    return []


def _alternatives(annotation) -> list:
    """The types an annotation may be: the members of a union (an optional table), or itself."""
    if typing.get_origin(annotation) is typing.Annotated:
        return _alternatives(typing.get_args(annotation)[0])
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        return [t for arg in typing.get_args(annotation) for t in _alternatives(arg)]
    return [annotation]


def _step(annotation, part) -> list:
    """The annotations of the value at ``part`` inside a value of ``annotation``."""
    out = []
    for candidate in _alternatives(annotation):
        origin, args = typing.get_origin(candidate), typing.get_args(candidate)
        if isinstance(candidate, type) and issubclass(candidate, BaseModel) and isinstance(part, str):
            field = candidate.model_fields.get(part)
            if field is not None:
                out.append(field.annotation)
        elif origin in (list, tuple) and isinstance(part, int) and args:
            out.append(args[0])
        elif origin is dict and isinstance(part, str) and len(args) == 2:
            out.append(args[1])
    return out


def _describe(error: dict, root: type[BaseModel]) -> tuple[str, str]:
    loc = tuple(error["loc"])
    key = ".".join(str(p) for p in loc)
    kind = error["type"]
    ctx = error.get("ctx") or {}
    got = error.get("input")
    if kind == "missing":
        return key, "missing required key"
    if kind == "extra_forbidden":
        known = _fields_of(root, loc[:-1])
        near = difflib.get_close_matches(str(loc[-1]), known, n=1)
        hint = (f" (did you mean '{near[0]}'?)" if near else f" (expected one of: {', '.join(known)})" if known
                else "")
        return key, f"unknown key{hint}"
    if kind == "literal_error":
        return key, f"expected one of {ctx.get('expected')}, got {got!r}"
    if kind in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
        op = {"greater_than": ">", "greater_than_equal": ">=", "less_than": "<", "less_than_equal": "<="}[kind]
        bound = next(iter(ctx.values()))
        return key, f"expected a number {op} {bound}, got {got!r}"
    if kind == "value_error":
        exc = ctx.get("error")
        if isinstance(exc, (MissingFor, BadValue)):
            key = ".".join([*(str(p) for p in loc), exc.key]) if loc else exc.key
            return key, str(exc)
        return key, str(exc)
    if kind == "finite_number":
        return key, f"expected a finite number, got {got!r}"
    if kind in ("float_type", "float_parsing", "int_type", "int_parsing", "int_from_float"):
        return key, f"expected a number, got {got!r}"
    if kind in ("list_type",):
        return key, f"expected a list, got {got!r}"
    if kind in ("too_short", "too_long"):
        return key, f"expected a list of {error['msg'].split('should have ')[-1].split(' after')[0]}"
    if kind in ("bool_type", "bool_parsing"):
        return key, f"expected true or false, got {got!r}"
    if kind in ("model_type", "dict_type"):
        return key, f"expected a table, got {got!r}"
    return key, error["msg"]


def validate_model(model: type[BaseModel], data: Any, source: str | Path = "<memory>", prefix: str = ""):
    """Validate ``data`` against the pydantic ``model``; raises :class:`ConfigError`.

    ``prefix`` is the dotted key of the table ``data`` came from (e.g. ``"dispersion"``),
    so the error names the key as it is written in the file. The later commands
    validate their own tables (``[dispersion]``, ``[optimiser]``, ``[[stages]]``) with
    this, and get the same one-line messages as the core config.
    """
    try:
        return model.model_validate(data)
    except ValidationError as err:
        # A misspelt key is reported twice by pydantic: as unknown, and its intended
        # name as missing. The unknown one (with its "did you mean") says more.
        errors = sorted(err.errors(), key=lambda e: e["type"] != "extra_forbidden")
        # ... so a missing key that an unknown sibling's "did you mean" names is not a
        # problem of its own.
        suggested = set()
        for e in errors:
            if e["type"] == "extra_forbidden":
                near = difflib.get_close_matches(str(e["loc"][-1]), _fields_of(model, tuple(e["loc"])[:-1]), n=1)
                if near:
                    suggested.add((*tuple(e["loc"])[:-1], near[0]))
        problems = []
        for e in errors:
            if e["type"] == "missing" and tuple(e["loc"]) in suggested:
                continue
            key, expected = _describe(e, model)
            if prefix:
                key = f"{prefix}.{key}" if key else prefix
            problems.append(ConfigError(source, key or None, expected))
        first, *others = problems
        raise ConfigError(first.path, first.key, first.expected, others=tuple(others)) from None


def validate_file(model: type[FileConfig], data: Any, source: str | Path = "<memory>") -> FileConfig:
    """:func:`validate_model` for the top table of a file, remembering ``source``."""
    cfg = validate_model(model, data, source)
    cfg._source = str(source)
    return cfg
