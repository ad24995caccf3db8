"""Stage 4: grasp execution in MuJoCo (paper Sec. 5 and 6.5).

``controller`` holds the finger-closing control law of eqs. (25)-(28) and the position baseline
(pure math), ``scene`` the MuJoCo scene (table, true object, mocap-driven hand), ``settings`` the
trial's settings, ``trial`` one trial (a method per phase: settle, approach, close, lift and hold,
disturb), ``runner`` many trials over worker processes and their summaries, ``rehearsal`` the
robot's own trials of its grasps on the shape it believes (to rank them), ``animation`` an HTML
replay of one trial.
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
from .rehearsal import believed_mesh, rehearsal_order, rehearse
from .runner import (
    SimulationResult,
    cells_for,
    grasps_to_execute,
    realizable_grasps,
    resolve_hand,
    run_trials,
    simulate_grasps,
)
from .scene import Scene, SceneOptions, SimObject, prepare_object
from .settings import TrialSettings
from .trial import CONTROLLER_NAMES, DISTURBANCE_DIRECTIONS, Trial, TrialResult, run_trial, trial_seed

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
    "Trial",
    "TrialResult",
    "TrialSettings",
    "UncertaintyController",
    "believed_mesh",
    "blend",
    "cells_for",
    "finger_targets",
    "force_distribution",
    "force_gain",
    "grasps_to_execute",
    "position_covariance",
    "position_gain",
    "prepare_object",
    "realizable_grasps",
    "rehearsal_order",
    "rehearse",
    "resolve_hand",
    "run_trial",
    "run_trials",
    "simulate_grasps",
    "trial_seed",
]
