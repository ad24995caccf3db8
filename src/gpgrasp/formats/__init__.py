"""File formats: one module per format, each with its ``save`` and ``load`` that check the kind and
the schema and name the file in every error.

``grasps`` is the planner's GRASPS.json (``gpgrasp plan``), ``configurations`` the hand stage's
CONFIGS.json (``gpgrasp ik``, the pipeline's ``configs.json``), ``dexgraspbench`` the export to
DexGraspBench's grasp files (``gpgrasp export``). The GP model (``.npz``) is saved and
loaded by :class:`~gpgrasp.shape.gpis.GPIS` itself through the versioned archive of
:mod:`gpgrasp._io`, the IK model likewise by :class:`~gpgrasp.ik.learning.IKModel`. The stages
never import this package; the commands, the pipeline and the experiments do.
"""

from .configurations import (
    CONFIGS_KIND,
    CONFIGS_SCHEMA,
    configurations_document,
    load_configurations,
    save_configurations,
)
from .grasps import GRASPS_KIND, GRASPS_SCHEMA, grasps_document, load_grasps, save_grasps

__all__ = [
    "CONFIGS_KIND",
    "CONFIGS_SCHEMA",
    "GRASPS_KIND",
    "GRASPS_SCHEMA",
    "configurations_document",
    "grasps_document",
    "load_configurations",
    "load_grasps",
    "save_configurations",
    "save_grasps",
]
