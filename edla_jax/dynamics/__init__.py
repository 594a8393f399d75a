"""Equations of motion of a point mass over a spherical, rotating planet (lecture notes
§1.3–1.4): the state vector and the specific force that drives it, the general spherical
model and its particular cases, the same motion in planet-fixed Cartesian vectors, the
conversions between inertial and planet-relative velocity, and the vectorised sine and
cosine the equations use.

Every model is a pure ``f(state, force, planet) -> d(state)/dt`` for one trajectory. This
layer may import :mod:`edla_jax.models` only.
"""

from .cartesian import CARTESIAN_MODELS as CARTESIAN_MODELS
from .cartesian import LON_INDEX as LON_INDEX
from .cartesian import Q_INDEX as Q_INDEX
from .cartesian import altitude_speed as altitude_speed
from .cartesian import cartesian_vector_field as cartesian_vector_field
from .cartesian import from_spherical as from_spherical
from .cartesian import heading_rad as heading_rad
from .cartesian import pseudo_spherical as pseudo_spherical
from .cartesian import to_spherical as to_spherical
from .frames import inertial_to_relative as inertial_to_relative
from .frames import lvlh_components as lvlh_components
from .frames import relative_to_inertial as relative_to_inertial
from .sincos import sin_cos as sin_cos
from .spherical import DYNAMICS_MODELS as DYNAMICS_MODELS
from .spherical import equatorial as equatorial
from .spherical import flat as flat
from .spherical import free_flight as free_flight
from .spherical import nonrotating as nonrotating
from .spherical import rotating as rotating
from .state import GAMMA as GAMMA
from .state import LAT as LAT
from .state import LON as LON
from .state import MASS as MASS
from .state import PSI as PSI
from .state import STATE_NAMES as STATE_NAMES
from .state import STATE_SIZE as STATE_SIZE
from .state import EquationsOfMotion as EquationsOfMotion
from .state import H as H
from .state import SpecificForce as SpecificForce
from .state import V as V
