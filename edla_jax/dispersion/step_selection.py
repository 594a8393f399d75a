"""The fixed-step integrator's step for a dispersion, chosen to meet a stated accuracy.

:func:`choose_rk4_step` flies a few of the run's own samples (samples ``0 .. k-1`` of the
model's seed) with the adaptive solver (:func:`edla_jax.simulation.simulate`, the
reference, one sample at a time through the program that also flies the footprint's
nominal: :mod:`edla_jax.dispersion.reference`) and with the fixed-step RK4 integrator
(:func:`edla_jax.simulation.simulate_fixed_step`) at a candidate step, from a coarse step
halving down to a floor, and keeps the first (largest) step at which every checked
sample ends with the reference's status, lands within ``landing_tolerance_m`` of the
reference's landing point and has every peak (heat rate, load factor, dynamic pressure)
within ``peak_tolerance`` (relative) of the reference's. When no step down to the floor
meets it, the choice is the adaptive integrator. Given the run's
:class:`~edla_jax.dispersion.SharedFixedStepBatches`, the fixed-step flights are the run's
own first batch through the run's own program (compiled while the reference flies),
which the run then takes over.

The choice is a function of the problem, the model (its seed included) and the
arguments only, so a resumed run chooses the same step. With JAX's persistent cache on
(the CLI), the choice is kept on disk beside the compiled programs
(``<jax_compilation_cache_dir>/edla_step_choices``) under a key of all of these, the
package's source, the JAX version and the host CPU, so a repeated command on the same
config does not fly the check again; an unreadable entry is ignored and recomputed.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import jax
import numpy as np

from ..dynamics import LAT, LON
from ..models import haversine
from ..simulation import EntryProblem
from ..simulation.executable_cache import host_cpu_hash, source_hash, cache_directory
from .model import DispersionModel, nominal_problem
from .reference import reference_outcomes
from .runner import SharedFixedStepBatches, outcomes_for_inputs

__all__ = ["PEAK_FIELDS", "StepChoice", "choose_rk4_step", "landing_distance_m"]

#: The peaks whose relative difference to the adaptive solver's is bounded.
PEAK_FIELDS = ("peak_heat_rate_W_m2", "peak_load_factor_g", "peak_dynamic_pressure_Pa")


@dataclass(frozen=True)
class StepChoice:
    """The outcome of :func:`choose_rk4_step`.

    Attributes:
        integrator: ``"rk4"``, or ``"diffrax"`` when no step down to the floor met the
            tolerances (the fallback).
        rk4_dt_s: the chosen step, s (None for the fallback).
        checked_samples: how many samples were flown with both integrators.
        worst_landing_difference_m: at the chosen step (or at the floor, for the
            fallback), the largest landing distance between the two integrators over
            the checked samples, m (inf where a status differed or an outcome was not
            finite in one of them).
        worst_peak_relative_difference: likewise, the largest relative peak difference.
        landing_tolerance_m, peak_tolerance: the tolerances asked for.
        steps_tried_s: every step flown, s, largest first.
    """

    integrator: str
    rk4_dt_s: float | None
    checked_samples: int
    worst_landing_difference_m: float
    worst_peak_relative_difference: float
    landing_tolerance_m: float
    peak_tolerance: float
    steps_tried_s: tuple[float, ...]

    def as_dict(self) -> dict:
        """JSON-ready (non-finite differences as None)."""
        out = asdict(self)
        out["steps_tried_s"] = list(self.steps_tried_s)
        for key in ("worst_landing_difference_m", "worst_peak_relative_difference"):
            if not math.isfinite(out[key]):
                out[key] = None
        return out


def landing_distance_m(lon_a_rad, lat_a_rad, lon_b_rad, lat_b_rad, radius_m: float) -> np.ndarray:
    """Great-circle distance between landing points on a sphere of ``radius_m``, m
    (:func:`edla_jax.models.haversine`: well conditioned for the small distances compared
    here). A non-finite point gives NaN, which :func:`edla_jax.models.great_circle_angle_rad`
    would turn into 0: the comparison must see it."""
    h = np.asarray(haversine(lat_a_rad, lon_a_rad, lat_b_rad, lon_b_rad))
    return 2.0 * radius_m * np.arcsin(np.sqrt(np.clip(h, 0.0, 1.0)))


def _differences(ref: dict, test: dict, radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Per sample: landing distance (m) and worst relative peak difference; inf where the
    statuses differ or a compared value is finite in one integrator only."""
    same_status = ref["status"] == test["status"]
    land = landing_distance_m(ref["final_state"][:, LON], ref["final_state"][:, LAT],
                              test["final_state"][:, LON], test["final_state"][:, LAT], radius_m)
    # A sample whose landing is not finite in either integrator (the same failure in
    # both) has no landing to compare; one finite in one integrator only is a mismatch.
    both_nan = ~np.isfinite(land) & ~np.isfinite(ref["final_state"][:, LAT]) & ~np.isfinite(test["final_state"][:, LAT])
    land = np.where(both_nan, 0.0, np.where(np.isfinite(land), land, np.inf))
    rel = np.zeros_like(land)
    for name in PEAK_FIELDS:
        a, b = ref[name], test[name]
        d = np.abs(b - a) / np.maximum(np.abs(a), np.finfo(float).tiny)
        d = np.where(~np.isfinite(a) & ~np.isfinite(b), 0.0, np.where(np.isfinite(d), d, np.inf))
        rel = np.maximum(rel, d)
    return np.where(same_status, land, np.inf), np.where(same_status, rel, np.inf)


def _fields(out) -> dict:
    return {name: np.asarray(getattr(out, name)) for name in ("status", "final_state", *PEAK_FIELDS)}


def _outcomes(model, problem, levels, inputs, integrator: str, dt_s: float) -> dict:
    return _fields(jax.device_get(outcomes_for_inputs(model, problem, levels, inputs, integrator, float(dt_s))))


def _cache_file(problem, model, arguments: dict) -> Path | None:
    where = cache_directory()
    if where is None:
        return None
    import jaxlib

    digest = hashlib.sha256()
    leaves, treedef = jax.tree_util.tree_flatten((problem, model))
    for part in (source_hash(), host_cpu_hash(), jax.__version__, jaxlib.__version__, str(treedef),
                 json.dumps(arguments, sort_keys=True)):
        digest.update(part.encode())
    for leaf in leaves:
        a = np.asarray(leaf)
        digest.update(f"{a.dtype}{a.shape}".encode())
        digest.update(np.ascontiguousarray(a).tobytes())
    return where.parent / "edla_step_choices" / f"{digest.hexdigest()}.json"


def _load(file: Path | None) -> StepChoice | None:
    if file is None:
        return None
    try:
        d = json.loads(file.read_text())
        return StepChoice(**{**d, "steps_tried_s": tuple(float(x) for x in d["steps_tried_s"])})
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _store(file: Path | None, choice: StepChoice) -> None:
    if file is None:
        return
    d = asdict(choice)
    d["steps_tried_s"] = list(choice.steps_tried_s)
    try:
        file.parent.mkdir(parents=True, exist_ok=True)
        tmp = file.with_suffix(f".{id(choice)}.tmp")
        tmp.write_text(json.dumps(d))  # inf is written as Infinity and read back as inf
        tmp.replace(file)
    except OSError:
        pass


def choose_rk4_step(
    problem: EntryProblem,
    model: DispersionModel,
    *,
    landing_tolerance_m: float = 100.0,
    peak_tolerance: float = 0.005,
    samples: int = 8,
    start_dt_s: float = 8.0,
    min_dt_s: float = 0.125,
    max_steps: int | None = None,
    shared: SharedFixedStepBatches | None = None,
) -> StepChoice:
    """The largest step of ``start_dt_s, start_dt_s / 2, ... >= min_dt_s`` at which the
    fixed-step integrator meets the tolerances against the adaptive solver on samples
    ``0 .. samples - 1`` of ``model`` (see the module docstring).

    Args:
        problem: the nominal problem (wrapped by :func:`nominal_problem` here, as
            :func:`~edla_jax.dispersion.monte_carlo` does).
        model: the dispersion model (its seed draws the checked samples).
        landing_tolerance_m: the largest landing distance to the adaptive solver's, m.
        peak_tolerance: the largest relative difference of each peak.
        samples: how many of the run's first samples are checked.
        start_dt_s, min_dt_s: the first and the smallest step tried, s.
        max_steps: skip steps that need more RK4 steps than this over
            ``termination.max_time_s``.
        shared: the run's batch program (built for ``model`` and ``problem``): the
            fixed-step flights are then the run's first batch through it, its
            compilation overlapping the reference flight, and the run reuses the batch
            of the chosen step (:class:`~edla_jax.dispersion.SharedFixedStepBatches`).
            The choice is the same either way, up to the rounding of a differently
            compiled program.
    """
    if shared is not None:
        shared.require(model, nominal=problem)
    for name, value in (("landing_tolerance_m", landing_tolerance_m), ("peak_tolerance", peak_tolerance),
                        ("start_dt_s", start_dt_s), ("min_dt_s", min_dt_s)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name}: expected a finite number > 0, got {value!r}")
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise ValueError(f"samples: expected an integer >= 1, got {samples!r}")
    arguments = {"landing_tolerance_m": float(landing_tolerance_m), "peak_tolerance": float(peak_tolerance),
                 "samples": samples, "start_dt_s": float(start_dt_s), "min_dt_s": float(min_dt_s),
                 "max_steps": max_steps}
    file = _cache_file(problem, model, arguments)
    cached = _load(file)
    if cached is not None:
        return cached
    choice = _choose(problem, model, landing_tolerance_m, peak_tolerance, samples, start_dt_s, min_dt_s, max_steps,
                     shared)
    _store(file, choice)
    return choice


def _choose(problem, model, landing_tolerance_m, peak_tolerance, samples, start_dt_s, min_dt_s, max_steps, shared):
    wrapped = shared.problem if shared is not None else nominal_problem(problem, model)
    radius = float(problem.planet.radius_m)
    levels = np.zeros(2)
    max_time = float(problem.termination.max_time_s)
    steps, dt = [], float(start_dt_s)
    while dt >= min_dt_s * (1 - 1e-12):
        if max_steps is None or max_time / dt <= max_steps:
            steps.append(dt)
        dt /= 2
    if shared is not None and steps:
        shared.start()  # its compilation overlaps the reference's
    inputs = model.sample_batch(np.arange(samples))
    ref = _fields(reference_outcomes(model, wrapped, levels, inputs))
    tried: list[float] = []
    land = rel = math.inf
    for dt in steps:
        tried.append(dt)
        test = shared(dt, samples) if shared is not None else None
        if test is None:
            test = _outcomes(model, wrapped, levels, inputs, "rk4", dt)
        land_s, rel_s = _differences(ref, test, radius)
        land, rel = float(np.max(land_s)), float(np.max(rel_s))
        if land <= landing_tolerance_m and rel <= peak_tolerance:
            return StepChoice("rk4", dt, samples, land, rel, float(landing_tolerance_m), float(peak_tolerance),
                              tuple(tried))
    return StepChoice("diffrax", None, samples, land, rel, float(landing_tolerance_m), float(peak_tolerance),
                      tuple(tried))
