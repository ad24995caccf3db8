"""Stage 4: grasp execution in MuJoCo (paper Sec. 5 and 6.5).

``controller`` holds the finger-closing control law of eqs. (25)-(28) and the position baseline
(pure math), ``scene`` the MuJoCo scene (table, true object, mocap-driven hand), ``trials`` the
trial sequence (approach, close, lift, hold, disturbances), many trials over worker processes and
the Tables 6 and 7 experiment, ``animation`` an HTML replay of one trial.
"""

from .controller import (
    ControllerParams,
    FingerTargets,
    ForceDistribution,
    PositionController,
    UncertaintyController,
    blend,
    finger_targets,
    force_distribution,
    force_gain,
    position_covariance,
    position_gain,
)
from .scene import Scene, SceneOptions, SimObject, prepare_object
from .trials import (
    CONTROLLER_NAMES,
    DISTURBANCE_DIRECTIONS,
    SimulationResult,
    TrialResult,
    TrialSettings,
    cells_for,
    load_configurations,
    realizable_grasps,
    resolve_hand,
    run_tables,
    run_trial,
    run_trials,
    simulate_grasps,
    trial_seed,
)

__all__ = [
    "CONTROLLER_NAMES",
    "DISTURBANCE_DIRECTIONS",
    "ControllerParams",
    "FingerTargets",
    "ForceDistribution",
    "PositionController",
    "Scene",
    "SceneOptions",
    "SimObject",
    "SimulationResult",
    "TrialResult",
    "TrialSettings",
    "UncertaintyController",
    "blend",
    "cells_for",
    "finger_targets",
    "force_distribution",
    "force_gain",
    "load_configurations",
    "position_covariance",
    "position_gain",
    "prepare_object",
    "realizable_grasps",
    "resolve_hand",
    "run_tables",
    "run_trial",
    "run_trials",
    "simulate_grasps",
    "trial_seed",
]
