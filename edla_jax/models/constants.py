"""Physical constants and unit conversions (SI inside; DESIGN.md "Conventions").

Every conversion is "multiply a value in the named non-SI unit by this to get SI",
e.g. ``h_m = h_ft * FT_M``. Exact values are marked as such (defined by the
international yard and pound agreement of 1959, NIST SP 811).
"""

from __future__ import annotations

import math

# Standard gravity, m/s^2 (exact, CGPM 1901): the unit of load factors ("g") and the
# g0 of specific impulse, T = mdot g0 Isp (§3.2). Not a planet's surface gravity.
G0_STANDARD_MPS2 = 9.80665

# Length: international foot, m (exact).
FT_M = 0.3048
# Area: square foot, m^2 (exact, FT_M**2).
FT2_M2 = FT_M**2
# Volume: cubic foot, m^3 (exact, FT_M**3).
FT3_M3 = FT_M**3
# Speed: foot per second, m/s (exact).
FPS_MPS = FT_M
# Standard gravity in English units, ft/s^2 (G0_STANDARD_MPS2 / FT_M = 32.174049 ft/s^2).
G0_STANDARD_FPS2 = G0_STANDARD_MPS2 / FT_M

# Mass: slug (1 lbf s^2/ft), kg (= LB_KG * G0_STANDARD_FPS2).
SLUG_KG = 14.59390294
# Mass: avoirdupois pound, kg (exact).
LB_KG = 0.45359237
# Force: pound-force, N (exact, LB_KG * G0_STANDARD_MPS2).
LBF_N = LB_KG * G0_STANDARD_MPS2
# Density: slug per cubic foot, kg/m^3 (SLUG_KG / FT3_M3 = 515.378818 kg/m^3).
SLUG_FT3_KG_M3 = SLUG_KG / FT3_M3
# Pressure: pound-force per square foot, Pa (LBF_N / FT2_M2 = 47.880259 Pa).
PSF_PA = LBF_N / FT2_M2

# Energy: International Table British thermal unit, J (exact).
BTU_J = 1055.05585262
# Heat flux: BTU/ft^2/s, W/m^2 (BTU_J / FT2_M2 = 11356.5267; the value 11356.53 quoted
# with the Shuttle benchmark, Betts Example 6.1, is kept so results match the literature).
BTU_FT2_S_TO_W_M2 = 11356.53
# Heat load: BTU/ft^2, J/m^2 (same factor as the flux: the time unit is the second).
BTU_FT2_TO_J_M2 = BTU_FT2_S_TO_W_M2

# Angles: one degree in radians (exact, pi/180), and one radian in degrees.
DEG = math.pi / 180.0
RAD_DEG = 180.0 / math.pi
