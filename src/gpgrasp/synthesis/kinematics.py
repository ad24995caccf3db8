"""The hand's forward kinematics as CasADi expressions, for exact derivatives in the synthesis NLP.

Built from the same data as :class:`gpgrasp.hands.kinematics.KinematicTree` (the compiled MuJoCo
model's body offsets, joint axes and anchors, read once there): each step of the tree is

    hinge:  R = R_parent (C0 + sin t C1 + cos t C2),   p = p_parent + R_parent (e0 + sin t e1 + cos t e2)
    slide:  R = R_parent C0,                           p = p_parent + R_parent (e0 + t e1)
    fixed:  R = R_parent C0,                           p = p_parent + R_parent e0

with ``t = q_full[col] - qpos0`` and ``q_full = A q + b`` (the hand's couplings, e.g. the Barrett's
distal joints at a third of the proximal ones). Points are in the palm frame; :func:`palm_to_object`
maps them into the object frame by the palm pose ``hand2obj``, parameterized smoothly by a
translation and a rotation vector ``omega`` about a reference rotation ``R0``:
``R = R0 R_q(omega)``, ``R_q`` the rotation of the unit quaternion ``(1, omega / 2) / norm``.
``tests/synthesis/test_kinematics.py`` checks every point against :meth:`Hand.fk` and
:meth:`Hand.surface_points` to 1e-9.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

__all__ = ["HandExpressions", "palm_to_object", "rotation_from_omega", "surface_template"]


def surface_template(hand, spacing_m: float):
    """The hand's surface-point template (:class:`gpgrasp.hands.surface.SurfaceTemplate`) at
    ``spacing_m``, shared with ``Hand.surface_points``: ``(bodies, points, normals, geom, body,
    finger, on_pad, on_face)``."""
    from ..hands.surface import SurfaceTemplate

    spacing_m = float(spacing_m)
    cache = hand._surface_cache
    if spacing_m not in cache:
        cache[spacing_m] = SurfaceTemplate(hand, hand._kin, spacing_m)
    t = cache[spacing_m]
    return t.bodies, t.points, t.normals, t.geom, t.body, t.finger, t.on_pad, t.on_face


def rotation_from_omega(omega, R0=None):
    """``R0 @ R_q(omega)`` as a CasADi (or NumPy) 3x3: a smooth rotation, identity times ``R0`` at 0."""
    lib = ca if isinstance(omega, ca.SX | ca.MX | ca.DM) else np
    w, x, y, z = 1.0, 0.5 * omega[0], 0.5 * omega[1], 0.5 * omega[2]
    s = 1.0 / (w * w + x * x + y * y + z * z)
    rows = [
        [1 - 2 * s * (y * y + z * z), 2 * s * (x * y - z * w), 2 * s * (x * z + y * w)],
        [2 * s * (x * y + z * w), 1 - 2 * s * (x * x + z * z), 2 * s * (y * z - x * w)],
        [2 * s * (x * z - y * w), 2 * s * (y * z + x * w), 1 - 2 * s * (x * x + y * y)],
    ]
    if lib is np:
        R = np.array(rows, dtype=np.float64)
    else:
        R = ca.vertcat(*[ca.horzcat(*r) for r in rows])
    return R if R0 is None else (np.asarray(R0) @ R if lib is np else ca.DM(R0) @ R)


def palm_to_object(points_palm, t, omega, R0):
    """Rows of ``points_palm`` (n, 3 CasADi) moved into the object frame by ``(t, R0 R_q(omega))``."""
    R = rotation_from_omega(omega, R0)
    return points_palm @ R.T + ca.repmat(ca.reshape(t, 1, 3), points_palm.shape[0], 1)


class HandExpressions:
    """Symbolic (``casadi.SX``) forward kinematics of a :class:`~gpgrasp.hands.Hand`.

    ``q`` is the actuated joint vector (``hand.dof``). :meth:`pads` gives the contact points and
    pad normals of ``fingers``; :meth:`link_points` the points of the hand's collision surface
    (``hand.surface_points`` at ``spacing_m``, the same template); :meth:`support_points` its
    geoms' support points (the lowest point above a table), all in the palm frame.
    """

    def __init__(self, hand):
        self.hand = hand
        self._tree = hand._tree
        self._kin = hand._kin
        # the couplings, q_full = A q + b, read off the hand's own map (it is affine)
        self._b = hand.full_joints(np.zeros(hand.dof))[0]
        self._A = np.column_stack([hand.full_joints(e)[0] - self._b for e in np.eye(hand.dof)])

    def frames(self, q):
        """Palm-frame ``(R, p)`` of every step of the tree for the symbolic ``q`` (dof,)."""
        tree = self._tree
        qf = ca.DM(self._A) @ q + ca.DM(self._b)
        Rs, ps = [], []
        for st in tree._steps:
            if st.kind == "hinge":
                t = qf[st.col] - st.qpos0
                s, c = ca.sin(t), ca.cos(t)
                M = ca.DM(st.C0) + s * ca.DM(st.C1) + c * ca.DM(st.C2)
                v = ca.DM(st.e0) + s * ca.DM(st.e1) + c * ca.DM(st.e2)
            elif st.kind == "slide":
                t = qf[st.col] - st.qpos0
                M, v = ca.DM(st.C0), ca.DM(st.e0) + t * ca.DM(st.e1)
            else:
                M, v = ca.DM(st.C0), ca.DM(st.e0)
            if st.parent == -1:
                Rs.append(M)
                ps.append(v)
            else:
                Rp, pp = Rs[st.parent], ps[st.parent]
                Rs.append(Rp @ M)
                ps.append(pp + Rp @ v)
        return Rs, ps

    def _body_frame(self, frames, body: int):
        Rs, ps = frames
        s = self._tree._body_step[int(body)]
        if s == -1:
            return ca.DM(self._tree._R_root), ca.DM(self._tree._p_root)
        return Rs[s], ps[s]

    def pads(self, q, fingers, frames=None):
        """Contact points (k, 3) and unit pad normals (k, 3) of ``fingers``, palm frame."""
        frames = frames or self.frames(q)
        pts, nrm = [], []
        for f in fingers:
            R, p = self._body_frame(frames, self._kin.finger_body[f])
            pts.append((R @ ca.DM(self._kin.finger_tip[f]) + p).T)
            nrm.append((R @ ca.DM(self._kin.finger_normal[f])).T)
        return ca.vertcat(*pts), ca.vertcat(*nrm)

    def rolling_pads(self, q, fingers, ab, frames=None):
        """Touching points (k, 3) and outward normals (k, 3) of ``fingers``' pads, palm frame, at
        the pad coordinates ``ab`` (2k,): ``[a_1, b_1, a_2, ...]``; at ``ab = 0`` :meth:`pads`.

        A ``"sphere"`` pad (``FingerSpec.pad_shape``) is the sphere of ``pad_radius_m`` about its
        centre ``tip - r u`` (``u`` the pad's nominal normal, as the execution's rolling contact,
        :meth:`Scene.finger_kinematics`): the point in the body direction
        ``d = (u + a t1 + b t2) / |.|`` is ``centre + r d``, with outward normal ``d`` (``t1``,
        ``t2`` fixed tangents of ``u``). A ``"flat"`` pad's point slides on its face,
        ``tip + a t1 + b t2`` with ``t1`` its ``pad_axis`` and ``t2 = u x t1``, its normal ``u``.
        """
        from ..planning.wrenches import reference_frame

        frames = frames or self.frames(q)
        pts, nrm = [], []
        for i, f in enumerate(fingers):
            R, p = self._body_frame(frames, self._kin.finger_body[f])
            spec = self.hand.spec.finger(f)
            u = np.asarray(spec.pad_normal, dtype=np.float64)
            u = u / np.linalg.norm(u)
            if spec.pad_shape == "flat":
                t1 = np.asarray(spec.pad_axis, dtype=np.float64)
                t2 = np.cross(u, t1)
                on_face = ca.DM(spec.tip_m) + ab[2 * i] * ca.DM(t1) + ab[2 * i + 1] * ca.DM(t2)
                pts.append((R @ on_face + p).T)
                nrm.append((R @ ca.DM(u)).T)
                continue
            t1, t2 = (v[0] for v in reference_frame(u[None]))
            v = ca.DM(u) + ab[2 * i] * ca.DM(t1) + ab[2 * i + 1] * ca.DM(t2)
            d = v / ca.sqrt(ca.dot(v, v))
            pts.append((R @ (ca.DM(spec.pad_centre_m) + float(spec.pad_radius_m) * d) + p).T)
            nrm.append((R @ d).T)
        return ca.vertcat(*pts), ca.vertcat(*nrm)

    def support_points(self, q, frames=None):
        """The support points (P, 3) of the hand's collision geoms, palm frame, and their radii
        (P,) (:class:`~gpgrasp.hands.surface.SupportTemplate`): ``min_i (u . p_i - r_i)`` is the
        geometry's extreme along ``u`` (its lowest point above a table)."""
        tmpl = self.hand.support_template
        pts, order = self._on_bodies(q, tmpl.bodies, tmpl.points, tmpl.body, None, frames)
        return pts, tmpl.radii[order]

    def link_points(self, q, spacing_m: float, keep=None, frames=None):
        """Points (P, 3) of the hand's collision surface (``keep``: a boolean mask of them)."""
        bodies, lp, _, _, bidx, _, _, _ = surface_template(self.hand, spacing_m)
        return self._on_bodies(q, bodies, lp, bidx, keep, frames)

    def _on_bodies(self, q, bodies, lp, bidx, keep, frames):
        """Points ``lp`` (P, 3), each in the frame of ``bodies[bidx[i]]``, moved into the palm
        frame (those ``keep`` selects, all for None), grouped by body: ``(points, their rows)``."""
        frames = frames or self.frames(q)
        keep = np.ones(len(lp), dtype=bool) if keep is None else np.asarray(keep, dtype=bool)
        out = []
        for k, b in enumerate(bodies):
            sel = (bidx == k) & keep
            if not sel.any():
                continue
            R, p = self._body_frame(frames, b)
            out.append(ca.DM(lp[sel]) @ R.T + ca.repmat(p.T, int(sel.sum()), 1))
        order = np.concatenate([np.flatnonzero((bidx == k) & keep) for k in range(len(bodies))])
        return ca.vertcat(*out), order
