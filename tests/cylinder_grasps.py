"""Hand-made grasps on the built-in cylinder, shared by the execution, IK and experiment tests."""

from __future__ import annotations

import numpy as np

from gpgrasp.planning.planner import GraspCandidate

RADIUS_M, HEIGHT_M = 0.035, 0.12  # the built-in cylinder


def cylinder_grasp(angles_deg, z_m: float = 0.06, variance: float = 1e-4) -> GraspCandidate:
    """Contacts on the built-in cylinder's side at ``angles_deg`` about its axis, height ``z_m``.

    ``contacts_n`` uses a GP-like normalization (centre at mid-height, radius 0.07 m), recorded as
    the grasp's ``gp_scale_m`` and ``gp_centre_m``.
    """
    a = np.radians(np.asarray(angles_deg, dtype=np.float64))
    n = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)
    P = RADIUS_M * n + [0.0, 0.0, z_m]
    centre, scale = np.array([0.0, 0.0, HEIGHT_M / 2]), 0.07
    return GraspCandidate(
        contacts_m=P,
        normals=n,
        contacts_n=(P - centre) / scale,
        variances=np.full(len(a), variance),
        Q_cm=0.0,
        epsilon=0.1,
        phi=np.full(8 * len(a), 1.0 / (8 * len(a))),
        s_thresh=0.03,
        mu=0.8,
        start=0,
        iterations=0,
        seconds=0.0,
        status="hand-made",
        violation=0.0,
        gp_scale_m=scale,
        gp_centre_m=centre,
    )


def trial_cell(grasp, cfg, controller="uncertainty", seed=1, settings=None, **kw) -> dict:
    """A trial cell (:func:`gpgrasp.execution.run_trial`'s plain data) of ``grasp`` configured as
    ``cfg`` on the built-in cylinder with the Allegro hand; ``kw`` adds keys (e.g. ``record``)."""
    from gpgrasp.execution import TrialSettings

    return {
        "hand": "allegro",
        "object": "cylinder",
        "grasp_index": 0,
        "grasp": grasp.to_dict(),
        "configuration": cfg.to_dict(),
        "controller": controller,
        "seed": seed,
        "settings": (settings or TrialSettings()).to_dict(),
        **kw,
    }
