"""Atomic result files: a run's files all appear, or none do.

:class:`ResultWriter` writes a run's files into a hidden folder next to the output folder
and moves them into place only when the whole ``with`` block has succeeded: a run that
fails or is stopped (Ctrl-C, SIGTERM) leaves either all its files or none. The files are
flushed to disk (fsync) before they are renamed into place.
"""

from __future__ import annotations

import csv
import json
import os
import secrets
import shutil
import signal
import threading
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .results import to_jsonable
from .tables import Dataset, require_formats, table_csv, write_netcdf, write_parquet

__all__ = ["OutputFolderError", "ResultWriter", "check_output_folder"]


class OutputFolderError(ValueError):
    """An output folder that cannot take a run's results; ``str(err)`` is one line."""


def check_output_folder(out_dir: str | os.PathLike[str]) -> Path:
    """``out_dir`` resolved, or :class:`OutputFolderError` when no results could be written
    there: an empty name, an existing file, a file on the way to it, or a folder that
    cannot be written in. Checked before a run starts, so a long run does not end in an
    error at its last step."""
    if str(out_dir).strip() == "":
        raise OutputFolderError("expected the name of an output folder, got an empty string")
    out = Path(out_dir).resolve()
    if out.exists() and not out.is_dir():
        raise OutputFolderError(f"{out} exists and is not a folder")
    # The results are written next to the folder (a hidden temporary sibling), so its
    # nearest existing ancestor must be a folder this process can write in.
    ancestor = out.parent
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise OutputFolderError(f"{ancestor} is a file, so {out} cannot be made")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise OutputFolderError(f"cannot write in {ancestor} (permission denied)")
    return out


class _DeferInterrupt:
    """Hold SIGINT and SIGTERM while the finished files are moved into place, then deliver
    them: the move is the one moment where a stop would leave a half-updated folder."""

    _SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __enter__(self):
        self._pending: list[int] = []
        self._previous: dict[int, Any] = {}
        # Python handlers can only be set from the main thread, and one installed from C
        # (getsignal -> None) could not be restored afterwards.
        if threading.current_thread() is threading.main_thread():
            for signum in self._SIGNALS:
                previous = signal.getsignal(signum)
                if previous is not None:
                    self._previous[signum] = previous
                    signal.signal(signum, self._hold)
        return self

    def _hold(self, signum, frame):
        self._pending.append(signum)

    def __exit__(self, *exc):
        for signum, previous in self._previous.items():
            signal.signal(signum, previous)
        if signal.SIGTERM in self._pending:
            os.kill(os.getpid(), signal.SIGTERM)  # to its own handler, or the default: the end
        if signal.SIGINT in self._pending:
            raise KeyboardInterrupt
        return False


class ResultWriter:
    """Write a run's result files atomically: all of them or none.

    Every file goes into a hidden temporary folder beside ``out_dir`` (same file
    system, so the final move is a rename). When the ``with`` block ends normally the
    files are moved into ``out_dir`` (created if needed; files of the same name are
    replaced) and the files an earlier writer put there that this one did not write are
    removed, so that the folder holds one run's results (``.<name>.files.json`` beside
    the folder lists the files of the last run; a file it does not list, the user's own
    or a checkpoint, is left alone). When it ends with an exception — a bad config, a
    ``KeyboardInterrupt`` — the temporary folder is deleted, ``out_dir`` is not touched,
    and the exception goes on. Temporary folders left by a killed process are cleared
    by the next writer of the same ``out_dir``.

    Example::

        with ResultWriter(out) as w:
            w.write_npz("trajectory.npz", trajectory_arrays(traj))
            w.write_json("summary.json", summary)
            plot_trajectory(arrays, w.path)

    Names are paths relative to ``out_dir`` (subfolders allowed, no ``..``).
    """

    def __init__(self, out_dir: str | os.PathLike[str]):
        # resolve(): through a symlinked out_dir to the real folder, so the temporary
        # folder is on the same file system as the files' destination.
        self.out_dir = Path(out_dir).resolve()
        self._tmp: Path | None = None
        self._written: list[str] = []
        self._made_parents: list[Path] = []

    # -- lifecycle -------------------------------------------------------------------
    def __enter__(self) -> ResultWriter:
        if self._tmp is not None:
            raise RuntimeError("ResultWriter is already open")
        check_output_folder(self.out_dir)
        parent = self.out_dir.parent
        # Remember the folders made here, to take them away again if the run fails.
        self._made_parents = [p for p in (parent, *parent.parents) if not p.exists()]
        parent.mkdir(parents=True, exist_ok=True)
        self._clear_stale(parent)
        self._tmp = self._make_tmp(parent)
        self._written = []
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        tmp, self._tmp = self._tmp, None
        if tmp is None:
            return False
        if exc_type is not None:
            shutil.rmtree(tmp, ignore_errors=True)
            for folder in self._made_parents:  # innermost first; only if still empty
                try:
                    folder.rmdir()
                except OSError:
                    break
            return False
        try:
            with _DeferInterrupt():
                self._commit(tmp)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        return False

    @property
    def _prefix(self) -> str:
        return f".{self.out_dir.name}.partial-"

    @property
    def manifest_path(self) -> Path:
        """The list of the files the last successful writer of ``out_dir`` wrote there."""
        return self.out_dir.parent / f".{self.out_dir.name}.files.json"

    def _previous_files(self) -> list[str]:
        """The files of the last run's manifest (none if it is missing or damaged; names
        that would leave the folder are not taken)."""
        try:
            files = json.loads(self.manifest_path.read_text(encoding="utf-8")).get("files", [])
        except (OSError, ValueError, AttributeError):
            return []
        if not isinstance(files, list):
            return []
        return [name for name in files if isinstance(name, str) and _inside(name)]

    def _write_manifest(self, names: list[str]) -> None:
        target = self.manifest_path
        tmp = target.with_name(f"{target.name}.{os.getpid()}.tmp")
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump({"files": names}, f, indent=1)
            f.write("\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)

    def _make_tmp(self, parent: Path) -> Path:
        # Not tempfile.mkdtemp: its folder is private (0700), and when out_dir does not
        # exist yet this folder *becomes* out_dir, so it gets the ordinary umask.
        for _ in range(100):
            tmp = parent / f"{self._prefix}{os.getpid()}-{secrets.token_hex(4)}"
            try:
                tmp.mkdir()
            except FileExistsError:
                continue
            return tmp
        raise FileExistsError(f"could not create a temporary folder in {parent}")

    def _clear_stale(self, parent: Path) -> None:
        for entry in parent.glob(f"{self._prefix}*"):
            pid_text = entry.name[len(self._prefix) :].split("-", 1)[0]
            if pid_text.isdigit() and not _pid_alive(int(pid_text)):
                shutil.rmtree(entry, ignore_errors=True)

    def _commit(self, tmp: Path) -> None:
        written = [name for name in self._written if (tmp / name).exists()]  # a path() asked for, never written: not
        # On disk before they are renamed into place: after a crash of the machine the
        # folder holds the new files whole, or the old ones.
        folders = {tmp}
        for name in written:
            _fsync(tmp / name)
            folders.add((tmp / name).parent)
        for folder in folders:
            _fsync(folder)
        if not self.out_dir.exists():
            # One rename publishes the whole folder at once.
            os.replace(tmp, self.out_dir)
            _fsync(self.out_dir.parent)
            self._write_manifest(written)
            return
        stale = [name for name in self._previous_files() if name not in written]
        moved = set()
        for name in written:
            dest = self.out_dir / name
            dest.parent.mkdir(parents=True, exist_ok=True)
            os.replace(tmp / name, dest)
            moved.add(dest.parent)
        for name in stale:  # an earlier run's file this run does not write: not left beside its results
            old = self.out_dir / name
            if old.is_file() or old.is_symlink():
                old.unlink()
                moved.add(old.parent)
                for folder in old.parents:  # subfolders it leaves empty
                    if folder == self.out_dir or not folder.is_relative_to(self.out_dir):
                        break
                    try:
                        folder.rmdir()
                    except OSError:
                        break
        for folder in moved:
            if folder.exists():
                _fsync(folder)
        self._write_manifest(written)

    # -- writing ---------------------------------------------------------------------
    @property
    def written(self) -> list[str]:
        """Names written so far, in order."""
        return list(self._written)

    @property
    def temporary_folder(self) -> Path:
        """The folder the open writer writes into (its files move to ``out_dir`` on a
        successful exit): for another process that writes a file there, whose name is
        then given to :meth:`path`."""
        if self._tmp is None:
            raise RuntimeError("ResultWriter is not open: use it in a `with` block")
        return self._tmp

    def path(self, name: str) -> Path:
        """Temporary path for ``name`` (for writers such as ``Figure.savefig``); the file
        found there on a successful exit is moved to ``out_dir / name``."""
        if self._tmp is None:
            raise RuntimeError("ResultWriter is not open: use it in a `with` block")
        rel = Path(name)
        if rel.is_absolute() or ".." in rel.parts or not rel.parts:
            raise ValueError(f"result file name must be a relative path inside the output folder, got {name!r}")
        key = rel.as_posix()
        if key not in self._written:
            self._written.append(key)
        target = self._tmp / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        return target

    def final_path(self, name: str) -> Path:
        """Where ``name`` will be once the writer has closed successfully."""
        return self.out_dir / name

    def write_npz(self, name: str, arrays: Mapping[str, Any], compressed: bool = False) -> Path:
        """Write ``{name: array}`` as a NumPy ``.npz`` archive (JAX arrays converted)."""
        data = {str(k): np.asarray(v) for k, v in arrays.items()}
        save = np.savez_compressed if compressed else np.savez
        # A file object stops NumPy from appending ".npz" to a name that lacks it.
        with open(self.path(name), "wb") as f:
            save(f, **data)
        return self.final_path(name)

    def write_json(self, name: str, obj: Any, compact: bool = False) -> Path:
        """Write ``obj`` as indented JSON (see :func:`to_jsonable` for the conversions);
        ``compact``: without indentation or spaces, for data files that people open in
        other programs rather than read (a dispersion's GeoJSON footprint holds every
        landing point: indented, each coordinate pair takes four lines)."""
        layout = dict(separators=(",", ":")) if compact else dict(indent=2)
        try:  # plain data (a footprint's 10^5 points): JSON's C encoder alone, which refuses the rest
            text = json.dumps(obj, allow_nan=False, **layout)
        except (TypeError, ValueError):  # NumPy/JAX values, paths, sets, NaN: converted first
            text = json.dumps(to_jsonable(obj), allow_nan=False, **layout)
        return self.write_text(name, text + "\n")

    def write_csv(self, name: str, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> Path:
        """Write a CSV file: one header row, then ``rows`` (numbers written with full
        precision, NumPy/JAX scalars converted)."""
        with open(self.path(name), "w", newline="", encoding="utf-8") as f:
            out = csv.writer(f)
            out.writerow(list(header))
            for row in rows:
                out.writerow([_csv_cell(v) for v in row])
        return self.final_path(name)

    def write_table(
        self,
        stem: str,
        columns: Mapping[str, Any],
        formats: Sequence[str] = (),
        metadata: Mapping[str, Any] | None = None,
        dataset: Dataset | None = None,
        dim: str = "point",
        csv_text: str | None = None,
    ) -> list[Path]:
        """Write a tidy table (``{name: 1-D array}``, one row per entry) as ``stem.csv``
        always, and as ``stem.parquet`` / ``stem.nc`` where ``formats`` asks for
        ``"parquet"`` / ``"netcdf"`` (:mod:`edla_jax.io.tables`). The netCDF file is
        ``dataset`` where given (a table with further, multi-dimensional variables),
        else the table over the dimension ``dim``; ``metadata`` goes into both.
        ``csv_text``: the CSV text of ``columns`` (:func:`~edla_jax.io.table_csv`) where the
        caller has made it already, e.g. on another thread while it wrote other files.

        Raises:
            FormatError: a format unknown, or its package not installed.
        """
        formats = require_formats(formats)
        self.write_text(f"{stem}.csv", table_csv(columns) if csv_text is None else csv_text)
        paths = [self.final_path(f"{stem}.csv")]
        if "parquet" in formats:
            write_parquet(self.path(f"{stem}.parquet"), columns, {k: str(v) for k, v in (metadata or {}).items()})
            paths.append(self.final_path(f"{stem}.parquet"))
        if "netcdf" in formats:
            if dataset is None:
                dataset = Dataset.of_table(columns, dim, metadata)
            write_netcdf(self.path(f"{stem}.nc"), dataset)
            paths.append(self.final_path(f"{stem}.nc"))
        return paths

    def write_text(self, name: str, text: str) -> Path:
        """Write a UTF-8 text file."""
        with open(self.path(name), "w", encoding="utf-8") as f:
            f.write(text)
        return self.final_path(name)


def _csv_cell(value: Any) -> Any:
    if isinstance(value, (str, bool, int)) or value is None:
        return value
    if isinstance(value, float):
        return repr(float(value))  # shortest round-trip form, also for np.float64
    if hasattr(value, "__array__") or isinstance(value, np.generic):
        item = np.asarray(value)
        if item.ndim == 0:
            return _csv_cell(item.item())
    return value


def _inside(name: str) -> bool:
    """Whether ``name`` is a relative path that stays inside a folder."""
    rel = Path(name)
    return bool(rel.parts) and not rel.is_absolute() and ".." not in rel.parts


def _fsync(path: Path) -> None:
    """Flush a file's data (or a folder's entries) to disk. A folder that cannot be opened
    or flushed (not every system allows it) is left to the system; a file's failure is an
    error."""
    folder = path.is_dir()
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        if folder:
            return
        raise
    try:
        os.fsync(fd)
    except OSError:
        if not folder:
            raise
    finally:
        os.close(fd)


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True
    return True
