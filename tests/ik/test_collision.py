"""The hand against the GP surface: points inside count, pads on contacts may touch."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from gpgrasp.ik.collision import SurfaceCollision


@pytest.fixture(scope="module")
def ball():
    return trimesh.creation.icosphere(subdivisions=3, radius=0.05)


def _at(p) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = p
    return T


def test_palm_in_the_object_collides_and_far_away_does_not(allegro, ball):
    chk = SurfaceCollision(allegro, ball)
    q = allegro.zero_pose
    assert chk.collides(q, _at([0.0, 0.0, 0.0]))
    assert not chk.collides(q, _at([1.0, 0.0, 0.0]))
    other, pad = chk.depth(q, _at([0.0, 0.0, 0.0]))
    assert other > 0.02 and pad == 0.0  # no contact fingers given: every point is "other"


def test_contact_pads_may_touch(barrett, ball):
    chk = SurfaceCollision(barrett, ball, tolerance_m=0.001, pad_depth_m=0.01)
    q = np.array([1.0, 1.2, 1.2, 1.2])
    tips, normals = barrett.fk(q, ["f3"])
    t, n = tips[0, 0], normals[0, 0]
    # place the ball so that the f3 pad sinks 2 mm (then 20 mm) into it along its pad normal
    for sink, expect in ((0.002, False), (0.02, True)):
        centre = t + n * (0.05 - sink)
        T = _at(-centre)  # palm -> object: the ball is at the object origin
        other, pad = chk.depth(q, T, contact_fingers=["f3"])
        assert pad == pytest.approx(sink, abs=1.5e-3)
        assert chk.collides(q, T, contact_fingers=["f3"]) == (expect or other > 0.001)
        # not a contact finger: its pad inside counts like any other point
        assert chk.collides(q, T, contact_fingers=[])


def test_a_flat_pads_face_may_meet_the_surface_but_not_sink(barrett):
    """The rest of a contact finger's flat face (``on_face``) may reach CLEARANCE_FACE_DEPTH_M
    inside, the disc about its contact point the pad depth: a half-space pressed onto the
    Barrett's f3 face that only f3's distal link meets (the test's points come in the order of
    ``surface_points``, which the signed distance below relies on)."""
    from gpgrasp.ik.collision import CLEARANCE_FACE_DEPTH_M, HandClearance

    q = np.array([1.0, 1.2, 1.2, 1.2])
    tips, normals = barrett.fk(q, ["f3"])
    t, n = tips[0, 0], normals[0, 0]
    surf = barrett.surface_points(q, 0.004)
    distal = surf.body == surf.body_names.index("f3_distal")

    def half_space(sink):
        def sd(x):  # the object beyond the face's plane moved ``sink`` towards the link
            assert len(x) == len(distal)
            return np.where(distal, -((x - t) @ n) - sink, 1.0)

        return sd

    T = np.eye(4)
    for sink, face_ok in ((0.75 * CLEARANCE_FACE_DEPTH_M, True), (1.5 * CLEARANCE_FACE_DEPTH_M, False)):
        chk = HandClearance(barrett, half_space(sink))
        other, pad, _ = chk.depth(q, T, ["f3"])
        assert pad == pytest.approx(sink, abs=1e-9)  # the disc sinks as a pad
        assert other == pytest.approx(max(0.0, sink - (CLEARANCE_FACE_DEPTH_M - chk.tolerance_m)), abs=1e-9)
        assert chk.collides(q, T, ["f3"]) == (not face_ok)
        assert chk.collides(q, T, [])  # not a contact finger: its face is a link
        strict = HandClearance(barrett, half_space(sink), face_depth_m=chk.tolerance_m)
        assert strict.collides(q, T, ["f3"])  # with no allowance the face is a link


def test_the_mesh_test_allows_a_flat_face_as_the_grid_test_does(barrett):
    """SurfaceCollision (mesh containment) and HandClearance (a grid of the same surface) count
    the Barrett's f3 face alike: a 2 cm slab over the face, pressed ``sink`` into it, collides
    only where the face passes its 2 mm."""
    from gpgrasp.ik.collision import CLEARANCE_FACE_DEPTH_M, HandClearance, SignedDistanceGrid

    q = np.array([1.0, 1.2, 1.2, 1.2])
    _, normals = barrett.fk(q, ["f3"])
    n = normals[0, 0]
    surf = barrett.surface_points(q, 0.004)
    f3 = barrett.fingers.index("f3")
    top = (surf.on_pad | surf.on_face) & (surf.finger == f3) & (surf.normals[0] @ n > 0.99)
    c = surf.points[0, top].mean(0)
    _, _, vt = np.linalg.svd(surf.points[0, top] - c)
    frame = np.eye(4)
    frame[:3, 0], frame[:3, 1] = vt[0], np.cross(n, vt[0])
    frame[:3, 2] = n
    for sink, collides in ((0.0015, False), (0.003, True)):
        frame[:3, 3] = c + n * (0.01 - sink)
        slab = trimesh.creation.box(extents=[0.036, 0.03, 0.02], transform=frame)
        mesh = SurfaceCollision(barrett, slab)
        grid = HandClearance(barrett, SignedDistanceGrid.from_mesh(slab, 0.001))
        a, b = grid.depth(q, np.eye(4), ["f3"]), mesh.depth(q, np.eye(4), ["f3"])
        assert a[0] == pytest.approx(b[0], abs=5e-4) and a[1] == pytest.approx(b[1], abs=5e-4)
        assert b[0] == pytest.approx(max(0.0, sink - (CLEARANCE_FACE_DEPTH_M - 0.001)), abs=5e-4)
        assert mesh.collides(q, np.eye(4), ["f3"]) == grid.collides(q, np.eye(4), ["f3"]) == collides
        assert mesh.collides(q, np.eye(4), [])  # not a contact finger: its face is a link


def test_bad_arguments(barrett, ball):
    with pytest.raises(ValueError, match="spacing_m must be > 0"):
        SurfaceCollision(barrett, ball, spacing_m=0)
    with pytest.raises(ValueError, match="no faces"):
        SurfaceCollision(barrett, trimesh.Trimesh())


# ----------------------------------------------------------------------------- signed distances
def _grid(fn, lo=-0.1, hi=0.1, h=0.005):
    from gpgrasp.ik.collision import SignedDistanceGrid

    ax = np.arange(lo, hi + 1e-12, h)
    G = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), axis=-1)
    return SignedDistanceGrid(fn(G.reshape(-1, 3)).reshape(G.shape[:3]), np.full(3, lo), h)


def test_grid_is_exact_for_a_plane_and_its_gradient_is_the_finite_difference(rng):
    normal = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    sd = _grid(lambda x: x @ normal - 0.01)
    X = rng.uniform(-0.09, 0.09, (500, 3))
    d, g = sd(X, grad=True)
    np.testing.assert_allclose(d, X @ normal - 0.01, atol=1e-12)  # trilinear is exact on planes
    np.testing.assert_allclose(g, np.tile(normal, (500, 1)), atol=1e-10)
    ball = _grid(lambda x: np.linalg.norm(x, axis=1) - 0.05)
    # inside a cell the trilinear gradient is the derivative of the interpolant
    u = (X - ball.origin_m) / ball.spacing_m
    X = X[np.all(np.abs(u - np.round(u)) > 0.01, axis=1)]
    _, g = ball(X, grad=True)
    eps = 1e-7
    g_fd = np.column_stack([(ball(X + eps * e) - ball(X - eps * e)) / (2 * eps) for e in np.eye(3)])
    np.testing.assert_allclose(g, g_fd, atol=1e-5)
    # off the grid: outside, flat
    d, g = ball(np.array([[0.5, 0.0, 0.0]]), grad=True)
    assert d[0] == ball.outside_m and not g.any()
    with pytest.raises(ValueError, match=r"points_m must be \(n, 3\)"):
        ball(np.zeros((3, 2)))


def test_grid_from_a_mesh(ball):
    from gpgrasp.ik.collision import SignedDistanceGrid

    sd = SignedDistanceGrid.from_mesh(ball, spacing_m=0.003)
    X = np.random.default_rng(0).uniform(-0.09, 0.09, (2000, 3))
    r = np.linalg.norm(X, axis=1)
    X = X[r < 0.1]
    np.testing.assert_allclose(sd(X), np.linalg.norm(X, axis=1) - 0.05, atol=0.003)  # half a cell


def test_grid_from_the_gp_follows_f_d():
    """On the cylinder's GP: the sign of f_d near the seen surface, metres off it, and the largest
    piece kept (never more inside than all of f_d < 0)."""
    from gpgrasp.ik.collision import SignedDistanceGrid
    from gpgrasp.objects import load_object
    from gpgrasp.shape.modeling import ViewSpec, model_from_mesh

    gp = model_from_mesh(
        load_object("cylinder").mesh, ViewSpec(view="partial"), rng=np.random.default_rng(0), evaluate=False
    ).gp
    sd = SignedDistanceGrid.from_gp(gp)
    P = gp.surface_points_m
    N = gp.normals_
    for off in (-0.006, 0.006):
        X = P + off * N
        assert np.mean(np.sign(sd(X)) == np.sign(off)) > 0.95
        np.testing.assert_allclose(np.median(sd(X)), off, atol=0.0015)
    ax = np.arange(0, sd.values_m.shape[0], 3) * sd.spacing_m
    G = sd.origin_m + np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), axis=-1).reshape(-1, 3)
    every = SignedDistanceGrid.from_gp(gp, keep_largest=False)
    assert np.all((sd(G) < 0) <= (every(G) < 0))


@pytest.mark.parametrize("name", ["cylinder", "jug"])
def test_grid_evaluated_in_a_band_equals_the_grid_evaluated_everywhere(name):
    """The GP evaluated on a coarse grid and in the band around its surface gives the grid of the
    GP evaluated at every point, with and without the kappa shift and the largest piece, at a
    fraction of the GP evaluations (the jug's handle is a thin part the coarse grid must not
    lose)."""
    from gpgrasp.ik.collision import SignedDistanceGrid
    from gpgrasp.objects import load_object
    from gpgrasp.shape.gpis import GPIS
    from gpgrasp.shape.modeling import ViewSpec, model_from_mesh

    gp = model_from_mesh(
        load_object(name).mesh, ViewSpec(view="partial"), rng=np.random.default_rng(1), evaluate=False
    ).gp
    for kw in ({}, {"kappa": 1.0}, {"keep_largest": False, "spacing_m": 0.004}):
        every = SignedDistanceGrid.from_gp(gp, coarse=1, **kw)
        for coarse in (2, 3):
            band = SignedDistanceGrid.from_gp(gp, coarse=coarse, **kw)
            assert band.values_m.shape == every.values_m.shape
            np.testing.assert_allclose(band.values_m, every.values_m, rtol=0, atol=1e-12)
    evaluated = []
    predict = GPIS.predict

    def counting(self, X, *a, **k):
        evaluated.append(len(X))
        return predict(self, X, *a, **k)

    GPIS.predict = counting
    try:
        sd = SignedDistanceGrid.from_gp(gp)
    finally:
        GPIS.predict = predict
    assert sum(evaluated) < 0.55 * sd.values_m.size  # 47 % on the cylinder, 32 % on the jug
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(ValueError, match="coarse must be an integer >= 1"):
            SignedDistanceGrid.from_gp(gp, coarse=bad)


def test_the_inside_distance_on_its_box_equals_the_whole_grids_transform():
    """The grid's inside distance is computed on the inside's bounding box and one cell beyond:
    the same values as the transform of the whole grid, for blobs inside the grid, touching its
    border on one side and filling it."""
    from scipy.ndimage import distance_transform_edt

    from gpgrasp.ik.collision import _inside_distance

    rng = np.random.default_rng(7)
    g = np.stack(np.meshgrid(*[np.arange(30)] * 3, indexing="ij"), axis=-1)
    for centre, radius in (((12, 15, 14), 6.0), ((3, 15, 15), 7.5), ((20, 9, 26), 5.0)):
        inside = np.linalg.norm(g - centre, axis=-1) + rng.uniform(-1, 1, g.shape[:3]) <= radius
        full = distance_transform_edt(inside, sampling=0.002) - 0.001
        np.testing.assert_array_equal(_inside_distance(inside, 0.002)[inside], full[inside])
    every = np.ones((6, 7, 8), dtype=bool)
    every[0, 0, 0] = False
    full = distance_transform_edt(every, sampling=0.002) - 0.001
    np.testing.assert_array_equal(_inside_distance(every, 0.002)[every], full[every])


# ----------------------------------------------------------------------------- the clearance
def test_table_plane(allegro):
    from gpgrasp.ik.collision import HandClearance

    chk = HandClearance(allegro, table_z_obj=0.0, tolerance_m=0.001)
    q = allegro.zero_pose
    surf = allegro.surface_points(q, chk.spacing_m)
    low = surf.points[0, :, 2].min()  # the lowest point of the hand in the palm frame
    for lift, hit in ((0.002, False), (-0.0005, False), (-0.003, True)):
        T = _at([0.0, 0.0, lift - low])
        other, pad, table = chk.depth(q, T)
        assert table == pytest.approx(max(0.0, -lift), abs=1e-9) and other == pad == 0.0
        assert chk.collides(q, T) == hit
    # the pads of the contact fingers may sink into the object, not into the table
    assert chk.collides(q, _at([0.0, 0.0, -0.01 - low]), contact_fingers=allegro.contact_fingers)
    with pytest.raises(ValueError, match="needs a signed distance, a table height or both"):
        HandClearance(allegro)
    with pytest.raises(ValueError, match="table_z_obj must be finite"):
        HandClearance(allegro, table_z_obj=float("nan"))
    # with a margin, a hand point lower than it above the table counts as in the table
    kept = HandClearance(allegro, table_z_obj=0.0, tolerance_m=0.001, table_margin_m=0.005)
    for lift, hit in ((0.0065, False), (0.0045, False), (0.003, True)):
        T = _at([0.0, 0.0, lift - low])
        assert kept.depth(q, T)[2] == pytest.approx(max(0.0, 0.005 - lift), abs=1e-9)
        assert kept.collides(q, T) == hit
    with pytest.raises(ValueError, match="table_margin_m"):
        HandClearance(allegro, table_z_obj=0.0, table_margin_m=-0.001)
    from gpgrasp.ik.options import CollisionOptions

    with pytest.raises(ValueError, match="table_margin_m"):
        CollisionOptions(table_margin_m=-0.001)


def test_clearance_agrees_with_the_mesh_test(allegro, ball):
    """The signed-distance test and SurfaceCollision (mesh containment) flag the same poses."""
    from gpgrasp.ik.collision import HandClearance, SignedDistanceGrid

    grid = HandClearance(allegro, SignedDistanceGrid.from_mesh(ball, 0.002))
    mesh = SurfaceCollision(allegro, ball)
    q = allegro.zero_pose
    for z in (-0.2, -0.08, -0.06, -0.052, -0.045, 0.0):
        T = _at([0.0, 0.0, z])  # the palm's face moves towards, then into, the ball
        a, b = grid.depth(q, T), mesh.depth(q, T)
        assert a[0] == pytest.approx(b[0], abs=0.002)
        assert grid.collides(q, T) == mesh.collides(q, T) or abs(b[0] - 0.001) < 0.002
