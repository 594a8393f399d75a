"""The ``[wind]`` table: inline or from a CSV file, validated with one-line errors, and
refused by the commands that do not fly winds."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from edla_jax.cli import main
from edla_jax.config import ConfigError, build_problem, parse_config, parse_dispersion, read_toml

ROOT = Path(__file__).resolve().parents[2]


def _stardust(**tables):
    data = read_toml(ROOT / "configs" / "stardust_to_ground.toml")
    data.update(tables)
    return data


def test_inline_wind_table_builds_the_profile():
    wind = build_problem(parse_config(_stardust(wind={"altitude_m": [0.0, 10_000.0], "east_mps": [5.0, 25.0],
                                                      "north_mps": [0.0, -4.0]}))).wind
    east, north = wind(np.array([0.0, 5000.0, 20_000.0]))
    np.testing.assert_allclose(np.asarray(east)[[0, 2]], [5.0, 25.0])  # the ends are held outside
    assert 5.0 < float(east[1]) < 25.0 and -4.0 < float(north[1]) < 0.0


def test_wind_from_a_csv_file_relative_to_the_config(tmp_path):
    (tmp_path / "winds.csv").write_text("altitude_m,east_mps,north_mps\n10000,25,-4\n0,5,0\n")
    config = tmp_path / "flight.toml"
    data = _stardust(wind={"file": "winds.csv"})
    cfg = parse_config(data, source=str(config))
    np.testing.assert_allclose(np.asarray(build_problem(cfg).wind.altitude_m), [0.0, 10_000.0])  # sorted


@pytest.mark.parametrize("wind, key", [
    ({"altitude_m": [0.0, 1.0], "east_mps": [1.0], "north_mps": [0.0, 0.0]}, "wind.east_mps"),
    ({"altitude_m": [1.0, 0.0], "east_mps": [1.0, 1.0], "north_mps": [0.0, 0.0]}, "wind.altitude_m"),
    ({"altitude_m": [0.0], "east_mps": [1.0]}, "wind.north_mps"),
    ({"altitude_m": [0.0], "east_mps": [1.0], "north_mps": [0.0], "speed": 3.0}, "wind.speed"),
    ({"file": "missing.csv"}, "wind.file"),
])
def test_bad_wind_tables_name_the_key(wind, key, tmp_path):
    with pytest.raises(ConfigError) as err:
        parse_config(_stardust(wind=wind), source=str(tmp_path / "flight.toml"))
    assert err.value.key == key and "\n" not in str(err.value)


def test_an_unguided_dispersion_flies_a_wind_and_disperses_it():
    data = read_toml(ROOT / "configs" / "msl_dispersion.toml")
    data["wind"] = {"altitude_m": [0.0, 20_000.0], "east_mps": [5.0, 30.0], "north_mps": [0.0, 0.0]}
    data["dispersion"] = dict(data["dispersion"], wind={"sigma_mps": 5.0, "correlation_length_m": 4000.0})
    spec, model = parse_dispersion(parse_config(data, source="msl.toml"))
    assert spec.wind.sigma_mps == 5.0 and model.wind is not None and model.wind.num_nodes > 10
    # A correlation length that would make a huge covariance is refused up front.
    data["dispersion"]["wind"] = {"sigma_mps": 5.0, "correlation_length_m": 0.001}
    with pytest.raises(ConfigError) as err:
        parse_dispersion(parse_config(data, source="msl.toml"))
    assert err.value.key == "dispersion.wind.correlation_length_m" and "at least" in str(err.value)


def test_commands_that_fly_still_air_refuse_a_wind(tmp_path, capsys):
    data = read_toml(ROOT / "configs" / "apollo10_guided.toml")
    data["wind"] = {"altitude_m": [0.0], "east_mps": [10.0], "north_mps": [0.0]}
    from edla_jax.config import parse_guidance

    with pytest.raises(ConfigError, match="wind") as err:
        parse_guidance(parse_config(data, source="apollo.toml"))
    assert err.value.key == "wind"
    text = (ROOT / "configs" / "shuttle_crossrange.toml").read_text()
    path = tmp_path / "windy.toml"
    path.write_text(text + "\n[wind]\naltitude_m = [0.0]\neast_mps = [10.0]\nnorth_mps = [0.0]\n")
    assert main(["check", str(path)]) == 2
    assert "key 'wind'" in capsys.readouterr().err
