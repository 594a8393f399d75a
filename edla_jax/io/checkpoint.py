"""One checkpoint format for every long run (optimisations, dispersion batches).

A checkpoint file is a short header and a pytree::

    b"EDLA-JAX-CHECKPOINT 1\\n"  |  8-byte length  |  JSON header  |  equinox leaves

The header names what wrote the file (``kind``), the fingerprint of the run (a hash of
everything that determines its results: a resume refuses another run's file) and any
metadata the writer adds; the pytree's array leaves follow in
:func:`equinox.tree_serialise_leaves`'s format, read back into a template of the same
structure. Files are written to a temporary name, flushed to disk and renamed, so a
killed run leaves whole files only; a damaged file is reported as a
:class:`CheckpointError` in one line.
"""

from __future__ import annotations

import io
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["CheckpointError", "read_checkpoint", "read_checkpoint_header", "write_checkpoint"]

_MAGIC = b"EDLA-JAX-CHECKPOINT 1\n"


class CheckpointError(Exception):
    """A checkpoint that cannot be used; ``str(err)`` is the one-line reason."""

    def __init__(self, path: str | os.PathLike, reason: str):
        self.path, self.reason = str(path), reason
        super().__init__(f"{path}: {reason}")


def write_checkpoint(path: str | os.PathLike, tree: Any, *, kind: str, fingerprint: str,
                     meta: dict | None = None) -> None:
    """Write ``tree`` (its array leaves) with a header, atomically (temporary file, fsync,
    rename)."""
    path = Path(path)
    header = json.dumps({"kind": kind, "fingerprint": fingerprint, "meta": meta or {}}, sort_keys=True).encode()
    import equinox as eqx  # here: importing the result files' layer does not start JAX

    buffer = io.BytesIO()
    eqx.tree_serialise_leaves(buffer, tree)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        f.write(_MAGIC)
        f.write(len(header).to_bytes(8, "little"))
        f.write(header)
        f.write(buffer.getvalue())
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _read(path: Path) -> tuple[dict, bytes]:
    try:
        data = path.read_bytes()
    except OSError as err:
        raise CheckpointError(path, f"cannot read the checkpoint ({err.strerror or err})") from None
    if not data.startswith(_MAGIC) or len(data) < len(_MAGIC) + 8:
        raise CheckpointError(path, "not an edla_jax checkpoint (or a damaged one)")
    start = len(_MAGIC) + 8
    size = int.from_bytes(data[len(_MAGIC):start], "little")
    if start + size > len(data):
        raise CheckpointError(path, "a damaged checkpoint (truncated header)")
    try:
        header = json.loads(data[start:start + size].decode())
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise CheckpointError(path, "a damaged checkpoint (unreadable header)") from None
    if not isinstance(header, dict) or not {"kind", "fingerprint", "meta"} <= set(header):
        raise CheckpointError(path, "a damaged checkpoint (incomplete header)")
    return header, data[start + size:]


def read_checkpoint_header(path: str | os.PathLike) -> dict:
    """The header of a checkpoint (``kind``, ``fingerprint``, ``meta``)."""
    return _read(Path(path))[0]


def read_checkpoint(path: str | os.PathLike, like: Any = None, *, kind: str, fingerprint: str,
                    like_of: Callable[[dict], Any] | None = None) -> tuple[Any, dict]:
    """``(tree, header)`` of a checkpoint written by ``kind`` for the run ``fingerprint``.

    Args:
        like: a pytree of the structure, shapes and dtypes written.
        like_of: instead of ``like``, a function of the header that returns it (for trees
            whose sizes the header records).

    Raises:
        CheckpointError: the file is unreadable, damaged, of another kind, of another run
            (fingerprint), or of another problem size.
    """
    path = Path(path)
    header, payload = _read(path)
    if header["kind"] != kind:
        raise CheckpointError(path, f"a checkpoint of {header['kind']!r}, not of {kind!r}")
    if header["fingerprint"] != fingerprint:
        raise CheckpointError(path, "a checkpoint of another run (its config differs; run without --resume to start afresh)")
    template = like_of(header) if like_of is not None else like
    import equinox as eqx
    import jax

    try:
        tree = eqx.tree_deserialise_leaves(io.BytesIO(payload), template)
    except Exception as err:  # truncated arrays: numpy raises several kinds
        raise CheckpointError(path, f"a damaged checkpoint ({type(err).__name__})") from None
    for got, want in zip(jax.tree.leaves(tree), jax.tree.leaves(template)):
        if np.shape(got) != np.shape(want) or np.asarray(got).dtype != np.asarray(want).dtype:
            raise CheckpointError(path, "a checkpoint of another problem size (run without --resume to start afresh)")
    return tree, header
