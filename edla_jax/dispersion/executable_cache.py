"""Compiled programs kept on disk across processes, so that a repeated command starts warm.

JAX's persistent compilation cache (turned on by the CLI, ``EDLA_JAX_CACHE_DIR``) skips
XLA's compilation of a program it has seen, but every process still traces the Python
function and lowers it to HLO before it can look the program up: for the dispersion's
lane-streamed RK4 program that takes seconds, more than the 10^5 trajectories'
integration takes on an accelerator. Here the *compiled executable* itself is serialised
(:mod:`jax.experimental.serialize_executable`) under a key of everything that can change
the program, and a later process loads it without tracing.

The key: the package's source (every ``.py`` file of ``edla_jax``), the JAX and jaxlib
versions, the argument structure (tree definition, shapes, dtypes, shardings), the
devices and what the caller adds (its static settings). Anything unreadable, stale or
not runnable is ignored and rebuilt: the cache can only cost a compilation, never change
a result. Programs with host callbacks (a progress bar, ``io_callback``) are never kept:
their callbacks live in the process that compiled them. An executable is kept only after
it has run as a later process will load it
(deserialised): one that JAX itself served from its persistent cache serialises, on XLA
CPU with jaxlib 0.10, into one that cannot run ("Function ... not found"), so when JAX's
cache has the program but this one does not (after an edit of the package that leaves
the program unchanged), the run falls back to JAX's cache, as without this module.
"""

from __future__ import annotations

import hashlib
import os
import pickle
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path
from typing import Any

import jax

__all__ = ["cache_directory", "compile_cached"]


def cache_directory() -> Path | None:
    """Where executables are kept: ``<jax_compilation_cache_dir>/edla_executables``, or None
    when JAX's persistent cache is off (library use, tests: plain ``jax.jit`` then)."""
    where = jax.config.jax_compilation_cache_dir
    return None if not where else Path(where) / "edla_executables"


@lru_cache(maxsize=1)
def _source_hash() -> str:
    digest = hashlib.sha256()
    root = Path(__file__).resolve().parents[1]  # the whole package
    for path in sorted(root.rglob("*.py")):
        digest.update(path.relative_to(root).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


@lru_cache(maxsize=1)
def _host_cpu() -> str:
    """The host CPU's model and feature flags (XLA:CPU compiles for them): a cache folder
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

    parts = [name, extra, _source_hash(), jax.__version__, jaxlib.__version__, str(treedef)]
    for leaf in leaves:
        sharding = getattr(leaf, "sharding", None)
        parts.append(f"{getattr(leaf, 'shape', ())}:{getattr(leaf, 'dtype', type(leaf))}:{sharding}")
    parts.append(",".join(f"{d.platform}:{d.device_kind}:{d.id}" for d in jax.devices()))
    parts.append(_host_cpu())
    parts.append(str(jax.process_count()))
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:32]


def compile_cached(fn: Callable, args: tuple, out_treedef, *, name: str, extra: str = "") -> Callable:
    """``fn`` compiled for ``args`` (a tuple of pytrees of arrays, shardings as they will be
    called with), as a callable of arguments of the same structure.

    ``out_treedef`` is the tree definition of ``fn``'s result (the caller builds it
    without tracing ``fn``: not tracing is the point). Without a cache directory, and in a
    multi-process run, this is ``jax.jit(fn)``. ``extra`` names static settings that the
    arguments do not show.
    """
    folder = cache_directory()
    if folder is None or jax.process_count() > 1:
        # Several processes: each compiles its own part of a program over every process's
        # devices, the key names no process (processes on one machine would share a
        # file), and a failed load, recompiled on one process only, would leave the
        # others in another program; JAX's own persistent cache serves them instead.
        return jax.jit(fn)
    from jax.experimental import serialize_executable

    leaves, treedef = jax.tree_util.tree_flatten(args)

    def flat(*flat_leaves):
        out = fn(*jax.tree_util.tree_unflatten(treedef, list(flat_leaves)))
        return jax.tree_util.tree_leaves(out)

    path = folder / f"{name}-{_key(name, leaves, treedef, extra)}.bin"
    compiled = None
    if path.exists():
        try:
            payload, in_tree, out_tree = pickle.loads(path.read_bytes())
            compiled = serialize_executable.deserialize_and_load(payload, in_tree, out_tree)
        except Exception:  # stale or truncated: rebuild below
            compiled = None
    fallback = None
    if compiled is None:
        lowered = jax.jit(flat).lower(*leaves)
        fallback = lowered.compile()
        compiled = fallback
        try:
            if "callback" in lowered.as_text():
                # A host callback is a Python object of this process: such a program
                # cannot be kept (one loaded back crashed the process).
                raise ValueError("a program with host callbacks is not kept")
            payload = serialize_executable.serialize(fallback)
            # Run the batch with the executable as a later process will load it (an
            # executable that JAX itself loaded from its persistent cache serialises into
            # one that cannot run on XLA CPU, jaxlib 0.10: "Function ... not found"); it
            # is kept only once it has run.
            compiled = serialize_executable.deserialize_and_load(*payload)
        except Exception:
            payload = None
    state = {"compiled": compiled, "checked": False}

    def call(*call_args: Any):
        flat_args = jax.tree_util.tree_leaves(call_args)
        if state["checked"]:
            out = state["compiled"](*flat_args)
        else:
            try:
                out = jax.block_until_ready(state["compiled"](*flat_args))
                if fallback is not None and payload is not None:
                    _write(path, payload)
            except Exception:
                path.unlink(missing_ok=True)
                state["compiled"] = fallback if fallback is not None else jax.jit(flat).lower(*leaves).compile()
                out = state["compiled"](*flat_args)
            state["checked"] = True
        return jax.tree_util.tree_unflatten(out_treedef, out)

    return call


def _write(path: Path, payload) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        tmp.write_bytes(pickle.dumps(payload))
        tmp.replace(path)
    except Exception:  # a read-only or full disk: run without keeping it
        pass
