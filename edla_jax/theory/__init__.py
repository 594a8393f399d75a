"""Closed forms of the lecture notes: first-order entry theory (chapter 2 and §1.4.3, the
:mod:`entry_theory` namespace), the rocket equation and its consequences (§3.2, §3.4) and
optimal staging (§3.5).

Pure, differentiable JAX functions of arrays. This layer may import :mod:`edla_jax.models`,
and :mod:`edla_jax.simulation` only to set up the full equations of motion as the theory
assumes, for comparison (:mod:`entry_theory.numeric`).
"""

from . import entry_theory as entry_theory
from . import rocket as rocket
from .rocket import PROPELLANTS as PROPELLANTS
from .rocket import MassParameters as MassParameters
from .rocket import Propellant as Propellant
from .rocket import burnout_range_m as burnout_range_m
from .rocket import burnout_time_s as burnout_time_s
from .rocket import divergence_time_s as divergence_time_s
from .rocket import exhaust_velocity_mps as exhaust_velocity_mps
from .rocket import ideal_velocity_increment_mps as ideal_velocity_increment_mps
from .rocket import inertial_acceleration_mps2 as inertial_acceleration_mps2
from .rocket import mass_parameters as mass_parameters
from .rocket import mass_ratio_from_ratios as mass_ratio_from_ratios
from .rocket import propellant_mass_kg as propellant_mass_kg
from .rocket import propellant_ratio_from_ratios as propellant_ratio_from_ratios
from .rocket import specific_thrust as specific_thrust
from .rocket import thrust_to_weight as thrust_to_weight
from .rocket import tsiolkovsky_delta_v_mps as tsiolkovsky_delta_v_mps
from .rocket import vacuum_speed_mps as vacuum_speed_mps
from .staging import StagingConstraints as StagingConstraints
from .staging import StagingSolution as StagingSolution
from .staging import augmented_index as augmented_index
from .staging import bounded_lagrange_staging as bounded_lagrange_staging
from .staging import delta_v_of_mass_ratios_mps as delta_v_of_mass_ratios_mps
from .staging import equal_stage_staging as equal_stage_staging
from .staging import lagrange_staging as lagrange_staging
from .staging import log_total_to_payload as log_total_to_payload
from .staging import max_delta_v_mps as max_delta_v_mps
from .staging import stage_weights as stage_weights
from .staging import staging_solution as staging_solution
from .staging import thrust_to_weight_at_ignition as thrust_to_weight_at_ignition
from .staging import total_to_payload as total_to_payload
from .staging import two_stage_staging as two_stage_staging
