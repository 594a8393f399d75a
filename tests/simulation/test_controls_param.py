"""Control parameterisations: cubic Hermite schedules, normalised time with a free final
time, bounds by construction (squash) and by projection, config keys."""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from helpers import central_difference
import pytest

from edla_jax.config import ConfigError, parse_config, read_toml
from edla_jax.simulation.controls import Schedule

ROOT = Path(__file__).resolve().parents[2]
DEG = np.pi / 180.0


def test_cubic_passes_through_the_nodes_and_reproduces_a_line():
    nodes = jnp.asarray([0.3, -0.2, 0.5, 0.1, 0.4])
    s = Schedule(nodes, 0.0, 100.0, interpolation="cubic")
    at_nodes = jax.jit(jax.vmap(s))(jnp.linspace(0.0, 100.0, 5))
    np.testing.assert_allclose(at_nodes, nodes, atol=1e-15)
    # Centred (and one-sided end) differences of a line are its slope: the Hermite cubic
    # is then the line itself, everywhere in the span.
    line = Schedule(0.1 + 0.05 * jnp.arange(6.0), 0.0, 50.0, interpolation="cubic")
    t = jnp.linspace(0.0, 50.0, 101)
    np.testing.assert_allclose(jax.jit(jax.vmap(line))(t), 0.1 + 0.05 * t / 10.0, atol=1e-14)


def test_cubic_is_continuously_differentiable_at_interior_nodes():
    s = Schedule(jnp.asarray([0.3, -0.2, 0.5, 0.1, 0.4]), 0.0, 100.0, interpolation="cubic")
    ds = jax.grad(s)
    for node in (25.0, 50.0, 75.0):
        left, right = float(ds(node - 1e-9)), float(ds(node + 1e-9))
        # Piecewise-linear would jump by O(0.01 rad/s) here; C1 leaves ~1e-9 * curvature.
        assert abs(left - right) < 1e-9 * 10 + 1e-12, (node, left, right)
    linear = Schedule(jnp.asarray([0.3, -0.2, 0.5, 0.1, 0.4]), 0.0, 100.0)
    jump = float(jax.grad(linear)(50.0 + 1e-9) - jax.grad(linear)(50.0 - 1e-9))
    assert abs(jump) > 1e-3  # the linear schedule does have a kink there


@jax.jit
def flown(schedule, s):
    return jax.vmap(schedule)(s)


@pytest.mark.parametrize("interpolation", ["linear", "cubic"])
def test_flown_control_never_leaves_the_bounds(interpolation):
    rng = np.random.default_rng(3)
    lower, upper = -1.0 * DEG, 90.0 * DEG
    for _ in range(20):
        nodes = jnp.asarray(rng.uniform(-2.0, 3.0, 8))  # far outside the bounds too
        s = Schedule(nodes, 0.0, 1.0, lower, upper, interpolation=interpolation)
        u = flown(s, jnp.linspace(-0.1, 1.1, 600))
        assert float(u.min()) >= lower and float(u.max()) <= upper


def test_normalised_time_schedule_scales_with_the_final_time():
    nodes = jnp.asarray([0.2, 0.7, 0.4, 0.9])
    tau = jnp.linspace(0.0, 1.0, 37)
    a = jax.vmap(Schedule(nodes, 0.0, 1500.0, interpolation="cubic"))(1500.0 * tau)
    b = jax.vmap(Schedule(nodes, 0.0, 2200.0, interpolation="cubic"))(2200.0 * tau)
    np.testing.assert_allclose(a, b, atol=1e-14)


def test_derivative_with_respect_to_the_final_time_matches_central_differences():
    nodes = jnp.asarray([0.2, 0.7, 0.4, 0.9])

    def value(t_final):
        return Schedule(nodes, 0.0, t_final, interpolation="cubic")(700.0)

    h = 1e-3
    fd = central_difference(value, 2000.0, h)
    # Central difference of a cubic in t/t_f: error O(h^2 u''') ~ 1e-13 here.
    np.testing.assert_allclose(jax.grad(value)(2000.0), fd, rtol=1e-7, atol=1e-12)


def _shuttle_dict():
    return read_toml(ROOT / "configs" / "shuttle_crossrange.toml")


def test_config_builds_cubic_schedules_in_normalised_time():
    from edla_jax.config import build_controls

    cfg = parse_config(_shuttle_dict(), "shuttle.toml")
    controls = build_controls(cfg)
    assert controls.alpha.interpolation == "cubic" and controls.bank.interpolation == "cubic"
    assert float(controls.bank.start) == 0.0 and float(controls.bank.end) == 2000.0
    assert cfg.controls.optimise_final_time


@pytest.mark.parametrize(
    "edit, key",
    [
        (lambda d: d["controls"].update(independent="energy", span=[-3e7, -6e7]), "controls.optimise_final_time"),
        (lambda d: d["controls"].update(span=[10.0, 2000.0]), "controls.span"),
        (lambda d: d["controls"].update(interpolation="spline"), "controls.interpolation"),
        (lambda d: d["controls"]["bank_deg"].update(values=[]), "controls.bank_deg.values"),
    ],
)
def test_bad_control_keys_are_one_line_config_errors(edit, key):
    data = _shuttle_dict()
    edit(data)
    with pytest.raises(ConfigError) as err:
        parse_config(data, "shuttle.toml")
    assert key in str(err.value) and "\n" not in str(err.value)
