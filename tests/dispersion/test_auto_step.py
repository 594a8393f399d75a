"""``integrator = "auto"``: the fixed-step integrator at a step chosen against the adaptive
solver (:func:`edla_jax.dispersion.choose_rk4_step`), its report in ``summary.json``,
its fallback, its validation and its place in the run fingerprint."""

from __future__ import annotations

import math
from pathlib import Path

import jax
import numpy as np
import pytest

from edla_jax.config import ConfigError, build_problem, parse_config, parse_dispersion, read_toml
from edla_jax.config.dispersion import dispersion_memory_bytes
from edla_jax.dispersion import choose_rk4_step, nominal_outcome, nominal_problem, outcomes_for_inputs, reference_outcomes
from edla_jax.dispersion.step_selection import PEAK_FIELDS, StepChoice, landing_distance_m
from edla_jax.dynamics import LAT, LON
from edla_jax.jobs import refly_sample, run_dispersion
from edla_jax.jobs.dispersion import run_fingerprint

ROOT = Path(__file__).resolve().parents[2]
SMALL = ROOT / "tests" / "data" / "dispersion_small.toml"


def _config(drop_integrator: bool = True, **overrides):
    data = read_toml(SMALL)
    table = dict(data["dispersion"])
    if drop_integrator:
        table.pop("integrator")
    data["dispersion"] = {**table, **overrides}
    return parse_config(data, source=str(SMALL))


@pytest.fixture(scope="module")
def small():
    cfg = _config()
    spec, model = parse_dispersion(cfg)
    return cfg, spec, model, build_problem(cfg)


@pytest.fixture(scope="module")
def default_choice(small):
    _, _, model, problem = small
    return choose_rk4_step(problem, model)


def test_default_integrator_is_auto(small):
    _, spec, _, _ = small
    assert spec.integrator == "auto"
    assert (spec.auto_landing_tolerance_m, spec.auto_peak_tolerance) == (100.0, 0.005)


def test_choice_meets_its_tolerances_on_other_samples(small, default_choice):
    """The chosen step against the adaptive solver on samples 8..15, which the choice never
    flew. The bound is 3x the tolerances: the 8 checked samples bound the RK4 error of
    samples like them, and the truncation error varies smoothly with the dispersed inputs,
    so an unchecked sample may exceed the largest checked error by a modest factor, not by
    the 2^4 = 16 of the next coarser step's fourth-order error."""
    _, _, model, problem = small
    c = default_choice
    assert c.integrator == "rk4" and c.rk4_dt_s is not None
    assert c.checked_samples == 8
    assert c.worst_landing_difference_m <= c.landing_tolerance_m
    assert c.worst_peak_relative_difference <= c.peak_tolerance
    wrapped = nominal_problem(problem, model)
    levels = np.zeros(2)
    # Drawn and flown as the choice draws and flies its samples (the same compiled
    # programs and shapes), so both flights reuse the choice's compilations.
    inputs = model.sample_batch(np.arange(8, 16))
    ref = reference_outcomes(model, wrapped, levels, inputs)
    fix = jax.device_get(outcomes_for_inputs(model, wrapped, levels, inputs, "rk4", c.rk4_dt_s))
    np.testing.assert_array_equal(fix.status, ref.status)
    land = landing_distance_m(ref.final_state[:, LON], ref.final_state[:, LAT], fix.final_state[:, LON],
                              fix.final_state[:, LAT], float(problem.planet.radius_m))
    assert np.all(land <= 3 * c.landing_tolerance_m), land
    for name in PEAK_FIELDS:
        a, b = getattr(ref, name), getattr(fix, name)
        assert np.all(np.abs(b - a) <= 3 * c.peak_tolerance * np.abs(a)), name


def test_reference_samples_and_the_nominal_share_one_flight_program(small, default_choice):
    """The check's reference samples are flown one by one through the program that flies
    the footprint's nominal, and the nominal is the config's ``simulate`` flight to the
    bit (the wrapping's factors 1 and zero perturbations change no arithmetic). Each
    sample's problem, built in one vmapped program and read back, is the one
    ``model.apply`` builds for that sample alone, leaf for leaf."""
    from edla_jax.dispersion.reference import _dispersed_problems, _on_host
    from edla_jax.jobs import run_simulate
    from edla_jax.jobs.dispersion import nominal_landing_deg

    cfg, spec, model, problem = small
    levels = np.zeros(2)
    final = run_simulate(cfg).summary["final"]
    assert nominal_landing_deg(cfg, (spec, model)) == (final["latitude_deg"], final["longitude_deg"])
    nominal = nominal_outcome(model, problem, levels)
    assert np.degrees(nominal.final_state[LAT]) == final["latitude_deg"]

    wrapped = nominal_problem(problem, model)
    inputs = model.sample_batch(np.arange(3))
    batched = _on_host(_dispersed_problems(model, wrapped, inputs))
    apply = jax.jit(lambda m, p, x: m.apply(p, x))
    for i in range(3):
        alone = jax.device_get(apply(model, wrapped, jax.tree.map(lambda a: a[i], inputs)))
        for a, b in zip(jax.tree.leaves(batched), jax.tree.leaves(alone), strict=True):
            np.testing.assert_array_equal(a[i], b)
    ref = reference_outcomes(model, wrapped, levels, inputs)
    assert ref.final_state.shape == (3, nominal.final_state.shape[0])
    assert len({tuple(x) for x in ref.final_state}) == 3  # three samples, three flights


@pytest.mark.slow
def test_tighter_tolerance_picks_a_smaller_step(small, default_choice):
    _, _, model, problem = small
    # Half the default choice's achieved landing difference: the step must shrink. Not
    # much less: the difference levels off at the adaptive reference's own error (its
    # rtol = 1e-6 leaves a few metres) once the RK4 error falls below it.
    tight = choose_rk4_step(problem, model, landing_tolerance_m=default_choice.worst_landing_difference_m / 2,
                            start_dt_s=default_choice.rk4_dt_s)
    assert tight.integrator == "rk4"
    assert tight.rk4_dt_s < default_choice.rk4_dt_s
    assert tight.worst_landing_difference_m <= tight.landing_tolerance_m
    assert tight.steps_tried_s[0] == default_choice.rk4_dt_s and tight.steps_tried_s[-1] == tight.rk4_dt_s


@pytest.mark.slow
def test_impossible_tolerance_falls_back_to_the_adaptive_solver(small, default_choice):
    _, _, model, problem = small
    # 1 micrometre of landing: far below what RK4 reaches at these steps. The steps are
    # those the default choice compiled already (only the start differs).
    dt = default_choice.rk4_dt_s
    c = choose_rk4_step(problem, model, landing_tolerance_m=1e-6, start_dt_s=dt, min_dt_s=dt)
    assert c.integrator == "diffrax" and c.rk4_dt_s is None
    assert c.steps_tried_s == (dt,)
    assert c.worst_landing_difference_m > 1e-6
    out = c.as_dict()
    assert out["integrator"] == "diffrax" and out["rk4_dt_s"] is None


def test_choose_rk4_step_rejects_bad_tolerances(small):
    _, _, model, problem = small
    for kwargs in ({"landing_tolerance_m": 0.0}, {"peak_tolerance": -1.0}, {"landing_tolerance_m": math.nan},
                   {"samples": 0}):
        with pytest.raises(ValueError):
            choose_rk4_step(problem, model, **kwargs)


@pytest.mark.parametrize("key, value", [("auto_landing_tolerance_m", 0.0), ("auto_landing_tolerance_m", -5.0),
                                        ("auto_peak_tolerance", 0.0), ("auto_peak_tolerance", float("inf")),
                                        ("auto_peak_tolerance", float("nan")), ("integrator", "euler")])
def test_config_rejects_bad_auto_keys(key, value):
    with pytest.raises(ConfigError, match=f"dispersion.{key}"):
        parse_dispersion(_config(**{key: value}))


def test_rk4_step_not_with_auto():
    with pytest.raises(ConfigError, match="dispersion.rk4_dt_s"):
        parse_dispersion(_config(rk4_dt_s=2.0))
    with pytest.raises(ConfigError, match="dispersion.rk4_dt_s"):
        parse_dispersion(_config(integrator="auto", rk4_dt_s=2.0))
    spec, _ = parse_dispersion(_config(integrator="rk4", rk4_dt_s=2.0))
    assert (spec.integrator, spec.rk4_dt_s) == ("rk4", 2.0)


def test_memory_estimate_counts_auto_as_fixed_step(small):
    cfg, spec, model, _ = small
    auto = dispersion_memory_bytes(cfg, spec, model)
    assert auto == dispersion_memory_bytes(cfg, spec.model_copy(update={"integrator": "rk4"}), model)
    assert auto[0] < dispersion_memory_bytes(cfg, spec.model_copy(update={"integrator": "diffrax"}), model)[0]


def test_fingerprint_holds_the_chosen_step(small):
    cfg, spec, _, _ = small
    a = StepChoice("rk4", 4.0, 8, 1.0, 1e-4, 100.0, 0.005, (8.0, 4.0))
    b = StepChoice("rk4", 2.0, 8, 1.0, 1e-4, 100.0, 0.005, (8.0, 4.0, 2.0))
    assert run_fingerprint(cfg, spec, a) != run_fingerprint(cfg, spec, b)
    assert run_fingerprint(cfg, spec, a) == run_fingerprint(cfg, spec, StepChoice(*[getattr(a, f) for f in a.__dataclass_fields__]))


@pytest.mark.slow
def test_summary_reports_the_choice(small, default_choice, tmp_path, capsys):
    cfg, _, _, _ = small
    res = run_dispersion(cfg, samples=16, batch_size=16, checkpoint_dir=tmp_path / "ck")
    sel = res.summary["integrator_selection"]
    assert res.summary["integrator"] == "rk4" and res.summary["rk4_dt_s"] == default_choice.rk4_dt_s
    assert sel["requested"] == "auto" and sel["used"] == "rk4"
    assert sel["rk4_dt_s"] == default_choice.rk4_dt_s and sel["checked_samples"] == 8
    assert sel["worst_landing_difference_m"] == pytest.approx(default_choice.worst_landing_difference_m)
    assert sel["worst_peak_relative_difference"] == pytest.approx(default_choice.worst_peak_relative_difference)
    assert (sel["landing_tolerance_m"], sel["peak_tolerance"]) == (100.0, 0.005)
    err = capsys.readouterr().err
    assert f"rk4 step {default_choice.rk4_dt_s:g} s" in err
    # A resume chooses the same step, so it takes the checkpoints: nothing is flown again.
    again = run_dispersion(cfg, samples=16, batch_size=16, checkpoint_dir=tmp_path / "ck", resume=True)
    assert again.summary["resumed_samples"] == 16
    np.testing.assert_array_equal(again.samples["peak_heat_rate_W_m2"], res.samples["peak_heat_rate_W_m2"])
    # A sample flown again alone uses the run's chosen step, not rk4_dt_s's default: its
    # landing agrees to the rounding of a differently compiled program (docs/dispersion.md).
    row = refly_sample(cfg, 3)
    for name in ("final_lat_rad", "final_lon_rad"):
        np.testing.assert_allclose(row[name], res.samples[name][3:4], rtol=0, atol=1e-10)


@pytest.mark.slow
def test_job_falls_back_to_the_adaptive_solver(small, tmp_path, capsys):
    """An impossible landing tolerance (1 micrometre): the run flies the adaptive solver
    and says so, in summary.json and on stderr. The steps tried are cut to one (the
    start and floor keys are not config keys, so the library default is patched)."""
    import edla_jax.jobs.dispersion as job

    cfg = _config(auto_landing_tolerance_m=1e-6)
    spec, model = parse_dispersion(cfg)
    real = job.choose_rk4_step

    def one_step(*args, **kwargs):
        return real(*args, **kwargs, start_dt_s=8.0, min_dt_s=8.0)

    mp = pytest.MonkeyPatch()
    mp.setattr(job, "choose_rk4_step", one_step)
    try:
        res = run_dispersion(cfg, samples=8, batch_size=8, parsed=(spec, model))
    finally:
        mp.undo()
    sel = res.summary["integrator_selection"]
    assert res.summary["integrator"] == "diffrax" and res.summary["rk4_dt_s"] is None
    assert sel["used"] == "diffrax" and sel["rk4_dt_s"] is None and sel["steps_tried_s"] == [8.0]
    assert sel["worst_landing_difference_m"] > 1e-6
    assert "using the adaptive solver" in capsys.readouterr().err


def test_choice_is_kept_on_disk_under_its_inputs(small, tmp_path, monkeypatch):
    """With the persistent cache on, a second call with the same inputs reads the choice
    back instead of flying the check; other tolerances or a damaged file fly it again.
    The flights are replaced by a counter: this is about the cache, not the choice."""
    import edla_jax.dispersion.step_selection as ss

    _, _, model, problem = small
    monkeypatch.setattr(ss, "cache_directory", lambda: tmp_path / "edla_executables")
    calls = []

    def fake(problem, model, landing, peak, *rest):
        calls.append(landing)
        return StepChoice("rk4", 2.0, 8, landing / 2, math.inf, landing, peak, (8.0, 4.0, 2.0))

    monkeypatch.setattr(ss, "_choose", fake)
    first = choose_rk4_step(problem, model, landing_tolerance_m=50.0)
    assert choose_rk4_step(problem, model, landing_tolerance_m=50.0) == first and calls == [50.0]
    assert first.worst_peak_relative_difference == math.inf  # a non-finite value survives the file
    choose_rk4_step(problem, model, landing_tolerance_m=60.0)
    assert calls == [50.0, 60.0]
    (file,) = [f for f in (tmp_path / "edla_step_choices").iterdir() if f.read_text().find("50.0") >= 0]
    file.write_text("{not json")
    assert choose_rk4_step(problem, model, landing_tolerance_m=50.0) == first and calls == [50.0, 60.0, 50.0]
    # Another seed is another model: another key.
    import dataclasses

    choose_rk4_step(problem, dataclasses.replace(model, seed=model.seed + 1), landing_tolerance_m=50.0)
    assert calls == [50.0, 60.0, 50.0, 50.0]


def test_shared_batches_check_the_run_s_own_program(small, default_choice):
    """The check through the run's batch program (SharedFixedStepBatches) chooses the step
    the vmapped check chooses, with the same achieved accuracy to the rounding of a
    differently compiled program (the lane-streamed batch against the vmap: well under a
    millimetre of landing, 1e-9 of a peak); the run then takes the check's first batch
    instead of flying it again, and its samples equal a run built without the check's
    program bit for bit (the same program, the step an argument of both)."""
    from edla_jax.dispersion import SharedFixedStepBatches, envelope_levels_mps, monte_carlo

    _, spec, model, problem = small
    dt = default_choice.rk4_dt_s
    levels = envelope_levels_mps(problem, spec.envelope_levels)
    shared = SharedFixedStepBatches(model, problem, 16, 16, levels)
    c = choose_rk4_step(problem, model, start_dt_s=dt, min_dt_s=dt, shared=shared)
    assert (c.integrator, c.rk4_dt_s, c.steps_tried_s) == ("rk4", dt, (dt,))
    assert c.worst_landing_difference_m == pytest.approx(default_choice.worst_landing_difference_m, abs=1e-3)
    assert c.worst_peak_relative_difference == pytest.approx(default_choice.worst_peak_relative_difference, abs=1e-9)

    launched = []
    launch = shared.run.launch

    def counting(indices, dt_s=None):
        launched.append(dt_s)
        return launch(indices, dt_s)

    shared.run.launch = counting
    with_check = monte_carlo(problem, model, 16, batch_size=16, integrator="rk4", rk4_dt_s=dt,
                             envelope_levels=spec.envelope_levels, shared=shared)
    assert launched == []  # the one batch is the check's
    # its flight counts as the run's: the rates are of every sample flown
    assert with_check.record.wall_time_s >= with_check.record.first_batch_s > 0
    alone = monte_carlo(problem, model, 16, batch_size=16, integrator="rk4", rk4_dt_s=dt,
                        envelope_levels=spec.envelope_levels)
    for name in ("status", "final_state", "peak_heat_rate_W_m2", "peak_load_factor_g"):
        np.testing.assert_array_equal(with_check.record.outcomes[name], alone.record.outcomes[name])
    # A second run through it flies every batch (the first was handed over once), at the
    # step asked for.
    again = monte_carlo(problem, model, 16, batch_size=16, integrator="rk4", rk4_dt_s=dt,
                        envelope_levels=spec.envelope_levels, shared=shared)
    assert launched == [dt]
    np.testing.assert_array_equal(again.record.outcomes["final_state"], alone.record.outcomes["final_state"])
    with pytest.raises(ValueError, match="shared"):
        monte_carlo(problem, model, 32, batch_size=16, integrator="rk4", rk4_dt_s=dt, shared=shared)
    with pytest.raises(ValueError, match="shared"):
        choose_rk4_step(build_problem(_config()), model, shared=shared)
