"""Apollo-style reference-trajectory tracking, with sensitivities taken exactly by JAX.

The Apollo entry program's final phase (Moseley, "The Apollo Entry Guidance: A Review of
the Mathematical Development and its Operational Characteristics", TRW 1969; Graves &
Harpold, "Apollo Experience Report — Mission Planning for Apollo Entry", NASA TN D-6725,
1972) flies a stored reference trajectory and predicts the range to go from the
deviations of the sensed drag ``D`` and the altitude rate ``dh/dt`` from their
reference values at the same velocity::

    R_p = R_ref + F2 (D - D_ref) + F3 (dh/dt - dh/dt_ref)
    (L/D)_v = (L/D)_v,ref + K (R_go - R_p) / F1

with ``F1 = dR/d(L/D)_v``, ``F2 = dR/dD``, ``F3 = dR/d(dh/dt)`` tabulated offline and
``K`` an overcontrol gain (Apollo: 4); the bank magnitude is
``arccos((L/D)_v / (L/D))``. Here the independent variable is the specific energy (it
decreases monotonically through the flight), the reference is a nominal flight of the
predictor-corrector (or any law), and the sensitivities are the exact derivatives of the
predicted range flown from each reference node, taken by forward-mode differentiation of
the onboard predictor (:func:`edla_jax.guidance.predict_final_state`) at fixed energy:
``dR/d(h, gamma)`` mapped to ``dR/d(D, dh/dt)`` through the Jacobian of ``(D, dh/dt)``
with respect to ``(h, gamma)``, and ``dR/d(L/D)_v`` for an offset of the vertical L/D over
the rest of the flight. A cycle costs a few interpolations: the law for very large Monte
Carlos.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from ..dynamics import GAMMA, LAT, LON, STATE_SIZE, H, V
from ..models import great_circle_angle_rad, real_field
from ..simulation import EntryProblem, Schedule, specific_energy_J_kg
from .attitude import BankLimits
from .closed_loop import simulate_guided
from .lateral import AbstractCorridor, CrossrangeCorridor, PredictedCrossrangeCorridor
from .law import AbstractGuidanceLaw, GuidanceState, estimate_ratios, held_on_entry, signed_command
from .predictor import AbstractBankControls, OnboardModel, Target, onboard_model, predict_final_state
from .predictor_corrector import PredictorCorrector

__all__ = ["ReferenceTracking", "VerticalLiftProfile", "reference_tracking"]

# The vertical L/D ratio is kept this far inside [-1, 1] of the L/D: arccos has an
# infinite slope at +-1, which the sensitivities would see at a lift-up node.
_COS_MARGIN = 1e-4


def _interp(energy: Array, nodes: Array, values: Array) -> Array:
    """Linear interpolation on energy nodes given in decreasing order (ends held)."""
    return jnp.interp(energy, nodes[::-1], values[::-1])


class VerticalLiftProfile(AbstractBankControls):
    """Predictor controls flying a vertical L/D ratio tabulated in energy, plus an offset:
    ``|sigma| = arccos(((L/D)_v(e) + offset) / (L/D))``, with the sign ``sign``."""

    alpha: Schedule
    energy_J_kg: Array
    vertical_lift_drag: Array
    offset: Array
    lift_drag: Array
    sign: Array

    def bank_rad(self, t_s, state, planet):
        e = specific_energy_J_kg(state, planet)
        ratio = (_interp(e, self.energy_J_kg, self.vertical_lift_drag) + self.offset) / self.lift_drag
        return self.sign * jnp.arccos(jnp.clip(ratio, -1.0 + _COS_MARGIN, 1.0 - _COS_MARGIN))


class ReferenceTracking(AbstractGuidanceLaw):
    """Apollo-style tracking of a reference trajectory (see the module docstring); build
    one with :func:`reference_tracking`.

    Attributes:
        model: the onboard model (its L/D gives the bank from the vertical L/D).
        target: the target point and terminal condition.
        corridor: the lateral corridor of the bank reversals.
        energy_J_kg: (M,) the reference nodes' specific energies, decreasing, J/kg.
        range_m: (M,) the reference flight's distance to the target at each node, m.
        drag_mps2, altitude_rate_mps, vertical_lift_drag: (M,) the reference's drag,
            altitude rate and vertical L/D at the nodes.
        range_per_drag_s2, range_per_altitude_rate_s, range_per_vertical_lift_drag_m: (M,)
            the sensitivities F2, F3, F1 of the range flown.
        gain: the overcontrol gain K.
        hold_speed_mps: below this speed the bank magnitude is held, m/s (and above the
            first node's energy).
        lateral_hold_speed_mps: below this speed the bank sign is held (reversals go on
            below ``hold_speed_mps``, where the lateral error still grows), m/s.
        min_bank_rad, max_bank_rad: bounds of the bank magnitude, rad.
        filter_gain, sensing_threshold_mps2: the L/D estimate's fading memory (as
            :class:`edla_jax.guidance.PredictorCorrector`'s).
    """

    model: OnboardModel
    target: Target
    corridor: AbstractCorridor
    energy_J_kg: Array
    range_m: Array
    drag_mps2: Array
    altitude_rate_mps: Array
    vertical_lift_drag: Array
    range_per_drag_s2: Array
    range_per_altitude_rate_s: Array
    range_per_vertical_lift_drag_m: Array
    gain: Array = real_field(2.0)
    hold_speed_mps: Array = real_field(300.0)
    lateral_hold_speed_mps: Array = real_field(300.0)
    min_bank_rad: Array = real_field(0.0)
    max_bank_rad: Array = real_field(math.pi)
    filter_gain: Array = real_field(0.1)
    sensing_threshold_mps2: Array = real_field(0.05 * 9.80665)

    def __check_init__(self):
        if isinstance(self.corridor, PredictedCrossrangeCorridor):
            raise TypeError("corridor: reference tracking has no predictor to fly the predictive lateral logic "
                            "(PredictedCrossrangeCorridor); use CrossrangeCorridor or HeadingCorridor")

    def initial_state(self, t_s, state, bank_rad) -> GuidanceState:
        sign = jnp.where(jnp.asarray(bank_rad) < 0, -1.0, 1.0)
        return GuidanceState(parameter=jnp.abs(bank_rad), sign=sign, command_rad=bank_rad)

    def __call__(self, t_s, state, sensed, carry):
        model = self.model
        density, ld_ratio = estimate_ratios(model, state, sensed, carry, self.filter_gain, self.sensing_threshold_mps2)
        e = specific_energy_J_kg(state, model.planet)
        table = lambda values: _interp(e, self.energy_J_kg, values)  # noqa: E731
        to_go = model.planet.radius_m * great_circle_angle_rad(state[LAT], state[LON], self.target.latitude_rad,
                                                               self.target.longitude_rad)
        h_dot = state[V] * jnp.sin(state[GAMMA])
        predicted = (table(self.range_m) + table(self.range_per_drag_s2) * (sensed.drag_mps2 - table(self.drag_mps2))
                     + table(self.range_per_altitude_rate_s) * (h_dot - table(self.altitude_rate_mps)))
        f1 = table(self.range_per_vertical_lift_drag_m)
        vertical = table(self.vertical_lift_drag) + self.gain * (to_go - predicted) / jnp.where(f1 > 0, f1, 1.0)
        lift, drag = model.lift_drag_mps2(state)
        lift_drag = ld_ratio * lift / jnp.where(drag > 0, drag, 1.0)
        cos_bank = jnp.clip(vertical / jnp.where(lift_drag > 0, lift_drag, 1.0),
                            jnp.maximum(jnp.cos(self.max_bank_rad), -1.0 + _COS_MARGIN),
                            jnp.minimum(jnp.cos(self.min_bank_rad), 1.0 - _COS_MARGIN))
        # Before the first node (the reference's 0.05 g) the attitude is held, as the
        # Apollo program held it until it sensed 0.05 g; below the hold speed, too.
        v = state[V]
        before_first_node = e > self.energy_J_kg[0]
        tracked = jnp.arccos(cos_bank)
        magnitude = jnp.where(before_first_node, carry.parameter,
                              jnp.where(v < self.hold_speed_mps,
                                        held_on_entry(carry.parameter, tracked, carry.previous_speed_mps, v,
                                                      self.hold_speed_mps), tracked))
        error = self.corridor.lateral_error(state, self.target.latitude_rad, self.target.longitude_rad, model.planet)
        lateral_hold = (v < self.lateral_hold_speed_mps) | before_first_node
        return signed_command(self.corridor, error, v, lateral_hold, magnitude, magnitude, density, ld_ratio, carry)


def _node_sensitivities(model: OnboardModel, target: Target, energies, vertical, lift_drag, state, dt_s, max_steps):
    """(F2, F3, F1, drag, altitude rate) of one reference node's state."""
    planet = model.planet
    e = specific_energy_J_kg(state, planet)

    def at(h, gamma):
        v = jnp.sqrt(2.0 * (e + planet.mu_m3_s2 / (planet.radius_m + h)))
        return state.at[H].set(h).at[V].set(v).at[GAMMA].set(gamma)

    def flown(h, gamma, offset):
        x = at(h, gamma)
        profile = VerticalLiftProfile(model.alpha, energies, vertical, offset, lift_drag, jnp.asarray(1.0))
        final, _ = predict_final_state(model, 0.0, x, profile, target, dt_s, max_steps)
        return planet.radius_m * great_circle_angle_rad(x[LAT], x[LON], final[LAT], final[LON])

    def observed(h, gamma):
        x = at(h, gamma)
        return jnp.stack([model.lift_drag_mps2(x)[1], x[V] * jnp.sin(x[GAMMA])])

    h0, g0 = state[H], state[GAMMA]
    dr = jax.jacfwd(flown, argnums=(0, 1, 2))(h0, g0, 0.0)
    jac = jnp.stack(jax.jacfwd(observed, argnums=(0, 1))(h0, g0), axis=1)  # d(D, hdot)/d(h, gamma)
    f2, f3 = jnp.linalg.solve(jac.T, jnp.stack([dr[0], dr[1]]))
    d, h_dot = observed(h0, g0)
    return f2, f3, dr[2], d, h_dot


@eqx.filter_jit
def _energy_drag_lift_drag(model: OnboardModel, states: Array) -> tuple[Array, Array, Array]:
    """Specific energy (J/kg), drag (m/s^2) and L/D of the onboard model at each of the
    (N, 7) states: one program per model structure and flight length."""

    def one(x):
        lift, drag = model.lift_drag_mps2(x)
        return specific_energy_J_kg(x, model.planet), drag, lift / drag

    return jax.vmap(one)(states)


@eqx.filter_jit
def _sensitivities_at_nodes(model: OnboardModel, target: Target, energies: Array, vertical: Array, lift_drag: Array,
                            node_states: Array, dt_s: float, max_steps: int):
    """:func:`_node_sensitivities` of every (M, 7) node state: one program per model
    structure, node count and predictor settings (``dt_s`` and ``max_steps`` are
    static), so that building the law again (another gain, a tuning) does not trace the
    predictor's Jacobians again."""
    return jax.vmap(lambda x: _node_sensitivities(model, target, energies, vertical, lift_drag, x, dt_s, max_steps))(
        node_states)


def reference_tracking(
    problem: EntryProblem,
    target: Target,
    *,
    nodes: int = 200,
    gain: float = 2.0,
    corridor: AbstractCorridor | None = None,
    hold_speed_mps: float = 300.0,
    limits: BankLimits | None = None,
    period_s: float = 2.0,
    dt_s: float = 1.0,
    reference_law: AbstractGuidanceLaw | None = None,
    predictor_dt_s: float = 2.0,
    max_predictor_steps: int = 2000,
) -> ReferenceTracking:
    """Build the tracking law of a nominal problem: fly it with ``reference_law`` (default
    a :class:`PredictorCorrector` to ``target``), tabulate the flight at ``nodes`` energies
    from where the sensed drag reaches 0.05 g to ``hold_speed_mps``, and take the
    sensitivities there (see the module docstring). Runs eagerly, once.

    Args:
        problem: the nominal problem (its models become the onboard model).
        target: the target point and terminal condition.
        nodes: reference nodes (static). The table is linear between them, and its
            interpolation error is a bias of the landing: on Apollo 10 the nominal
            lands 10 km off the target with 30 nodes, 1.7 km with 60 and 0.5 km with 200.
        gain: the overcontrol gain K.
        corridor: the lateral corridor (default :class:`CrossrangeCorridor`).
        hold_speed_mps: below this speed the bank is held, m/s.
        limits, period_s, dt_s: the closed loop of the reference flight.
        reference_law: the law that flies the reference.
        predictor_dt_s, max_predictor_steps: the sensitivity predictor's step (s) and budget.
    """
    model = onboard_model(problem)
    corridor = CrossrangeCorridor() if corridor is None else corridor
    limits = BankLimits() if limits is None else limits
    if reference_law is None:
        reference_law = PredictorCorrector(model=model, target=target, corridor=corridor, hold_speed_mps=hold_speed_mps)
    flight = simulate_guided(problem, reference_law, period_s=period_s, dt_s=dt_s, limits=limits, history=True)
    hist = jax.device_get(flight.history)
    flown = np.isfinite(np.asarray(hist.t_s))
    mass = float(problem.initial_state[6])
    states = np.stack([np.asarray(getattr(hist, name))[flown] for name in
                       ("altitude_m", "longitude_rad", "latitude_rad", "speed_mps", "flight_path_rad", "heading_rad")]
                      + [np.full(int(flown.sum()), mass)], axis=1)
    energy, drag, lift_drag_nominal = (np.asarray(a) for a in _energy_drag_lift_drag(model, jnp.asarray(states)))
    sensing = np.nonzero(drag > 0.05 * 9.80665)[0]
    if sensing.size == 0:
        raise ValueError("the reference flight never senses 0.05 g of drag")
    slow = np.nonzero(states[:, V] < hold_speed_mps)[0]
    first, last = int(sensing[0]), int(slow[0]) if slow.size else len(energy) - 1
    node_e = np.linspace(energy[first], energy[last], nodes)
    order = np.argsort(energy[first:last + 1])
    e_sorted = energy[first:last + 1][order]
    node_states = np.stack([np.interp(node_e, e_sorted, states[first:last + 1, j][order]) for j in range(STATE_SIZE)],
                           axis=1)
    # The commanded magnitude, not the flown bank: a reversal rolls through lift up, which
    # is not a change of the vertical L/D the reference means to fly.
    bank = np.asarray(hist.command_rad)[flown][first:last + 1][order]
    ld = float(np.median(lift_drag_nominal[first:last + 1]))
    vertical = ld * np.cos(np.interp(node_e, e_sorted, np.abs(bank)))
    sens = _sensitivities_at_nodes(model, target, jnp.asarray(node_e), jnp.asarray(vertical), jnp.asarray(ld),
                                   jnp.asarray(node_states), float(predictor_dt_s), int(max_predictor_steps))
    f2, f3, f1, d, h_dot = (np.asarray(a) for a in sens)
    # The reference range is the reference flight's own distance to the target (not the
    # prediction's), so that the nominal flight is tracked with zero correction.
    to_go = np.asarray(model.planet.radius_m * great_circle_angle_rad(node_states[:, LAT], node_states[:, LON],
                                                                       target.latitude_rad, target.longitude_rad))
    return ReferenceTracking(
        model=model, target=target, corridor=corridor, energy_J_kg=node_e, range_m=to_go, drag_mps2=d,
        altitude_rate_mps=h_dot, vertical_lift_drag=vertical, range_per_drag_s2=f2, range_per_altitude_rate_s=f3,
        range_per_vertical_lift_drag_m=f1, gain=gain, hold_speed_mps=hold_speed_mps,
    )
