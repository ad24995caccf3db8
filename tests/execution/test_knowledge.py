"""What the robot knows: the desired forces and targets come from the GP and the assumed mass,
never from the simulated object's true mass."""

import numpy as np
import pytest

from gpgrasp.execution import TrialSettings
from gpgrasp.execution.knowledge import DENSITY_PRIOR_KG_M3, estimate_mass_kg, mass_from_model
from gpgrasp.execution.trial import Trial, get_scene
from gpgrasp.objects import load_object
from gpgrasp.sensing import sample_surface
from gpgrasp.shape.gpis import GPIS


def _planned(grasp, cfg, settings, seed=3):
    trial = Trial(
        get_scene("allegro", "cylinder", settings), grasp, cfg, "uncertainty", seed, 0, settings, False
    )
    trial.perturb()
    trial.plan()
    return trial


def test_the_controller_inputs_do_not_change_with_the_true_mass(allegro_grasp):
    grasp, cfg = allegro_grasp
    light = TrialSettings(mass_kg=0.1, nominal_mass_kg=0.4)
    heavy = TrialSettings(mass_kg=1.5, nominal_mass_kg=0.4)
    a, b = _planned(grasp, cfg, light), _planned(grasp, cfg, heavy)
    assert a.scene.mass_kg == pytest.approx(0.1) and b.scene.mass_kg == pytest.approx(
        1.5
    )  # the physics differs
    np.testing.assert_array_equal(a.forces.f_d, b.forces.f_d)
    for key, value in a.targets.to_dict().items():
        np.testing.assert_array_equal(value, b.targets.to_dict()[key], err_msg=key)
    np.testing.assert_array_equal(a.q_open, b.q_open)
    # and they do change with the mass the robot assumes (the test can fail)
    c = _planned(grasp, cfg, TrialSettings(mass_kg=0.1, nominal_mass_kg=1.2))
    assert c.forces.f_d.max() > a.forces.f_d.max() * 1.5


def test_without_a_mass_the_prior_is_assumed_with_the_wider_uncertainty(allegro_grasp):
    grasp, cfg = allegro_grasp
    s = TrialSettings()
    assert s.robot_mass() == (s.prior_mass_kg, s.estimated_mass_rel_sigma, "prior")
    given = s.knowing(mass_kg=0.25)
    assert given.robot_mass() == (0.25, s.mass_rel_sigma, "given")
    t = _planned(grasp, cfg, s)
    assert t.forces.mass_kg == s.prior_mass_kg and t.forces.mass_rel_sigma == s.estimated_mass_rel_sigma
    with pytest.raises(ValueError, match="mass_kg"):
        s.knowing(mass_kg=-1.0)
    with pytest.raises(ValueError, match="nominal_mass_source"):
        TrialSettings(nominal_mass_source="weighed")


def test_the_mass_estimate_is_the_gp_volume_times_the_density_prior(tmp_path):
    mesh = load_object("cylinder").mesh
    cloud = sample_surface(mesh, 300, np.random.default_rng(0))
    gp = GPIS().fit(cloud.points, cloud.normals)
    m = estimate_mass_kg(gp)
    # a GP of the whole cylinder encloses its volume within 25 %
    assert abs(m / (DENSITY_PRIOR_KG_M3 * mesh.volume) - 1.0) < 0.25
    s = TrialSettings().knowing(gp=gp)
    assert s.robot_mass() == (pytest.approx(m), s.estimated_mass_rel_sigma, "estimated")
    gp.save(tmp_path / "model.npz")
    est, note = mass_from_model("model.npz", relative_to=tmp_path / "CONFIGS.json")
    assert est == pytest.approx(m) and "GP volume" in note
    est, note = mass_from_model("absent.npz", relative_to=tmp_path / "CONFIGS.json")
    assert est is None and "not found" in note


def test_forces_beyond_what_the_fingers_can_push_give_the_fallback(allegro_grasp):
    """Eq. (28)'s distribution for a 0.4 kg cylinder stays within the Allegro's fingertip force
    limits and is used; for 4 kg it asks more than the 0.7 N m servos push at the configured joints,
    and the trial falls back to the friction-only forces, saying why (off: eq. 28's forces)."""
    grasp, cfg = allegro_grasp
    light = _planned(grasp, cfg, TrialSettings(nominal_mass_kg=0.4))
    assert light.force_fallback is None
    R_oh = cfg.hand2obj[:3, :3].T
    limits = light.hand.fingertip_force_limits(cfg.joints, cfg.fingers, -(grasp.normals @ R_oh.T))
    assert np.all(light.forces.f_d <= limits) and np.all(limits < 20.0)
    heavy = _planned(grasp, cfg, TrialSettings(nominal_mass_kg=4.0))
    assert heavy.force_fallback.startswith("friction-only desired forces: eq. (28) asks")
    assert "its actuators push at the configured joints" in heavy.force_fallback
    raw = _planned(grasp, cfg, TrialSettings(nominal_mass_kg=4.0, respect_force_limits=False))
    assert raw.force_fallback is None and raw.forces.f_d.max() > limits.max()


def test_the_distribution_asked_at_the_assumed_friction_then_the_planners_within_the_limits():
    """Three contacts round the equator of a 5 cm ball (the GP's centre at its centre, gravity
    along -z): held at the assumed mu 0.5 where the limits allow; with limits below that
    distribution's largest force but above mu 0.8's (whose forces are smaller), at the planner's
    0.8 with the reason; with limits below both, none; limits off, the first."""
    from gpgrasp.execution.controller import ForceMargins, force_distribution
    from gpgrasp.execution.knowledge import held_distribution, robot_distribution

    a = np.radians([0.0, 120.0, 240.0])
    normals = np.column_stack([np.cos(a), np.sin(a), np.zeros(3)])
    contacts = 0.05 * normals
    s = TrialSettings(nominal_mass_kg=0.3)
    kw = dict(planner_mu=0.8, com_m=np.zeros(3), fingers=("thumb", "index", "middle"))

    def direct(mu):
        return force_distribution(
            contacts, normals, mass_kg=0.3, mu=mu, com_m=np.zeros(3), mass_rel_sigma=s.mass_rel_sigma,
            mu_rel_sigma=s.mu_rel_sigma, margins=ForceMargins(safety=s.safety, f_min_n=s.f_min_n),
        ).f_d  # fmt: skip

    f05, f08 = direct(0.5), direct(0.8)
    assert f08.max() < f05.max()  # more friction, less squeeze
    # the robot's own distribution (the trials' touching fingers ask it too) is the direct one
    np.testing.assert_allclose(robot_distribution(contacts, normals, s, mu=0.5, com_m=np.zeros(3)).f_d, f05)
    with pytest.raises(ValueError):  # two pads 120 degrees apart cannot balance each other
        robot_distribution(contacts[:2], normals[:2], s, mu=0.5, com_m=np.zeros(3))
    f, why = held_distribution(contacts, normals, s, limits=np.full(3, 50.0), **kw)
    assert why is None and f.mu == 0.5
    np.testing.assert_allclose(f.f_d, f05)
    between = np.full(3, 0.5 * (f05.max() + f08.max()))
    f, why = held_distribution(contacts, normals, s, limits=between, **kw)
    assert f.mu == 0.8 and why.startswith("eq. (28) at the planner's mu 0.8: eq. (28) asks")
    np.testing.assert_allclose(f.f_d, f08)
    f, why = held_distribution(contacts, normals, s, limits=np.full(3, 0.5 * f08.max()), **kw)
    assert f is None and "its actuators push" in why
    off = TrialSettings(nominal_mass_kg=0.3, respect_force_limits=False)
    f, why = held_distribution(contacts, normals, off, limits=np.full(3, 1e-3), **kw)
    assert why is None and f.mu == 0.5
    equal = TrialSettings(nominal_mass_kg=0.3, fallback_forces="equal")  # no second friction
    f, why = held_distribution(contacts, normals, equal, limits=between, **kw)
    assert f is None and any(name in why for name in kw["fingers"]), why


def test_fingertip_force_limits_saturate_one_servo():
    """At the limit along u, tau = J^T f puts exactly one joint at its torque limit, none beyond."""
    from gpgrasp.hands import Hand

    for name in ("allegro", "barrett"):
        hand = Hand.load(name)
        lo, hi = hand.joint_limits.T
        rng = np.random.default_rng(4)
        for q in lo + (hi - lo) * rng.uniform(0.2, 0.8, (3, hand.dof)):
            U = rng.normal(size=(len(hand.contact_fingers), 3))
            U /= np.linalg.norm(U, axis=1, keepdims=True)
            F = hand.fingertip_force_limits(q, hand.contact_fingers, U)
            for i, f in enumerate(hand.contact_fingers):
                tau = hand.jacobian(q, f)[0].T @ (F[i] * U[i])
                assert np.max(np.abs(tau) / hand.joint_torque_limits) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="directions"):
        hand.fingertip_force_limits(q, hand.contact_fingers, U[:1])


def test_servo_stiffness_is_the_torque_per_radian_of_target_offset():
    """MuJoCo's actuator torque on each actuated joint rises by servo_stiffness per radian its
    servo target leads the joint (velocities zero, the servos' damping idle)."""
    import mujoco

    from gpgrasp.hands import Hand

    for name in ("allegro", "barrett"):
        hand = Hand.load(name)
        m = hand.model
        d = mujoco.MjData(m)
        lo, hi = hand.joint_limits.T
        q0 = lo + 0.5 * (hi - lo)
        qf = hand.full_joints(q0)[0]
        for j, n in enumerate(hand.full_joint_names):
            d.qpos[m.jnt_qposadr[m.joint(n).id]] = qf[j]
        k_expected = hand.servo_stiffness
        assert np.isfinite(k_expected).all() and (k_expected > 0).all()
        for k, jname in enumerate(hand.joint_names):
            step = np.zeros(hand.dof)
            step[k] = 0.01
            d.ctrl[:] = hand.actuator_targets(q0 + step)[0]
            mujoco.mj_forward(m, d)
            tau = d.qfrc_actuator[m.jnt_dofadr[m.joint(jname).id]]
            assert tau / 0.01 == pytest.approx(k_expected[k], rel=1e-6), (name, jname)
