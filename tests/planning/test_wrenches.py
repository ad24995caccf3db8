import numpy as np
import pytest

from gpgrasp.planning.wrenches import (
    contact_centre_distance,
    epsilon_quality,
    form_closure,
    friction_cone_edges,
    max_margin,
    narrowed_mu,
    primitive_wrenches,
    rotate_min,
    tangent_basis,
)


def _sphere_contacts(angles_deg, z=0.0):
    a = np.radians(angles_deg)
    p = np.column_stack([np.cos(a), np.sin(a), np.full(len(a), z)])
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    return p, p.copy()  # on the unit sphere the outward normal is the point itself


def test_cone_edges_make_the_friction_angle():
    n = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    F = friction_cone_edges(n, mu=0.8, m=8)
    for i in range(2):
        normal_part = -(F[i] @ n[i])
        tangential = np.linalg.norm(F[i] + normal_part[:, None] * n[i], axis=1)
        np.testing.assert_allclose(normal_part, 1.0)
        np.testing.assert_allclose(tangential / normal_part, 0.8)


def test_tangent_bases_are_orthonormal_and_smooth(rng):
    n = rng.normal(size=(50, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    for t1, t2 in [tangent_basis(n), tangent_basis(n, reference=np.tile([0.0, 0.0, 1.0], (50, 1)))]:
        np.testing.assert_allclose(np.einsum("ij,ij->i", t1, n), 0, atol=1e-12)
        np.testing.assert_allclose(np.einsum("ij,ij->i", t2, n), 0, atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(t1, axis=1), 1)
        np.testing.assert_allclose(np.cross(t1, t2), n, atol=1e-12)
    a = np.tile([0.0, 0.0, 1.0], (2, 1))
    np.testing.assert_allclose(rotate_min(a, a, np.eye(3)[:2]), np.eye(3)[:2])  # identity at n = a


def test_three_contacts_at_120_degrees_are_in_form_closure():
    p, n = _sphere_contacts([0, 120, 240])
    W = primitive_wrenches(p, n, mu=0.8, m=8)
    test = form_closure(W)
    assert test.closure and test.margin > 0 and test.rank == 6
    assert epsilon_quality(W) > 0.01


def test_contacts_on_one_cap_are_not_in_form_closure():
    p = np.array([[0.1, 0.0, 1.0], [-0.05, 0.09, 1.0], [-0.05, -0.09, 1.0]])
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    n = np.tile([0.0, 0.0, 1.0], (3, 1))  # all facing the same way
    W = primitive_wrenches(p, n, mu=0.8, m=8)
    assert not form_closure(W).closure
    assert epsilon_quality(W) == 0.0


def test_two_antipodal_contacts_cannot_resist_torque_about_their_axis():
    """By hand: every primitive wrench of contacts at +-x has zero torque about x, so the hull is
    flat in 6-D: no form closure and epsilon 0."""
    p, n = _sphere_contacts([0, 180])
    W = primitive_wrenches(p, n, mu=0.8, m=8)
    np.testing.assert_allclose(W[:, 3], 0.0, atol=1e-12)
    assert not form_closure(W).closure
    assert epsilon_quality(W) == 0.0


def test_epsilon_of_a_planar_antipodal_grasp_matches_the_hand_computation():
    """A disc of radius r held at (+-r, 0) with two-edge cones, torques over r: the four wrenches
    (fx, fy, tau) are (-1, +-mu, +-mu) and (1, +-mu, -+mu), a tetrahedron whose faces all lie at
    distance mu / sqrt(mu^2 + 2) from the origin."""
    mu = 0.8
    W = np.array([[-1, mu, mu], [-1, -mu, -mu], [1, mu, -mu], [1, -mu, mu]], dtype=float)
    assert form_closure(W).closure
    assert epsilon_quality(W) == pytest.approx(mu / np.sqrt(mu**2 + 2.0))


def test_quality_is_the_distance_of_the_contact_centre():
    assert contact_centre_distance(np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 0.3, 0]])) == pytest.approx(0.1)


def test_bad_mechanics_input():
    with pytest.raises(ValueError, match="mu"):
        friction_cone_edges(np.array([[0, 0, 1.0]]), mu=-1)
    with pytest.raises(ValueError, match="non-zero"):
        primitive_wrenches(np.zeros((1, 3)), np.zeros((1, 3)))


# ------------------------------------------------------------------ narrowed cones
def _rotate(v: np.ndarray, axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rodrigues rotation of rows ``v`` about unit rows ``axis`` by ``angle`` (radians)."""
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    return v * c + np.cross(axis, v) * s + axis * np.einsum("ij,ij->i", axis, v)[:, None] * (1 - c)


def _perturbed(n: np.ndarray, max_angle: float, rng) -> np.ndarray:
    """Each unit row of ``n`` tilted by a random angle up to ``max_angle`` about a random tangent axis."""
    t1, t2 = tangent_basis(n)
    phi = rng.uniform(0, 2 * np.pi, len(n))
    axis = np.cos(phi)[:, None] * t1 + np.sin(phi)[:, None] * t2
    return _rotate(n, axis, rng.uniform(0, max_angle, len(n)))


def _inside_pyramid(
    f: np.ndarray, n: np.ndarray, t1, t2, mu: float, m: int, tol: float = 1e-12
) -> np.ndarray:
    """Whether each row of ``f`` (K, 3) lies in the m-edge cone of coefficient mu about ``n`` (K, 3)."""
    a = -np.einsum("ij,ij->i", f, n)
    uv = np.stack([np.einsum("ij,ij->i", f, t1), np.einsum("ij,ij->i", f, t2)], axis=1) / a[:, None]
    side = 2 * np.pi * np.arange(m) / m + np.pi / m  # outward normals of the m-gon's sides
    reach = uv @ np.stack([np.cos(side), np.sin(side)])  # (K, m)
    return (a > 0) & (reach <= mu * np.cos(np.pi / m) + tol).all(axis=1)


def test_narrowed_mu_is_the_inscribed_cone_less_the_margin():
    mu, m = 0.8, 8
    assert narrowed_mu(mu, 0.0, m) == mu  # margin 0: the paper's cones
    assert max_margin(mu, m) == pytest.approx(np.arctan(mu * np.cos(np.pi / m)))
    d = np.radians([1.0, 5.0, 10.0, 30.0])
    eff = narrowed_mu(mu, d, m)
    np.testing.assert_allclose(np.arctan(eff) + d, np.arctan(0.8 * np.cos(np.pi / 8)), rtol=1e-12)
    assert np.all(np.diff(eff) < 0) and eff.shape == (4,)
    assert narrowed_mu(mu, np.radians(10.0), m) == pytest.approx(
        np.tan(np.arctan(0.8 * np.cos(np.pi / 8)) - np.pi / 18)
    )
    assert narrowed_mu(1.0, np.radians(5.0), 4) == pytest.approx(
        np.tan(np.arctan(np.sqrt(0.5)) - np.radians(5.0))
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_narrowed_edges_lie_in_every_true_cone_within_the_margin(seed):
    rng = np.random.default_rng(seed)
    mu, m, K = 0.8, 8, 400
    for delta in np.radians([2.0, 10.0, 25.0]):
        n_model = rng.normal(size=(K, 3))
        n_model /= np.linalg.norm(n_model, axis=1, keepdims=True)
        F = friction_cone_edges(n_model, narrowed_mu(mu, delta, m), m)  # (K, m, 3), the model's basis
        n_true = _perturbed(n_model, delta, rng)
        assert (
            np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", n_true, n_model), -1, 1))).max()
            <= np.degrees(delta) + 1e-9
        )
        # the true cone's tangent basis twisted at random
        t1, t2 = tangent_basis(n_true)
        twist = rng.uniform(0, 2 * np.pi, K)
        t1, t2 = _rotate(t1, n_true, twist), _rotate(t2, n_true, twist)
        rep = lambda a: np.repeat(a, m, axis=0)  # noqa: E731
        inside = _inside_pyramid(F.reshape(-1, 3), rep(n_true), rep(t1), rep(t2), mu, m)
        assert inside.all(), np.degrees(delta)


def test_a_wider_cone_than_narrowed_mu_leaves_some_true_cone():
    """The worst case: the true normal tilted by the margin away from a narrowed edge that points
    at the middle of one of the true cone's sides. narrowed_mu's edge touches that side; 1 % more
    friction crosses it, and so does the circular-cone formula tan(atan(mu) - delta)."""
    mu, m, delta = 0.8, 8, np.radians(10.0)
    z, x, y = np.eye(3)
    for mu_eff, inside in [
        (narrowed_mu(mu, delta, m), True),
        (1.01 * narrowed_mu(mu, delta, m), False),
        (np.tan(np.arctan(mu) - delta), False),
    ]:
        f = -z + mu_eff * x  # an edge of the narrowed cone about z
        # the edge's push direction -f leans to -x: tilt the true normal by delta towards +x
        n = _rotate(z[None], y[None], np.array([delta]))
        t1 = _rotate(x[None], y[None], np.array([delta]))
        t2 = np.cross(n, t1)
        t1, t2 = _rotate(t1, n, np.array([np.pi / m])), _rotate(t2, n, np.array([np.pi / m]))
        assert _inside_pyramid(f[None], n, t1, t2, mu, m, tol=1e-9)[0] == inside, mu_eff


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_closure_with_narrowed_cones_survives_any_normal_error_within_the_margin(seed):
    rng = np.random.default_rng(seed)
    mu, m, delta = 0.8, 8, np.radians(12.0)
    robust = 0
    for _ in range(150):
        p = rng.normal(size=(3, 3))
        p /= np.linalg.norm(p, axis=1, keepdims=True)
        n = p.copy()  # the unit sphere: outward normal = point
        if not form_closure(primitive_wrenches(p, n, narrowed_mu(mu, delta, m), m)).closure:
            continue
        robust += 1
        for _ in range(5):
            assert form_closure(primitive_wrenches(p, _perturbed(n, delta, rng), mu, m)).closure
    assert robust >= 10  # the test saw enough grasps


def test_per_contact_mu_equals_one_by_one(rng):
    p = rng.normal(size=(3, 3))
    n = p / np.linalg.norm(p, axis=1, keepdims=True)
    mus = np.array([0.3, 0.5, 0.8])
    F = friction_cone_edges(n, mus, 8)
    for i in range(3):
        np.testing.assert_allclose(F[i], friction_cone_edges(n[i : i + 1], mus[i], 8)[0])


@pytest.mark.parametrize("bad", [-0.01, np.nan, np.inf, np.radians(36.47), 1.0])
def test_bad_margins_are_value_errors_naming_them(bad):
    with pytest.raises(ValueError, match="margin"):
        narrowed_mu(0.8, bad, 8)
    with pytest.raises(ValueError, match="--normal-margin"):
        narrowed_mu(0.8, np.array([0.1, bad]), 8, name="--normal-margin")
    with pytest.raises(ValueError, match="mu must be a number or one per contact"):
        friction_cone_edges(np.eye(3), np.array([0.8, 0.8]), 8)
