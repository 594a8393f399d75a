"""Simulation: control schedules, the forces at a state, the entry problem pytree, the
adaptive diffrax integrator with exact terminating events, the fixed-step RK4 batch
integrator, the multi-phase flight to the ground (parachutes, jettisons), the staged ascent, the outcome type family and the status enumerations.

Functions are written for one trajectory (batch them with ``jax.vmap``), pure, and
differentiable through their events. This layer may import :mod:`edla_jax.models` and
:mod:`edla_jax.dynamics` only.
"""

from .adaptive import Trajectory as Trajectory
from .adaptive import simulate as simulate
from .ascent import ASCENT_STATUS_NAMES as ASCENT_STATUS_NAMES
from .ascent import LIMIT_MODES as LIMIT_MODES
from .ascent import AscentForces as AscentForces
from .ascent import AscentProblem as AscentProblem
from .ascent import AscentSettings as AscentSettings
from .ascent import AscentTrajectory as AscentTrajectory
from .ascent import DeltaVBudget as DeltaVBudget
from .ascent import Guidance as Guidance
from .ascent import Segments as Segments
from .ascent import Stage as Stage
from .ascent import ascent_forces as ascent_forces
from .ascent import delta_v_budget as delta_v_budget
from .ascent import inertial_speed_mps as inertial_speed_mps
from .ascent import segments as segments
from .ascent import simulate_ascent as simulate_ascent
from .controls import INDEPENDENT_VARIABLES as INDEPENDENT_VARIABLES
from .controls import INTERPOLATIONS as INTERPOLATIONS
from .controls import ControlSchedules as ControlSchedules
from .controls import Schedule as Schedule
from .controls import constant_controls as constant_controls
from .controls import specific_energy_J_kg as specific_energy_J_kg
from .fixed_step import STATE_FORMS as STATE_FORMS
from .fixed_step import simulate_fixed_step as simulate_fixed_step
from .fixed_step import simulate_fixed_step_lanes as simulate_fixed_step_lanes
from .forces import FlightCondition as FlightCondition
from .forces import flight_condition as flight_condition
from .outcome import PEAK_QUANTITIES as PEAK_QUANTITIES
from .outcome import AbstractOutcome as AbstractOutcome
from .outcome import FlightOutcome as FlightOutcome
from .outcome import outcome_fields as outcome_fields
from .outcome import peak_fields as peak_fields
from .phases import TRIGGER_QUANTITIES as TRIGGER_QUANTITIES
from .phases import DeployWindow as DeployWindow
from .phases import Parachute as Parachute
from .phases import Phase as Phase
from .phases import PhasedProblem as PhasedProblem
from .phases import PhasedTrajectory as PhasedTrajectory
from .phases import Trigger as Trigger
from .phases import simulate_phases as simulate_phases
from .problem import HEAT_LOAD as HEAT_LOAD
from .problem import EntryProblem as EntryProblem
from .problem import SolverSettings as SolverSettings
from .problem import Termination as Termination
from .problem import check_initial_state as check_initial_state
from .problem import require_simple_environment as require_simple_environment
from .problem import vector_field as vector_field
from .rk4 import RK4 as RK4
from .rk4 import ButcherTableau as ButcherTableau
from .rk4 import rk4_step as rk4_step
from .rk4 import rk4_step_with_rate as rk4_step_with_rate
from .rk4 import rk4_steps as rk4_steps
from .rk4 import stage_coefficients as stage_coefficients
from .status import STATUS_CODES as STATUS_CODES
from .status import STATUS_NAMES as STATUS_NAMES
from .status import AscentStatus as AscentStatus
from .status import StatusEnumeration as StatusEnumeration
from .status import TrajectoryStatus as TrajectoryStatus
