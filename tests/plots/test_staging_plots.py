"""The staging figures, checked on the figure objects: no negative bar, units in the
legends, the chosen design marked (no image comparison)."""

from pathlib import Path

import numpy as np
import pytest
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle
from matplotlib.text import Text

from edla_jax.config import load_ascent_config, parse_ascent_config
from edla_jax.jobs import run_staging
from edla_jax.plots import plot_staging, staging_figures
from edla_jax.plots.style import LABELS

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


@pytest.fixture(scope="module")
def figures():
    summary = run_staging(load_ascent_config(CONFIGS / "staging_saturn_v.toml")).summary
    return summary, staging_figures(summary)


def _bars(ax):
    return [p for p in ax.patches if isinstance(p, Rectangle)]


def test_stage_masses_have_no_negative_bar_and_lead_with_the_design(figures):
    summary, figs = figures
    ax = figs["staging_stage_masses.png"].axes[0]
    heights = [bar.get_height() for bar in _bars(ax)]
    assert heights and min(heights) >= 0.0
    # The chosen design's bars, in tonnes, first.
    np.testing.assert_allclose(heights[:3], np.asarray(summary["design"]["stage_masses_kg"]) / 1e3)
    legend = ax.get_legend()
    labels = [t.get_text() for t in legend.get_texts()]
    assert labels[0].startswith("chosen design (gradient)") and labels[0].endswith(" t")
    assert legend.get_title().get_text().endswith(" (t)") and ax.get_ylabel() == LABELS["stage_mass"] == "stage gross mass (t)"
    # The infeasible Lagrange optimum (a negative S-IC) is named, not drawn.
    assert not any(label.startswith("lagrange") for label in labels)
    texts = [t.get_text() for t in figs["staging_stage_masses.png"].findobj(Text)]
    assert any("lagrange: infeasible: S-IC has negative mass" in t for t in texts)


def test_total_against_delta_v_marks_the_chosen_design(figures):
    summary, figs = figures
    ax = figs["staging_total_vs_delta_v.png"].axes[0]
    marked = [line for line in ax.get_lines() if line.get_label().startswith("chosen design")]
    assert len(marked) == 1
    x, y = marked[0].get_data()
    assert x[0] == pytest.approx(summary["required_delta_v_mps"] / 1e3)
    assert y[0] == pytest.approx(summary["design"]["total_to_payload"])
    labels = [line.get_label() for line in ax.get_lines() if isinstance(line, Line2D)]
    assert any("km/s" in label for label in labels) and ax.get_xlabel() == LABELS["delta_v"] == "delta-v (km/s)"
    assert any("(infeasible)" in label for label in labels)  # the Lagrange reference, labelled


def test_without_a_payload_mass_the_bars_are_weight_ratios(tmp_path):
    data = {"staging": {"delta_v_mps": 9300.0, "methods": ["lagrange", "closed_form"]},
            "stages": [{"isp_s": x, "structural_ratio": b} for x, b in ((300.0, 0.08), (350.0, 0.10), (420.0, 0.12))]}
    summary = run_staging(parse_ascent_config(data, "x.toml")).summary
    figs = staging_figures(summary)
    ax = figs["staging_stage_masses.png"].axes[0]
    assert ax.get_ylabel() == "stage weight / payload weight"
    assert min(bar.get_height() for bar in _bars(ax)) > 0
    assert plot_staging(summary, lambda name: tmp_path / name) == list(figs)
    assert all((tmp_path / name).stat().st_size > 1000 for name in figs)


def test_the_staging_figures_data_is_for_the_helper_and_draws_the_same_figures(figures, tmp_path):
    # What the staging command hands its figure helper: the summary and the theory's
    # curves, computed beforehand, with no object of JAX's (the helper imports none); the
    # figures drawn from them are those drawn from the summary alone.
    from edla_jax.plots import helper
    from edla_jax.plots.ascent_data import staging_curves

    summary, _ = figures
    curves = staging_curves(summary)
    helper._dumps_without_jax(("edla_jax.plots.ascent", "plot_staging", (summary,), {"curves": curves}))
    for name, given in (("alone", None), ("given", curves)):
        (tmp_path / name).mkdir()
        plot_staging(summary, lambda n, d=tmp_path / name: d / n, curves=given)
    assert sorted(p.name for p in (tmp_path / "alone").iterdir()) == ["staging_stage_masses.png",
                                                                       "staging_total_vs_delta_v.png"]
    for png in (tmp_path / "alone").iterdir():
        assert png.read_bytes() == (tmp_path / "given" / png.name).read_bytes()
