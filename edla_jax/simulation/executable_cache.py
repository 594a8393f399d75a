"""Compiled programs kept on disk across processes, so that a repeated command starts warm.

JAX's persistent compilation cache (turned on by the CLI, ``EDLA_JAX_CACHE_DIR``) skips
XLA's compilation of a program it has seen, but every process still traces the Python
function and lowers it to HLO before it can look the program up: for the dispersion's
lane-streamed RK4 program that takes seconds, more than the 10^5 trajectories'
integration takes on an accelerator. Here the *compiled executable* itself is serialised
(:mod:`jax.experimental.serialize_executable`) under a key of everything that can change
the program, and a later process loads it without tracing.

The key: the package's source (every ``.py`` file of ``edla_jax``), the JAX and jaxlib
versions, the compiler's settings (``XLA_FLAGS``), the argument structure (tree
definition, shapes, dtypes, shardings), the devices and what the caller adds (its static
settings). Anything unreadable, stale or
not runnable is ignored and rebuilt: the cache can only cost a compilation, never change
a result. Programs with host callbacks (a progress bar, ``io_callback``) are never kept:
their callbacks live in the process that compiled them. An executable is kept only after
it has run as a later process will load it (deserialised); that check runs on a thread of
its own while the caller goes on with the compiled executable, and the process's exit
waits for it (:func:`wait_for_kept`). One that JAX itself served from its persistent
cache serialises, on XLA CPU with jaxlib 0.10, into one that cannot run ("Function ...
not found"), so a program is named by its key here: JAX's cache holds it only where this
one has held it, and when it still does (a kept file removed by hand) the run falls back
to JAX's cache.
"""

from __future__ import annotations

import atexit
import hashlib
import os
import pickle
import threading
from collections import OrderedDict
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path
from typing import Any

import jax

__all__ = ["cache_directory", "cached_program", "call_cached", "compile_cached", "fusion_emitters", "host_cpu_hash",
           "source_digest_now", "source_hash", "wait_for_kept"]


def fusion_emitters() -> dict[str, bool] | None:
    """Compiler options (for :func:`compile_cached`) that compile one program by XLA:CPU's
    MLIR fusion emitters whatever the process's ``XLA_FLAGS`` say (the command line's
    elemental flavour takes the older elemental emitters for every program): for a program
    that loops over vectors, which the fusion emitters vectorise better. None where JAX's
    backend is not a CPU (the option is XLA:CPU's)."""
    return {"xla_cpu_use_fusion_emitters": True} if jax.default_backend() == "cpu" else None


def cache_directory() -> Path | None:
    """Where executables are kept: ``<jax_compilation_cache_dir>/edla_executables``, or None
    (plain ``jax.jit`` then) when JAX's persistent cache is off (library use) or
    ``EDLA_JAX_KEEP_EXECUTABLES=off`` (JAX's cache alone: every run traces again)."""
    if os.environ.get("EDLA_JAX_KEEP_EXECUTABLES", "").lower() in ("off", "0", "no", "false"):
        return None
    where = jax.config.jax_compilation_cache_dir
    return None if not where else Path(where) / "edla_executables"


def source_digest_now() -> str:
    """A digest of the package's source (every ``.py`` file) as it is on disk now."""
    digest = hashlib.sha256()
    root = Path(__file__).resolve().parents[1]  # the whole package
    for path in sorted(root.rglob("*.py")):
        digest.update(path.relative_to(root).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


@lru_cache(maxsize=1)
def source_hash() -> str:
    """:func:`source_digest_now` once per process: a kept program or choice is stale after
    any edit."""
    return source_digest_now()


@lru_cache(maxsize=1)
def host_cpu_hash() -> str:
    """A digest of the host CPU's model and feature flags (XLA:CPU compiles for them): a cache folder
    shared between machines must not hand one's executables to another."""
    import platform

    text = platform.processor() + platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.startswith(("model name", "flags", "Features")):
                    text += line
                if line.startswith(("flags", "Features")):
                    break
    except OSError:
        pass
    return hashlib.sha256(text.encode()).hexdigest()


def _key(name: str, leaves: list, treedef, extra: str) -> str:
    import jaxlib

    # XLA_FLAGS too: the compiler's settings (which emitters, fast math) can change a program's
    # numbers, so a program is loaded only under the settings it was compiled with.
    parts = [name, extra, source_hash(), jax.__version__, jaxlib.__version__, os.environ.get("XLA_FLAGS", ""),
             str(treedef)]
    for leaf in leaves:
        sharding = getattr(leaf, "sharding", None)
        parts.append(f"{getattr(leaf, 'shape', ())}:{getattr(leaf, 'dtype', type(leaf))}:{sharding}")
    parts.append(",".join(f"{d.platform}:{d.device_kind}:{d.id}" for d in jax.devices()))
    parts.append(host_cpu_hash())
    parts.append(str(jax.process_count()))
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:32]


#: The executables this process has loaded or kept, by file: a program built again in the
#: same process (a second command run from Python, another batch of a tuning, a test)
#: takes the loaded one instead of reading and deserialising its file again. The newest
#: are held; the key in the file's name is the program's whole key, and a file changed
#: since (replaced, damaged) is read again as a new process would read it.
_LOADED: OrderedDict[Path, tuple[tuple, Callable, Any]] = OrderedDict()
_LOADED_MAX = 32
_LOADED_LOCK = threading.Lock()
#: The signature of an executable compiled in this process whose file is being written.
_PENDING = ("pending",)


def _file_signature(path: Path) -> tuple | None:
    try:
        st = path.stat()
    except OSError:
        return None
    return st.st_ino, st.st_size, st.st_mtime_ns


def _remember(path: Path, compiled: Callable, out_treedef, pending: bool = False) -> None:
    """Remember the executable of ``path`` for a program built again in this process:
    loaded from the file as it is now, or (``pending``) compiled here and not yet written,
    which serves until the file is written."""
    signature = _PENDING if pending else _file_signature(path)
    if signature is None:
        return
    with _LOADED_LOCK:
        _LOADED[path] = (signature, compiled, out_treedef)
        _LOADED.move_to_end(path)
        while len(_LOADED) > _LOADED_MAX:
            _LOADED.popitem(last=False)


def _recalled(path: Path) -> tuple[Callable, Any] | None:
    """The executable and result structure loaded from ``path`` in this process, while
    the file is the one it was loaded from."""
    with _LOADED_LOCK:
        kept = _LOADED.get(path)
        if kept is None:
            return None
        if kept[0] is not _PENDING and kept[0] != _file_signature(path):
            del _LOADED[path]
            return None
        _LOADED.move_to_end(path)
        return kept[1:]


def _load_file(path: Path) -> tuple[Callable, Any] | None:
    """The executable kept in ``path`` and its result's tree structure, loaded onto the
    devices it was compiled for; None where the file is unreadable or stale."""
    from jax.experimental import serialize_executable

    try:
        payload, in_tree, out_tree, kept_structure, uses_lapack, device_ids = _loads(path.read_bytes())
        if uses_lapack:
            _initialise_lapack()
        compiled = serialize_executable.deserialize_and_load(payload, in_tree, out_tree,
                                                             execution_devices=_devices_of(device_ids))
    except Exception:  # stale or truncated: rebuilt by the caller
        return None
    return compiled, kept_structure


def compile_cached(fn: Callable, args: tuple, out_treedef=None, *, name: str, extra: str = "",
                   before_compile: Callable[[], None] | None = None,
                   after_load: Callable[[], None] | None = None,
                   compiler_options: dict[str, Any] | None = None) -> Callable:
    """``fn`` compiled for ``args`` (a tuple of pytrees of arrays, shardings as they will be
    called with), as a callable of arguments of the same structure.

    ``out_treedef`` is the tree definition of ``fn``'s result, where the caller can build
    it without tracing ``fn`` (not tracing is the point); None: the structure is learnt
    from the one trace that compiles the program and kept on disk with it. Without a
    cache directory, and in a multi-process run, this is ``jax.jit(fn)``. ``extra`` names
    static settings that the arguments do not show (static fields of equinox modules are
    part of the tree definition, which is in the key). ``before_compile()`` is called
    when the program is compiled (not loaded), once it is traced and lowered, as XLA's
    compilation begins: where a caller starts other work that would otherwise take turns
    with the trace at Python's lock. ``after_load()`` is called when the program is read
    from its file instead (not when this process holds it already): where a caller starts
    work that runs beside this program's calls. ``compiler_options``: XLA's options for
    this program's compilation (``Lowered.compile``; e.g. :func:`fusion_emitters`), on top
    of ``XLA_FLAGS``, and part of the key; the plain ``jax.jit(fn)`` takes ``XLA_FLAGS``
    alone (library use has no flavour for them to undo).
    """
    folder = cache_directory()
    if folder is None or jax.process_count() > 1:
        # Several processes: each compiles its own part of a program over every process's
        # devices, the key names no process (processes on one machine would share a
        # file), and a failed load, recompiled on one process only, would leave the
        # others in another program; JAX's own persistent cache serves them instead.
        return jax.jit(fn)
    leaves, treedef = jax.tree_util.tree_flatten(args)
    traced_structure = []

    def flat(*flat_leaves):
        out = fn(*jax.tree_util.tree_unflatten(treedef, list(flat_leaves)))
        out_leaves, structure = jax.tree_util.tree_flatten(out)
        traced_structure.append(structure)
        return out_leaves

    if compiler_options:
        extra = f"{extra} options={sorted(compiler_options.items())!r}"
    key = _key(name, leaves, treedef, extra)
    # The program is named by its key, so that JAX's persistent cache holds it only when
    # this cache has held it: an executable JAX serves from its cache serialises into one
    # that cannot run (see the module's docstring), one compiled afresh into one that does.
    flat.__name__ = f"{name.replace('-', '_')}_{key[:12]}"
    path = folder / f"{name}-{key}.bin"
    # Loaded and run in this process already (checked), else loaded from the file.
    loaded = recalled = _recalled(path)
    if loaded is None and path.exists():
        loaded = _load_file(path)
        if loaded is not None and after_load is not None:
            after_load()
    compiled = None
    if loaded is not None:
        compiled, kept_structure = loaded
        if out_treedef is None:
            out_treedef = kept_structure
    fallback = keep = None
    if compiled is None:
        lowered = jax.jit(flat).lower(*leaves)
        if before_compile is not None:
            before_compile()
        fallback = compiled = lowered.compile(compiler_options)
        if out_treedef is None:
            out_treedef = traced_structure[-1]
        try:
            text = lowered.as_text()
            # A host callback is a Python object of this process: such a program cannot
            # be kept (one loaded back crashed the process).
            keep = None if "callback" in text else _Keeper(path, fallback, out_treedef, "lapack_" in text)
        except Exception:  # not printable or not serialisable: not kept
            keep = None
    state = {"compiled": compiled, "checked": recalled is not None}

    def call(*call_args: Any):
        flat_args = jax.tree_util.tree_leaves(call_args)
        if state["checked"]:
            out = state["compiled"](*flat_args)
        elif fallback is not None:
            # Compiled here: it runs as compiled, and is kept on a thread of its own.
            out = fallback(*flat_args)
            if keep is not None:
                keep.start(flat_args)
            state["checked"] = True
        else:
            try:  # loaded from its file: kept only if it runs
                out = jax.block_until_ready(state["compiled"](*flat_args))
                _remember(path, state["compiled"], out_treedef)
            except Exception:
                path.unlink(missing_ok=True)
                state["compiled"] = jax.jit(flat).lower(*leaves).compile(compiler_options)
                out = state["compiled"](*flat_args)
            state["checked"] = True
        return jax.tree_util.tree_unflatten(out_treedef, out)

    return call


#: The threads writing executables compiled in this process (:class:`_Keeper`), and
#: whether the exit handler that waits for them is registered (at the first, so that it
#: runs before the handlers JAX registered as its backend started).
_KEEPERS: list[threading.Thread] = []
_EXIT_WAIT_REGISTERED = False


def wait_for_kept() -> None:
    """Wait until every executable this process is keeping is on disk (or dropped). The
    process's exit handlers wait too, so a command's programs are kept before it ends."""
    with _LOADED_LOCK:
        threads = list(_KEEPERS)
    for thread in threads:
        thread.join()
    with _LOADED_LOCK:
        _KEEPERS[:] = [t for t in _KEEPERS if t.is_alive()]


class _Keeper:
    """Keeps an executable compiled in this process. It is serialised at once (an
    executable that has run may hold parts that do not serialise), then, off the caller's
    thread, loaded back as a later process will (onto the devices it was compiled for) and
    run on the first call's arguments; the file is written only if it ran (an executable
    that JAX itself loaded from its persistent cache serialises, on XLA:CPU with jaxlib
    0.10, into one that cannot run: "Function ... not found"). Until the file is written, a
    program built again in this process takes the compiled one."""

    def __init__(self, path: Path, compiled: Callable, out_treedef, uses_lapack: bool):
        from jax.experimental import serialize_executable

        device_ids = tuple(d.id for d in compiled.runtime_executable().local_devices())
        self.payload = (*serialize_executable.serialize(compiled), out_treedef, uses_lapack, device_ids)
        self.path, self.compiled, self.out_treedef = path, compiled, out_treedef

    def start(self, flat_args: list) -> None:
        global _EXIT_WAIT_REGISTERED
        _remember(self.path, self.compiled, self.out_treedef, pending=True)
        thread = threading.Thread(target=self._keep, args=(flat_args,), name="edla-keep-executable", daemon=True)
        with _LOADED_LOCK:
            if not _EXIT_WAIT_REGISTERED:
                atexit.register(wait_for_kept)
                _EXIT_WAIT_REGISTERED = True
            _KEEPERS.append(thread)
        thread.start()

    def _keep(self, flat_args: list) -> None:
        from jax.experimental import serialize_executable

        try:
            loaded = serialize_executable.deserialize_and_load(*self.payload[:3],
                                                               execution_devices=_devices_of(self.payload[-1]))
            jax.block_until_ready(loaded(*flat_args))
        except Exception:  # not runnable as loaded: this process goes on with the compiled one
            return
        _write(self.path, self.payload)
        _remember(self.path, loaded, self.out_treedef)


def cached_program(fn: Callable, jitted: Callable, args: tuple, *, name: str, extra: str = "",
                   before_compile: Callable[[], None] | None = None,
                   after_load: Callable[[], None] | None = None) -> Callable:
    """A callable of arguments shaped as ``args``: the kept executable of ``fn`` where the
    cache is on (a repeated command loads the compiled program instead of tracing it;
    building it reads the file, so build it once per process and call it as often as
    needed), else ``jitted`` (``fn`` jitted at the caller's module, so that repeated calls
    reuse its trace). Arguments with a non-array leaf (which ``eqx.filter_jit`` would
    treat as static) take the plain path: the cache's key knows arrays and static fields
    only. ``extra``, ``before_compile`` and ``after_load`` as for :func:`compile_cached`."""
    import equinox as eqx

    if cache_directory() is None or not all(eqx.is_array(leaf) for leaf in jax.tree_util.tree_leaves(args)):
        return jitted
    return compile_cached(fn, args, name=name, extra=extra, before_compile=before_compile, after_load=after_load)


def call_cached(fn: Callable, jitted: Callable, *args, name: str, extra: str = ""):
    """``fn(*args)`` through :func:`cached_program`, for a program called once per process."""
    return cached_program(fn, jitted, args, name=name, extra=extra)(*args)


def _sentinels() -> dict[str, object]:
    """Objects that tree definitions hold by identity: Equinox marks an absent field with
    its ``MISSING`` singleton and tests ``is MISSING`` when it unflattens, so a pickled
    copy would be taken for a value. They are pickled by name instead."""
    try:
        from equinox._module._flatten import MISSING
    except ImportError:  # another Equinox: its modules' structures are learnt by tracing
        return {}
    return {"equinox.MISSING": MISSING}


def _devices_of(device_ids: tuple[int, ...]) -> list:
    """The devices, in the executable's order, that a kept program was compiled for.
    Loaded without them, an executable is placed on every device of the process: a
    one-device program (a single flight, in a dispersion's process of one CPU device per
    core) then asks for a shard of each argument on each device and does not run."""
    by_id = {d.id: d for d in jax.devices()}
    return [by_id[i] for i in device_ids]  # an id this process lacks: stale, rebuilt


def _dumps(payload) -> bytes:
    import io

    by_id = {id(obj): name for name, obj in _sentinels().items()}
    buffer = io.BytesIO()
    pickler = pickle.Pickler(buffer)
    pickler.persistent_id = lambda obj: by_id.get(id(obj))
    pickler.dump(payload)
    return buffer.getvalue()


def _loads(data: bytes):
    import io

    sentinels = _sentinels()
    unpickler = pickle.Unpickler(io.BytesIO(data))
    unpickler.persistent_load = lambda name: sentinels[name]  # an unknown name: stale, rebuilt
    return unpickler.load()


def _initialise_lapack() -> None:
    """XLA:CPU's LAPACK kernels (QR, triangular solves) reach LAPACK through function
    pointers that jaxlib fills in only when a program using them is lowered in this
    process; a loaded executable that calls them before any such lowering crashes the
    process. Fill them in as that lowering would."""
    try:
        from jax._src.lax.linalg import initialize_lapack

        initialize_lapack()
    except Exception:  # another JAX: lower a small QR, which does the same
        import jax.numpy as jnp

        jax.jit(jnp.linalg.qr).lower(jax.ShapeDtypeStruct((2, 2), jnp.float64))


def _write(path: Path, payload) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        tmp.write_bytes(_dumps(payload))
        tmp.replace(path)
    except Exception:  # a read-only or full disk: run without keeping it
        pass
