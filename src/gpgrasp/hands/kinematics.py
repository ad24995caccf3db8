"""Batched kinematics of a hand in its palm frame: the tree evaluator and the hand's facade on it.

:class:`KinematicTree` is the vectorized forward kinematics of a MuJoCo kinematic tree, for
batches of joint vectors; :class:`PalmKinematics` puts a hand's spec on it (the linear map from
actuated to all joints, the fingertips and pad normals, which joints move which finger), and is
what :meth:`gpgrasp.hands.Hand.fk`, :meth:`~gpgrasp.hands.Hand.jacobian` and
:meth:`~gpgrasp.hands.Hand.body_frames` call once they have checked their input. The
one-configuration-at-a-time kinematics of the optimizers is :mod:`gpgrasp.hands.mj_kinematics`.

The tree is read from a compiled ``mujoco.MjModel`` (body offsets, joint axes and anchors,
reference positions), so any hand works, and the result equals MuJoCo's ``mj_kinematics``: a body
frame is its parent's frame times the body's fixed offset, then each of its joints in order, a
hinge turning the body by ``qpos - qpos0`` about its axis through its anchor and a slide moving
it by ``qpos - qpos0`` along its axis (``tests/hands/test_kinematics.py`` checks this against
MuJoCo on random poses).

Frames are expressed in the palm frame (see :class:`gpgrasp.hands.Hand`). Batches run in
chunks through preallocated "structure of arrays" buffers (``R[i, k]`` is a length-``n`` vector),
so that a million configurations cost about a second of NumPy, not a Python loop. The buffers
make a tree (and so a :class:`~gpgrasp.hands.Hand`) unsafe to share between threads.

``q_full`` below is the vector of every hand joint (actuated and coupled) in the tree's column
order; :class:`~gpgrasp.hands.Hand` maps actuated joint vectors onto it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from .._geometry import quat_to_mat, skew

__all__ = ["KinematicTree", "PalmKinematics"]

_CHUNK = 8192
_HINGE = int(mujoco.mjtJoint.mjJNT_HINGE)
_SLIDE = int(mujoco.mjtJoint.mjJNT_SLIDE)


@dataclass
class _Step:
    """One factor of a body's frame: ``T = T_parent . T_off . joint``, joint possibly absent.

    For a hinge of angle ``t``: ``R = R_parent @ (C0 + sin t C1 + cos t C2)`` and
    ``p = p_parent + R_parent @ (e0 + sin t e1 + cos t e2)``; for a slide of length ``t``:
    ``R = R_parent @ C0``, ``p = p_parent + R_parent @ (e0 + t e1)``; fixed: ``t`` absent.
    """

    parent: int  # index of the parent step, -1 for the palm-body root
    kind: str  # "hinge", "slide" or "fixed"
    col: int  # column of q_full (-1 when fixed)
    qpos0: float
    C0: np.ndarray
    C1: np.ndarray
    C2: np.ndarray
    e0: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    axis: np.ndarray  # joint axis in the frame after this step (= before: it is the turning axis)
    anchor: np.ndarray  # joint anchor in the frame after this step


class KinematicTree:
    """Forward kinematics of the subtree below ``root_body`` of ``model``, in the palm frame.

    Parameters
    ----------
    model : mujoco.MjModel
        Compiled model.
    root_body : int
        Body id of the hand's root (the palm's body, or the link the palm is fixed to); only its
        subtree is evaluated, and the root's own joints are left out.
    joint_ids : sequence of int
        Model joint ids giving the columns of ``q_full``. Every joint in the subtree must be
        among them (hinge or slide).
    palm_in_root : (pos (3,), R (3, 3)), optional
        The palm frame in the root body's frame; identity by default.
    """

    def __init__(self, model, root_body: int, joint_ids: Sequence[int], palm_in_root=None):
        self.joint_ids = tuple(int(j) for j in joint_ids)
        col_of = {j: c for c, j in enumerate(self.joint_ids)}
        if palm_in_root is None:
            pos_pb, R_pb = np.zeros(3), np.eye(3)
        else:
            pos_pb, R_pb = (np.asarray(a, dtype=np.float64) for a in palm_in_root)
        # frame of the root body in the palm frame: the inverse of palm_in_root
        self._R_root = R_pb.T.copy()
        self._p_root = -R_pb.T @ pos_pb

        parent = model.body_parentid
        in_tree = np.zeros(model.nbody, dtype=bool)
        in_tree[root_body] = True
        for b in range(root_body + 1, model.nbody):  # MuJoCo orders bodies parents first
            in_tree[b] = in_tree[parent[b]]
        self.body_ids = tuple(int(b) for b in np.flatnonzero(in_tree))

        self._steps: list[_Step] = []
        self._body_step = {root_body: -1}  # body id -> index of the step giving its frame
        self._joint_step: dict[int, int] = {}
        self._step_body: list[int] = []
        for b in self.body_ids[1:]:
            R_off = quat_to_mat(model.body_quat[b])
            p_off = model.body_pos[b].astype(np.float64)
            prev = self._body_step[int(parent[b])]
            jnts = range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b])
            if len(jnts) == 0:
                self._add(b, prev, "fixed", -1, 0.0, R_off, p_off, None, None)
            for k, j in enumerate(jnts):
                if j not in col_of:
                    raise ValueError(
                        f"joint {model.joint(j).name!r} of body {model.body(b).name!r} is "
                        "not among the hand's joints"
                    )
                jtype = int(model.jnt_type[j])
                if jtype not in (_HINGE, _SLIDE):
                    raise ValueError(
                        f"joint {model.joint(j).name!r} is neither hinge nor slide; gpgrasp "
                        "hands take only those below the palm"
                    )
                kind = "hinge" if jtype == _HINGE else "slide"
                if k > 0:  # further joints of the same body: no offset of their own
                    R_off, p_off = np.eye(3), np.zeros(3)
                qpos0 = float(model.qpos0[model.jnt_qposadr[j]])
                prev = self._add(
                    b,
                    prev,
                    kind,
                    col_of[j],
                    qpos0,
                    R_off,
                    p_off,
                    model.jnt_axis[j].astype(np.float64),
                    model.jnt_pos[j].astype(np.float64),
                )
                self._joint_step[int(j)] = prev
            self._body_step[b] = len(self._steps) - 1
        self._order_cache: dict[tuple[int, ...], list[int]] = {}
        self._buf_n = 0

    # -- construction ---------------------------------------------------------------------

    def _add(self, body, parent, kind, col, qpos0, R_off, p_off, axis, anchor) -> int:
        z3 = np.zeros((3, 3))
        if kind == "hinge":
            K = skew(axis)
            # R_off @ R_axis(t) with R_axis(t) = I + sin t K + (1 - cos t) K^2
            C0, C1, C2 = R_off @ (np.eye(3) + K @ K), R_off @ K, -(R_off @ K @ K)
            # p_off + R_off (a - R_axis(t) a): the body turns about the anchor a
            e0 = p_off + R_off @ anchor - C0 @ anchor
            e1, e2 = -(C1 @ anchor), -(C2 @ anchor)
        elif kind == "slide":
            C0, C1, C2 = R_off, z3, z3
            e0, e1, e2 = p_off.copy(), R_off @ axis, np.zeros(3)
            anchor = np.zeros(3) if anchor is None else anchor
        else:
            C0, C1, C2 = R_off, z3, z3
            e0, e1, e2 = p_off.copy(), np.zeros(3), np.zeros(3)
            axis, anchor = np.zeros(3), np.zeros(3)
        if parent == -1:  # fold the constant palm-body frame in
            C0, C1, C2 = (self._R_root @ C for C in (C0, C1, C2))
            e0 = self._p_root + self._R_root @ e0
            e1, e2 = self._R_root @ e1, self._R_root @ e2
        self._steps.append(_Step(parent, kind, col, qpos0, C0, C1, C2, e0, e1, e2, axis, anchor))
        self._step_body.append(body)
        return len(self._steps) - 1

    def _order(self, bodies: tuple[int, ...]) -> list[int]:
        """Steps needed for the frames of ``bodies``, parents first."""
        if bodies not in self._order_cache:
            need = set()
            for b in bodies:
                if b not in self._body_step:
                    raise ValueError(f"body {b} is not in the hand below the palm")
                s = self._body_step[b]
                while s != -1 and s not in need:
                    need.add(s)
                    s = self._steps[s].parent
            self._order_cache[bodies] = sorted(need)
        return self._order_cache[bodies]

    def _buffers(self, n: int):
        if n > self._buf_n:
            ns = len(self._steps)
            self._R = np.empty((ns, 3, 3, n))
            self._p = np.empty((ns, 3, n))
            self._M = np.empty((3, 3, n))
            self._v = np.empty((3, n))
            self._t = np.empty((3, n))
            self._buf_n = n

    # -- evaluation -----------------------------------------------------------------------

    def _evaluate(self, q_chunk: np.ndarray, order: list[int]) -> int:
        """Fill the step frames of ``order`` for the rows of ``q_chunk``; returns the row count."""
        n = q_chunk.shape[0]
        self._buffers(n)
        M, v, tmp = self._M[..., :n], self._v[:, :n], self._t[:, :n]
        for i in order:
            st = self._steps[i]
            R, p = self._R[i, ..., :n], self._p[i, :, :n]
            if st.kind == "fixed":
                self._compose(st, R, p, st.C0[..., None], st.e0[:, None], n)
                continue
            t = q_chunk[:, st.col] - st.qpos0
            if st.kind == "hinge":
                s, c = np.sin(t), np.cos(t)
                np.multiply(st.C1[..., None], s, out=M)
                M += st.C0[..., None]
                M += st.C2[..., None] * c
                np.multiply(st.e1[:, None], s, out=v)
                v += st.e0[:, None]
                np.multiply(st.e2[:, None], c, out=tmp)
                v += tmp
            else:
                M[...] = st.C0[..., None]
                np.multiply(st.e1[:, None], t, out=v)
                v += st.e0[:, None]
            self._compose(st, R, p, M, v, n)
        return n

    def _compose(self, st: _Step, R, p, M, v, n):
        if st.parent == -1:
            R[...] = M
            p[...] = v
        else:
            Rp, pp = self._R[st.parent, ..., :n], self._p[st.parent, :, :n]
            np.einsum("ijn,jkn->ikn", Rp, M, out=R)
            np.einsum("ijn,jn->in", Rp, v, out=p)
            p += pp

    def _chunks(self, q_full: np.ndarray):
        for start in range(0, q_full.shape[0], _CHUNK):
            yield start, q_full[start : start + _CHUNK]

    def body_frames(self, q_full: np.ndarray, bodies: Sequence[int]):
        """Frames of ``bodies`` in the palm frame: ``R`` (n, k, 3, 3) and ``p`` (n, k, 3)."""
        bodies = tuple(int(b) for b in bodies)
        order = self._order(bodies)
        n = q_full.shape[0]
        R_out = np.empty((n, len(bodies), 3, 3))
        p_out = np.empty((n, len(bodies), 3))
        for start, qc in self._chunks(q_full):
            m = self._evaluate(qc, order)
            for k, b in enumerate(bodies):
                s = self._body_step[b]
                if s == -1:
                    R_out[start : start + m, k] = self._R_root
                    p_out[start : start + m, k] = self._p_root
                else:
                    R_out[start : start + m, k] = np.moveaxis(self._R[s, ..., :m], -1, 0)
                    p_out[start : start + m, k] = self._p[s, :, :m].T
        return R_out, p_out

    def points(self, q_full: np.ndarray, bodies: Sequence[int], local_points, local_dirs):
        """Points and directions fixed in ``bodies`` (one each), in the palm frame.

        ``local_points`` and ``local_dirs`` are (k, 3) in the bodies' frames; returns
        positions (n, k, 3) and directions (n, k, 3).
        """
        bodies = tuple(int(b) for b in bodies)
        order = self._order(bodies)
        lp = np.asarray(local_points, dtype=np.float64)
        ld = np.asarray(local_dirs, dtype=np.float64)
        n = q_full.shape[0]
        pos = np.empty((n, len(bodies), 3))
        dirs = np.empty((n, len(bodies), 3))
        for start, qc in self._chunks(q_full):
            m = self._evaluate(qc, order)
            for k, b in enumerate(bodies):
                s = self._body_step[b]
                if s == -1:
                    R, p = self._R_root[..., None], self._p_root[:, None]
                else:
                    R, p = self._R[s, ..., :m], self._p[s, :, :m]
                pos[start : start + m, k] = (np.einsum("ijn,j->in", R, lp[k]) + p).T
                dirs[start : start + m, k] = np.einsum("ijn,j->in", R, ld[k]).T
        return pos, dirs

    def point_jacobian(self, q_full: np.ndarray, body: int, local_point, local_dir=None):
        """d(point)/d(q_full) (n, 3, nj) of a point fixed in ``body``; and of a direction if given.

        A hinge column is ``axis x (point - anchor)`` (``axis x dir`` for the direction), a slide
        column ``axis`` (zero for the direction); joints not above ``body`` give zero columns.
        """
        body = int(body)
        order = self._order((body,))
        chain = []
        s = self._body_step[body]
        while s != -1:
            if self._steps[s].kind != "fixed":
                chain.append(s)
            s = self._steps[s].parent
        lp = np.asarray(local_point, dtype=np.float64)
        n, nj = q_full.shape[0], len(self.joint_ids)
        J = np.zeros((n, 3, nj))
        Jd = None if local_dir is None else np.zeros((n, 3, nj))
        for start, qc in self._chunks(q_full):
            m = self._evaluate(qc, order)
            sb = self._body_step[body]
            if sb == -1:
                continue  # the palm does not move
            R, p = self._R[sb, ..., :m], self._p[sb, :, :m]
            x = np.einsum("ijn,j->in", R, lp) + p  # (3, m)
            d = None if local_dir is None else np.einsum("ijn,j->in", R, local_dir)
            for si in chain:
                st = self._steps[si]
                Rs, ps = self._R[si, ..., :m], self._p[si, :, :m]
                axis = np.einsum("ijn,j->in", Rs, st.axis)
                if st.kind == "hinge":
                    anchor = np.einsum("ijn,j->in", Rs, st.anchor) + ps
                    J[start : start + m, :, st.col] += np.cross(axis, x - anchor, axis=0).T
                    if d is not None:
                        Jd[start : start + m, :, st.col] += np.cross(axis, d, axis=0).T
                else:
                    J[start : start + m, :, st.col] += axis.T
        return J if Jd is None else (J, Jd)


class PalmKinematics:
    """A hand's kinematics in its palm frame, for checked actuated joint vectors ``qa`` (B, dof).

    Built from the compiled model and the spec. Attributes: ``joint_ids`` (the model joints of
    ``q_full``: actuated, then coupled in spec order), ``A`` and ``b`` (``q_full = qa @ A.T + b``:
    a coupled joint is ``qpos0_c + offset + ratio (q_a - qpos0_a)``), ``qpos_adr``, ``palm_body``
    (the hand's root link), ``palm_in_root`` (pos, R), ``tree`` (the :class:`KinematicTree`),
    and per finger ``finger_body``, ``finger_tip``, ``finger_normal`` (in the distal body's
    frame) and ``finger_joints`` (indices into ``qa`` of the joints that move its tip).
    """

    def __init__(self, m, spec, palm_body: int, palm_in_root):
        name2id = mujoco.mj_name2id
        dof = len(spec.joints)
        act = [name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in spec.joints]
        cpl = [name2id(m, mujoco.mjtObj.mjOBJ_JOINT, c.joint) for c in spec.couplings]
        self.joint_ids = np.array(act + cpl, dtype=int)  # columns of q_full
        nj = len(self.joint_ids)
        qpos0 = m.qpos0[m.jnt_qposadr[self.joint_ids]]
        A = np.zeros((nj, dof))
        b = np.zeros(nj)
        A[:dof] = np.eye(dof)
        for k, c in enumerate(spec.couplings):
            a = spec.joints.index(c.follows)
            A[dof + k, a] = c.ratio
            b[dof + k] = qpos0[dof + k] + c.offset - c.ratio * qpos0[a]
        self.A, self.b = A, b
        self.qpos_adr = m.jnt_qposadr[self.joint_ids]
        self.qpos0 = m.qpos0
        self.palm_body, self.palm_in_root = palm_body, palm_in_root
        self.tree = KinematicTree(m, palm_body, self.joint_ids, palm_in_root)
        self.finger_body = {f.name: name2id(m, mujoco.mjtObj.mjOBJ_BODY, f.body) for f in spec.fingers}
        self.finger_tip = {f.name: np.array(f.tip_m) for f in spec.fingers}
        self.finger_normal = {f.name: np.array(f.pad_normal) for f in spec.fingers}
        self.finger_joints = {f.name: self._moving(m, self.finger_body[f.name]) for f in spec.fingers}

    def _moving(self, m, body: int) -> np.ndarray:
        """Indices into the actuated vector of the joints that move ``body``."""
        moving = set()
        while body != self.palm_body:
            for j in range(m.body_jntadr[body], m.body_jntadr[body] + m.body_jntnum[body]):
                moving.add(int(np.flatnonzero(self.joint_ids == j)[0]))
            body = int(m.body_parentid[body])
        cols = sorted(moving)
        return np.flatnonzero(np.any(self.A[cols] != 0, axis=0)) if cols else np.zeros(0, int)

    def full(self, qa: np.ndarray) -> np.ndarray:
        """Every hand joint (n, nj) for actuated ``qa`` (n, dof)."""
        return qa @ self.A.T + self.b

    def qpos(self, qa: np.ndarray) -> np.ndarray:
        """MuJoCo ``qpos`` rows (n, nq); joints outside the hand at qpos0."""
        qf = self.full(qa)
        out = np.tile(self.qpos0, (qf.shape[0], 1))
        out[:, self.qpos_adr] = qf
        return out

    def fk(self, qa: np.ndarray, fingers) -> tuple[np.ndarray, np.ndarray]:
        """Fingertip points and unit pad normals (n, F, 3) of ``fingers`` (names, in order)."""
        return self.tree.points(
            self.full(qa),
            [self.finger_body[f] for f in fingers],
            [self.finger_tip[f] for f in fingers],
            [self.finger_normal[f] for f in fingers],
        )

    def jacobian(self, qa: np.ndarray, finger: str) -> np.ndarray:
        """d(tip)/d(qa) (n, 3, dof); 0 for joints of other fingers."""
        J = self.tree.point_jacobian(self.full(qa), self.finger_body[finger], self.finger_tip[finger])
        return J @ self.A

    def normal_jacobian(self, qa: np.ndarray, finger: str) -> np.ndarray:
        """d(pad normal)/d(qa) (n, 3, dof)."""
        _, Jn = self.tree.point_jacobian(
            self.full(qa), self.finger_body[finger], self.finger_tip[finger], self.finger_normal[finger]
        )
        return Jn @ self.A

    def body_frames(self, qa: np.ndarray, body_ids) -> tuple[np.ndarray, np.ndarray]:
        """``R`` (n, k, 3, 3) and ``p`` (n, k, 3) of the bodies ``body_ids`` (model ids)."""
        return self.tree.body_frames(self.full(qa), body_ids)
