"""An unknown key's message suggests the nearest valid key, or lists the valid ones, at
every depth of a config: in the entries of string-keyed tables (``dispersion.vary``) too,
and never with an empty list."""

import pytest

from edla_jax.config import ConfigError, parse_config, parse_dispersion
from helpers import CONFIGS


def _dispersion_error(vary_entry: dict) -> ConfigError:
    import tomllib

    tables = tomllib.loads((CONFIGS / "apollo10_dispersion.toml").read_text())
    tables["dispersion"]["vary"] = {"initial.flight_path_deg": vary_entry}
    with pytest.raises(ConfigError) as err:
        parse_dispersion(parse_config(tables, source="c.toml"))
    return err.value


def test_a_misspelt_key_of_a_vary_entry_gets_a_did_you_mean():
    err = _dispersion_error({"distribution": "normal", "std\u2028": 0.1})
    assert err.key == "dispersion.vary.initial.flight_path_deg.std\u2028"
    assert "did you mean 'std'" in str(err) and "\n" not in str(err)


def test_an_unlike_key_of_a_vary_entry_lists_the_valid_ones():
    err = _dispersion_error({"distribution": "normal", "std": 0.1, "\x7f": 1.0})
    assert "expected one of: distribution, mean, std" in str(err)
