"""Fuzzing the command line with mutated configs (``config_mutants``): every mutant of every
shipped config ends in exit status 2 with one line per problem naming the file and a key,
or is accepted; an accepted mutant runs to finite results or reports a non-success status.

Two profiles. The CI profile (unmarked, in the default run) validates 500 mutants in
process through ``edla-jax check``, the entry the commands' own validation shares, with
hypothesis derandomised so that CI is deterministic. The large profile (``pytest -m
fuzz``) validates thousands of fresh mutants, each under a time limit, and flies accepted
mutants through the real commands in a child process with small budgets and a time limit,
checking their files for silent non-finite values. Its counts (by outcome and by mutation
class) and every problem's file are written as JSON to the file ``EDLA_FUZZ_REPORT``
names, after every case, so that a stopped run keeps them.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from config_mutants import Mutant, judge, mutants, schema_names, to_toml, write_mutant
from helpers import CONFIGS, ROOT
from hypothesis import HealthCheck, Phase, event, given, settings
from hypothesis import strategies as st

from edla_jax.cli import main

NAMES = schema_names()
_QUIET = [HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.function_scoped_fixture,
          HealthCheck.filter_too_much]
#: Examples of the large profile (each kind); the environment can raise them.
LARGE_CHECKS = int(os.environ.get("EDLA_FUZZ_CHECKS", "3000"))
LARGE_RUNS = int(os.environ.get("EDLA_FUZZ_RUNS", "30"))
#: The shipped configs the large profile starts from (all by default), as a comma-separated
#: list of file names: a nightly run can dwell on one command's configs.
LARGE_SEEDS = [CONFIGS / n.strip() for n in os.environ.get("EDLA_FUZZ_SEEDS", "").split(",") if n.strip()] or None
#: Which mutants are flown: "mild" ones (a number rescaled, a key deleted: most are
#: accepted) or "all" kinds (most are refused, in a twentieth of a second each).
RUN_MILD = os.environ.get("EDLA_FUZZ_RUN_MUTANTS", "mild") == "mild"
#: Seconds one validation may take before it counts as a hang (a check takes about 0.05 s).
CHECK_LIMIT_S = 20
#: CPU seconds one small run may take, its start and compilation included: a loop that
#: does not end spends CPU, and CPU time does not grow when the machine is shared.
RUN_CPU_LIMIT_S = 300
#: Wall-clock seconds, for a run that waits forever without spending CPU.
RUN_WALL_LIMIT_S = 1200


def check(path: Path) -> tuple[int, str, str]:
    """``edla-jax check PATH`` in process: its exit status, stdout and stderr."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(["check", str(path)])
    return rc, out.getvalue(), err.getvalue()


def test_the_writer_gives_back_every_shipped_config():
    import tomllib

    for path in sorted(CONFIGS.glob("*.toml")):
        tables = tomllib.loads(path.read_text())
        assert tomllib.loads(to_toml(tables)) == tables, path.name


def test_the_judge_refuses_what_is_not_a_clean_answer(tmp_path):
    mutant = Mutant("apollo10.toml", b"", ("deleted_key",), {"vehicle": {"mass_kg": 1.0}, "dispersion": {
        "vary": {"initial.flight_path_deg": {"std": 1.0}}}})
    path = tmp_path / "c.toml"
    good = f"edla-jax: error: {path}: key 'vehicle.mass_kg': expected a number > 0, got -1\n"
    assert judge(2, "", good, path, mutant, NAMES) == "rejected"
    assert judge(2, "", f"edla-jax: error: {path}: key 'initial': missing required key\n", path, mutant,
                 NAMES) == "rejected"
    assert judge(2, "", f"edla-jax: error: {path}: key 'dispersion.vary.initial.flight_path_deg.distribution': "
                 "missing required key\n", path, mutant, NAMES) == "rejected"
    for rc, err in ((1, "Traceback (most recent call last):\n  ...\nValueError: x\n"),
                    (1, good), (2, "edla-jax: error: something\nwent wrong\n"),
                    (2, f"edla-jax: error: {path}: key 'vehicle.mas_kgg': unknown key\n"),
                    (2, f"edla-jax: error: {path}: key 'vehicle.x': unknown key (expected one of: )\n"),
                    (2, f"edla-jax: error: other.toml: key 'vehicle.mass_kg': expected a number\n")):
        with pytest.raises(AssertionError):
            judge(rc, "", err, path, mutant, NAMES)


@settings(max_examples=500, derandomize=True, deadline=None, database=None, suppress_health_check=_QUIET)
@given(mutant=mutants())
def test_every_mutant_is_refused_in_one_line_per_key_or_accepted(mutant: Mutant, tmp_path):
    path = write_mutant(mutant, tmp_path)
    outcome = judge(*check(path), path, mutant, NAMES)
    event(outcome)  # pytest --hypothesis-show-statistics: the share of each
    for cls in set(mutant.classes):
        event(f"{cls}: {outcome}")


# --------------------------------------------------------------------------------------
# The large profile.


class _Hang(Exception):
    pass


@contextlib.contextmanager
def _time_limit(seconds: float):
    def alarm(signum, frame):
        raise _Hang(f"no answer in {seconds} s")

    previous = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


class _Report:
    """The large profile's counts, written after every case (a killed run keeps them)."""

    def __init__(self):
        self.counts: Counter = Counter()
        self.by_class: Counter = Counter()
        self.problems: list[dict] = []
        self.started = time.monotonic()

    def add(self, kind: str, mutant: Mutant | None = None, detail: str | None = None):
        self.counts[kind] += 1
        if mutant is not None:
            for cls in set(mutant.classes):
                self.by_class[f"{cls}:{kind}"] += 1
        if detail is not None:
            self.problems.append({"kind": kind, "seed": mutant.seed if mutant else None,
                                  "classes": list(mutant.classes) if mutant else None, "detail": detail[-4000:],
                                  "file": mutant.data.decode("utf-8", "backslashreplace") if mutant else None})
        self.write()

    def write(self):
        where = os.environ.get("EDLA_FUZZ_REPORT")
        if where is None:
            return
        Path(where).write_text(json.dumps({"counts": dict(self.counts), "by_class": dict(sorted(self.by_class.items())),
                                           "wall_time_s": time.monotonic() - self.started,
                                           "problems": self.problems}, indent=2))


REPORT = _Report()


@pytest.mark.fuzz
@settings(max_examples=LARGE_CHECKS, deadline=None, database=None, suppress_health_check=_QUIET)
@given(mutant=mutants(LARGE_SEEDS))
def test_large_profile_every_mutant_is_refused_or_accepted(mutant: Mutant, tmp_path):
    path = write_mutant(mutant, tmp_path)
    try:
        with _time_limit(CHECK_LIMIT_S):
            answer = check(path)
    except _Hang as hang:
        REPORT.add("hang", mutant, str(hang))
        raise
    except Exception as crash:
        REPORT.add("crash", mutant, f"{type(crash).__name__}: {crash}")
        raise
    try:
        outcome = judge(*answer, path, mutant, NAMES)
    except AssertionError as bad:
        REPORT.add("bad_message", mutant, str(bad))
        raise
    REPORT.add(f"check_{outcome}", mutant)


_FAILED_STATUSES = {"non_finite", "solver_failure", "invalid_input", "crashed"}


def _command_budget(tables: dict, command: str) -> tuple[dict, list[str]]:
    """The tables and the command-line options of a small run of ``command``."""
    tables = json.loads(json.dumps(tables))  # a copy (a config is plain JSON data)
    term = tables.get("termination")
    if isinstance(term, dict) and isinstance(term.get("max_time_s"), (int, float)):
        term["max_time_s"] = min(term["max_time_s"], 4000.0)
    for table, keys in (("robust", {"samples": 4, "validation_samples": 8, "iterations": 2}),
                        ("target", {"outer_iterations": 1, "inner_iterations": 2}),
                        ("batch", {"chunk": 2})):
        t = tables.get(table)
        if isinstance(t, dict):
            for k, most in keys.items():
                if isinstance(t.get(k), int):
                    t[k] = min(t[k], most)
    options = {"dispersion": ["--samples", "8", "--batch-size", "8"], "optimise": ["--iterations", "2"]}
    return tables, options.get(command, [])


def _non_finite(folder: Path, command: str) -> list[str]:
    """What is non-finite in a successful run's files where its status says it succeeded."""
    found = []
    summary = json.loads((folder / "summary.json").read_text())
    status = summary.get("status")
    trajectory = folder / "trajectory.npz"
    if command in ("simulate", "ascent", "optimise") and status not in _FAILED_STATUSES and trajectory.exists():
        with np.load(trajectory) as arrays:
            found += [f"trajectory.npz {k}" for k in arrays.files
                      if arrays[k].dtype.kind == "f" and not np.all(np.isfinite(arrays[k]))]
        for key in ("peak_heat_rate_W_m2", "heat_load_J_m2", "peak_load_factor_g", "peak_dynamic_pressure_Pa",
                    "t_final_s"):
            if key in summary and summary[key] is None:
                found.append(f"summary.json {key} is null")
    if command == "dispersion":
        with np.load(folder / "samples.npz") as samples:
            ok = np.asarray(samples["success"], dtype=bool)
            for k in samples.files:
                v = samples[k]
                if v.dtype.kind == "f" and v.shape[:1] == ok.shape and k.startswith(("final_", "peak_", "heat_load")):
                    if not np.all(np.isfinite(v[ok])):
                        found.append(f"samples.npz {k} of a successful sample")
    if command == "staging" and summary.get("feasible"):
        if any(x is None for x in summary.get("mass_ratios", [None])):
            found.append("summary.json mass_ratios")
    if command == "ascent":
        budget = summary.get("delta_v_budget", {})
        if status not in _FAILED_STATUSES and any(v is None for v in budget.values()):
            found.append("summary.json delta_v_budget")
    return found


@pytest.mark.fuzz
# No shrinking: each example is a child process of tens of seconds, and the report keeps
# the failing mutant's file.
@settings(max_examples=LARGE_RUNS, deadline=None, database=None, suppress_health_check=_QUIET,
          phases=[Phase.explicit, Phase.generate])
@given(mutant=mutants(LARGE_SEEDS, mild=RUN_MILD), pick=st.integers(0, 3))
def test_large_profile_accepted_mutants_run_to_finite_results(mutant: Mutant, pick: int, tmp_path):
    path = write_mutant(mutant, tmp_path)
    rc, out, _ = check(path)
    if rc != 0:
        REPORT.add("run_refused", mutant)
        return
    commands = [c.split(" (")[0] for c in out.strip().split("valid for ", 1)[1].split(", ") if c != "no command"]
    if not commands:
        REPORT.add("run_nothing", mutant)
        return
    command = commands[pick % len(commands)]
    tables, options = _command_budget(mutant.tables, command)
    path.write_text(to_toml(tables))
    folder = Path(tempfile.mkdtemp(dir=tmp_path)) / "out"  # each run its own (tmp_path serves every example)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "EDLA_JAX_CACHE_DIR": "off"}
    # The child limits its own CPU time before it starts the command (a preexec_fn would
    # fork this process, whose JAX threads make a fork unsafe).
    start = (f"import resource, sys; resource.setrlimit(resource.RLIMIT_CPU, ({RUN_CPU_LIMIT_S}, "
             f"{RUN_CPU_LIMIT_S + 10})); from edla_jax.cli import main; sys.exit(main())")
    argv = [sys.executable, "-c", start, command, str(path), "--out", str(folder), "--no-plots", *options]
    try:
        run = subprocess.run(argv, capture_output=True, text=True, timeout=RUN_WALL_LIMIT_S, env=env, cwd=tmp_path)
    except subprocess.TimeoutExpired:
        REPORT.add("run_hang", mutant, f"{command}: no end in {RUN_WALL_LIMIT_S} s")
        raise
    if run.returncode in (-signal.SIGXCPU, -signal.SIGKILL):
        REPORT.add("run_hang", mutant, f"{command}: more than {RUN_CPU_LIMIT_S} CPU seconds")
        pytest.fail(f"{command} ran past {RUN_CPU_LIMIT_S} CPU seconds")
    if "Traceback" in run.stderr or run.returncode not in (0, 1, 2):
        REPORT.add("run_crash", mutant, f"{command} exit {run.returncode}: {run.stderr}")
        pytest.fail(f"{command} crashed: {run.stderr[-3000:]}")
    if run.returncode == 2:
        # Refused by a check the run makes and `check` does not: still a clean refusal.
        REPORT.add("run_refused_late", mutant, f"{command}: {run.stderr}")
        return
    if run.returncode == 1:
        REPORT.add("run_non_success", mutant)
        return
    bad = _non_finite(folder, command)
    shutil.rmtree(folder.parent, ignore_errors=True)
    if bad:
        REPORT.add("run_silent_non_finite", mutant, f"{command}: {bad}")
        pytest.fail(f"{command} succeeded with non-finite results: {bad}")
    REPORT.add(f"run_ok_{command}", mutant)
