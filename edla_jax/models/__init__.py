"""Physical models: the planet, atmospheres (USSA 1976, exponential, isothermal, vacuum,
perturbed), aerodynamics, heating, loads, winds, the vehicle, distances on the sphere, and the
constants and unit conversions they share.

Each model is a small final ``equinox.Module`` whose arrays are pytree leaves (so every
coefficient can be differentiated or vmapped) with a ``__call__`` in SI units. This is the
bottom layer: it imports nothing of the project (only JAX, equinox, NumPy).
"""

from . import constants as constants
from ._fields import as_float_array as as_float_array
from ._fields import as_float_vector as as_float_vector
from ._fields import check_number as check_number
from ._fields import is_traced as is_traced
from ._fields import real_field as real_field
from .aero import AbstractAero as AbstractAero
from .aero import ConstantAero as ConstantAero
from .aero import PolynomialAero as PolynomialAero
from .aero import ScaledAero as ScaledAero
from .aero import TableAero as TableAero
from .aero import TABLE_INTERPOLATIONS as TABLE_INTERPOLATIONS
from .aero import pchip as pchip
from .aero import hermite_weights as hermite_weights
from .atmosphere import USSA1976 as USSA1976
from .atmosphere import AbstractAtmosphere as AbstractAtmosphere
from .atmosphere import AtmosphereState as AtmosphereState
from .atmosphere import Exponential as Exponential
from .atmosphere import Isothermal as Isothermal
from .atmosphere import Vacuum as Vacuum
from .atmosphere import geopotential_altitude_m as geopotential_altitude_m
from .atmosphere import mars_exponential as mars_exponential
from .atmosphere import scale_height_m as scale_height_m
from .atmosphere import ussa1976 as ussa1976
from .geodesy import great_circle_angle_rad as great_circle_angle_rad
from .geodesy import haversine as haversine
from .heating import SUTTON_GRAVES_K_EARTH as SUTTON_GRAVES_K_EARTH
from .heating import SUTTON_GRAVES_K_MARS as SUTTON_GRAVES_K_MARS
from .heating import AbstractHeating as AbstractHeating
from .heating import Chapman as Chapman
from .heating import NoHeating as NoHeating
from .heating import PolynomialAlpha as PolynomialAlpha
from .heating import ScaledHeating as ScaledHeating
from .heating import SuttonGraves as SuttonGraves
from .heating import safe_power as safe_power
from .heating import safe_sqrt as safe_sqrt
from .loads import dynamic_pressure_Pa as dynamic_pressure_Pa
from .loads import load_factor_g as load_factor_g
from .loads import mach_number as mach_number
from .perturbed_atmosphere import PerturbedAtmosphere as PerturbedAtmosphere
from .tabulated_atmosphere import TabulatedAtmosphere as TabulatedAtmosphere
from .perturbed_atmosphere import catmull_rom as catmull_rom
from .planet import EARTH as EARTH
from .planet import MARS as MARS
from .planet import MOON as MOON
from .planet import Planet as Planet
from .planet import planet_preset as planet_preset
from .vehicle import Propulsion as Propulsion
from .wind import AbstractWind as AbstractWind
from .wind import PerturbedWind as PerturbedWind
from .wind import WindProfile as WindProfile
from .vehicle import Vehicle as Vehicle
