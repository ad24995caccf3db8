"""Stage 3: hand configurations for planned contacts (paper Sec. 4): virtual-frame GMM inverse
kinematics, online query and refinement.

The pipeline's call is :func:`configure_grasps`::

    from gpgrasp.ik import configure_grasps
    results = configure_grasps(plan.grasps, "allegro", gp, table_z_obj=0.0)  # built-in IK model
    best = results[0].best                                   # a HandConfiguration, or None

Pieces: :mod:`~gpgrasp.ik.virtual_frame` (eqs. 15-18), :mod:`~gpgrasp.ik.learning` (the GMM,
BIC, training on grasp-like data, :class:`IKModel`, sampling p(Theta | L, N)),
:mod:`~gpgrasp.ik.query` (eqs. 21-24), :mod:`~gpgrasp.ik.refine` (Levenberg-Marquardt with pad
alignment, clearance and self-contact terms, or the paper's COBYLA),
:mod:`~gpgrasp.ik.collision` (the GP's signed distance on a grid, the hand against it and the
table), :mod:`~gpgrasp.ik.approach` (the pre-grasp), :mod:`~gpgrasp.ik.options` (the stage's
settings: :class:`ScreenOptions`, :class:`RefineOptions`, :class:`CollisionOptions`,
:class:`ApproachOptions`, together :class:`ConfigureOptions`), :mod:`~gpgrasp.ik.configure`
(the whole stage, CONFIGS.json). The refinement's one-configuration kinematics are
:mod:`gpgrasp.hands.mj_kinematics`.
"""

from .approach import ApproachOptions
from .configuration import HandConfiguration
from .configure import (
    GraspConfigurations,
    configurations_document,
    configure_grasps,
    configure_in_groups,
    load_configurations,
    resolve_ik_model,
)
from .learning import IKModel, train_ik
from .options import CollisionOptions, ConfigureOptions, ScreenOptions
from .query import QueryResult, query_hand
from .refine import RefineOptions, refine_configuration
from .virtual_frame import encode_query, virtual_frame

__all__ = [
    "ApproachOptions",
    "CollisionOptions",
    "ConfigureOptions",
    "GraspConfigurations",
    "HandConfiguration",
    "IKModel",
    "QueryResult",
    "RefineOptions",
    "ScreenOptions",
    "configurations_document",
    "configure_grasps",
    "configure_in_groups",
    "encode_query",
    "load_configurations",
    "query_hand",
    "refine_configuration",
    "resolve_ik_model",
    "train_ik",
    "virtual_frame",
]
