"""Step planning for bipedal walking: H-LIP stepping, adaptive step-to-step (S2S)
learning (state and output tracking), gait timing and step trajectories.

Holds: H-LIP, the S2S models and their estimators, the stepping controllers and their
safeguards, gait clock and impact-time estimate, Bezier step trajectories, paths and the
pure-pursuit follower. Pure numpy/scipy; imports none of the other stepwise packages.
"""

from .bezier import Bezier, TrajectoryPoint
from .estimators import (
    ESTIMATOR_METHODS,
    EstimatorConfig,
    ParameterEstimator,
    ProjectionEstimator,
    RLSEstimator,
    make_estimator,
)
from .gait import GaitClock, GaitTiming, ImpactTimeEstimator, StepTrajectories, StepTrajectoryConfig
from .hlip import GRAVITY, HLIPModel, shifted_flow
from .horizon import HorizonPlanner, small_qp
from .s2s import (
    P1Orbit,
    P2Orbit,
    S2SModel,
    bias_fixed_point,
    condition_number,
    controllability_matrix,
    deadbeat_gain,
    is_controllable,
    lqr_gain,
    p1_orbit_state,
    p1_output_feedforward,
    p2_orbit_states,
    p2_output_feedforward,
    p2_step_sizes,
    split_feedforward,
)
from .path import Path, PurePursuit, PurePursuitConfig, figure_eight_path, square_path
from .safeguards import Safeguards
from .stance import Stance
from .stepping import (
    CONTROLLER_NAMES,
    HLIPController,
    LegPlan,
    OutputTrackingController,
    StateTrackingController,
    StepLimits,
    Stepping3D,
    Stepping3DConfig,
    SteppingConfig,
    SteppingController,
    make_stepping_controller,
)

__all__ = [
    "Bezier", "TrajectoryPoint", "HorizonPlanner", "small_qp",
    "ESTIMATOR_METHODS", "EstimatorConfig", "ParameterEstimator", "ProjectionEstimator", "RLSEstimator",
    "make_estimator",
    "GaitClock", "GaitTiming", "ImpactTimeEstimator", "StepTrajectories", "StepTrajectoryConfig",
    "GRAVITY", "HLIPModel", "shifted_flow",
    "P1Orbit", "P2Orbit", "S2SModel", "bias_fixed_point", "condition_number", "controllability_matrix",
    "deadbeat_gain", "is_controllable", "lqr_gain", "p1_orbit_state", "p1_output_feedforward",
    "p2_orbit_states", "p2_output_feedforward", "p2_step_sizes", "split_feedforward",
    "Path", "PurePursuit", "PurePursuitConfig", "figure_eight_path", "square_path",
    "Safeguards", "Stance",
    "CONTROLLER_NAMES", "HLIPController", "LegPlan", "OutputTrackingController", "StateTrackingController",
    "StepLimits", "Stepping3D", "Stepping3DConfig", "SteppingConfig", "SteppingController",
    "make_stepping_controller",
]
