"""Tables 2.2 and 2.3 of the lecture notes: critical conditions and maxima of the heat and
mechanical loads in gliding and ballistic entry (§2.8.2).

Each critical condition maximises a nondimensional factor: Z^(1/2) u^(3/2) (peak heat
flux), Z u^(3/2) (peak average heat flux) and Z u (peak deceleration; dynamic pressure is
proportional to it). Gliding entry is parametrised by the speed (the critical point is
v*/sqrt(g0 r0) = sqrt(u*)), ballistic entry by the altitude variable (the critical point
is Z*).
"""

from __future__ import annotations

import math

import equinox as eqx
import jax.numpy as jnp
from jax import Array
from jax.typing import ArrayLike

from .ballistic import (
    ballistic_critical_altitude_variable,
    ballistic_max_average_heat_flux_altitude_variable,
    ballistic_max_average_heat_flux_bar,
    ballistic_max_heat_flux_altitude_variable,
    ballistic_max_heat_flux_bar,
    ballistic_speed_variable,
)
from .glide import (
    GLIDE_PEAK_AVERAGE_HEAT_FLUX_U,
    GLIDE_PEAK_HEAT_FLUX_U,
    glide_max_average_heat_flux_bar,
    glide_max_heat_flux_bar,
)


class CriticalCondition(eqx.Module):
    """One row of Table 2.2 / 2.3.

    Attributes:
        parameter: the nondimensional factor maximised (``"Z^1/2 u^3/2"``, ...).
        point_name: ``"v*/sqrt(g0 r0)"`` (glide) or ``"Z*"`` (ballistic).
        critical_point: its value at the maximum.
        speed_variable: u at the maximum.
        max_value: the factor's maximum.
        max_value_physical: the physical maximum where the notes give it in closed form
            (the deceleration a_t/g in g for the ``Zu`` row: sqrt(r/H) (Zu)_max); else
            the same as ``max_value``.
    """

    critical_point: Array
    speed_variable: Array
    max_value: Array
    max_value_physical: Array
    parameter: str = eqx.field(static=True)
    point_name: str = eqx.field(static=True)


def _f(x: ArrayLike) -> Array:
    return jnp.asarray(x, dtype=float)


def glide_maxima_table(radius_over_scale_height: ArrayLike, lift_to_drag: ArrayLike) -> dict[str, CriticalCondition]:
    """Table 2.2: maxima of the heat and mechanical loads of the equilibrium glide.

    Rows ``q_max`` (u* = 2/3, 2/(3 sqrt 3) (C_D/C_L)^(1/2) (H/r)^(1/4)), ``q_av_max``
    (u* = 1/3, 2/(3 sqrt 3) (C_D/C_L) (H/r)^(1/2)) and ``deceleration_max`` (u* -> 0:
    Zu -> sqrt(H/r) C_D/C_L, i.e. a_t/g -> C_D/C_L, reached at the end of the glide).
    """
    rh, e = _f(radius_over_scale_height), _f(lift_to_drag)
    q = glide_max_heat_flux_bar(rh, e)
    q_av = glide_max_average_heat_flux_bar(rh, e)
    zu = 1.0 / (e * jnp.sqrt(rh))
    row = "v*/sqrt(g0 r0)"
    return {
        "q_max": CriticalCondition(
            _f(math.sqrt(GLIDE_PEAK_HEAT_FLUX_U)), _f(GLIDE_PEAK_HEAT_FLUX_U), q, q, "Z^1/2 u^3/2", row
        ),
        "q_av_max": CriticalCondition(
            _f(math.sqrt(GLIDE_PEAK_AVERAGE_HEAT_FLUX_U)), _f(GLIDE_PEAK_AVERAGE_HEAT_FLUX_U), q_av, q_av, "Z u^3/2", row
        ),
        "deceleration_max": CriticalCondition(_f(0.0), _f(0.0), zu, 1.0 / e, "Z u", row),
    }


def ballistic_maxima_table(
    u_entry: ArrayLike, radius_over_scale_height: ArrayLike, gamma_entry_rad: ArrayLike
) -> dict[str, CriticalCondition]:
    """Table 2.3: maxima of the heat and mechanical loads of the Allen–Eggers entry.

    Rows ``q_max`` (Z* = -sin(gamma_E) sqrt(r/H)/6), ``q_av_max`` (Z* = -sin(gamma_E)
    sqrt(r/H)/3) and ``deceleration_max`` (Z* = -sin(gamma_E) sqrt(r/H)/2, where
    (Zu)_max = -u_E sqrt(r/H) sin(gamma_E)/(2 e) and a/g = -u_E (r/H) sin(gamma_E)/(2 e)).
    """
    ue, rh, g = _f(u_entry), _f(radius_over_scale_height), _f(gamma_entry_rad)
    z_q = ballistic_max_heat_flux_altitude_variable(rh, g)
    z_qav = ballistic_max_average_heat_flux_altitude_variable(rh, g)
    z_a = ballistic_critical_altitude_variable(rh, g)
    u_q, u_qav, u_a = (ballistic_speed_variable(z, ue, rh, g) for z in (z_q, z_qav, z_a))
    q = ballistic_max_heat_flux_bar(ue, rh, g)
    q_av = ballistic_max_average_heat_flux_bar(ue, rh, g)
    zu = z_a * u_a
    return {
        "q_max": CriticalCondition(z_q, u_q, q, q, "Z^1/2 u^3/2", "Z*"),
        "q_av_max": CriticalCondition(z_qav, u_qav, q_av, q_av, "Z u^3/2", "Z*"),
        "deceleration_max": CriticalCondition(z_a, u_a, zu, jnp.sqrt(rh) * zu, "Z u", "Z*"),
    }


def maxima_table_markdown(table: dict[str, CriticalCondition], title: str) -> str:
    """A Markdown rendering of :func:`glide_maxima_table` / :func:`ballistic_maxima_table`."""
    lines = [
        f"**{title}**",
        "",
        "| critical condition | parameter | critical point | u* | max of parameter | (a_t/g)_max |",
        "|---|---|---|---|---|---|",
    ]
    for name, row in table.items():
        physical = f"{float(row.max_value_physical):.6g}" if name == "deceleration_max" else "—"
        lines.append(
            f"| {name} | {row.parameter} | {row.point_name} = {float(row.critical_point):.6g} | "
            f"{float(row.speed_variable):.6g} | {float(row.max_value):.6g} | {physical} |"
        )
    return "\n".join(lines) + "\n"
