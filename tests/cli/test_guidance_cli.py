"""Guided commands: bad ``[guidance]`` tables exit 2 in one line naming the key, before
any work; a guided dispersion of a handful of samples writes the guided columns, the miss
statistics, the re-flown samples' histories and the figures, and resumes from its
checkpoints only for the same guidance. (The guided ``simulate`` runs on the shipped
guided configs in ``test_cli.py``.)"""

import json
from pathlib import Path

import numpy as np
import pytest

from edla_jax.cli import main
from edla_jax.config import ConfigError, parse_config, read_toml
from edla_jax.dispersion import GUIDED_OUTCOMES

ROOT = Path(__file__).resolve().parents[2]
APOLLO_GUIDED = ROOT / "configs" / "apollo10_guided.toml"
SAMPLES, BATCH = 8, 4


def _text(old: str | None = None, new: str | None = None) -> str:
    text = APOLLO_GUIDED.read_text()
    if old is not None:
        assert old in text, old
        text = text.replace(old, new, 1)
    return text


BAD = {
    # name: (edit of the shipped guided config, the key the message names, a word of the expectation)
    "misspelt key": (("predictor_dt_s = 16.0", "predictor_step_s = 16.0"), "guidance.predictor_step_s", "predictor_dt_s"),
    "period not a multiple of the step": (("period_s = 2.0 ", "period_s = 1.5 "), "guidance.period_s", "multiple"),
    "no target longitude": (("longitude_deg = 194.8501", ""), "guidance.target.longitude_deg", "missing"),
    "filter gain above one": (("hold_speed_mps = 300.0", "filter_gain = 3.0\nhold_speed_mps = 300.0"),
                              "guidance.filter_gain", "<= 1"),
    "unknown law": (('law = "predictor_corrector"', 'law = "apollo"'), "guidance.law", "reference_tracking"),
    "heading widths on a crossrange corridor": (("width_at_zero_m = 500.0", "width_at_zero_deg = 1.0"),
                                                "guidance.corridor.width_at_zero_deg", "crossrange"),
    "negative navigation error": (("altitude_m = 100.0\nposition_m", "altitude_m = -100.0\nposition_m"),
                                  "guidance.navigation.altitude_m", ">= 0"),
}


@pytest.mark.parametrize("command", ["simulate", "dispersion"])
@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_guidance_exits_2_naming_the_key_before_any_work(case, command, tmp_path, capsys):
    (old, new), key, expected = BAD[case]
    path = tmp_path / "guided.toml"
    path.write_text(_text(old, new))
    out = tmp_path / "out"
    assert main([command, str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert str(path) in err and f"'{key}'" in err and expected in err, err
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


@pytest.fixture(scope="module")
def guided_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("guided")
    out = folder / "out"
    # The dispersion's own figures are drawn (and tested) without guidance; the guided
    # ones are drawn from the files below.
    code = main(["dispersion", str(APOLLO_GUIDED), "--samples", str(SAMPLES), "--batch-size", str(BATCH),
                 "--out", str(out), "--no-plots"])
    return code, out


@pytest.mark.slow  # the guided dispersion run; tests/guidance flies the closed loop by default
def test_guided_dispersion_reports_miss_statistics(guided_run, capsys):
    code, out = guided_run
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    g = summary["guidance"]
    assert g["law"] == "predictor_corrector" and g["target"]["latitude_deg"] == -15.4121
    assert summary["integrator"] == "guided" and summary["successful"] == SAMPLES
    miss = g["miss_m"]
    assert miss["count"] == SAMPLES and set(miss["percentiles"]) == {"50", "90", "95", "99"}
    assert 0.0 < miss["percentiles"]["50"] <= miss["percentiles"]["95"] <= miss["percentiles"]["99"] <= miss["max"]
    assert miss["max"] < 20_000.0  # closed loop: within km of the target (open loop: ~240 km)
    assert g["reversals"]["max"] >= 1
    assert g["load_factor_exceedance"]["limit"] == 10.0 and g["load_factor_exceedance"]["samples"] == SAMPLES
    assert summary["config"]["guidance"]["target"]["altitude_m"] == 5683.0  # resolved: defaults filled in
    assert summary["statistics"]["miss_m"]["count"] == SAMPLES

    samples = np.load(out / "samples.npz")
    for name in GUIDED_OUTCOMES:
        assert name in samples.files and samples[name].shape == (SAMPLES,), name
    assert np.max(samples["miss_m"]) == pytest.approx(miss["max"])
    assert not (out / "checkpoints").exists()


@pytest.mark.slow  # the guided dispersion run; tests/guidance flies the closed loop by default
def test_guided_dispersion_reflies_samples_with_their_histories(guided_run):
    _, out = guided_run
    samples = np.load(out / "samples.npz")
    histories = np.load(out / "guidance_histories.npz")
    index = histories["sample_index"]
    summary = json.loads((out / "summary.json").read_text())
    assert list(index) == summary["guidance"]["history_samples"] and len(index) == 5 and len(set(index)) == 5
    # The same samples as the dispersion's (inputs and navigation errors drawn alike): one
    # program flies them alone, another batched, so they agree to the rounding the loop
    # amplifies over 2,300 km (cm).
    np.testing.assert_allclose(histories["miss_m"], samples["miss_m"][index], rtol=0.0, atol=1.0)
    assert samples["miss_m"][index].min() == samples["miss_m"].min()
    assert samples["miss_m"][index].max() == samples["miss_m"].max()
    t, command, bank = histories["t_s"], histories["command_rad"], histories["bank_rad"]
    assert t.shape == command.shape == bank.shape and t.shape[0] == 5
    flown = np.isfinite(t)
    assert np.all(np.isfinite(command[flown])) and np.all(np.abs(bank[flown]) <= np.pi)

    from edla_jax.plots import plot_guided_dispersion

    names = plot_guided_dispersion(dict(samples), summary, dict(histories), lambda name: out.parent / name)
    assert names == ["guided_footprint.png", "miss_histogram.png", "bank_histories.png"]
    for png in names:
        assert (out.parent / png).read_bytes().startswith(b"\x89PNG"), png


def _guided_config(**guidance):
    data = read_toml(APOLLO_GUIDED)
    data["guidance"].update(guidance)
    return parse_config(data, source=str(APOLLO_GUIDED))


@pytest.mark.slow  # the guided dispersion run; tests/guidance flies the closed loop by default
def test_guided_checkpoints_resume_only_for_the_same_guidance(guided_run, tmp_path):
    from edla_jax.jobs import run_dispersion

    _, out = guided_run
    folder = tmp_path / "checkpoints"
    first = run_dispersion(_guided_config(), samples=SAMPLES, batch_size=BATCH, checkpoint_dir=folder, history_samples=0)
    assert len(list(folder.glob("samples_*.ckpt"))) == SAMPLES // BATCH
    # samples.npz keeps the outcomes in float32.
    np.testing.assert_array_equal(first.samples["miss_m"].astype(np.float32), np.load(out / "samples.npz")["miss_m"])
    again = run_dispersion(_guided_config(), samples=SAMPLES, batch_size=BATCH, checkpoint_dir=folder, resume=True,
                           history_samples=0)
    assert again.summary["resumed_samples"] == SAMPLES
    for name in ("miss_m", "reversals", "peak_load_factor_g"):
        np.testing.assert_array_equal(again.samples[name], first.samples[name])
    with pytest.raises(ConfigError, match="different config"):
        run_dispersion(_guided_config(filter_gain=0.2), samples=SAMPLES, batch_size=BATCH, checkpoint_dir=folder,
                       resume=True, history_samples=0)


@pytest.mark.slow  # the guided dispersion run; tests/guidance flies the closed loop by default
def test_a_guided_sample_reflies_to_its_landing_point(guided_run):
    from edla_jax.config import load_config
    from edla_jax.jobs import refly_sample

    _, out = guided_run
    with np.load(out / "samples.npz") as s:
        row = {k: s[k][3] for k in s.files}
    again = refly_sample(load_config(APOLLO_GUIDED), int(row["sample_index"]))
    assert again["status"][0] == row["status"]
    # Flown alone rather than batched, with the same inputs and navigation error: the loop
    # amplifies the two programs' rounding to centimetres (1e-8 rad is 6 cm).
    for key in ("final_lon_rad", "final_lat_rad"):
        assert abs(again[key][0] - row[key]) < 1e-8, key
    assert abs(again["miss_m"][0] - row["miss_m"]) < 0.1
