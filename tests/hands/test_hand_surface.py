"""Points on the hand's collision geometry: on the surfaces, outward normals, labels, density."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

G = mujoco.mjtGeom


def _surface_residual(gtype: int, size: np.ndarray, x: np.ndarray, n: np.ndarray):
    """Distance of local points ``x`` from the primitive's surface; expected normals there."""
    if gtype == G.mjGEOM_BOX:
        ratio = np.abs(x) / size
        axis = ratio.argmax(1)
        res = np.abs(ratio.max(1) - 1) * size[axis]
        want = np.zeros_like(x)
        want[np.arange(len(x)), axis] = np.sign(x[np.arange(len(x)), axis])
        return res, want
    if gtype == G.mjGEOM_SPHERE:
        r = np.linalg.norm(x, axis=1)
        return np.abs(r - size[0]), x / r[:, None]
    if gtype == G.mjGEOM_CAPSULE:
        c = np.zeros_like(x)
        c[:, 2] = np.clip(x[:, 2], -size[1], size[1])
        v = x - c
        r = np.linalg.norm(v, axis=1)
        return np.abs(r - size[0]), v / r[:, None]
    if gtype == G.mjGEOM_CYLINDER:
        rho = np.hypot(x[:, 0], x[:, 1])
        side = np.abs(rho - size[0]) < 1e-9
        cap = np.abs(np.abs(x[:, 2]) - size[1]) < 1e-9
        res = np.where(side & (np.abs(x[:, 2]) <= size[1]), 0.0, 1.0)
        res = np.where(cap & (rho <= size[0] + 1e-12), 0.0, res)
        want = np.where(
            side[:, None],
            np.column_stack([x[:, 0] / rho, x[:, 1] / rho, 0 * rho]),
            np.column_stack([0 * rho, 0 * rho, np.sign(x[:, 2])]),
        )
        return res, want
    raise AssertionError(f"unexpected geom type {gtype}")


def test_points_on_geoms_with_outward_normals(hand, poses):
    q = poses(hand, 3, seed=51)
    surf = hand.surface_points(q, spacing=0.006)
    m = hand.model
    d = mujoco.MjData(m)
    for i in range(len(q)):
        d.qpos[:] = hand.qpos(q[i])[0]
        mujoco.mj_kinematics(m, d)
        for g in np.unique(surf.geom):
            sel = surf.geom == g
            R, p = d.geom_xmat[g].reshape(3, 3), d.geom_xpos[g]  # the palm is the world here
            x = (surf.points[i, sel] - p) @ R
            nl = surf.normals[i, sel] @ R
            res, want = _surface_residual(int(m.geom_type[g]), m.geom_size[g], x, nl)
            assert res.max() < 1e-9, m.geom(g).name
            np.testing.assert_allclose(nl, want, atol=1e-9)


def test_labels(barrett, allegro):
    s = barrett.surface_points(barrett.zero_pose)
    body_of = np.array(s.body_names)[s.body]
    finger_of = {b: set(s.finger[body_of == b].tolist()) for b in s.body_names}
    assert finger_of["palm"] == {-1}
    for k, f in enumerate(barrett.fingers):
        links = [f"{f}_proximal", f"{f}_distal"] + ([f"{f}_knuckle"] if f != "f3" else [])
        for b in links:
            assert finger_of[b] == {k}
    for surf, hand in ((s, barrett), (allegro.surface_points(allegro.zero_pose), allegro)):
        tips, normals = hand.fk(hand.zero_pose)
        for k, f in enumerate(hand.fingers):
            pad = surf.on_pad & (surf.finger == k)
            assert pad.sum() >= 4, f
            if hand.spec.finger(f).pad_shape == "flat":
                continue  # test_flat_pads_are_their_touch_sensors_face
            radius = hand.spec.finger(f).pad_radius_m
            assert np.all(np.linalg.norm(surf.points[0, pad] - tips[0, k], axis=1) <= radius + 1e-12)
            assert np.all(surf.normals[0, pad] @ normals[0, k] > 0.5)
        assert not surf.on_pad[surf.finger == -1].any()


def test_flat_pads_are_their_touch_sensors_face(barrett, allegro):
    """The Barrett's flat pads: the disc about the contact point is the pad, the rest of the
    distal link's face, with the rim within one spacing under it, is its face, and nothing the
    touch sensor's site does not cover; round pads have no face."""
    from gpgrasp.hands.surface import SurfaceTemplate

    spacing = 0.004
    t = SurfaceTemplate(barrett, barrett._kin, spacing)
    assert not (t.on_pad & t.on_face).any()
    m = barrett.model
    for k, name in enumerate(barrett.fingers):
        f = barrett.spec.finger(name)
        assert f.pad_shape == "flat"
        site = m.site(f.touch_sensor.replace("touch", "pad"))
        assert site.type[0] == mujoco.mjtGeom.mjGEOM_BOX
        body = m.body(f.body).id
        link = (t.finger == k) & (np.asarray(t.bodies)[t.body] == body)
        p, n = t.points[link], t.normals[link]
        pad, face = t.on_pad[link], t.on_face[link]
        both = pad | face
        local = np.abs(p - site.pos) <= site.size + 1e-9
        assert local[both].all(axis=1).all(), name  # inside the sensor's box
        top = np.abs(p[:, 2] - f.tip_m[2]) < 1e-9
        assert top.sum() >= 20 and both[top].all() and face[top].any(), name  # the whole face
        rim = (p[:, 2] < f.tip_m[2] - 1e-9) & (p[:, 2] >= f.tip_m[2] - spacing)
        assert rim.any() and face[rim].all(), name
        below = p[:, 2] < f.tip_m[2] - spacing - 1e-9
        assert not both[below].any(), name
        disc = (np.linalg.norm(p - f.tip_m, axis=1) <= f.pad_radius_m) & (n @ f.pad_normal > 0.5)
        assert np.array_equal(pad, disc), name
    assert not SurfaceTemplate(allegro, allegro._kin, spacing).on_face.any()


def test_density_follows_spacing(allegro):
    m = allegro.model
    area = 0.0
    for g in allegro.collision_geoms:
        t, (a, b, c) = int(m.geom_type[g]), m.geom_size[g]
        if t == G.mjGEOM_BOX:
            area += 8 * (a * b + b * c + a * c)
        elif t == G.mjGEOM_CAPSULE:
            area += 4 * np.pi * a * a + 2 * np.pi * a * 2 * b
    for spacing in (0.004, 0.008):
        n = allegro.surface_points(allegro.zero_pose, spacing=spacing).points.shape[1]
        assert 0.8 < n * spacing**2 / area < 1.6


def test_batch_equals_loop_and_is_deterministic(hand, poses):
    q = poses(hand, 4, seed=52)
    s = hand.surface_points(q)
    assert s.points.shape == s.normals.shape == (4, len(s.body), 3)
    for i in range(4):
        np.testing.assert_allclose(hand.surface_points(q[i]).points[0], s.points[i], atol=1e-15)
    np.testing.assert_array_equal(hand.surface_points(q).points, s.points)


def test_bad_spacing(barrett):
    for bad in (0.0, -1.0, 1e-5, float("nan")):
        with pytest.raises(ValueError, match="spacing"):
            barrett.surface_points(barrett.zero_pose, spacing=bad)


def _random_poses(n: int, seed: int) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=seed).as_matrix()
    T[:, :3, 3] = rng.normal(0.0, 0.05, (n, 3))
    return T


def test_lowest_point_bounds_the_surface_and_converges(hand, poses):
    """The support points' lowest point is never above any surface sample, and fine samples
    come within the rim polygon's 2 % of a radius (cylinders) or 0.4 mm (a 0.7 mm spacing)."""
    q, T = poses(hand, 12, seed=3), _random_poses(12, 3)
    low = hand.lowest_points(q, T)
    fine = hand.surface_points(q, 0.0007).points
    z = (np.einsum("bij,bpj->bpi", T[:, :3, :3], fine) + T[:, None, :3, 3])[..., 2].min(axis=1)
    assert np.all(z >= low - 1e-12)
    geoms = hand.collision_geoms
    cylinders = hand.model.geom_type[geoms] == G.mjGEOM_CYLINDER
    rim = 0.021 * hand.model.geom_size[geoms][cylinders, 0].max() if cylinders.any() else 0.0
    slack = 0.0004 + rim
    assert np.all(z - low <= slack)
    coarse = hand.surface_points(q, 0.015).points
    zc = (np.einsum("bij,bpj->bpi", T[:, :3, :3], coarse) + T[:, None, :3, 3])[..., 2].min(axis=1)
    assert np.max(zc - low) > 0.003  # what sampled points miss at the synthesis' link spacing


def test_lowest_point_along_any_direction_is_a_plane_shift(allegro, poses):
    """Along ``up`` the lowest height moves with the palm's offset along it, and a box's corner
    is the extreme: a hand translated by d is exactly d lower."""
    q, T = poses(allegro, 3, seed=5), _random_poses(3, 5)
    up = np.array([1.0, 2.0, 2.0]) / 3.0
    base = allegro.lowest_points(q, T, up=up)
    T2 = T.copy()
    T2[:, :3, 3] -= 0.01 * up
    np.testing.assert_allclose(allegro.lowest_points(q, T2, up=up), base - 0.01, atol=1e-12)


def test_lowest_point_bad_input(allegro):
    with pytest.raises(ValueError, match="hand2obj"):
        allegro.lowest_points(allegro.zero_pose, np.eye(3))
    with pytest.raises(ValueError, match="up"):
        allegro.lowest_points(allegro.zero_pose, np.eye(4), up=(0.0, 0.0, 2.0))
    with pytest.raises(ValueError, match="q must"):
        allegro.lowest_points(np.zeros(3), np.eye(4))
