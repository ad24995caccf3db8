"""Touch observations (issue 14): what the fingers' pads feel, in the robot's object frame.

The paper's point cloud "could be collected online using vision or tactile exploration"; a
finger that meets the object early, late or not at all is where the shape model was wrong. During
the closing of a trial (:meth:`gpgrasp.execution.trial.Trial.close`) a :class:`TouchRecorder`
keeps, per contact finger,

* its first *touch*: the moment its filtered force reading reaches ``TrialSettings.contact_n``,
  MuJoCo's contact point and the object's outward normal there on the finger's distal link
  (:meth:`~gpgrasp.execution.scene.Scene.pad_contact`, the tactile pad's reading), with the
  pad's noise (:class:`TouchSensing`), the time and the force reading;
* for a finger that never touched (a guarded "finger missed", or unguarded "no contact"), its
  *free-space* path: the pad's touching point at every control step, all of it outside the object
  (the pad touched nothing), ``free_points`` of them evenly spaced along the path's last
  ``free_span_m`` (where the finger reached and searched past its planned contact: the part of
  the path that tells the model something; the way there from the pre-grasp lies outside the
  model as well).

Frames. A pad's reading is in the world through the arm's and hand's kinematics (what a robot
measures); the robot maps it into the object frame with the object's *nominal* pose, the one it
believes (:func:`to_object_frame`), never the true one: a pose error the robot does not know of
shows as a shape error, as it would on a robot. Only the physics touches the true object.

The observations feed :meth:`gpgrasp.shape.gpis.GPIS.update` (:func:`update_inputs`): contacts
as surface points with normals, free-space points as value observations f_d > 0.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .._validation import check_int, check_nonnegative

__all__ = [
    "TouchObservation",
    "TouchRecorder",
    "TouchSensing",
    "noisy_touch",
    "to_object_frame",
    "update_inputs",
]

TOUCH_STREAM = 14  # the touch noise's own random stream: the trial's other draws stay as they were


@dataclass(frozen=True)
class TouchSensing:
    """The touch sensors' errors and the free-space sampling (metres, degrees).

    ``noise_m``: standard deviation of a touch's position on each axis, 1 mm (a tactile array's
    localization at a few-millimetre taxel pitch, and the fingertip's calibration against the
    hand's kinematics); ``normal_noise_deg``: standard deviation of the normal's tilt, 5 degrees
    (a normal from a pad's pressure distribution is coarser than its centre); ``free_points``:
    free-space points kept along the last ``free_span_m`` (3 cm: the guarded search's 3 sigma,
    at least 1 cm, and a little of the way to the planned contact) of the path of a finger that
    touched nothing (5: about the GP's training-point spacing over 3 cm). The force readings keep
    the trial's own noise (``TrialSettings.sensor_noise_n``).
    """

    noise_m: float = 0.001
    normal_noise_deg: float = 5.0
    free_points: int = 5
    free_span_m: float = 0.03

    def __post_init__(self):
        check_nonnegative("TouchSensing.noise_m", self.noise_m)
        check_nonnegative("TouchSensing.normal_noise_deg", self.normal_noise_deg)
        check_int("TouchSensing.free_points", self.free_points, minimum=1)
        check_nonnegative("TouchSensing.free_span_m", self.free_span_m)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict | None) -> TouchSensing:
        try:
            return cls(**dict(d or {}))
        except TypeError as exc:
            raise ValueError(f"unknown touch sensing setting: {exc}") from None


@dataclass(frozen=True, eq=False)
class TouchObservation:
    """One finger's touch (``kind="contact"``: one point with its outward normal) or free-space
    path (``kind="free"``: points known to be outside, ``normals`` None), in the robot's object
    frame (the nominal pose; metres). ``t_s`` is the simulated time of the touch (of the path's
    end for a free path), ``force_n`` the force the finger read then (0 for a free path)."""

    finger: str
    kind: str
    points_m: np.ndarray
    normals: np.ndarray | None
    t_s: float
    force_n: float

    def to_dict(self) -> dict:
        return {
            "finger": self.finger,
            "kind": self.kind,
            "points_m": np.asarray(self.points_m).tolist(),
            "normals": None if self.normals is None else np.asarray(self.normals).tolist(),
            "t_s": float(self.t_s),
            "force_n": float(self.force_n),
        }

    @classmethod
    def from_dict(cls, d: dict) -> TouchObservation:
        normals = d.get("normals")
        return cls(
            finger=str(d["finger"]),
            kind=str(d["kind"]),
            points_m=np.asarray(d["points_m"], dtype=np.float64).reshape(-1, 3),
            normals=None if normals is None else np.asarray(normals, dtype=np.float64).reshape(-1, 3),
            t_s=float(d["t_s"]),
            force_n=float(d["force_n"]),
        )


def to_object_frame(points_world, obj2world, directions: bool = False) -> np.ndarray:
    """Points (or with ``directions`` unit vectors) (n, 3) from the world into the object frame
    whose pose is ``obj2world`` (the robot passes the nominal pose)."""
    P = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
    R, t = obj2world[:3, :3], obj2world[:3, 3]
    return P @ R if directions else (P - t) @ R


def noisy_touch(point, normal, rng: np.random.Generator, sensing: TouchSensing):
    """A pad's reading of a true contact ``point`` and outward unit ``normal`` (3,): the point
    with Gaussian noise of ``sensing.noise_m`` per axis, the normal tilted by a Gaussian angle of
    ``sensing.normal_noise_deg`` (the noise drawn from ``rng`` in that order)."""
    p = np.asarray(point, dtype=np.float64) + rng.normal(0.0, sensing.noise_m, 3)
    n = np.asarray(normal, dtype=np.float64)
    tilt = n + rng.normal(0.0, math.radians(sensing.normal_noise_deg), 3)
    tilt -= (tilt - n) @ n * n  # the tilt across the normal only (small angles)
    return p, tilt / np.linalg.norm(tilt)


def _even_along(path: np.ndarray, count: int, span_m: float) -> np.ndarray:
    """``count`` points of the polyline ``path`` (m, 3) evenly spaced by arc length over its last
    ``span_m`` (the whole path where it is shorter), its end kept; one point for a still path."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    if s[-1] <= 1e-6:
        return path[-1:].copy()
    at = np.linspace(max(0.0, s[-1] - span_m), s[-1], count)
    return np.stack([np.interp(at, s, path[:, j]) for j in range(3)], axis=1)


class TouchRecorder:
    """Collects a closing's touches (see the module); :meth:`observe` once per control step."""

    def __init__(self, fingers, sensing: TouchSensing, obj2world_nominal: np.ndarray, rng):
        self.fingers = tuple(fingers)
        self.sensing = sensing
        self.obj2world_nom = np.asarray(obj2world_nominal, dtype=np.float64)
        self.rng = rng
        self.touched: dict = {}
        self.paths: dict = {f: [] for f in self.fingers}
        self.t_end = 0.0

    def observe(self, scene, tips_palm: np.ndarray, f_filt: np.ndarray, contact_n: float) -> None:
        """One control step: ``tips_palm`` (k, 3) the pads' touching points in the palm frame (the
        controller's x_c), ``f_filt`` (k,) the filtered force readings."""
        t = float(scene.data.time)
        self.t_end = t
        palm = scene.palm_pose()  # the arm's kinematics
        for i, f in enumerate(self.fingers):
            if f in self.touched:
                continue
            if f_filt[i] >= contact_n:
                reading = scene.pad_contact(f)
                if reading is not None:
                    p, n = noisy_touch(reading[0], reading[1], self.rng, self.sensing)
                    self.touched[f] = TouchObservation(
                        finger=f,
                        kind="contact",
                        points_m=to_object_frame(p, self.obj2world_nom),
                        normals=to_object_frame(n, self.obj2world_nom, directions=True),
                        t_s=t,
                        force_n=float(f_filt[i]),
                    )
                    continue
            if scene.pad_contact(f) is None:  # the pad touches nothing: its point is in free space
                self.paths[f].append(palm[:3, :3] @ tips_palm[i] + palm[:3, 3])

    def observations(self, final_status) -> tuple:
        """The touches, then a free path for each finger whose final status is not "contact"
        and that never touched."""
        out = [self.touched[f] for f in self.fingers if f in self.touched]
        for f, st in zip(self.fingers, final_status, strict=True):
            if st == "contact" or f in self.touched or not self.paths[f]:
                continue
            pts = _even_along(np.asarray(self.paths[f]), self.sensing.free_points, self.sensing.free_span_m)
            out.append(
                TouchObservation(
                    finger=f,
                    kind="free",
                    points_m=to_object_frame(pts, self.obj2world_nom),
                    normals=None,
                    t_s=self.t_end,
                    force_n=0.0,
                )
            )
        return tuple(out)


def update_inputs(touches, gp=None) -> dict:
    """``GPIS.update``'s keyword arguments from ``touches`` (TouchObservations or their dicts):
    ``points`` and ``normals`` of the contacts, ``outside`` of the free paths; with ``gp``, the
    points outside its valid radius dropped (they cannot enter its kernel) and counted in
    ``"dropped"``. Empty arrays where a kind is missing."""
    obs = [t if isinstance(t, TouchObservation) else TouchObservation.from_dict(t) for t in touches]
    contacts = [t for t in obs if t.kind == "contact"]
    P = np.vstack([t.points_m for t in contacts]) if contacts else np.zeros((0, 3))
    N = np.vstack([t.normals for t in contacts]) if contacts else np.zeros((0, 3))
    free = [t.points_m for t in obs if t.kind == "free"]
    Po = np.vstack(free) if free else np.zeros((0, 3))
    dropped = 0
    if gp is not None:
        keep_p = np.linalg.norm(gp.to_normalized(P), axis=1) <= gp.valid_radius_n if len(P) else []
        keep_o = np.linalg.norm(gp.to_normalized(Po), axis=1) <= gp.valid_radius_n if len(Po) else []
        dropped = int(len(P) - np.sum(keep_p) + len(Po) - np.sum(keep_o))
        if len(P):
            P, N = P[keep_p], N[keep_p]
        if len(Po):
            Po = Po[keep_o]
    return {"points": P, "normals": N, "outside": Po, "dropped": dropped}
