"""Aero tables read from a CSV file named in the config: the same model as the inline
table, and every malformed file refused in one line naming ``<table>.file``."""

import copy

import numpy as np
import pytest
from helpers import CONFIGS

from edla_jax.config import ConfigError, aero_of, parse_config, read_toml
from edla_jax.config.ascent import parse_ascent_config

STARDUST = read_toml(CONFIGS / "stardust.toml")
SATURN = read_toml(CONFIGS / "saturn_v.toml")


def _entry(tmp_path, text: str, **extra):
    (tmp_path / "aero.csv").write_text(text)
    data = copy.deepcopy(STARDUST)
    data["vehicle"]["aero"] = {"model": "table", "file": "aero.csv", **extra}
    return parse_config(data, source=str(tmp_path / "entry.toml"))


def test_a_two_dimensional_csv_in_any_row_order_is_the_inline_table(tmp_path):
    rng = np.random.default_rng(0)
    alpha, mach = [0.0, 10.0, 20.0], [0.5, 2.0, 5.0, 10.0]
    lift, drag = rng.uniform(-1, 1, (3, 4)).round(6), rng.uniform(0.5, 2, (3, 4)).round(6)
    rows = [(a, m, lift[i, j], drag[i, j]) for i, a in enumerate(alpha) for j, m in enumerate(mach)]
    rng.shuffle(rows)
    text = "# a comment line\nmach,alpha_deg,drag,lift\n" + "".join(f"{m},{a},{d},{l}\n" for a, m, l, d in rows)
    cfg = _entry(tmp_path, text, interpolation="hermite")
    inline = copy.deepcopy(STARDUST)
    inline["vehicle"]["aero"] = {"model": "table", "alpha_deg": alpha, "mach": mach, "lift": lift.tolist(),
                                 "drag": drag.tolist(), "interpolation": "hermite"}
    expected, got = aero_of(parse_config(inline).vehicle.aero), aero_of(cfg.vehicle.aero)
    for name in ("alpha_deg", "mach", "lift", "drag"):
        np.testing.assert_array_equal(getattr(got, name), getattr(expected, name))
    assert got.interpolation == "hermite" and cfg.vehicle.aero.file == "aero.csv"


def test_a_mach_only_csv_is_a_single_row_without_lift(tmp_path):
    cfg = _entry(tmp_path, "mach,drag\n10.5,1.515\n12.2,1.4992\n17.1,1.4939\n")
    aero = aero_of(cfg.vehicle.aero)
    np.testing.assert_array_equal(aero.alpha_deg, [0.0])
    np.testing.assert_array_equal(aero.drag, [[1.515, 1.4992, 1.4939]])
    np.testing.assert_array_equal(aero.lift, [[0.0, 0.0, 0.0]])


def test_an_ascent_config_reads_its_drag_table_from_a_file_beside_it(tmp_path):
    aero = SATURN["vehicle"]["aero"]
    (tmp_path / "drag.csv").write_text("mach,drag\n" + "".join(f"{m},{d}\n" for m, d in zip(aero["mach"], aero["drag"][0])))
    data = copy.deepcopy(SATURN)
    data["vehicle"]["aero"] = {"model": "table", "file": "drag.csv"}
    got = aero_of(parse_ascent_config(data, source=str(tmp_path / "ascent.toml")).aero)
    expected = aero_of(parse_ascent_config(copy.deepcopy(SATURN)).aero)
    np.testing.assert_array_equal(got.drag, expected.drag)
    np.testing.assert_array_equal(got.mach, expected.mach)


MALFORMED = {
    "no such file": (None, "vehicle.aero.file", "readable CSV"),
    "empty": ("", "vehicle.aero.file", "empty"),
    "no drag column": ("mach,lift\n1,0.1\n", "vehicle.aero.file", "'drag' column"),
    "unknown column": ("mach,drag,cm\n1,1,0\n", "vehicle.aero.file", "header"),
    "not a number": ("mach,drag\n1,1.2\n2,abc\n", "vehicle.aero.file", "line 3"),
    "nan": ("mach,drag\n1,nan\n", "vehicle.aero.file", "finite"),
    "short row": ("mach,drag\n1\n", "vehicle.aero.file", "2 values"),
    "duplicate pair": ("mach,drag\n1,1.0\n1,1.1\n", "vehicle.aero.file", "twice"),
    "incomplete grid": ("alpha_deg,mach,drag\n0,1,1.0\n0,2,1.0\n5,1,1.0\n", "vehicle.aero.file", "full grid"),
    "not UTF-8": (b"mach,drag\n1,\xff\n", "vehicle.aero.file", "UTF-8"),
}


@pytest.mark.parametrize("case", MALFORMED)
def test_a_malformed_file_is_one_line_naming_the_key(tmp_path, case):
    content, key, expected = MALFORMED[case]
    data = copy.deepcopy(STARDUST)
    data["vehicle"]["aero"] = {"model": "table", "file": "aero.csv"}
    if isinstance(content, bytes):
        (tmp_path / "aero.csv").write_bytes(content)
    elif content is not None:
        (tmp_path / "aero.csv").write_text(content)
    with pytest.raises(ConfigError) as err:
        parse_config(data, source=str(tmp_path / "entry.toml"))
    assert err.value.key == key and expected in str(err.value) and "\n" not in str(err.value), str(err.value)


def test_a_file_beside_inline_breakpoints_or_on_another_model_is_refused(tmp_path):
    (tmp_path / "aero.csv").write_text("mach,drag\n1,1\n2,1\n")
    data = copy.deepcopy(STARDUST)
    data["vehicle"]["aero"] = {"model": "table", "file": "aero.csv", "mach": [1.0, 2.0]}
    with pytest.raises(ConfigError, match=r"vehicle\.aero\.mach.*not both"):
        parse_config(data, source=str(tmp_path / "entry.toml"))
    data["vehicle"]["aero"] = {"model": "constant", "drag_coefficient": 1.0, "file": "aero.csv"}
    with pytest.raises(ConfigError, match=r"vehicle\.aero\.file.*model = \"table\""):
        parse_config(data, source=str(tmp_path / "entry.toml"))


MSL = read_toml(CONFIGS / "msl.toml")


def _atmosphere(tmp_path, **atmosphere):
    data = copy.deepcopy(MSL)
    data["atmosphere"] = {"model": "table", "gas_constant_J_kgK": 190.8, "heat_capacity_ratio": 1.29, **atmosphere}
    return parse_config(data, source=str(tmp_path / "mars.toml"))


def test_an_atmosphere_csv_in_any_row_order_is_the_inline_table(tmp_path):
    rows = [(2172.0, 0.01187, 209.39), (9921.0, 0.006113, 192.08), (4825.0, 0.009509, 203.59)]
    (tmp_path / "mars.csv").write_text("# a profile\ntemperature_K,altitude_m,density_kg_m3\n"
                                       + "".join(f"{t},{h},{d}\n" for h, d, t in rows))
    from_file = _atmosphere(tmp_path, file="mars.csv")
    ordered = sorted(rows)
    inline = _atmosphere(tmp_path, table={"altitude_m": [r[0] for r in ordered], "density_kg_m3": [r[1] for r in ordered],
                                          "temperature_K": [r[2] for r in ordered]})
    assert from_file.atmosphere.table == inline.atmosphere.table
    from edla_jax.config import build_atmosphere
    air = build_atmosphere(from_file)(5000.0)
    assert 0.006113 < float(air.density_kg_m3) < 0.01187


def test_the_shipped_mars_profile_is_read_and_falls_with_altitude():
    cfg = parse_config(read_toml(CONFIGS / "msl_tes_atmosphere.toml"), source=str(CONFIGS / "msl_tes_atmosphere.toml"))
    table = cfg.atmosphere.table
    assert len(table.altitude_m) == 27 and table.altitude_m[0] == 2172.0 and table.altitude_m[-1] == 57546.0
    assert all(b < a for a, b in zip(table.density_kg_m3, table.density_kg_m3[1:]))


@pytest.mark.parametrize("atmosphere,key,expected", [
    (dict(file="missing.csv"), "atmosphere.file", "readable CSV"),
    (dict(file="mars.csv", table={"altitude_m": [0.0, 1.0], "density_kg_m3": [1.0, 0.5], "temperature_K": [200.0, 200.0]}),
     "atmosphere.table", "not both"),
    (dict(table={"altitude_m": [0.0, 1.0, 2.0], "density_kg_m3": [1.0, 0.5], "temperature_K": [200.0, 200.0, 200.0]}),
     "atmosphere.table.density_kg_m3", "one per altitude_m"),
    (dict(table={"altitude_m": [1.0, 0.0], "density_kg_m3": [1.0, 0.5], "temperature_K": [200.0, 200.0]}),
     "atmosphere.table.altitude_m", "increasing"),
    (dict(), "atmosphere.table", ""),
])
def test_a_bad_atmosphere_table_is_one_line_naming_the_key(tmp_path, atmosphere, key, expected):
    (tmp_path / "mars.csv").write_text("altitude_m,density_kg_m3,temperature_K\n0,1,200\n1000,0.9,199\n")
    with pytest.raises(ConfigError) as err:
        _atmosphere(tmp_path, **atmosphere)
    assert err.value.key == key and expected in str(err.value) and "\n" not in str(err.value), str(err.value)


def test_an_atmosphere_table_needs_its_gas_constant(tmp_path):
    data = copy.deepcopy(MSL)
    data["atmosphere"] = {"model": "table", "heat_capacity_ratio": 1.29,
                          "table": {"altitude_m": [0.0, 1.0], "density_kg_m3": [1.0, 0.5], "temperature_K": [200.0, 200.0]}}
    with pytest.raises(ConfigError, match="gas_constant_J_kgK"):
        parse_config(data, source=str(tmp_path / "mars.toml"))
