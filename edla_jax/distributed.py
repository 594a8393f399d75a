"""JAX's multi-process runtime, started before anything else uses JAX.

A dispersion can run as several processes, the way a cluster runs one: each process
drives its own devices, and :func:`jax.devices` becomes every process's devices, over
which the batches are sharded as over one machine's (:mod:`edla_jax.dispersion.runner`).
:func:`initialise` starts that runtime (:func:`jax.distributed.initialize`); it must run
before JAX's backend starts, that is before any array is made, and importing most of this
package makes arrays (its constants). So this module imports nothing but the standard
library until :func:`initialise` runs: ``import edla_jax.distributed`` first, then the rest.
What the processes exchange once started is in :mod:`edla_jax.dispersion.distributed`.

Where the three settings come from, first match first:

- the arguments (the command line's ``--coordinator HOST:PORT``, ``--processes N``,
  ``--process-id I``);
- the variables JAX itself reads in :func:`jax.distributed.initialize`:
  ``JAX_COORDINATOR_ADDRESS`` (``HOST:PORT`` of process 0), ``JAX_COORDINATOR_PORT`` (a
  port for an address JAX derives from a cluster), ``JAX_COORDINATOR_BIND_ADDRESS`` and
  ``JAX_LOCAL_DEVICE_IDS``;
- a cluster launcher JAX detects: Slurm (a job step, ``srun``: ``SLURM_JOB_ID``,
  ``SLURM_STEP_NODELIST``, ``SLURM_NTASKS``, ``SLURM_PROCID``, ``SLURM_LOCALID``) and Open MPI (``mpirun``:
  ``OMPI_MCA_orte_hnp_uri``, ``OMPI_COMM_WORLD_SIZE``, ``OMPI_COMM_WORLD_RANK``,
  ``OMPI_COMM_WORLD_LOCAL_RANK``); the coordinator is then the launcher's first node.

Nothing is started for a single process: without the arguments, a run starts the runtime
only where ``JAX_COORDINATOR_ADDRESS`` is set or a launcher announces more than one
process (a one-task ``srun`` runs as a plain process), and ``processes = 1`` never starts it.

On a CPU the processes exchange data through Gloo over TCP
(``jax_cpu_collectives_implementation``, set to ``gloo`` here unless
``JAX_CPU_COLLECTIVES_IMPLEMENTATION`` chooses otherwise, e.g. ``mpi``); GPUs use NCCL.
"""

from __future__ import annotations

import argparse
import os
import sys

__all__ = [
    "CLUSTER_VARIABLES",
    "JAX_VARIABLES",
    "SHUTDOWN_TIMEOUT_S",
    "DistributedSetupError",
    "announced_processes",
    "coordinator_argument",
    "initialise",
    "process_count_argument",
    "process_id_argument",
    "requested",
    "start_for_command",
]

#: The variables :func:`jax.distributed.initialize` reads itself.
JAX_VARIABLES = ("JAX_COORDINATOR_ADDRESS", "JAX_COORDINATOR_PORT", "JAX_COORDINATOR_BIND_ADDRESS",
                 "JAX_LOCAL_DEVICE_IDS")
#: Per launcher JAX detects: the variables that must all be set, and the one with the
#: process count.
CLUSTER_VARIABLES = {
    "slurm": (("SLURM_JOB_ID", "SLURM_STEP_NODELIST", "SLURM_NTASKS", "SLURM_PROCID", "SLURM_LOCALID"),
              "SLURM_NTASKS"),
    "open-mpi": (("OMPI_MCA_orte_hnp_uri", "OMPI_COMM_WORLD_SIZE", "OMPI_COMM_WORLD_RANK"), "OMPI_COMM_WORLD_SIZE"),
}


#: The command line's wait, s, of an ending process for the others (JAX's default: 300).
SHUTDOWN_TIMEOUT_S = 30


class DistributedSetupError(ValueError):
    """The settings of a multi-process run do not fit together (a process index not below
    the process count, a count with no coordinator to meet at)."""


def coordinator_argument(text: str) -> str:
    """``--coordinator``: ``HOST:PORT`` of process 0 (an IPv6 host in brackets,
    ``[::1]:PORT``), the port in 1 ... 65535."""
    host, sep, port = str(text).strip().rpartition(":")
    if not sep or not host or host in ("[]",) or not port.isdigit() or not 0 < int(port) < 65536:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT of process 0 (a port in 1 ... 65535), got {text!r}")
    if ":" in host and not (host.startswith("[") and host.endswith("]")):
        raise argparse.ArgumentTypeError(f"expected an IPv6 host in brackets, [HOST]:PORT, got {text!r}")
    return f"{host}:{int(port)}"


def _integer(text: str, least: int, what: str) -> int:
    try:
        value = int(str(text).strip())
    except ValueError:
        value = None
    if value is None or value < least:
        raise argparse.ArgumentTypeError(f"expected {what} (an integer >= {least}), got {text!r}")
    return value


def process_id_argument(text: str) -> int:
    """``--process-id``: this process's index, 0 ... N - 1."""
    return _integer(text, 0, "this process's index, 0 for the coordinator")


def process_count_argument(text: str) -> int:
    """``--processes``: how many processes run the command together."""
    return _integer(text, 1, "the number of processes")


def announced_processes(environ=None) -> int | None:
    """The process count a cluster launcher JAX detects announces (:data:`CLUSTER_VARIABLES`),
    or None where none does."""
    environ = os.environ if environ is None else environ
    for names, count in CLUSTER_VARIABLES.values():
        if all(name in environ for name in names):
            try:
                return int(environ[count])
            except ValueError:
                return None
    return None


def requested(coordinator: str | None = None, processes: int | None = None, process_id: int | None = None,
              environ=None) -> bool:
    """Whether these settings (or, where they are None, the environment) ask for more than
    one process (see the module docstring)."""
    environ = os.environ if environ is None else environ
    if processes is not None:
        return processes > 1
    if coordinator is not None or process_id is not None or environ.get("JAX_COORDINATOR_ADDRESS"):
        return True
    return (announced_processes(environ) or 1) > 1


def initialise(coordinator: str | None = None, processes: int | None = None, process_id: int | None = None,
               *, timeout_s: int = 300, shutdown_timeout_s: int = 300) -> tuple[int, int]:
    """Start JAX's multi-process runtime (:func:`jax.distributed.initialize`) with these
    settings, JAX filling in the ones left None from the environment (module docstring);
    every process of the run calls it, before any other JAX use. Returns (this process's
    index, the process count).

    ``timeout_s``: how long a process waits for the others to connect;
    ``shutdown_timeout_s``: how long a process ending waits for the others to end too,
    after which JAX aborts every process still running (so a process that stops early
    ends the others then).

    Raises:
        DistributedSetupError: settings that do not fit together (checked before JAX is
            touched), or JAX's backend had started already.
    """
    if processes is not None and process_id is not None and process_id >= processes:
        raise DistributedSetupError(f"--process-id: expected an index below --processes {processes}, got {process_id}")
    import jax

    from jax._src import xla_bridge

    if xla_bridge.backends_are_initialized():
        raise DistributedSetupError("--processes: JAX's multi-process runtime must start before any other JAX use "
                                    "in the process (JAX's backend has started)")
    if "JAX_CPU_COLLECTIVES_IMPLEMENTATION" not in os.environ:
        # The CPU backend's cross-process collectives; without them every collective of a
        # CPU run across processes fails.
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
    try:
        jax.distributed.initialize(coordinator, processes, process_id, initialization_timeout=int(timeout_s),
                                   shutdown_timeout_seconds=int(shutdown_timeout_s))
    except ValueError as err:  # what JAX could not find (no coordinator, no count, no index)
        raise DistributedSetupError(
            f"{err} (give --coordinator HOST:PORT, --processes N and --process-id I, or run under a launcher JAX "
            f"detects: Slurm, Open MPI)") from None
    return jax.process_index(), jax.process_count()


def start_for_command(args, console: bool = True) -> bool:
    """The command line's start of a multi-process run, before any other JAX use: with
    ``args.coordinator``, ``args.processes``, ``args.process_id`` (or, for a ``console``
    run, the environment) asking for several processes, :func:`initialise`; then on every
    process but 0, which writes nothing, ``args.out`` becomes None (no output folder is
    checked or locked there: on one machine or a shared file system the processes share
    the folder name, which only process 0 uses). Bad settings end the command with one
    line on stderr and exit status 2.

    Returns:
        True on a process of a multi-process run other than process 0 (it writes and
        reports nothing), False otherwise."""
    coordinator = getattr(args, "coordinator", None)
    processes = getattr(args, "processes", None)
    process_id = getattr(args, "process_id", None)
    if not requested(coordinator, processes, process_id, None if console else {}):
        return False
    try:
        # The command's processes meet once process 0 has written its files
        # (edla_jax.dispersion.distributed.wait_for_all), so they end within moments of
        # each other; a shorter wait at the end only shortens how long the others run on
        # after one process has stopped early.
        index, _count = initialise(coordinator, processes, process_id, shutdown_timeout_s=SHUTDOWN_TIMEOUT_S)
    except DistributedSetupError as err:
        print(f"edla-jax: error: {err}", file=sys.stderr)
        raise SystemExit(2) from None
    if index != 0:
        args.out = None
    return index != 0
