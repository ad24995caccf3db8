"""Rehearsal: the robot's own trials of its grasps on the object it believes, to rank them.

Before it executes, a robot with a physics engine can try each of its grasps on the object as it
knows it, and keep the ones that hold there. What it knows, and all a rehearsal reads:

* the shape: the GP's surface f_d = 0 (:func:`gpgrasp.shape.meshing.surface_mesh`), standing on
  the table (:func:`believed_mesh`: the GP's bottom is unseen and often floats a few millimetres
  above the table or meets it in a point, where the real object stands on it; the mesh gets the
  foot its lowest ``foot_m`` project onto the table, and nothing below the table);
* the pose: the nominal one, perturbed by the trials' own noise model (the robot knows how far it
  may be off, not where the object is);
* the mass: the one the trials assume (:meth:`TrialSettings.robot_mass`: the user's, else the
  GP's volume times the density prior);
* the friction: the planner's ``mu`` (what the grasp was planned with);
* the controller and every setting of the trials that will follow.

The true mesh, mass, friction and pose are never read. :func:`rehearse` runs ``trials`` such trials
per grasp (their seeds a stream apart from the execution's) and :func:`rehearsal_order` ranks the
grasps by their rehearsal successes, the given order breaking ties. Where the GP's shape is far from
the true one the rehearsal says little (a GP that bulges where the object does not pushes the hand
back on the approach in every rehearsal and none on the true object); the given order then stands.
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import trimesh

from .._validation import check_int, check_nonnegative, check_positive

__all__ = [
    "FOOT_M",
    "believed_mesh",
    "believed_object_path",
    "rehearsal_order",
    "rehearse",
    "rehearse_dexgraspbench",
]

#: The believed object's foot: its lowest ``FOOT_M`` of surface projected onto the table. 2 cm: on
#: the sphere's partial views the GP's lowest 5 mm lie off the centre of mass (the believed ball
#: tipped over in every rehearsal), its lowest 2 cm ring the centre.
FOOT_M = 0.02
#: The marching cubes' resolution per axis of the believed mesh (3-7 thousand faces on the built-in
#: objects' GPs; CoACD takes up to 13 s on the spray bottle's, once per GP, cached by its hash).
RESOLUTION = 48
#: The rehearsal's seeds are this stream of the execution's seed (numpy's SeedSequence spawn key).
SEED_STREAM = 7


def believed_mesh(gp, table_z_obj: float | None, *, resolution: int = RESOLUTION, foot_m: float = FOOT_M):
    """The GP's surface as a closed mesh (metres, object frame) standing on the table at
    ``table_z_obj``: the convex hull of its vertices within ``foot_m`` of the table's height and
    of their projections onto the table joined to it, and everything below the table cut off (no
    table: the surface as it is). Raises ``ValueError`` where the GP encloses nothing above it."""
    from ..shape.meshing import surface_mesh

    check_int("resolution", resolution, minimum=8)
    foot_m = check_nonnegative("foot_m", foot_m)
    mesh = surface_mesh(gp, resolution=resolution, with_variance=False, with_normal_std=False)
    if table_z_obj is None:
        return mesh
    z0 = float(table_z_obj)
    V = np.asarray(mesh.vertices, dtype=np.float64)
    low = V[V[:, 2] < max(z0, float(V[:, 2].min())) + foot_m]
    if len(low) >= 3:
        base = np.column_stack([low[:, :2], np.full(len(low), z0)])
        try:
            foot = trimesh.convex.convex_hull(np.vstack([low, base]))
            mesh = trimesh.boolean.union([mesh, foot], engine="manifold")
        except (ValueError, RuntimeError):  # a degenerate foot (points on a line, Qhull's error)
            pass
    lo, hi = np.asarray(mesh.bounds)
    size = float(np.max(hi - lo)) + 1.0
    above = trimesh.creation.box(extents=[size, size, size])
    above.apply_translation([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, z0 + size / 2])
    cut = trimesh.boolean.intersection([mesh, above], engine="manifold")
    if len(cut.faces) == 0 or not cut.volume > 0:
        raise ValueError("the GP's surface encloses no volume above the table: nothing to rehearse on")
    return cut


def believed_object_path(gp, table_z_obj: float | None, **kwargs) -> Path:
    """:func:`believed_mesh` written as an STL in the cache (``cache_dir()/rehearsal``, named by
    its hash; the simulation's convex pieces are cached by the same hash): a mesh path the trials
    load like any other object."""
    from ..objects import GraspObject
    from .scene import cache_dir

    mesh = believed_mesh(gp, table_z_obj, **kwargs)
    path = cache_dir() / "rehearsal" / f"gp-{GraspObject('believed', mesh).mesh_hash[:24]}.stl"
    if not path.is_file():
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.stl")  # concurrent runs do not collide
        mesh.export(tmp)
        tmp.replace(path)
    return path


def rehearse(
    hand,
    gp,
    grasps,
    *,
    table_z_obj: float | None,
    trials: int = 2,
    seed: int = 0,
    settings=None,
    mu: float = 0.8,
    controller: str = "uncertainty",
    workers: int | None = None,
) -> list[dict]:
    """``trials`` rehearsals of each of ``grasps`` (``(index, GraspCandidate, configurations)``,
    as :func:`~gpgrasp.execution.runner.simulate_grasps` takes them) on the believed object (see
    the module): per grasp ``{"grasp", "successes", "trials", "failures"}``, in the given order.

    ``settings`` are the trials' own (TrialSettings, the robot's mass in them: ``knowing``); the
    rehearsal's object has the mass they assume and friction ``mu``, its seeds drawn from
    ``seed``'s stream :data:`SEED_STREAM`."""
    from .runner import simulate_grasps
    from .settings import TrialSettings

    trials = check_int("trials", trials, minimum=1)
    mu = check_positive("mu", mu)
    grasps = list(grasps)
    if not grasps:
        return []
    settings = settings or TrialSettings()
    mass, _, _ = settings.robot_mass()
    believed = replace(settings, mass_kg=float(mass), density_kg_m3=None, friction=float(mu))
    path = believed_object_path(gp, table_z_obj)
    stream = int(np.random.SeedSequence(int(seed), spawn_key=(SEED_STREAM,)).generate_state(1)[0])
    name = hand if isinstance(hand, str) else hand.name
    sim = simulate_grasps(
        name, str(path), grasps, controllers=(controller,), trials=trials, seed=stream,
        settings=believed, workers=workers,
    )  # fmt: skip
    found = {r["grasp"]: r for r in sim.results()}
    none = {"successes": 0, "trials": 0, "failures": {}}  # a grasp without a configuration
    return [
        {"grasp": int(i), **{k: found.get(int(i), none)[k] for k in ("successes", "trials", "failures")}}
        for i, _, _ in grasps
    ]


def rehearse_dexgraspbench(
    hand, gp, grasps, *, mass_kg: float = 0.1, squeeze_m: float | None = None, workers: int | None = None
) -> list[dict]:
    """DexGraspBench's judge (``TrialSettings.dexgraspbench``) once per grasp on the believed
    object: :func:`rehearse`'s outcomes. What that judge's object is, the robot is told by the
    benchmark (its mass ``mass_kg``, friction 0.6, no table, placed exactly at the nominal pose);
    only its shape is the GP's. Their judge is deterministic, so one trial a grasp says all a
    rehearsal can."""
    from ..formats.dexgraspbench import DGB_FRICTION
    from .settings import TrialSettings

    extra = {} if squeeze_m is None else {"dgb_squeeze_m": check_positive("squeeze_m", squeeze_m)}
    settings = TrialSettings.dexgraspbench(**extra).knowing(mass_kg=mass_kg)
    return rehearse(
        hand, gp, grasps, table_z_obj=None, trials=1, settings=settings, mu=DGB_FRICTION, workers=workers
    )


def rehearsal_order(outcomes) -> list[int]:
    """Positions into ``outcomes`` (:func:`rehearse`'s) by rehearsal success rate, highest
    first; equal rates keep the given order."""
    rates = [o["successes"] / o["trials"] if o["trials"] else -1.0 for o in outcomes]
    return sorted(range(len(rates)), key=lambda i: -rates[i])
