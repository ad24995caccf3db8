"""Hand IK of the shipped models: Table 5 (Barrett) and Fig. 8 (Allegro), and the stage on planned grasps.

    python benchmarks/bench_ik.py [--json] [--test N] [--refine N] [--cobyla N] [--seed S]
        [--planned-starts 200] [--objects cylinder jug spray_bottle] [--s-thresh 0.03 0.06]
        [--skip-heldout] [--skip-planned]

**Held-out table.** Per hand, on fresh configurations from the model's own training distribution
(grasp-like for the shipped models; a seed no model was trained with):

* per joint, the mean absolute error (rad) of Gaussian mixture regression (eq. 23) with the
  right assignment of contacts to fingers, on ``--test`` configurations; the same on uniform
  self-collision-free configurations (the paper's distribution, column ``mae_gmr_uniform_rad``);
  after refinement (LM on the fingertips) on ``--refine`` of them (refinement fits fingertips,
  not joints: where (L, N) leave the joints undetermined it need not bring them closer to the
  sampled ones); and, as a model-free reference, a 20-nearest-neighbour regression of the joints
  on (L, N) fitted to 100,000 other configurations of the same distribution;
* the median fingertip-to-contact error (mm) of regression + eq. (24), and after refinement by
  LM and by COBYLA (the paper's; on ``--cobyla`` queries, it is slow in scipy >= 1.16);
* the time of one query (all k! assignments: encoding, Mahalanobis test, GMR, FK, eq. 24) and of
  one refinement, medians;
* the fraction of the held-out configurations that pass the paper's feasibility test (eqs.
  21-22, some f_i < 2).

The contacts of a query are the true fingertips moved by a random rigid motion, with the flipped
pad normals as the object's outward normals. Paper targets: Barrett 0.16 / 0.17 / 0.21 / 0.36 rad
for J1..J4 (Table 5; here J1..J3 are read as the three flexion joints and J4 as the spread, the
BH8 numbering), Allegro about 0.2 rad (Fig. 8); median fingertip error after refinement under
5 mm; a query under 2 ms; a refinement under 100 ms.

**Coverage table.** What the planner's grasps look like next to the training data: percentiles of
L (mm) and N of the planned grasps (every object and band below, all assignments) and of 30,000
uniform and 30,000 grasp-like configurations of each hand, and the fraction of planned grasps
with an assignment that passes f_i < 2 (and f_i < 8) under 30-component mixtures fitted to each
(the same size and recipe, so that only the data differ) and under the shipped model.

**Planned-grasps table.** The stage as the pipeline runs it, :func:`gpgrasp.ik.configure_grasps`
with its defaults and the table under the object (its lowest point, z = 0), on the grasps the
planner finds from ``--planned-starts`` starts on a partial-view GP of each object, per
``--s-thresh`` band: the number of planned grasps; per hand, the fraction of grasps with at
least one collision-free configuration (the GP's object and the table), the same for the
paper's stage (``paper``: only assignments that pass f_i < 2, the mean of eq. (23), COBYLA on the
fingertips, then the same tests), the fraction whose best configuration is also clear of the
*true* object (the mesh the view was taken of, which the planner never saw), the median
fingertip error (mm) and pad misalignment (deg) of the best configurations, and seconds per
grasp (2 shared cores; noisy).
"""

from __future__ import annotations

import sys
import time

import numpy as np

from _common import emit, parser
from gpgrasp.hands import GraspLike, Hand
from gpgrasp.hands.mj_kinematics import HandKinematics
from gpgrasp.ik.learning import IKModel, fit_mixture, training_data
from gpgrasp.ik.query import query_hand
from gpgrasp.ik.refine import RefineOptions, refine_configuration

PAPER_RAD = {
    "barrett": {"f1_prox": 0.16, "f2_prox": 0.17, "f3_prox": 0.21, "spread": 0.36},
    "allegro": dict.fromkeys([f"{f}_j{i}" for f in ("thumb", "index", "middle") for i in range(4)], 0.2),
}


def _rigid(rng) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    T[:3, 3] = rng.uniform(-0.3, 0.3, 3)
    return T


def bench_hand(name: str, n_test: int, n_refine: int, n_cobyla: int, seed: int) -> tuple[list, dict]:
    from sklearn.neighbors import KNeighborsRegressor

    hand = Hand.load(name)
    model = IKModel.for_hand(hand)
    h = len(model.joint_index)
    rng = np.random.default_rng(seed)
    dist = model.grasp_like  # the model's own training distribution (None: uniform)
    test = hand.sample(n_test, rng, progress=False, grasp_like=dist)
    G = training_data(hand, test, model.fingers)
    lo, hi = model.joint_limits.T

    # regression alone, the right assignment (Table 5 / Fig. 8)
    theta, f_min, _ = model.query(G[:, h:])
    err_gmr = np.abs(np.clip(theta, lo, hi) - G[:, :h])
    # ... and on uniform configurations, the paper's distribution
    G_u = training_data(hand, hand.sample(n_test, rng, progress=False), model.fingers)
    err_uni = np.abs(np.clip(model.query(G_u[:, h:])[0], lo, hi) - G_u[:, :h])

    # nearest-neighbour reference: what (L, N) says about the joints
    ref = training_data(hand, hand.sample(100_000, rng, progress=False, grasp_like=dist), model.fingers)
    mu, sd = ref[:, h:].mean(0), ref[:, h:].std(0)
    knn = KNeighborsRegressor(20).fit((ref[:, h:] - mu) / sd, ref[:, :h])
    err_knn = np.abs(knn.predict((G[:, h:] - mu) / sd) - G[:, :h])

    # queries with all assignments, refinement (LM), COBYLA on a few
    cols = [test.fingers.index(f) for f in model.fingers]
    kin = HandKinematics(hand, model.fingers)
    before, after, after_c, t_query, t_lm, t_cob, err_ref = [], [], [], [], [], [], []
    for b in range(n_refine):
        T = _rigid(rng)
        P = test.tips[b, cols] @ T[:3, :3].T + T[:3, 3]
        N = -test.normals[b, cols] @ T[:3, :3].T
        t0 = time.perf_counter()
        res = query_hand(model, hand, P, N)
        t_query.append(time.perf_counter() - t0)
        r = res[0]  # the identity assignment: contact i on finger i
        t0 = time.perf_counter()
        lm = refine_configuration(kin, r.joints, r.hand2obj, P, r.fingers)
        t_lm.append(time.perf_counter() - t0)
        before.extend(r.error_m)
        after.extend(lm.error_after_m)
        err_ref.append(np.abs(lm.joints[model.joint_index] - test.joints[b, model.joint_index]))
        if b < n_cobyla:
            t0 = time.perf_counter()
            cb = refine_configuration(
                kin, r.joints, r.hand2obj, P, r.fingers, options=RefineOptions(method="cobyla")
            )
            t_cob.append(time.perf_counter() - t0)
            after_c.extend(cb.error_after_m)
    err_ref = np.array(err_ref)
    rows = []
    for j, jn in enumerate(model.joint_names):
        rows.append(
            {
                "hand": name,
                "joint": jn,
                "mae_gmr_rad": float(err_gmr[:, j].mean()),
                "mae_gmr_uniform_rad": float(err_uni[:, j].mean()),
                "mae_refined_rad": float(err_ref[:, j].mean()),
                "mae_knn_rad": float(err_knn[:, j].mean()),
                "paper_rad": PAPER_RAD.get(name, {}).get(jn),
            }
        )
    summary = {
        "hand": name,
        "components": model.n_components,
        "training_data": "uniform" if dist is None else "grasp-like",
        "test_configurations": n_test,
        "mae_gmr_mean_rad": float(err_gmr.mean()),
        "mae_knn_mean_rad": float(err_knn.mean()),
        "mae_gmr_uniform_mean_rad": float(err_uni.mean()),
        "feasible_fraction": float(np.mean(f_min < 2.0)),
        "fingertip_error_mm_median_before": 1e3 * float(np.median(before)),
        "fingertip_error_mm_median_after_lm": 1e3 * float(np.median(after)),
        "fingertip_error_mm_median_after_cobyla": 1e3 * float(np.median(after_c)) if after_c else None,
        "query_ms_median_all_assignments": 1e3 * float(np.median(t_query)),
        "refine_ms_median_lm": 1e3 * float(np.median(t_lm)),
        "refine_ms_median_cobyla": 1e3 * float(np.median(t_cob)) if t_cob else None,
        "queries": n_refine,
        "cobyla_queries": n_cobyla,
    }
    return rows, summary


# ----------------------------------------------------------------------------- planned grasps
def planned_grasps(objects, bands, starts: int, seed: int) -> dict:
    """{(object, s_thresh): (gp, grasps)} on partial-view GPs, and the planning seconds."""
    from gpgrasp.objects import load_object
    from gpgrasp.planning.planner import PlannerSettings, plan_grasps
    from gpgrasp.shape.modeling import ViewSpec, model_from_mesh

    out = {}
    for obj in objects:
        gp = model_from_mesh(
            load_object(obj).mesh, ViewSpec(view="partial"), rng=np.random.default_rng(seed), evaluate=False
        ).gp
        for s_thresh in bands:
            t0 = time.perf_counter()
            plan = plan_grasps(gp, PlannerSettings(starts=starts, s_thresh=s_thresh, seed=seed), workers=1)
            out[(obj, s_thresh)] = (gp, plan.grasps, time.perf_counter() - t0)
    return out


def _queries(grasps) -> np.ndarray:
    """q = (L, N) of every assignment of every grasp: (G, k!, |q|)."""
    import itertools

    from gpgrasp.ik.virtual_frame import encode_query

    perms = [list(p) for p in itertools.permutations(range(grasps[0].k))]
    return np.stack([np.stack([encode_query(g.contacts_m[p], g.normals[p]) for p in perms]) for g in grasps])


def coverage(hand_names, planned: dict, seed: int) -> list[dict]:
    """Percentiles of L and N, planned grasps against uniform and grasp-like samples, and the
    fraction of planned grasps a mixture of each finds feasible."""
    from gpgrasp.ik.learning import MixtureRegression, _standardize, _to_units

    grasps = [g for _, gs, _ in planned.values() for g in gs]
    if not grasps:
        return []
    Q = _queries(grasps)
    k = grasps[0].k
    pct = (10, 50, 90)

    def describe(q, label, hand, f=None):
        L, N = q[..., :k].ravel(), q[..., k:].ravel()
        row = {"hand": hand, "data": label}
        for p, v in zip(pct, np.percentile(1e3 * L, pct), strict=True):
            row[f"L_p{p}_mm"] = float(v)
        for p, v in zip(pct, np.percentile(N, pct), strict=True):
            row[f"N_p{p}"] = float(v)
        if f is not None:
            row["planned_f<2"], row["planned_f<8"] = float(np.mean(f < 2)), float(np.mean(f < 8))
        return row

    rows = [describe(Q, "planned grasps", "-")]
    for name in hand_names:
        hand = Hand.load(name)
        model = IKModel.for_hand(hand)
        h = len(model.joint_index)
        f_ship = model.query(Q.reshape(-1, Q.shape[2]))[1].reshape(Q.shape[:2]).min(axis=1)
        for label, test in (("uniform", None), ("grasp-like", GraspLike())):
            s = hand.sample(30_000, np.random.default_rng(seed + 77), progress=False, grasp_like=test)
            G = training_data(hand, s, model.fingers)
            Z, mean, scale = _standardize(G)
            w, mu, S = _to_units(fit_mixture(Z, 30, seed), mean, scale)
            f = MixtureRegression(w, mu, S, h).condition(Q.reshape(-1, Q.shape[2]))[1]
            rows.append(describe(G[:, h:], label, name, f.reshape(Q.shape[:2]).min(axis=1)))
        rows.append(
            {
                "hand": name,
                "data": f"shipped ({model.meta.get('sampling', {}).get('kind', 'uniform')})",
                "planned_f<2": float(np.mean(f_ship < 2)),
                "planned_f<8": float(np.mean(f_ship < 8)),
            }
        )
    return rows


def configure_planned(hand_names, planned: dict) -> list[dict]:
    """The stage on the planned grasps (see the module docstring)."""
    from gpgrasp.ik import ConfigureOptions, configure_grasps
    from gpgrasp.ik.collision import HandClearance, SignedDistanceGrid
    from gpgrasp.objects import load_object

    rows = []
    true_sd = {}
    for (obj, s_thresh), (gp, grasps, t_plan) in planned.items():
        mesh = load_object(obj).mesh
        table = float(mesh.bounds[0, 2])
        if obj not in true_sd:
            true_sd[obj] = SignedDistanceGrid.from_mesh(mesh, 0.002)
        row = {"object": obj, "s_thresh": s_thresh, "grasps": len(grasps), "plan_s": t_plan}
        for name in hand_names:
            hand = Hand.load(name)
            if not grasps:
                row[f"{name}_realizable"] = 0.0
                continue
            t0 = time.perf_counter()
            res = configure_grasps(grasps, hand, gp, table_z_obj=table)
            secs = (time.perf_counter() - t0) / len(grasps)
            paper = configure_grasps(grasps, hand, gp, table_z_obj=table, options=ConfigureOptions.paper())
            best = [r.best for r in res if r.best is not None]
            truth = HandClearance(hand, true_sd[obj], table)
            row[f"{name}_realizable"] = len(best) / len(grasps)
            row[f"{name}_paper"] = sum(r.best is not None for r in paper) / len(grasps)
            row[f"{name}_true_clear"] = sum(
                not truth.collides(c.joints, c.hand2obj, c.fingers) for c in best
            ) / len(grasps)
            row[f"{name}_err_mm"] = (
                float(np.median([1e3 * c.error_after_m.max() for c in best])) if best else None
            )
            row[f"{name}_pad_deg"] = float(np.median([c.pad_angle_deg.max() for c in best])) if best else None
            row[f"{name}_s"] = secs
            for key in ("colliding", "self_colliding", "inaccurate", "misaligned", "refined"):
                row[f"{name}_{key}"] = int(sum(getattr(r, key) for r in res))
        rows.append(row)
    return rows


def main(argv=None) -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--test", type=int, default=50_000, help="held-out configurations for the MAE")
    p.add_argument("--refine", type=int, default=300, help="queries refined (LM)")
    p.add_argument("--cobyla", type=int, default=20, help="queries also refined by COBYLA")
    p.add_argument("--hands", nargs="+", default=["barrett", "allegro"])
    p.add_argument("--planned-starts", type=int, default=200, help="planner starts per object and band")
    p.add_argument("--objects", nargs="+", default=["cylinder", "jug", "spray_bottle"])
    p.add_argument("--s-thresh", type=float, nargs="+", default=[0.03, 0.06], help="S_thresh bands")
    p.add_argument("--skip-heldout", action="store_true", help="only the planned-grasps tables")
    p.add_argument("--skip-planned", action="store_true", help="only the held-out table")
    args = p.parse_args(argv)
    rows, summaries = [], []
    if not args.skip_heldout:
        for i, name in enumerate(args.hands):
            r, s = bench_hand(name, args.test, args.refine, args.cobyla, args.seed + 1000 + i)
            rows += r
            summaries.append(s)
    cover, planned_rows = [], []
    if not args.skip_planned:
        planned = planned_grasps(args.objects, args.s_thresh, args.planned_starts, args.seed)
        cover = coverage(args.hands, planned, args.seed)
        planned_rows = configure_planned(args.hands, planned)
    cols = [
        "hand",
        "joint",
        "mae_gmr_rad",
        "mae_gmr_uniform_rad",
        "mae_refined_rad",
        "mae_knn_rad",
        "paper_rad",
    ]
    cover_cols = ["hand", "data", "L_p10_mm", "L_p50_mm", "L_p90_mm", "N_p10", "N_p50", "N_p90"]
    cover_cols += ["planned_f<2", "planned_f<8"]
    plan_cols = ["object", "s_thresh", "grasps"]
    for name in args.hands:
        plan_cols += [f"{name}_{c}" for c in ("realizable", "paper", "true_clear", "err_mm", "pad_deg", "s")]
    if args.json:
        emit(
            "ik",
            cols,
            rows,
            True,
            {
                "summary": summaries,
                "coverage": cover,
                "planned": planned_rows,
                "planned_starts": args.planned_starts,
            },
        )
        return 0
    if rows:
        emit("hand IK: mean absolute joint error on held-out configurations (rad)", cols, rows, False)
        print()
        keys = [k for k in summaries[0] if k != "hand"]
        emit(
            "hand IK: fingertip errors, times, feasibility",
            ["quantity", *args.hands],
            [{"quantity": k, **{s["hand"]: s[k] for s in summaries}} for k in keys],
            False,
        )
        print()
    if planned_rows:
        emit("hand IK: (L, N) of planned grasps and of training data", cover_cols, cover, False)
        print()
        emit(
            f"hand IK on planned grasps ({args.planned_starts} starts, partial view): fraction realizable",
            plan_cols,
            planned_rows,
            False,
        )
        print()
        why = ["object", "s_thresh"] + [
            f"{n}_{c}"
            for n in args.hands
            for c in ("refined", "colliding", "self_colliding", "inaccurate", "misaligned")
        ]
        emit(
            "hand IK on planned grasps: candidates refined and why they were dropped",
            why,
            planned_rows,
            False,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
