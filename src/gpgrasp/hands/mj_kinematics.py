"""One configuration at a time, by MuJoCo's own ``mj_kinematics``: the optimizers' kinematics.

Fingertips, pad normals, hand surface points and their Jacobians with respect to the actuated
joints, in the palm frame, for one joint vector (the batched NumPy kinematics of
:class:`~gpgrasp.hands.Hand` cost about 0.1 ms for a batch of one; this a few microseconds).
One ``mj_kinematics`` on a private ``MjData`` gives every body frame and joint axis; the points
are then moved and differentiated with NumPy over all points at once. A hinge joint of axis
``a`` through anchor ``o`` moves a point ``x`` below it at ``a x (x - o)`` and a direction ``n``
at ``a x n``; a slide joint moves points at ``a`` and leaves directions; coupled joints enter
through the hand's linear coupling (``Hand.full_joints``). The results equal ``Hand.fk``,
``Hand.jacobian``, ``Hand.normal_jacobian`` and ``Hand.surface_points`` to rounding
(``tests/ik/test_kinematics.py``). :meth:`HandKinematics.tips` is the fingertips alone (the
paper's COBYLA refinement); :meth:`HandKinematics.state` everything the Levenberg-Marquardt
refinement needs; :meth:`HandKinematics.self_contacts` the hand's own near contacts.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from .._validation import check_positive

__all__ = ["HandKinematics", "KinematicState"]

_OBJ = mujoco.mjtObj


@dataclass(frozen=True, eq=False)
class KinematicState:
    """The hand at one joint vector, palm frame: ``tips`` / ``normals`` (k, 3) of the fingers,
    ``J_tips`` / ``J_normals`` (k, 3, dof), and the surface points ``points`` (P, 3)."""

    q: np.ndarray
    tips: np.ndarray
    normals: np.ndarray
    J_tips: np.ndarray
    J_normals: np.ndarray
    points: np.ndarray
    _kin: HandKinematics
    _pts_w: np.ndarray
    _axis_w: np.ndarray
    _anchor_w: np.ndarray

    def point_jacobian(self, which=None) -> np.ndarray:
        """d(points[which])/d(actuated q) (n, 3, dof); ``which`` indexes ``points`` (default all)."""
        if len(self._pts_w) == 0:
            raise ValueError("this state was computed without the surface points")
        sel = slice(None) if which is None else which
        kin = self._kin
        J = kin._move_points(self._pts_w[sel], kin._pt_moves[sel], self._axis_w, self._anchor_w)
        return np.einsum("ij,kjn->kin", kin._R_wp, J) @ kin._A


class HandKinematics:
    """Kinematics of ``hand`` for ``fingers`` and the surface points ``spacing_m`` apart.

    Attributes: ``fingers``, ``spacing_m``, ``point_finger`` (P,) index into ``hand.fingers``
    of the finger a surface point belongs to (-1 for the palm and shared links), ``point_on_pad``
    (P,) True on the pads (see ``Hand.surface_points``), ``point_body`` (P,) body names' index
    into ``body_names``.
    """

    def __init__(self, hand, fingers, spacing_m: float = 0.01):
        self.hand = hand
        self.fingers = tuple(fingers)
        self.spacing_m = check_positive("spacing_m", spacing_m)
        m = hand.model
        self.model = m
        self.data = mujoco.MjData(m)
        spec = {f.name: f for f in hand.spec.fingers}
        for f in self.fingers:
            if f not in spec:
                raise ValueError(f"{hand.name} has no finger {f!r}; its fingers are {list(hand.fingers)}")

        def body_id(name):
            return mujoco.mj_name2id(m, _OBJ.mjOBJ_BODY, name)

        self._tip_body = np.array([body_id(spec[f].body) for f in self.fingers], dtype=int)
        self._tip_local = np.array([spec[f].tip_m for f in self.fingers], dtype=np.float64)
        self._nrm_local = np.array([spec[f].pad_normal for f in self.fingers], dtype=np.float64)
        self._nrm_local /= np.linalg.norm(self._nrm_local, axis=1, keepdims=True)

        # palm frame in the world of the bare model (the root does not move with the hand's joints)
        mujoco.mj_kinematics(m, self.data)
        root = body_id(hand.root_body)
        root2world = np.eye(4)
        root2world[:3, :3] = self.data.xmat[root].reshape(3, 3)
        root2world[:3, 3] = self.data.xpos[root]
        palm2world = root2world @ hand.palm2root
        self._R_wp = palm2world[:3, :3].T.copy()  # world -> palm
        self._p_wp = -self._R_wp @ palm2world[:3, 3]

        # joints: every hand joint (actuated, then coupled), and the coupling full = A q + b
        names = hand.full_joint_names
        self._jid = np.array([mujoco.mj_name2id(m, _OBJ.mjOBJ_JOINT, j) for j in names], dtype=int)
        z = np.zeros(hand.dof)
        b = hand.full_joints(z)[0]
        self._A = np.column_stack([hand.full_joints(e)[0] - b for e in np.eye(hand.dof)])  # (nj, dof)
        self._hinge = m.jnt_type[self._jid] == int(mujoco.mjtJoint.mjJNT_HINGE)

        def below(body: int) -> np.ndarray:  # (nj,) the joints that move ``body``
            chain = set()
            while body > 0:
                chain.add(body)
                body = int(m.body_parentid[body])
            return np.array([int(m.jnt_bodyid[j]) in chain for j in self._jid])

        self._tip_moves = np.array([below(b) for b in self._tip_body])  # (k, nj)

        # surface points in their bodies' frames, from the hand at its zero pose
        q0 = hand.zero_pose
        surf = hand.surface_points(q0, self.spacing_m)
        bnames, R, p = hand.body_frames(q0, surf.body_names)
        self.body_names = bnames
        self._pt_body = np.array([body_id(n) for n in bnames], dtype=int)[surf.body]  # model body ids
        Rb, pb = R[0][surf.body], p[0][surf.body]
        self._pt_local = np.einsum("pji,pj->pi", Rb, surf.points[0] - pb)
        self.point_body = surf.body.copy()
        self.point_finger = surf.finger.copy()
        self.point_on_pad = surf.on_pad.copy()
        ub, inv = np.unique(self._pt_body, return_inverse=True)
        self._pt_moves = np.array([below(int(b)) for b in ub])[inv]  # (P, nj)
        self._col = None  # (margin, model copy, data, hand geoms) of the self-contact test
        self._moves_cache: dict[int, np.ndarray] = {}

    def self_contacts(self, q, margin_m: float) -> tuple[np.ndarray, np.ndarray]:
        """Pairs of the hand's links closer than ``margin_m`` at joints ``q`` (dof,):
        ``(dist (c,), d dist / d q (c, dof))``, MuJoCo's collision detection and filters (the
        pairs ``Hand.self_collision`` tests). ``dist`` < 0 is penetration. The derivative is
        that of the distance between the witness points along the contact normal; for pairs of
        boxes MuJoCo's distance is not always the Euclidean one, and it is then a linearization
        only (the refinement evaluates every step's cost exactly)."""
        import copy

        margin_m = float(margin_m)
        if self._col is None or self._col[0] != margin_m:
            cm = copy.copy(self.model)
            cm.geom_margin[:] = margin_m
            cm.geom_gap[:] = 0.0
            hand_geom = np.zeros(cm.ngeom, dtype=bool)
            hand_geom[self.hand.collision_geoms] = True
            self._col = (margin_m, cm, mujoco.MjData(cm), hand_geom)
        _, cm, cd, hand_geom = self._col
        cd.qpos[:] = self.hand.qpos(np.asarray(q, dtype=np.float64))[0]
        mujoco.mj_kinematics(cm, cd)
        mujoco.mj_collision(cm, cd)
        nc = cd.ncon
        if nc == 0:
            return np.zeros(0), np.zeros((0, self.hand.dof))
        con = cd.contact[:nc]
        g = np.asarray(con.geom[:nc], dtype=int)
        keep = hand_geom[g[:, 0]] & hand_geom[g[:, 1]] & (con.dist[:nc] < margin_m)
        if not keep.any():
            return np.zeros(0), np.zeros((0, self.hand.dof))
        dist = np.asarray(con.dist[:nc])[keep]
        normal = np.asarray(con.frame[:nc, :3])[keep]  # from geom 1 towards geom 2
        pos = np.asarray(con.pos[:nc])[keep]
        b1, b2 = cm.geom_bodyid[g[keep, 0]], cm.geom_bodyid[g[keep, 1]]
        axis_w, anchor_w = cd.xaxis[self._jid].copy(), cd.xanchor[self._jid].copy()
        m1 = np.array([self._moves(int(b)) for b in b1])
        m2 = np.array([self._moves(int(b)) for b in b2])
        # the witness points on each geom: MuJoCo's contact point is their midpoint
        J1 = self._move_points(pos - 0.5 * dist[:, None] * normal, m1, axis_w, anchor_w)
        J2 = self._move_points(pos + 0.5 * dist[:, None] * normal, m2, axis_w, anchor_w)
        J = np.einsum("ci,cin->cn", normal, J2 - J1) @ self._A
        return dist, J

    def _moves(self, body: int) -> np.ndarray:
        if body not in self._moves_cache:
            m, chain = self.model, set()
            b = body
            while b > 0:
                chain.add(b)
                b = int(m.body_parentid[b])
            self._moves_cache[body] = np.array([int(m.jnt_bodyid[j]) in chain for j in self._jid])
        return self._moves_cache[body]

    def tips(self, q) -> np.ndarray:
        """Fingertips (k, 3) in the palm frame for actuated joints ``q`` (dof,), not validated."""
        d = self.data
        d.qpos[:] = self.hand.qpos(q)[0]
        mujoco.mj_kinematics(self.model, d)
        R = d.xmat[self._tip_body].reshape(-1, 3, 3)
        x = d.xpos[self._tip_body] + np.einsum("kij,kj->ki", R, self._tip_local)
        return x @ self._R_wp.T + self._p_wp

    @property
    def n_points(self) -> int:
        return len(self._pt_local)

    def state(self, q, surface: bool = True) -> KinematicState:
        """Run the kinematics at actuated joints ``q`` (dof,) (not validated; limits not enforced)."""
        m, d = self.model, self.data
        q = np.asarray(q, dtype=np.float64)
        d.qpos[:] = self.hand.qpos(q)[0]
        mujoco.mj_kinematics(m, d)
        Rw, pw = self._R_wp, self._p_wp
        R = d.xmat[self._tip_body].reshape(-1, 3, 3)
        tips_w = d.xpos[self._tip_body] + np.einsum("kij,kj->ki", R, self._tip_local)
        nrm_w = np.einsum("kij,kj->ki", R, self._nrm_local)
        axis_w = d.xaxis[self._jid].copy()
        anchor_w = d.xanchor[self._jid].copy()
        J_t = self._move_points(tips_w, self._tip_moves, axis_w, anchor_w)
        J_n = np.where(
            (self._tip_moves & self._hinge)[:, None, :],
            np.cross(axis_w[None, :, :], nrm_w[:, None, :]).transpose(0, 2, 1),
            0.0,
        )
        tips = tips_w @ Rw.T + pw
        normals = nrm_w @ Rw.T
        J_tips = np.einsum("ij,kjn->kin", Rw, J_t) @ self._A
        J_normals = np.einsum("ij,kjn->kin", Rw, J_n) @ self._A
        if surface:
            Rp = d.xmat[self._pt_body].reshape(-1, 3, 3)
            pts_w = d.xpos[self._pt_body] + np.einsum("pij,pj->pi", Rp, self._pt_local)
            points = pts_w @ Rw.T + pw
        else:
            pts_w = points = np.zeros((0, 3))
        return KinematicState(
            q.copy(), tips, normals, J_tips, J_normals, points, self, pts_w, axis_w, anchor_w
        )

    def _move_points(self, x_w: np.ndarray, moves: np.ndarray, a: np.ndarray, o: np.ndarray) -> np.ndarray:
        """d x / d q_full (n, 3, nj), world frame, for points ``x_w`` (n, 3); joint axes ``a`` and
        anchors ``o`` (nj, 3)."""
        lever = np.cross(a[None, :, :], x_w[:, None, :] - o[None, :, :])  # (n, nj, 3)
        col = np.where(self._hinge[None, :, None], lever, a[None, :, :])
        col = np.where(moves[:, :, None], col, 0.0)
        return col.transpose(0, 2, 1)
