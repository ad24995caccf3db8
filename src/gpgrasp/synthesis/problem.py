"""The hand-aware grasp NLP on the GP: palm pose and joints, the paper's contact constraints on the
hand's own pads (Sec. 3.2 carried from points to a hand), its derivatives exact through CasADi,
solved by :meth:`HandGraspNLP.solve` (projected Levenberg-Marquardt in the pose and joints, the
cone weights by variable projection, stopped at feasibility; with the limited-memory Hessian
IPOPT never converged on it, round 1).

Variables ``x = [t_n (3), omega (3), q (dof), phi (k m)]``: the palm's position in the GP's
normalized frame, its rotation ``R = R0 R_q(omega)`` about a per-seed reference ``R0``
(:func:`~gpgrasp.synthesis.kinematics.rotation_from_omega`), the hand's actuated joints (the
couplings, e.g. the Barrett's distal joints, are inside the kinematics) and the cone
coefficients. With ``p_i`` the contact point of pad i (normalized frame), ``u_i`` its outward
pad normal, ``n_i = f_w / |f_w|`` the GP's normal there (eq. 11):

    minimize    || (1/k) sum_i p_i ||^2                                eq. (14), squared
    subject to  f_d(p_i) = 0                                           eq. (10), on the pads
                f_cov(p_i) <= S_thresh                                 eq. (12)
                -u_i . n_i >= cos(max_pad_angle)                       pad against the surface
                sum_ij phi_ij [f_ij; p_i x f_ij] = 0, sum phi >= 1,
                phi_ij >= phi_min                                      eq. (13)
                ||p_i - p_j||^2 >= d_min^2                             distinct contacts
                softmin_b(sd(x_b)) >= clearance_m   for each link b    the hand outside the object
                softmin(sd(x_face)) >= face_clearance_m                a flat pad's face
                softmin(z(c) - r_c) >= table_z + table_margin_m        the hand above the table
                q_lo <= q <= q_hi                                      joint limits
                [normal_std(p_i)^2 <= cap^2                            the normal's uncertainty]
                [dist(links a, b) >= self_margin                       the hand's own links]

With ``options.rolling_pads`` two more variables per pad, ``ab`` after ``q``, move the contact
over the pad (:meth:`~gpgrasp.synthesis.kinematics.HandExpressions.rolling_pads`): on a rounded
pad ``p_i`` is its sphere's point of outward normal ``u_i(ab)`` and ``|ab_i|^2 <=
tan^2(max_pad_angle)`` bounds the tilt of the pad's nominal normal; on a flat pad ``p_i`` slides
over the face's usable extent (the variables' bounds) at the face's normal. Either way the
alignment row asks ``u_i`` to face the surface within :data:`ROLLING_TANGENCY_DEG`: the pad is
tangent to the surface at its contact, neither its sphere nor its face's rim inside.

``f_ij = -n_i + mu (cos theta_j t1_i + sin theta_j t2_i)`` with the tangents carried by the
smallest rotation from a per-seed reference ``a_i`` (as :mod:`gpgrasp.planning.nlp`). The
link clearance takes the points sampled on every collision geom of the hand
(``Hand.surface_points``), but the contact fingers' pads, into the GP's signed-distance grid
(:class:`~gpgrasp.ik.collision.SignedDistanceGrid`, the geometry stage 3 tests against); per link,
their soft minimum ``-log(sum exp(-beta sd)) / beta`` is never above the true minimum, so the
bound holds for every point. The soft minimum of the heights of the geoms' support points
less their radii (``Hand.lowest_points``: a box's corners, a capsule's axis ends) keeps the hand
above the table the same way, exact where sampled points would miss a tilted box's edge.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..planning.nlp import NORMAL_EPS
from ..planning.problem import IPOPT_DEFAULTS
from ..planning.wrenches import reference_frame
from .gp_terms import clearance_terms, normal_uncertainty_terms, pad_terms
from .kinematics import HandExpressions, rotation_from_omega, surface_template

__all__ = ["IPOPT_SYNTHESIS", "OMEGA_BOUND", "ROLLING_TANGENCY_DEG", "HandGraspNLP"]

#: IPOPT options for the NLP through the planner's driver (not the default solve); tolerances in
#: the GP's normalized units (object radius 1).
IPOPT_SYNTHESIS = {**IPOPT_DEFAULTS, "max_iter": 150}

REACH_ALIGN_WEIGHT = 1.0  # reaching phase: a pad 0.1 of cos beyond the cone costs as f_d of 0.1
WRENCH_TOL = 1e-2  # eq. (13)'s balance counts as met within this (the closure LP judges the result)
QUALITY_WEIGHT = 0.05  # the quality phase: the pads' centroid (normalized) against the violations
ROLLING_TANGENCY_DEG = 2.0  # rolling pads: the touching point's normal within this of the surface's
OMEGA_BOUND = 3.0  # |omega| per axis: rotations up to about 2 atan(1.5 sqrt 3) = 137 deg from R0


def _rotate_min(a, n, v):
    """``v`` turned by the smallest rotation taking unit ``a`` to unit ``n`` (CasADi, 3-vectors)."""
    u = ca.cross(a, n)
    c = ca.dot(a, n)
    uv = ca.cross(u, v)
    return v + uv + ca.cross(u, uv) / (1.0 + c)


class _Buffered:
    """A CasADi function evaluated into preallocated NumPy arrays (``Function.buffer``, no copies).

    Inputs are copied into fixed arrays; each output is a vector of its nonzeros, with
    :meth:`dense` and :meth:`sparse` views built on the fixed pattern.
    """

    def __init__(self, fn: ca.Function):
        self.fn = fn
        self._buf, self._eval = fn.buffer()
        self.args = [np.zeros(fn.sparsity_in(i).nnz()) for i in range(fn.n_in())]
        self.res = [np.zeros(fn.sparsity_out(i).nnz()) for i in range(fn.n_out())]
        for i, a in enumerate(self.args):
            self._buf.set_arg(i, memoryview(a))
        for i, r in enumerate(self.res):
            self._buf.set_res(i, memoryview(r))
        self._pattern = []
        for i in range(fn.n_out()):
            sp = fn.sparsity_out(i)
            rows, cols = (np.asarray(v, dtype=np.int64) for v in sp.get_triplet())
            self._pattern.append((sp.size1(), sp.size2(), rows, cols))

    def __call__(self, *inputs):
        for a, v in zip(self.args, inputs, strict=True):
            a[:] = np.asarray(v, dtype=np.float64).ravel(order="F")
        self._eval()
        return self.res

    def dense(self, i: int) -> np.ndarray:
        n1, n2, rows, cols = self._pattern[i]
        out = np.zeros((n1, n2))
        out[rows, cols] = self.res[i]
        return out

    def sparse(self, i: int):
        from scipy.sparse import csr_matrix

        n1, n2, rows, cols = self._pattern[i]
        return csr_matrix((self.res[i].copy(), (rows, cols)), shape=(n1, n2))


class HandGraspNLP:
    """The NLP of the module for one GP, hand, contact fingers and settings, evaluated in NumPy.

    It has the interface of :class:`~gpgrasp.planning.nlp.GraspNLP` (``nx``, ``npar``, ``ng``,
    bounds, :meth:`evaluate` with the exact Jacobian), so the planner's IPOPT driver
    (:class:`~gpgrasp.planning.problem.IpoptSolver`, one CasADi callback node) solves it. The
    Jacobian chains CasADi's exact Jacobians of the kinematics (SX functions) with the GP's
    blocks (:mod:`~gpgrasp.synthesis.gp_terms`).

    Parameters
    ----------
    gp : GPIS
    hand : Hand
    fingers : tuple of str
        The fingers whose pads are the contacts.
    options : SynthesisOptions
    table_z_obj : float or None
        The table's height in the object frame.
    """

    def __init__(
        self, gp, hand, fingers, options, table_z_obj=None, reach: bool = False, closure: bool = True
    ):
        self.reach, self.closure = bool(reach), bool(closure)
        self.gp, self.hand, self.fingers, self.opt = gp, hand, tuple(fingers), options
        self.k = k = len(self.fingers)
        self.m = m = int(options.cone_edges)
        self.dof = hand.dof
        self.nphi = k * m if self.closure else 0
        self.rolling = bool(options.rolling_pads)
        self.nab = 2 * k if self.rolling else 0  # the pads' rolling coordinates
        self.nm = 6 + self.dof + self.nab  # the variables of the Levenberg-Marquardt steps
        self.nx = self.nm + self.nphi
        self.npar = 9 + 9 * k
        self.phi_min = 0.1 / (k * m) if options.phi_min is None else float(options.phi_min)
        if self.phi_min * k * m >= 1.0:
            raise ValueError(f"phi_min must be below 1/(k m) = {1 / (k * m):.4g}, got {options.phi_min}")
        self.center, self.scale = np.asarray(gp.center_, dtype=np.float64), float(gp.scale_)
        self.table_z_obj = None if table_z_obj is None else float(table_z_obj)
        self.normal_hook = options.max_normal_std_deg is not None
        xs = ca.SX.sym("x", self.nx)
        y1, body_of, pad_body_idx = self._build_kinematics(xs)
        self._build_constraints(xs, y1, body_of, pad_body_idx)
        self._set_bounds()
        self._self_kin = None
        if options.self_margin_m is not None:
            from ..hands.mj_kinematics import HandKinematics

            self._self_kin = HandKinematics(hand, self.fingers, options.link_spacing_m)
        self.evaluations = 0

    def _build_kinematics(self, xs):
        """Stage 1 (SX): pads, pad normals, link points (normalized) and heights (metres) of x."""
        hand, options, k, d = self.hand, self.opt, self.k, self.dof
        c, s = self.center, self.scale
        hx = HandExpressions(hand)
        R0 = ca.SX.sym("R0", 9)
        t_n, om, q = xs[0:3], xs[3:6], xs[6 : 6 + d]
        R = ca.reshape(R0, 3, 3).T @ rotation_from_omega(om)  # R0 row-major
        frames = hx.frames(q)
        if self.rolling:
            pads_h, nrm_h = hx.rolling_pads(q, self.fingers, xs[6 + d : self.nm], frames)
        else:
            pads_h, nrm_h = hx.pads(q, self.fingers, frames)
        # link points: coarse on every link, fine (the stage-3 test's spacing) on the contact
        # fingers' pad links, where a tilted pad's rim meets the surface first; the pads left out,
        # the rest of a flat pad's face apart (its rows' link index -1 - b, for its own bound)
        cidx = [hand.fingers.index(f) for f in self.fingers]
        pad_bodies = {hand._kin.finger_body[f] for f in self.fingers}
        parts, body_parts = [], []
        for spacing, fine in ((options.link_spacing_m, False), (options.pad_link_spacing_m, True)):
            bodies, _, _, _, bidx, fidx, on_pad, on_face = surface_template(hand, spacing)
            on_pad_body = np.isin(np.asarray(bodies)[bidx], list(pad_bodies))
            contact = np.isin(fidx, cidx)
            keep = ~((on_pad | on_face) & contact) & (on_pad_body if fine else ~on_pad_body)
            pts, order = hx.link_points(q, spacing, keep=keep, frames=frames)
            parts.append(pts)
            body_parts.append(bidx[order])
            if fine and (on_face & contact).any():
                pts, order = hx.link_points(q, spacing, keep=on_face & contact, frames=frames)
                parts.append(pts)
                body_parts.append(-1 - bidx[order])
        links_h = ca.vertcat(*parts)
        body_of = np.concatenate(body_parts)
        self.bodies = np.unique(body_of)
        self.n_links = int(links_h.shape[0])
        # the table: the geoms' support points less their radii (exact for boxes and capsules,
        # where the 15 mm link points let a tilted palm's edge 7 mm lower than they are)
        all_h, radii = hx.support_points(q, frames)

        def to_n(P):
            return (P @ R.T) / s + ca.repmat(t_n.T, P.shape[0], 1)

        pads_n = ca.reshape(to_n(pads_h).T, -1, 1)  # (3k,) point-major
        nrm_o = ca.reshape((nrm_h @ R.T).T, -1, 1)
        links_n = ca.reshape(to_n(links_h).T, -1, 1)
        z_m = c[2] + s * to_n(all_h)[:, 2] - ca.DM(radii)
        y1 = ca.vertcat(pads_n, nrm_o, links_n, z_m)
        self._n1 = [3 * k, 3 * k, 3 * self.n_links, int(all_h.shape[0])]
        self._off = np.cumsum([0, *self._n1])
        self._stage1 = _Buffered(ca.Function("synthesis_fk", [xs, R0], [y1, ca.jacobian(y1, xs)]))
        pad_body_idx = {i for i, b in enumerate(bodies) if b in pad_bodies}
        return y1, body_of, pad_body_idx

    def _contact_terms(self, xs, par, P_n, U, pvm):
        """The wrench sums of eq. (13) and the pads' alignments ``-u_i . n_i`` (SX)."""
        k, m = self.k, self.m
        theta = 2.0 * np.pi * np.arange(m) / m
        cos_t, sin_t = ca.DM(np.cos(theta)), ca.DM(np.sin(theta))
        mu = self.opt.solve_mu
        phi = ca.reshape(xs[self.nm :], m, k).T if self.closure else None
        F_tot, tau_tot, align = ca.SX.zeros(3, 1), ca.SX.zeros(3, 1), []
        for i in range(k):
            wi = pvm[i, 1:4].T
            n = wi / ca.sqrt(ca.dot(wi, wi) + NORMAL_EPS**2)  # eq. (11)
            align.append(-ca.dot(U[i, :].T, n))
            if not self.closure:
                continue
            a = par[9 + 3 * i : 12 + 3 * i]
            e1 = par[9 + 3 * k + 3 * i : 12 + 3 * k + 3 * i]
            e2 = par[9 + 6 * k + 3 * i : 12 + 6 * k + 3 * i]
            t1, t2 = _rotate_min(a, n, e1), _rotate_min(a, n, e2)
            ph = phi[i, :]
            Fi = -ca.sum2(ph) * n + mu * (ca.mtimes(ph, cos_t) * t1 + ca.mtimes(ph, sin_t) * t2)
            F_tot += Fi
            tau_tot += ca.cross(P_n[i, :].T, Fi)
        return ca.vertcat(F_tot, tau_tot), ca.vertcat(*align)

    def _build_constraints(self, xs, y1, body_of, pad_body_idx):
        """Stage 2 (SX): objective and constraints from x, the kinematics and the GP's values."""
        options, k, d, s = self.opt, self.k, self.dof, self.scale
        par = ca.SX.sym("par", self.npar)
        y = ca.SX.sym("y", int(y1.shape[0]))
        pv = ca.SX.sym("pv", 5 * k)  # [f_d, f_w, f_cov] per pad
        sdl = ca.SX.sym("sdl", self.n_links)  # f_d at the link points
        nu = ca.SX.sym("nu", k)  # the normal's angular variance (the cap)
        off = self._off
        P_n = ca.reshape(y[off[0] : off[1]], 3, k).T
        U = ca.reshape(y[off[1] : off[2]], 3, k).T
        zs = y[off[3] : off[4]]
        pvm = ca.reshape(pv, 5, k).T
        wrench, align = self._contact_terms(xs, par, P_n, U, pvm)
        g, lbg, ubg = [], [], []

        def add(expr, lo, hi):
            g.append(expr)
            lbg.extend([lo] * int(expr.numel()))
            ubg.extend([hi] * int(expr.numel()))

        cos_max = float(np.cos(np.radians(options.pad_angle_deg)))
        if self.rolling:  # the touching point's normal against the surface's, the tilt on the pad
            cos_max = float(np.cos(np.radians(ROLLING_TANGENCY_DEG)))
            ab = ca.reshape(xs[6 + d : self.nm], 2, k).T
            tilt_max2 = float(np.tan(np.radians(options.pad_angle_deg))) ** 2
            spheres = [
                i for i, f in enumerate(self.fingers) if self.hand.spec.finger(f).pad_shape == "sphere"
            ]
        if not self.reach:
            add(pvm[:, 0], 0.0, 0.0)  # eq. (10) at the pads
            add(pvm[:, 4], -np.inf, float(options.s_thresh))  # eq. (12)
            add(align, cos_max, np.inf)
            if self.rolling and spheres:  # a flat pad's normal is its own: no tilt
                add(ca.sum2(ab[spheres, :] * ab[spheres, :]), -np.inf, tilt_max2)
            if self.closure:
                self._wrench_rows = np.arange(len(lbg), len(lbg) + 6)
                add(wrench, 0.0, 0.0)  # eq. (13)
                # eq. (13) is homogeneous in phi: sum phi >= 1 (not = 1) keeps the weights away
                # from 0 without an equality that the bounds' projection keeps breaking
                self._sum_row = len(lbg)
                add(ca.sum1(xs[self.nm :]), 1.0, np.inf)
        dmin2 = (float(options.d_min_m) / s) ** 2
        for i in range(k):
            for j in range(i + 1, k):
                dij = P_n[i, :] - P_n[j, :]
                add(ca.dot(dij, dij), dmin2, np.inf)
        # the hand outside the object: per link, the soft minimum of f_d at its points (metres)
        beta = 1.0 / float(options.softmin_m)
        sdm = s * sdl
        metric0 = len(lbg)
        for b in self.bodies:
            rows = np.flatnonzero(body_of == b).tolist()
            if b < 0:  # the rest of a flat pad's face: as deep as the pad's point may lie
                bp = 1.0 / float(options.pad_softmin_m)
                add(-ca.logsumexp(-bp * sdm[rows]) / bp, float(options.face_clearance_m), np.inf)
            elif int(b) in pad_body_idx:  # a pad's own link: its rim may come as close as the test allows
                bp = 1.0 / float(options.pad_softmin_m)
                add(-ca.logsumexp(-bp * sdm[rows]) / bp, float(options.pad_link_clearance_m), np.inf)
            else:
                add(-ca.logsumexp(-beta * sdm[rows]) / beta, float(options.clearance_m), np.inf)
        if self.table_z_obj is not None:
            add(-ca.logsumexp(-beta * zs) / beta, self.table_z_obj + float(options.table_margin_m), np.inf)
        self._metric_rows = np.arange(metric0, len(lbg))
        if self.normal_hook:  # the normal's angular variance (rad^2) under the cap squared
            add(nu, -np.inf, float(np.radians(options.max_normal_std_deg)) ** 2)
        centre = ca.sum1(P_n).T / k
        f = ca.dot(centre, centre)  # eq. (14), squared
        if self.reach:  # the reaching phase: pads onto the surface, facing it
            f = (
                ca.sumsqr(pvm[:, 0])
                + REACH_ALIGN_WEIGHT * ca.sumsqr(ca.fmin(align - cos_max, 0.0))
                + 1e-3 * f
            )
        out = ca.vertcat(f, *g)
        ins = [xs, par, y, pv, sdl, nu]
        self._stage2 = _Buffered(
            ca.Function("synthesis_g", ins, [out] + [ca.jacobian(out, v) for v in (xs, y, pv, sdl, nu)])
        )
        self.ng = int(out.shape[0]) - 1
        self.lbg, self.ubg = np.array(lbg), np.array(ubg)
        self.eq = self.lbg == self.ubg

    def _set_bounds(self):
        """Variable bounds and the residuals' row scale (metric rows into normalized units)."""
        k, m = self.k, self.m
        lo, hi = self.q_lo, self.q_hi = self.joint_bounds()
        b = float(self.opt.pose_bound_n)
        ob = OMEGA_BOUND * np.ones(3)
        tb_lo, tb_hi = self._pad_bounds()
        phi_lo, phi_hi = (1.0 / (k * m), 1.0 / (k * m)) if self.reach else (self.phi_min, 1.0)
        self.lbx = np.concatenate([-b * np.ones(3), -ob, lo, tb_lo, phi_lo * np.ones(self.nphi)])
        self.ubx = np.concatenate([b * np.ones(3), ob, hi, tb_hi, phi_hi * np.ones(self.nphi)])
        scale = np.ones(self.ng)
        scale[self._metric_rows] = 1.0 / self.scale
        self._row_scale = scale

    def joint_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The joints' bounds in the solve: the hand's limits, those of the joints the
        execution closes each contact finger with (its exclusive joints,
        :func:`~gpgrasp.ik.approach.exclusive_joints`; not the Barrett's spread) narrowed by
        ``options.joint_margin_rad`` on either side (to the range's middle where it is narrower
        than twice that): a finger planned on a limit cannot move its tip along the directions
        that joint gave, and the closing stalls there."""
        lo = self.hand.joint_limits[:, 0].copy()
        hi = self.hand.joint_limits[:, 1].copy()
        margin = float(self.opt.joint_margin_rad)
        if margin > 0:
            from ..ik.approach import exclusive_joints

            cols = np.concatenate(exclusive_joints(self.hand, self.fingers)).astype(int)
            mid = 0.5 * (lo[cols] + hi[cols])
            lo[cols] = np.minimum(lo[cols] + margin, mid)
            hi[cols] = np.maximum(hi[cols] - margin, mid)
        return lo, hi

    def _pad_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of the pad coordinates (``rolling_pads``): a sphere's tilt within
        ``tan(max_pad_angle)`` per axis, a flat pad's point on its usable face (metres)."""
        if not self.rolling:
            return np.zeros(0), np.zeros(0)
        t = float(np.tan(np.radians(self.opt.pad_angle_deg)))
        lo, hi = [], []
        for f in self.fingers:
            spec = self.hand.spec.finger(f)
            if spec.pad_shape == "flat":
                e = spec.pad_extent_m
                lo += [e[0], e[2]]
                hi += [e[1], e[3]]
            else:
                lo += [-t, -t]
                hi += [t, t]
        return np.array(lo), np.array(hi)

    # ------------------------------------------------------------------ evaluation
    def evaluate(self, X: np.ndarray, PAR: np.ndarray, jac: bool = True):
        """``out = [f, g]`` (B, 1 + ng) and its Jacobian (B, 1 + ng, nx) at the rows of ``X``."""
        X, PAR = np.atleast_2d(X), np.atleast_2d(PAR)
        outs, jacs = [], []
        for x, par in zip(X, PAR, strict=True):
            o, J = self._evaluate_one(x, par, jac)
            outs.append(o)
            jacs.append(J)
        return np.stack(outs), (np.stack(jacs) if jac else None)

    def kinematics(self, x: np.ndarray, par: np.ndarray):
        """Pads (k, 3, normalized), pad normals (k, 3, object frame), link points (P, 3,
        normalized) and the heights less radii (metres) of the geoms' support points, at ``x``."""
        y = self._stage1(x, par[:9])[0].copy()
        off = self._off
        return (
            y[off[0] : off[1]].reshape(-1, 3),
            y[off[1] : off[2]].reshape(-1, 3),
            y[off[2] : off[3]].reshape(-1, 3),
            y[off[3] : off[4]],
        )

    def _evaluate_one(self, x, par, jac):
        self.evaluations += 1
        k = self.k
        y = self._stage1(x, par[:9])[0].copy()
        off = self._off
        pads = y[off[0] : off[1]].reshape(k, 3)
        links = y[off[2] : off[3]].reshape(-1, 3)
        pv, Jpv = pad_terms(self.gp, pads)
        sd, gsd = clearance_terms(self.gp, links)
        nu, Jnu = np.zeros(k), np.zeros((k, 3))
        if self.normal_hook:
            nu, Jnu = normal_uncertainty_terms(self.gp, pads)
        st2 = self._stage2
        st2(x, par, y, pv.ravel(), sd, nu)
        out = st2.res[0].copy()
        if not jac:
            return out, None
        J1 = self._stage1.dense(1)  # (ny, nx)
        Jx, Jpv2, Jnu2 = st2.dense(1), st2.dense(3), st2.dense(5)
        Jy, Jsd2 = st2.sparse(2), st2.sparse(4)
        Jpads = J1[off[0] : off[1]].reshape(k, 3, -1)
        Jlinks = J1[off[2] : off[3]].reshape(-1, 3, self.nx)
        # chain rule through the GP's block-diagonal Jacobians
        dpv = np.einsum("poc,pcx->pox", Jpv, Jpads).reshape(5 * k, self.nx)
        dsd = np.einsum("pc,pcx->px", gsd, Jlinks)
        J = Jx + Jy @ J1 + Jpv2 @ dpv + Jsd2 @ dsd
        self._centroid = (pads.mean(axis=0), Jpads.mean(axis=0))  # eq. (14)'s centre, for the quality phase
        if self.normal_hook:
            J += Jnu2 @ np.einsum("pc,pcx->px", Jnu, Jpads)
        return out, J

    # ------------------------------------------------------------------ seeds and results
    def seed_vector(self, hand2obj: np.ndarray, joints: np.ndarray):
        """``(x0, par)`` for a seed pose (object frame, metres) and joints: omega = 0 at ``R0``."""
        T = np.asarray(hand2obj, dtype=np.float64)
        R0 = T[:3, :3]
        t_n = (T[:3, 3] - self.center) / self.scale
        q = np.clip(np.asarray(joints, dtype=np.float64).reshape(-1), self.q_lo, self.q_hi)
        phi = np.full(self.nphi, 1.0 / (self.k * self.m))
        x0 = np.concatenate([t_n, np.zeros(3), q, np.zeros(self.nab), phi])
        pads = self.kinematics(x0, np.r_[R0.ravel(), np.zeros(9 * self.k)])[0]
        w = self.gp.predict(pads, normalized=True, cov=False).w
        norm = np.linalg.norm(w, axis=1, keepdims=True)
        radial = pads / np.maximum(np.linalg.norm(pads, axis=1, keepdims=True), 1e-12)
        a = np.where(norm > 1e-6, w / np.maximum(norm, 1e-12), radial)
        e1, e2 = reference_frame(a)
        return x0, np.concatenate([R0.ravel(), a.ravel(), e1.ravel(), e2.ravel()])

    def backed_off(self, x: np.ndarray, par: np.ndarray, back_m: float, open_frac: float, keep=()):
        """``x`` with the palm moved ``back_m`` back along its approach axis (the palm frame's z,
        toward the object) and each joint not in ``keep`` (the preshape) opened ``open_frac`` of
        the way to its lower limit: a start for the solve again out of a local minimum with a
        link in the object or a pad short of it (the cone weights kept)."""
        out = np.array(x, dtype=np.float64, copy=True)
        z = self.pose(x, par)[:3, 2]
        out[0:3] = x[0:3] - (float(back_m) / self.scale) * z
        lo = self.hand.joint_limits[:, 0]
        q = out[6 : 6 + self.hand.dof]
        flex = np.ones(self.hand.dof, dtype=bool)
        flex[np.asarray(keep, dtype=int)] = False
        q[flex] = q[flex] - float(open_frac) * (q[flex] - lo[flex])
        return np.clip(out, self.lbx, self.ubx)

    def pose(self, x: np.ndarray, par: np.ndarray) -> np.ndarray:
        """``hand2obj`` (4x4, metres) of the variables ``x``."""
        T = np.eye(4)
        T[:3, :3] = rotation_from_omega(x[3:6], par[0:9].reshape(3, 3))
        T[:3, 3] = self.center + self.scale * x[0:3]
        return T

    # ------------------------------------------------------------------ the solve
    def residuals(self, x: np.ndarray, par: np.ndarray, jac: bool = True):
        """Constraint violations as residuals (ng,) and their Jacobian: ``g - bound`` where a bound
        is violated (equalities always), 0 elsewhere, metric rows in normalized units."""
        out, J = self.evaluate(x[None], par[None], jac)
        g = out[0, 1:]
        # inequalities aimed at bounds tightened by their tolerance: a hinge is approached from
        # outside asymptotically, so the real bound is crossed in a few steps
        shift = np.where(self.eq, 0.0, self.tolerances() / self._row_scale)
        lo = np.where(self.eq, g - self.lbg, np.minimum(g - self.lbg - shift, 0.0))
        hi = np.where(self.eq, 0.0, np.maximum(g - self.ubg + shift, 0.0))
        r = (lo + hi) * self._row_scale
        rs, Js = self._self_rows(x, jac)
        if not jac:
            return np.concatenate([r, rs]), None
        active = (self.eq | (lo != 0.0) | (hi != 0.0)).astype(np.float64)
        return np.concatenate([r, rs]), np.vstack([J[0, 1:] * (active * self._row_scale)[:, None], Js])

    def _self_rows(self, x, jac):
        """The hand's own links kept ``self_margin_m`` apart: ``(margin - dist) / scale`` for every
        pair of links closer than the margin (MuJoCo's contacts, the pairs ``Hand.self_collision``
        tests; :meth:`HandKinematics.self_contacts`), rows after the ``ng`` constraints."""
        if self._self_kin is None:
            return np.zeros(0), np.zeros((0, self.nx))
        m = float(self.opt.self_margin_m)
        dist, Jd = self._self_kin.self_contacts(x[6 : 6 + self.dof], m)
        r = (m - dist) / self.scale
        J = np.zeros((len(dist), self.nx))
        if jac and len(dist):
            J[:, 6 : 6 + self.dof] = -Jd / self.scale
        return r, J

    def tolerances(self) -> np.ndarray:
        """Per residual row, the violation that counts as met: a quarter of the acceptance
        distance on the pads' f_d and on the metric rows (normalized units), :data:`WRENCH_TOL`
        on eq. (13)'s balance, 1e-3 on the others (cosines, variances, squared spacings)."""
        tol = np.full(self.ng, 1e-3)
        metric = 0.25 * float(self.opt.max_pad_distance_m) / self.scale
        tol[self._metric_rows] = metric
        if not self.reach:
            tol[: self.k] = metric
        if self.closure and not self.reach:
            tol[self._wrench_rows] = WRENCH_TOL
        return tol

    def _phi_star(self, W: np.ndarray) -> np.ndarray:
        """The cone weights that balance the wrenches ``W`` (6, k m) best: ``min |W phi|^2`` with
        ``phi >= phi_min`` and ``sum phi = 1`` (NNLS on ``phi - phi_min``, the sum as a heavy row)."""
        from scipy.optimize import nnls

        n = W.shape[1]
        rho = 10.0 * max(float(np.abs(W).max()), 1e-9)
        A = np.vstack([W, rho * np.ones((1, n))])
        b = np.concatenate([-W.sum(axis=1) * self.phi_min, [rho * (1.0 - n * self.phi_min)]])
        psi, _ = nnls(A, b, maxiter=50 * n)
        return self.phi_min + psi

    def _projected(self, x, par):
        """Residuals and Jacobian in the pose and joints alone, the cone weights eliminated
        (variable projection): phi is the best balance of eq. (13)'s wrenches at ``x`` (linear in
        phi, so ``W`` is the Jacobian's phi block); the balance rows' Jacobian is taken at the
        weights the evaluation started from (one step behind, a Gauss-Newton approximation)."""
        r, J = self.residuals(x, par)
        if not self.closure:
            return x, r, J
        nm, rows = self.nm, self._wrench_rows
        W = J[rows, nm:] / self._row_scale[rows][:, None]
        phi = self._phi_star(W)
        x = np.concatenate([x[:nm], phi])
        r = r.copy()
        r[rows] = (W @ phi) * self._row_scale[rows]
        r[self._sum_row] = 0.0
        J = J.copy()
        J[self._sum_row] = 0.0
        J[:, nm:] = 0.0
        return x, r, J

    def solve(self, x0: np.ndarray, par: np.ndarray, max_nfev: int = 60):
        """Drive the violations to zero from ``x0`` within the bounds: projected Levenberg-Marquardt
        on the exact Jacobian in the pose and joints, Marquardt's scaling (``diag(J^T J)``: metres
        and radians alike), the cone weights by variable projection (:meth:`_projected`), stopped
        as soon as every row is within :meth:`tolerances`.

        Returns ``(x, seconds, evaluations, max violation)``.
        """
        import time

        t0 = time.perf_counter()
        tol = np.where(self.eq, 1.0, 2.0) * self.tolerances()  # inequalities: met at the real bound
        nm = self.nm
        x = np.clip(np.asarray(x0, dtype=np.float64), self.lbx, self.ubx)
        x, r, J = self._projected(x, par)
        cost, lam, nfev = float(r @ r), 1e-3, 1
        self_tol = 0.75 * float(self.opt.self_margin_m or 0.0) / self.scale  # dist >= margin / 4

        def met(r):
            return bool(np.all(np.abs(r[: self.ng]) <= tol) and np.all(r[self.ng :] <= self_tol))

        while nfev < int(max_nfev) and not met(r):
            Jm = J[:, :nm]
            A, g = Jm.T @ Jm, Jm.T @ r
            D = np.maximum(np.diag(A), 1e-9 * max(float(np.diag(A).max()), 1e-12))
            try:
                dx = np.linalg.solve(A + lam * np.diag(D), -g)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            xn = x.copy()
            xn[:nm] = np.clip(x[:nm] + dx, self.lbx[:nm], self.ubx[:nm])
            xn, rn, Jn = self._projected(xn, par)
            nfev += 1
            cn = float(rn @ rn)
            if cn < cost:
                x, r, J, cost = xn, rn, Jn, cn
                lam = max(lam / 3.0, 1e-9)
            else:
                lam *= 4.0
                if lam > 1e8:
                    break
        if met(r) and self.opt.quality_nfev > 0:
            x, r, extra = self._quality(x, r, par, met)
            nfev += extra
        return x, time.perf_counter() - t0, nfev, float(np.abs(r[: self.ng]).max())

    def _quality(self, x, r, par, met):
        """Eq. (14) from a feasible ``x``: Levenberg-Marquardt on the violations and
        ``QUALITY_WEIGHT`` times the pads' centroid (normalized frame, its square is eq. 14's
        objective), a step kept only when it lowers that sum and every row stays met;
        ``options.quality_nfev`` evaluations at most. Returns ``(x, r, evaluations)``."""
        nm, w = self.nm, QUALITY_WEIGHT

        def aug(x):
            x, r, J = self._projected(x, par)
            c, Jc = self._centroid
            return x, r, np.concatenate([r, w * c]), np.vstack([J, w * Jc])

        x, r, R, J = aug(x)
        cost, lam, nfev = float(R @ R), 1e-2, 1
        while nfev < int(self.opt.quality_nfev):
            Jm = J[:, :nm]
            A, g = Jm.T @ Jm, Jm.T @ R
            D = np.maximum(np.diag(A), 1e-9 * max(float(np.diag(A).max()), 1e-12))
            dx = np.linalg.solve(A + lam * np.diag(D), -g)
            xn = x.copy()
            xn[:nm] = np.clip(x[:nm] + dx, self.lbx[:nm], self.ubx[:nm])
            xn, rn, Rn, Jn = aug(xn)
            nfev += 1
            cn = float(Rn @ Rn)
            if cn < cost and met(rn):
                rel = (cost - cn) / max(cost, 1e-300)
                x, r, R, J, cost = xn, rn, Rn, Jn, cn
                lam = max(lam / 3.0, 1e-9)
                if rel < 1e-3:
                    break
            else:
                lam *= 4.0
                if lam > 1e6:
                    break
        return x, r, nfev
