"""The ``[guidance]`` table: defaults, conversions to the library's objects, and one-line
errors naming the key for every kind of bad input."""

import copy
import inspect
import math
from pathlib import Path

import numpy as np
import pytest

from edla_jax.config import (
    ConfigError,
    build_problem,
    guidance_of,
    parse_config,
    parse_guidance,
    read_toml,
    resolved_guidance,
)
from edla_jax.guidance import (
    CrossrangeCorridor,
    GuidedSimulation,
    HeadingCorridor,
    PredictedCrossrangeCorridor,
    PredictorCorrector,
    reference_tracking,
)

ROOT = Path(__file__).resolve().parents[2]
APOLLO_GUIDED = ROOT / "configs" / "apollo10_guided.toml"
TARGET = {"latitude_deg": -15.4121, "longitude_deg": 194.8501}


def _config(guidance: dict | None = None, **top):
    data = read_toml(APOLLO_GUIDED)
    if guidance is not None:
        data["guidance"] = guidance
    data.update(top)
    return parse_config(data, source="guided.toml")


def test_the_least_table_takes_every_default_and_the_terminal_condition():
    cfg = _config({"target": dict(TARGET)})
    spec = parse_guidance(cfg)
    assert (spec.law, spec.period_s, spec.dt_s, spec.predictor_dt_s, spec.derivative) == (
        "predictor_corrector", 2.0, 1.0, 4.0, "exact")
    table = resolved_guidance(cfg, spec)
    assert table["target"] == {**TARGET, "altitude_m": 5683.0, "speed_mps": 119.67}
    assert table["corridor"] == {"kind": "crossrange", "width_at_zero_m": 500.0, "width_m_per_mps": 4.0,
                                 "min_width_m": 500.0, "max_width_m": 60000.0, "width_m_per_mps2": 0.0,
                                 "delay_periods": 0.5}
    assert "reference" not in table and table["navigation_sigma"] == [0.0] * 7


def test_guidance_of_builds_the_law_in_radians_and_si():
    cfg = _config()
    problem = build_problem(cfg)
    gs = guidance_of(cfg, problem)
    assert isinstance(gs, GuidedSimulation) and isinstance(gs.law, PredictorCorrector)
    law = gs.law
    assert float(law.target.latitude_rad) == pytest.approx(math.radians(-15.4121))
    assert float(law.target.longitude_rad) == pytest.approx(math.radians(194.8501))
    assert float(law.target.altitude_m) == 5683.0 and float(law.target.speed_mps) == 119.67
    assert law.predictor_dt_s == 16.0 and law.max_predictor_steps == 50 and float(law.max_load_factor_g) == 10.0
    assert math.isinf(float(law.max_heat_rate_W_m2))
    assert float(law.constraint_margin) == 0.95 and float(law.constraint_time_constant_s) == 7.0  # the law's defaults
    assert float(law.final_bank_rad) == pytest.approx(math.radians(50.0))
    assert float(gs.limits.max_rate_rad_s) == pytest.approx(math.radians(20.0))
    assert isinstance(law.corridor, CrossrangeCorridor) and float(law.corridor.width_per_mps) == 4.0
    # 1-sigma navigation errors: 100 m in altitude and position, in radians of latitude
    # and of longitude at the target's latitude.
    radius = float(problem.planet.radius_m)
    sigma = np.asarray(gs.navigation_sigma)
    assert sigma[0] == 100.0 and sigma[3] == 0.5 and sigma[6] == 0.0
    assert sigma[2] == pytest.approx(100.0 / radius)
    assert sigma[1] == pytest.approx(100.0 / (radius * math.cos(math.radians(-15.4121))))
    assert sigma[4] == pytest.approx(math.radians(0.01))


def test_a_heading_corridor_in_degrees():
    table = {"target": dict(TARGET), "corridor": {"kind": "heading", "width_at_zero_deg": 2.0, "max_width_deg": 15.0}}
    cfg = _config(table)
    corridor = guidance_of(cfg).law.corridor
    assert isinstance(corridor, HeadingCorridor)
    assert float(corridor.width_at_zero) == pytest.approx(math.radians(2.0))
    assert float(corridor.max_width) == pytest.approx(math.radians(15.0))
    widths = resolved_guidance(cfg)["corridor"]
    assert widths["width_at_zero_deg"] == pytest.approx(2.0) and widths["min_width_deg"] == pytest.approx(1.0)
    assert "width_at_zero_m" not in widths


def test_the_predictive_lateral_logic_takes_its_widths_in_metres():
    table = {"target": dict(TARGET),
             "corridor": {"kind": "predicted_crossrange", "width_at_zero_m": 600.0, "width_m_per_mps2": 2e-3}}
    cfg = _config(table)
    corridor = guidance_of(cfg).law.corridor
    assert isinstance(corridor, PredictedCrossrangeCorridor)
    assert (float(corridor.width_at_zero), float(corridor.width_per_mps2)) == (600.0, 2e-3)
    assert float(corridor.min_width) == 800.0  # the library's default for the predicted miss
    widths = resolved_guidance(cfg)["corridor"]
    assert widths["kind"] == "predicted_crossrange" and widths["min_width_m"] == 800.0
    assert "width_at_zero_deg" not in widths


def test_the_reversal_delay_reaches_the_corridor():
    cfg = _config({"target": dict(TARGET), "corridor": {"delay_periods": 0.25}})
    assert float(guidance_of(cfg).law.corridor.delay_periods) == 0.25
    assert resolved_guidance(cfg)["corridor"]["delay_periods"] == 0.25


def test_the_target_may_set_its_own_terminal_condition():
    cfg = _config({"target": {**TARGET, "altitude_m": 8000.0, "speed_mps": 200.0}})
    target = guidance_of(cfg).law.target
    assert (float(target.altitude_m), float(target.speed_mps)) == (8000.0, 200.0)


def _with(edit):
    table = copy.deepcopy(read_toml(APOLLO_GUIDED)["guidance"])
    edit(table)
    return table


def _set(path: str, value):
    def edit(table):
        *parents, last = path.split(".")
        node = table
        for p in parents:
            node = node.setdefault(p, {})
        node[last] = value
    return edit


def _drop(path: str):
    def edit(table):
        *parents, last = path.split(".")
        node = table
        for p in parents:
            node = node[p]
        del node[last]
    return edit


BAD_TABLES = {
    # name: (edit of the shipped table, the key the message names, a word of the expectation)
    "misspelt key": (_set("perod_s", 2.0), "guidance.perod_s", "period_s"),
    "misspelt nested key": (_set("navigation.heding_deg", 1.0), "guidance.navigation.heding_deg", "heading_deg"),
    "no target": (_drop("target"), "guidance.target", "missing"),
    "no target longitude": (_drop("target.longitude_deg"), "guidance.target.longitude_deg", "missing"),
    "target latitude at the pole": (_set("target.latitude_deg", 90.0), "guidance.target.latitude_deg", "< 90"),
    "target above the entry": (_set("target.altitude_m", 200000.0), "guidance.target.altitude_m", "below the initial"),
    "target faster than the entry": (_set("target.speed_mps", 12000.0), "guidance.target.speed_mps", "below the initial"),
    "unknown law": (_set("law", "pid"), "guidance.law", "predictor_corrector"),
    "unknown derivative": (_set("derivative", "numeric"), "guidance.derivative", "secant"),
    "period not a multiple of the step": (_set("period_s", 2.5), "guidance.period_s", "multiple"),
    "period below the step": (_set("dt_s", 4.0), "guidance.period_s", "multiple"),
    "negative step": (_set("dt_s", -1.0), "guidance.dt_s", "> 0"),
    "period too fine for the flight": (
        lambda t: (t.update(period_s=1e-4, dt_s=1e-4)), "guidance.period_s", "guidance cycles"),
    "filter gain above 1": (_set("filter_gain", 1.5), "guidance.filter_gain", "<= 1"),
    "bank above 180": (_set("final_bank_deg", 200.0), "guidance.final_bank_deg", "<= 180"),
    "bank bounds crossed": (lambda t: t.update(min_bank_deg=60.0, max_bank_deg=30.0), "guidance.min_bank_deg", "<="),
    "predictor budget beyond its bound": (_set("max_predictor_steps", 10**12), "guidance.max_predictor_steps", "<="),
    "no predictor steps": (_set("max_predictor_steps", 0), "guidance.max_predictor_steps", ">= 1"),
    "fractional iterations": (_set("newton_iterations", 1.5), "guidance.newton_iterations", "number"),
    "load limit as a string": (_set("max_load_factor_g", "ten"), "guidance.max_load_factor_g", "number"),
    "nan heat limit": (_set("max_heat_rate_W_m2", math.nan), "guidance.max_heat_rate_W_m2", "finite"),
    "limiter margin above 1": (_set("constraint_margin", 1.2), "guidance.constraint_margin", "<= 1"),
    "zero limiter time constant": (_set("constraint_time_constant_s", 0.0), "guidance.constraint_time_constant_s", "> 0"),
    "unknown corridor": (_set("corridor.kind", "lateral"), "guidance.corridor.kind", "crossrange"),
    "heading width in metres": (
        lambda t: t["corridor"].update(kind="heading"), "guidance.corridor.width_at_zero_m", "heading"),
    "negative corridor width": (_set("corridor.width_at_zero_m", -1.0), "guidance.corridor.width_at_zero_m", ">= 0"),
    "reversal delay beyond a period": (_set("corridor.delay_periods", 1.5), "guidance.corridor.delay_periods", "<= 1"),
    "corridor bounds crossed": (_set("corridor.min_width_m", 70000.0), "guidance.corridor.min_width_m", "<="),
    "corridor minimum above the default maximum": (
        lambda t: t.update(corridor={"min_width_m": 70000.0}), "guidance.corridor.min_width_m", "maximum"),
    "zero roll rate": (_set("limits.max_rate_deg_s", 0.0), "guidance.limits.max_rate_deg_s", "> 0"),
    "negative navigation error": (_set("navigation.speed_mps", -0.5), "guidance.navigation.speed_mps", ">= 0"),
    "reference table with the predictor-corrector": (
        _set("reference.nodes", 30), "guidance.reference", "reference_tracking"),
    "too few reference nodes": (
        lambda t: t.update(law="reference_tracking", reference={"nodes": 1}), "guidance.reference.nodes", ">= 2"),
    "not a table": (lambda t: t.update(target=3.0), "guidance.target", "table"),
    "predictive lateral logic with reference tracking": (
        lambda t: (t.update(law="reference_tracking"), t["corridor"].update(kind="predicted_crossrange")),
        "guidance.corridor.kind", "predictor"),
    "heading width for the predictive logic": (
        lambda t: t.update(corridor={"kind": "predicted_crossrange", "min_width_deg": 1.0}),
        "guidance.corridor.min_width_deg", "predicted_crossrange"),
}


@pytest.mark.parametrize("case", sorted(BAD_TABLES))
def test_bad_guidance_raises_one_line_naming_the_key(case):
    edit, key, expected = BAD_TABLES[case]
    cfg = _config(_with(edit))
    with pytest.raises(ConfigError) as info:
        guidance_of(cfg)
    message = str(info.value)
    assert "\n" not in message and "guided.toml" in message
    assert f"'{key}'" in message and expected in message, message


def test_a_guidance_table_that_is_not_a_table_is_refused_at_load():
    with pytest.raises(ConfigError, match="'guidance'"):
        parse_config({**read_toml(APOLLO_GUIDED), "guidance": 3}, source="guided.toml")


def test_parse_guidance_without_a_table_names_it():
    data = read_toml(APOLLO_GUIDED)
    del data["guidance"]
    with pytest.raises(ConfigError, match="'guidance'"):
        parse_guidance(parse_config(data, source="plain.toml"))


def test_the_resolved_table_changes_with_the_guidance_and_not_with_an_explicit_default():
    base = resolved_guidance(_config({"target": dict(TARGET)}))
    assert resolved_guidance(_config({"target": dict(TARGET), "period_s": 2.0, "corridor": {"kind": "crossrange"}})) == base
    assert resolved_guidance(_config({"target": dict(TARGET), "period_s": 4.0})) != base


def _msl_reference_config(**reference):
    data = read_toml(ROOT / "configs" / "msl_guided.toml")
    data["guidance"].update(law="reference_tracking", reference=reference)
    return parse_config(data, source="msl.toml")


def test_reference_tracking_is_called_by_name_with_the_table(monkeypatch):
    import edla_jax.guidance

    calls = []

    def fake(problem, target, **kwargs):
        calls.append((problem, target, kwargs))
        return kwargs["reference_law"]  # any law: the loop around it is what is checked

    # The config imports the law where it builds it: the package's name is the one replaced.
    monkeypatch.setattr(edla_jax.guidance, "reference_tracking", fake)
    cfg = _msl_reference_config(nodes=20, gain=3.0)
    gs = guidance_of(cfg)
    (problem, target, kwargs), = calls
    assert float(target.latitude_rad) == pytest.approx(math.radians(-4.5188))
    assert kwargs["nodes"] == 20 and kwargs["gain"] == 3.0 and kwargs["hold_speed_mps"] == 450.0
    defaults = inspect.signature(reference_tracking).parameters
    for key in ("predictor_dt_s", "max_predictor_steps"):  # not in the table: the library's defaults
        assert kwargs[key] == defaults[key].default
    assert (kwargs["period_s"], kwargs["dt_s"]) == (2.0, 1.0)
    assert isinstance(kwargs["corridor"], CrossrangeCorridor) and float(kwargs["corridor"].width_per_mps) == 1.0
    assert float(kwargs["limits"].max_rate_rad_s) == pytest.approx(math.radians(20.0))
    # The predictor-corrector keys configure the law that flies the reference.
    assert isinstance(kwargs["reference_law"], PredictorCorrector) and kwargs["reference_law"].predictor_dt_s == 2.0
    assert gs.period_s == 2.0
    assert resolved_guidance(cfg)["reference"] == {"nodes": 20, "gain": 3.0, "predictor_dt_s": defaults["predictor_dt_s"].default,
                                                   "max_predictor_steps": defaults["max_predictor_steps"].default}
    assert resolved_guidance(_msl_reference_config())["reference"]["gain"] == defaults["gain"].default


@pytest.mark.slow
def test_reference_tracking_is_built_from_the_config():
    gs = guidance_of(_msl_reference_config(nodes=20))
    assert type(gs.law).__name__ == "ReferenceTracking"
