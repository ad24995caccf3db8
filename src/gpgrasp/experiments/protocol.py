"""The fair protocol of Tables 6 and 7 (issue 13): the tuning set, the evaluation set, their seeds.

Both controllers' free parameters are tuned (``gpgrasp tune-controllers``,
:mod:`gpgrasp.experiments.tuning`) on the *tuning set*: the built-in objects
:data:`TUNING_OBJECTS`, seen by the depth camera from the azimuths :data:`TUNING_AZIMUTHS_DEG`,
with the trial seeds drawn from :data:`TUNING_SEED`. Tables 6 and 7 are reported
(``gpgrasp reproduce --gains``) on the *evaluation set*, which no tuning saw: the shared meshes
:data:`EVALUATION_MESHES` (under :func:`shared_objects_dir`) seen from the azimuths
:data:`EVALUATION_AZIMUTHS_DEG`, with the seed :data:`EVALUATION_SEED`. A view is labelled
``object@azimuth`` where a set has more than one azimuth (:func:`view_labels`).
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = [
    "EVALUATION_AZIMUTHS_DEG",
    "EVALUATION_MESHES",
    "EVALUATION_SEED",
    "TUNING_AZIMUTHS_DEG",
    "TUNING_OBJECTS",
    "TUNING_SEED",
    "evaluation_objects",
    "shared_objects_dir",
    "view_labels",
]

#: The built-in objects the controllers are tuned on.
TUNING_OBJECTS = ("cylinder", "jug", "spray_bottle", "sphere", "box")
#: The camera azimuths (degrees) of the tuning set's partial views (the first alone in the quick
#: profile); the modelling stage's default camera is at 30.
TUNING_AZIMUTHS_DEG = (30.0, 210.0)
#: The seed of the tuning run (its grasps' planning starts, the candidates and the trial seeds).
TUNING_SEED = 1
#: The evaluation set: the shared meshes, relative to :func:`shared_objects_dir`.
EVALUATION_MESHES = {
    "bunny": "stanford_bunny.stl",
    "mustard": "ycb/YcbMustardBottle/textured_simple_reoriented.obj",
    "coffee_can": "ycb/YcbMasterChefCan/textured_simple_reoriented.obj",
    "cracker_box": "ycb/YcbCrackerBox/textured_simple_reoriented.obj",
}
#: The camera azimuths (degrees) of the evaluation set's views: none of the tuning set's.
EVALUATION_AZIMUTHS_DEG = (120.0,)
#: The seed of the evaluation (``gpgrasp reproduce``'s default).
EVALUATION_SEED = 0


def shared_objects_dir() -> Path:
    """Where the shared meshes are: ``$GPGRASP_SHARED_OBJECTS``, else ``../shared/objects`` beside
    the checkout (a git worktree elsewhere names it by the variable)."""
    env = os.environ.get("GPGRASP_SHARED_OBJECTS")
    return Path(env) if env else Path(__file__).resolve().parents[3].parent / "shared" / "objects"


def evaluation_objects(shared_dir: Path | None = None) -> list[tuple[str, str]]:
    """(label, path) of the evaluation meshes present under ``shared_dir``; a ``ValueError``
    when none is (the evaluation set is optional data, not part of gpgrasp)."""
    folder = Path(shared_dir) if shared_dir is not None else shared_objects_dir()
    found = [
        (label, str(folder / rel)) for label, rel in EVALUATION_MESHES.items() if (folder / rel).is_file()
    ]
    if not found:
        raise ValueError(
            f"no evaluation mesh under {folder} ({', '.join(EVALUATION_MESHES.values())}); "
            "set GPGRASP_SHARED_OBJECTS to the folder that holds them"
        )
    return found


def view_labels(objects, azimuths_deg) -> tuple[list[tuple[str, str]], dict[str, float]]:
    """The (label, source) of every object seen from every azimuth and each label's azimuth:
    ``name`` where there is one azimuth, ``name@azimuth`` where there are more."""
    out, azimuths = [], {}
    for label, src in objects:
        for az in azimuths_deg:
            name = label if len(azimuths_deg) == 1 else f"{label}@{az:g}"
            out.append((name, src))
            azimuths[name] = float(az)
    return out, azimuths
