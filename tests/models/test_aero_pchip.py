"""The aero tables' default, shape-preserving interpolation (PCHIP), against SciPy's
independent ``PchipInterpolator``, with the property that makes it the default: between
breakpoints a coefficient never leaves the range of the data around it."""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import CONFIGS
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.interpolate import PchipInterpolator

from edla_jax.config import ConfigError, read_toml
from edla_jax.config.ascent import parse_ascent_config
from edla_jax.models.aero import TableAero, pchip

DEG = math.pi / 180.0

#: configs/saturn_v.toml's drag table: flat subsonic, then the transonic rise.
SATURN_MACH = np.array([0.0, 0.8, 1.0, 1.2, 1.5, 2.0, 3.0, 5.0, 10.0])
SATURN_CD = np.array([0.30, 0.35, 0.55, 0.60, 0.50, 0.40, 0.30, 0.25, 0.22])


def drag_table(mach, cd, interpolation="pchip"):
    return TableAero([0.0], mach, np.zeros((1, len(mach))), np.asarray(cd)[None, :], interpolation=interpolation)


# The tables are evaluated by one compiled program per table shape and interpolation,
# with the query points padded to BATCH: called eagerly, every operation of the
# interpolation compiles again for each new query shape.
BATCH = 512


@eqx.filter_jit
def _coefficients(model, alpha_rad, mach):
    return jnp.stack(model(alpha_rad, mach))


def coefficients(model, alpha_rad, mach):
    """``model(alpha_rad, mach)`` as NumPy arrays (CL, CD), by the shared program."""
    alpha_rad, mach = np.broadcast_arrays(np.asarray(alpha_rad, dtype=float), np.asarray(mach, dtype=float))
    shape, a, m = alpha_rad.shape, alpha_rad.ravel(), mach.ravel()
    assert a.size <= BATCH
    cl, cd = np.asarray(_coefficients(model, *(jnp.asarray(np.concatenate([x, np.full(BATCH - x.size, x[0])]))
                                                for x in (a, m))))
    return cl[: a.size].reshape(shape), cd[: a.size].reshape(shape)


def test_a_one_dimensional_table_is_scipys_pchip():
    # Two implementations of the same interpolant (Fritsch-Butland tangents, SciPy's end
    # slopes): they agree to round-off.
    q = np.linspace(SATURN_MACH[0], SATURN_MACH[-1], 501)
    _, cd = coefficients(drag_table(SATURN_MACH, SATURN_CD), 0.0, q)
    np.testing.assert_allclose(cd, PchipInterpolator(SATURN_MACH, SATURN_CD)(q), rtol=0, atol=1e-13)


def test_a_two_dimensional_table_is_pchip_along_mach_then_alpha():
    rng = np.random.default_rng(3)
    alpha = np.array([0.0, 4.0, 10.0, 18.0, 30.0])
    mach = np.array([0.3, 0.9, 1.1, 2.0, 4.5, 9.0])
    lift, drag = rng.uniform(-1, 1, (5, 6)), rng.uniform(0.1, 2, (5, 6))
    aero = TableAero(alpha, mach, lift, drag)
    aq, mq = rng.uniform(0.0, 30.0, 50), rng.uniform(0.3, 9.0, 50)
    cl, cd = coefficients(aero, aq * DEG, mq)
    for values, got in ((lift, cl), (drag, cd)):
        rows = PchipInterpolator(mach, values, axis=1)(mq)  # (n_alpha, q)
        expected = [PchipInterpolator(alpha, rows[:, k])(aq[k]) for k in range(aq.size)]
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)


def test_the_saturn_v_drag_no_longer_dips_below_its_subsonic_values():
    # The finite-difference Hermite tangent at Mach 0.8 sees the transonic rise and the
    # cubic dips to 0.175 at Mach 0.4, below both neighbours (0.30, 0.35); PCHIP stays
    # between them and rises monotonically.
    _, hermite = coefficients(drag_table(SATURN_MACH, SATURN_CD, "hermite"), 0.0, 0.4)
    _, shape_preserving = coefficients(drag_table(SATURN_MACH, SATURN_CD), 0.0, 0.4)
    assert float(hermite) == pytest.approx(0.175, abs=1e-9)
    assert 0.30 < float(shape_preserving) < 0.35
    _, subsonic = coefficients(drag_table(SATURN_MACH, SATURN_CD), 0.0, np.linspace(0.0, 0.8, 81))
    assert np.all(np.diff(np.asarray(subsonic)) >= 0.0)


_grid = st.lists(st.floats(0.05, 5.0), min_size=1, max_size=7).map(lambda h: np.cumsum([0.0] + h))


@settings(max_examples=25, deadline=None)
@given(alpha=_grid, mach=_grid, seed=st.integers(0, 2**32 - 1), data=st.data())
@pytest.mark.slow  # 25 random table shapes, each compiled; the default suite compares the tables with SciPy's PCHIP
def test_a_coefficient_never_leaves_the_range_of_its_cell(alpha, mach, seed, data):
    """Any table (not only monotone ones), any point: within the four corners of its
    cell, and monotone along a row whose data are."""
    rng = np.random.default_rng(seed)
    drag = rng.uniform(-3.0, 3.0, (alpha.size, mach.size))
    drag[0] = np.sort(drag[0])  # one monotone row
    aero = TableAero(alpha, mach, np.zeros_like(drag), drag)
    a = data.draw(st.floats(float(alpha[0]), float(alpha[-1])))
    m = data.draw(st.floats(float(mach[0]), float(mach[-1])))
    _, cd = aero(a * DEG, m)
    i = min(np.searchsorted(alpha, a, side="right") - 1, max(alpha.size - 2, 0))
    j = min(np.searchsorted(mach, m, side="right") - 1, max(mach.size - 2, 0))
    corners = drag[i:i + 2, j:j + 2]
    slack = 1e-12 * (1.0 + np.abs(corners).max())
    assert corners.min() - slack <= float(cd) <= corners.max() + slack, (float(cd), corners)
    q = np.linspace(mach[0], mach[-1], 64)
    _, row = aero(jnp.full(q.shape, alpha[0] * DEG), q)
    assert np.all(np.diff(np.asarray(row)) >= -slack)


def test_pchip_is_c1_and_its_table_derivatives_are_finite_on_flat_data():
    # Flat stretches make PCHIP's harmonic-mean tangents 0/0-prone: values, slopes and
    # derivatives with respect to the data stay finite, and the slope is continuous
    # across every node.
    x = jnp.asarray([0.0, 1.0, 2.0, 3.0, 4.0])
    y = jnp.asarray([1.0, 1.0, 1.0, 2.0, 2.0])
    # Each compiled once, over all its points.
    slope = jax.jit(jax.vmap(jax.grad(lambda q: pchip(x, y, q[None])[0])))
    data = jax.jit(jax.vmap(jax.grad(lambda v, q: pchip(x, v, q[None])[0]), in_axes=(None, 0)))
    nodes = np.array([1.0, 2.0, 3.0])
    left, right = np.asarray(slope(jnp.asarray(nodes - 1e-9))), np.asarray(slope(jnp.asarray(nodes + 1e-9)))
    assert np.all(np.abs(left - right) < 1e-6), (left, right)
    points = np.array([0.5, 1.0, 2.5, 3.0, 3.5])
    for q, grads in zip(points, np.asarray(data(y, jnp.asarray(points)))):
        assert np.all(np.isfinite(grads)), (q, grads)
        np.testing.assert_allclose(np.sum(grads), 1.0, rtol=1e-12)


def test_the_config_names_the_interpolation_and_refuses_an_unknown_one():
    raw = read_toml(CONFIGS / "saturn_v.toml")
    assert parse_ascent_config(raw, source="saturn_v.toml").aero.interpolation == "pchip"
    raw["vehicle"]["aero"]["interpolation"] = "hermite"
    assert parse_ascent_config(raw, source="saturn_v.toml").aero.interpolation == "hermite"
    raw["vehicle"]["aero"]["interpolation"] = "akima"
    with pytest.raises(ConfigError, match=r"vehicle\.aero\.interpolation") as err:
        parse_ascent_config(raw, source="saturn_v.toml")
    assert "\n" not in str(err.value)
