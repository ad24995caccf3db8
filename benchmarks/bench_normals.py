"""Grasps judged on the TRUE shape: frictional form closure with the true mesh's normals, with and
without the cap on the normal's angular uncertainty (``normal_thresh_deg``, ``w_min``).

    python benchmarks/bench_normals.py [--json] [--starts 200] [--azimuths 120 240]
    python benchmarks/bench_normals.py --choose [--thresholds 20 25 30 35 45]

Each planned grasp's contacts are moved to their closest points on the true mesh; the primitive
wrenches there, with the true face normals (mu 0.8, 8 edges, torques about the model's origin over
its radius, as the planner's own check) go to the form-closure LP of
:mod:`gpgrasp.planning.wrenches`. Models: partial views (1,000 raw points, the informative filter)
of the built-in objects at the given camera azimuths, and the shared meshes in ../shared/objects
(bunny, YCB mustard bottle, coffee can, cracker box; skipped where absent). ``--choose`` sweeps the
cap on the built-in objects at azimuth 30 deg only, the data the default was chosen on; the default
run reports other azimuths and the shared meshes, which the choice never saw.
"""

from __future__ import annotations

import numpy as np
import trimesh

from _common import emit, parser, shared_objects
from gpgrasp.objects import load_object
from gpgrasp.planning.planner import NORMAL_THRESH_DEG, W_MIN, plan_grasps
from gpgrasp.planning.wrenches import form_closure, primitive_wrenches
from gpgrasp.shape.modeling import ViewSpec, model_from_mesh

BUILT_IN = ("cylinder", "jug", "spray_bottle", "sphere", "box")
SHARED = ["bunny", "mustard", "coffee_can", "cracker_box"]


def true_closure(gp, grasp, mesh: trimesh.Trimesh, mu: float = 0.8, m: int = 8) -> bool:
    """Form closure of ``grasp`` with its contacts on the true ``mesh`` and the mesh's normals."""
    pts, _, tri = trimesh.proximity.closest_point(mesh, grasp.contacts_m)
    normals = mesh.face_normals[tri]
    W = primitive_wrenches(gp.to_normalized(pts), normals, mu, m)
    return form_closure(W).closure


def run_one(label, mesh, view, seed, starts, thresh, w_min) -> dict:
    gp = model_from_mesh(mesh, view, rng=np.random.default_rng(seed), evaluate=False).gp
    res = plan_grasps(gp, starts=starts, seed=seed, normal_thresh_deg=thresh, w_min=w_min)
    ok = [true_closure(gp, g, mesh) for g in res.grasps]
    std = [np.degrees(g.normal_std.max()) for g in res.grasps]
    return {
        "object": label,
        "azimuth": view.azimuth_deg if view.view == "partial" else None,
        "cap_deg": thresh,
        "w_min": w_min,
        "grasps": len(res.grasps),
        "true_closure_pct": round(100.0 * np.mean(ok), 1) if ok else None,
        "max_normal_std_deg": round(float(np.max(std)), 1) if std else None,
        "wall_s": round(res.seconds, 2),
    }


def meshes(names):
    out = [(n, load_object(n).mesh) for n in names]
    out += [(label, load_object(path).mesh) for label, path in shared_objects(SHARED)]
    return out


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--starts", type=int, default=200)
    p.add_argument("--azimuths", type=float, nargs="+", default=[120.0, 240.0])
    p.add_argument("--choose", action="store_true", help="sweep the cap on the built-ins at azimuth 30")
    p.add_argument("--thresholds", type=float, nargs="+", default=[20.0, 25.0, 30.0, 35.0, 45.0])
    args = p.parse_args()
    rows = []
    if args.choose:
        for name in BUILT_IN:
            mesh = load_object(name).mesh
            for t in [None, *args.thresholds]:
                w_min = 0.0 if t is None else W_MIN
                rows.append(run_one(name, mesh, ViewSpec(azimuth_deg=30.0), args.seed, args.starts, t, w_min))
        title = f"choosing the normal cap (built-ins, azimuth 30, {args.starts} starts)"
    else:
        cases = [(n, m, ViewSpec(azimuth_deg=a)) for n, m in meshes(BUILT_IN) for a in args.azimuths]
        for label, mesh, view in cases:
            base = run_one(label, mesh, view, args.seed, args.starts, None, 0.0)
            capped = run_one(label, mesh, view, args.seed, args.starts, NORMAL_THRESH_DEG, W_MIN)
            capped["time_ratio"] = round(capped["wall_s"] / max(base["wall_s"], 1e-9), 2)
            rows += [base, capped]
        title = f"true-mesh closure (mu 0.8), {args.starts} starts, cap {NORMAL_THRESH_DEG} deg vs none"
    emit(title, list(max(rows, key=len)), rows, args.json)


if __name__ == "__main__":
    main()
