"""The ``[tuning]`` table of a guided config: the robust tuning of a guidance law's parameters.

:func:`parse_tuning` validates ``[tuning]`` (pydantic, one-line :class:`ConfigError`
naming ``tuning.<key>``) with the ``[guidance]`` and ``[dispersion]`` tables it needs;
:func:`tuned_guidance_table` writes tuned parameter values back into the ``[guidance]``
table, in its keys and units, so the result reads as a config again.

Parameters are named as :data:`edla_jax.optimise.TUNABLE_PARAMETERS` names them, and
their ``bounds`` are in the unit of that name, the library's SI unit (``final_bank_rad``
in rad, ``corridor.width_at_zero`` in m for a crossrange corridor and in rad for a
heading corridor, ``corridor.width_per_mps`` in m/(m/s) or rad/(m/s), ``hold_speed_mps``
in m/s), not the degrees of the ``[guidance]`` keys they are written back to. Only the
parameters that a ``[guidance]`` key sets exactly are tunable from a config
(:data:`CONFIG_PARAMETERS`): a tuned value must round-trip through the file.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Annotated, Any

from pydantic import Field, model_validator

from ..names import TUNABLE_PARAMETER_NAMES as TUNABLE_PARAMETERS
from .dispersion import DispersionSpec, limits_of, parse_dispersion, read_dispersion_spec
from .entry import Config
from .errors import ConfigError
from .guidance import GuidanceConfig, parse_guidance, read_guidance
from .schema import MAX_ITERATIONS, MAX_SAMPLES, BadValue, Table, validate_model

__all__ = [
    "CONFIG_PARAMETERS",
    "ConfigParameter",
    "TuningConfig",
    "TuningSetup",
    "config_parameter",
    "parse_tuning",
    "resolved_values",
    "tuned_guidance_table",
]

#: Training samples a tuning may fly per evaluation (each is a closed-loop flight with
#: its forward-mode tangents, every SQP iteration).
MAX_TRAIN_SAMPLES = 1_000_000


@dataclass(frozen=True)
class ConfigParameter:
    """Where a tunable parameter lives in ``[guidance]``: the dotted key, the factor from
    the parameter's unit to the key's, and the parameter's admissible range (the key's
    own bounds, in the parameter's unit)."""

    key: str
    unit: str
    degrees: bool  # the key is in degrees (the parameter in rad)
    domain: tuple[float, float]

    def to_key(self, value: float) -> float:
        """``value`` (the parameter's unit) in the key's unit."""
        return math.degrees(value) if self.degrees else float(value)

    def from_key(self, value: float) -> float:
        """A value of the key in the parameter's unit."""
        return math.radians(value) if self.degrees else float(value)


_PI = math.pi


def _parameters(law: str, corridor_kind: str) -> dict[str, ConfigParameter]:
    if law == "reference_tracking":
        # The reference is flown (and tabulated down to the hold speed) with the corridor
        # when the law is built: only the tracking gain acts on the built law alone.
        return {"gain": ConfigParameter("reference.gain", "1", False, (0.0, math.inf))}
    if corridor_kind != "heading":
        corridor = {
            "corridor.width_at_zero": ConfigParameter("corridor.width_at_zero_m", "m", False, (0.0, math.inf)),
            "corridor.width_per_mps": ConfigParameter("corridor.width_m_per_mps", "m/(m/s)", False, (0.0, math.inf)),
            "corridor.width_per_mps2": ConfigParameter("corridor.width_m_per_mps2", "m/(m/s)^2", False,
                                                       (0.0, math.inf)),
        }
    else:
        corridor = {
            "corridor.width_at_zero": ConfigParameter("corridor.width_at_zero_deg", "rad", True, (0.0, _PI)),
            "corridor.width_per_mps": ConfigParameter("corridor.width_deg_per_mps", "rad/(m/s)", True,
                                                      (0.0, math.inf)),
            "corridor.width_per_mps2": ConfigParameter("corridor.width_deg_per_mps2", "rad/(m/s)^2", True,
                                                       (0.0, math.inf)),
        }
    return {
        "final_bank_rad": ConfigParameter("final_bank_deg", "rad", True, (0.0, _PI)),
        "initial_guess_rad": ConfigParameter("initial_guess_deg", "rad", True, (0.0, _PI)),
        "filter_gain": ConfigParameter("filter_gain", "1", False, (0.0, 1.0)),
        "hold_speed_mps": ConfigParameter("hold_speed_mps", "m/s", False, (0.0, math.inf)),
        "corridor.delay_periods": ConfigParameter("corridor.delay_periods", "1", False, (0.0, 1.0)),
        **corridor,
    }


#: The parameters a config can tune, per law (the predictor-corrector's with a crossrange
#: corridor shown): each a name of TUNABLE_PARAMETERS with a [guidance] key.
CONFIG_PARAMETERS = {law: _parameters(law, "crossrange") for law in ("predictor_corrector", "reference_tracking")}

Bounds = Annotated[list[float], Field(min_length=2, max_length=2)]


class TuningConfig(Table):
    parameters: list[str] = Field(min_length=1)
    bounds: dict[str, Bounds] = Field(default_factory=dict)
    train_samples: int = Field(48, ge=2, le=MAX_TRAIN_SAMPLES)
    first_train_sample: int = Field(1_000_000, ge=0, le=MAX_SAMPLES)
    validate_samples: int = Field(2000, ge=0, le=MAX_SAMPLES)
    percentile: float = Field(99.0, gt=0.0, lt=100.0)
    max_load_factor_g: float | None = Field(None, gt=0.0)
    load_percentile: float = Field(99.9, gt=0.0, lt=100.0)
    iterations: int = Field(8, ge=1, le=MAX_ITERATIONS)
    trust_radius: float = Field(0.5, gt=0.0, le=1000.0)
    miss_tau_m: float = Field(200.0, gt=0.0)

    @model_validator(mode="after")
    def _names(self):
        for name in self.parameters:
            if name not in TUNABLE_PARAMETERS:
                raise BadValue("parameters", f"names among {sorted(TUNABLE_PARAMETERS)}, got {name!r}")
        if len(set(self.parameters)) != len(self.parameters):
            raise BadValue("parameters", f"each parameter once, got {self.parameters}")
        for name, (lo, hi) in self.bounds.items():
            if name not in self.parameters:
                raise BadValue(f"bounds.{name}", f"bounds of a tuned parameter (one of {self.parameters})")
            if not lo < hi:
                raise BadValue(f"bounds.{name}", f"[lower, upper] with lower < upper, got [{lo:g}, {hi:g}]")
        return self


@dataclass(frozen=True)
class TuningSetup:
    """A validated ``[tuning]`` with the tables it needs: the spec, the guidance and
    dispersion specs, where each parameter lives in ``[guidance]``, the bounds (the
    parameter's unit; each within its key's range) and the load limit (g; ``None``: no
    constraint)."""

    spec: TuningConfig
    guidance: GuidanceConfig
    dispersion: DispersionSpec
    parameters: dict[str, ConfigParameter]
    bounds: dict[str, tuple[float, float]]
    max_load_factor_g: float | None


def config_parameter(guidance: GuidanceConfig, name: str) -> ConfigParameter | None:
    """Where parameter ``name`` lives in this ``[guidance]`` (None: no key sets it)."""
    return _parameters(guidance.law, guidance.corridor.kind).get(name)


def _guidance_value(table: dict, key: str, default: float) -> float:
    node: Any = table
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return default
        node = node[part]
    return float(node)


def _check_override(cfg: Config, key: str, value: int | None, low: int, high: int) -> None:
    if value is not None and not low <= value <= high:
        flag = "--" + key.replace("_", "-")
        raise ConfigError(cfg.source, f"tuning.{key}", f"an integer in {low} ... {high} (from {flag}), got {value}")


def parse_tuning(cfg: Config, *, iterations: int | None = None, train_samples: int | None = None,
                 validate_samples: int | None = None) -> TuningSetup:
    """Validate ``[tuning]`` with ``[guidance]`` and ``[dispersion]``, with the command
    line's overrides of ``tuning.iterations``, ``train_samples``, ``validate_samples``
    applied; raises :class:`ConfigError` naming ``tuning.<key>`` (or the other table's key)."""
    source = cfg.source
    if cfg.tuning is None:
        raise ConfigError(source, "tuning", "a [tuning] table (parameters, bounds, ...)")
    spec = validate_model(TuningConfig, cfg.tuning, source, prefix="tuning")
    _check_override(cfg, "iterations", iterations, 1, MAX_ITERATIONS)
    _check_override(cfg, "train_samples", train_samples, 2, MAX_TRAIN_SAMPLES)
    _check_override(cfg, "validate_samples", validate_samples, 0, MAX_SAMPLES)
    update = {k: v for k, v in (("iterations", iterations), ("train_samples", train_samples),
                                ("validate_samples", validate_samples)) if v is not None}
    spec = spec.model_copy(update=update)
    if spec.first_train_sample < spec.validate_samples:
        # The validation flies samples 0 ... validate_samples - 1: training on any of
        # them would validate the law on samples it was tuned on.
        raise ConfigError(source, "tuning.first_train_sample",
                          f"a first training sample >= validate_samples = {spec.validate_samples} (the validation "
                          f"flies samples 0 ... {spec.validate_samples - 1}), got {spec.first_train_sample}")
    if cfg.guidance is None:
        raise ConfigError(source, "guidance", "a [guidance] table: the law a [tuning] tunes")
    if cfg.dispersion is None:
        raise ConfigError(source, "dispersion", "a [dispersion] table: the distributions a [tuning] samples")
    # The tables' own checks first, then those that build the law and the dispersion's
    # model (JAX).
    guidance = read_guidance(cfg)
    read_dispersion_spec(cfg)
    table = _parameters(guidance.law, guidance.corridor.kind)
    parameters = {}
    for name in spec.parameters:
        if name not in table:
            raise ConfigError(source, "tuning.parameters",
                              f"parameters a [guidance] key sets for law = \"{guidance.law}\" "
                              f"({', '.join(table)}), got {name!r}")
        parameters[name] = table[name]
    guidance = parse_guidance(cfg)
    dispersion, _ = parse_dispersion(cfg)
    resolved = resolved_values(guidance, parameters)
    bounds = {}
    for name, p in parameters.items():
        lo, hi = spec.bounds.get(name, p.domain)
        if lo < p.domain[0] or hi > p.domain[1]:
            raise ConfigError(source, f"tuning.bounds.{name}",
                              f"bounds within [{p.domain[0]:g}, {p.domain[1]:g}] {p.unit} (the range of "
                              f"guidance.{p.key}), got [{lo:g}, {hi:g}]")
        value = resolved[name]
        if not lo <= value <= hi:
            raise ConfigError(source, f"tuning.bounds.{name}",
                              f"bounds containing the starting value {value:g} {p.unit} (guidance.{p.key}), "
                              f"got [{lo:g}, {hi:g}]")
        bounds[name] = (float(lo), float(hi))
    limit = spec.max_load_factor_g
    if limit is None:
        limit = limits_of(cfg, dispersion).get("max_load_factor_g")
    return TuningSetup(spec=spec, guidance=guidance, dispersion=dispersion, parameters=parameters, bounds=bounds,
                       max_load_factor_g=None if limit is None else float(limit))


def resolved_values(guidance: GuidanceConfig, parameters: dict[str, ConfigParameter]) -> dict[str, float]:
    """The starting value of each parameter in its own unit: the ``[guidance]`` key's
    value (its default filled in) converted back."""
    from .guidance import resolved_widths

    table = guidance.model_dump()
    table["corridor"].update(resolved_widths(guidance.corridor))
    if guidance.law == "reference_tracking":
        from .guidance import REFERENCE_DEFAULTS

        table["reference"] = {**REFERENCE_DEFAULTS, **{k: v for k, v in (table.get("reference") or {}).items()
                                                       if v is not None}}
    out = {}
    for name, p in parameters.items():
        value = _guidance_value(table, p.key, math.nan)
        out[name] = p.from_key(value)
    return out


def tuned_guidance_table(cfg: Config, setup: TuningSetup, values: dict[str, float]) -> dict[str, Any]:
    """The config's ``[guidance]`` table as written, with each tuned parameter's key set
    to its value (``values``: name -> value in the parameter's unit), converted to the
    key's unit: paste it over the config's ``[guidance]`` to fly the tuned law."""
    table = copy.deepcopy(dict(cfg.guidance))
    for name, value in values.items():
        p = setup.parameters[name]
        *path, last = p.key.split(".")
        node = table
        for part in path:
            node = node.setdefault(part, {})
        node[last] = float(p.to_key(float(value)))
    return table
