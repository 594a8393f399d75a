"""A dispersion applied to an entry problem: sampling, and writing a sample into the problem.

Three pure pieces, so that they can be jitted, vmapped and differentiated through (common
random numbers):

* :func:`build_dispersion_model` turns a :class:`~edla_jax.dispersion.Dispersion` and the
  nominal :class:`~edla_jax.simulation.EntryProblem` into a :class:`DispersionModel`;
* ``DispersionModel.sample(i)`` draws sample ``i``'s inputs;
* ``DispersionModel.apply(problem, inputs)`` writes them into the problem (wrapped by
  :func:`nominal_problem`, so that every dispersible factor has a leaf) with ``eqx.tree_at``.

Inputs are named by what they disperse and drawn in the unit of their name
(:data:`DISPERSIBLE_KEYS`): ``initial.{altitude_m|radius_m, longitude_deg, latitude_deg,
speed_mps, flight_path_deg, heading_deg, mass_kg}`` (in the entry frame of the model: an
inertial entry state is dispersed in the inertial frame and converted per sample),
``vehicle.{mass_kg, reference_area_m2, nose_radius_m}``,
``vehicle.aero.{lift_coefficient, drag_coefficient}`` (constant model),
``vehicle.aero.{lift_scale, drag_scale}`` (factors on any aero model, nominal 1),
``vehicle.heating.k`` (Sutton–Graves), ``vehicle.heating.scale`` (a factor on any heating
model, nominal 1), ``atmosphere.density_scale``, ``controls.{bank_deg, alpha_deg}.values[i]``
(node i, degrees) and ``controls.{bank_deg, alpha_deg}.offset`` (added to every node,
degrees, nominal 0).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from ..names import DISPERSIBLE_KEYS as DISPERSIBLE_KEYS  # every scalar dispersible input, besides the nodes
from ..names import DISPERSION_NODE_KEY
from ..dynamics import LAT, LON, MASS, PSI, H, V, inertial_to_relative, relative_to_inertial
from ..models import (
    USSA1976,
    as_float_array,
    ConstantAero,
    PerturbedAtmosphere,
    PerturbedWind,
    ScaledAero,
    ScaledHeating,
    SuttonGraves,
    WindProfile,
)
from ..simulation import EntryProblem, Termination, TrajectoryStatus
from ..simulation.jit_entry import jit_when_concrete, jitted
from .density_profile import DensityProfileModel
from .distributions import Dispersion, DistributionKind

__all__ = [
    "DISPERSIBLE_KEYS",
    "INITIAL_KEYS",
    "NODE_KEY",
    "DispersionInputs",
    "DispersionKeyError",
    "DispersionModel",
    "POSITIVE_KEYS",
    "build_dispersion_model",
    "nominal_inputs",
    "nominal_problem",
    "success_statuses",
]

#: The entry-state inputs, in the order of ``DispersionModel.initial_nominal`` (with one of
#: altitude or radius).
INITIAL_KEYS = ("altitude_m", "radius_m", "longitude_deg", "latitude_deg", "speed_mps", "flight_path_deg", "heading_deg")
#: The inputs that must stay above zero for a flight to mean anything: a sample drawn
#: with one at or below zero (a wide normal on a mass, say) is flown but classed
#: ``TrajectoryStatus.invalid_input``, never a success.
POSITIVE_KEYS = (
    "initial.radius_m",
    "initial.speed_mps",
    "initial.mass_kg",
    "vehicle.mass_kg",
    "vehicle.reference_area_m2",
    "vehicle.nose_radius_m",
    "vehicle.aero.drag_coefficient",
    "vehicle.aero.drag_scale",
    "vehicle.heating.k",
    "vehicle.heating.scale",
    "atmosphere.density_scale",
)
#: A control node input: ``controls.bank_deg.values[3]``.
NODE_KEY = re.compile(DISPERSION_NODE_KEY)


class DispersionKeyError(ValueError):
    """An input name that cannot be dispersed for this problem; ``key`` names it."""

    def __init__(self, key: str, expected: str):
        self.key, self.expected = key, expected
        super().__init__(f"{key}: {expected}")


class DispersionInputs(eqx.Module):
    """One sample's inputs (or a batch: a leading axis on every leaf).

    Attributes:
        values: (n_inputs,) each varied input in its config unit, in
            ``DispersionModel.keys`` order.
        log_density_nodes: (n_nodes,) the density perturbation's node values
            (natural log of the density ratio); empty without ``[dispersion.density]``.
        wind_nodes_mps: (2, n_wind_nodes) the wind perturbation's East and North node
            values, m/s; (2, 0) without ``[dispersion.wind]``.
    """

    values: Array
    log_density_nodes: Array
    wind_nodes_mps: Array


class DispersionModel(eqx.Module):
    """Sampling and application of a dispersion (static key names, array parameters);
    build one with :func:`build_dispersion_model`.

    Per input ``j`` (``keys[j]``): ``kinds[j]`` a :class:`DistributionKind`: normal
    (``loc + scale z``), truncated normal (the same with ``z`` cut to ``[lo, hi]`` in
    standard units), uniform (``loc + scale u``, u in [0, 1)), lognormal
    (``loc exp(scale z)``), or multivariate (drawn by its group ``mvn_groups``).

    Sample ``i``'s inputs come from ``jax.random.fold_in(jax.random.key(seed), i)`` only, so
    a sample does not depend on the batch it ran in, the number of devices, or a resume;
    within a sample, input ``j`` uses ``fold_in(key_i, j)`` (``j`` its position among the
    sorted keys), so adding an input leaves the others' draws unchanged.
    """

    keys: tuple[str, ...] = eqx.field(static=True)
    kinds: tuple[int, ...] = eqx.field(static=True)
    loc: Array
    scale: Array
    lo: Array
    hi: Array
    mvn_groups: tuple[tuple[int, ...], ...] = eqx.field(static=True)
    mvn_means: tuple[Array, ...]
    mvn_roots: tuple[Array, ...]
    density: DensityProfileModel | None
    wind: DensityProfileModel | None
    # An array, not a static field: a model of another seed runs the same compiled programs.
    seed: Array = eqx.field(converter=lambda seed: jnp.asarray(seed, dtype=int))
    # Nominal initial conditions (config units) for rebuilding the initial state.
    initial_nominal: tuple[float, ...] = eqx.field(static=True)
    initial_uses_radius: bool = eqx.field(static=True)
    initial_inertial: bool = eqx.field(static=True)
    initial_mass_given: bool = eqx.field(static=True)
    nominal_density_scale: float = eqx.field(static=True)

    @property
    def num_density_nodes(self) -> int:
        return 0 if self.density is None else self.density.num_nodes

    def sample(self, index: Array) -> DispersionInputs:
        """The inputs of sample ``index`` (an integer scalar; vmap it over indices)."""
        key = jax.random.fold_in(jax.random.key(self.seed), index)
        values = []
        for j, kind in enumerate(self.kinds):
            k = jax.random.fold_in(key, j)
            if kind == DistributionKind.normal:
                v = self.loc[j] + self.scale[j] * jax.random.normal(k, dtype=float)
            elif kind == DistributionKind.truncated_normal:
                v = self.loc[j] + self.scale[j] * jax.random.truncated_normal(k, self.lo[j], self.hi[j], dtype=float)
            elif kind == DistributionKind.uniform:
                v = self.loc[j] + self.scale[j] * jax.random.uniform(k, dtype=float)
            elif kind == DistributionKind.lognormal:
                v = self.loc[j] * jnp.exp(self.scale[j] * jax.random.normal(k, dtype=float))
            else:
                v = jnp.zeros((), dtype=float)  # filled by its multivariate group below
            values.append(v)
        values = jnp.stack(values) if values else jnp.zeros((0,), dtype=float)
        for g, (members, mean, root) in enumerate(zip(self.mvn_groups, self.mvn_means, self.mvn_roots)):
            z = jax.random.normal(jax.random.fold_in(key, 10_000 + g), (len(members),), dtype=float)
            values = values.at[jnp.asarray(members)].set(mean + root @ z)
        if self.density is None:
            nodes = jnp.zeros((0,), dtype=float)
        else:
            z = jax.random.normal(jax.random.fold_in(key, 20_000), (self.density.num_nodes,), dtype=float)
            nodes = self.density.nodes(z)
        if self.wind is None:
            wind = jnp.zeros((2, 0), dtype=float)
        else:
            z = jax.random.normal(jax.random.fold_in(key, 30_000), (2, self.wind.num_nodes), dtype=float)
            wind = jnp.stack([self.wind.nodes(z[0]), self.wind.nodes(z[1])])
        return DispersionInputs(values=values, log_density_nodes=nodes, wind_nodes_mps=wind)

    def out_of_range(self, values: np.ndarray) -> np.ndarray:
        """Which samples of ``values`` ((n, n_inputs), ``keys`` order, NumPy) have an input
        of :data:`POSITIVE_KEYS` at or below zero: (n,) booleans."""
        values = np.asarray(values, dtype=float)
        columns = [j for j, key in enumerate(self.keys) if key in POSITIVE_KEYS]
        if not columns or values.size == 0:
            return np.zeros(values.shape[:1], dtype=bool)
        return np.any(values[:, columns] <= 0.0, axis=1)

    def sample_batch(self, indices: Array) -> DispersionInputs:
        """:meth:`sample` vmapped over an integer array of indices (compiled when called on
        concrete indices, :func:`~edla_jax.simulation.jit_entry.jit_when_concrete`)."""
        return _sample_batch(self, indices)

    def apply(self, problem: EntryProblem, inputs: DispersionInputs) -> EntryProblem:
        """``problem`` (wrapped by :func:`nominal_problem`) with one sample's inputs
        written in (pure, jittable)."""
        value = {key: inputs.values[j] for j, key in enumerate(self.keys)}
        p = problem
        if self.density is not None:
            p = eqx.tree_at(lambda q: q.atmosphere.log_density_nodes, p, inputs.log_density_nodes)
        if self.wind is not None:
            p = eqx.tree_at(lambda q: (q.wind.east_nodes_mps, q.wind.north_nodes_mps), p,
                            (inputs.wind_nodes_mps[0], inputs.wind_nodes_mps[1]))
        if "atmosphere.density_scale" in value:
            # The base model already carries the nominal scale.
            p = eqx.tree_at(lambda q: q.atmosphere.scale, p, value["atmosphere.density_scale"] / self.nominal_density_scale)
        if "vehicle.mass_kg" in value:
            p = eqx.tree_at(lambda q: q.vehicle.mass_kg, p, value["vehicle.mass_kg"])
        if "vehicle.reference_area_m2" in value:
            p = eqx.tree_at(lambda q: q.vehicle.reference_area_m2, p, value["vehicle.reference_area_m2"])
        if "vehicle.nose_radius_m" in value:
            p = eqx.tree_at(lambda q: q.vehicle.heating.base.nose_radius_m, p, value["vehicle.nose_radius_m"])
        if "vehicle.heating.k" in value:
            p = eqx.tree_at(lambda q: q.vehicle.heating.base.k, p, value["vehicle.heating.k"])
        if "vehicle.heating.scale" in value:
            p = eqx.tree_at(lambda q: q.vehicle.heating.scale, p, value["vehicle.heating.scale"])
        for name in ("lift_coefficient", "drag_coefficient"):
            if f"vehicle.aero.{name}" in value:
                p = eqx.tree_at(lambda q, n=name: getattr(q.vehicle.aero.base, n), p, value[f"vehicle.aero.{name}"])
        for name in ("lift_scale", "drag_scale"):
            if f"vehicle.aero.{name}" in value:
                p = eqx.tree_at(lambda q, n=name: getattr(q.vehicle.aero, n), p, value[f"vehicle.aero.{name}"])
        for control, attr in (("bank_deg", "bank"), ("alpha_deg", "alpha")):
            nodes = getattr(p.controls, attr).values_rad
            changed = False
            if f"controls.{control}.offset" in value:
                nodes = nodes + jnp.deg2rad(value[f"controls.{control}.offset"])
                changed = True
            for key, v in value.items():
                m = NODE_KEY.match(key)
                if m and m.group(1) == control:
                    nodes = nodes.at[int(m.group(2))].set(jnp.deg2rad(v))
                    changed = True
            if changed:
                p = eqx.tree_at(lambda q, a=attr: getattr(q.controls, a).values_rad, p, nodes)
        p = eqx.tree_at(lambda q: q.initial_state, p, self._initial_state(p, value))
        return p

    def _initial_state(self, p: EntryProblem, value: dict) -> Array:
        state = p.initial_state
        if any(f"initial.{k}" in value for k in INITIAL_KEYS):
            nominal = dict(zip(INITIAL_KEYS[1:] if self.initial_uses_radius else INITIAL_KEYS[:1] + INITIAL_KEYS[2:],
                               self.initial_nominal))
            get = {k: value.get(f"initial.{k}", nominal.get(k)) for k in INITIAL_KEYS}
            radius = p.planet.radius_m
            h = get["radius_m"] - radius if self.initial_uses_radius else get["altitude_m"]
            lat = jnp.deg2rad(get["latitude_deg"])
            v, gamma, psi = get["speed_mps"], jnp.deg2rad(get["flight_path_deg"]), jnp.deg2rad(get["heading_deg"])
            if self.initial_inertial:
                v, gamma, psi = inertial_to_relative(v, gamma, psi, radius + h, lat, p.planet.omega_rad_s)
            lon = jnp.deg2rad(get["longitude_deg"])
            new = jnp.stack([jnp.asarray(x, dtype=float) for x in (h, lon, lat, v, gamma, psi)])
            state = state.at[jnp.asarray([H, LON, LAT, V, 4, PSI])].set(new)
        if "initial.mass_kg" in value:
            state = state.at[MASS].set(value["initial.mass_kg"])
        elif "vehicle.mass_kg" in value and not self.initial_mass_given:
            state = state.at[MASS].set(value["vehicle.mass_kg"])
        return state


def _base(model):
    """The model inside a dispersion wrapper (or the model itself)."""
    return getattr(model, "base", model)


def nominal_inputs(problem: EntryProblem, keys, *, entry_frame: str = "relative",
                   entry_position: str = "altitude") -> dict[str, float]:
    """The nominal value of each input of ``keys``, in the unit of its name, read from the
    problem (the entry state in ``entry_frame``, ``"relative"`` or ``"inertial"``, and at
    ``entry_position``, ``"altitude"`` or ``"radius"``).

    Raises:
        DispersionKeyError: for a name that is not dispersible, or not for this problem (a
            node index beyond the schedule, a coefficient of a model that has none).
    """
    state = np.asarray(problem.initial_state, dtype=float)
    planet = problem.planet
    radius = float(planet.radius_m)
    h, lon, lat, v, gamma, psi, mass = state
    if entry_frame == "inertial":
        v, gamma, psi = (float(x) for x in jitted(relative_to_inertial)(v, gamma, psi, radius + h, lat,
                                                                         float(planet.omega_rad_s)))
    initial = {"altitude_m": h, "radius_m": radius + h, "longitude_deg": math.degrees(lon),
               "latitude_deg": math.degrees(lat), "speed_mps": v, "flight_path_deg": math.degrees(gamma),
               "heading_deg": math.degrees(psi), "mass_kg": mass}
    vehicle = problem.vehicle
    aero, heating = _base(vehicle.aero), _base(vehicle.heating)
    out = {}
    for key in keys:
        m = NODE_KEY.match(key)
        if m:
            nodes = getattr(problem.controls, "bank" if m.group(1) == "bank_deg" else "alpha").values_rad
            k = int(m.group(2))
            if k >= nodes.shape[0]:
                raise DispersionKeyError(key, f"a node index below {nodes.shape[0]} (controls.{m.group(1)}.values has {nodes.shape[0]})")
            out[key] = math.degrees(float(nodes[k]))
            continue
        if key not in DISPERSIBLE_KEYS:
            raise DispersionKeyError(key, "a dispersible input: one of " + ", ".join(DISPERSIBLE_KEYS)
                                     + ", controls.bank_deg.values[i], controls.alpha_deg.values[i]")
        if key.startswith("initial."):
            name = key.split(".", 1)[1]
            if name in ("altitude_m", "radius_m") and name != f"{entry_position}_m":
                other = f"{entry_position}_m"
                raise DispersionKeyError(key, f"an input the config gives (it gives initial.{other})")
            out[key] = float(initial[name])
        elif key in ("vehicle.aero.lift_coefficient", "vehicle.aero.drag_coefficient"):
            if not isinstance(aero, ConstantAero):
                raise DispersionKeyError(key, "aero model 'constant' (use vehicle.aero.lift_scale / drag_scale for other models)")
            out[key] = float(getattr(aero, key.rsplit(".", 1)[1]))
        elif key == "vehicle.heating.k":
            if not isinstance(heating, SuttonGraves):
                raise DispersionKeyError(key, "heating model 'sutton_graves' (use vehicle.heating.scale for other models)")
            out[key] = float(heating.k)
        elif key == "vehicle.nose_radius_m":
            if not hasattr(heating, "nose_radius_m"):
                raise DispersionKeyError(key, "a heating model with a nose radius (sutton_graves, chapman)")
            out[key] = float(heating.nose_radius_m)
        elif key in ("vehicle.aero.lift_scale", "vehicle.aero.drag_scale", "vehicle.heating.scale"):
            out[key] = 1.0
        elif key.endswith(".offset"):
            out[key] = 0.0
        elif key == "atmosphere.density_scale":
            base = _base(problem.atmosphere)
            out[key] = float(base.density_scale) if isinstance(base, USSA1976) else 1.0
        else:
            out[key] = float(getattr(vehicle, key.split(".", 1)[1]))
    return out


def build_dispersion_model(
    problem: EntryProblem,
    dispersion: Dispersion,
    *,
    entry_frame: str = "relative",
    entry_position: str = "altitude",
    nominal: Mapping[str, float] | None = None,
    initial_mass_follows_vehicle: bool | None = None,
) -> DispersionModel:
    """The :class:`DispersionModel` of ``dispersion`` about ``problem``.

    Args:
        problem: the nominal problem (unwrapped or wrapped by :func:`nominal_problem`).
        dispersion: what is dispersed.
        entry_frame: the frame the entry state's inputs are dispersed in
            (``"relative"`` or ``"inertial"``).
        entry_position: whether ``initial.altitude_m`` or ``initial.radius_m`` is the input.
        nominal: nominal values (in the unit of their names) to use instead of those read
            from the problem (e.g. the entry state exactly as a file gives it).
        initial_mass_follows_vehicle: a dispersed ``vehicle.mass_kg`` also sets the
            initial mass (default: when the initial mass equals the vehicle's).

    Raises:
        DispersionKeyError: for an input that cannot be dispersed for this problem.
        ValueError: for parameters a distribution cannot have at this nominal value.
    """
    if entry_frame not in ("relative", "inertial"):
        raise ValueError(f"entry_frame: expected 'relative' or 'inertial', got {entry_frame!r}")
    if entry_position not in ("altitude", "radius"):
        raise ValueError(f"entry_position: expected 'altitude' or 'radius', got {entry_position!r}")
    keys = dispersion.keys
    initial_keys = tuple(f"initial.{k}" for k in ((f"{entry_position}_m",) + INITIAL_KEYS[2:]))
    overrides = dict(nominal or {})
    values = nominal_inputs(problem, [k for k in (*keys, *initial_keys, "atmosphere.density_scale") if k not in overrides],
                            entry_frame=entry_frame, entry_position=entry_position)
    values.update(overrides)
    kinds, loc, scale, lo, hi = [], [], [], [], []
    for k in keys:
        if k in dispersion.vary:
            try:
                kind, a, b, c, d = dispersion.vary[k].parameters(values[k])
            except ValueError as err:
                raise DispersionKeyError(k, str(err)) from None
        else:
            kind, a, b, c, d = DistributionKind.multivariate, 0.0, 0.0, -np.inf, np.inf
        kinds.append(kind)
        loc.append(a)
        scale.append(b)
        lo.append(c)
        hi.append(d)
    groups, means, roots = [], [], []
    for group in dispersion.multivariate:
        w, vecs = np.linalg.eigh(group.covariance_matrix())
        groups.append(tuple(keys.index(k) for k in group.keys))
        means.append(as_float_array([values[k] for k in group.keys]))
        roots.append(jnp.asarray(vecs * np.sqrt(np.clip(w, 0.0, None))[None, :], dtype=float))
    initial_state = np.asarray(problem.initial_state)
    entry_altitude_m = float(initial_state[H])
    density = None if dispersion.density is None else _profile_model(
        "density", dispersion.density, dispersion.density.sigma, entry_altitude_m)
    wind = None if dispersion.wind is None else _profile_model(
        "wind", dispersion.wind, dispersion.wind.sigma_mps, entry_altitude_m)
    if initial_mass_follows_vehicle is None:
        initial_mass_follows_vehicle = bool(float(initial_state[MASS]) == float(problem.vehicle.mass_kg))
    return DispersionModel(
        keys=keys,
        kinds=tuple(kinds),
        loc=as_float_array(loc),
        scale=as_float_array(scale),
        lo=as_float_array(lo),
        hi=as_float_array(hi),
        mvn_groups=tuple(groups),
        mvn_means=tuple(means),
        mvn_roots=tuple(roots),
        density=density,
        wind=wind,
        seed=dispersion.seed,
        initial_nominal=tuple(float(values[k]) for k in initial_keys),
        initial_uses_radius=entry_position == "radius",
        initial_inertial=entry_frame == "inertial",
        initial_mass_given=not initial_mass_follows_vehicle,
        nominal_density_scale=float(values["atmosphere.density_scale"]),
    )


#: The most nodes of a perturbation profile: its covariance is (n, n) and every sample
#: draws n normals (2,000 nodes: a 32 MB covariance, a 0.3 km correlation length over
#: 200 km of altitude).
MAX_PROFILE_NODES = 2000


def _profile_model(table: str, spec, sigma: float, entry_altitude_m: float) -> DensityProfileModel:
    """The node statistics of a profile perturbation (``spec``: a density or wind
    perturbation, with ``correlation_length_m``, ``bottom_m``, ``top_m``; the grid's top
    defaults to 10 km above the entry), its grid bounded by :data:`MAX_PROFILE_NODES`."""
    top = spec.top_m if spec.top_m is not None else entry_altitude_m + 10_000.0
    if top <= spec.bottom_m:
        raise DispersionKeyError(f"{table}.top_m", f"a value above bottom_m = {spec.bottom_m}")
    length = spec.correlation_length_m
    nodes = DensityProfileModel.node_count(length, top, spec.bottom_m)
    if nodes > MAX_PROFILE_NODES:
        shortest = 3.0 * (top - spec.bottom_m) / (MAX_PROFILE_NODES - 1)
        raise DispersionKeyError(f"{table}.correlation_length_m",
                                 f"a correlation length of at least {shortest:.4g} m over the grid {spec.bottom_m:g}-{top:g} m "
                                 f"(at most {MAX_PROFILE_NODES} nodes, 3 per correlation length), got "
                                 f"{length:g} m ({nodes} nodes)")
    return DensityProfileModel.build(sigma, length, top, spec.bottom_m)


def nominal_problem(problem: EntryProblem, model: DispersionModel | None = None) -> EntryProblem:
    """``problem`` with its models wrapped so that every dispersible parameter has a leaf
    (factors 1, a zero density perturbation and, with a wind perturbation, a zero one
    added to the nominal wind or to still air: the physics is exactly the nominal's)."""
    n_nodes = 2 if model is None or model.density is None else model.num_density_nodes
    start, spacing = (0.0, 1.0e5) if model is None or model.density is None else (model.density.start_m, model.density.spacing_m)
    atmosphere = PerturbedAtmosphere(base=problem.atmosphere, scale=1.0, log_density_nodes=np.zeros(n_nodes),
                                     start_m=start, spacing_m=spacing)
    vehicle = eqx.tree_at(lambda v: (v.aero, v.heating), problem.vehicle,
                          (ScaledAero(problem.vehicle.aero), ScaledHeating(problem.vehicle.heating)))
    problem = eqx.tree_at(lambda q: (q.atmosphere, q.vehicle), problem, (atmosphere, vehicle))
    if model is None or model.wind is None:
        return problem
    base = problem.wind if problem.wind is not None else WindProfile([0.0], [0.0], [0.0])
    n = model.wind.num_nodes
    wind = PerturbedWind(base=base, east_nodes_mps=np.zeros(n), north_nodes_mps=np.zeros(n),
                         start_m=model.wind.start_m, spacing_m=model.wind.spacing_m)
    return eqx.tree_at(lambda q: q.wind, problem, wind, is_leaf=lambda x: x is None)


def success_statuses(termination: Termination, success: tuple[str, ...] | None = None) -> tuple[int, ...]:
    """Status codes that count as a successful sample.

    Default: reaching the terminal condition. Where the target is a speed and the altitude
    event is the ground (``termination.altitude_m <= 0``), reaching the altitude first is a
    crash, a failure; otherwise both ``altitude_reached`` and ``speed_reached`` are
    successes. ``success`` (status names) overrides.
    """
    if success is not None:
        return tuple(sorted(int(TrajectoryStatus[s]) for s in success))
    if float(termination.speed_mps) > 0.0 and float(termination.altitude_m) <= 0.0:
        return (int(TrajectoryStatus.speed_reached),)
    return (int(TrajectoryStatus.altitude_reached), int(TrajectoryStatus.speed_reached))


@jit_when_concrete
def _sample_batch(model: DispersionModel, indices: Array) -> DispersionInputs:
    return jax.vmap(model.sample)(indices)
