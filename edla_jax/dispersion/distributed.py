"""What the processes of a multi-process dispersion exchange.

After :func:`edla_jax.distributed.initialise` every process runs the same dispersion:
the runner shards each batch's indices over every process's devices and brings every
outcome back to every process (:mod:`edla_jax.dispersion.runner`), so each holds the same
samples and computes the same statistics. Decisions a process takes on host data (the
adaptive stopping rule, the ``auto`` integrator's step) are taken as process 0 takes them
(:func:`from_first`), so that no rounding difference between hosts can send the processes
down different paths (a collective that one process never joins waits forever). Process 0
alone reads and writes the checkpoints; a resume hands its finished batches to the
others (:func:`share_batches`), so the checkpoint folder need not be on a file system the
other processes see. With one process every function here returns its input.
"""

from __future__ import annotations

import io
import json
from collections.abc import Sequence

import jax
import numpy as np

from .batches import Batch

__all__ = ["from_first", "is_main_process", "pack_batches", "share_batches", "unpack_batches", "wait_for_all"]


def is_main_process() -> bool:
    """Whether this is process 0 (the one that reads and writes files), or the only process."""
    return jax.process_index() == 0


def from_first(tree):
    """Process 0's value of ``tree`` (a pytree of NumPy arrays or scalars of the same shape
    and dtype on every process), on every process, as NumPy. Every process must call it
    (it is a collective); with one process, ``tree`` as NumPy."""
    if jax.process_count() == 1:
        return jax.tree.map(np.asarray, tree)
    from jax.experimental import multihost_utils

    # The others contribute zeros to a sum: exact for the integers and bytes sent here
    # (a float's -0.0 would come back +0.0).
    return multihost_utils.broadcast_one_to_all(jax.tree.map(np.asarray, tree))


def wait_for_all() -> None:
    """Return once every process has called it (a collective; nothing with one process).
    Process 0 calls it when its files are written, the others when they have flown their
    share: they wait here rather than in JAX's shutdown barrier, which gives up after
    ``shutdown_timeout_seconds`` (300 s) and aborts every process, process 0 in the
    middle of writing a large run's files included."""
    if jax.process_count() > 1:
        from_first(np.int32(0))


def _bytes_from_first(payload: bytes) -> bytes:
    size = int(from_first(np.int64(len(payload))))
    data = np.frombuffer(payload, dtype=np.uint8) if is_main_process() else np.zeros(size, dtype=np.uint8)
    return np.asarray(from_first(data), dtype=np.uint8).tobytes()


def share_batches(batches: Sequence, note: dict[str, str] | None = None) -> tuple[list, dict[str, str] | None]:
    """Process 0's finished batches (:class:`~edla_jax.dispersion.Batch`, read from its
    checkpoints) and ``note`` (a few strings, e.g. why it could not resume), on every
    process; the other processes' arguments are ignored. Every process must call it."""
    if jax.process_count() == 1:
        return list(batches), note
    return unpack_batches(_bytes_from_first(pack_batches(batches, note) if is_main_process() else b""))


def pack_batches(batches: Sequence, note: dict[str, str] | None = None) -> bytes:
    """``batches`` and ``note`` as bytes (an ``.npz`` archive, no pickled objects), which
    :func:`unpack_batches` reads back exactly."""
    arrays = {"note": np.asarray(json.dumps(note)),
              "spans": np.asarray([[b.start, b.stop] for b in batches], dtype=np.int64).reshape(-1, 2)}
    for i, b in enumerate(batches):
        arrays.update({f"{i}|inputs|{k}": np.asarray(v) for k, v in b.inputs.items()})
        arrays.update({f"{i}|outcomes|{k}": np.asarray(v) for k, v in b.outcomes.items()})
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def unpack_batches(payload: bytes) -> tuple[list, dict[str, str] | None]:
    """The batches and the note :func:`pack_batches` packed."""
    with np.load(io.BytesIO(payload), allow_pickle=False) as data:
        parts: dict[int, dict] = {}
        for name in data.files:
            if "|" in name:
                i, group, key = name.split("|", 2)
                parts.setdefault(int(i), {"inputs": {}, "outcomes": {}})[group][key] = data[name]
        batches = [Batch(int(start), int(stop), parts.get(i, {}).get("inputs", {}),
                         parts.get(i, {}).get("outcomes", {}))
                   for i, (start, stop) in enumerate(data["spans"])]
        return batches, json.loads(str(data["note"]))
