"""The guidance tuning problem: its inputs are checked, its decision vector maps onto the
law, and (slow) one SQP step lowers the smoothed 99th percentile of the training miss."""

from __future__ import annotations

import math

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import CONFIGS, ROUNDING, assert_rounding_robust, perturbed

from edla_jax import guidance as G
from edla_jax.config import build_problem, load_config, parse_dispersion
from edla_jax.optimise import SolverOptions, build_guidance_tuning, tune_guidance


@pytest.fixture(scope="module")
def setup():
    config = load_config(CONFIGS / "apollo10_dispersion.toml")
    problem = build_problem(config)
    _, model = parse_dispersion(config)
    target = G.Target(math.radians(-15.4121), math.radians(194.8501), 5683.0, 119.67)
    loop = G.GuidedSimulation(G.PredictorCorrector(model=G.onboard_model(problem), target=target, predictor_dt_s=8.0))
    return problem, model, loop


@pytest.mark.parametrize("kwargs, message", [
    ({"parameters": ["final_bank_deg"]}, "unknown 'final_bank_deg'"),
    ({"parameters": []}, "at least one"),
    ({"samples": 1}, "samples"),
    ({"percentile": 100.0}, "percentile"),
    ({"miss_tau_m": 0.0}, "miss_tau_m"),
    ({"bounds": {"filter_gain": (0.0, 1.0)}}, "not a tuned parameter"),
])
def test_bad_tuning_inputs_are_refused_with_the_name_of_the_input(setup, kwargs, message):
    problem, model, loop = setup
    args = {"parameters": ["final_bank_rad"], "samples": 2, **kwargs}
    with pytest.raises(ValueError, match=message):
        build_guidance_tuning(problem, model, loop, args.pop("parameters"), **args)


def test_the_decision_vector_is_the_scaled_parameters_written_into_the_law(setup):
    problem, model, loop = setup
    tuning = build_guidance_tuning(problem, model, loop, ["final_bank_rad", "corridor.width_per_mps"], samples=2,
                                   bounds={"final_bank_rad": (0.0, 1.5)})
    z = tuning.initial_z()
    np.testing.assert_allclose(z * tuning.scales, [loop.law.final_bank_rad, loop.law.corridor.width_per_mps])
    moved = tuning.loop_at(z + jnp.asarray([1.0, 2.0]))
    np.testing.assert_allclose(moved.law.final_bank_rad, loop.law.final_bank_rad + 0.2)
    np.testing.assert_allclose(moved.law.corridor.width_per_mps, loop.law.corridor.width_per_mps + 2.0)
    lo, hi = tuning.z_bounds()
    assert float(lo[0]) == 0.0 and float(hi[0]) == pytest.approx(1.5 / 0.2) and not np.isfinite(float(hi[1]))
    assert tuning.navigation_errors.shape == (2, 7)


def _two_sqp_steps(problem, model, loop):
    tuning = build_guidance_tuning(problem, model, loop, ["final_bank_rad", "corridor.width_per_mps"], samples=8,
                                   first_sample=1_000_000, bounds={"final_bank_rad": (0.0, 1.5),
                                                                   "corridor.width_per_mps": (0.5, 10.0)})
    start = float(tuning.evaluate(tuning.initial_z()).objective)
    result = tune_guidance(tuning, SolverOptions(method="sqp", trust_radius=0.5), iterations=2)
    return start, float(result.evaluation.objective)


@pytest.mark.slow
def test_one_sqp_step_lowers_the_training_percentile(setup):
    start, after = _two_sqp_steps(*setup)
    assert after < start


@pytest.mark.slow
def test_the_lowered_percentile_does_not_follow_a_rounding_level_change_of_the_law(setup):
    """Two SQP steps from the law's parameters changed by a relative 1e-12 (each in turn)
    still lower the objective, and end within a tenth of the decrease of the unchanged
    run's end: the decrease is a property with a margin, not a rounding accident."""
    problem, model, loop = setup

    def run(change):
        law = loop
        if change is not None:
            name, relative = change
            where = {"final_bank_rad": lambda g: g.law.final_bank_rad,
                     "corridor.width_per_mps": lambda g: g.law.corridor.width_per_mps}[name]
            law = eqx.tree_at(where, loop, jnp.asarray(perturbed(float(where(loop)), relative)))
        return _two_sqp_steps(problem, model, law)

    def check(run_result):
        start_, after_ = run_result
        assert after_ < start_, run_result

    start, after = run(None)
    check((start, after))
    assert_rounding_robust(run, [("final_bank_rad", ROUNDING), ("corridor.width_per_mps", -ROUNDING)],
                           lambda r: {"objective": r[1]}, {"objective": 0.1 * (start - after)}, reference=(start, after),
                           check=check)
