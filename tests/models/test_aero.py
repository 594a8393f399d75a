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
    cl, cd = aero(a * DEG, m)
    np.testing.assert_allclose(cl, aero.lift, rtol=0, atol=1e-13)
    np.testing.assert_allclose(cd, aero.drag, rtol=0, atol=1e-13)


def test_stardust_1d_reproduces_nodes_and_ignores_alpha():
    aero = stardust()
    for alpha in (0.0, 0.3, -1.0):
        cl, cd = aero(alpha, STARDUST_MACH)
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
    cl, cd = aero(aq * DEG, mq)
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
    for i in range(x.size - 1):
        mq = np.linspace(x[i], x[i + 1], 41)
        bound = 4.0 / 27.0 * h[i] * (e[i] + e[i + 1])
        _, cd = aero(0.0, mq)
        err = np.abs(np.asarray(cd) - mq**3)
        assert np.all(err <= bound * (1 + 1e-12) + 1e-9), (i, err.max(), bound)
    # And the error is not zero (the test would be vacuous otherwise).
    _, cd = aero(0.0, 0.5 * (x[3] + x[4]))
    assert abs(float(cd) - (0.5 * (x[3] + x[4])) ** 3) > 1e-6


def test_table_holds_edge_values_outside():
    aero = random_table()
    lo_a, hi_a = ALPHA_NODES[0] - 10, ALPHA_NODES[-1] + 10
    lo_m, hi_m = MACH_NODES[0] - 0.4, MACH_NODES[-1] + 30
    cl, cd = aero(jnp.array([lo_a, hi_a, lo_a, hi_a]) * DEG, jnp.array([lo_m, lo_m, hi_m, hi_m]))
    np.testing.assert_allclose(cl, aero.lift[[0, -1, 0, -1], [0, 0, -1, -1]], atol=1e-14)
    np.testing.assert_allclose(cd, aero.drag[[0, -1, 0, -1], [0, 0, -1, -1]], atol=1e-14)
    # Held in one variable, interpolated in the other.
    m_mid = 4.2
    cl_out, _ = aero(hi_a * DEG, m_mid)
    cl_edge, _ = aero(ALPHA_NODES[-1] * DEG, m_mid)
    np.testing.assert_allclose(cl_out, cl_edge, atol=1e-14)
    # Stardust outside its Mach range.
    _, cd = stardust()(0.0, jnp.array([1.0, 5.0, 50.0, 80.0]))
    np.testing.assert_allclose(cd, [1.515, 1.515, 1.464, 1.464], atol=1e-14)
    # Zero slope outside.
    g = jax.grad(lambda m: stardust()(0.0, m)[1])
    assert float(g(50.0)) == 0.0 and float(g(5.0)) == 0.0


# ---------------------------------------------------------------- table: smoothness


def test_table_is_c1_across_breakpoints():
    # The slope just left and just right of every interior node agrees (C1), while the
    # interpolant is only piecewise cubic (the slope changes at rate f'' ~ O(1), so
    # over 2e-8 it moves by ~1e-8: tolerance 1e-6 of the slope scale).
    aero = stardust()
    dcd = jax.grad(lambda m: aero(0.0, m)[1])
    eps = 1e-8
    scale = np.max(np.abs(np.diff(STARDUST_CD) / np.diff(STARDUST_MACH)))
    for xi in STARDUST_MACH[1:-1]:
        left, right = float(dcd(xi - eps)), float(dcd(xi + eps))
        assert abs(left - right) <= 1e-6 * scale, (xi, left, right)
        # The same from one-sided finite differences of values alone.
        d = 1e-5
        f = lambda m: float(aero(0.0, m)[1])  # noqa: E731
        fd_left = (f(xi) - f(xi - d)) / d
        fd_right = (f(xi + d) - f(xi)) / d
        assert abs(fd_left - fd_right) <= 1e-3 * scale, (xi, fd_left, fd_right)
    # 2-D: across alpha nodes too.
    aero2 = random_table()
    dcl_da = jax.grad(lambda a: aero2(a * DEG, 4.2)[0])
    for ai in ALPHA_NODES[1:-1]:
        left, right = float(dcl_da(ai - eps)), float(dcl_da(ai + eps))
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
    for k in (0, 1):
        f_a = lambda a: aero(a, mach)[k]  # noqa: E731
        f_m = lambda m: aero(alpha_deg * DEG, m)[k]  # noqa: E731
        a = alpha_deg * DEG
        np.testing.assert_allclose(jax.grad(f_a)(a), central_difference(f_a, a, step), rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(
            jax.grad(f_m)(mach), central_difference(f_m, mach, 10 * step), rtol=1e-6, atol=1e-9
        )


def test_table_grad_data_matches_finite_differences():
    aero = random_table()
    alpha, mach = 17.0 * DEG, 5.1

    def objective(model):
        cl, cd = model(alpha, mach)
        return cl + 3.0 * cd

    objective = eqx.filter_jit(objective)
    grads = eqx.filter_grad(objective)(aero)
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
    grads = eqx.filter_grad(lambda model: model(0.0, mach)[1])(aero)
    # A constant added to the table is added to the value (both interpolants reproduce
    # constants, PCHIP's tangents depend on differences only): the weights sum to one.
    np.testing.assert_allclose(np.sum(grads.drag), 1.0, rtol=1e-12)
    f = lambda m: aero(0.0, m)[1]  # noqa: E731
    np.testing.assert_allclose(jax.grad(f)(mach), central_difference(f, mach, 1e-6), rtol=1e-6)


def test_table_vmap_and_jit():
    aero = random_table()
    alphas = jnp.linspace(-5.0, 50.0, 17) * DEG
    machs = jnp.linspace(0.1, 30.0, 17)
    cl_v, cd_v = jax.vmap(aero)(alphas, machs)
    cl_b, cd_b = eqx.filter_jit(aero)(alphas, machs)
    scalar = eqx.filter_jit(lambda a, m: aero(a, m))
    for i in range(alphas.size):
        cl_i, cd_i = scalar(alphas[i], machs[i])
        np.testing.assert_allclose(cl_v[i], cl_i, rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(cd_b[i], cd_i, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(cl_v, cl_b, rtol=1e-14, atol=1e-15)
    # vmap over a batch of models (e.g. dispersed tables).
    tables = jax.vmap(lambda s: eqx.tree_at(lambda m: m.drag, aero, aero.drag * s))(jnp.array([1.0, 1.1]))
    _, cd = jax.vmap(lambda m: m(0.2, 3.0))(tables)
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
