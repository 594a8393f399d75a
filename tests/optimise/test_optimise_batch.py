"""Batched optimisation: one problem solved for a batch of entry states.

The problem is the small glide of tests/data/glide_max_range.toml (maximum downrange with
the bank schedule, SQP on a 200-step RK4 shooting: ~20 iterations) for two entry states.

Tolerances of the equality checks. The batched program (vmapped: vector instructions,
other fusion) rounds differently from the unbatched one, by ~1e-16 relative per
operation; the SQP's iterates amplify that, so the iterates of a member and of its solo
solve are not bitwise equal. What must agree is the converged answer, which the
optimiser determines only to its own tolerances: constraint_tolerance 1e-7 (scaled: 1e-7
of the 25 km terminal altitude) and objective_tolerance 1e-10 (relative change per
accepted iteration, over three). The objective (downrange in Earth radii, ~0.5) is
compared to 1e-8 absolute (100x objective_tolerance), the final time to 1e-6 relative and
the bank nodes to 1e-5 rad (the objective is flat in them near sigma = 0, so the nodes
are determined to roughly the square root of the objective tolerance).
"""

import json
from pathlib import Path

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import ROUNDING, assert_rounding_robust, perturbed

from edla_jax.cli import main
from edla_jax.config import ConfigError, build_batch_problem, load_config, parse_batch, parse_config, read_toml
from edla_jax.jobs import CHECKPOINT, run_optimise, run_optimise_batch
from edla_jax.optimise import OptimiserStatus, solve_optimisation

GLIDE = Path(__file__).resolve().parents[1] / "data" / "glide_max_range.toml"
GAMMA = [-1.0, -1.5]
SPEED = [5000.0, 4800.0]
F_TOL, TF_RTOL, Z_TOL = 1e-8, 1e-6, 1e-5


def _batch_table(**extra):
    table = {"mode": "zip", "single_member": 1,
             "values": {"initial.flight_path_deg": list(GAMMA), "initial.speed_mps": list(SPEED)}}
    table.update(extra)
    return table


def _config(batch=None, **initial):
    data = read_toml(GLIDE)
    data["batch"] = _batch_table() if batch is None else batch
    data["initial"].update(initial)
    return parse_config(data, source=str(GLIDE))


def _toml(v) -> str:
    if isinstance(v, dict):
        return "{ " + ", ".join(f'"{k}" = {_toml(x)}' for k, x in v.items()) + " }"
    if isinstance(v, list):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return f'"{v}"' if isinstance(v, str) else repr(v)


def _write(tmp_path, batch) -> Path:
    """The glide config file with a ``[batch]`` table appended."""
    lines = ["", "[batch]"] + [f'"{k}" = {_toml(v)}' for k, v in batch.items() if k != "values"]
    lines += ["[batch.values]"] + [f'"{k}" = {_toml(v)}' for k, v in batch.get("values", {}).items()]
    path = tmp_path / "batch.toml"
    path.write_text(GLIDE.read_text() + "\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def steps_result():
    return run_optimise_batch(_config(), driver="steps")


def test_schema_grid_order_and_linspace():
    spec = parse_batch(_config({"values": {"initial.flight_path_deg": [-1.0, -2.0],
                                           "initial.speed_mps": {"start": 4000.0, "stop": 5000.0, "num": 3}}}))
    assert spec.members == 6 and spec.mode == "grid" and spec.single_member == 0
    # first key slowest
    np.testing.assert_array_equal(spec.values[:3, 0], [-1.0, -1.0, -1.0])
    np.testing.assert_array_equal(spec.values[:3, 1], [4000.0, 4500.0, 5000.0])


def test_member_problem_holds_the_member_values():
    cfg = _config()
    spec = parse_batch(cfg)
    batch, _ = build_batch_problem(cfg, spec)
    member = batch.member(jnp.asarray(spec.values[1]))
    alone = _config(flight_path_deg=GAMMA[1], speed_mps=SPEED[1])
    from edla_jax.config import build_problem

    np.testing.assert_allclose(member.base.initial_state, build_problem(alone).initial_state, rtol=1e-15)
    # The shared problem is not batched: its other leaves are the nominal's.
    assert batch.prob.base.initial_state.shape == (7,)


@pytest.mark.slow
def test_batch_member_equals_the_same_problem_solved_alone(steps_result):
    r = steps_result
    assert list(r.per_member["status"]) == ["converged", "converged"]
    cfg = _config()
    spec = parse_batch(cfg)
    batch, options = build_batch_problem(cfg, spec)
    for k in range(spec.members):
        # (1) the unbatched jitted solve of the same member problem
        state = eqx.filter_jit(solve_optimisation)(batch.member(jnp.asarray(spec.values[k])), options.solver(), 80)
        assert state.status == OptimiserStatus.converged
        ev = batch.member(jnp.asarray(spec.values[k])).evaluate(state.best.z)
        assert float(ev.objective) == pytest.approx(r.per_member["objective"][k], abs=F_TOL)
        assert float(ev.info.t_final_s) == pytest.approx(r.per_member["t_final_s"][k], rel=TF_RTOL)
        np.testing.assert_allclose(state.best.z, r.controls["decision_vector"][k], atol=Z_TOL)
        # (2) the plain single-problem optimiser on a config whose [initial] holds the
        # member's values (no [batch] table)
        data = read_toml(GLIDE)
        data["initial"].update(flight_path_deg=GAMMA[k], speed_mps=SPEED[k])
        single = run_optimise(parse_config(data, source=str(GLIDE)))
        o = single.summary["optimisation"]
        assert o["status"] == "converged"
        assert o["objective"] == pytest.approx(r.per_member["objective"][k], abs=F_TOL)
        assert o["t_final_s"] == pytest.approx(r.per_member["t_final_s"][k], rel=TF_RTOL)
        assert o["final_latitude_deg"] == pytest.approx(r.per_member["final_latitude_deg"][k], abs=1e-6)
        np.testing.assert_allclose(single.controls["bank_nodes_deg"], r.controls["bank_nodes_deg"][k],
                                   atol=np.degrees(Z_TOL))
    # The summary's own comparison of the single member and its batch copy.
    d = r.summary["batch"]["single_minus_batch_member"]
    assert abs(d["objective"]) <= F_TOL and d["max_abs_decision_vector"] <= Z_TOL


@pytest.mark.slow  # the batched solve (steps_result) takes most of a minute; test_cli_writes_the_files_and_summary_keys solves a batch by default
def test_step_driver_equals_the_one_call_solve(steps_result):
    one = run_optimise_batch(_config(), driver="one_call")
    a, b = steps_result, one
    assert one.summary["batch"]["driver"] == "one_call"
    np.testing.assert_array_equal(a.per_member["iterations"], b.per_member["iterations"])
    np.testing.assert_array_equal(a.per_member["status"], b.per_member["status"])
    # The same iteration in a different compiled program (while_loop body vs one step):
    # agreement to the rounding, amplified by the iterations (see the module docstring).
    np.testing.assert_allclose(a.per_member["objective"], b.per_member["objective"], rtol=0, atol=F_TOL)
    np.testing.assert_allclose(a.controls["decision_vector"], b.controls["decision_vector"], atol=Z_TOL)


@pytest.mark.slow  # the batched solve (steps_result) takes most of a minute; test_cli_writes_the_files_and_summary_keys solves a batch by default
def test_chunked_step_driver_equals_the_whole_batch_step(steps_result):
    """Chunks of one member (each its own compiled step, every chunk written back into
    the batched state) give every member the answer of the default chunking."""
    one_by_one = run_optimise_batch(_config(batch=_batch_table(chunk=1)), driver="steps")
    assert one_by_one.summary["batch"]["chunk"] == 1
    a, b = steps_result, one_by_one
    np.testing.assert_array_equal(a.per_member["status"], b.per_member["status"])
    # A batch of one compiles to other (scalar) code than a batch of four: the rounding
    # tolerance of the step-driver-vs-one-call test above.
    np.testing.assert_allclose(a.per_member["objective"], b.per_member["objective"], rtol=0, atol=F_TOL)
    np.testing.assert_allclose(a.controls["decision_vector"], b.controls["decision_vector"], atol=Z_TOL)


def _perturbed_config(change):
    """The batch config with ``change`` = (what, relative): the members' flight-path
    angles, their speeds, or the bank guess, changed by ``relative``."""
    what, relative = change
    gamma, speed = GAMMA, SPEED
    if what == "gamma":
        gamma = perturbed(np.asarray(GAMMA), relative).tolist()
    if what == "speed":
        speed = perturbed(np.asarray(SPEED), relative).tolist()
    data = read_toml(GLIDE)
    data["batch"] = {"mode": "zip", "single_member": 1,
                     "values": {"initial.flight_path_deg": gamma, "initial.speed_mps": speed}}
    if what == "bank":
        data["controls"]["bank_deg"]["values"] = perturbed(np.asarray(data["controls"]["bank_deg"]["values"]),
                                                          relative).tolist()
    return parse_config(data, source=str(GLIDE))


@pytest.mark.slow  # three batched solves, ~50 s each
def test_the_batch_answers_do_not_follow_a_rounding_level_change_of_the_inputs(steps_result):
    """A relative 1e-12 on the members' entry states or on the guess: every member still
    converges, in as many iterations (which the driver comparisons above assert equal),
    to its answer within the tolerances of the module docstring."""
    def quantities(r):
        return {"objective": np.asarray(r.per_member["objective"]), "decision_vector": r.controls["decision_vector"],
                "t_final_s": np.asarray(r.per_member["t_final_s"]),
                "iterations": np.asarray(r.per_member["iterations"], dtype=float)}

    def check(r):
        assert list(r.per_member["status"]) == ["converged", "converged"]

    t_final = float(np.max(steps_result.per_member["t_final_s"]))
    tol = {"objective": F_TOL, "decision_vector": Z_TOL, "t_final_s": TF_RTOL * t_final, "iterations": 0.0}
    assert_rounding_robust(lambda c: run_optimise_batch(_perturbed_config(c), driver="steps"),
                           [("gamma", ROUNDING), ("speed", -ROUNDING), ("bank", ROUNDING)], quantities, tol,
                           reference=steps_result, check=check)


@pytest.mark.slow  # the batched solve (steps_result) takes most of a minute; test_cli_writes_the_files_and_summary_keys solves a batch by default
def test_resume_from_a_checkpoint_gives_the_same_result(tmp_path, steps_result):
    cfg = _config()
    ckpt = tmp_path / CHECKPOINT
    part = run_optimise_batch(cfg, iterations=6, checkpoint=ckpt, driver="steps")
    assert set(part.per_member["status"]) == {"max_iterations"} and ckpt.exists()
    full = run_optimise_batch(cfg, iterations=80, checkpoint=ckpt, resume=True, driver="steps")
    assert full.summary["batch"]["resumed_from_iteration"] == 6
    # The same compiled step from the same state: the same numbers.
    np.testing.assert_array_equal(full.per_member["iterations"], steps_result.per_member["iterations"])
    np.testing.assert_array_equal(full.controls["decision_vector"], steps_result.controls["decision_vector"])
    assert len(full.history) == len(steps_result.history)


#: Two members that converge at the same iteration (20), so that the compacted steps keep
#: one batch size: the command compiles one batched step (the members of GAMMA and SPEED
#: finish two iterations apart, which compiles a second one, of one member).
CLI_VALUES = {"initial.flight_path_deg": [-1.0, -1.5], "initial.speed_mps": [4900.0, 4800.0]}


def test_cli_writes_the_files_and_summary_keys(tmp_path, capsys):
    path = _write(tmp_path, _batch_table(values=CLI_VALUES))
    out = tmp_path / "out"
    assert main(["optimise", str(path), "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    b = s["batch"]
    for key in ("single_wall_time_s", "per_member_wall_time_s", "batch_wall_time_s", "speedup", "compile_s",
                "members", "keys", "status_counts", "single_member", "single_minus_batch_member"):
        assert key in b, key
    assert b["members"] == 2 and b["keys"] == ["initial.flight_path_deg", "initial.speed_mps"]
    assert b["per_member_wall_time_s"] == pytest.approx(b["batch_wall_time_s"] / 2)
    assert b["single_wall_time_s"] > 0 and b["speedup"] == pytest.approx(b["single_wall_time_s"] / b["per_member_wall_time_s"])
    assert len(s["members"]) == 2 and s["members"][0]["status"] == "converged"
    # The keys other programs read, at the top level too.
    for key in ("single_wall_time_s", "per_member_wall_time_s"):
        assert s[key] == b[key]
    rows = (out / "members.csv").read_text().splitlines()
    assert rows[0].split(",")[:4] == ["initial.flight_path_deg", "initial.speed_mps", "status", "iterations"]
    assert len(rows) == 3
    c = np.load(out / "controls.npz")
    assert c["bank_nodes_deg"].shape == (2, 4) and c["t_final_s"].shape == (2,)
    for png in ("corridor_map.png", "member_controls.png", "convergence.png"):
        assert (out / png).stat().st_size > 1000, png
    assert "2 members: 2 converged" in capsys.readouterr().out


@pytest.mark.parametrize("batch, key", [
    ({"values": {"initial.flight_path_dg": [-1.0]}}, "batch.values.initial.flight_path_dg"),
    ({"values": {"initial.flight_path_deg": []}}, "batch.values.initial.flight_path_deg"),
    ({"values": {"controls.bank_deg.offset": [1.0]}}, "batch.values.controls.bank_deg.offset"),
    ({"values": {"initial.speed_mps": [5000.0, -1.0]}}, "batch.values.initial.speed_mps"),
    ({"values": {"initial.speed_mps": {"start": 1.0, "stop": 2.0}}}, "batch.values.initial.speed_mps.num"),
    ({"mode": "zip", "values": {"initial.speed_mps": [1.0, 2.0], "initial.flight_path_deg": [-1.0]}},
     "batch.values.initial.flight_path_deg"),
    ({"mode": "cartesian", "values": {"initial.speed_mps": [1.0]}}, "batch.mode"),
    ({"values": {}}, "batch.values"),
    ({"single_member": 3, "values": {"initial.speed_mps": [4000.0, 5000.0]}}, "batch.single_member"),
    ({"values": {"initial.speed_mps": [4000.0]}, "members": 3}, "batch.members"),
])
def test_bad_batch_exits_2_naming_file_and_key(tmp_path, capsys, batch, key):
    path = _write(tmp_path, batch)
    out = tmp_path / "out"
    assert main(["optimise", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(path) in err and f"'{key}'" in err, err
    assert not out.exists() or not any(out.iterdir())


def test_batch_needs_an_objective(tmp_path):
    data = read_toml(GLIDE)
    del data["objective"]
    data["batch"] = _batch_table()
    with pytest.raises(ConfigError, match="objective"):
        parse_batch(parse_config(data, source="x.toml"))


def test_shipped_corridor_config_is_valid():
    cfg = load_config(Path(__file__).parents[2] / "configs" / "shuttle_corridor.toml")
    spec = parse_batch(cfg)
    assert spec.members == 100 and spec.keys == ("initial.flight_path_deg", "initial.speed_mps")
