"""The ``[batch]`` table of a config: one optimisation problem for a batch of entry states
or vehicle parameters::

    [batch]
    mode = "grid"                # Cartesian product, first key slowest; "zip": equal-length lists
    single_member = 0            # the member also solved alone (timing and equality check)
    driver = "steps"             # "steps": jit(vmap(step)) per iteration from Python (progress
                                 # bar, checkpoints, --resume); "one_call": jit(vmap(solve_optimisation))
    compact = true               # steps driver: step only the running members
    chunk = 32                   # steps driver, compact: at most this many members per compiled step
    [batch.values]
    "initial.flight_path_deg" = { start = -2.0, stop = -0.5, num = 10 }   # numpy.linspace
    "initial.speed_mps" = [7400.0, 7600.0, 7800.0]                        # or a list

Keys are config keys in the config's unit (:data:`edla_jax.optimise.BATCH_KEYS`).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from pydantic import Field

from ..names import BATCH_KEYS
from .dispersion import config_nominal_inputs
from .entry import Config
from .errors import ConfigError
from .optimise import read_optimise_tables
from .schema import Table, validate_model

if TYPE_CHECKING:
    from ..optimise import BatchProblem, TrajectoryOptimisation

__all__ = ["MAX_MEMBERS", "BatchSpec", "BatchTable", "batch_problem_of", "build_batch_problem", "parse_batch"]

# Physical ranges of the values (a member outside them is a config error, not a NaN).
_POSITIVE = {"initial.speed_mps", "initial.mass_kg", "initial.radius_m", "vehicle.mass_kg",
             "vehicle.reference_area_m2", "vehicle.nose_radius_m", "vehicle.aero.lift_scale",
             "vehicle.aero.drag_scale", "vehicle.heating.k", "vehicle.heating.scale", "atmosphere.density_scale"}
_ANGLE_90 = {"initial.flight_path_deg", "initial.latitude_deg"}
MAX_MEMBERS = 100_000
MEMBER_COLUMNS = ("status", "iterations", "objective", "final_latitude_deg", "final_longitude_deg", "t_final_s",
                  "worst_violation", "peak_heat_rate_W_m2", "peak_load_factor_g")


# ------------------------------------------------------------------ the [batch] table

class BatchTable(Table):
    """``[batch]`` (``values`` checked key by key in :func:`parse_batch`)."""

    mode: Literal["grid", "zip"] = "grid"
    values: dict[str, Any] = Field(min_length=1)
    single_member: int = Field(0, ge=0)
    driver: Literal["steps", "one_call"] = "steps"
    compact: bool = True
    # Steps driver, compact: the most members one compiled step runs at once. Beyond a few
    # dozen members the batch's working set outgrows the CPU caches and each member's
    # step gets slower again (docs/batch_optimisation.md gives the measurements).
    chunk: int = Field(32, ge=1, le=100_000)


class _Linspace(Table):
    start: float
    stop: float
    num: int = Field(gt=0, le=MAX_MEMBERS)


@dataclass(frozen=True)
class BatchSpec:
    """A validated ``[batch]``: ``values[i, j]`` is member ``i``'s value of ``keys[j]``
    (config units), in member order (grid: first key slowest)."""

    mode: str
    keys: tuple[str, ...]
    axes: tuple[np.ndarray, ...]  # each key's listed values
    values: np.ndarray  # (members, keys)
    single_member: int
    driver: str
    compact: bool = True
    chunk: int = 32

    @property
    def members(self) -> int:
        return int(self.values.shape[0])


def _axis(cfg: Config, key: str, raw: Any) -> np.ndarray:
    where = f"batch.values.{key}"
    expected = "a non-empty list of finite numbers, or { start, stop, num } (numpy.linspace)"
    if isinstance(raw, dict):
        spec = validate_model(_Linspace, raw, cfg.source, prefix=where)
        if not (math.isfinite(spec.start) and math.isfinite(spec.stop)):
            raise ConfigError(cfg.source, where, "finite start and stop")
        arr = np.linspace(spec.start, spec.stop, spec.num)
    elif isinstance(raw, list):
        if not raw or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in raw):
            raise ConfigError(cfg.source, where, expected)
        arr = np.asarray(raw, dtype=float)
        if not np.all(np.isfinite(arr)):
            raise ConfigError(cfg.source, where, expected)
    else:
        raise ConfigError(cfg.source, where, expected)
    if key in _POSITIVE and np.any(arr <= 0):
        raise ConfigError(cfg.source, where, f"values > 0 (got {arr.min():g})")
    if key in _ANGLE_90 and np.any(np.abs(arr) > 90):
        raise ConfigError(cfg.source, where, "values in [-90, 90] deg")
    if key == "initial.altitude_m" and np.any(arr <= 0):
        raise ConfigError(cfg.source, where, "altitudes > 0 m")
    return arr


def parse_batch(cfg: Config) -> BatchSpec:
    """Validate ``cfg.batch`` (and the optimise tables); raises :class:`ConfigError` naming
    ``batch.<key>``. Nothing is built or written."""
    source = cfg.source
    if cfg.batch is None:
        raise ConfigError(source, "batch", "a [batch] table ([batch.values] ...)")
    read_optimise_tables(cfg)
    table = validate_model(BatchTable, cfg.batch, source, prefix="batch")
    keys = tuple(table.values)
    for key in keys:
        if key not in BATCH_KEYS:
            hint = " (the control nodes are the optimiser's unknowns)" if key.startswith("controls.") else ""
            raise ConfigError(source, f"batch.values.{key}", "a batch key: one of " + ", ".join(BATCH_KEYS) + hint)
        if key.startswith("initial.") and key != "initial.mass_kg":
            name = key.split(".", 1)[1]
            if name in ("altitude_m", "radius_m") and getattr(cfg.initial, name) is None:
                other = "radius_m" if name == "altitude_m" else "altitude_m"
                raise ConfigError(source, f"batch.values.{key}", f"an input the config gives (it gives initial.{other})")
    if cfg.vehicle.aero.model != "constant":
        for key in ("vehicle.aero.lift_coefficient", "vehicle.aero.drag_coefficient"):
            if key in keys:
                raise ConfigError(source, f"batch.values.{key}", "aero model 'constant' (use vehicle.aero.lift_scale / drag_scale)")
    if "vehicle.heating.k" in keys and cfg.vehicle.heating.model != "sutton_graves":
        raise ConfigError(source, "batch.values.vehicle.heating.k", "heating model 'sutton_graves' (use vehicle.heating.scale)")
    if "vehicle.nose_radius_m" in keys and cfg.vehicle.heating.model not in ("sutton_graves", "chapman"):
        raise ConfigError(source, "batch.values.vehicle.nose_radius_m", "a heating model with a nose radius (sutton_graves, chapman)")
    axes = tuple(_axis(cfg, k, table.values[k]) for k in keys)
    if table.mode == "zip":
        n = len(axes[0])
        for k, a in zip(keys[1:], axes[1:]):
            if len(a) != n:
                raise ConfigError(source, f"batch.values.{k}",
                                  f"{n} values, as many as batch.values.{keys[0]} (mode = \"zip\"; got {len(a)})")
        values = np.stack(axes, axis=1)
    else:
        size = math.prod(len(a) for a in axes)
        if size > MAX_MEMBERS:
            raise ConfigError(source, "batch.values", f"at most {MAX_MEMBERS} members (the grid has {size})")
        values = np.asarray(list(itertools.product(*axes)), dtype=float).reshape(size, len(keys))
    if table.single_member >= values.shape[0]:
        raise ConfigError(source, "batch.single_member", f"a member index below {values.shape[0]} (the batch's size)")
    return BatchSpec(table.mode, keys, axes, values, table.single_member, table.driver, table.compact, table.chunk)


def batch_problem_of(cfg: Config, spec: BatchSpec, optimisation: TrajectoryOptimisation) -> BatchProblem:
    """The :class:`~edla_jax.optimise.BatchProblem` of a config's optimisation over its
    ``[batch]`` keys (the member values written as the file states the nominal ones)."""
    from ..dispersion import DispersionKeyError
    from ..optimise import build_batch

    try:
        return build_batch(optimisation, spec.keys, entry_frame=cfg.initial.frame,
                           entry_position="radius" if cfg.initial.radius_m is not None else "altitude",
                           nominal=config_nominal_inputs(cfg))
    except DispersionKeyError as err:
        raise ConfigError(cfg.source, f"batch.values.{err.key}", err.expected) from None


def build_batch_problem(cfg: Config, spec: BatchSpec | None = None):
    """The :class:`~edla_jax.optimise.BatchProblem` and the
    :class:`~edla_jax.optimise.SolverOptions` of a config with a ``[batch]`` table."""
    from .optimise import optimisation_of

    spec = parse_batch(cfg) if spec is None else spec
    optimisation, options = optimisation_of(cfg)
    return batch_problem_of(cfg, spec, optimisation), options
