"""``toml_text`` writes a config table that ``tomllib`` reads back to the same values."""

import tomllib

import pytest

from edla_jax.io import toml_text


def test_a_table_reads_back_to_the_same_values():
    table = {"law": 'pre"dictor', "on": True, "n": 3, "x": 0.1 + 0.2, "tiny": 1e-300, "neg": -5e20,
             "list": [1.0, 2, 3.5e-7], "dotted.key": 2.0, "inline": {"a": [0.0, 1.0]},
             "sub": {"k": "v", "deeper": {"z": 1.5}}, "absent": None}
    text = toml_text("guidance", table, "two\nlines")
    assert text.startswith("# two\n# lines\n[guidance]\n")
    back = tomllib.loads(text)["guidance"]
    expected = {k: v for k, v in table.items() if v is not None}
    assert back == expected
    assert back["x"] == 0.1 + 0.2  # the shortest repr reads back as the same double


def test_a_value_toml_cannot_hold_is_refused():
    with pytest.raises(ValueError, match="finite"):
        toml_text("t", {"x": float("inf")})
    with pytest.raises(TypeError):
        toml_text("t", {"x": object()})
