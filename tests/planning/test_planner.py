import json

import numpy as np
import pytest

from gpgrasp.cli import main
from gpgrasp.objects import load_object
from gpgrasp.planning.nlp import GraspNLP
from gpgrasp.planning.planner import (
    KEEP_VIOLATION,
    NORMAL_MARGIN_DEG,
    NORMAL_THRESH_DEG,
    GraspCandidate,
    PlannerSettings,
    curvature_radius_m,
    facing_deg,
    plan_grasps,
)
from gpgrasp.planning.wrenches import form_closure, narrowed_mu, primitive_wrenches
from gpgrasp.shape.gpis import GPIS
from gpgrasp.shape.modeling import ViewSpec, model_from_mesh

PAPER_NLP = {"normal_thresh_deg": None, "w_min": 0.0}  # no cap on the normals' uncertainty


@pytest.fixture(scope="module")
def cylinder_gp():
    return model_from_mesh(
        load_object("cylinder").mesh, ViewSpec(view="partial"), rng=np.random.default_rng(0), evaluate=False
    ).gp


@pytest.fixture(scope="module")
def plan(cylinder_gp):
    """The paper's NLP, without the cap on the normals' uncertainty (tested below)."""
    return plan_grasps(
        cylinder_gp,
        PlannerSettings(starts=24, s_thresh=0.06, seed=3, normal_thresh_deg=None, w_min=0.0),
        workers=1,
    )


def test_kept_grasps_satisfy_every_constraint_on_the_model(cylinder_gp, plan):
    assert len(plan.grasps) >= 10
    gp = cylinder_gp
    d_min_n = 0.02 / gp.scale_
    for g in plan.grasps:
        pred = gp.predict(g.contacts_m)
        assert np.abs(pred.d).max() <= KEEP_VIOLATION  # eq. (10)
        assert pred.cov.max() <= g.s_thresh + KEEP_VIOLATION  # eq. (12)
        n = pred.w / np.linalg.norm(pred.w, axis=1, keepdims=True)
        assert np.einsum("ij,ij->i", n, g.normals).min() > 1 - 1e-9  # eq. (11)
        P = g.contacts_n
        assert min(np.linalg.norm(P[i] - P[j]) for i in range(3) for j in range(i + 1, 3)) >= d_min_n - 1e-4
        W = primitive_wrenches(P, g.normals, g.mu, 8)
        assert form_closure(W).closure  # eq. (13), with any tangent basis
        np.testing.assert_allclose(g.contacts_m, gp.to_metric(g.contacts_n))
        assert g.Q_cm == pytest.approx(np.linalg.norm(g.contacts_m.mean(0) - gp.center_) * 100)
        assert g.epsilon > 0


def test_cone_coefficients_balance_the_wrenches(cylinder_gp, plan):
    nlp = GraspNLP(cylinder_gp)
    for g in plan.grasps[:5]:
        assert g.phi.min() >= nlp.phi_min - 1e-9
        assert g.phi.sum() == pytest.approx(1.0, abs=1e-6)


def test_a_tighter_threshold_never_gives_larger_variances(cylinder_gp, plan):
    tight = plan_grasps(cylinder_gp, PlannerSettings(starts=24, s_thresh=0.01, seed=3), workers=1)
    assert tight.grasps
    assert tight.summary()["max_variance"] <= plan.summary()["max_variance"] + 1e-9
    assert tight.summary()["max_variance"] <= 0.01 + KEEP_VIOLATION


def test_a_threshold_below_the_smallest_variance_gives_no_grasps_and_a_reason(cylinder_gp):
    res = plan_grasps(cylinder_gp, PlannerSettings(starts=10, s_thresh=1e-6), workers=1)
    assert res.grasps == [] and "smallest surface variance" in res.reason


def test_same_seed_same_grasps_and_workers_do_not_matter(cylinder_gp, plan):
    again = plan_grasps(
        cylinder_gp, PlannerSettings(starts=24, s_thresh=0.06, seed=3, **PAPER_NLP), workers=1
    )
    assert [g.start for g in again.grasps] == [g.start for g in plan.grasps]
    for a, b in zip(again.grasps, plan.grasps, strict=True):
        np.testing.assert_allclose(a.contacts_m, b.contacts_m, atol=1e-9)
    from gpgrasp.planning import planner

    old = planner.PARALLEL_MIN_STARTS
    planner.PARALLEL_MIN_STARTS = 1
    try:
        par = plan_grasps(
            cylinder_gp, PlannerSettings(starts=24, s_thresh=0.06, seed=3, **PAPER_NLP), workers=2
        )
    finally:
        planner.PARALLEL_MIN_STARTS = old
    assert [g.start for g in par.grasps] == [g.start for g in plan.grasps]
    for a, b in zip(par.grasps, plan.grasps, strict=True):
        np.testing.assert_allclose(a.contacts_m, b.contacts_m, atol=1e-9)


def test_duplicates_are_removed(cylinder_gp, plan):
    dups = [r for r in plan.starts if r.duplicate_of is not None]
    assert len(plan.grasps) + len(dups) == sum(r.kept for r in plan.starts)
    for a in plan.grasps:
        for b in plan.grasps:
            if a is not b:
                assert np.abs(np.sort(a.contacts_m, axis=0) - np.sort(b.contacts_m, axis=0)).max() > 0


def test_four_contacts_on_the_cylinder(cylinder_gp):
    res = plan_grasps(cylinder_gp, PlannerSettings(starts=8, contacts=4, s_thresh=0.06), workers=1)
    assert res.grasps and res.grasps[0].contacts_m.shape == (4, 3)


def test_surface_initialisation(cylinder_gp):
    res = plan_grasps(cylinder_gp, PlannerSettings(starts=8, init="surface", s_thresh=0.06), workers=1)
    assert res.grasps


def test_candidate_json_round_trip(plan):
    g = plan.grasps[0]
    back = GraspCandidate.from_dict(json.loads(json.dumps(g.to_dict())))
    np.testing.assert_array_equal(back.contacts_m, g.contacts_m)
    assert back.Q_cm == g.Q_cm and back.status == g.status
    with pytest.raises(ValueError, match="not a grasp record"):
        GraspCandidate.from_dict({"contacts_m": [[0, 0, 0]]})


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"s_thresh": 0}, "s_thresh"),
        ({"mu": -0.1}, "mu"),
        ({"starts": 0}, "starts"),
        ({"contacts": 1}, "contacts"),
    ],
)
def test_bad_parameters(cylinder_gp, kw, match):
    with pytest.raises(ValueError, match=match):
        plan_grasps(cylinder_gp, PlannerSettings(**{"starts": 2, **kw}), workers=1)


def test_plan_command(tmp_path, capsys, cylinder_gp):
    model = tmp_path / "m.npz"
    cylinder_gp.save(model)
    out = tmp_path / "g.json"
    fig = tmp_path / "g.png"
    rc = main(
        [
            "plan",
            str(model),
            "--starts",
            "12",
            "--workers",
            "1",
            "--s-thresh",
            "0.06",
            "--out",
            str(out),
            "--figure",
            str(fig),
            "--json",
        ]
    )
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    for key in ("starts", "converged", "grasps", "seconds_per_trial_median", "max_variance"):
        assert key in summary
    data = json.loads(out.read_text())
    assert len(data["grasps"]) == summary["grasps"] > 0
    for key in ("contacts_m", "normals", "variances", "Q_cm", "epsilon"):
        assert key in data["grasps"][0]
    assert fig.stat().st_size > 0


@pytest.mark.parametrize(
    "extra, match",
    [
        (["--s-thresh", "0"], "s-thresh"),
        (["--mu", "-1"], "mu"),
        (["--starts", "0"], "starts"),
        (["--contacts", "1"], "contacts"),
    ],
)
def test_plan_command_bad_input_writes_nothing(tmp_path, capsys, cylinder_gp, extra, match):
    model = tmp_path / "m.npz"
    cylinder_gp.save(model)
    out = tmp_path / "g.json"
    assert main(["plan", str(model), "--out", str(out), *extra]) == 2
    assert match in capsys.readouterr().err
    assert not out.exists()


def test_plan_command_missing_or_corrupt_model(tmp_path, capsys):
    out = tmp_path / "g.json"
    assert main(["plan", str(tmp_path / "none.npz"), "--out", str(out)]) == 2
    assert "does not exist" in capsys.readouterr().err
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"garbage")
    assert main(["plan", str(bad), "--out", str(out)]) == 2
    assert "not a readable" in capsys.readouterr().err
    assert not out.exists()
    with pytest.raises(ValueError):
        GPIS.load(bad)


@pytest.mark.slow
def test_ipopt_alone_agrees_with_the_batched_route(cylinder_gp, plan):
    ref = plan_grasps(
        cylinder_gp, PlannerSettings(starts=24, s_thresh=0.06, seed=3, solver="ipopt", **PAPER_NLP), workers=1
    )
    assert all(r.status.startswith("ipopt") for r in ref.starts)
    assert all(r.status.startswith("batched") for r in plan.starts)
    # both keep (nearly) every start; the solutions may differ (the optimum is not isolated)
    assert sum(r.kept for r in ref.starts) >= 20 and sum(r.kept for r in plan.starts) >= 20
    for g in ref.grasps:
        assert g.violation <= KEEP_VIOLATION and g.epsilon > 0


# ------------------------------------------------------------------ trusted normals
def test_the_normal_cap_keeps_only_trusted_grasps_and_records_their_normals(cylinder_gp, plan):
    plan_uncapped = plan
    cap = 45.0
    capped = plan_grasps(
        cylinder_gp,
        PlannerSettings(starts=24, s_thresh=0.06, seed=3, normal_thresh_deg=cap, normal_margin_deg=0.0),
        workers=1,
    )
    by_start = {g.start: g for g in plan_uncapped.grasps}
    assert capped.grasps and len(capped.grasps) < len(plan_uncapped.grasps)
    for g in capped.grasps:
        pred = cylinder_gp.predict(g.contacts_n, normalized=True, w_cov=True)
        np.testing.assert_allclose(g.normal_std, pred.normal_std, rtol=1e-9)
        np.testing.assert_allclose(g.w_norm, pred.w_norm, rtol=1e-9)
        assert np.degrees(g.normal_std).max() <= cap + 1e-6 and g.w_norm.min() >= 0.3
        assert g.start in by_start  # the filter only removes
    dropped = [g for g in plan_uncapped.grasps if np.degrees(g.normal_std).max() > cap]
    assert dropped and all(g.start not in {c.start for c in capped.grasps} for g in dropped)
    rec = capped.starts[0]
    assert rec.max_normal_std_deg is not None and rec.min_w_norm is not None
    back = GraspCandidate.from_dict(json.loads(json.dumps(capped.grasps[0].to_dict())))
    np.testing.assert_array_equal(back.normal_std, capped.grasps[0].normal_std)


@pytest.mark.slow
def test_the_normal_cap_as_a_constraint_holds_in_both_solvers(cylinder_gp):
    for solver in ("batched", "ipopt"):
        res = plan_grasps(
            cylinder_gp,
            PlannerSettings(
                starts=6,
                s_thresh=0.06,
                seed=1,
                solver=solver,
                normal_thresh_deg=45.0,
                normal_mode="constraint",
            ),
            workers=1,
        )
        assert res.grasps, solver
        for g in res.grasps:
            assert np.degrees(g.normal_std).max() <= 45.0 + 1e-3 and g.w_norm.min() >= 0.3 - 1e-6


@pytest.mark.parametrize("bad", [-5.0, 0.0, float("nan"), 90.0, float("inf")])
def test_bad_normal_thresh_is_a_value_error_naming_it(cylinder_gp, bad, tmp_path, capsys):
    with pytest.raises(ValueError, match="normal_thresh_deg"):
        plan_grasps(cylinder_gp, PlannerSettings(starts=2, normal_thresh_deg=bad))
    model = tmp_path / "m.npz"
    cylinder_gp.save(model)
    assert main(["plan", str(model), "--out", str(tmp_path / "g.json"), "--normal-thresh", str(bad)]) != 0
    assert "--normal-thresh" in capsys.readouterr().err
    assert not (tmp_path / "g.json").exists()


# ------------------------------------------------------------------ narrowed cones (a margin)
def _tilted(n: np.ndarray, max_angle: float, rng) -> np.ndarray:
    """Unit rows ``n`` each tilted by a random angle up to ``max_angle`` about a random tangent axis."""
    axis = np.cross(n, rng.normal(size=n.shape))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    a = rng.uniform(0, max_angle, len(n))[:, None]
    return n * np.cos(a) + np.cross(axis, n) * np.sin(a)


@pytest.mark.parametrize("solver", ["batched", "ipopt"])
def test_with_a_margin_every_grasp_survives_normal_error_within_it(cylinder_gp, solver):
    margin = 10.0
    res = plan_grasps(
        cylinder_gp,
        PlannerSettings(starts=12, s_thresh=0.06, seed=3, solver=solver, normal_margin_deg=margin),
        workers=1,
    )
    assert res.grasps and res.settings["normal_margin_deg"] == margin
    mu_eff = narrowed_mu(0.8, np.radians(margin), 8)
    rng = np.random.default_rng(0)
    for g in res.grasps:
        np.testing.assert_allclose(g.cone_margin, np.radians(margin))
        np.testing.assert_allclose(g.mu_eff, mu_eff)
        for _ in range(20):  # any normals within the margin, any tangent basis: still in closure
            W = primitive_wrenches(g.contacts_n, _tilted(g.normals, np.radians(margin), rng), g.mu, 8)
            assert form_closure(W).closure
    assert all(r.robust_closure is not None for r in res.starts)


def test_the_margin_as_a_filter_only_removes(cylinder_gp):
    kw = {"starts": 24, "s_thresh": 0.06, "seed": 3, "normal_thresh_deg": 45.0}
    plain = plan_grasps(cylinder_gp, PlannerSettings(normal_margin_deg=0.0, **kw), workers=1)
    filt = plan_grasps(
        cylinder_gp, PlannerSettings(normal_margin_deg=1.0, margin_mode="filter", **kw), workers=1
    )
    assert filt.grasps and {g.start for g in filt.grasps} <= {g.start for g in plain.grasps}
    rng = np.random.default_rng(1)
    for g in filt.grasps:  # robust to normal error within the margin, with any tangent basis
        for _ in range(20):
            W = primitive_wrenches(g.contacts_n, _tilted(g.normals, np.radians(1.0), rng), g.mu, 8)
            assert form_closure(W).closure
    assert [r.start for r in filt.starts if r.kept] == [
        r.start for r in filt.starts if r.kept and r.robust_closure
    ]


def test_the_default_margin_comes_with_the_cap_and_the_paper_has_none(cylinder_gp, plan):
    assert plan.settings["normal_margin_deg"] == 0.0 and plan.settings["mu_eff"] == 0.8
    assert all(r.robust_closure is None for r in plan.starts)
    for g in plan.grasps:  # the paper's cones
        np.testing.assert_array_equal(g.mu_eff, 0.8)
        np.testing.assert_array_equal(g.cone_margin, 0.0)
    res = plan_grasps(cylinder_gp, PlannerSettings.trusted(starts=2, s_thresh=0.06), workers=1)
    assert res.settings["normal_margin_deg"] == NORMAL_MARGIN_DEG
    assert res.settings["normal_thresh_deg"] == NORMAL_THRESH_DEG
    assert PlannerSettings().resolved() == PlannerSettings.paper().resolved()  # the default


def test_records_without_the_margin_fields_still_load(plan):
    d = plan.grasps[0].to_dict()
    for key in ("cone_margin", "mu_eff", "normal_std", "w_norm"):
        del d[key]
    back = GraspCandidate.from_dict(json.loads(json.dumps(d)))
    assert back.cone_margin is None and back.mu_eff is None
    d["mu_eff"] = [0.5, 0.5]
    with pytest.raises(ValueError, match="mu_eff"):
        GraspCandidate.from_dict(d)


@pytest.mark.parametrize("bad", [-1.0, float("nan"), float("inf"), 36.5, 80.0])
def test_bad_normal_margin_is_a_value_error_naming_it(cylinder_gp, bad, tmp_path, capsys):
    with pytest.raises(ValueError, match="normal_margin_deg"):
        plan_grasps(cylinder_gp, PlannerSettings(starts=2, normal_margin_deg=bad))
    model = tmp_path / "m.npz"
    cylinder_gp.save(model)
    out = tmp_path / "g.json"
    assert main(["plan", str(model), "--out", str(out), "--normal-margin", str(bad)]) == 2
    assert "--normal-margin" in capsys.readouterr().err
    assert not out.exists()
    with pytest.raises(ValueError, match="margin_mode"):
        plan_grasps(cylinder_gp, PlannerSettings(starts=2, margin_mode="both"))


def test_plan_command_records_the_margin(tmp_path, capsys, cylinder_gp):
    model = tmp_path / "m.npz"
    cylinder_gp.save(model)
    out = tmp_path / "g.json"
    args = ["plan", str(model), "--starts", "8", "--workers", "1", "--s-thresh", "0.06", "--out", str(out)]
    assert main([*args, "--normal-margin", "7.5", "--json"]) == 0
    data = json.loads(out.read_text())
    assert data["settings"]["normal_margin_deg"] == 7.5 and data["schema"] == 1
    assert data["grasps"] and all(np.allclose(g["cone_margin"], np.radians(7.5)) for g in data["grasps"])
    with pytest.raises(SystemExit):
        main(["plan", "--help"])
    assert f"default {NORMAL_MARGIN_DEG:g} with the normal cap" in capsys.readouterr().out


# ------------------------------------------------------------------ curvature and facing checks
def test_curvature_radius_matches_finite_differences_of_the_normal_field(cylinder_gp):
    """1 / radius is the largest |eigenvalue| of the shape operator: the derivative of the unit
    normal f_w / |f_w| along the tangent plane, here by central differences."""
    gp = cylinder_gp
    P = gp.X_[: gp.n_surface_][::25] * 1.01  # near the surface, not on a training point

    def unit_normal(x):
        w = gp.predict(x, normalized=True, cov=False).w
        return w / np.linalg.norm(w, axis=1, keepdims=True)

    h = 1e-5
    D = np.stack([(unit_normal(P + h * e) - unit_normal(P - h * e)) / (2 * h) for e in np.eye(3)], axis=2)
    n = unit_normal(P)
    T = np.eye(3)[None] - n[:, :, None] * n[:, None, :]
    S = T @ D @ T
    kappa = np.abs(np.linalg.eigvals(S)).max(axis=1)
    np.testing.assert_allclose(curvature_radius_m(gp, P), gp.scale_ / kappa, rtol=1e-4)


def test_facing_is_the_angle_to_the_nearest_observed_normal(cylinder_gp):
    X = cylinder_gp.X_[: cylinder_gp.n_surface_][:20]
    N = cylinder_gp.normals_[:20]
    np.testing.assert_allclose(facing_deg(cylinder_gp, X, N), 0.0, atol=1e-5)
    np.testing.assert_allclose(facing_deg(cylinder_gp, X, -N), 180.0, atol=1e-5)


def test_robust_grasps_pass_the_curvature_and_facing_checks(cylinder_gp):
    res = plan_grasps(
        cylinder_gp,
        PlannerSettings(starts=12, s_thresh=0.06, seed=3, min_radius_m=0.01, facing_max_deg=60),
        workers=1,
    )
    assert res.grasps
    for g in res.grasps:
        assert curvature_radius_m(cylinder_gp, g.contacts_n).min() >= 0.01
        assert facing_deg(cylinder_gp, g.contacts_n, g.normals).max() <= 60
    kept = [r for r in res.starts if r.kept]
    assert all(r.min_radius_m >= 0.01 and r.max_facing_deg <= 60 for r in kept)
    dropped = [r for r in res.starts if r.converged and r.robust_closure and not r.kept]
    assert all(
        r.min_radius_m < 0.01 or r.max_facing_deg > 60 or r.violation > KEEP_VIOLATION for r in dropped
    )


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"min_radius_m": -1.0}, "min_radius_m"),
        ({"facing_max_deg": 0.0}, "facing_max_deg"),
        ({"facing_max_deg": 200.0}, "facing_max_deg"),
        ({"min_radius_m": float("nan")}, "min_radius_m"),
    ],
)
def test_bad_trust_checks_are_value_errors_naming_them(cylinder_gp, kw, match, tmp_path, capsys):
    with pytest.raises(ValueError, match=match):
        plan_grasps(cylinder_gp, PlannerSettings(starts=2, **kw))
    model = tmp_path / "m.npz"
    cylinder_gp.save(model)
    out = tmp_path / "g.json"
    flag, value = (
        {"min_radius_m": "--min-radius", "facing_max_deg": "--facing-max"}[match],
        next(iter(kw.values())),
    )
    assert main(["plan", str(model), "--out", str(out), flag, str(value)]) == 2
    assert flag in capsys.readouterr().err
    assert not out.exists()


def test_the_pipeline_plans_with_the_planners_default_cap():
    from gpgrasp import Pipeline

    assert Pipeline().normal_thresh_deg == PlannerSettings().normal_thresh_deg


def test_grasps_record_their_gp_normalization_and_old_records_recover_it(cylinder_gp, plan):
    g = plan.grasps[0]
    scale, centre = g.normalization()
    assert scale == cylinder_gp.scale_
    np.testing.assert_array_equal(centre, cylinder_gp.center_)
    np.testing.assert_allclose(g.contacts_m, centre + scale * g.contacts_n, atol=1e-12)
    back = GraspCandidate.from_dict(json.loads(json.dumps(g.to_dict())))
    assert back.normalization()[0] == scale
    old = {k: v for k, v in g.to_dict().items() if k not in ("gp_scale_m", "gp_centre_m")}
    s_old, c_old = GraspCandidate.from_dict(old).normalization()  # a record of an earlier version
    assert s_old == pytest.approx(scale, rel=1e-9)
    np.testing.assert_allclose(c_old, centre, atol=1e-9)
