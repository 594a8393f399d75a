"""The fixed-step batch integrator: its Cartesian state against the spherical equations,
against a tight-tolerance `simulate`, and the lane-streamed batch against the vmapped one.

* The Cartesian vector field (`edla_jax.cartesian`) is checked against the spherical
  equations of `edla_jax.dynamics` through the chain rule: for any state s and its rate
  ds/dt = f(s) from the spherical model, d/dt of the Cartesian image y(s) is the JVP
  dy/ds . f(s). That is an identity, so the tolerance is rounding (1e-9 relative, a
  1000x margin over the ~1e-12 seen); a wrong sign of the Coriolis term (2 w v ~ 1 m/s^2
  against accelerations of ~10 m/s^2), of the bank or of the centrifugal term is off by
  1e-2 or more.
* Both state forms of `simulate_fixed_step` fly the Apollo 10 nominal (rotating Earth,
  USSA 1976, bank schedule, which crosses longitude 180 deg and turns its heading past
  360 deg near the vertical end) with 1 s steps; RK4's error there is ~0.05 m in the
  landing point and ~4e-6 of the peaks (experiments/bench_dispersion.py), so the
  bounds (1 m, 1e-4) are 20x margins, and an O(dt) slip (a wrong event location, a
  stale rate) would be metres and ~1e-3.
* `simulate_fixed_step_lanes` must give the same bits as the vmapped integrator whatever
  the lane count and refill period: it runs the same step on the same values (a single
  lane compiles to scalar code, which rounds differently: 1e-12 there).
"""

import jax

jax.config.update("jax_enable_x64", True)

from pathlib import Path  # noqa: E402

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from edla_jax.dynamics.cartesian import CARTESIAN_MODELS, LON_INDEX, cartesian_vector_field, from_spherical, to_spherical  # noqa: E402
from edla_jax.config import build_problem, load_config  # noqa: E402
from edla_jax.config import parse_dispersion  # noqa: E402
from edla_jax.dispersion import nominal_problem  # noqa: E402
from edla_jax.dynamics import DYNAMICS_MODELS, SpecificForce  # noqa: E402
from edla_jax.simulation.fixed_step import simulate_fixed_step, simulate_fixed_step_lanes  # noqa: E402
from edla_jax.models.planet import planet_preset  # noqa: E402
from edla_jax.simulation import SolverSettings, simulate  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
APOLLO = ROOT / "configs" / "apollo10_dispersion.toml"
SMALL = ROOT / "tests" / "data" / "dispersion_small.toml"
DEG = np.pi / 180.0


def _states(n=12, seed=3):
    """Spherical states spread over altitude, position, speed and angles (not vertical)."""
    rng = np.random.default_rng(seed)
    return np.stack([
        rng.uniform(10e3, 120e3, n),  # h
        rng.uniform(-4.0, 4.0, n),  # lon, beyond +-pi too
        rng.uniform(-1.2, 1.2, n),  # lat
        rng.uniform(200.0, 11e3, n),  # v
        rng.uniform(-1.2, 0.5, n),  # gamma
        rng.uniform(-7.0, 7.0, n),  # psi
        rng.uniform(1e3, 1e4, n),  # m
    ], axis=1)


@pytest.mark.parametrize("model", CARTESIAN_MODELS)
def test_cartesian_vector_field_is_the_spherical_one_by_the_chain_rule(model):
    planet = planet_preset("earth")
    rng = np.random.default_rng(5)
    for s in _states():
        force = SpecificForce(
            tangential_mps2=jnp.asarray(rng.uniform(-60.0, 5.0)),
            normal_mps2=jnp.asarray(rng.uniform(0.0, 30.0)),
            bank_rad=jnp.asarray(rng.uniform(-3.0, 3.0)),
            mass_rate_kg_s=jnp.asarray(rng.uniform(-50.0, 0.0)),
        )
        s = jnp.asarray(s)
        rate = DYNAMICS_MODELS[model](s, force, planet)
        y, dy = jax.jvp(lambda q: from_spherical(q, jnp.asarray(0.0), planet), (s,), (rate,))
        got = cartesian_vector_field(y, s[0], s[3], force, planet, model)
        want = jnp.concatenate([dy[:7], dy[LON_INDEX:]])
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9 * float(jnp.max(jnp.abs(want))))


def test_cartesian_state_converts_back_with_continuous_longitude_and_heading():
    planet = planet_preset("earth")
    for s in _states(seed=11):
        y = from_spherical(jnp.asarray(s), jnp.asarray(7.0), planet)
        # The heading reference one step away (a few degrees) picks the same branch.
        back = np.asarray(to_spherical(y, planet, jnp.asarray(s[5] + 0.05)))
        np.testing.assert_allclose(back[[0, 3, 6]], s[[0, 3, 6]], rtol=1e-12)
        np.testing.assert_allclose(back[[1, 2, 4, 5]], s[[1, 2, 4, 5]], atol=1e-12)
        assert back[7] == 7.0


@pytest.fixture(scope="module")
def apollo_nominal():
    problem = build_problem(load_config(APOLLO))
    tight = SolverSettings(dynamics=problem.settings.dynamics, rtol=1e-11, atol=1e-11, save_dt_s=problem.settings.save_dt_s)
    ref = eqx.filter_jit(simulate)(eqx.tree_at(lambda q: q.settings, problem, tight))
    return problem, ref


# The module's fixed-step flights with a constant step: one program per step and state
# form (both static), so the Cartesian 1 s flight serves two tests.
_fixed_step = eqx.filter_jit(simulate_fixed_step)


@pytest.mark.parametrize("form", ["cartesian", "spherical"])
def test_both_state_forms_land_where_a_tight_simulate_does(apollo_nominal, form):
    problem, ref = apollo_nominal
    r = _fixed_step(problem, 1.0, state_form=form)
    assert int(r.status) == int(ref.status)
    a, b = np.asarray(r.final_state), np.asarray(ref.final_state)
    radius = float(problem.planet.radius_m)
    landing_m = radius * np.hypot((a[1] - b[1]) * np.cos(b[2]), a[2] - b[2])
    assert landing_m < 1.0, landing_m
    assert b[1] > np.pi  # the trajectory crossed longitude 180 deg ...
    assert b[5] > 2 * np.pi  # ... and its heading went round: both must be continuous
    assert abs(a[0] - b[0]) < 1.0 and abs(a[5] - b[5]) < 1e-3
    for name in ("peak_heat_rate_W_m2", "peak_load_factor_g", "peak_dynamic_pressure_Pa", "heat_load_J_m2"):
        assert abs(float(getattr(r, name) / getattr(ref, name)) - 1.0) < 1e-4, name


def test_a_traced_step_flies_what_a_static_step_flies(apollo_nominal):
    """The step as an argument of the program (vmapped here over two steps, as the step
    selection's one program serves every candidate) flies what the step as a constant
    does: the same step count and end time, and the same landing and peaks to rounding.
    The two programs are compiled apart (XLA may fold and contract the step's arithmetic
    differently: ulps per operation, which the 510 steps of the flight could grow to
    ~1e-12 relative); a wrong step or step count would be off by the difference of the
    integrator's errors at the two steps, a tenth of a metre in the landing (near 1e-8 of the
    longitude, hundreds of times the bound). The constant step is the 1 s of the Cartesian flight
    above, whose program this test shares."""
    problem, _ = apollo_nominal
    static = _fixed_step(problem, 1.0, state_form="cartesian")
    traced = eqx.filter_jit(lambda q, dts: jax.vmap(lambda dt: simulate_fixed_step(q, dt, state_form="cartesian"))(dts))(
        problem, jnp.asarray([2.0, 1.0]))
    assert int(traced.status[1]) == int(static.status)
    assert float(traced.t_final_s[1]) == pytest.approx(float(static.t_final_s), rel=1e-12)
    np.testing.assert_allclose(np.asarray(traced.final_state)[1], np.asarray(static.final_state), rtol=1e-11, atol=0.0)
    for name in ("peak_heat_rate_W_m2", "peak_load_factor_g", "peak_dynamic_pressure_Pa", "heat_load_J_m2"):
        assert float(getattr(traced, name)[1]) == pytest.approx(float(getattr(static, name)), rel=1e-11), name
    # The other step is another flight: its landing differs by the integrators' errors.
    radius = float(problem.planet.radius_m)
    a, b = np.asarray(traced.final_state)
    assert 1e-3 < radius * np.hypot((a[1] - b[1]) * np.cos(b[2]), a[2] - b[2]) < 1e4


@pytest.mark.slow  # the lanes' layout; the dispersion tests fly the default lanes
def test_lane_streamed_batch_is_bit_identical_to_the_vmapped_one():
    cfg = load_config(SMALL)
    _, model = parse_dispersion(cfg)
    problem = nominal_problem(build_problem(cfg), model)
    inputs = model.sample_batch(jnp.arange(13))
    levels = jnp.linspace(2e3, 9e3, 4)
    vmapped = jax.jit(jax.vmap(lambda x: simulate_fixed_step(model.apply(problem, x), 4.0, levels)))(inputs)
    # One lane compiles to scalar code, whose rounding differs from the vector loops'
    # (~1e-14 relative): equal to 1e-12 there, bit for bit otherwise.
    for lanes, every in ((4, 3), (13, 8), (1, 5)):
        streamed = jax.jit(
            lambda x, lanes=lanes, every=every: simulate_fixed_step_lanes(
                lambda q: model.apply(problem, q), x, 4.0, levels, lanes=lanes, refill_every=every
            )
        )(inputs)
        for (path, a), b in zip(jax.tree_util.tree_leaves_with_path(streamed), jax.tree_util.tree_leaves(vmapped)):
            msg = f"lanes {lanes}: {jax.tree_util.keystr(path)}"
            if lanes == 1:
                np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-9, err_msg=msg)
            else:
                np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=msg)
