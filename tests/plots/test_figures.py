"""edla-jax figures: every figure of the notes written as a PNG, all together, with the
full-EOM overlays; the overlay data themselves checked against the closed forms."""

import numpy as np
import pytest

from edla_jax.theory import entry_theory as et
from edla_jax import cli
from edla_jax.plots.lecture_figures import FIGURE_NAMES, compute_overlays, figure_2_1, run_figures

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def overlays():
    return compute_overlays(quick=True)


@pytest.mark.slow
def test_vacuum_burns_give_the_ideal_velocity_increment(overlays):
    """The full EOM in force-free vacuum reproduce Tsiolkovsky, -log(eps(1-lambda)+lambda)
    (flown by RK4 at 0.25 s, whose error is below 1e-9 of dv / (g0 Isp); 1e-7 allows for
    the start speed of 1 m/s being subtracted exactly and the rest, and a wrong mass flow
    or thrust is off by percents)."""
    from edla_jax.theory.rocket import ideal_velocity_increment_mps

    for eps, (lam, dv) in overlays.rockets.items():
        np.testing.assert_allclose(dv, np.asarray(ideal_velocity_increment_mps(eps, lam, 300.0)) / (9.80665 * 300.0), rtol=1e-7)


@pytest.mark.slow  # the overlays' two vmapped batches take most of a minute to compile; the figures without them run by default
def test_overlay_glides_and_entries_are_near_the_theory(overlays):
    """Sanity of the overlays: glides started on the equilibrium stay within 5% of Zbar(u) for
    u in (0.2, 0.9) (the study finds at most 2.4% for E >= 1); the -89 deg entry's peak
    deceleration is within 5% of Allen–Eggers (gravity adds ~3% at 7.5 km/s)."""
    for e, h in overlays.glides.items():
        band = (h["u"] > 0.2) & (h["u"] < 0.9)
        ratio = h["z"][band] / np.asarray(et.glide_altitude_variable(h["u"][band], 900.0, e))
        assert np.all(np.abs(ratio - 1) < 0.05), (e, ratio.min(), ratio.max())
    h = overlays.ballistic[-89.0]
    peak = h["deceleration_mps2"].max()
    assert abs(peak / float(et.ballistic_max_deceleration_mps2(h["v_mps"][0], 6371e3 / 900, np.deg2rad(-89.0))) - 1) < 0.05


@pytest.mark.slow  # the overlays' two vmapped batches take most of a minute to compile; the figures without them run by default
def test_run_figures_writes_every_png(tmp_path, overlays, monkeypatch):
    from edla_jax.plots import lecture_figures as figures

    monkeypatch.setattr(figures, "compute_overlays", lambda quick=False: overlays)
    paths = run_figures(tmp_path, numeric=True, quick=True)
    names = sorted(p.name for p in paths)
    assert names == sorted([*FIGURE_NAMES, "tables.md"])
    for name in FIGURE_NAMES:
        data = (tmp_path / name).read_bytes()
        assert data.startswith(PNG_SIGNATURE) and len(data) > 20_000
    assert "Table 2.3" in (tmp_path / "tables.md").read_text()


def test_cli_figures_analytic_only(tmp_path, monkeypatch, capsys):
    """The CLI command writes the folder atomically; without overlays it needs no simulation."""
    from edla_jax.plots import lecture_figures as figures

    monkeypatch.setattr(figures, "compute_overlays", lambda quick=False: None)
    out = tmp_path / "figs"
    assert cli.main(["figures", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted([*FIGURE_NAMES, "tables.md"])
    assert "wrote 7 files" in capsys.readouterr().out


def test_a_single_figure_without_overlays(tmp_path):
    figure_2_1(tmp_path / "f.png")
    assert (tmp_path / "f.png").read_bytes().startswith(PNG_SIGNATURE)
