"""Collision of a hand configuration with the object as the planner knows it: the GP surface.

The hand's collision geometry is sampled as points (``Hand.surface_points``), moved into the
object frame by ``hand2obj`` and tested against the closed GP surface mesh
(:func:`gpgrasp.shape.meshing.surface_mesh`, not the true mesh): a configuration collides when some
point of the hand lies inside that surface deeper than ``tolerance_m``. The pads of the fingers
placed on contacts are meant to touch the surface and are left out of the test (up to
``pad_depth_m`` inside is allowed there, what the compliant controller of Sec. 5 absorbs); the
rest of a flat pad's face (``HandSurface.on_face``) may come ``face_depth_m`` inside.
"""

from __future__ import annotations

import numpy as np

from .._validation import check_nonnegative, check_positive

__all__ = [
    "CLEARANCE_FACE_DEPTH_M",
    "CLEARANCE_PAD_DEPTH_M",
    "CLEARANCE_SPACING_M",
    "CLEARANCE_TOLERANCE_M",
    "GRID_SPACING_M",
    "HandClearance",
    "SignedDistanceGrid",
    "SurfaceCollision",
]

GRID_SPACING_M = 0.003  # spacing of the GP's signed-distance grid
CLEARANCE_SPACING_M = 0.004  # spacing of the hand's surface points in the clearance test
CLEARANCE_TOLERANCE_M = 0.001  # depth inside the object that still counts as touching
CLEARANCE_PAD_DEPTH_M = 0.01  # depth the contact pads may sink (what the compliant controller absorbs)
# depth the rest of a contact finger's flat face may reach: as far inside as the pad's own point may
# lie from the GP surface (SynthesisOptions.max_pad_distance_m); deeper, the face's far end, not the
# planned contact, meets the surface first (see hands.surface._on_flat_pad)
CLEARANCE_FACE_DEPTH_M = 0.002
CLEARANCE_TABLE_MARGIN_M = 0.0  # height above the table under which a hand point collides with it
# (0: 5 mm on the tuning set lost the paper's route 20 -> 5 of 75 trials on seed 0, see the README)


class SurfaceCollision:
    """Tests hand configurations against a closed surface mesh (metres, object frame).

    Parameters
    ----------
    hand : Hand
        The hand.
    mesh : trimesh.Trimesh
        The object as the planner knows it (the GP surface mesh), in the contacts' frame.
    spacing_m : float
        Spacing of the points sampled on the hand's collision geometry.
    tolerance_m : float
        Depth inside the surface that still counts as touching (for every point but the pads).
    pad_depth_m : float
        Depth allowed for the pad points of the fingers placed on contacts.
    face_depth_m : float
        Depth allowed for the rest of their flat faces (``HandSurface.on_face``).
    """

    def __init__(
        self,
        hand,
        mesh,
        *,
        spacing_m: float = 0.004,
        tolerance_m: float = 0.001,
        pad_depth_m: float = 0.01,
        face_depth_m: float = CLEARANCE_FACE_DEPTH_M,
    ):
        self.hand = hand
        self.mesh = mesh
        self.spacing_m = check_positive("spacing_m", spacing_m)
        self.tolerance_m = check_nonnegative("tolerance_m", tolerance_m)
        self.pad_depth_m = check_nonnegative("pad_depth_m", pad_depth_m)
        self.face_depth_m = check_nonnegative("face_depth_m", face_depth_m)
        if len(mesh.faces) == 0:
            raise ValueError("the surface mesh has no faces")
        self._lo, self._hi = mesh.bounds

    def depth(self, joints, hand2obj, contact_fingers=()) -> tuple[float, float]:
        """Deepest penetration (metres, 0 if none) of the hand's points other than the contact
        pads, and of the contact pads, for one configuration; the contact fingers' flat faces
        count among the others by how far they pass ``face_depth_m - tolerance_m``."""
        surf = self.hand.surface_points(joints, self.spacing_m)
        pts = surf.points[0] @ hand2obj[:3, :3].T + hand2obj[:3, 3]
        fidx = [self.hand.fingers.index(f) for f in contact_fingers]
        pad = surf.on_pad & np.isin(surf.finger, fidx)
        face = surf.on_face & np.isin(surf.finger, fidx)
        near = np.all((pts >= self._lo - 1e-9) & (pts <= self._hi + 1e-9), axis=1)
        depth_other, depth_pad = 0.0, 0.0
        if not near.any():
            return depth_other, depth_pad
        cand = np.flatnonzero(near)
        inside = cand[self.mesh.contains(pts[cand])]
        if len(inside) == 0:
            return depth_other, depth_pad
        _, dist, _ = self.mesh.nearest.on_surface(pts[inside])
        on_pad = pad[inside]
        dist = np.where(face[inside], dist - (self.face_depth_m - self.tolerance_m), dist)
        if (~on_pad).any():
            depth_other = max(0.0, float(dist[~on_pad].max()))
        if on_pad.any():
            depth_pad = float(dist[on_pad].max())
        return depth_other, depth_pad

    def collides(self, joints, hand2obj, contact_fingers=()) -> bool:
        """True if the hand at ``joints`` and ``hand2obj`` intersects the surface (see the module)."""
        other, pad = self.depth(joints, hand2obj, contact_fingers)
        return bool(other > self.tolerance_m or pad > self.pad_depth_m)


# ----------------------------------------------------------------------------- the GP's signed distance
class SignedDistanceGrid:
    """A signed distance (metres, negative inside) sampled on a regular grid, trilinear in between.

    ``values_m`` (nx, ny, nz) at the points ``origin_m + spacing_m * (i, j, k)`` of the object
    frame. Off the grid a point is outside, at ``outside_m``, with a zero gradient. Build one from
    a GP with :meth:`from_gp`.
    """

    def __init__(self, values_m, origin_m, spacing_m: float, *, outside_m: float = 0.1):
        v = np.asarray(values_m, dtype=np.float64)
        if v.ndim != 3 or min(v.shape) < 2:
            raise ValueError(f"values_m must be a 3-D grid of at least 2 points a side, got {v.shape}")
        if not np.isfinite(v).all():
            raise ValueError("values_m must be finite")
        o = np.asarray(origin_m, dtype=np.float64)
        if o.shape != (3,) or not np.isfinite(o).all():
            raise ValueError(f"origin_m must be a finite (3,), got {np.shape(origin_m)}")
        self.values_m = v
        self.origin_m = o
        self.spacing_m = check_positive("spacing_m", spacing_m)
        self.outside_m = float(outside_m)
        self._shape = np.array(v.shape)
        self._flat = v.ravel()
        self._strides = np.array([v.shape[1] * v.shape[2], v.shape[2], 1], dtype=np.int64)
        corners = np.stack(np.meshgrid([0, 1], [0, 1], [0, 1], indexing="ij"), axis=-1).reshape(8, 3)
        self._corners = corners @ self._strides  # (8,) in the order (a, b, e) of c[:, a, b, e]

    @classmethod
    def from_gp(
        cls,
        gp,
        spacing_m: float = GRID_SPACING_M,
        radius_n: float = 1.2,
        *,
        keep_largest: bool = True,
        kappa: float = 0.0,
        coarse: int = 2,
    ) -> SignedDistanceGrid:
        """The GP's signed distance on a grid over the ball of ``radius_n`` (normalized frame).

        The sign is that of f_d (what the planner calls inside). Near the surface (within about a
        cell) the value is the first-order distance f_d / |f_w| (times ``gp.scale_``, metres);
        farther away it is the Euclidean distance to the nearest grid point of the other sign
        (a distance transform of the inside), so that its gradient points out of the object
        however deep a point is. Points beyond ``radius_n`` count as outside: the GP is trained
        to d = +1 on the sphere of radius 1.2 and is not meant to be used beyond it. With
        ``keep_largest`` only the largest connected piece of the inside counts, as in the GP's
        surface mesh (:func:`gpgrasp.shape.meshing.surface_mesh`): a GP fitted to a partial view
        can hold small separate bubbles of f_d < 0 away from the object. ``kappa`` shifts f_d by
        ``kappa`` standard deviations of the GP, ``f_d + kappa sqrt(f_cov)``: above 0 the object
        shrinks where the GP is unsure (its extrapolation off the seen surface), below 0 it grows
        there (a conservative margin).

        ``coarse`` (an integer >= 1) evaluates the GP only where it matters: on a grid ``coarse``
        times sparser, and on the fine grid only in the band where that grid's first-order
        distance says the surface may lie within :data:`BAND_CELLS` coarse cells
        (:func:`_band_prediction`). Away from the band only the sign of f_d is used (the
        distance transform), and it is the coarse corners'; in the band the values are the GP's
        own, so the grid equals the one evaluated everywhere (``coarse=1``) with 31-51 % of its
        GP evaluations on the built-in objects' partial views (the larger the object, the fewer):
        a re-grasp round rebuilds it after every GP update.
        """
        from scipy.ndimage import distance_transform_edt, label

        gp.check_fitted()
        h = check_positive("spacing_m", spacing_m)
        r_m = check_positive("radius_n", radius_n) * gp.scale_
        n = int(np.ceil(2 * r_m / h)) + 1
        origin = gp.center_ - 0.5 * (n - 1) * h
        axis = np.arange(n) * h
        sq = [((origin[d] + axis) - gp.center_[d]) ** 2 for d in range(3)]  # |G - centre| per axis
        ball = (np.sqrt(sq[0][:, None, None] + sq[1][None, :, None] + sq[2][None, None, :]) <= r_m).ravel()
        f_d, first = _band_prediction(gp, origin, axis, h, n, float(kappa), _check_coarse(coarse), ball, r_m)
        inside = ((f_d < 0) & ball).reshape(n, n, n)
        first = np.where(ball, first, np.inf).reshape(n, n, n)
        if not inside.any():
            raise ValueError("the GP has no inside on the grid: nothing to keep the hand out of")
        if keep_largest:
            lab, count = label(inside)
            if count > 1:
                sizes = np.bincount(lab.ravel())[1:]
                dropped = (lab > 0) & (lab != 1 + int(np.argmax(sizes)))
                inside &= ~dropped
                first = np.where(dropped, np.abs(first), first)  # a dropped bubble is outside
        far_out = distance_transform_edt(~inside, sampling=h) - 0.5 * h  # outside: to the inside
        far_in = _inside_distance(inside, h)  # inside: to the outside
        far = np.where(inside, -far_in, far_out)
        # blend: the first-order value within a cell of the surface, the transform beyond two
        t = np.clip(np.abs(far) / h - 1.0, 0.0, 1.0)
        near_ok = np.isfinite(first) & (np.sign(first) == np.where(inside, -1.0, 1.0))
        vals = np.where(near_ok, (1 - t) * np.where(near_ok, first, 0.0) + t * far, far)
        return cls(vals, origin, h)

    @classmethod
    def from_mesh(cls, mesh, spacing_m: float = GRID_SPACING_M, pad_m: float = 0.06) -> SignedDistanceGrid:
        """The signed distance of a closed mesh (metres) on a grid over its bounds plus ``pad_m``.

        Inside by ``mesh.contains``, the distance by a distance transform of the inside (to
        within half a cell).
        """
        from scipy.ndimage import distance_transform_edt

        h = check_positive("spacing_m", spacing_m)
        pad = check_positive("pad_m", pad_m)
        if len(mesh.faces) == 0:
            raise ValueError("the surface mesh has no faces")
        lo, hi = mesh.bounds[0] - pad, mesh.bounds[1] + pad
        n = np.ceil((hi - lo) / h).astype(int) + 1
        axes = [lo[i] + h * np.arange(n[i]) for i in range(3)]
        G = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
        inside = mesh.contains(G.reshape(-1, 3)).reshape(G.shape[:3])
        if not inside.any():
            raise ValueError("the mesh contains no grid point: it is not closed, or thinner than a cell")
        vals = np.where(
            inside,
            -(distance_transform_edt(inside, sampling=h) - 0.5 * h),
            distance_transform_edt(~inside, sampling=h) - 0.5 * h,
        )
        return cls(vals, lo, h)

    def __call__(self, points_m, grad: bool = False):
        """Signed distance (n,) at ``points_m`` (n, 3); with ``grad`` also its gradient (n, 3)."""
        X = np.asarray(points_m, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != 3:
            raise ValueError(f"points_m must be (n, 3), got {X.shape}")
        u = (X - self.origin_m) / self.spacing_m
        i0 = np.floor(u).astype(np.int64)
        on = np.all((i0 >= 0) & (i0 < self._shape - 1), axis=1)
        d = np.full(len(X), self.outside_m)
        g = np.zeros((len(X), 3)) if grad else None
        if on.any():
            i, f = i0[on], u[on] - i0[on]
            c = self._flat[(i @ self._strides)[:, None] + self._corners].reshape(-1, 2, 2, 2)
            fx, fy, fz = f[:, 0], f[:, 1], f[:, 2]
            cx = c[:, 0] * (1 - fx)[:, None, None] + c[:, 1] * fx[:, None, None]  # (m, 2, 2)
            cxy = cx[:, 0] * (1 - fy)[:, None] + cx[:, 1] * fy[:, None]  # (m, 2)
            d[on] = cxy[:, 0] * (1 - fz) + cxy[:, 1] * fz
            if grad:
                dz = cxy[:, 1] - cxy[:, 0]
                dcx_y = cx[:, 1] - cx[:, 0]  # (m, 2) along y, at z = 0, 1
                dy = dcx_y[:, 0] * (1 - fz) + dcx_y[:, 1] * fz
                dxc = c[:, 1] - c[:, 0]  # (m, 2, 2)
                dxy = dxc[:, 0] * (1 - fy)[:, None] + dxc[:, 1] * fy[:, None]
                dx = dxy[:, 0] * (1 - fz) + dxy[:, 1] * fz
                g[on] = np.column_stack([dx, dy, dz]) / self.spacing_m
        return (d, g) if grad else d


def _inside_distance(inside: np.ndarray, h: float) -> np.ndarray:
    """The distance transform of ``inside`` (the distance of each inside point to the nearest
    outside one, less half a cell; 0 outside it is not read), computed on the inside's bounding
    box with one cell beyond it on every side: the nearest outside point of an inside point
    lies within that box (its border is outside), so the values are those of the whole grid's
    transform at a fraction of its cost (the object fills a small part of the grid)."""
    from scipy.ndimage import distance_transform_edt

    idx = np.argwhere(inside)
    lo = np.maximum(idx.min(axis=0) - 1, 0)
    hi = np.minimum(idx.max(axis=0) + 2, inside.shape)
    box = tuple(slice(a, b) for a, b in zip(lo, hi, strict=True))
    sub = inside[box]
    if sub.all():  # the inside fills its box to the grid's border: no outside point in it
        return distance_transform_edt(inside, sampling=h) - 0.5 * h
    out = np.zeros(inside.shape)
    out[box] = distance_transform_edt(sub, sampling=h) - 0.5 * h
    return out


BAND_CELLS = 4.0  # half-width of the GP grid's evaluated band, in coarse cells (see _band_prediction)


def _check_coarse(coarse) -> int:
    if isinstance(coarse, bool) or not isinstance(coarse, int | np.integer) or coarse < 1:
        raise ValueError(f"coarse must be an integer >= 1, got {coarse!r}")
    return int(coarse)


def _first_order(gp, points, kappa: float) -> tuple[np.ndarray, np.ndarray]:
    """f_d (shifted by ``kappa`` standard deviations) and the first-order distance
    ``f_d / |f_w|`` in metres at ``points`` (n, 3)."""
    pred = gp.predict(points, cov=kappa != 0)
    f_d = pred.d if kappa == 0 else pred.d + kappa * np.sqrt(np.maximum(pred.cov, 0.0))
    w = np.maximum(np.linalg.norm(pred.w, axis=1), 1e-12)
    return f_d, f_d / w * gp.scale_


def _grid_points(origin, axis, flat) -> np.ndarray:
    """The grid points ``origin + (axis[i], axis[j], axis[k])`` (m, 3) at the flat indices
    ``flat`` of the grid of ``len(axis)`` points a side (C order)."""
    n = len(axis)
    i, j, k = np.unravel_index(flat, (n, n, n))
    return origin + np.column_stack([axis[i], axis[j], axis[k]])


def _band_prediction(gp, origin, axis, h: float, n: int, kappa: float, coarse: int, ball, r_m: float):
    """f_d and its first-order distance (metres) at the grid points ``origin + (axis[i],
    axis[j], axis[k])`` (``axis`` = h (0, ..., n - 1)), flattened: the GP evaluated where the
    surface may be, the sign elsewhere.

    Only points of the ball ``ball`` (flat mask of the grid: within ``r_m`` of the GP's centre,
    where :meth:`SignedDistanceGrid.from_gp` reads the GP) are evaluated: the others are outside
    (f_d = 1, an infinite first-order distance), and so are the coarse points farther from the
    centre than ``r_m`` plus a coarse cell's diagonal (a coarse cell all of whose corners lie
    beyond that has no point in the ball). The cube's corners beyond the ball are about half of it.

    The GP is evaluated on every ``coarse``-th point (one more row beyond the grid where it does
    not divide). A fine point is in the band unless all 8 corners of its coarse cell have one
    sign and a first-order distance of at least ``BAND_CELLS`` coarse cells: the GP is evaluated
    there. Outside the band f_d is a corner's (its sign is all the grid uses there: the distance
    transform) and the first-order distance is infinite (the grid does not use it more than two
    fine cells from the surface, well inside the band). ``coarse=1`` evaluates every point."""
    if coarse == 1:
        return _evaluated(gp, _grid_points(origin, axis, np.arange(n**3)), kappa, ball)
    m = -(-(n - 1) // coarse) + 1  # coarse points a side, covering the fine grid
    cidx = np.stack(np.meshgrid(*[np.arange(m) * coarse] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    cpts = origin + h * cidx
    near = np.linalg.norm(cpts - gp.center_, axis=1) <= r_m + np.sqrt(3.0) * coarse * h
    cf, cfirst = _evaluated(gp, cpts, kappa, near)
    cf, cfirst = cf.reshape(m, m, m), cfirst.reshape(m, m, m)
    far = np.abs(cfirst) >= BAND_CELLS * coarse * h
    pos, neg = far & (cf > 0), far & (cf <= 0)
    cell = lambda a: (  # noqa: E731 - (m-1)^3: all 8 corners of each coarse cell
        a[:-1, :-1, :-1] & a[1:, :-1, :-1] & a[:-1, 1:, :-1] & a[:-1, :-1, 1:]
        & a[1:, 1:, :-1] & a[1:, :-1, 1:] & a[:-1, 1:, 1:] & a[1:, 1:, 1:]
    )  # fmt: skip
    sure_out, sure_in = cell(pos), cell(neg)
    c = np.minimum(np.arange(n) // coarse, m - 2)  # each fine point's coarse cell
    out_f = sure_out[np.ix_(c, c, c)].ravel()
    in_f = sure_in[np.ix_(c, c, c)].ravel()
    f_d = np.where(out_f, 1.0, np.where(in_f, -1.0, np.nan))
    first = np.full(n**3, np.inf)
    band = np.flatnonzero(~(out_f | in_f) & ball)
    f_d[~ball] = 1.0  # outside the ball (its first-order distance is already infinite)
    if len(band):
        f_d[band], first[band] = _first_order(gp, _grid_points(origin, axis, band), kappa)
    return f_d, first


def _evaluated(gp, points, kappa: float, mask) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_first_order` at the ``points`` of ``mask``; the others outside (f_d = 1, an
    infinite first-order distance)."""
    f_d, first = np.ones(len(points)), np.full(len(points), np.inf)
    if mask.any():
        f_d[mask], first[mask] = _first_order(gp, points[mask], kappa)
    return f_d, first


class HandClearance:
    """The hand against the object as the planner knows it (a signed distance) and a table.

    A configuration collides when a point of the hand's surface (``Hand.surface_points``, in the
    object frame by ``hand2obj``) lies deeper than ``tolerance_m`` inside the object, or when the
    hand's lowest point (``Hand.lowest_points``, exact for its boxes and capsules) lies below the
    table plane ``z = table_z_obj`` (object frame) by more than ``tolerance_m``, or, with a
    ``table_margin_m``, lower than that above the plane. The pads of the fingers on contacts may
    sink up to ``pad_depth_m`` into the object (not into the table), the rest of their flat faces
    up to ``face_depth_m``.

    Parameters
    ----------
    hand : Hand
    signed_distance : callable or None
        ``points (n, 3) -> (n,)`` metres, negative inside, e.g. a :class:`SignedDistanceGrid`;
        None leaves only the table.
    table_z_obj : float or None
        The table's height in the object frame (the built-in objects stand on z = 0).
    spacing_m, tolerance_m, pad_depth_m, face_depth_m : float
        As for :class:`SurfaceCollision`.
    table_margin_m : float
        The clearance every hand point keeps above the table (0: touching it is allowed).
    """

    def __init__(
        self,
        hand,
        signed_distance=None,
        table_z_obj: float | None = None,
        *,
        spacing_m: float = CLEARANCE_SPACING_M,
        tolerance_m: float = CLEARANCE_TOLERANCE_M,
        pad_depth_m: float = CLEARANCE_PAD_DEPTH_M,
        table_margin_m: float = CLEARANCE_TABLE_MARGIN_M,
        face_depth_m: float = CLEARANCE_FACE_DEPTH_M,
    ):
        if signed_distance is None and table_z_obj is None:
            raise ValueError("the clearance needs a signed distance, a table height or both")
        if signed_distance is not None and not callable(signed_distance):
            raise ValueError(f"signed_distance must be callable, got {type(signed_distance).__name__}")
        self.hand = hand
        self.signed_distance = signed_distance
        self.table_z_obj = None if table_z_obj is None else _finite("table_z_obj", table_z_obj)
        self.spacing_m = check_positive("spacing_m", spacing_m)
        self.tolerance_m = check_nonnegative("tolerance_m", tolerance_m)
        self.pad_depth_m = check_nonnegative("pad_depth_m", pad_depth_m)
        self.table_margin_m = check_nonnegative("table_margin_m", table_margin_m)
        self.face_depth_m = check_nonnegative("face_depth_m", face_depth_m)

    def depth(self, joints, hand2obj, contact_fingers=()) -> tuple[float, float, float]:
        """``(other, pad, table)`` deepest penetrations (metres, 0 if none) of one configuration:
        of the points other than the contact pads into the object, of the contact pads into it,
        and of any point below the table (its margin counted as table). The contact fingers'
        flat faces count among the others by how far they pass ``face_depth_m - tolerance_m``."""
        surf = self.hand.surface_points(joints, self.spacing_m)
        T = np.asarray(hand2obj, dtype=np.float64)
        pts = surf.points[0] @ T[:3, :3].T + T[:3, 3]
        fidx = [self.hand.fingers.index(f) for f in contact_fingers]
        pad = surf.on_pad & np.isin(surf.finger, fidx)
        face = surf.on_face & np.isin(surf.finger, fidx)
        other = pad_d = table = 0.0
        if self.signed_distance is not None:
            s = np.asarray(self.signed_distance(pts), dtype=np.float64)
            s = np.where(face, s + (self.face_depth_m - self.tolerance_m), s)
            if (~pad).any():
                other = max(0.0, float(-s[~pad].min()))
            if pad.any():
                pad_d = max(0.0, float(-s[pad].min()))
        if self.table_z_obj is not None:  # the geoms' exact lowest point, not the samples'
            low = float(self.hand.lowest_points(joints, T)[0])
            table = max(0.0, self.table_z_obj + self.table_margin_m - low)
        return other, pad_d, table

    def collides(self, joints, hand2obj, contact_fingers=()) -> bool:
        """True if the configuration enters the object or the table (see the class)."""
        other, pad, table = self.depth(joints, hand2obj, contact_fingers)
        return bool(other > self.tolerance_m or pad > self.pad_depth_m or table > self.tolerance_m)


def _finite(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not np.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v}")
    return v
