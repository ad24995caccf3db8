"""What the robot knows of the object besides the planned grasp: its mass, from the GP; and the
forces of eq. (28) it asks from that knowledge (:func:`held_distribution`).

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

import numpy as np

from .._validation import check_int, check_positive

__all__ = [
    "DENSITY_PRIOR_KG_M3",
    "ESTIMATED_MASS_REL_SIGMA",
    "PRIOR_MASS_KG",
    "estimate_mass_kg",
    "held_distribution",
    "mass_from_model",
    "robot_distribution",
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


def robot_distribution(contacts_m, normals, settings, *, mu: float, com_m, gravity_dir=(0.0, 0.0, -1.0)):
    """Eq. (28)'s distribution (:func:`~gpgrasp.execution.controller.force_distribution`) on
    ``contacts_m`` with the mass the robot knows (:meth:`TrialSettings.robot_mass`) and the
    settings' uncertainty of friction and margins, at friction ``mu``, about ``com_m``, gravity
    along ``gravity_dir``; the ValueError where these contacts cannot hold that weight in their
    cones."""
    from .controller import ForceMargins, force_distribution

    mass_kg, mass_rel_sigma, _ = settings.robot_mass()
    return force_distribution(
        contacts_m,
        normals,
        mass_kg=mass_kg,
        mu=mu,
        com_m=com_m,
        gravity_dir=gravity_dir,
        mass_rel_sigma=mass_rel_sigma,
        mu_rel_sigma=settings.mu_rel_sigma,
        margins=ForceMargins(safety=settings.safety, f_min_n=settings.f_min_n),
    )


def held_distribution(
    contacts_m,
    normals,
    settings,
    *,
    planner_mu: float,
    com_m,
    gravity_dir=(0.0, 0.0, -1.0),
    limits=None,
    fingers=None,
):
    """The distribution of eq. (28) the robot asks for a grasp, and why it is not the first choice:
    ``(ForceDistribution or None, reason or None)``.

    With the mass the robot knows (:meth:`TrialSettings.robot_mass`) about ``com_m`` (the GP's
    centre), gravity along ``gravity_dir`` (the nominal pose's, object frame) and the settings'
    margins, it takes the distribution at the friction it assumes (``settings.assumed_mu``, None:
    ``planner_mu``) where one exists and asks no finger more than its limit (``limits`` (k,) N,
    :meth:`~gpgrasp.hands.Hand.contact_force_limits`; none with ``settings.respect_force_limits``
    off): reason None. Else, with ``settings.fallback_forces == "planner_mu"`` and ``planner_mu``
    above the assumed friction, the same at ``planner_mu``: the reason why the first failed.
    Else None and that reason; a trial then falls back on friction-only forces. ``fingers``
    names the contacts in the reasons. Trials (:meth:`Trial.plan`) and the synthesis's hold
    ranking (``SynthesisOptions.rank``) both ask through here.
    """
    assumed = planner_mu if settings.assumed_mu is None else float(settings.assumed_mu)
    use_limits = limits is not None and settings.respect_force_limits
    names = list(fingers) if fingers is not None else [f"contact {i}" for i in range(len(normals))]

    def at(mu):
        try:
            f = robot_distribution(contacts_m, normals, settings, mu=mu, com_m=com_m, gravity_dir=gravity_dir)
        except ValueError as exc:
            return None, str(exc)
        if use_limits:
            ratio = f.f_d / np.asarray(limits, dtype=np.float64)
            worst = int(np.argmax(ratio))
            if ratio[worst] > 1.0:
                return None, (
                    f"eq. (28) asks {f.f_d[worst]:.1f} N of {names[worst]}, over the "
                    f"{limits[worst]:.1f} N its actuators push at the configured joints"
                )
        return f, None

    forces, reason = at(assumed)
    if forces is not None:
        return forces, None
    if settings.fallback_forces == "planner_mu" and planner_mu > assumed:
        planned, _ = at(planner_mu)
        if planned is not None:
            return planned, f"eq. (28) at the planner's mu {planner_mu:g}: {reason}"
    return None, reason
