import jax

jax.config.update("jax_enable_x64", True)

import numpy as np
import pytest

from edla_jax.io import TRAJECTORY_ARRAY_NAMES, ResultWriter
from edla_jax.plots.trajectory import (
    plot_altitude_speed,
    plot_controls,
    plot_ground_track,
    plot_time_histories,
    plot_trajectory,
)

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
FIGURES = ["altitude_speed.png", "time_histories.png", "ground_track.png", "controls.png"]
LIMITS = {"max_heat_rate_W_m2": 7e5, "max_load_factor_g": 4.0, "max_dynamic_pressure_Pa": 3e4}


def synthetic_arrays(n=200, t_final=600.0):
    """trajectory.npz-shaped arrays of a plausible entry (a heat pulse, a load peak),
    crossing the antimeridian so the ground track's unwrapping is exercised."""
    t = np.linspace(0.0, t_final, n)
    s = t / t_final
    h = 120e3 * (1 - s) ** 1.5
    v = 7500.0 * (1 - 0.95 * s**2)
    pulse = np.exp(-(((s - 0.4) / 0.12) ** 2))
    return {
        "t_s": t,
        "h_m": h,
        "lon_rad": np.angle(np.exp(1j * (np.pi - 0.05 + 0.1 * s))),
        "lat_rad": -0.3 + 0.2 * s,
        "v_mps": v,
        "gamma_rad": -0.1 * (1 + s),
        "psi_rad": 1.2 + 0.1 * s,
        "m_kg": np.full(n, 5000.0),
        "alpha_rad": np.radians(20.0 + 5.0 * s),
        "sigma_rad": np.radians(60.0 - 120.0 * s),
        "heat_rate_W_m2": 8e5 * pulse,
        "heat_load_J_m2": np.cumsum(8e5 * pulse) * (t_final / max(n - 1, 1)),
        "dynamic_pressure_Pa": 2.5e4 * np.exp(-(((s - 0.55) / 0.15) ** 2)),
        "load_factor_g": 4.5 * np.exp(-(((s - 0.55) / 0.15) ** 2)),
        "mach": v / 300.0,
    }


def _assert_png(path):
    data = path.read_bytes()
    assert len(data) > 1000
    assert data.startswith(PNG_SIGNATURE)


def test_plot_trajectory_writes_all_pngs(tmp_path):
    arrays = synthetic_arrays()
    assert set(arrays) == set(TRAJECTORY_ARRAY_NAMES)
    names = plot_trajectory(arrays, lambda name: tmp_path / name, limits=LIMITS)
    assert names == FIGURES
    for name in names:
        _assert_png(tmp_path / name)


def test_the_parts_of_a_figure_call_draw_each_of_its_figures_once(tmp_path):
    # Parts (k, n) split a call's figures between n processes: every figure in one part,
    # the same pixels as drawn whole.
    from edla_jax.plots.style import of_part

    arrays = synthetic_arrays()
    for folder in ("whole", "2", "3"):
        (tmp_path / folder).mkdir()
    whole = plot_trajectory(arrays, lambda name: tmp_path / "whole" / name, limits=LIMITS)
    for n in (2, 3):
        parts = [plot_trajectory(arrays, lambda name: tmp_path / f"{n}" / name, limits=LIMITS, part=(k, n))
                 for k in range(n)]
        assert sorted(name for part in parts for name in part) == sorted(whole)
        assert parts[0] == whole[::n]
        for name in whole:
            assert (tmp_path / f"{n}" / name).read_bytes() == (tmp_path / "whole" / name).read_bytes(), name
    assert of_part("abcde", (1, 2)) == ["b", "d"] and of_part("ab", None) == ["a", "b"]
    for bad in ((2, 2), (-1, 2), (0, 0)):
        with pytest.raises(ValueError, match="0 <= k < n"):
            of_part("ab", bad)


def test_plot_trajectory_through_the_result_writer(tmp_path):
    out = tmp_path / "out"
    with ResultWriter(out) as w:
        names = plot_trajectory(synthetic_arrays(), w.path)
    assert sorted(p.name for p in out.iterdir()) == sorted(names)
    for name in names:
        _assert_png(out / name)


@pytest.mark.parametrize("n", [1, 2])
def test_degenerate_trajectories_still_plot(tmp_path, n):
    arrays = synthetic_arrays(n=n)
    arrays["heat_rate_W_m2"] = np.zeros(n)  # constant colour value
    for name in plot_trajectory(arrays, lambda name: tmp_path / name, limits={}):
        _assert_png(tmp_path / name)


def test_non_finite_values_do_not_break_the_plots(tmp_path):
    arrays = synthetic_arrays()
    arrays["heat_rate_W_m2"][-1] = np.nan
    arrays["load_factor_g"][-3:] = np.inf
    for name in plot_trajectory(arrays, lambda name: tmp_path / name, limits=LIMITS):
        _assert_png(tmp_path / name)


def test_individual_plot_functions(tmp_path):
    arrays = synthetic_arrays()
    plot_altitude_speed(arrays, tmp_path / "a.png")
    plot_time_histories(arrays, tmp_path / "b.png", limits={"max_load_factor_g": 4.0})
    plot_ground_track(arrays, tmp_path / "c.png")
    plot_controls(arrays, tmp_path / "d.png")
    for name in "abcd":
        _assert_png(tmp_path / f"{name}.png")


def test_limit_lines_change_the_figure(tmp_path):
    arrays = synthetic_arrays()
    plot_time_histories(arrays, tmp_path / "plain.png")
    plot_time_histories(arrays, tmp_path / "limits.png", limits=LIMITS)
    assert (tmp_path / "plain.png").read_bytes() != (tmp_path / "limits.png").read_bytes()


def test_long_trajectories_give_every_figure(tmp_path):
    """5,000 points (a fine save grid) draw every figure; how long that takes is
    measured by experiments/bench_plots.py against bare matplotlib, not here."""
    plot_trajectory(synthetic_arrays(n=5000), lambda name: tmp_path / name, limits=LIMITS)
    for name in FIGURES:
        assert (tmp_path / name).read_bytes().startswith(PNG_SIGNATURE), name


def test_save_figure_writes_the_pixels_savefig_would(tmp_path):
    """``save_figure`` draws once and writes the canvas (``savefig`` would draw twice, the
    first pass only to settle the constrained layout): the same pixels, on a figure with a
    colorbar, a legend, a suptitle and shared axes, where the layout has most to do. A
    figure of another DPI goes through ``savefig`` at the project's DPI."""
    import pickle

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.image import imread

    from edla_jax.plots.style import DPI, new_figure, save_figure

    fig = new_figure(6.0, 4.0)
    axes = fig.subplots(2, 1, sharex=True)
    x = np.linspace(0.0, 10.0, 200)
    axes[0].plot(x, np.sin(x), label="sin")
    axes[0].legend(loc="best")
    image = axes[1].scatter(x, np.cos(x), c=x)
    fig.colorbar(image, ax=axes[1], label="x (s)")
    axes[1].set_xlabel("time (s)")
    fig.suptitle("a title")
    twin = pickle.loads(pickle.dumps(fig))
    FigureCanvasAgg(twin)
    twin.savefig(tmp_path / "savefig.png", format="png", dpi=DPI)
    save_figure(fig, tmp_path / "once.png")
    a, b = imread(tmp_path / "savefig.png"), imread(tmp_path / "once.png")
    assert a.shape == b.shape == (4 * DPI, 6 * DPI, 4)
    np.testing.assert_array_equal(a, b)
    other = Figure(figsize=(2.0, 1.0), dpi=50)
    FigureCanvasAgg(other)
    other.subplots().plot([0, 1])
    save_figure(other, tmp_path / "other.png")
    assert imread(tmp_path / "other.png").shape == (DPI, 2 * DPI, 4)


def test_the_limit_contours_mesh_is_the_models_at_each_point():
    """The altitude-speed-limits figure's fields (heat rate, load factor, dynamic pressure on
    an (h, v) mesh, one compiled program) are the vehicle's own models evaluated at each
    mesh point on its own: the mesh program only batches them (to rounding of the fused
    program, 1e-12)."""
    import jax.numpy as jnp
    from pathlib import Path

    from edla_jax.config import build_problem, load_config
    from edla_jax.plots.optimise_data import limit_mesh
    from edla_jax.simulation import constant_controls, flight_condition

    problem = build_problem(load_config(Path(__file__).resolve().parents[2] / "configs" / "shuttle_crossrange_heat.toml"))
    controls = constant_controls(np.radians(40.0), 0.0)
    base = jnp.asarray(problem.initial_state)
    h, v = np.meshgrid([30e3, 55e3, 80e3], [2e3, 6.5e3], indexing="ij")
    q, n, p = (np.asarray(a) for a in limit_mesh(problem, controls, base, jnp.asarray(h), jnp.asarray(v)))
    assert q.shape == n.shape == p.shape == (3, 2)
    for i, j in np.ndindex(3, 2):
        state = base.at[0].set(h[i, j]).at[3].set(v[i, j])
        _, c = flight_condition(0.0, state, problem.vehicle, controls, problem.atmosphere, problem.planet)
        for mesh, one in ((q, c.heat_rate_W_m2), (n, c.load_factor_g), (p, c.dynamic_pressure_Pa)):
            assert mesh[i, j] == pytest.approx(float(one), rel=1e-12)
    # Denser air at the same speed: more of all three.
    assert np.all(np.diff(q[::-1, 1]) > 0) and np.all(np.diff(p[::-1, 1]) > 0)
