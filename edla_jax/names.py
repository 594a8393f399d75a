"""The names a config is checked against, free of JAX.

The config schemas (:mod:`edla_jax.config`) validate a file against these names before
anything numeric is imported, so that a misspelt key or value is answered without JAX's
start-up. This module imports nothing of the package and may be imported by every layer.

Where a numeric module owns a name set, it takes it from here and re-exports it under
its usual name (``edla_jax.models.TABLE_INTERPOLATIONS``, ...). Where the set is derived
in its numeric module (an enumeration's members, a dataclass's fields, a model's keys),
the copy here is kept equal to it by a test (``tests/config/test_jax_free.py``).
"""

from __future__ import annotations

__all__ = [
    "BATCH_KEYS",
    "CORRECTOR_DERIVATIVES",
    "DEFAULT_STATE_FORM",
    "DISPERSIBLE_KEYS",
    "DISPERSION_NODE_KEY",
    "OBJECTIVE_KINDS",
    "OUTCOME_LIMITS",
    "OUTCOME_NAMES",
    "PLANET_PRESETS",
    "PROPELLANT_NAMES",
    "ROBUST_OUTCOMES",
    "STATISTICS",
    "STATUS_NAMES",
    "TABLE_INTERPOLATIONS",
    "TUNABLE_PARAMETER_NAMES",
]

#: Interpolations of :class:`~edla_jax.models.TableAero`: the shape-preserving cubic
#: (default) and the finite-difference cubic Hermite.
TABLE_INTERPOLATIONS = ("pchip", "hermite")

# Presets of :func:`~edla_jax.models.planet_preset`. Earth: mean radius (the value of
# DESIGN.md), WGS-84 mu and sidereal rate. Mars: the Mars Science Laboratory data set
# (Dutta & Braun 2014). Moon: IAU mean radius, GM of the DE430 ephemeris, sidereal
# rotation (27.32 d).
# Oblate presets. WGS 84 (NIMA TR8350.2, 3rd ed., 2000): a, 1/f, GM, omega, and J2 from
# EGM96's normalised C20 = -0.484165371736e-3 (J2 = -sqrt(5) C20). Mars: the IAU/IAG 2015
# ellipsoid (Archinal et al. 2018: a = 3396.19 km, b = 3376.20 km), J2 = 1.9556e-3 (the
# rounded value of the MRO gravity fields, Konopliv et al. 2016, at their 3396 km
# reference radius, here taken at a) and the Mars Science Laboratory data set's mu and
# rate.
#: The preset planets' fields (SI), by name.
PLANET_PRESETS: dict[str, dict[str, float]] = {
    "earth": dict(radius_m=6371000.0, mu_m3_s2=3.986004418e14, omega_rad_s=7.2921159e-5),
    "mars": dict(radius_m=3397000.0, mu_m3_s2=4.2828e13, omega_rad_s=7.0882e-5),
    "moon": dict(radius_m=1737400.0, mu_m3_s2=4.9028e12, omega_rad_s=2.6617e-6),
    "earth_wgs84": dict(radius_m=6378137.0, mu_m3_s2=3.986004418e14, omega_rad_s=7.292115e-5,
                        j2=1.082626683553e-3, flattening=1.0 / 298.257223563),
    "mars_iau": dict(radius_m=3396190.0, mu_m3_s2=4.2828e13, omega_rad_s=7.0882e-5,
                     j2=1.9556e-3, flattening=(3396.19 - 3376.20) / 3396.19),
}

#: Names of the trajectory status codes, in code order
#: (:data:`edla_jax.simulation.STATUS_NAMES`, from :class:`~edla_jax.simulation.TrajectoryStatus`).
STATUS_NAMES = ("altitude_reached", "speed_reached", "max_time", "skip_out", "non_finite", "solver_failure",
                "invalid_input")

#: The predictor-corrector's derivatives of the range error (exact or secant).
CORRECTOR_DERIVATIVES = ("exact", "secant")

#: The objective kinds of a nominal optimisation (:class:`~edla_jax.optimise.ObjectiveTerm`).
OBJECTIVE_KINDS = (
    "max_final_latitude",
    "min_final_latitude",
    "max_downrange",
    "target_downrange",
    "target",
    "min_heat_load",
    "min_peak_heat_rate",
    "min_peak_load_factor",
    "min_peak_dynamic_pressure",
)

#: The smoothed statistics of a robust objective or constraint (:mod:`edla_jax.optimise.robust_stats`).
STATISTICS = ("mean", "std", "quantile", "cvar", "exceedance")
#: The outcomes a robust statistic reads (the fields of :class:`~edla_jax.optimise.SampleOutcomes`).
ROBUST_OUTCOMES = ("miss_distance_m", "peak_heat_rate_W_m2", "heat_load_J_m2", "peak_load_factor_g",
                   "peak_dynamic_pressure_Pa", "t_final_s", "final_speed_mps", "downrange_m")
#: The integrated state of the robust flights: the vmapped forward-mode Jacobian through
#: the spherical state vectorises better on a CPU than through the Cartesian one, and the
#: Jacobian dominates an iteration.
DEFAULT_STATE_FORM = "spherical"

#: The scalar inputs of an entry config that a ``[batch]`` sweeps
#: (:data:`edla_jax.optimise.BATCH_KEYS`) and a dispersion may vary.
BATCH_KEYS = (
    "initial.altitude_m",
    "initial.radius_m",
    "initial.longitude_deg",
    "initial.latitude_deg",
    "initial.speed_mps",
    "initial.flight_path_deg",
    "initial.heading_deg",
    "initial.mass_kg",
    "vehicle.mass_kg",
    "vehicle.reference_area_m2",
    "vehicle.nose_radius_m",
    "vehicle.aero.lift_coefficient",
    "vehicle.aero.drag_coefficient",
    "vehicle.aero.lift_scale",
    "vehicle.aero.drag_scale",
    "vehicle.heating.k",
    "vehicle.heating.scale",
    "atmosphere.density_scale",
)
#: Every scalar input a dispersion may vary (:data:`edla_jax.dispersion.DISPERSIBLE_KEYS`):
#: those and the controls' offsets, besides the control nodes (:data:`DISPERSION_NODE_KEY`).
DISPERSIBLE_KEYS = (*BATCH_KEYS, "controls.bank_deg.offset", "controls.alpha_deg.offset")
#: The pattern of a control node's key (:data:`edla_jax.dispersion.NODE_KEY`).
DISPERSION_NODE_KEY = r"^controls\.(bank_deg|alpha_deg)\.values\[(\d+)\]$"

#: The guidance parameters a tuning may tune (the keys of :data:`edla_jax.optimise.TUNABLE_PARAMETERS`).
TUNABLE_PARAMETER_NAMES = ("final_bank_rad", "initial_guess_rad", "filter_gain", "hold_speed_mps", "gain",
                           "corridor.width_at_zero", "corridor.width_per_mps", "corridor.width_per_mps2",
                           "corridor.delay_periods")

#: The per-sample outcome columns of a Monte Carlo (:data:`edla_jax.dispersion.OUTCOME_NAMES`).
OUTCOME_NAMES = ("final_h_m", "final_lon_rad", "final_lat_rad", "final_v_mps", "final_gamma_rad", "final_psi_rad",
                 "final_m_kg", "peak_heat_rate_W_m2", "heat_load_J_m2", "peak_load_factor_g",
                 "peak_dynamic_pressure_Pa", "t_final_s", "downrange_m", "crossrange_m")
#: Limit names and the outcome each bounds (:data:`edla_jax.dispersion.OUTCOME_LIMITS`).
OUTCOME_LIMITS = {
    "max_heat_rate_W_m2": "peak_heat_rate_W_m2",
    "max_heat_load_J_m2": "heat_load_J_m2",
    "max_load_factor_g": "peak_load_factor_g",
    "max_dynamic_pressure_Pa": "peak_dynamic_pressure_Pa",
}

#: The propellant presets of Table 3.1 (the keys of :data:`edla_jax.theory.PROPELLANTS`).
PROPELLANT_NAMES = ("lox_lh2", "lf2_lh2", "h2o2_hydrazine", "lox_rp1")
