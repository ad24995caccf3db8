"""Touch, learn, re-grasp (issue 14): the loop's record, `--touch 0` unchanged, bad input."""

import copy
import json
from dataclasses import replace

import numpy as np
import pytest

from cylinder_grasps import cylinder_grasp
from gpgrasp.cli import main
from gpgrasp.execution import TrialSettings
from gpgrasp.experiments.pipeline import Pipeline
from gpgrasp.experiments.regrasp import RegraspOptions, regrasp

SHIFT_M = np.array([0.01, 0.0, 0.0])  # the model 1 cm off along the thumb's push: the thumb is late
SEEDS = (0, 1, 2)
CHAIN_SEEDS = (0, 1, 2, 3, 4, 5)


@pytest.fixture(scope="module")
def shifted(allegro):
    """The cylinder's GP from a partial view of the mesh moved 1 cm, and the hand-made grasp planned
    on it (thumb opposite index and middle at +-40 degrees), configured on the moved mesh."""
    from gpgrasp.ik import configure_grasps
    from gpgrasp.ik.collision import SignedDistanceGrid
    from gpgrasp.objects import load_object
    from gpgrasp.shape.gpis import GPIS
    from gpgrasp.shape.modeling import ViewSpec, model_from_mesh

    mesh = load_object("cylinder").mesh.copy()
    mesh.apply_translation(SHIFT_M)
    rng = np.random.default_rng(0)
    gp = model_from_mesh(mesh, ViewSpec(), points=1000, gp=GPIS(), rng=rng, evaluate=False).gp
    g = cylinder_grasp([180.0, 40.0, -40.0])
    P = g.contacts_m + SHIFT_M
    g = replace(
        g,
        contacts_m=P,
        contacts_n=gp.to_normalized(P),
        variances=gp.predict(P).cov,
        gp_scale_m=float(gp.scale_),
        gp_centre_m=gp.center_.copy(),
    )
    (r,) = configure_grasps([g], allegro, signed_distance=SignedDistanceGrid.from_mesh(mesh), table_z_obj=0.0)
    assert r.best is not None
    return gp, g, r.best


@pytest.fixture(scope="module")
def chains(shifted):
    gp, g, cfg = shifted
    # the hand-frame gain axes (the literal reading of eq. 28): their force term moves the late
    # thumb sideways, so the 1 cm shift is a miss; with the contact axes (the default) the thumb
    # reaches the surface along its push direction and the first attempts hold; so does it with
    # the approach floor (ControllerParams.approach_speed, on by default since 2026-12-25: the
    # thumb touched within 15 mm of its plan and 1 of 3 seeds re-grasped), off here
    settings = TrialSettings(disturbance=False).with_overrides(
        ["controller.gain_axes=hand", "controller.approach_speed=null"]
    )
    # the late thumb's touch lies far from its plan: the robot re-grasps on it even where the first
    # attempt holds (keep_held and felt_weight off; with either, the wrist or the pads feel those
    # attempts hold, they are kept and nothing is re-grasped)
    opts = RegraspOptions(keep_held=False, felt_weight=None)
    return [
        regrasp(
            gp, "allegro", "cylinder", (0, g, cfg), controller="uncertainty", seed=s, settings=settings,
            options=opts,
        )
        for s in CHAIN_SEEDS
    ]  # fmt: skip


@pytest.mark.slow
def test_a_regrasp_after_a_miss_touches_and_updates_the_model(shifted, chains):
    gp = shifted[0]
    n0 = gp.n_train
    regrasped = [c for c in chains if len(c.rounds) > 1]
    assert len(regrasped) >= 2, [c.rounds[0]["regrasp_reason"] for c in chains]  # the model is wrong
    for c in regrasped:
        first = c.rounds[0]
        assert first["regrasp_reason"] and first["touches"], first
        # a lifted attempt felt its pads' contacts move during the hold (None: that pad touched
        # nothing), one that did not lift has none
        assert len(first["hold_drift_m"]) in (0, 3)
        assert first["update"]["error"] is None and first["update"]["surface"] >= 1
        assert first["round_seconds"] > 0 and first["replanned_from"]
        # the re-planned grasp's least-known contact was touched before it ran (probe_replanned)
        probes = first["probes"]
        assert len(probes["touches"]) == 1 and probes["update"]["error"] is None, probes
        spent = sum(len(r["touches"]) for r in c.rounds[:-1]) + sum(
            len(r["probes"]["touches"]) for r in c.rounds[:-1]
        )
        assert c.touches_spent == spent
        assert max(probes["variance_after"]) < max(probes["variance_before"])  # where it touched
        final = c.rounds[-1]
        assert np.mean(final["variance_final_after"]) < np.mean(final["variance_final_prior"])
        # the touched contacts' variance fell; the caller's model is left as it was
        assert np.mean(first["variance_after"]) < np.mean(first["variance_before"])
        assert c.gp.n_train > n0 == gp.n_train
        json.dumps(c.to_dict())  # serializable into trials.json
    assert all(c.single_shot is not None for c in chains)
    felt = [v for c in regrasped for v in c.rounds[0]["hold_drift_m"] if v is not None]
    assert felt and all(0.0 <= v < 0.1 for v in felt)


@pytest.mark.slow
def test_a_regrasp_after_a_miss_lifts_in_at_least_4_of_6_seeds(chains):
    # met with the synthesis' robust cones (normal_margin_deg 3, 2026-12-21): 2 of 3 with the
    # lock's mujoco 4.1.0, 3 of 3 with 4.2.0; without them 0 of 3 with 4.1.0 (the re-planned
    # grasps slipped or missed again). Met again with contacts 3.5 cm apart and the exact table,
    # the chains on the hand-frame axes, with both mujoco 4.1.0 and 4.2.0 (the contact axes and
    # a touch 8 mm off counting as far: 1 of 3 with 4.2.0). On an AMD EPYC (2026-12-25) the same
    # code lifted in 2 of seeds 0-5 (the re-plans on the model folded around the touches, up to
    # 1 cm outside the true surface); with the touches' offset applied first (locate_sigma_m,
    # locate_min_m, on by default since) in 5 of 6: one seed of margin here
    assert sum(c.success for c in chains) >= 4, [(c.single_shot, c.success) for c in chains]
    moved = [c.rounds[0]["update"]["offset"] for c in chains if len(c.rounds) > 1]
    # the first attempt's touches say the model stands about 1 cm off: the model is moved
    assert moved and all(o["applied"] and 0.005 < np.linalg.norm(o["offset_m"]) < 0.02 for o in moved)


def test_an_offset_shorter_than_locate_min_m_is_recorded_not_applied():
    from gpgrasp.execution.touch import TouchObservation
    from gpgrasp.experiments.regrasp import _update
    from gpgrasp.objects import load_object
    from gpgrasp.shape.gpis import GPIS
    from gpgrasp.shape.modeling import ViewSpec, model_from_mesh

    mesh = load_object("cylinder").mesh
    rng = np.random.default_rng(0)
    gp = model_from_mesh(mesh, ViewSpec(), points=400, gp=GPIS(), rng=rng, evaluate=False).gp
    P = np.array([[-0.039, 0.0, 0.06], [0.0, -0.039, 0.05]])  # 4 mm outside the radius-35 mm side
    n = P * [1.0, 1.0, 0.0]
    n /= np.linalg.norm(n, axis=1, keepdims=True)  # the side's outward normals
    touches = [
        TouchObservation(finger=f, kind="contact", points_m=p[None], normals=k[None], t_s=1.0, force_n=0.5)
        for f, p, k in zip(("thumb", "index"), P, n, strict=True)
    ]
    for min_m, applied in ((0.02, False), (0.0, True)):
        moved = copy.deepcopy(gp)
        out = _update(moved, touches, RegraspOptions(locate_sigma_m=0.01, locate_min_m=min_m))
        assert out["error"] is None and out["offset"]["applied"] is applied, out
        assert np.linalg.norm(out["offset"]["offset_m"]) > 0.001, out
        centre_moved = not np.allclose(moved.center_, gp.center_)
        assert centre_moved is applied
        assert moved.n_train == gp.n_train + 2


@pytest.mark.slow
def test_the_first_attempts_touches_locate_the_shifted_model(shifted):
    """With the default controller the late thumb reaches the surface and the grasp holds; its
    touches say where the object is: the model's 1 cm offset and the trial's own pose draw (which
    the robot does not know) are found back, the vertical that the horizontal pushes do not see
    stays at the prior, and the touches end near the moved surface."""
    from gpgrasp.experiments.regrasp import _update

    gp, g, cfg = shifted
    opts = RegraspOptions(locate_sigma_m=0.01)
    once = dict(settings=TrialSettings(disturbance=False), options=replace(opts, rounds=0))
    for s in SEEDS:
        chain = regrasp(gp, "allegro", "cylinder", (0, g, cfg), controller="uncertainty", seed=s, **once)
        touches = chain.rounds[0]["touches"]
        assert [t["kind"] for t in touches] == ["contact"] * 3, touches
        moved = copy.deepcopy(gp)
        found = _update(moved, touches, opts)["offset"]
        dx, dy, dz = found["offset_m"]
        world = chain.rounds[0]["perturbation"]  # the object's true offset from the nominal pose
        # within 4 mm of it (the yaw, +-5 degrees, is not estimated: up to 4.4 mm at the contacts)
        true_dx, true_dy = world["dx_m"] - SHIFT_M[0], world["dy_m"]
        assert abs(dx - true_dx) < 0.004 and abs(dy - true_dy) < 0.004, (found, world)
        assert found["std_m"][2] > 0.9 * opts.locate_sigma_m and abs(dz) < 0.002, found
        assert found["rms_after_m"] < 0.5 * found["rms_before_m"], found
        assert moved.n_train == gp.n_train + 3


def test_the_robots_own_judgement_of_an_attempt_and_keep_held():
    """regrasp_reason in its order (closing failed, miss, far touch, slip on lift), from what the
    robot senses; with keep_held a grasp with enough pads pressing after the hold is kept."""
    from types import SimpleNamespace as NS

    from gpgrasp.experiments.regrasp import REGRASP_KINDS, regrasp_judgement, regrasp_reason

    grasp = NS(contacts_m=np.array([[0.05, 0.0, 0.05], [-0.05, 0.02, 0.05], [-0.05, -0.02, 0.05]]))
    fingers = ("thumb", "index", "middle")
    s = TrialSettings()
    touch = lambda f, p, kind="surface": NS(finger=f, kind=kind, points_m=np.array([p]))  # noqa: E731
    on = [touch(f, p) for f, p in zip(fingers, grasp.contacts_m, strict=True)]
    far = [touch("thumb", grasp.contacts_m[0] + [0.02, 0.0, 0.0]), *on[1:]]
    miss = [on[0], on[1], touch("middle", grasp.contacts_m[2], "free")]

    def why(lifted, touches, hold, keep=False, drift=(), slip=None):
        res = NS(lifted=lifted, reason="missed", touches=touches, hold_forces_n=hold, hold_drift_m=drift)
        return regrasp_reason(res, grasp, fingers, s, 0.015, keep, slip)

    pressing, two, one = [1.0, 1.0, 1.0], [1.0, 1.0, 0.0], [1.0, 0.0, 0.0]
    assert why(False, on, pressing).startswith("closing failed")
    assert why(True, miss, two).startswith("finger missed: middle")
    assert why(True, far, pressing).startswith("touch 20 mm from the planned contact (thumb)")
    assert why(True, on, one).startswith("slip on lift: 1 pad(s)")
    assert why(True, on, pressing) is None
    # keep_held: a grasp that holds is kept; one that failed or slipped is not
    assert why(True, miss, two, keep=True) is None and why(True, far, pressing, keep=True) is None
    assert why(True, miss, one, keep=True).startswith("finger missed")
    assert why(False, on, pressing, keep=True).startswith("closing failed")
    # slip_m: a pad's contact that moved in the hand during the hold, even where the grasp held
    drift = (0.002, float("nan"), 0.012)
    assert why(True, on, pressing, keep=True, drift=drift) is None  # off
    assert why(True, on, pressing, keep=True, drift=drift, slip=0.01) == (
        "slip in the hand: the middle's contact moved 12 mm"
    )
    assert why(True, on, pressing, keep=True, drift=drift, slip=0.015) is None
    assert why(True, on, pressing, keep=True, drift=(), slip=0.01) is None  # no touch sensing
    # the judgement's kind beside its text: what the loop decides on
    res = lambda lifted, touches, hold, drift=(): NS(  # noqa: E731
        lifted=lifted, reason="missed", touches=touches, hold_forces_n=hold, hold_drift_m=drift
    )
    cases = {
        "closing failed": (res(False, on, pressing), None),
        "finger missed": (res(True, miss, two), None),
        "touch far from plan": (res(True, far, pressing), None),
        "slip on lift": (res(True, on, one), None),
        "slip in the hand": (res(True, on, pressing, drift), 0.01),
    }
    for kind, (r, slip) in cases.items():
        judged = regrasp_judgement(r, grasp, fingers, s, 0.015, bool(slip), slip)
        assert judged[0] == kind and judged[1] == regrasp_reason(
            r, grasp, fingers, s, 0.015, bool(slip), slip
        )
        assert kind in REGRASP_KINDS
    with pytest.raises(ValueError, match="slip_m"):
        RegraspOptions(slip_m=0.0)


def test_the_wrist_judges_a_lifted_grasp_with_felt_weight():
    """With felt_weight a lifted grasp is kept where the wrist carries that fraction of the
    weight the robot believes (and the floor), whatever the pads sensed, and is a slip on lift
    below it; a closing that failed is still that; off, the pads' count as before."""
    from types import SimpleNamespace as NS

    from gpgrasp.experiments.regrasp import WRIST_FLOOR_N, regrasp_reason

    grasp = NS(contacts_m=np.array([[0.05, 0.0, 0.05], [-0.05, 0.02, 0.05], [-0.05, -0.02, 0.05]]))
    fingers = ("thumb", "index", "middle")
    s = TrialSettings(nominal_mass_kg=0.4)  # the robot believes 0.4 kg: 3.92 N
    touch = lambda f, p, kind="surface": NS(finger=f, kind=kind, points_m=np.array([p]))  # noqa: E731
    miss = [
        touch("thumb", grasp.contacts_m[0]),
        touch("index", grasp.contacts_m[1]),
        touch("middle", grasp.contacts_m[2], "free"),
    ]
    one = [1.0, 0.0, 0.0]

    def why(lifted, load, felt=0.25, hold=one):
        res = NS(
            lifted=lifted, reason="x", touches=miss, hold_forces_n=hold, hold_drift_m=(), hold_load_n=load
        )
        return regrasp_reason(res, grasp, fingers, s, 0.015, True, None, felt)

    need = 0.25 * 0.4 * 9.81
    assert why(True, need + 0.01) is None  # one pad pressing and a miss, but the wrist carries it
    assert why(True, need - 0.01) == f"slip on lift: the wrist carries {need - 0.01:.2f} N of {need:.2f} N"
    assert why(False, None).startswith("closing failed")
    assert why(True, need + 0.01, felt=None).startswith("finger missed")  # off: the pads decide
    light = TrialSettings(nominal_mass_kg=0.05)  # a light belief: the floor decides
    res = NS(lifted=True, reason="x", touches=miss, hold_forces_n=one, hold_drift_m=(), hold_load_n=0.4)
    assert regrasp_reason(res, grasp, fingers, light, 0.015, True, None, 0.25).endswith(
        f"of {WRIST_FLOOR_N:.2f} N"
    )
    for bad in (0.0, 1.5, -0.1):
        with pytest.raises(ValueError, match="felt_weight"):
            RegraspOptions(felt_weight=bad)
    assert RegraspOptions(felt_weight=0.25).to_dict()["felt_weight"] == 0.25


def test_exploratory_touches_that_confirm_the_plan():
    """An exploration surprises the robot where a probe met nothing or touched farther than
    far_m from its point; with explore_confirmed the planned grasp is kept otherwise."""
    from types import SimpleNamespace as NS

    from gpgrasp.experiments.regrasp import _surprised

    P = np.array([[0.05, 0.0, 0.05], [-0.05, 0.02, 0.05]])
    near = [NS(kind="contact", points_m=(p + np.array([0.004, 0.0, 0.0]))[None]) for p in P]
    far = [near[0], NS(kind="contact", points_m=(P[1] + np.array([0.0, 0.0, 0.02]))[None])]
    free = [near[0], NS(kind="free", points_m=P[1][None])]
    assert not _surprised(near, P, 0.015)
    assert _surprised(far, P, 0.015) and _surprised(free, P, 0.015)
    assert RegraspOptions().to_dict()["explore_confirmed"] is RegraspOptions().explore_confirmed


def test_another_planned_grasp_only_where_the_model_was_not_shown_wrong():
    from gpgrasp.experiments.regrasp import _alternative

    others = ["b", "c"]
    for kind in ("slip on lift", "closing failed", "slip in the hand"):
        assert _alternative(others, kind) == ("b", ["c"])  # the grasp itself failed: the next one
    for kind in ("finger missed", "touch far from plan"):
        assert _alternative(others, kind) == (None, others)  # the model was wrong: correct the grasp
    assert _alternative([], "slip on lift") == (None, [])


def test_bad_rounds_are_a_value_error(tmp_path, capsys):
    with pytest.raises(ValueError, match="touch"):
        Pipeline(touch=-1)
    with pytest.raises(ValueError, match="explore"):
        Pipeline(explore=-2)
    with pytest.raises(ValueError, match="rounds"):
        RegraspOptions(rounds=-1)
    with pytest.raises(ValueError, match="far_m"):
        RegraspOptions(far_m=0.0)
    with pytest.raises(ValueError, match="sampled"):  # without the warm start nothing to re-plan from
        RegraspOptions(warm_start=False, sampled=0)
    with pytest.raises(ValueError, match="locate_sigma_m"):
        RegraspOptions(locate_sigma_m=0.0)
    with pytest.raises(ValueError, match="locate_min_m"):
        RegraspOptions(locate_min_m=-0.001)
    with pytest.raises(ValueError, match="probe_replanned"):
        RegraspOptions(probe_replanned=-1)
    out = tmp_path / "run"
    for flag in ("--touch", "--explore"):
        assert main(["run", "cylinder", "--quick", flag, "-1", "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert err == [f"gpgrasp: error: {flag} must be >= 0, got -1"]
    assert not out.exists() and not list(tmp_path.iterdir())


@pytest.mark.slow
def test_touch_0_is_the_run_without_touch_and_touch_1_adds_its_rounds(tmp_path):
    small = ["--quick", "--grasps", "1", "--trials", "2", "--controller", "uncertainty", "--workers", "1"]
    docs = {}
    for n in ("0", "1"):
        folder = tmp_path / f"touch{n}"
        assert main(["run", "cylinder", *small, "--touch", n, "--out", str(folder), "--json"]) == 0
        docs[n] = json.loads((folder / "trials.json").read_text())
    a, b = docs["0"], docs["1"]
    assert "touch" not in a
    touch = b.pop("touch")
    for d in (a, b):  # wall times aside, the run's own trials are the same
        d.pop("seconds")
        for row in d["results"]:
            row.pop("seconds_per_trial")
    assert a == b
    assert touch["options"]["rounds"] == 1 and len(touch["chains"]) == 2
    for chain in touch["chains"]:
        assert 1 <= len(chain["rounds"]) <= 2
        assert chain["rounds"][0]["touches"]  # the guarded first attempt touched something
    report = (tmp_path / "touch1" / "report.html").read_text()
    assert "Touch and re-grasp" in report
