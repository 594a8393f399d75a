"""The batched dispersion run: agreement with plain `simulate`, independence of batch size,
device count and resume, failure classification, statistics over the successes. (What the
command line writes: test_sample_files.py.)"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from xla_settings import xla_flags_with_devices

from edla_jax.config import (
    ConfigError,
    build_problem,
    limits_of,
    parse_config,
    parse_dispersion,
    read_toml,
    success_codes_of,
)
from edla_jax.config.dispersion import (
    DIFFRAX_BYTES_PER_SAVED_POINT,
    SAMPLE_ROW_BASE_BYTES,
    check_dispersion_memory,
    dispersion_memory_bytes,
)
from edla_jax.dispersion import (
    OUTCOME_NAMES,
    DispersionInputs,
    RunRecord,
    describe,
    envelope_levels_mps,
    exceedance,
    failure_kind,
    nominal_problem,
    outcome_columns,
    outcomes_for_inputs,
    summarise,
)
from edla_jax.jobs import run_dispersion
from edla_jax.jobs.dispersion import samples_and_summary
from edla_jax.simulation import TrajectoryStatus, simulate

ROOT = Path(__file__).resolve().parents[2]
SMALL = ROOT / "tests" / "data" / "dispersion_small.toml"
# Planted pathological samples (small config: lunar-return speed, speed target over the
# ground): a shallow entry skips out; a steep (-30 deg) entry of a 1000 t vehicle
# (ballistic coefficient 64 t/m^2) leaves a terminal speed of ~1 km/s at sea level,
# above the 150 m/s target, so it crashes; a NaN mass makes the state non-finite at once.
PLANTS = {"skip_out": {"initial.flight_path_deg": -3.0},
          "crash": {"vehicle.mass_kg": 1.0e6, "initial.flight_path_deg": -30.0},
          "non_finite": {"vehicle.mass_kg": float("nan")}}


def _config(**overrides):
    data = read_toml(SMALL)
    data["dispersion"] = {**data["dispersion"], **overrides}
    return parse_config(data, source=str(SMALL))


def _planted_inputs(model, n_regular=4):
    """Samples 0..n_regular-1 as drawn, then one per planted failure (sample 0 edited)."""
    drawn = model.sample_batch(jnp.arange(n_regular))
    values = [np.asarray(v) for v in drawn.values]
    for edits in PLANTS.values():
        v = np.asarray(drawn.values[0]).copy()
        for key, x in edits.items():
            v[model.keys.index(key)] = x
        values.append(v)
    nodes = np.concatenate([np.asarray(drawn.log_density_nodes), np.repeat(np.asarray(drawn.log_density_nodes[:1]), len(PLANTS), 0)])
    return DispersionInputs(jnp.asarray(np.stack(values)), jnp.asarray(nodes), jnp.zeros((len(values), 2, 0)))


def _batched(cfg, inputs):
    spec, model = parse_dispersion(cfg)
    problem = nominal_problem(build_problem(cfg), model)
    levels = jnp.asarray(envelope_levels_mps(problem, spec.envelope_levels))
    out = outcomes_for_inputs(model, problem, levels, inputs, spec.integrator, spec.rk4_dt_s)
    return jax.device_get(out), model, problem


@pytest.fixture(scope="module")
def diffrax_case():
    cfg = _config(integrator="diffrax")
    _, model = parse_dispersion(cfg)
    inputs = _planted_inputs(model)
    batched, model, problem = _batched(cfg, inputs)
    one = eqx.filter_jit(simulate)
    singles = []
    for i in range(inputs.values.shape[0]):
        x = jax.tree_util.tree_map(lambda a, i=i: a[i], inputs)
        singles.append(jax.device_get(one(model.apply(problem, x))))
    return cfg, model, problem, inputs, batched, singles


# The execution tests use 4 s RK4 steps: what they check (identical outcomes) does not
# depend on the step, and it halves their cost.
RK4 = {"integrator": "rk4", "rk4_dt_s": 4.0}
# The in-process runs share one compiled program: the same distribution kinds (static in
# the model), the same step and batches of this size (its shape).
BATCH = 1000


@pytest.fixture(scope="module")
def rk4_runs():
    cfg = _config(**RK4)
    return cfg, run_dispersion(cfg, samples=7000, batch_size=BATCH)


def _fields(traj):
    return {
        "final_state": np.asarray(traj.final_state),
        "t_final_s": traj.t_final_s,
        "status": traj.status,
        "peak_heat_rate_W_m2": traj.peak_heat_rate_W_m2,
        "heat_load_J_m2": traj.heat_load_J_m2,
        "peak_load_factor_g": traj.peak_load_factor_g,
        "peak_dynamic_pressure_Pa": traj.peak_dynamic_pressure_Pa,
    }


@pytest.mark.slow  # the adaptive batch and its single flights compiled; the default suite classifies failures in the RK4 batch (test_samples_drawn_outside...)
def test_batched_diffrax_samples_equal_plain_simulate(diffrax_case):
    """The batched path runs `simulate` itself with every setting of the nominal, so a
    sample re-simulated alone must agree to rounding: the vmapped while loop takes the
    same steps. 1e-9 relative allows for the different order of floating-point
    operations in vectorised code (the step-size controller amplifies a last-bit change
    by at most a few orders over a trajectory at rtol 1e-6), far below any physical
    difference (a changed setting moves the outcomes by >1e-6)."""
    _, _, _, _inputs, batched, singles = diffrax_case
    for i, traj in enumerate(singles):
        want = _fields(traj)
        for name, value in want.items():
            got = np.asarray(getattr(batched, name))[i]
            if name == "status":
                assert int(got) == int(value)
            elif np.all(np.isfinite(value)):
                np.testing.assert_allclose(got, value, rtol=1e-9, atol=1e-9, err_msg=f"sample {i} {name}")
            else:
                assert not np.all(np.isfinite(got))


@pytest.mark.slow  # the adaptive batch and its single flights compiled; the default suite classifies failures in the RK4 batch (test_samples_drawn_outside...)
def test_planted_failures_are_classified_and_excluded(diffrax_case):
    cfg, model, problem, inputs, batched, _ = diffrax_case
    spec, _ = parse_dispersion(cfg)
    codes = success_codes_of(cfg, spec)
    assert codes == (TrajectoryStatus.speed_reached,)
    outcomes = {name: np.asarray(getattr(batched, name)) for name in batched.__dataclass_fields__}
    cols, ok = outcome_columns(outcomes, np.asarray(problem.initial_state), float(problem.planet.radius_m), codes)
    kinds = failure_kind(outcomes["status"], ok, codes)
    n_regular = inputs.values.shape[0] - len(PLANTS)
    assert list(kinds[:n_regular]) == ["success"] * n_regular
    assert list(kinds[n_regular:]) == list(PLANTS)
    record = RunRecord(inputs={"values": np.asarray(inputs.values), "log_density_nodes": np.asarray(inputs.log_density_nodes)},
                       outcomes=outcomes, num_samples=len(kinds), wall_time_s=1.0, first_batch_s=1.0, batches=1,
                       resumed_samples=0, devices=1)
    mc = summarise(problem, model, record, codes, envelope_levels_mps(problem, spec.envelope_levels),
                   limits_of(cfg, spec), spec.confidence)
    samples, summary = samples_and_summary(cfg, spec, mc, len(kinds))
    assert summary["successful"] == n_regular and summary["failed"] == len(PLANTS)
    assert summary["failures"] == {"crash": 1, "skip_out": 1, "max_time": 0, "non_finite": 1, "solver_failure": 0,
                                   "invalid_input": 0}
    # The NaN-mass sample alone has non-finite outcomes (it stops at once: its mass, and the
    # load factor that divides by it).
    assert summary["nonfinite_counts"] == {"final_m_kg": 1, "peak_load_factor_g": 1}
    assert not any(name.endswith("_rad") for name in summary["nonfinite_counts"])
    assert list(samples["success"]) == [True] * n_regular + [False] * len(PLANTS)
    # The statistics are those of the successful samples alone.
    for name in OUTCOME_NAMES:
        want = describe(cols[name][:n_regular])
        got = mc.statistics[name]
        for key in ("mean", "std", "min", "max"):
            np.testing.assert_allclose(got[key], want[key], rtol=1e-12, err_msg=name)
    ex = summary["exceedance"]["max_load_factor_g"]
    assert ex["samples"] == n_regular
    assert ex["count"] == exceedance(cols["peak_load_factor_g"][:n_regular], 8.0)["count"]


@pytest.mark.slow
def test_rk4_batched_path_agrees_with_simulate_to_its_stated_accuracy(diffrax_case, rk4_runs):
    """The rk4 integrator (4 s steps, as the shipped Apollo 10 config) against the diffrax
    path of the same samples: the landing point within 100 m (the issue's accuracy
    target), peaks and heat load within 0.1 % (RK4's error at 4 s is ~2e-4 of them on
    Apollo 10, experiments/bench_dispersion.py; the diffrax reference here runs at the
    config's loose rtol 1e-6), the same statuses, failures included."""
    _cfg, _model, problem, inputs, batched, _ = diffrax_case
    fixed, _, _ = _batched(_config(**RK4), inputs)
    np.testing.assert_array_equal(fixed.status, batched.status)
    ok = np.asarray(batched.status) == TrajectoryStatus.speed_reached
    radius = float(problem.planet.radius_m)
    a, b = np.asarray(fixed.final_state)[ok], np.asarray(batched.final_state)[ok]
    position_m = radius * np.hypot((a[:, 1] - b[:, 1]) * np.cos(b[:, 2]), a[:, 2] - b[:, 2])
    assert np.all(position_m < 100.0), position_m
    np.testing.assert_allclose(a[:, 0], b[:, 0], atol=50.0)  # altitude at the speed event, m
    for name in ("peak_heat_rate_W_m2", "heat_load_J_m2", "peak_load_factor_g", "peak_dynamic_pressure_Pa"):
        np.testing.assert_allclose(np.asarray(getattr(fixed, name))[ok], np.asarray(getattr(batched, name))[ok], rtol=1e-3, err_msg=name)
    # The drawn samples evaluated here are samples 0..3 of the full run (`run_dispersion`:
    # sampling inside the sharded batch): the same numbers, bit for bit.
    _, small = rk4_runs
    n = inputs.values.shape[0] - len(PLANTS)
    for k, name in enumerate(("final_h_m", "final_lon_rad", "final_lat_rad", "final_v_mps")):
        np.testing.assert_array_equal(np.asarray(fixed.final_state)[:n, k], small.samples[name][:n], err_msg=name)
    np.testing.assert_array_equal(np.asarray(fixed.peak_heat_rate_W_m2)[:n], small.samples["peak_heat_rate_W_m2"][:n])


def _same(a: dict, b: dict, n: int | None = None):
    assert a.keys() == b.keys()
    for key, value in a.items():
        x, y = np.asarray(value), np.asarray(b[key])
        if x.ndim and n is not None and x.shape[0] >= n and key not in ("envelope_speed_mps", "atmosphere.log_density_altitudes_m"):
            x, y = x[:n], y[:n]
        np.testing.assert_array_equal(x, y, err_msg=key)


def test_memory_estimate_counts_the_saved_grid_of_adaptive_batches_and_refuses_past_the_limit():
    cfg = _config()
    spec, model = parse_dispersion(cfg)
    batch, rows = dispersion_memory_bytes(cfg, spec, model)
    points = int(1500.0 / 10.0) + 1  # termination.max_time_s / simulation.save_dt_s, and the start
    assert batch == 32 * points * DIFFRAX_BYTES_PER_SAVED_POINT
    row = 8 * (len(model.keys) + model.num_density_nodes + 10) + SAMPLE_ROW_BASE_BYTES  # 10 envelope levels
    assert rows == 64 * row
    check_dispersion_memory(cfg, spec, model, limit_bytes=batch)  # at the limit: accepted
    with pytest.raises(ConfigError) as err:
        check_dispersion_memory(cfg, spec, model, limit_bytes=batch - 1)
    assert err.value.key == "dispersion.batch_size" and "151 saved points" in str(err.value)
    # The fixed-step batch keeps states only: the rows decide.
    rk4 = spec.model_copy(update={"integrator": "rk4"})
    with pytest.raises(ConfigError) as err:
        check_dispersion_memory(cfg, rk4, model, limit_bytes=rows - 1)
    assert err.value.key == "dispersion.samples"


def test_samples_drawn_outside_the_physical_range_are_failures_of_their_own():
    """A uniform mass of relative half-width 1.0125 draws a mass at or below zero in
    0.0125 / 2.025 = 0.6 % of the samples, and a normal drag coefficient with a 45 %
    standard deviation one in about 1.3 % (z < -2.22): such samples are flown but classed
    invalid_input, never successes, so no statistic sees a negative load or a
    non-positive mass. (Each input keeps the small config's distribution kind, so the
    run takes the compiled program of the other runs here.)"""
    vary = {**read_toml(SMALL)["dispersion"]["vary"],
            "vehicle.mass_kg": {"distribution": "uniform", "relative_half_width": 1.0125},
            "vehicle.aero.drag_coefficient": {"distribution": "normal", "relative_std": 0.45}}
    result = run_dispersion(_config(vary=vary, **RK4), samples=2048, batch_size=BATCH)
    mass, cd = result.samples["vehicle.mass_kg"], result.samples["vehicle.aero.drag_coefficient"]
    invalid = (mass <= 0.0) | (cd <= 0.0)
    assert 10 <= int(invalid.sum()) <= 80  # ~1.9 % of 2,048 expected: 39
    status = result.samples["status"]
    assert np.array_equal(status == TrajectoryStatus.invalid_input, invalid)
    assert not np.any(result.samples["success"][invalid])
    assert result.summary["failures"]["invalid_input"] == int(invalid.sum())
    assert result.summary["status_counts"]["invalid_input"] == int(invalid.sum())
    assert result.summary["statistics"]["peak_load_factor_g"]["min"] > 0.0


@pytest.mark.slow  # a program compiled for one batch of 7000; test_four_forced_host_devices... checks one 7000-sample batch (over four devices) against the batches of 1000
def test_batch_size_does_not_change_any_outcome(rk4_runs):
    cfg, small = rk4_runs
    large = run_dispersion(cfg, samples=7000, batch_size=7000)
    assert small.record.batches == 7 and large.record.batches == 1
    _same(small.samples, large.samples)
    assert small.summary["status_counts"] == large.summary["status_counts"]


def test_interrupted_then_resumed_run_is_identical(rk4_runs, tmp_path):
    cfg, small = rk4_runs
    checkpoints = tmp_path / "checkpoints"

    def interrupt(done, total):
        if done >= 2000:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_dispersion(cfg, samples=4000, batch_size=BATCH, checkpoint_dir=checkpoints, on_batch=interrupt)
    assert len(list(checkpoints.glob("samples_*.ckpt"))) == 2
    resumed = run_dispersion(cfg, samples=4000, batch_size=BATCH, checkpoint_dir=checkpoints, resume=True)
    assert resumed.record.resumed_samples == 2000 and resumed.record.batches == 2
    _same(resumed.samples, small.samples, n=4000)
    # A different dispersion is not resumed from these checkpoints.
    other = _config(**RK4, seed=8)
    from edla_jax.config import ConfigError

    with pytest.raises(ConfigError, match="different config"):
        run_dispersion(other, samples=4000, batch_size=BATCH, checkpoint_dir=checkpoints, resume=True)


def test_a_checkpoint_that_cannot_be_written_fails_the_run_and_the_others_are_written(rk4_runs, tmp_path, monkeypatch):
    # The checkpoints are written on a thread of their own: a failed write still fails the
    # run, no later batch is written (so a resume takes the batches before it), and the
    # batch before it is on disk when the run raises.
    import edla_jax.jobs.dispersion as job

    cfg, _ = rk4_runs
    save = job.save_dispersion_batch

    def failing_second(folder, batch, fingerprint):
        if batch.start == BATCH:
            raise OSError(28, "No space left on device")
        save(folder, batch, fingerprint)

    monkeypatch.setattr(job, "save_dispersion_batch", failing_second)
    checkpoints = tmp_path / "checkpoints"
    with pytest.raises(OSError, match="No space left"):
        run_dispersion(cfg, samples=3000, batch_size=BATCH, checkpoint_dir=checkpoints)
    assert [f.name for f in checkpoints.glob("samples_*.ckpt")] == ["samples_0000000000_0000001000.ckpt"]


def test_four_forced_host_devices_give_identical_outcomes(rk4_runs, tmp_path):
    """The 7000 samples as one batch over four devices against seven batches of 1000 on
    one: neither the batch size nor the device count changes any outcome."""
    _, small = rk4_runs
    out, counts = tmp_path / "four.npz", tmp_path / "status_counts.json"
    script = textwrap.dedent(f"""
        import json
        import jax, numpy as np
        import edla_jax
        from edla_jax.config import parse_config, read_toml
        from edla_jax.jobs import run_dispersion
        assert jax.device_count() == 4, jax.devices()
        data = read_toml({str(SMALL)!r})
        data["dispersion"] = {{**data["dispersion"], "integrator": "rk4", "rk4_dt_s": 4.0}}
        cfg = parse_config(data, source={str(SMALL)!r})
        r = run_dispersion(cfg, samples=7000, batch_size=7000)
        assert r.summary["devices"] == 4 and r.record.batches == 1
        np.savez({str(out)!r}, **r.samples)
        open({str(counts)!r}, "w").write(json.dumps(r.summary["status_counts"]))
    """)
    env = {**os.environ, "XLA_FLAGS": xla_flags_with_devices(4), "JAX_PLATFORMS": "cpu",
           "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert small.record.batches == 7
    with np.load(out) as four:
        _same({k: four[k] for k in four.files}, small.samples)
    assert json.loads(counts.read_text()) == small.summary["status_counts"]


def test_adaptive_stopping_stops_when_the_percentile_interval_is_narrow(rk4_runs):
    _cfg, small = rk4_runs
    loose = _config(**RK4,
                    stop={"outcome": "peak_load_factor_g", "percentile": 99.0, "relative_tolerance": 0.05, "min_samples": 2000})
    r = run_dispersion(loose, samples=7000, batch_size=BATCH)
    assert r.summary["stopped_early"] and r.summary["samples"] < 7000
    last = r.summary["adaptive_stop"][-1]
    assert last["width"] <= last["allowed"] and last["samples"] == r.summary["samples"]
    assert all(h["width"] > h["allowed"] or h["samples"] < 2000 for h in r.summary["adaptive_stop"][:-1])
    # What it ran is the same samples as the full run.
    _same(r.samples, small.samples, n=r.summary["samples"])


def test_statistics_reproduce_the_results_before_the_library_redesign(rk4_runs):
    """The same 7000 samples (same seed, same RK4 step) give the statistics the code gave
    before the layers were reorganised (tests/data/baseline_results.json), to 1e-9: the
    RK4 step is the same arithmetic and the samples the same random numbers."""
    want = json.loads((ROOT / "tests" / "data" / "baseline_results.json").read_text())["dispersion_small_rk4"]
    _, small = rk4_runs
    stats = small.result.statistics  # radians, as the baseline (the summary's are degrees)
    # (The baseline predates the invalid_input class, which none of these samples is.)
    assert small.summary["status_counts"] == {**want.pop("status_counts"), "invalid_input": 0}
    for name, expected in want.items():
        for key in ("mean", "std", "min", "max"):
            assert stats[name][key] == pytest.approx(expected[key], rel=1e-9, abs=1e-9), (name, key)
        for p, value in expected["percentiles"].items():
            assert stats[name]["percentiles"][p] == pytest.approx(value, rel=1e-9, abs=1e-9), (name, p)
