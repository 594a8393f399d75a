"""The [dispersion] spec: distributions, the multivariate normal, the density
perturbation, reproducibility by construction, application to a problem, bad input."""

from __future__ import annotations

import math
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from edla_jax import cli
from edla_jax.models.atmosphere import Exponential
from edla_jax.models.perturbed_atmosphere import PerturbedAtmosphere, catmull_rom
from edla_jax.config import ConfigError, build_problem, config_nominal_inputs, parse_config, parse_dispersion, read_toml
from edla_jax.dispersion import DensityProfileModel, nominal_inputs, nominal_problem

DATA = Path(__file__).resolve().parents[1] / "data"
SMALL = DATA / "dispersion_small.toml"
N = 20_000
# Sample means and standard deviations are checked to 5 standard errors: a correct
# sampler fails one such check with probability 6e-7, a wrong parameter (a variance
# instead of a std, a missing factor) is off by far more at N = 20 000.
Z = 5.0


def _config(**dispersion):
    data = read_toml(SMALL)
    data["dispersion"] = {"samples": N, "seed": 3, **dispersion}
    return parse_config(data, source="test.toml")


def _draw(cfg, n=N):
    _spec, model = parse_dispersion(cfg)
    inputs = jax.jit(lambda m, i: m.sample_batch(i))(model, jnp.arange(n))
    return model, {k: np.asarray(inputs.values[:, j]) for j, k in enumerate(model.keys)}, inputs


def _mean_std_ok(x, mean, std):
    n = x.size
    assert abs(x.mean() - mean) < Z * std / math.sqrt(n), (x.mean(), mean)
    # Standard error of the sample std of a distribution with kurtosis excess k:
    # std * sqrt((k + 2) / (4 n)); k <= 0 for all the distributions tested here but
    # the lognormal (tested on its log).
    assert abs(x.std(ddof=1) - std) < Z * std * math.sqrt(2.0 / (4 * n)) + 1e-15, (x.std(ddof=1), std)


@pytest.fixture(scope="module")
def univariate():
    cfg = _config(vary={
        "initial.flight_path_deg": {"distribution": "normal", "std": 0.1},
        "initial.speed_mps": {"distribution": "normal", "mean": 11010.0, "std": 5.0},
        "vehicle.mass_kg": {"distribution": "uniform", "relative_half_width": 0.01},
        "vehicle.reference_area_m2": {"distribution": "uniform", "low": 11.5, "high": 12.5},
        "vehicle.aero.lift_coefficient": {"distribution": "truncated_normal", "relative_std": 0.05, "low": 0.37, "high": 0.42},
        "vehicle.aero.drag_scale": {"distribution": "lognormal", "sigma": 0.05},
        "vehicle.heating.k": {"distribution": "lognormal", "median": 1.8e-4, "sigma": 0.1},
    })
    return _draw(cfg)


def test_normal_inputs_match_their_distribution(univariate):
    _, x, _ = univariate
    _mean_std_ok(x["initial.flight_path_deg"], -7.5, 0.1)  # mean defaults to the nominal
    _mean_std_ok(x["initial.speed_mps"], 11010.0, 5.0)


def test_uniform_inputs_cover_their_interval(univariate):
    _, x, _ = univariate
    for key, lo, hi in (("vehicle.mass_kg", 5445.0, 5555.0), ("vehicle.reference_area_m2", 11.5, 12.5)):
        v = x[key]
        assert lo <= v.min() and v.max() < hi
        _mean_std_ok(v, 0.5 * (lo + hi), (hi - lo) / math.sqrt(12.0))
        # Kolmogorov-Smirnov against the uniform: p is uniform under a correct sampler.
        assert stats.kstest(v, stats.uniform(lo, hi - lo).cdf).pvalue > 1e-4


def test_truncated_normal_inside_bounds_with_the_truncated_moments(univariate):
    _, x, _ = univariate
    v = x["vehicle.aero.lift_coefficient"]
    mean, std = 0.39, 0.05 * 0.39
    a, b = (0.37 - mean) / std, (0.42 - mean) / std
    ref = stats.truncnorm(a, b, loc=mean, scale=std)
    assert v.min() >= 0.37 and v.max() <= 0.42
    _mean_std_ok(v, ref.mean(), ref.std())
    assert stats.kstest(v, ref.cdf).pvalue > 1e-4


def test_lognormal_log_is_normal(univariate):
    _, x, _ = univariate
    _mean_std_ok(np.log(x["vehicle.aero.drag_scale"]), 0.0, 0.05)  # median 1 (the nominal scale)
    _mean_std_ok(np.log(x["vehicle.heating.k"]), math.log(1.8e-4), 0.1)


def test_multivariate_normal_has_the_configured_covariance():
    std = np.array([5.0, 0.1, 20.0])
    corr = np.array([[1.0, 0.6, -0.3], [0.6, 1.0, 0.2], [-0.3, 0.2, 1.0]])
    cfg = _config(multivariate=[{
        "keys": ["initial.speed_mps", "initial.flight_path_deg", "vehicle.mass_kg"],
        "std": std.tolist(), "correlation": corr.tolist(),
    }])
    _model, x, _ = _draw(cfg)
    sample = np.stack([x["initial.speed_mps"], x["initial.flight_path_deg"], x["vehicle.mass_kg"]])
    for k, nominal in enumerate((11000.0, -7.5, 5500.0)):
        assert abs(sample[k].mean() - nominal) < Z * std[k] / math.sqrt(N)
    # The sample correlation's standard error is (1 - rho^2)/sqrt(n).
    r = np.corrcoef(sample)
    assert np.all(np.abs(r - corr) < Z * (1 - corr**2) / math.sqrt(N) + 1e-12)
    assert np.all(np.abs(sample.std(axis=1, ddof=1) / std - 1.0) < Z / math.sqrt(2 * N))


def test_density_perturbation_has_its_std_and_correlation_length():
    sigma, length = 0.05, 8000.0
    cfg = _config(density={"sigma": sigma, "correlation_length_m": length})
    model, _, inputs = _draw(cfg)
    problem = nominal_problem(build_problem(cfg), model)
    apply = jax.jit(jax.vmap(lambda i: model.apply(problem, i).atmosphere.log_density_ratio(jnp.array([30e3, 30e3 + length, 31.3e3]))))
    delta = np.asarray(apply(inputs))
    # Between nodes too (31.3 km is not a node): the spline keeps the variance within a few %.
    for k in range(3):
        assert abs(delta[:, k].std() / sigma - 1.0) < 0.03, delta[:, k].std()
    rho = np.corrcoef(delta[:, 0], delta[:, 1])[0, 1]
    assert abs(rho - math.exp(-0.5)) < 0.03, rho  # squared-exponential kernel at lag L
    # The perturbation multiplies the density of the base model.
    one = jax.tree_util.tree_map(lambda a: a[0], inputs)
    atm = model.apply(problem, one).atmosphere
    base = atm.base(50e3).density_kg_m3
    np.testing.assert_allclose(atm(50e3).density_kg_m3, base * np.exp(atm.log_density_ratio(50e3)), rtol=1e-14)


def test_catmull_rom_interpolates_and_is_c1():
    nodes = jnp.asarray([0.0, 1.0, -0.5, 0.3, 0.2])
    x0, dx = 0.0, 2.0
    at_nodes = jax.jit(catmull_rom)(nodes, x0, dx, x0 + dx * jnp.arange(5.0))
    np.testing.assert_allclose(at_nodes, nodes, atol=1e-15)
    d = jax.jit(jax.vmap(jax.grad(lambda x: catmull_rom(nodes, x0, dx, x))))
    for k in (1.0, 2.0, 3.0):
        left, right = d(jnp.asarray([x0 + dx * k - 1e-9])), d(jnp.asarray([x0 + dx * k + 1e-9]))
        np.testing.assert_allclose(left, right, atol=1e-6)


def test_perturbed_density_gradient_matches_central_differences():
    profile = DensityProfileModel.build(0.1, 5000.0, 60e3)
    nodes = profile.nodes(jax.random.normal(jax.random.key(0), (profile.num_nodes,), dtype=float))
    atm = PerturbedAtmosphere(Exponential(1.2, 7000.0), 1.1, nodes, profile.start_m, profile.spacing_m)

    def log_rho(h, nodes):
        return jnp.log(eqx.tree_at(lambda a: a.log_density_nodes, atm, nodes)(h).density_kg_m3)

    h = jnp.asarray(23_456.0)
    g_h, g_nodes = jax.grad(log_rho, argnums=(0, 1))(h, nodes)
    eps = 1e-3
    fd = (log_rho(h + eps, nodes) - log_rho(h - eps, nodes)) / (2 * eps)
    np.testing.assert_allclose(g_h, fd, rtol=1e-6)
    e = jnp.zeros_like(nodes).at[7].set(1e-6)
    fd_node = (log_rho(h, nodes + e) - log_rho(h, nodes - e)) / 2e-6
    np.testing.assert_allclose(g_nodes[7], fd_node, rtol=1e-7, atol=1e-12)


def test_sample_depends_only_on_its_index():
    cfg = _config(vary={"initial.flight_path_deg": {"distribution": "normal", "std": 0.1}},
                  density={"sigma": 0.03, "correlation_length_m": 8000.0})
    _spec, model = parse_dispersion(cfg)
    draw = jax.jit(lambda m, i: m.sample_batch(i))
    batch = draw(model, jnp.arange(100))
    some = draw(model, jnp.asarray([57, 3, 99]))
    np.testing.assert_array_equal(some.values, batch.values[np.array([57, 3, 99])])
    np.testing.assert_array_equal(some.log_density_nodes, batch.log_density_nodes[np.array([57, 3, 99])])
    # Adding an input does not change the draws of the others (fold_in by key position
    # would: the keys are sorted, and the new one sorts after this one).
    cfg2 = _config(vary={"initial.flight_path_deg": {"distribution": "normal", "std": 0.1},
                         "vehicle.mass_kg": {"distribution": "normal", "std": 10.0}},
                   density={"sigma": 0.03, "correlation_length_m": 8000.0})
    _, model2 = parse_dispersion(cfg2)
    assert model2.keys.index("initial.flight_path_deg") == 0
    np.testing.assert_array_equal(draw(model2, jnp.arange(100)).values[:, 0], batch.values[:, 0])


def test_a_model_of_another_seed_runs_the_program_compiled_for_the_first():
    """The seed is an array of the model, not a static field: a model of another seed (a
    validation set, a second study) draws other samples with the same compiled program, and
    the draws are those of the model called eagerly."""
    traces = []

    def draw(model, index):
        traces.append(None)
        return model.sample_batch(index)

    compiled = eqx.filter_jit(draw)
    vary = {"initial.flight_path_deg": {"distribution": "normal", "std": 0.1}}
    (_, model), (_, other) = (parse_dispersion(_config(seed=seed, vary=vary)) for seed in (3, 4))
    first, second = compiled(model, jnp.arange(16)), compiled(other, jnp.arange(16))
    assert len(traces) == 1
    assert not np.any(np.asarray(first.values) == np.asarray(second.values))
    np.testing.assert_array_equal(second.values, other.sample_batch(jnp.arange(16)).values)


# Applying a sample must give exactly the problem the config would give with that value
# written into it (an independent path: the config builder, in Python floats).
APPLY_CASES = {
    "initial.flight_path_deg": ("initial", "flight_path_deg", -7.3),
    "initial.speed_mps": ("initial", "speed_mps", 11020.0),
    "initial.heading_deg": ("initial", "heading_deg", 71.0),
    "initial.latitude_deg": ("initial", "latitude_deg", -19.5),
    "initial.altitude_m": ("initial", "altitude_m", 121000.0),
    "vehicle.mass_kg": ("vehicle", "mass_kg", 5600.0),
    "vehicle.nose_radius_m": ("vehicle", "nose_radius_m", 4.5),
    "vehicle.aero.drag_coefficient": ("vehicle.aero", "drag_coefficient", 1.25),
    "controls.bank_deg.values[1]": ("controls.bank_deg", "values", [50.0, 65.0, 60.0]),
}


def _with(data, table, key, value):
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in data.items()}
    node = out
    parts = table.split(".")
    for part in parts[:-1]:
        node[part] = dict(node[part])
        node = node[part]
    node[parts[-1]] = dict(node[parts[-1]])
    node[parts[-1]][key] = value
    return out


@pytest.mark.parametrize("frame", ["relative", "inertial"])
def test_apply_matches_the_config_builder(frame):
    data = read_toml(SMALL)
    data["initial"] = {**data["initial"], "frame": frame}
    vary = {k: {"distribution": "normal", "std": 1.0} for k in APPLY_CASES}
    data["dispersion"] = {"samples": 1, "vary": vary}
    cfg = parse_config(data, "test.toml")
    _, model = parse_dispersion(cfg)
    base = nominal_problem(build_problem(cfg), model)
    for key, (table, name, value) in APPLY_CASES.items():
        values = np.array([float(np.asarray(base_value)) for base_value in _nominal_values(model, cfg)])
        j = model.keys.index(key)
        values[j] = value[1] if isinstance(value, list) else value
        from edla_jax.dispersion import DispersionInputs

        got = model.apply(base, DispersionInputs(jnp.asarray(values), jnp.zeros((0,)), jnp.zeros((2, 0))))
        want = build_problem(parse_config(_with(data, table, name, value), "test.toml"))
        np.testing.assert_allclose(got.initial_state, want.initial_state, rtol=1e-13, atol=1e-12, err_msg=key)
        np.testing.assert_allclose(got.vehicle.mass_kg, want.vehicle.mass_kg, rtol=1e-15, err_msg=key)
        np.testing.assert_allclose(got.vehicle.aero.base.drag_coefficient, want.vehicle.aero.drag_coefficient, rtol=1e-15)
        np.testing.assert_allclose(got.vehicle.heating.base.nose_radius_m, want.vehicle.heating.nose_radius_m, rtol=1e-15)
        np.testing.assert_allclose(got.controls.bank.values_rad, want.controls.bank.values_rad, rtol=1e-15, err_msg=key)


def _nominal_values(model, cfg):
    """The nominal value of each dispersed input: as the file states it, else as the
    problem holds it."""
    given = config_nominal_inputs(cfg)
    position = "radius" if cfg.initial.radius_m is not None else "altitude"
    computed = nominal_inputs(build_problem(cfg), [k for k in model.keys if k not in given],
                              entry_frame=cfg.initial.frame, entry_position=position)
    return [given[k] if k in given else computed[k] for k in model.keys]


def test_wrapped_nominal_problem_is_the_nominal_physics():
    cfg = _config(vary={"vehicle.aero.lift_scale": {"distribution": "normal", "std": 0.01}},
                  density={"sigma": 0.03, "correlation_length_m": 8000.0})
    _, model = parse_dispersion(cfg)
    wrapped, plain = nominal_problem(build_problem(cfg), model), build_problem(cfg)
    from edla_jax.simulation import flight_condition

    state = plain.initial_state.at[0].set(60e3)
    a = flight_condition(10.0, state, wrapped.vehicle, wrapped.controls, wrapped.atmosphere, wrapped.planet)
    b = flight_condition(10.0, state, plain.vehicle, plain.controls, plain.atmosphere, plain.planet)
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
        np.testing.assert_array_equal(x, y)


BAD = [
    ({"vary": {"initial.flight_path": {"distribution": "normal", "std": 0.1}}}, "dispersion.vary.initial.flight_path", "dispersible input"),
    ({"vary": {"vehicle.mass_kg": {"distribution": "gauss", "std": 0.1}}}, "dispersion.vary.vehicle.mass_kg.distribution", "expected one of"),
    ({"vary": {"vehicle.mass_kg": {"distribution": "normal"}}}, "dispersion.vary.vehicle.mass_kg", "exactly one of std or relative_std"),
    ({"vary": {"vehicle.mass_kg": {"distribution": "uniform", "low": 2.0, "high": 1.0}}}, "dispersion.vary.vehicle.mass_kg", "low < high"),
    ({"vary": {"vehicle.mass_kg": {"distribution": "normal", "std": -1.0}}}, "dispersion.vary.vehicle.mass_kg.std", ">= 0"),
    ({"vary": {"controls.bank_deg.values[5]": {"distribution": "normal", "std": 1.0}}}, "dispersion.vary.controls.bank_deg.values[5]", "node index below 3"),
    ({"vary": {"initial.radius_m": {"distribution": "normal", "std": 1.0}}}, "dispersion.vary.initial.radius_m", "initial.altitude_m"),
    ({"multivariate": [{"keys": ["initial.speed_mps", "vehicle.mass_kg"], "std": [1.0, 1.0], "correlation": [[1.0, 2.0], [2.0, 1.0]]}]},
     "dispersion.multivariate.0", "positive semi-definite"),
    ({"samples": 0, "vary": {"vehicle.mass_kg": {"distribution": "normal", "std": 1.0}}}, "dispersion.samples", "> 0"),
    ({"vary": {}}, "dispersion", "nothing is dispersed"),
    ({"sample": 10, "vary": {"vehicle.mass_kg": {"distribution": "normal", "std": 1.0}}}, "dispersion.sample", "did you mean 'samples'"),
]


@pytest.mark.parametrize("table, key, expected", BAD)
def test_bad_dispersion_tables_name_file_key_and_expectation(table, key, expected):
    data = read_toml(SMALL)
    data["dispersion"] = {"samples": 10, **table}
    cfg = parse_config(data, source="bad.toml")
    with pytest.raises(ConfigError) as err:
        parse_dispersion(cfg)
    message = str(err.value)
    assert "\n" not in message
    assert message.startswith("bad.toml: key '")
    assert f"'{key}'" in message, message
    assert expected in message, message


def test_cli_bad_dispersion_exits_2_and_writes_nothing(tmp_path, capsys):
    data = (SMALL.read_text()).replace('"normal", std = 0.1', '"normal", std = -0.1')
    path = tmp_path / "bad.toml"
    path.write_text(data)
    out = tmp_path / "out"
    assert cli.main(["dispersion", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "dispersion.vary.initial.flight_path_deg.std" in err[0]
    assert not out.exists()


def test_design_skeleton_dispersion_table_is_accepted():
    """DESIGN.md's [dispersion] keys (samples, batch_size, seed, vary with normal std and
    uniform low/high) are a contract other programs write."""
    from edla_jax.config import load_config

    cfg = load_config(DATA / "design_skeleton.toml")
    spec, model = parse_dispersion(cfg)
    assert (spec.samples, spec.batch_size, spec.seed) == (100000, 10000, 0)
    assert model.keys == ("initial.flight_path_deg", "vehicle.mass_kg")
    x = np.asarray(jax.jit(lambda m, i: m.sample_batch(i))(model, jnp.arange(2000)).values)
    assert np.all((x[:, 1] >= 5400.0) & (x[:, 1] < 5600.0))
    _mean_std_ok(x[:, 0], cfg.initial.flight_path_deg, 0.1)
