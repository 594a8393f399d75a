"""What the jobs share: the fingerprint of a run, and the checkpoints of long runs.

A fingerprint is a short hash of everything that determines a run's results (the resolved
config, less what only changes how much is run); every checkpoint carries the fingerprint
of the run that wrote it, and a resume uses no file of another run.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import jax
import numpy as np

from ..config import MAX_ITERATIONS, Config, ConfigError
from ..io import CheckpointError, read_checkpoint, read_checkpoint_header, to_jsonable, write_checkpoint

if TYPE_CHECKING:
    from ..dispersion import Batch
    from ..optimise import History

__all__ = [
    "batch_file_name",
    "check_iterations_override",
    "fingerprint",
    "load_dispersion_batches",
    "load_solver_checkpoint",
    "progress_bar",
    "save_dispersion_batch",
    "save_solver_checkpoint",
]

_SOLVER_KIND = "optimiser-state"
_BATCH_KIND = "dispersion-batch"


def fingerprint(payload: Any) -> str:
    """A short hash of ``payload`` (JSON-able after :func:`~edla_jax.io.to_jsonable`)."""
    text = json.dumps(to_jsonable(payload), sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def save_solver_checkpoint(path: Path, state, history: History | list, run_fingerprint: str) -> None:
    """A solver state (every leaf) and the history so far, atomically."""
    from ..optimise import History  # the optimisers' import, only for their checkpoints

    rows = history.rows if isinstance(history, History) else history
    columns = history.columns if isinstance(history, History) else None
    table = np.asarray(rows, dtype=float).reshape(len(rows), -1) if rows else np.zeros((0, 0))
    write_checkpoint(path, {"state": state, "history": table}, kind=_SOLVER_KIND, fingerprint=run_fingerprint,
                     meta={"history_shape": list(table.shape), "history_columns": columns})


def load_solver_checkpoint(path: Path, template, run_fingerprint: str, source: str):
    """``(state, history rows)`` of a solver checkpoint; ``template`` gives the state's
    structure. Raises :class:`ConfigError` (one line) for a file that cannot be resumed."""
    def like_of(header):
        shape = tuple(header["meta"].get("history_shape", (0, 0)))
        return {"state": template, "history": np.zeros(shape)}

    try:
        tree, _ = read_checkpoint(path, kind=_SOLVER_KIND, fingerprint=run_fingerprint, like_of=like_of)
    except CheckpointError as err:
        raise ConfigError(err.path, None, err.reason) from None
    state = jax.tree.map(jax.numpy.asarray, tree["state"])
    return state, [list(r) for r in np.asarray(tree["history"])]


def batch_file_name(start: int, stop: int) -> str:
    """The checkpoint file of the batch of samples ``start .. stop - 1``."""
    return f"samples_{start:010d}_{stop:010d}.ckpt"


def save_dispersion_batch(folder: Path, batch: Batch, run_fingerprint: str) -> None:
    """One finished batch of a Monte Carlo, in its own file carrying the run's fingerprint."""
    shapes = {f"inputs.{k}": list(v.shape) for k, v in batch.inputs.items()}
    shapes |= {f"outcomes.{k}": list(v.shape) for k, v in batch.outcomes.items()}
    dtypes = {f"inputs.{k}": str(v.dtype) for k, v in batch.inputs.items()}
    dtypes |= {f"outcomes.{k}": str(v.dtype) for k, v in batch.outcomes.items()}
    write_checkpoint(folder / batch_file_name(batch.start, batch.stop), {"inputs": batch.inputs, "outcomes": batch.outcomes},
                     kind=_BATCH_KIND, fingerprint=run_fingerprint,
                     meta={"start": batch.start, "stop": batch.stop, "shapes": shapes, "dtypes": dtypes})


def load_dispersion_batches(folder: Path, run_fingerprint: str) -> list[Batch]:
    """The batches a run with this fingerprint left in ``folder``, in order, no two
    overlapping. A file is taken by the fingerprint in its own header, so the files of
    another run in the same folder are left out one by one; so are a damaged file and one
    whose name is not that of the batch it holds (their samples are run again). Raises
    :class:`ConfigError` when the folder holds another run's checkpoints only."""
    from ..dispersion import Batch  # here: the other commands' jobs do not import the dispersion layer

    batches, foreign = [], False
    for file in sorted(folder.glob("samples_*_*.ckpt")):
        try:
            header = read_checkpoint_header(file)
        except CheckpointError:
            continue
        if header.get("kind") != _BATCH_KIND:
            continue
        if header["fingerprint"] != run_fingerprint:
            foreign = True
            continue
        meta = header["meta"]
        try:
            named = file.name == batch_file_name(int(meta["start"]), int(meta["stop"]))
        except (KeyError, TypeError, ValueError):
            continue
        if not named:  # a copied or renamed file: not the batch its name says
            continue

        def like_of(h, meta=meta):
            def part(prefix):
                return {k[len(prefix):]: np.zeros(s, dtype=meta["dtypes"][k]) for k, s in meta["shapes"].items()
                        if k.startswith(prefix)}
            return {"inputs": part("inputs."), "outcomes": part("outcomes.")}

        try:
            tree, _ = read_checkpoint(file, kind=_BATCH_KIND, fingerprint=run_fingerprint, like_of=like_of)
        except CheckpointError:
            continue
        batches.append(Batch(int(meta["start"]), int(meta["stop"]),
                             {k: np.asarray(v) for k, v in tree["inputs"].items()},
                             {k: np.asarray(v) for k, v in tree["outcomes"].items()}))
    if foreign and not batches:
        raise ConfigError(folder, None, "checkpoints of a different config or dispersion: run without --resume to start afresh")
    kept: list[Batch] = []
    for b in sorted(batches, key=lambda b: (b.start, b.stop)):
        if not kept or b.start >= kept[-1].stop:  # rows are taken once
            kept.append(b)
    return kept


def progress_bar(total: int, desc: str, unit: str = "it", initial: int = 0):
    """A tqdm bar on stderr (None where tqdm cannot draw one)."""
    import sys

    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc=desc, unit=unit, file=sys.stderr, leave=False, dynamic_ncols=True)


def check_iterations_override(config: Config, iterations: int | None) -> None:
    """``--iterations`` within the bound of ``optimiser.iterations``; raises
    :class:`ConfigError` naming that key."""
    if iterations is not None and not 0 < iterations <= MAX_ITERATIONS:
        raise ConfigError(config.source, "optimiser.iterations",
                          f"an integer in 1 ... {MAX_ITERATIONS} (from --iterations), got {iterations}")
