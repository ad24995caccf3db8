"""Grasps judged on the TRUE shape: frictional form closure with the true mesh's normals, for the
paper's planner, the normal cap alone, and the cap with narrowed friction cones (a margin).

    python benchmarks/bench_normals.py [--json] [--starts 200] [--azimuths 120 240]
    python benchmarks/bench_normals.py --choose [--margins 0 5 10 15] [--modes constraint filter]

Each planned grasp's contacts are moved to their closest points on the true mesh; the primitive
wrenches there, with the true face normals (mu 0.8, 8 edges, torques about the model's origin over
its radius, as the planner's own check) go to the form-closure LP of
:mod:`gpgrasp.planning.wrenches`. Models: partial views (1,000 raw points, the informative filter)
of the built-in objects at the given camera azimuths, and the shared meshes in ../shared/objects
(bunny, YCB mustard bottle, coffee can, cracker box; skipped where absent). Columns: ``grasps`` kept
(distinct) of ``starts``, ``true_closure_pct`` of those, ``normal_err_deg_p90`` the 90th percentile
over kept grasps of their largest angle between the GP's and the true normal, ``wall_s`` the
planning time and ``time_ratio`` it over the paper's planner's on the same model.

``--choose`` sweeps the margin (and where the margin enters: NLP constraint or filter) on the
built-in objects at azimuth 30 deg only, the data the defaults were chosen on; the default run
reports other azimuths and the shared meshes, which the choice never saw, for the paper's planner,
the cap alone (margin 0) and the defaults (cap and :data:`NORMAL_MARGIN_DEG`).
"""

from __future__ import annotations

import numpy as np
import trimesh

from _common import emit, parser, shared_objects
from gpgrasp.objects import load_object
from gpgrasp.planning.planner import (
    FACING_MAX_DEG,
    MIN_RADIUS_M,
    NORMAL_MARGIN_DEG,
    NORMAL_THRESH_DEG,
    W_MIN,
    PlannerSettings,
    plan_grasps,
)
from gpgrasp.planning.wrenches import form_closure, primitive_wrenches
from gpgrasp.shape.modeling import ViewSpec, model_from_mesh

BUILT_IN = ("cylinder", "jug", "spray_bottle", "sphere", "box")
SHARED = ["bunny", "mustard", "coffee_can", "cracker_box"]
PAPER = {"normal_thresh_deg": None, "w_min": 0.0, "normal_margin_deg": 0.0}
#: the previous trusted-normal planner: the 40 deg cap on sigma_theta and the |f_w| floor only
CAP40 = {"normal_thresh_deg": 40.0, "normal_margin_deg": 0.0, "min_radius_m": 0.0, "facing_max_deg": 180.0}


def true_closure(gp, grasp, mesh: trimesh.Trimesh, mu: float = 0.8, m: int = 8) -> bool:
    """Form closure of ``grasp`` with its contacts on the true ``mesh`` and the mesh's normals."""
    pts, _, tri = trimesh.proximity.closest_point(mesh, grasp.contacts_m)
    normals = mesh.face_normals[tri]
    W = primitive_wrenches(gp.to_normalized(pts), normals, mu, m)
    return form_closure(W).closure


def normal_error_deg(grasp, mesh: trimesh.Trimesh) -> float:
    """Largest angle (degrees) between a contact's GP normal and the true normal at its closest point."""
    _, _, tri = trimesh.proximity.closest_point(mesh, grasp.contacts_m)
    cos = np.einsum("ij,ij->i", mesh.face_normals[tri], grasp.normals)
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))).max())


def run_one(label, mesh, view, gp, seed, starts, planner: dict, setting: str) -> dict:
    res = plan_grasps(gp, PlannerSettings(starts=starts, seed=seed, **planner))
    ok = [true_closure(gp, g, mesh) for g in res.grasps]
    err = [normal_error_deg(g, mesh) for g in res.grasps]
    return {
        "object": label,
        "azimuth": view.azimuth_deg if view.view == "partial" else None,
        "setting": setting,
        "cap_deg": res.settings["normal_thresh_deg"],
        "margin_deg": res.settings["normal_margin_deg"],
        "mode": res.settings["margin_mode"] if res.settings["normal_margin_deg"] > 0 else None,
        "starts": starts,
        "grasps": len(res.grasps),
        "true_closure_pct": round(100.0 * float(np.mean(ok)), 1) if ok else None,
        "normal_err_deg_p90": round(float(np.percentile(err, 90)), 1) if err else None,
        "wall_s": round(res.seconds, 2),
    }


def model(mesh, view, seed):
    return model_from_mesh(mesh, view, rng=np.random.default_rng(seed), evaluate=False).gp


def meshes(names):
    out = [(n, load_object(n).mesh) for n in names]
    out += [(label, load_object(path).mesh) for label, path in shared_objects(SHARED)]
    return out


def with_ratio(rows: list[dict]) -> list[dict]:
    """``time_ratio``: each row's planning time over the paper's planner's on the same model."""
    base = {(r["object"], r["azimuth"]): r["wall_s"] for r in rows if r["setting"] == "paper"}
    for r in rows:
        r["time_ratio"] = round(r["wall_s"] / max(base[(r["object"], r["azimuth"])], 1e-9), 2)
    return rows


def overall(rows: list[dict]) -> dict:
    """Per setting: the worst object's true closure and the grasps and time summed over objects."""
    out = {}
    for setting in dict.fromkeys(r["setting"] for r in rows):
        rs = [r for r in rows if r["setting"] == setting]
        pct = [r["true_closure_pct"] for r in rs]
        out[setting] = {
            "min_true_closure_pct": None if None in pct else min(pct),
            "objects_without_grasps": sum(p is None for p in pct),
            "grasps": sum(r["grasps"] for r in rs),
            "wall_s": round(sum(r["wall_s"] for r in rs), 1),
        }
    return out


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--starts", type=int, default=200)
    p.add_argument("--azimuths", type=float, nargs="+", default=[120.0, 240.0])
    p.add_argument("--choose", action="store_true", help="sweep the margin on the built-ins at azimuth 30")
    p.add_argument("--margins", type=float, nargs="+", default=[0.0, 5.0, 10.0, 15.0])
    p.add_argument("--modes", nargs="+", choices=("constraint", "filter"), default=["constraint"])
    args = p.parse_args()
    rows = []
    if args.choose:
        cases = [(n, load_object(n).mesh, ViewSpec(azimuth_deg=30.0)) for n in BUILT_IN]
        settings = [("paper", PAPER), ("cap40", CAP40)]
        settings += [
            (f"margin {d:g} {mode}", {"normal_margin_deg": d, "margin_mode": mode})
            for d in args.margins
            for mode in (args.modes if d > 0 else args.modes[:1])
        ]
        settings += [
            ("default, no radius", {"min_radius_m": 0.0}),
            ("default, no facing", {"facing_max_deg": 180.0}),
            ("default, cap 40", {"normal_thresh_deg": 40.0}),
        ]
        title = f"choosing the closure margin (built-ins, azimuth 30, {args.starts} starts)"
    else:
        cases = [(n, m, ViewSpec(azimuth_deg=a)) for n, m in meshes(BUILT_IN) for a in args.azimuths]
        settings = [("paper", PAPER), ("cap40", CAP40), ("default", {})]
        title = (
            f"true-mesh closure (mu 0.8), {args.starts} starts: the paper's planner, the 40 deg cap alone, "
            f"and the defaults (margin {NORMAL_MARGIN_DEG:g} deg, cap {NORMAL_THRESH_DEG:g} deg, w_min "
            f"{W_MIN:g}, curvature radius >= {1000 * MIN_RADIUS_M:g} mm, facing <= {FACING_MAX_DEG:g} deg)"
        )
    for label, mesh, view in cases:
        gp = model(mesh, view, args.seed)
        rows += [run_one(label, mesh, view, gp, args.seed, args.starts, kw, name) for name, kw in settings]
    rows = with_ratio(rows)
    emit(title, list(rows[0]), rows, args.json, {"overall": overall(rows)})


if __name__ == "__main__":
    main()
