"""First-order entry theory of the lecture notes' chapter 2 (and §1.4.3), as pure,
differentiable JAX functions.

* :mod:`.nondimensional` — Chapman's variables Z, u (§2.3) and the loads in them;
* :mod:`.scale_height` — the density scale height of §2.2;
* :mod:`.glide` — equilibrium gliding entry (§2.5, §2.7.1);
* :mod:`.ballistic` — Allen–Eggers ballistic entry (§2.6, §2.7.2);
* :mod:`.tables` — Tables 2.2 and 2.3;
* :mod:`.order_of_magnitude` — the terms of the equations of motion against g (§1.4.3);
* :mod:`.numeric` — the full equations of motion set up as the theory assumes.

Every function works elementwise on arrays (or under ``jax.vmap``) and is
differentiable with respect to all its arguments.
"""

from .ballistic import ballistic_altitude_variable as ballistic_altitude_variable
from .ballistic import (
    ballistic_average_heat_flux_bar as ballistic_average_heat_flux_bar,
)
from .ballistic import (
    ballistic_critical_altitude_variable as ballistic_critical_altitude_variable,
)
from .ballistic import ballistic_deceleration_g as ballistic_deceleration_g
from .ballistic import ballistic_heat_flux_bar as ballistic_heat_flux_bar
from .ballistic import ballistic_heat_load_bar as ballistic_heat_load_bar
from .ballistic import ballistic_heat_load_J_m2 as ballistic_heat_load_J_m2
from .ballistic import (
    ballistic_max_average_heat_flux_altitude_variable as ballistic_max_average_heat_flux_altitude_variable,
)
from .ballistic import (
    ballistic_max_average_heat_flux_bar as ballistic_max_average_heat_flux_bar,
)
from .ballistic import ballistic_max_deceleration_g as ballistic_max_deceleration_g
from .ballistic import (
    ballistic_max_deceleration_mps2 as ballistic_max_deceleration_mps2,
)
from .ballistic import (
    ballistic_max_heat_flux_altitude_variable as ballistic_max_heat_flux_altitude_variable,
)
from .ballistic import ballistic_max_heat_flux_bar as ballistic_max_heat_flux_bar
from .ballistic import (
    ballistic_peak_deceleration_altitude_m as ballistic_peak_deceleration_altitude_m,
)
from .ballistic import (
    ballistic_peak_deceleration_speed_mps as ballistic_peak_deceleration_speed_mps,
)
from .ballistic import ballistic_peak_heat_flux_W_m2 as ballistic_peak_heat_flux_W_m2
from .ballistic import ballistic_peak_is_above_ground as ballistic_peak_is_above_ground
from .ballistic import ballistic_peak_parameter as ballistic_peak_parameter
from .ballistic import ballistic_speed_ratio as ballistic_speed_ratio
from .ballistic import ballistic_speed_variable as ballistic_speed_variable
from .glide import GLIDE_PEAK_AVERAGE_HEAT_FLUX_U as GLIDE_PEAK_AVERAGE_HEAT_FLUX_U
from .glide import GLIDE_PEAK_HEAT_FLUX_U as GLIDE_PEAK_HEAT_FLUX_U
from .glide import glide_altitude_variable as glide_altitude_variable
from .glide import glide_average_heat_flux_bar as glide_average_heat_flux_bar
from .glide import glide_deceleration_g as glide_deceleration_g
from .glide import glide_flight_path_rad as glide_flight_path_rad
from .glide import glide_heat_flux_bar as glide_heat_flux_bar
from .glide import glide_heat_load_bar as glide_heat_load_bar
from .glide import glide_load_factor_g as glide_load_factor_g
from .glide import glide_max_average_heat_flux_bar as glide_max_average_heat_flux_bar
from .glide import glide_max_heat_flux_bar as glide_max_heat_flux_bar
from .glide import glide_range_rad as glide_range_rad
from .glide import glide_speed_variable as glide_speed_variable
from .glide import glide_time_of_flight_s as glide_time_of_flight_s
from .glide import glide_total_heat_load_bar as glide_total_heat_load_bar
from .nondimensional import (
    altitude_from_altitude_variable as altitude_from_altitude_variable,
)
from .nondimensional import altitude_variable as altitude_variable
from .nondimensional import average_heat_flux_W_m2 as average_heat_flux_W_m2
from .nondimensional import chapman_constant as chapman_constant
from .nondimensional import (
    density_from_altitude_variable as density_from_altitude_variable,
)
from .nondimensional import dynamic_pressure_Pa as dynamic_pressure_Pa
from .nondimensional import heat_flux_planet_factor as heat_flux_planet_factor
from .nondimensional import heat_flux_W_m2 as heat_flux_W_m2
from .nondimensional import heat_load_J_m2 as heat_load_J_m2
from .nondimensional import heat_load_planet_factor as heat_load_planet_factor
from .nondimensional import heat_vehicle_factor as heat_vehicle_factor
from .nondimensional import load_factor_g as load_factor_g
from .nondimensional import (
    nondimensional_average_heat_flux as nondimensional_average_heat_flux,
)
from .nondimensional import nondimensional_heat_flux as nondimensional_heat_flux
from .nondimensional import speed_from_speed_variable as speed_from_speed_variable
from .nondimensional import speed_variable as speed_variable
from .nondimensional import tangential_deceleration_g as tangential_deceleration_g
from .order_of_magnitude import AccelerationTerms as AccelerationTerms
from .order_of_magnitude import acceleration_terms as acceleration_terms
from .order_of_magnitude import orbital_speed_mps as orbital_speed_mps
from .scale_height import constant_scale_height_m as constant_scale_height_m
from .scale_height import isothermal_scale_height_m as isothermal_scale_height_m
from .scale_height import radius_over_scale_height as radius_over_scale_height
from .scale_height import (
    scale_height_from_temperature_m as scale_height_from_temperature_m,
)
from .scale_height import ussa1976_scale_height_m as ussa1976_scale_height_m
from .tables import CriticalCondition as CriticalCondition
from .tables import ballistic_maxima_table as ballistic_maxima_table
from .tables import glide_maxima_table as glide_maxima_table
from .tables import maxima_table_markdown as maxima_table_markdown
