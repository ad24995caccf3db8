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
:mod:`~gpgrasp.ik.kinematics` (the refinement's fast kinematics and Jacobians),
:mod:`~gpgrasp.ik.collision` (the GP's signed distance on a grid, the hand against it and the
table), :mod:`~gpgrasp.ik.configure` (the whole stage, CONFIGS.json).
"""

from .configuration import HandConfiguration
from .configure import (
    GraspConfigurations,
    configurations_document,
    configure_grasps,
    load_configurations,
    resolve_ik_model,
)
from .learning import IKModel, train_ik
from .query import QueryResult, query_hand
from .refine import refine_configuration
from .virtual_frame import encode_query, virtual_frame

__all__ = [
    "GraspConfigurations",
    "HandConfiguration",
    "IKModel",
    "QueryResult",
    "configurations_document",
    "configure_grasps",
    "encode_query",
    "load_configurations",
    "query_hand",
    "refine_configuration",
    "resolve_ik_model",
    "train_ik",
    "virtual_frame",
]
