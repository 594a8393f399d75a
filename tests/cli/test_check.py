"""``edla-jax check`` validates a config for every command that reads it and runs nothing;
``--version`` answers with the installed version."""

from importlib.metadata import version
from pathlib import Path

import pytest

from edla_jax.cli import main

ROOT = Path(__file__).resolve().parents[2]
ALL_CONFIGS = sorted((ROOT / "configs").glob("*.toml"))


@pytest.mark.parametrize("config", ALL_CONFIGS, ids=lambda p: p.stem)
def test_every_shipped_config_checks(config, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # nothing may be written, here or anywhere
    assert main(["check", str(config)]) == 0
    line = capsys.readouterr().out.strip()
    assert line.startswith(f"{config}: valid for ") and "\n" not in line
    assert list(tmp_path.iterdir()) == []


def test_the_commands_each_config_is_valid_for_are_named(capsys):
    for name, expected in (("apollo_robust", "simulate, optimise (robust), dispersion"),
                           ("shuttle_crossrange", "simulate, optimise"), ("saturn_v", "ascent, staging"),
                           ("staging_saturn_v", "staging"),
                           ("apollo10_guided", "simulate, dispersion, tune")):
        assert main(["check", str(ROOT / "configs" / f"{name}.toml")]) == 0
        assert capsys.readouterr().out.strip().endswith(f"valid for {expected}")


def test_a_bad_table_of_a_later_command_is_caught_without_running_it(tmp_path, capsys):
    text = (ROOT / "configs" / "apollo10_dispersion.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("[dispersion]\n", "[dispersion]\nsampels = 3\n", 1))
    assert main(["check", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert "dispersion.sampels" in err and "\n" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


def test_version_answers_with_the_installed_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out.strip() == f"edla-jax {version('edla_jax')}"


def test_three_independent_mistakes_give_three_lines(tmp_path, capsys):
    text = (ROOT / "configs" / "apollo10.toml").read_text()
    bad = tmp_path / "bad.toml"
    # A misspelt key (reported once: not also as its intended name missing), a negative
    # mass and a word for a number.
    text = text.replace("reference_area_m2", "refrence_area_m2", 1).replace("mass_kg = ", "mass_kg = -", 1)
    text = text.replace("speed_mps = 11067.15", 'speed_mps = "fast"', 1)
    bad.write_text(text)
    assert main(["check", str(bad)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 3, lines
    assert "vehicle.refrence_area_m2" in lines[0] and "did you mean 'reference_area_m2'" in lines[0]
    assert any("vehicle.mass_kg" in line and "> 0" in line for line in lines)
    assert any("initial.speed_mps" in line and "number" in line for line in lines)
