"""Aerodynamic coefficient models: Shuttle polynomial, table interpolation (the default
shape-preserving PCHIP and the finite-difference Hermite cubic)."""

import jax

jax.config.update("jax_enable_x64", True)

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from edla_jax.models.aero import ConstantAero, PolynomialAero, TableAero  # noqa: E402

DEG = np.pi / 180.0

# Stardust CD vs Mach (shared/problems/capsule_entries.md).
STARDUST_MACH = np.array([10.5, 12.2, 17.1, 24.7, 35.4, 40.0, 42.7])
STARDUST_CD = np.array([1.515, 1.4992, 1.4939, 1.4816, 1.4828, 1.4959, 1.464])

# A non-uniform 2-D grid for the generic tests.
ALPHA_NODES = np.array([0.0, 5.0, 12.0, 20.0, 30.0, 45.0])
MACH_NODES = np.array([0.5, 1.2, 2.0, 3.5, 6.0, 10.0, 25.0])


def stardust():
    return TableAero(
        alpha_deg=[0.0],
        mach=STARDUST_MACH,
        lift=np.zeros((1, STARDUST_MACH.size)),
        drag=STARDUST_CD[None, :],
    )


def random_table(seed=0, interpolation="pchip"):
    rng = np.random.default_rng(seed)
    shape = (ALPHA_NODES.size, MACH_NODES.size)
    return TableAero(ALPHA_NODES, MACH_NODES, rng.uniform(-1, 1, shape), rng.uniform(0.1, 2, shape),
                     interpolation=interpolation)


def central_difference(f, x, step):
    return (f(x + step) - f(x - step)) / (2 * step)


# The tables are evaluated through compiled programs shared by the tests, with the query
# points padded to a multiple of BATCH: one program per table shape and interpolation.
# Called eagerly, every operation of the interpolation (interpax's PCHIP above all)
# compiles again for each new query shape, and that compiling is what such a test costs.
BATCH = 256


@eqx.filter_jit
def _coefficients(model, alpha_rad, mach):
    return jnp.stack(model(alpha_rad, mach), axis=-1)


@eqx.filter_jit
def _slopes(model, alpha_rad, mach):
    # Reverse mode, as jax.grad: d(CL, CD)/d(alpha_rad, Mach), shape (q, 2, 2).
    jacobian = jax.jacrev(lambda a, m: jnp.stack(model(a, m)), argnums=(0, 1))
    return jnp.stack(jax.vmap(jacobian)(alpha_rad, mach), axis=-1)


def _batched(program, model, alpha_rad, mach):
    alpha_rad, mach = np.broadcast_arrays(np.asarray(alpha_rad, dtype=float), np.asarray(mach, dtype=float))
    shape, a, m = alpha_rad.shape, alpha_rad.ravel(), mach.ravel()
    size = -(-a.size // BATCH) * BATCH
    out = program(model, *(jnp.asarray(np.concatenate([x, np.full(size - x.size, x[0])])) for x in (a, m)))
    return np.asarray(out)[: a.size].reshape(shape + out.shape[1:])


def coefficients(model, alpha_rad, mach):
    """``model(alpha_rad, mach)`` as NumPy arrays (CL, CD), by the shared program."""
    both = _batched(_coefficients, model, alpha_rad, mach)
    return both[..., 0], both[..., 1]


def slopes(model, alpha_rad, mach):
    """``[..., k, j]``: d(CL, CD)[k] / d(alpha_rad, Mach)[j], by the shared program."""
    return _batched(_slopes, model, alpha_rad, mach)


@eqx.filter_jit
def data_gradient(model, alpha_rad, mach, weights):
    """The gradient with respect to the model's arrays of ``weights @ (CL, CD)`` at a point."""
    return eqx.filter_grad(lambda m: jnp.dot(weights, jnp.stack(m(alpha_rad, mach))))(model)


# ---------------------------------------------------------------- constant / polynomial


def test_constant_broadcasts():
    aero = ConstantAero(0.40815, 1.2569)
    cl, cd = aero(jnp.zeros(3), 25.0)
    assert cl.shape == cd.shape == (3,)
    np.testing.assert_allclose(cl, 0.40815)
    np.testing.assert_allclose(cd, 1.2569)


def test_polynomial_reproduces_shuttle():
    shuttle = PolynomialAero([-0.20704, 0.029244], [0.07854, -0.61592e-2, 0.621408e-3])
    # By hand: CL = a0 + a1 alpha, CD = b0 + b1 alpha + b2 alpha^2 (alpha in degrees).
    # alpha = 0: CL = -0.20704, CD = 0.07854
    # alpha = 30: CL = -0.20704 + 0.87732 = 0.67028;
    #             CD = 0.07854 - 0.184776 + 0.5592672 = 0.4530312
    # alpha = 40: CL = -0.20704 + 1.16976 = 0.96272;
    #             CD = 0.07854 - 0.246368 + 0.9942528 = 0.8264248
    alpha_deg = np.array([0.0, 30.0, 40.0])
    cl, cd = shuttle(alpha_deg * DEG, 5.0)
    np.testing.assert_allclose(cl, [-0.20704, 0.67028, 0.96272], rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(cd, [0.07854, 0.4530312, 0.8264248], rtol=1e-13)
    # Independent of Mach.
    cl2, cd2 = shuttle(alpha_deg * DEG, 20.0)
    np.testing.assert_array_equal(cl, cl2)
    np.testing.assert_array_equal(cd, cd2)


# ---------------------------------------------------------------- table: values


def test_table_reproduces_nodes():
    aero = random_table()
    a, m = np.meshgrid(ALPHA_NODES, MACH_NODES, indexing="ij")
    cl, cd = coefficients(aero, a * DEG, m)
    np.testing.assert_allclose(cl, aero.lift, rtol=0, atol=1e-13)
    np.testing.assert_allclose(cd, aero.drag, rtol=0, atol=1e-13)


def test_stardust_1d_reproduces_nodes_and_ignores_alpha():
    aero = stardust()
    for alpha in (0.0, 0.3, -1.0):
        cl, cd = coefficients(aero, alpha, STARDUST_MACH)
        np.testing.assert_allclose(cd, STARDUST_CD, rtol=0, atol=1e-14)
        np.testing.assert_array_equal(cl, 0.0)


def test_table_exact_for_biquadratic():
    # The tangents are the slopes of the parabola through three neighbouring nodes, so
    # they are exact for quadratics and the Hermite cubic then reproduces a quadratic
    # exactly; the tensor product reproduces span{alpha^i M^j, i, j <= 2}. Only
    # round-off remains (1e-12 on values of order 1).
    def f(a, m):
        return 1 + 0.1 * a - 0.002 * a**2 + 0.05 * m - 0.003 * m**2 + 0.001 * a * m - 1e-5 * a**2 * m**2

    a, m = np.meshgrid(ALPHA_NODES, MACH_NODES, indexing="ij")
    aero = TableAero(ALPHA_NODES, MACH_NODES, f(a, m), 2 * f(a, m), interpolation="hermite")
    rng = np.random.default_rng(1)
    aq = rng.uniform(ALPHA_NODES[0], ALPHA_NODES[-1], 200)
    mq = rng.uniform(MACH_NODES[0], MACH_NODES[-1], 200)
    cl, cd = coefficients(aero, aq * DEG, mq)
    np.testing.assert_allclose(cl, f(aq, mq), rtol=0, atol=1e-11)
    np.testing.assert_allclose(cd, 2 * f(aq, mq), rtol=0, atol=1e-11)


def test_table_cubic_in_mach_within_bound():
    # For f = M^3 the Hermite cubic with exact tangents would be exact, so the error
    # comes only from the tangents. The three-point slope misses f by the cubic
    # (x - x_{i-1})(x - x_i)(x - x_{i+1}) (f'''/6 = 1), whose slope at x_i is
    # e_i = -h_{i-1} h_i (interior) and h_0 (h_0 + h_1) at the ends; the error on an
    # interval is h (h10(t) e_i + h11(t) e_{i+1}) with |h10|, |h11| <= 4/27.
    x = MACH_NODES
    h = np.diff(x)
    e = np.empty_like(x)
    e[1:-1] = h[:-1] * h[1:]
    e[0] = h[0] * (h[0] + h[1])
    e[-1] = h[-1] * (h[-1] + h[-2])
    aero = TableAero([0.0], x, x[None, :] ** 3, x[None, :] ** 3, interpolation="hermite")
    mq = np.stack([np.linspace(x[i], x[i + 1], 41) for i in range(x.size - 1)])
    _, cd = coefficients(aero, 0.0, mq)
    for i in range(x.size - 1):
        bound = 4.0 / 27.0 * h[i] * (e[i] + e[i + 1])
        err = np.abs(cd[i] - mq[i] ** 3)
        assert np.all(err <= bound * (1 + 1e-12) + 1e-9), (i, err.max(), bound)
    # And the error is not zero (the test would be vacuous otherwise).
    _, cd = coefficients(aero, 0.0, 0.5 * (x[3] + x[4]))
    assert abs(float(cd) - (0.5 * (x[3] + x[4])) ** 3) > 1e-6


def test_table_holds_edge_values_outside():
    aero = random_table()
    lo_a, hi_a = ALPHA_NODES[0] - 10, ALPHA_NODES[-1] + 10
    lo_m, hi_m = MACH_NODES[0] - 0.4, MACH_NODES[-1] + 30
    cl, cd = coefficients(aero, np.array([lo_a, hi_a, lo_a, hi_a]) * DEG, np.array([lo_m, lo_m, hi_m, hi_m]))
    np.testing.assert_allclose(cl, aero.lift[[0, -1, 0, -1], [0, 0, -1, -1]], atol=1e-14)
    np.testing.assert_allclose(cd, aero.drag[[0, -1, 0, -1], [0, 0, -1, -1]], atol=1e-14)
    # Held in one variable, interpolated in the other.
    m_mid = 4.2
    (cl_out, cl_edge), _ = coefficients(aero, np.array([hi_a, ALPHA_NODES[-1]]) * DEG, m_mid)
    np.testing.assert_allclose(cl_out, cl_edge, atol=1e-14)
    # Stardust outside its Mach range.
    _, cd = coefficients(stardust(), 0.0, np.array([1.0, 5.0, 50.0, 80.0]))
    np.testing.assert_allclose(cd, [1.515, 1.515, 1.464, 1.464], atol=1e-14)
    # Zero slope outside.
    dcd_dm = slopes(stardust(), 0.0, np.array([50.0, 5.0]))[:, 1, 1]
    assert dcd_dm[0] == 0.0 and dcd_dm[1] == 0.0


# ---------------------------------------------------------------- table: smoothness


def test_table_is_c1_across_breakpoints():
    # The slope just left and just right of every interior node agrees (C1), while the
    # interpolant is only piecewise cubic (the slope changes at rate f'' ~ O(1), so
    # over 2e-8 it moves by ~1e-8: tolerance 1e-6 of the slope scale).
    aero = stardust()
    eps, d = 1e-8, 1e-5
    scale = np.max(np.abs(np.diff(STARDUST_CD) / np.diff(STARDUST_MACH)))
    interior = STARDUST_MACH[1:-1]
    dcd = slopes(aero, 0.0, np.stack([interior - eps, interior + eps]))[..., 1, 1]
    # The same from one-sided finite differences of values alone.
    _, f = coefficients(aero, 0.0, np.stack([interior - d, interior, interior + d]))
    for i, xi in enumerate(interior):
        left, right = dcd[0, i], dcd[1, i]
        assert abs(left - right) <= 1e-6 * scale, (xi, left, right)
        fd_left = (f[1, i] - f[0, i]) / d
        fd_right = (f[2, i] - f[1, i]) / d
        assert abs(fd_left - fd_right) <= 1e-3 * scale, (xi, fd_left, fd_right)
    # 2-D: across alpha nodes too (slopes per degree).
    interior = ALPHA_NODES[1:-1]
    dcl_da = DEG * slopes(random_table(), np.stack([interior - eps, interior + eps]) * DEG, 4.2)[..., 0, 0]
    for i, ai in enumerate(interior):
        left, right = dcl_da[0, i], dcl_da[1, i]
        assert abs(left - right) <= 1e-6 * max(1.0, abs(left)), (ai, left, right)


# ---------------------------------------------------------------- table: gradients


# Off the nodes the interpolant is a smooth cubic and a central difference with step
# 1e-7 rad / 1e-6 has truncation error ~1e-12. The Hermite case sits ON an alpha node
# (12 deg) and a Mach node (2.0): there f'' jumps, so the central difference picks up
# an O(step * jump) error (~3e-6 relative at step 1e-7): use step 1e-9 there
# (round-off 1e-16/1e-9 ~ 1e-7, still within rtol 1e-6). PCHIP's f'' jumps by far more
# at a node of random data (its tangents are not those of a smooth curve): its slope
# across the nodes is checked by test_table_is_c1_across_breakpoints instead.
@pytest.mark.parametrize(
    "alpha_deg,mach,step,interpolation",
    [(7.3, 2.7, 1e-7, "pchip"), (22.0, 11.0, 1e-7, "pchip"), (44.0, 0.8, 1e-7, "pchip"),
     (7.3, 2.7, 1e-7, "hermite"), (22.0, 11.0, 1e-7, "hermite"), (12.0, 2.0, 1e-9, "hermite")],
)
def test_table_grad_inputs_match_finite_differences(alpha_deg, mach, step, interpolation):
    aero = random_table(interpolation=interpolation)
    a = alpha_deg * DEG
    exact = slopes(aero, a, mach)
    for k in (0, 1):
        f_a = lambda a: coefficients(aero, a, mach)[k]  # noqa: E731
        f_m = lambda m: coefficients(aero, a, m)[k]  # noqa: E731
        np.testing.assert_allclose(exact[k, 0], central_difference(f_a, a, step), rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(exact[k, 1], central_difference(f_m, mach, 10 * step), rtol=1e-6, atol=1e-9)


def test_table_grad_data_matches_finite_differences():
    aero = random_table()
    alpha, mach = 17.0 * DEG, 5.1

    def objective(model):
        cl, cd = coefficients(model, alpha, mach)
        return cl + 3.0 * cd

    grads = data_gradient(aero, jnp.asarray(alpha), jnp.asarray(mach), jnp.array([1.0, 3.0]))
    for name, step in (("lift", 1e-6), ("drag", 1e-6), ("alpha_deg", 1e-6), ("mach", 1e-6)):
        table = np.asarray(getattr(aero, name))
        fd = np.zeros_like(table)
        for idx in np.ndindex(table.shape):
            def shifted(delta, idx=idx):
                arr = table.copy()
                arr[idx] += delta
                return objective(eqx.tree_at(lambda m: getattr(m, name), aero, jnp.asarray(arr)))

            fd[idx] = (shifted(step) - shifted(-step)) / (2 * step)
        np.testing.assert_allclose(getattr(grads, name), fd, rtol=1e-6, atol=1e-9, err_msg=name)
    # The value is local in the table: only the 4x4 neighbourhood of nodes matters.
    assert np.count_nonzero(np.asarray(grads.lift)) <= 16


def test_stardust_grad_data_and_mach():
    aero = stardust()
    mach = 20.0
    grads = data_gradient(aero, jnp.asarray(0.0), jnp.asarray(mach), jnp.array([0.0, 1.0]))
    # A constant added to the table is added to the value (both interpolants reproduce
    # constants, PCHIP's tangents depend on differences only): the weights sum to one.
    np.testing.assert_allclose(np.sum(grads.drag), 1.0, rtol=1e-12)
    f = lambda m: coefficients(aero, 0.0, m)[1]  # noqa: E731
    np.testing.assert_allclose(slopes(aero, 0.0, mach)[1, 1], central_difference(f, mach, 1e-6), rtol=1e-6)


def test_table_vmap_and_jit():
    aero = random_table()
    alphas = jnp.linspace(-5.0, 50.0, 17) * DEG
    machs = jnp.linspace(0.1, 30.0, 17)
    # vmap under jit: the batching rules are the same as eagerly, compiled once.
    cl_v, cd_v = jax.jit(jax.vmap(aero))(alphas, machs)
    cl_b, cd_b = eqx.filter_jit(aero)(alphas, machs)
    scalar = eqx.filter_jit(lambda a, m: aero(a, m))
    for i in range(alphas.size):
        cl_i, cd_i = scalar(alphas[i], machs[i])
        np.testing.assert_allclose(cl_v[i], cl_i, rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(cd_b[i], cd_i, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(cl_v, cl_b, rtol=1e-14, atol=1e-15)
    # vmap over a batch of models (e.g. dispersed tables).
    tables = jax.vmap(lambda s: eqx.tree_at(lambda m: m.drag, aero, aero.drag * s))(jnp.array([1.0, 1.1]))
    _, cd = jax.jit(jax.vmap(lambda m: m(0.2, 3.0)))(tables)
    np.testing.assert_allclose(cd[1], 1.1 * cd[0], rtol=1e-13)


# ---------------------------------------------------------------- table: validation


def test_table_validation():
    with pytest.raises(ValueError, match="shape"):
        TableAero([0.0, 10.0], [1.0, 2.0, 3.0], np.zeros((3, 2)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="increasing"):
        TableAero([0.0, 10.0], [1.0, 3.0, 2.0], np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="increasing"):
        TableAero([0.0, 0.0], [1.0], np.zeros((2, 1)), np.zeros((2, 1)))
    with pytest.raises(ValueError):
        PolynomialAero([], [1.0])
    with pytest.raises(ValueError, match="interpolation"):
        TableAero([0.0], [1.0, 2.0], np.zeros((1, 2)), np.zeros((1, 2)), interpolation="akima")
