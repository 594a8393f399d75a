"""Guidance: closed-loop entry guidance laws flown inside the integration.

A law is a pure function of the navigated state, the sensed accelerations and its own
carried state, returning the bank command (:class:`AbstractGuidanceLaw`); the closed-loop
integrator (:func:`simulate_guided`) calls it at a fixed period with a rate- and
acceleration-limited bank response between commands. The laws: the numerical
predictor-corrector of FNPEG (:class:`PredictorCorrector`) and Apollo-style reference
tracking with exact sensitivities (:class:`ReferenceTracking`); bank reversals from a
lateral corridor (:class:`CrossrangeCorridor`, :class:`HeadingCorridor`, or the predictive
logic's :class:`PredictedCrossrangeCorridor`).

This layer may import :mod:`edla_jax.models`, :mod:`edla_jax.dynamics` and
:mod:`edla_jax.simulation` only.
"""

from .attitude import BankLimits as BankLimits
from .attitude import bank_after_rad as bank_after_rad
from .attitude import roll_acceleration_rad_s2 as roll_acceleration_rad_s2
from .closed_loop import GuidanceHistory as GuidanceHistory
from .closed_loop import GuidedFlight as GuidedFlight
from .closed_loop import GuidedSimulation as GuidedSimulation
from .closed_loop import miss_components_m as miss_components_m
from .closed_loop import simulate_guided as simulate_guided
from .lateral import AbstractCorridor as AbstractCorridor
from .lateral import CrossrangeCorridor as CrossrangeCorridor
from .lateral import HeadingCorridor as HeadingCorridor
from .lateral import PredictedCrossrangeCorridor as PredictedCrossrangeCorridor
from .lateral import PredictedLateralMiss as PredictedLateralMiss
from .lateral import crossrange_m as crossrange_m
from .lateral import bearing_rad as bearing_rad
from .lateral import heading_error_rad as heading_error_rad
from .lateral import wrap_angle_rad as wrap_angle_rad
from .law import AbstractGuidanceLaw as AbstractGuidanceLaw
from .law import GuidanceState as GuidanceState
from .law import SensedAcceleration as SensedAcceleration
from .law import estimate_ratios as estimate_ratios
from .law import held_on_entry as held_on_entry
from .law import signed_command as signed_command
from .predictor import AbstractBankControls as AbstractBankControls
from .predictor import OnboardModel as OnboardModel
from .predictor import ScaledDensity as ScaledDensity
from .predictor import Target as Target
from .predictor import onboard_model as onboard_model
from .predictor import predict_final_state as predict_final_state
from .predictor import range_error_m as range_error_m
from .predictor_corrector import CORRECTOR_DERIVATIVES as CORRECTOR_DERIVATIVES
from .predictor_corrector import EnergyBankProfile as EnergyBankProfile
from .predictor_corrector import PredictorCorrector as PredictorCorrector
from .reference_tracking import ReferenceTracking as ReferenceTracking
from .reference_tracking import VerticalLiftProfile as VerticalLiftProfile
from .reference_tracking import reference_tracking as reference_tracking
