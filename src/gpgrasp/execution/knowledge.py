"""What the robot knows of the object besides the planned grasp: its mass, from the GP.

The desired forces of eq. (28) need the object's mass. The robot does not weigh the object before
grasping it; it has the shape model. :func:`estimate_mass_kg` takes the volume enclosed by the GP's
surface (marching cubes, :func:`gpgrasp.shape.meshing.surface_mesh`) times a density prior,
:data:`DENSITY_PRIOR_KG_M3`. A user who knows the mass gives it instead (``--mass-kg``,
:attr:`~gpgrasp.execution.settings.TrialSettings.nominal_mass_kg`). Where neither is at hand
(a hand-made grasp with no model), the trial assumes :data:`PRIOR_MASS_KG`. The simulated object's
true mass enters the physics only.
"""

from __future__ import annotations

import os

from .._validation import check_int, check_positive

__all__ = [
    "DENSITY_PRIOR_KG_M3",
    "ESTIMATED_MASS_REL_SIGMA",
    "PRIOR_MASS_KG",
    "estimate_mass_kg",
    "mass_from_model",
]

#: The density assumed for an object the robot only sees (kg/m^3). Graspable household objects are
#: mostly hollow or filled plastic, card or glass: the YCB objects' masses over their meshes'
#: volumes lie between about 200 (boxes, empty containers) and 1200 (full bottles) kg/m^3, and 500
#: is near the middle of that range on a log scale (the geometric mean of 200 and 1200 is 490).
DENSITY_PRIOR_KG_M3 = 500.0

#: The relative standard deviation of an estimated mass (eq. 28's ``mass_rel_sigma`` where the
#: mass is estimated): the density prior spans a factor of about 2 either way of the YCB range, and
#: the GP's volume from one partial view is itself off by tens of percent on the unseen side.
ESTIMATED_MASS_REL_SIGMA = 0.5

#: The mass assumed where the robot has neither a model nor a given mass (kg): a typical object
#: for a hand of this size (the YCB objects an Allegro hand can lift weigh 0.1-0.6 kg).
PRIOR_MASS_KG = 0.3


def estimate_mass_kg(gp, density_kg_m3: float = DENSITY_PRIOR_KG_M3, resolution: int = 32) -> float:
    """The GP's enclosed volume (marching cubes at ``resolution`` per axis) times the density (kg).

    Raises ``ValueError`` when the GP's surface encloses no volume.
    """
    from ..shape.meshing import surface_mesh

    density_kg_m3 = check_positive("density_kg_m3", density_kg_m3)
    resolution = check_int("resolution", resolution, minimum=8)
    mesh = surface_mesh(gp, resolution=resolution, with_variance=False, with_normal_std=False)
    volume = float(mesh.volume)
    if not volume > 0:
        raise ValueError(f"the GP's surface encloses no volume ({volume:g} m^3): no mass estimate")
    return density_kg_m3 * volume


def mass_from_model(model_path, relative_to=None, density_kg_m3: float = DENSITY_PRIOR_KG_M3):
    """``(mass_kg, note)``: the estimate from the model file ``model_path`` (a path as a CONFIGS.json
    names it, tried beside ``relative_to``'s folder first), or ``(None, why not)``."""
    from ..shape.gpis import GPIS

    if not model_path:
        return None, "the configurations name no shape model"
    candidates = [str(model_path)]
    if relative_to is not None and not os.path.isabs(str(model_path)):
        candidates.insert(
            0, os.path.join(os.path.dirname(os.path.abspath(str(relative_to))), str(model_path))
        )
    path = next((p for p in candidates if os.path.isfile(p)), None)
    if path is None:
        return None, f"the shape model {model_path} was not found"
    try:
        return estimate_mass_kg(
            GPIS.load(path), density_kg_m3
        ), f"GP volume of {path} x {density_kg_m3:g} kg/m^3"
    except ValueError as exc:
        return None, f"no estimate from {path}: {exc}"
