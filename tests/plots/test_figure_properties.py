"""The figures' properties, checked on the figure objects (no image comparison): maps with
equal aspect, a graticule and the target / nominal / start / end marked; the footprint's
density above 2,000 landings, its contours' and ellipse's printed fractions matching what
is drawn; controls panels only for the controls that vary, with their nodes; limits with
units and kept off the histograms they would squash; one label vocabulary."""

import math
import re

import numpy as np
import pytest
from matplotlib.collections import PolyCollection
from matplotlib.contour import ContourSet
from matplotlib.path import Path

from edla_jax.plots import ascent as ascent_plots
from edla_jax.plots.dispersion import (
    HEXBIN_ABOVE,
    convergence_figure,
    density_contour_levels,
    footprint_figure,
    load_histograms_figure,
)
from edla_jax.plots.maps import east_north_km, wrap_lon_deg
from edla_jax.plots.style import LABELS, MARKERS, PERCENTILE_STYLES, QUANTITIES, limit_label
from edla_jax.plots.trajectory import controls_figure, ground_track_figure, plot_time_histories, schedule_nodes

from test_plots import synthetic_arrays

R_M = 6371.0e3
KM_PER_DEG = R_M * math.pi / 180.0 / 1e3


def _legend_texts(ax):
    legend = ax.get_legend()
    return [t.get_text() for t in legend.get_texts()] if legend else []


def _line(ax, label_start):
    lines = [line for line in ax.get_lines() if line.get_label().startswith(label_start)]
    assert len(lines) == 1, [line.get_label() for line in ax.get_lines()]
    return lines[0]


def _aspect_is_equal(ax):
    return ax.get_aspect() == 1.0


# --- the projection -----------------------------------------------------------------


def test_east_north_is_azimuthal_equidistant():
    """Due east and due north of the origin are the +x and +y axes; the distance from the
    origin is the great-circle distance (haversine) to 1e-9 relative, here up to 3,000 km."""
    lon0, lat0 = math.radians(-177.0), math.radians(-12.0)
    x, y = east_north_km(lon0 + math.radians(1.0), lat0, lon0, lat0, R_M)
    # One degree east along the parallel: east by cos(lat) degrees, the parallel curving
    # away from the great circle by about x^2 tan(lat) / 2R (towards the pole: south here).
    assert x == pytest.approx(KM_PER_DEG * math.cos(lat0), rel=1e-4)
    assert y == pytest.approx(x**2 * math.tan(lat0) / (2 * R_M / 1e3), rel=0.01)
    x, y = east_north_km(lon0, lat0 + math.radians(1.0), lon0, lat0, R_M)
    assert x == pytest.approx(0.0, abs=1e-9) and y == pytest.approx(KM_PER_DEG, rel=1e-12)
    rng = np.random.default_rng(3)
    lon = lon0 + rng.uniform(-0.4, 0.4, 200)
    lat = lat0 + rng.uniform(-0.4, 0.4, 200)
    x, y = east_north_km(lon, lat, lon0, lat0, R_M)
    hav = np.sin((lat - lat0) / 2) ** 2 + np.cos(lat0) * np.cos(lat) * np.sin((lon - lon0) / 2) ** 2
    np.testing.assert_allclose(np.hypot(x, y), 2 * R_M / 1e3 * np.arcsin(np.sqrt(hav)), rtol=1e-9)
    # Across the antimeridian the East distance stays continuous.
    xa, _ = east_north_km(np.radians(179.5), lat0, np.radians(-179.5), lat0, R_M)
    assert xa == pytest.approx(-KM_PER_DEG * math.cos(lat0), rel=1e-3)
    x0, y0 = east_north_km(lon0, lat0, lon0, lat0, R_M)
    assert (x0, y0) == (0.0, 0.0)


# --- the ground track -----------------------------------------------------------------


def test_ground_track_is_an_equal_aspect_map_about_the_target():
    arrays = synthetic_arrays()  # crosses the antimeridian
    target = (-10.0, -175.0)
    fig = ground_track_figure(arrays, target=target, radius_m=R_M)
    ax = fig.axes[0]
    assert _aspect_is_equal(ax)
    assert "east of the target" in ax.get_xlabel() and ax.get_xlabel().endswith("(km)")
    assert "north of the target" in ax.get_ylabel()
    graticule = [line for line in ax.get_lines() if line.get_gid() == "graticule"]
    assert len(graticule) >= 4
    labels = [t.get_text() for t in ax.texts if t.get_gid() == "graticule_label"]
    assert labels and all(re.fullmatch(r"\d+(\.\d+)?°[EWNS]?", t) for t in labels), labels
    # The target at the origin; the start and end where the projection puts them.
    t = _line(ax, "target")
    assert tuple(t.get_xydata()[0]) == (0.0, 0.0) and t.get_marker() == MARKERS["target"]["marker"]
    x, y = east_north_km(arrays["lon_rad"], arrays["lat_rad"], math.radians(-175.0), math.radians(-10.0), R_M)
    np.testing.assert_allclose(_line(ax, "start").get_xydata()[0], (x[0], y[0]))
    np.testing.assert_allclose(_line(ax, "end").get_xydata()[0], (x[-1], y[-1]))
    # Every longitude in the legend in [-180, 180), the track's and the target's.
    lons = [float(m) for text in _legend_texts(ax) for m in re.findall(r"lon (-?\d+\.\d+)°", text)]
    assert len(lons) == 3 and all(-180.0 <= v < 180.0 for v in lons)
    assert lons[-1] == pytest.approx(-175.0)
    np.testing.assert_allclose(lons[0], wrap_lon_deg(np.degrees(arrays["lon_rad"][0])), atol=0.006)


def test_ground_track_without_a_target_is_about_the_start():
    arrays = synthetic_arrays()
    ax = ground_track_figure(arrays, radius_m=R_M).axes[0]
    assert _aspect_is_equal(ax) and "east of the start" in ax.get_xlabel()
    assert tuple(_line(ax, "start").get_xydata()[0]) == pytest.approx((0.0, 0.0), abs=1e-9)
    assert not [line for line in ax.get_lines() if line.get_label().startswith("target")]


# --- the footprint --------------------------------------------------------------------


def _skewed_landings(n, seed=0):
    """Landings with a long eastward (downrange) tail: gamma-distributed East, normal
    North, about (-12 deg, -177 deg), as samples.npz columns; the first five failed."""
    rng = np.random.default_rng(seed)
    east_km = rng.gamma(2.0, 60.0, n) - 120.0
    north_km = rng.normal(0.0, 8.0, n)
    lat0, lon0 = math.radians(-12.0), math.radians(-177.0)
    lat = lat0 + north_km * 1e3 / R_M
    lon = lon0 + east_km * 1e3 / R_M / math.cos(lat0)
    ok = np.ones(n, bool)
    ok[:5] = False
    samples = {"success": ok, "landing_lon_deg": wrap_lon_deg(np.degrees(lon)), "landing_lat_deg": np.degrees(lat),
               "peak_heat_rate_W_m2": rng.normal(3e6, 2e5, n), "peak_load_factor_g": rng.normal(5.0, 0.3, n),
               "heat_load_J_m2": rng.normal(1e8, 1e7, n), "peak_dynamic_pressure_Pa": rng.normal(2e4, 1e3, n),
               "downrange_m": east_km * 1e3}
    summary = {"config": {"planet": {"radius_m": R_M}}, "footprint": {"n_sigma": 3.0}}
    return samples, summary


@pytest.mark.parametrize("n", [500, 20_000])
def test_footprint_is_a_map_with_target_nominal_and_density(n):
    samples, summary = _skewed_landings(n)
    target, nominal = (-12.5, -176.0), (-12.0, -176.5)
    fig = footprint_figure(samples, summary, target=target, nominal=nominal)
    ax = fig.axes[0]
    assert _aspect_is_equal(ax)
    assert [line for line in ax.get_lines() if line.get_gid() == "graticule"]
    assert tuple(_line(ax, "target").get_xydata()[0]) == (0.0, 0.0)
    nx, ny = east_north_km(math.radians(nominal[1]), math.radians(nominal[0]), math.radians(target[1]),
                           math.radians(target[0]), R_M)
    marker = _line(ax, "nominal landing")
    np.testing.assert_allclose(marker.get_xydata()[0], (nx, ny))
    assert marker.get_marker() == MARKERS["nominal"]["marker"]
    hexbins = [c for c in ax.collections if isinstance(c, PolyCollection) and not isinstance(c, ContourSet)
               and c.get_label().startswith("successful")]
    dots = [c for c in ax.collections if c.get_label().startswith("successful") and c not in hexbins]
    assert 500 < HEXBIN_ABOVE < 20_000 - 5  # both cases are exercised
    if n - 5 > HEXBIN_ABOVE:
        assert len(hexbins) == 1 and not dots
        assert int(np.asarray(hexbins[0].get_array()).sum()) == n - 5  # every landing in a cell
    else:
        assert len(dots) == 1 and not hexbins
    assert any(text.startswith("failed (5)") for text in _legend_texts(ax))


def test_footprint_fractions_printed_are_those_drawn():
    """The 50/90/99 % highest-density contours: the printed fraction is within 0.5 % of
    the asked one (the grid's ties) and within 2 % of the fraction of landings inside the
    contour as drawn (the density is read at the cell of each point, the contour
    interpolates between cells); the fitted 3-sigma ellipse over the skewed tail prints
    its semi-axes and its own fraction inside, which is below the normal 98.89 %."""
    samples, summary = _skewed_landings(20_000, seed=1)
    ax = footprint_figure(samples, summary).axes[0]
    texts = _legend_texts(ax)
    ok = samples["success"]
    x, y = east_north_km(np.radians(samples["landing_lon_deg"][ok]), np.radians(samples["landing_lat_deg"][ok]),
                         *_origin_of(ax), R_M)
    contours = [c for c in ax.collections if isinstance(c, ContourSet)]
    assert len(contours) == 3
    printed = {}
    for text in texts:
        m = re.fullmatch(r"(\d+) % highest-density contour \((\d+\.\d) % inside\)", text)
        if m:
            printed[float(m.group(1))] = float(m.group(2))
    assert sorted(printed) == [50.0, 90.0, 99.0]
    for p, inside in printed.items():
        assert inside == pytest.approx(p, abs=0.5)
    # The contours are drawn from the largest region to the smallest: 99, 90, 50.
    for c, p in zip(contours, (99.0, 90.0, 50.0)):
        drawn = np.zeros(x.size, bool)
        for path in c.get_paths():
            for poly in path.to_polygons():
                drawn ^= Path(poly).contains_points(np.column_stack([x, y]))
        assert 100 * drawn.mean() == pytest.approx(printed[p], abs=2.0), p
    (ellipse,) = [t for t in texts if "ellipse" in t and "centre" not in t]
    m = re.fullmatch(r"3σ ellipse, semi-axes (\S+) × (\S+) km \((\d+\.\d) % inside\)", ellipse)
    assert m, ellipse
    a, b, inside = (float(v) for v in m.groups())
    assert a > b > 0
    assert inside < 98.89 - 0.3  # the tail: fewer inside than a normal spread would put


def _origin_of(ax):
    """The map's origin read back from its axis label: '... of the X (lon°, lat°) (km)'."""
    lon, lat = (float(v) for v in re.search(r"\((-?\d+\.\d+)°, (-?\d+\.\d+)°\)", ax.get_xlabel()).groups())
    return math.radians(lon), math.radians(lat)


def test_footprint_with_the_summary_ellipse_prints_the_summary_semi_axes():
    samples, summary = _skewed_landings(300)
    summary["footprint"].update(semi_major_m=255e3, semi_minor_m=24.1e3, inside_fraction=0.977)
    t = np.linspace(0, 2 * np.pi, 73)
    outline = np.column_stack([-177.0 + 2.0 * np.cos(t), -12.0 + 0.2 * np.sin(t)])
    texts = _legend_texts(footprint_figure(samples, summary, ellipse_outline_deg=outline).axes[0])
    assert "3σ ellipse, semi-axes 255 × 24.1 km (97.7 % inside)" in texts


def test_density_levels_of_a_normal_spread():
    """For a bivariate normal the 50/90/99 % highest-density regions are its ellipses of
    Mahalanobis radius sqrt(-2 ln(1 - p)). Here a narrow spread (30:1) inclined at 30 deg:
    the points above each level found hold p % of the sample, and the contour drawn at
    that level encloses nearly the same points as the ellipse: they differ on under 3 %
    of the sample (1.5 % at 50 %, measured; the smoothing widens the density by Scott's
    factor, the grid rounds it), where a grid along x and y instead of the principal axes
    smears the narrow width and differs on 22 % at 50 %."""
    from edla_jax.plots.style import new_figure

    rng = np.random.default_rng(5)
    n = 40_000
    u, w = rng.normal(0, 30.0, n), rng.normal(0, 1.0, n)
    c, s = math.cos(math.radians(30.0)), math.sin(math.radians(30.0))
    x, y = c * u - s * w, s * u + c * w
    result = density_contour_levels(x, y)
    ax = new_figure(4, 4).subplots()
    for p, (level, inside) in result["levels"].items():
        assert inside == pytest.approx(p / 100, abs=0.005)
        within = (u / 30.0) ** 2 + w**2 <= -2.0 * math.log(1.0 - p / 100)
        contour = ax.contour(result["x"], result["y"], result["density"], levels=[level])
        drawn = np.zeros(n, bool)
        for path in contour.get_paths():
            for poly in path.to_polygons():
                drawn ^= Path(poly).contains_points(np.column_stack([x, y]))
        assert np.mean(drawn != within) < 0.03, p
    assert density_contour_levels(x[:5], y[:5]) == {}


# --- histograms, convergence, limits ----------------------------------------------------


def test_a_far_limit_does_not_squash_the_histogram():
    samples, summary = _skewed_landings(500)
    summary["exceedance"] = {"max_heat_rate_W_m2": {"limit": 6e7, "probability": 0.0},
                             "max_load_factor_g": {"limit": 6.0, "probability": 0.001}}
    fig = load_histograms_figure(samples, summary)
    heat, load = fig.axes[0], fig.axes[1]
    x = samples["peak_heat_rate_W_m2"][samples["success"]] / 1e3
    lo, hi = heat.get_xlim()
    assert lo > x.min() - 0.2 * np.ptp(x) and hi < x.max() + 0.2 * np.ptp(x)  # the data fill the axis
    arrows = [t for t in heat.texts if t.get_gid() == "limit_beyond_axes"]
    assert len(arrows) == 1 and "limit 60000 kW/m²" in arrows[0].get_text()
    # A limit near the data is a line, its legend with value and unit.
    assert any(text.startswith("limit 6 g (P = 0.001)") for text in _legend_texts(load))
    bars = [p.get_height() for p in heat.patches]
    assert bars and min(bars) >= 0


def test_convergence_percentiles_have_distinct_styles():
    samples, _ = _skewed_landings(500)
    ax = convergence_figure(samples).axes[0]
    p1, p99 = _line(ax, "1 %"), _line(ax, "99 %")
    assert (p1.get_color(), p1.get_linestyle()) != (p99.get_color(), p99.get_linestyle())
    assert p1.get_color() != p99.get_color() and p1.get_linestyle() != p99.get_linestyle()
    assert p1.get_color() == PERCENTILE_STYLES["1"]["color"]


def test_time_history_limits_say_their_unit(tmp_path, monkeypatch):
    figures = []
    from edla_jax.plots import trajectory

    monkeypatch.setattr(trajectory, "save_figure", lambda fig, path: figures.append(fig))
    plot_time_histories(synthetic_arrays(), tmp_path / "x.png",
                        limits={"max_heat_rate_W_m2": 6e6, "max_load_factor_g": 10.0, "max_dynamic_pressure_Pa": 3e4})
    texts = [t for ax in figures[0].axes for t in _legend_texts(ax)]
    assert texts == ["limit 6000 kW/m²", "limit 10 g", "limit 30 kPa"]
    assert limit_label(6e6, "max_heat_rate_W_m2") == "limit 6000 kW/m²"


# --- the controls ------------------------------------------------------------------------


def test_controls_have_panels_only_for_what_varies_and_their_nodes():
    arrays = synthetic_arrays()
    arrays["alpha_rad"] = np.full_like(arrays["t_s"], math.radians(20.0))  # constant
    controls = {"independent": "time", "span": [0.0, 400.0],
                "bank_deg": {"values": [60.0, 0.0, -60.0], "lower": -180.0, "upper": 180.0},
                "alpha_deg": {"values": [20.0], "lower": -90.0, "upper": 90.0}}
    nodes = schedule_nodes(arrays, controls)
    assert set(nodes) == {"sigma_rad"}
    np.testing.assert_allclose(nodes["sigma_rad"][0], [0.0, 200.0, 400.0])
    fig = controls_figure(arrays, nodes)
    assert len(fig.axes) == 1 and fig.axes[0].get_ylabel() == LABELS["bank_angle"]
    assert "angle of attack constant at 20°" in fig._suptitle.get_text()
    marked = _line(fig.axes[0], "schedule nodes")
    np.testing.assert_allclose(marked.get_xydata(), [[0.0, 60.0], [200.0, 0.0], [400.0, -60.0]])
    # Both varying: two panels; guided (the bank commanded, not scheduled): no bank nodes.
    fig = controls_figure(synthetic_arrays(), nodes)
    assert [ax.get_ylabel() for ax in fig.axes] == [LABELS["angle_of_attack"], LABELS["bank_angle"]]
    assert schedule_nodes(arrays, controls, skip=("sigma_rad",)) == {}


def test_nodes_in_speed_are_placed_where_the_flight_reaches_them():
    arrays = synthetic_arrays()  # speed falls from 7500 to 375 m/s
    controls = {"independent": "speed", "span": [7000.0, 1000.0],
                "bank_deg": {"values": [10.0, 20.0, 30.0], "lower": -180.0, "upper": 25.0}}
    t, v = schedule_nodes(arrays, controls)["sigma_rad"]
    np.testing.assert_allclose(np.interp(t, arrays["t_s"], arrays["v_mps"]), [7000.0, 4000.0, 1000.0], rtol=1e-3)
    np.testing.assert_allclose(v, [10.0, 20.0, 25.0])  # clipped to the bound, as flown


# --- one vocabulary -------------------------------------------------------------------------


def _ascent_inputs(n=50):
    t = np.linspace(0.0, 500.0, n)
    s = t / t[-1]
    arrays = {"t_s": t, "stage": (s > 0.4).astype(float), "h_m": 2e5 * s**2, "v_mps": 7800.0 * s,
              "inertial_speed_mps": 7800.0 * s + 400.0, "gamma_rad": 1.5 * (1 - s), "acceleration_g": 1.5 + s,
              "sensed_acceleration_g": 1.4 + s, "m_kg": 5e5 * (1 - 0.8 * s), "lat_rad": 0.5 + 0.01 * s,
              "lon_rad": -1.4 + 0.3 * s, "dynamic_pressure_Pa": 3e4 * np.sin(np.pi * s) ** 2, "mach": 25 * s}
    budget = {"characteristic_mps": 9400.0, "gravity_loss_mps": 1200.0, "drag_loss_mps": 150.0,
              "steering_loss_mps": 100.0, "rotation_mps": 400.0, "gained_mps": 7800.0, "closure_error_fraction": 1e-6}
    summary = {"status": "orbit", "delta_v_budget": budget,
               "config": {"planet": {"radius_m": R_M}, "constraints": {"max_dynamic_pressure_Pa": 3.5e4}}}
    return arrays, summary


def test_the_parts_of_the_ascent_figures_draw_each_of_them_once(tmp_path):
    whole = ascent_plots.plot_ascent(*_ascent_inputs(), lambda name: tmp_path / name)
    parts = [ascent_plots.plot_ascent(*_ascent_inputs(), lambda name: tmp_path / f"{k}-{name}", part=(k, 3))
             for k in range(3)]
    assert sorted(name for part in parts for name in part) == sorted(whole) and parts[1] == whole[1::3]
    for k, part in enumerate(parts):
        for name in part:
            assert (tmp_path / f"{k}-{name}").read_bytes() == (tmp_path / name).read_bytes(), name


def test_every_axis_label_speaks_one_vocabulary(tmp_path, monkeypatch):
    """The entry, dispersion and ascent figures' axis labels: 'quantity (unit)', never
    'quantity, unit'; the shared quantities spelt as in LABELS; limits with units."""
    figures = []
    monkeypatch.setattr(ascent_plots, "save_figure", lambda fig, path: figures.append(fig))
    ascent_plots.plot_ascent(*_ascent_inputs(), lambda name: tmp_path / name)
    samples, summary = _skewed_landings(300)
    figures += [ground_track_figure(synthetic_arrays(), radius_m=R_M), controls_figure(synthetic_arrays()),
                footprint_figure(samples, summary), load_histograms_figure(samples, summary), convergence_figure(samples)]
    labels = {lab for fig in figures for ax in fig.axes for lab in (ax.get_xlabel(), ax.get_ylabel()) if lab}
    comma = [lab for lab in labels if re.search(r", (km|km/s|s|t|g|deg|kPa|m/s)$", lab)]
    assert not comma, comma
    vocabulary = set(LABELS.values()) | {q.label for q in QUANTITIES.values()}
    for quantity in ("altitude", "speed", "time", "dynamic pressure", "mass", "downrange"):
        spelt = {lab for lab in labels if lab.split(" (")[0] == quantity}
        assert spelt and spelt <= vocabulary, (quantity, spelt)
    q_axis = next(ax for fig in figures for ax in fig.axes if ax.get_ylabel() == LABELS["dynamic_pressure"])
    assert _legend_texts(q_axis) == ["limit 35 kPa"]
