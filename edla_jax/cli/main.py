"""The ``edla-jax`` command line: the parser, and the set-up a command needs before JAX starts.

Exit status: 0 on success, 2 on bad input (one line on stderr naming the file, the key
and what was expected; no result files are left behind; also for an --out that another
running command holds, see edla_jax.io.output_lock), 1 on an unexpected failure, 130 on an
interrupt, 143 on SIGTERM.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from .. import distributed  # the standard library only, until a multi-process run starts
from .cache_location import cache_folder

__all__ = ["build_parser", "main"]


def _one_cpu_device_per_core() -> None:
    """``edla-jax dispersion`` shards its batches over ``jax.devices()``. On a CPU, XLA makes
    one device and runs a device's program on one core, so without this a dispersion uses
    one core of many. The count must be set before JAX's backend starts; a count the user
    chose (``XLA_FLAGS``) is left alone; other devices (GPUs) are unaffected."""
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" in flags:
        return
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cores = os.cpu_count() or 1
    os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={cores}".strip()


#: The commands whose programs compile faster by XLA's elemental emitters and run no
#: slower: single flights, the optimiser's SQP step of one problem (a robust one's too),
#: the staging solver. The dispersion and the tuning keep XLA's default: their batched
#: RK4 lanes run slower on the elemental path. So do the batched optimisation's programs,
#: by their own compiler options (``executable_cache.fusion_emitters``).
ELEMENTAL_COMMANDS = ("simulate", "figures", "optimise", "staging", "ascent")
#: The commands that shard their batches over one CPU device per core.
DEVICE_PER_CORE_COMMANDS = ("dispersion", "tune")
#: The set-ups of a command's process (:func:`flavour_of`).
FLAVOURS = ("default", "devices", "elemental")


def flavour_of(command: str) -> str:
    """How ``command``'s process is set up before JAX starts: ``"devices"`` (one CPU
    device per core), ``"elemental"`` (XLA's elemental emitters) or ``"default"``. A
    resident server (``edla-jax serve``) serves the commands of one flavour."""
    if command in DEVICE_PER_CORE_COMMANDS:
        return "devices"
    return "elemental" if command in ELEMENTAL_COMMANDS else "default"


#: XLA's CPU compiler by its elemental LLVM emitters instead of its MLIR fusion emitters.
ELEMENTAL_EMITTERS_FLAG = "--xla_cpu_use_fusion_emitters=false"


def with_elemental_emitters(flags: str) -> str:
    """``flags`` (an ``XLA_FLAGS`` value) with :data:`ELEMENTAL_EMITTERS_FLAG`, unless it
    sets the emitters itself (the user's choice)."""
    if "xla_cpu_use_fusion_emitters" in flags:
        return flags
    return f"{flags} {ELEMENTAL_EMITTERS_FLAG}".strip()


def _elemental_emitters() -> None:
    """:data:`ELEMENTAL_EMITTERS_FLAG` in ``XLA_FLAGS``: a flight program compiles faster,
    and runs slower where it loops over vectors (a batch of flights), so only the commands
    of :data:`ELEMENTAL_COMMANDS` take it. The two paths compute the same numbers to
    rounding (the last bits of a vectorised elementary function can differ; an adaptive
    flight's are the same). Set before JAX's backend starts."""
    os.environ["XLA_FLAGS"] = with_elemental_emitters(os.environ.get("XLA_FLAGS", ""))


#: JAX's options of its persistent cache, read from these environment variables when JAX
#: is imported: the folder, and the smallest compile time and entry size kept. Cache
#: even the quickest compiles: a command runs dozens of small eager operations (config
#: building, post-processing), each compiled once per process, and reading one back is
#: cheaper than compiling it.
_CACHE_OPTIONS = {"JAX_COMPILATION_CACHE_DIR": None, "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": 0.0,
                  "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES": 0}


def _enable_compilation_cache() -> bool:
    """JAX's persistent compilation cache: a repeated run of a command skips XLA
    compilation, which dominates the wall time of short optimisations and small
    dispersions. ``EDLA_JAX_CACHE_DIR`` moves it; ``EDLA_JAX_CACHE_DIR=off`` turns it off.
    Returns whether the cache is on.

    JAX is not imported for this: its options are set in the environment, which JAX reads
    when it is imported (a command that stops at a config error never starts JAX); an
    option the user set there is left alone. A JAX imported already is configured
    directly."""
    where = cache_folder()
    if where is None:
        return False
    values = {name: where if value is None else value for name, value in _CACHE_OPTIONS.items()}
    jax = sys.modules.get("jax")
    if jax is None:
        for name, value in values.items():
            os.environ.setdefault(name, str(value))
        return True
    try:
        for name, value in values.items():
            jax.config.update(name.lower(), value)
    except Exception:  # an old JAX without these options: run without the cache
        return False
    return True


def _error_checks_without_callbacks() -> None:
    """Equinox's runtime checks (diffrax's check of the save grid, in every adaptive flight)
    raise through a host callback by default, and JAX's persistent cache never keeps a
    program with a host callback: every run of ``simulate`` compiled it afresh. With
    ``EQX_ON_ERROR=nan`` a failed check fills its result with NaN instead (a flight that
    then ends non-finite, reported by its status), the programs have no callback and are
    cached. The commands never ask for a raising check (``throw=True``); a value the user
    set is left alone. Equinox reads it when it is first imported, before any command."""
    os.environ.setdefault("EQX_ON_ERROR", "nan")


class _CompileNotice:
    """Says on stderr what is being compiled when an XLA compilation takes more than
    ``after_s`` (JAX's monitoring events mark each compilation's start and end), and how
    long it took; quicker ones (a persistent-cache hit, the small eager operations) pass
    silently."""

    EVENT = "/jax/core/compile/backend_compile_duration"

    def __init__(self, cached: bool, after_s: float = 1.0, stream=None):
        self.cached = cached
        self.after_s = after_s
        self.stream = stream  # None: the stderr of the moment (a server's is its client's)
        self.timers: dict[str, object] = {}
        self.announced: set[str] = set()
        import threading

        self.lock = threading.Lock()  # the timer threads against the compiling one

    @staticmethod
    def _readable(fun_name) -> str:
        name = str(fun_name)
        for prefix in ("jit(", "pjit(", "jit_"):
            if name.startswith(prefix):
                name = name[len(prefix):]
        name = name.rstrip(")") or str(fun_name)
        # A kept executable's program is named by its cache key (name_0123456789ab).
        stem, _, key = name.rpartition("_")
        if stem and len(key) == 12 and all(c in "0123456789abcdef" for c in key):
            name = stem
        return name

    def started(self, event: str, value, **kwargs) -> None:
        if event != self.EVENT:
            return
        import threading

        name = str(kwargs.get("fun_name", "a program"))
        timer = threading.Timer(self.after_s, self._announce, args=(name,))
        timer.daemon = True
        self.timers[name] = timer
        timer.start()

    def _announce(self, name: str) -> None:
        why = " (the first run of this config's shape; later runs read it from the compilation cache)"
        with self.lock:  # said before the compile's end can be
            if self.timers.get(name) is None:  # finished meanwhile
                return
            self.announced.add(name)
            self._say(f"edla-jax: compiling {self._readable(name)}{why if self.cached else ''}...")

    def _say(self, line: str) -> None:
        tqdm = sys.modules.get("tqdm")
        stream = sys.stderr if self.stream is None else self.stream
        if tqdm is not None and stream is sys.stderr:
            tqdm.tqdm.write(line, file=stream)  # above a progress bar, which is redrawn
        else:
            print(line, file=stream, flush=True)

    def finished(self, event: str, duration_s: float, **kwargs) -> None:
        if event != self.EVENT:
            return
        name = str(kwargs.get("fun_name", "a program"))
        with self.lock:
            timer = self.timers.pop(name, None)
            if timer is not None:
                timer.cancel()
            announced = name in self.announced
            self.announced.discard(name)
        if announced:
            self._say(f"edla-jax: compiled {self._readable(name)} in {duration_s:.1f} s")

    def install(self) -> None:
        """Listen to JAX's compile events: at once if JAX is imported, else as soon as it
        is (a command that stops before JAX starts installs nothing)."""
        from .. import on_jax_import

        on_jax_import(self._listen)

    def _listen(self, jax) -> None:
        try:
            import jax.monitoring

            jax.monitoring.register_scalar_listener(self.started)
            jax.monitoring.register_event_duration_secs_listener(self.finished)
        except Exception:  # a JAX without these monitoring events: no notices
            pass


def _handler(function: str):
    """A handler that imports the command modules only when a command runs, so that
    ``--help`` does not pay for them (or for JAX's start-up)."""

    def handler(args) -> int:
        return getattr(importlib.import_module("edla_jax.cli.commands"), function)(args)

    return handler


def _format_list(text: str) -> tuple[str, ...]:
    names = tuple(name.strip().lower() for name in text.split(",") if name.strip())
    known = ("csv", "parquet", "netcdf")
    bad = [name for name in names if name not in known]
    if bad:
        raise argparse.ArgumentTypeError(f"unknown format {bad[0]!r} (expected a comma-separated list of "
                                         f"{', '.join(known)})")
    return names


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="edla-jax", description="Entry, descent, landing and ascent trajectories in JAX."
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", required=True)

    def command(name: str, help: str, handler, default_out: str, config: bool = True):
        p = sub.add_parser(name, help=help, description=help)
        if config:
            p.add_argument("config", help="TOML config file")
        p.add_argument("--out", default=default_out, help=f"output folder (default: {default_out})")
        p.set_defaults(func=handler)
        return p

    def tables(p, stem: str):
        p.add_argument("--format", dest="formats", type=_format_list, action="extend", default=None,
                       metavar="FORMAT[,FORMAT]",
                       help=f"also write {stem}.parquet (parquet) and/or {stem}.nc (netcdf: needs the netcdf extra, "
                            f"h5netcdf); {stem}.csv is always written")

    sim = command("simulate", "simulate one trajectory with the config's controls", _handler("command_simulate"),
                  "out/simulate")
    sim.add_argument("--no-plots", action="store_true", help="write no PNG figures")
    tables(sim, "trajectory")

    opt = command("optimise", "optimise the control schedules (and free parameters) of the config",
                  _handler("command_optimise"), "out/optimise")
    opt.add_argument("--resume", action="store_true", help="continue from the checkpoint in --out")
    opt.add_argument("--iterations", type=int, default=None, help="override optimiser.iterations")
    opt.add_argument("--no-plots", action="store_true", help="write no PNG figures")
    tables(opt, "trajectory")

    dis = command("dispersion", "Monte Carlo dispersion over the config's [dispersion] table",
                  _handler("command_dispersion"), "out/dispersion")
    dis.add_argument("--resume", action="store_true", help="continue from the checkpoints in --out")
    dis.add_argument("--samples", type=int, default=None, help="override dispersion.samples")
    dis.add_argument("--batch-size", type=int, default=None, help="override dispersion.batch_size")
    dis.add_argument("--no-plots", action="store_true", help="write no PNG figures")
    tables(dis, "samples")
    several = dis.add_argument_group(
        "several processes", "run as one of N processes sharing the batches over all their devices (process 0 "
        "writes the results; without these flags, JAX_COORDINATOR_ADDRESS or a Slurm / Open MPI launch of "
        "several tasks starts them too; see docs/dispersion.md)")
    several.add_argument("--coordinator", type=distributed.coordinator_argument, default=None, metavar="HOST:PORT",
                         help="address of process 0, where the processes meet")
    several.add_argument("--processes", type=distributed.process_count_argument, default=None, metavar="N",
                         help="how many processes run the dispersion (1: a plain run)")
    several.add_argument("--process-id", type=distributed.process_id_argument, default=None, metavar="I",
                         help="this process's index, 0 ... N-1 (0 writes the results)")

    tun = command("tune", "robust tuning of the [guidance] law's parameters over the config's [tuning] and "
                  "[dispersion] tables", _handler("command_tune"), "out/tune")
    tun.add_argument("--iterations", type=int, default=None, help="override tuning.iterations")
    tun.add_argument("--train-samples", type=int, default=None, help="override tuning.train_samples")
    tun.add_argument("--validate-samples", type=int, default=None, help="override tuning.validate_samples (0: none)")
    tun.add_argument("--no-plots", action="store_true", help="write no PNG figures")

    stg = command("staging", "optimal stage mass ratios for a required delta-v (section 3.5)",
                  _handler("command_staging"), "out/staging")
    stg.add_argument("--no-plots", action="store_true", help="write no PNG figures")

    asc = command("ascent", "a staged ascent and its delta-v budget (sections 3.3-3.4)",
                  _handler("command_ascent"), "out/ascent")
    asc.add_argument("--no-plots", action="store_true", help="write no PNG figures")
    tables(asc, "trajectory")

    command("figures", "regenerate the lecture notes' figures from the theory and the full equations of motion",
            _handler("command_figures"), "out/figures", config=False)

    chk = sub.add_parser("check", help="validate a config for the commands that read it, running nothing",
                         description="validate a config for the commands that read it, running nothing")
    chk.add_argument("config", help="TOML config file")
    chk.set_defaults(func=_handler("command_check"), out=None)

    srv_help = ("keep resident processes that answer the commands of later shells without starting Python, JAX "
                "and their programs again (see docs/performance.md); EDLA_JAX_SERVER=off bypasses them")
    srv = sub.add_parser("serve", help=srv_help, description=srv_help)
    srv.add_argument("--commands", type=_command_list, default=None, metavar="COMMAND[,COMMAND]",
                     help="serve these commands only (default: every command that runs JAX)")
    srv.add_argument("--idle-timeout", type=_positive_seconds, default=1800.0, metavar="S",
                     help="exit after S seconds without a command (default: 1800)")
    control = srv.add_mutually_exclusive_group()
    control.add_argument("--status", action="store_true",
                         help="say which servers run for this environment, and exit")
    control.add_argument("--stop", action="store_true",
                         help="stop the servers of this environment (a command one is running is cut short)")
    srv.add_argument("--flavour", choices=FLAVOURS, default=None, help=argparse.SUPPRESS)
    srv.set_defaults(func=_command_serve, out=None)
    return parser


#: The commands a server answers (the others run no JAX, or run as several processes).
SERVED_COMMANDS = ("simulate", "optimise", "dispersion", "tune", "staging", "ascent", "figures")


def _command_list(text: str) -> tuple[str, ...]:
    names = tuple(dict.fromkeys(name.strip() for name in text.split(",") if name.strip()))
    bad = [name for name in names if name not in SERVED_COMMANDS]
    if bad or not names:
        raise argparse.ArgumentTypeError(f"expected a comma-separated list of {', '.join(SERVED_COMMANDS)}, "
                                         f"got {text!r}")
    return names


def _positive_seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a number of seconds > 0, got {text!r}")
    return value


def _draws_figures(args) -> bool:
    """Whether this console run starts figure workers (:mod:`edla_jax.plots.workers`):
    only where ``EDLA_JAX_FIGURE_WORKERS`` asks for them. Spawned for one command, the
    workers' own start (Python, matplotlib) takes about the CPU time that they save the
    figures on a machine of two cores; a resident server (``edla-jax serve``) starts
    them once, and every command it answers draws on them. A console run without them
    hands its figures to a forked helper instead, where its command can
    (:mod:`edla_jax.plots.helper`)."""
    if getattr(args, "no_plots", False) or args.command not in SERVED_COMMANDS:
        return False
    from ..plots.workers import ENV_WORKERS

    return os.environ.get(ENV_WORKERS, "").strip() != ""


def _set_up_flavour(flavour: str) -> None:
    """A server process's set-up before JAX starts, as a console run of its commands has."""
    if flavour == "devices":
        _one_cpu_device_per_core()
    elif flavour == "elemental":
        _elemental_emitters()


def _serve_flavours(args) -> list[str]:
    if args.flavour is not None:
        return [args.flavour]
    return list(dict.fromkeys(flavour_of(c) for c in (args.commands or SERVED_COMMANDS)))


def _command_serve(args) -> int:
    from .server import serve

    return serve(_serve_flavours(args), args.idle_timeout, _set_up_flavour, _run)


def _control_servers(args) -> int:
    """``serve --status`` / ``--stop``, answered without starting JAX."""
    from .server_control import report_servers, stop_servers

    return (stop_servers if args.stop else report_servers)(_serve_flavours(args))


def _version() -> str:
    """The installed package's version (without importing the package, so that
    ``--version`` answers without starting JAX)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("edla_jax")
    except PackageNotFoundError:
        return "unknown (not installed)"


def main(argv: list[str] | None = None) -> int:
    """Run one command; ``argv`` defaults to the process's arguments (a console run, where
    the process is the command's own: only then are process-wide settings made, and a run
    that started JAX ends by :func:`_end_console_run`)."""
    args = build_parser().parse_args(argv)
    if args.command == "serve" and (args.status or args.stop):
        return _control_servers(args)
    if argv is None:
        from .server_client import forward

        # A running server of this environment answers, if there is one.
        served = forward(args, sys.argv[1:], flavour_of, SERVED_COMMANDS)
        if served is not None:
            return served
    code = _run(argv, args)
    if argv is None and "jax" in sys.modules:
        _end_console_run(code)
    return code


def _end_console_run(code: int) -> None:
    """End the process with ``code`` once every file is written, without the interpreter's
    teardown. Tearing down the modules of JAX, XLA's client, Equinox, diffrax and
    matplotlib takes about half a second after every command, longer than many a warm
    command's work; the operating system reclaims the same memory at once. The exit
    handlers (JAX's distributed shutdown, logging's flush, the progress bar's) still run,
    and the standard streams are flushed; the command's files are closed by then (each is
    written whole and renamed into place)."""
    import atexit

    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe or stream: nothing more can reach it
            pass
    os._exit(0 if code is None else int(code))


def _run(argv: list[str] | None, args=None) -> int:
    """Run the command ``argv`` (None: the process's, a console run), parsed already as
    ``args`` where given."""
    if args is None:
        args = build_parser().parse_args(argv)
    if argv is None:
        from .interrupts import install_console

        install_console()  # Ctrl-C waits for an XLA compilation under way to end
        _error_checks_without_callbacks()
        _set_up_flavour(flavour_of(args.command))
    # Several processes: their runtime starts before any other JAX use. The processes other
    # than 0 compile what process 0 compiles: process 0 alone says so.
    secondary = args.command == "dispersion" and distributed.start_for_command(args, console=argv is None)
    if argv is None and not secondary and _draws_figures(args):
        from ..plots import workers

        # Spawned now, the figure workers import matplotlib while this process imports
        # JAX and runs the job; stopped by the exit handlers before the process ends.
        try:
            workers.start()
        except ValueError as err:
            print(f"edla-jax: error: {err}", file=sys.stderr)
            return 2
    elif argv is None and not secondary and not getattr(args, "no_plots", True):
        from ..plots import helper

        # A command that can hand its figures to a process of their own forks it once
        # its config is read (edla_jax.plots.helper).
        helper.allow()
    cached = _enable_compilation_cache()
    if argv is None and args.command != "check" and not secondary:
        try:
            _CompileNotice(cached).install()
        except Exception:  # a JAX without these monitoring events: no notices
            pass
    from ..config import ConfigError
    from ..io import FormatError, OutputFolderError, check_output_folder, output_lock, require_formats

    from .interrupts import INTERRUPTED, taken, unanswered

    try:
        if args.out is not None:
            check_output_folder(args.out)  # before any work: a run must not fail at its last step
        require_formats(getattr(args, "formats", None) or ())  # a missing extra, likewise
        with output_lock(args.out):  # one running process per --out
            return args.func(args)
    except (KeyboardInterrupt, Exception) as err:
        # An interrupt raised inside compiled code (pydantic's, JAX's) can come out as that
        # code's own error: after a Ctrl-C, whatever ends the command is the interrupt.
        if isinstance(err, KeyboardInterrupt) or unanswered():
            taken()
            print(INTERRUPTED, file=sys.stderr)
            return 130
        if isinstance(err, ConfigError):
            for line in err.lines():  # every problem the validation found, one line each
                print(f"edla-jax: error: {line}", file=sys.stderr)
            return 2
        if isinstance(err, OutputFolderError):
            print(f"edla-jax: error: --out {args.out!r}: {err}", file=sys.stderr)
            return 2
        if isinstance(err, FormatError):
            print(f"edla-jax: error: --format: {err}", file=sys.stderr)
            return 2
        raise


if __name__ == "__main__":
    sys.exit(main())
