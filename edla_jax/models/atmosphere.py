"""Atmosphere models: density, pressure, temperature and speed of sound (lecture notes §2.2).

Every model maps a *geometric* altitude ``h`` (m, any shape) to an
:class:`AtmosphereState` of the same shape. The models are pure, jittable, vmappable
and differentiable with respect to the altitude and to their own array fields, with
finite gradients everywhere from -5 km to 1000 km (branches are written with the
"double where" pattern: the untaken branch of a ``jnp.where`` is always evaluated at
a safe argument, so its derivative is finite and its zero weight gives no NaN).

Models:

- :class:`USSA1976` -- U.S. Standard Atmosphere 1976 (NOAA/NASA/USAF,
  NOAA-S/T 76-1562, 1976) to 86 km, the seven layers of Table 2.1, with a documented
  exponential continuation above 86 km.
- :class:`Exponential` -- ``rho = rho0 exp(-h/H)`` (§2.2, constant scale height).
- :class:`Isothermal` -- exact isothermal atmosphere in inverse-square gravity
  (§2.2, "gH exactly constant").
- :func:`mars_exponential` -- the exponential Mars model of Mars entry-guidance studies.
- :class:`Vacuum` -- no atmosphere (finite temperature so the Mach number stays finite).

:func:`scale_height_m` gives the §2.2 density scale height ``H = -rho/(drho/dh)`` of any
model by automatic differentiation.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ._fields import real_field

__all__ = [
    "AtmosphereState",
    "AbstractAtmosphere",
    "USSA1976",
    "Exponential",
    "Isothermal",
    "Vacuum",
    "mars_exponential",
    "ussa1976",
    "scale_height_m",
    "geopotential_altitude_m",
]


def _as_float_array(x: ArrayLike) -> Array:
    """``x`` as a JAX array of a floating dtype (integers promoted, floats kept)."""
    x = jnp.asarray(x)
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(float)
    return x


class AtmosphereState(eqx.Module):
    """Thermodynamic state of the atmosphere at given altitudes (arrays of the input's shape).

    Attributes:
        temperature_K: temperature, K.
        pressure_Pa: static pressure, Pa.
        density_kg_m3: density, kg/m^3.
        speed_of_sound_mps: speed of sound sqrt(gamma R T), m/s.
    """

    temperature_K: Array
    pressure_Pa: Array
    density_kg_m3: Array
    speed_of_sound_mps: Array


class AbstractAtmosphere(eqx.Module):
    """Interface of every atmosphere model (lecture notes §2.2)."""

    @abc.abstractmethod
    def __call__(self, altitude_m: ArrayLike) -> AtmosphereState:
        """The state at geometric altitude ``altitude_m`` (m above the reference surface, any shape)."""
        raise NotImplementedError

    def log_density_kg_m3(self, altitude_m: ArrayLike) -> Array:
        """ln(density / (kg/m^3)) at ``altitude_m`` (m): what a density perturbation adds
        to (:class:`edla_jax.models.PerturbedAtmosphere`). Models with a
        closed form override this to skip the ``exp``/``log`` round trip; the default takes
        the log of :meth:`__call__`'s density (``-inf`` where it is zero)."""
        return jnp.log(self(altitude_m).density_kg_m3)


# --------------------------------------------------------------------------------------
# U.S. Standard Atmosphere 1976
# --------------------------------------------------------------------------------------

# Defining constants of the 1976 standard (NOAA-S/T 76-1562, §1.2 and Table 4).
USSA_EARTH_RADIUS_M = 6356766.0  # r0, effective Earth radius for geopotential altitude
USSA_G0_MPS2 = 9.80665  # g0
USSA_GAS_CONSTANT_J_KMOL_K = 8314.32  # R*
USSA_MOLAR_MASS_KG_KMOL = 28.9644  # M0, sea-level mean molar mass
USSA_GAS_CONSTANT_J_KGK = USSA_GAS_CONSTANT_J_KMOL_K / USSA_MOLAR_MASS_KG_KMOL  # R = R*/M0
USSA_HEAT_CAPACITY_RATIO = 1.4
USSA_T0_K = 288.15
USSA_P0_PA = 101325.0
USSA_TOP_ALTITUDE_M = 86000.0  # geometric top of the layered model (H = 84.852 km)

# Layer bases in geopotential altitude (m') and lapse rates (K/m'): Table 2.1.
_H_BASE_M = np.array([0.0, 11000.0, 20000.0, 32000.0, 47000.0, 51000.0, 71000.0, 84852.0])
_LAPSE_K_M = np.array([-6.5, 0.0, 1.0, 2.8, 0.0, -2.8, -2.0]) * 1e-3


def _layer_hydrostatics(dH_m, T_base_K, lapse_K_m, p_base_Pa):
    """Temperature and pressure a geopotential height ``dH_m`` above a layer base (NumPy).

    Hydrostatic law dp/dH = -p g0 / (R T) with T = Tb + L dH: a power law for L != 0,
    an exponential for L = 0.
    """
    T = T_base_K + lapse_K_m * dH_m
    if lapse_K_m == 0.0:
        p = p_base_Pa * np.exp(-USSA_G0_MPS2 * dH_m / (USSA_GAS_CONSTANT_J_KGK * T_base_K))
    else:
        p = p_base_Pa * (T_base_K / T) ** (USSA_G0_MPS2 / (USSA_GAS_CONSTANT_J_KGK * lapse_K_m))
    return T, p


def _layer_bases():
    """Base temperatures and pressures of the seven layers, integrated from sea level.

    Computed (not copied from a table) so that the model is hydrostatically
    self-consistent to machine precision across every layer boundary.
    """
    T_base = [USSA_T0_K]
    p_base = [USSA_P0_PA]
    for i, lapse in enumerate(_LAPSE_K_M[:-1]):
        T, p = _layer_hydrostatics(_H_BASE_M[i + 1] - _H_BASE_M[i], T_base[i], lapse, p_base[i])
        T_base.append(T)
        p_base.append(p)
    return np.array(T_base), np.array(p_base)


_T_BASE_K, _P_BASE_PA = _layer_bases()


def _top_scale_height_m():
    """The density scale height at the top of the layered model (86 km), m."""
    r0 = USSA_EARTH_RADIUS_M
    h = USSA_TOP_ALTITUDE_M
    H = r0 * h / (r0 + h)
    T, p = _layer_hydrostatics(H - _H_BASE_M[6], _T_BASE_K[6], _LAPSE_K_M[6], _P_BASE_PA[6])
    # d ln(rho)/dH = d ln(p)/dH - d ln(T)/dH = -g0/(R T) - L/T;  dH/dh = (r0/(r0+h))^2.
    dlnrho_dh = -(USSA_G0_MPS2 / (USSA_GAS_CONSTANT_J_KGK * T) + _LAPSE_K_M[6] / T) * (r0 / (r0 + h)) ** 2
    return -1.0 / dlnrho_dh


USSA_TOP_SCALE_HEIGHT_M = _top_scale_height_m()

# Per layer (0..6): base geopotential altitude m', base temperature K, lapse rate K/m',
# ln(base density / (kg/m^3)) = ln(p_b / (R T_b)).
_LAYER_CONSTANTS = (
    _H_BASE_M[:7], _T_BASE_K[:7], _LAPSE_K_M, np.log(_P_BASE_PA[:7] / (USSA_GAS_CONSTANT_J_KGK * _T_BASE_K[:7]))
)


def geopotential_altitude_m(altitude_m: ArrayLike, radius_m: float = USSA_EARTH_RADIUS_M) -> Array:
    """Geopotential altitude H = r0 h / (r0 + h), m', of geometric altitude ``altitude_m`` (m)."""
    h = _as_float_array(altitude_m)
    return radius_m * h / (radius_m + h)


class USSA1976(AbstractAtmosphere):
    """U.S. Standard Atmosphere 1976 (lecture notes §2.2, Table 2.1).

    Source: NOAA, NASA, USAF, *U.S. Standard Atmosphere, 1976*, NOAA-S/T 76-1562
    (NASA-TM-X-74335), U.S. Government Printing Office, Washington D.C., 1976.

    **0 to 86 km** (geometric): the standard's lower atmosphere. The input geometric
    altitude h is converted to geopotential altitude H = r0 h/(r0 + h), r0 = 6356766 m;
    the molecular-scale temperature is piecewise linear in H with bases at
    0, 11, 20, 32, 47, 51, 71, 84.852 km' and lapse rates -6.5, 0, +1, +2.8, 0, -2.8,
    -2.0 K/km'; T0 = 288.15 K, p0 = 101325 Pa, g0 = 9.80665 m/s^2,
    R = 8314.32/28.9644 J/(kg K). Pressure follows the hydrostatic law integrated per
    layer (power law for L != 0, exponential for L = 0); the base pressures are
    integrated from sea level at import, not copied from a table. rho = p/(R T),
    a = sqrt(1.4 R T). (The temperature returned is the molecular-scale temperature,
    which differs from the kinetic temperature of the standard's tables by less than
    0.05 % between 80 and 86 km and is identical below 80 km; density and pressure are
    exact.)

    **Below 0 km**: the first layer's formula is extended (valid down to -5 km, as the
    1976 standard itself does).

    **Above 86 km** (continuation, not the standard's upper atmosphere): the density
    decays exponentially, rho = rho(86 km) exp(-(h - 86 km)/H86), with the scale height
    H86 = -rho/(drho/dh) at 86 km (about 5.6 km) so that rho and drho/dh are continuous;
    the temperature is held at its 86 km value (as in the standard's own isothermal
    86-91 km layer); p = rho R T. This keeps the gradient smooth for entry trajectories
    starting at 100-130 km; it underestimates the true 1976 density above ~100 km.

    Attributes:
        density_scale: dimensionless multiplier applied to density and pressure (for
            dispersions); 1 is the standard.
    """

    density_scale: Float[Array, ""] = real_field(1.0)

    def _temperature_log_density(self, altitude_m: ArrayLike) -> tuple[Array, Array]:
        """(T in K, ln(rho / (kg/m^3))) at geometric altitude ``altitude_m``.

        The hydrostatic law of a layer, ``ln(p/p_b) = -(g0/R) F`` with ``F = dH/T_b``
        (isothermal) or ``ln(T/T_b)/L`` (L != 0), is written in logarithms so that the
        density costs one ``log`` and (in :meth:`__call__`) one ``exp``, instead of a
        ``pow`` and two ``exp``: a fixed-step batch spends most of its time in these
        (``experiments/bench_dispersion.py``). Layer constants are picked by a chain of
        ``where`` (cheaper on a CPU than a gather from a table).
        """
        h = _as_float_array(altitude_m)
        top = USSA_TOP_ALTITUDE_M
        # Layered model evaluated at min(h, 86 km); written so that the derivative at
        # exactly 86 km is the layered one (equal to the continuation's by construction).
        below_top = h <= top
        h_layer = jnp.where(below_top, h, top)
        dz_above = jnp.where(below_top, 0.0, h - top)

        r0 = USSA_EARTH_RADIUS_M
        H = r0 * h_layer / (r0 + h_layer)
        # Layer 0 below 11 km' (and below 0 km, where its formula is extended).
        H_b, T_b, L, lnrho_b = (jnp.full_like(H, c[0]) for c in _LAYER_CONSTANTS)
        for i in range(1, 7):
            above = H >= _H_BASE_M[i]
            H_b, T_b, L, lnrho_b = (jnp.where(above, float(c[i]), x) for c, x in zip(_LAYER_CONSTANTS, (H_b, T_b, L, lnrho_b)))
        dH = H - H_b
        R = USSA_GAS_CONSTANT_J_KGK
        g0 = USSA_G0_MPS2
        T = T_b + L * dH
        isothermal = L == 0.0
        # Double where: the log branch uses a non-zero lapse rate in isothermal layers so
        # that it (and its derivative) stays finite where it is discarded.
        L_safe = jnp.where(isothermal, 1e-3, L)
        log_T_ratio = jnp.where(isothermal, 0.0, jnp.log((T_b + L_safe * dH) / T_b))
        F = jnp.where(isothermal, dH / T_b, log_T_ratio / L_safe)
        # ln(rho) = ln(p / (R T)) = ln(rho_b) - (g0/R) F - ln(T/T_b).
        log_rho = (
            lnrho_b - (g0 / R) * F - log_T_ratio - dz_above / USSA_TOP_SCALE_HEIGHT_M + jnp.log(self.density_scale)
        )
        return T, log_rho

    def log_density_kg_m3(self, altitude_m: ArrayLike) -> Array:
        return self._temperature_log_density(altitude_m)[1]

    def __call__(self, altitude_m: ArrayLike) -> AtmosphereState:
        T, log_rho = self._temperature_log_density(altitude_m)
        R = USSA_GAS_CONSTANT_J_KGK
        rho = jnp.exp(log_rho)
        p = rho * R * T
        a = jnp.sqrt(USSA_HEAT_CAPACITY_RATIO * R * T)
        return AtmosphereState(temperature_K=T, pressure_Pa=p, density_kg_m3=rho, speed_of_sound_mps=a)


def ussa1976(altitude_m: ArrayLike) -> AtmosphereState:
    """U.S. Standard Atmosphere 1976 at geometric altitude ``altitude_m`` (m): ``USSA1976()(altitude_m)``."""
    return USSA1976()(altitude_m)


# --------------------------------------------------------------------------------------
# Analytic models
# --------------------------------------------------------------------------------------

_AIR_GAS_CONSTANT_J_KGK = 287.05287  # ICAO / ISO 2533 specific gas constant of dry air


class Exponential(AbstractAtmosphere):
    """Exponential atmosphere rho = rho0 exp(-h/H) (lecture notes §2.2, constant scale height).

    The temperature is constant and serves only the speed of sound (Mach number) and
    the pressure p = rho R T; it is *not* consistent with H (which would need
    H = R T / g).

    Attributes:
        rho0_kg_m3: density at h = 0, kg/m^3.
        scale_height_m: density scale height H, m.
        temperature_K: constant temperature, K.
        gas_constant_J_kgK: specific gas constant R, J/(kg K).
        heat_capacity_ratio: gamma (dimensionless).
    """

    rho0_kg_m3: Float[Array, ""] = real_field()
    scale_height_m: Float[Array, ""] = real_field()
    temperature_K: Float[Array, ""] = real_field(288.15)
    gas_constant_J_kgK: Float[Array, ""] = real_field(_AIR_GAS_CONSTANT_J_KGK)
    heat_capacity_ratio: Float[Array, ""] = real_field(1.4)

    def __call__(self, altitude_m: ArrayLike) -> AtmosphereState:
        # Through the logarithm, as a perturbation of it computes it (so that the
        # unperturbed PerturbedAtmosphere gives the same bits).
        rho = jnp.exp(self.log_density_kg_m3(altitude_m))
        T = jnp.broadcast_to(self.temperature_K, rho.shape).astype(rho.dtype)
        p = rho * self.gas_constant_J_kgK * T
        a = jnp.sqrt(self.heat_capacity_ratio * self.gas_constant_J_kgK * T)
        return AtmosphereState(temperature_K=T, pressure_Pa=p, density_kg_m3=rho, speed_of_sound_mps=a)

    def log_density_kg_m3(self, altitude_m: ArrayLike) -> Array:
        return jnp.log(self.rho0_kg_m3) - _as_float_array(altitude_m) / self.scale_height_m


class Isothermal(AbstractAtmosphere):
    """Exact isothermal atmosphere in inverse-square gravity (lecture notes §2.2).

    Hydrostatic equilibrium dp/dr = -rho g0 r0^2 / r^2 with p = rho R T, T constant,
    integrates to

        rho = rho0 exp(-(g0 r0^2 / (R T)) (1/r0 - 1/r)) = rho0 exp(-(g0 r0 / (R T)) h / (r0 + h)),

    r = r0 + h: an exponential in the geopotential altitude. The local scale height is
    H = R T / g(h), so g H = R T is exactly constant (§2.2).

    Attributes:
        rho0_kg_m3: density at h = 0, kg/m^3.
        temperature_K: temperature, K.
        radius_m: planet (reference) radius r0, m.
        g0_mps2: gravity at r0, m/s^2.
        gas_constant_J_kgK: specific gas constant R, J/(kg K).
        heat_capacity_ratio: gamma (dimensionless).
    """

    rho0_kg_m3: Float[Array, ""] = real_field()
    temperature_K: Float[Array, ""] = real_field()
    radius_m: Float[Array, ""] = real_field()
    g0_mps2: Float[Array, ""] = real_field()
    gas_constant_J_kgK: Float[Array, ""] = real_field(_AIR_GAS_CONSTANT_J_KGK)
    heat_capacity_ratio: Float[Array, ""] = real_field(1.4)

    def __call__(self, altitude_m: ArrayLike) -> AtmosphereState:
        h = _as_float_array(altitude_m)
        r0 = self.radius_m
        RT = self.gas_constant_J_kgK * self.temperature_K
        rho = self.rho0_kg_m3 * jnp.exp(-(self.g0_mps2 * r0 / RT) * h / (r0 + h))
        T = jnp.broadcast_to(self.temperature_K, rho.shape).astype(rho.dtype)
        p = rho * RT
        a = jnp.sqrt(self.heat_capacity_ratio * RT) * jnp.ones_like(rho)
        return AtmosphereState(temperature_K=T, pressure_Pa=p, density_kg_m3=rho, speed_of_sound_mps=a)

    def scale_height_m(self, altitude_m: ArrayLike) -> Array:
        """Local density scale height R T / g(h), m, with g(h) = g0 (r0/(r0 + h))^2."""
        h = _as_float_array(altitude_m)
        g = self.g0_mps2 * (self.radius_m / (self.radius_m + h)) ** 2
        return self.gas_constant_J_kgK * self.temperature_K / g


class Vacuum(AbstractAtmosphere):
    """No atmosphere: zero density and pressure.

    The temperature (and so the speed of sound) is finite, so that Mach numbers stay
    finite in vacuum trajectories (e.g. ascent above the atmosphere, lunar landing).

    Attributes:
        temperature_K: nominal temperature for the speed of sound, K.
        gas_constant_J_kgK: specific gas constant R, J/(kg K).
        heat_capacity_ratio: gamma (dimensionless).
    """

    temperature_K: Float[Array, ""] = real_field(288.15)
    gas_constant_J_kgK: Float[Array, ""] = real_field(_AIR_GAS_CONSTANT_J_KGK)
    heat_capacity_ratio: Float[Array, ""] = real_field(1.4)

    def __call__(self, altitude_m: ArrayLike) -> AtmosphereState:
        h = _as_float_array(altitude_m)
        zero = jnp.zeros_like(h) * self.temperature_K  # keeps altitude in the graph
        T = zero + self.temperature_K
        a = zero + jnp.sqrt(self.heat_capacity_ratio * self.gas_constant_J_kgK * self.temperature_K)
        return AtmosphereState(temperature_K=T, pressure_Pa=zero, density_kg_m3=zero, speed_of_sound_mps=a)


def mars_exponential() -> Exponential:
    """Exponential Mars atmosphere: rho0 = 0.0158 kg/m^3, H = 9354.5 m.

    The model widely used in Mars entry guidance studies (e.g. Tu, Munir, Mease and
    Bayard, "Drag-based predictive tracking guidance for Mars precision landing",
    J. Guidance, Control, and Dynamics 23(4), 2000, and many later Mars entry guidance
    papers). The temperature 210 K, R = 188.92 J/(kg K) (CO2) and gamma = 1.29 serve
    only the speed of sound (Mach number) and the pressure p = rho R T; they are not
    consistent with the scale height.
    """
    return Exponential(
        rho0_kg_m3=0.0158,
        scale_height_m=9354.5,
        temperature_K=210.0,
        gas_constant_J_kgK=188.92,
        heat_capacity_ratio=1.29,
    )


def scale_height_m(atmosphere: AbstractAtmosphere, altitude_m: ArrayLike) -> Array:
    """Density scale height H = -rho / (drho/dh), m, of any model (lecture notes §2.2).

    The derivative is taken by forward-mode automatic differentiation (the models are
    elementwise in altitude, so one JVP gives it for any input shape). Where the
    density does not decrease (e.g. :class:`Vacuum`) the result is ``inf``.
    """
    h = _as_float_array(altitude_m)
    rho, drho_dh = jax.jvp(lambda x: atmosphere(x).density_kg_m3, (h,), (jnp.ones_like(h),))
    decreasing = drho_dh < 0.0
    return jnp.where(decreasing, -rho / jnp.where(decreasing, drho_dh, -1.0), jnp.inf)
