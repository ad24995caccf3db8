"""Hand-aware grasp synthesis (gpgrasp.synthesis) on partial views, both hands.

Per object (the built-in ones, and the shared meshes where present) and hand: one partial view
(the pipeline's default camera), a GPIS, then ``synthesize_grasps`` from ``--seeds`` sampled palm
poses. Figures per row:

* ``pass``: the fraction of started syntheses that end collision-free (the stage-3 test on the
  GP's grid and the table, and no self-collision) with every contact pad within 2 mm of the GP
  surface and in form closure on the GP's normals;
* ``closure_true``: of those, the fraction in frictional form closure on the TRUE mesh's normals
  at the pads' closest points (mu 0.8, the LP of planning/wrenches.py). Only this judge reads the
  true mesh;
* ``ms_median``: median milliseconds per synthesis (one seed's solve), BLAS on one thread.

    python benchmarks/bench_synthesis.py --json [--seeds 8] [--objects cylinder jug] [--hands barrett]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit, machine, parser

BUILTIN = ["cylinder", "jug", "spray_bottle", "sphere", "box"]
_SHARED = ["/work/shared/objects", str(Path(__file__).resolve().parents[2] / "shared" / "objects")]
SHARED = {
    "bunny": "stanford_bunny.stl",
    "mustard": "ycb/YcbMustardBottle/textured_simple_reoriented.obj",
    "coffee_can": "ycb/YcbMasterChefCan/textured_simple_reoriented.obj",
    "cracker_box": "ycb/YcbCrackerBox/textured_simple_reoriented.obj",
}


def _shared(name: str) -> str | None:
    for root in _SHARED:
        p = Path(root) / SHARED[name]
        if p.is_file():
            return str(p)
    print(f"note: shared mesh {SHARED[name]} not found, {name} skipped", file=sys.stderr)
    return None


def true_closure(obj_mesh, gp, contacts_m, mu=0.8, m=8) -> bool:
    """Form closure with the true mesh's normals at the pads' closest points (the judge)."""
    import trimesh

    from gpgrasp.planning.wrenches import form_closure, primitive_wrenches

    _, _, tri = trimesh.proximity.closest_point(obj_mesh, contacts_m)
    normals = obj_mesh.face_normals[tri]
    return form_closure(primitive_wrenches(gp.to_normalized(contacts_m), normals, mu, m)).closure


def run_one(label, source, hand, seeds, seed):
    from gpgrasp.objects import load_object
    from gpgrasp.shape.gpis import GPIS
    from gpgrasp.shape.modeling import ViewSpec, model_from_mesh
    from gpgrasp.synthesis import SynthesisOptions, synthesize_grasps

    obj = load_object(source)
    gp = model_from_mesh(
        obj.mesh, ViewSpec(), points=1000, gp=GPIS(), rng=np.random.default_rng(seed), evaluate=False
    ).gp
    t0 = time.perf_counter()
    opts = SynthesisOptions(seeds=seeds, max_configurations=seeds)
    res = synthesize_grasps(gp, hand, table_z_obj=float(obj.mesh.bounds[0, 2]), options=opts, seed=seed)
    wall = time.perf_counter() - t0
    passed = [g for g in res.grasps]
    true_ok = [true_closure(obj.mesh, gp, g.grasp.contacts_m) for g in passed]
    secs = [a["seconds"] for a in res.attempts]
    return {
        "object": label,
        "hand": hand,
        "started": res.started,
        "passed": len(passed),
        "pass": len(passed) / max(res.started, 1),
        "closure_true": (sum(true_ok) / len(true_ok)) if true_ok else None,
        "ms_median": 1e3 * float(np.median(secs)) if secs else None,
        "stage_s": round(wall, 2),
    }


def main(argv=None):
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=8, help="sampled seeds per object and hand")
    p.add_argument("--objects", nargs="*", default=BUILTIN + list(SHARED))
    p.add_argument("--hands", nargs="*", default=["barrett", "allegro"])
    a = p.parse_args(argv)
    rows = []
    for name in a.objects:
        source = _shared(name) if name in SHARED else name
        if source is None:
            continue
        for hand in a.hands:
            rows.append(run_one(name, source, hand, a.seeds, a.seed))
            print(f"{name} {hand}: {rows[-1]}", file=sys.stderr, flush=True)
    started = sum(r["started"] for r in rows)
    passed = sum(r["passed"] for r in rows)
    true_n = sum(r["passed"] * (r["closure_true"] or 0.0) for r in rows)
    ms = [r["ms_median"] for r in rows if r["ms_median"] is not None]
    extra = {
        "machine": machine(),
        "seeds": a.seeds,
        "pass_overall": passed / max(started, 1),
        "closure_true_overall": (true_n / passed) if passed else None,
        "ms_median_of_rows": float(np.median(ms)) if ms else None,
    }
    cols = ["object", "hand", "started", "passed", "pass", "closure_true", "ms_median", "stage_s"]
    emit("hand-aware synthesis, partial views", cols, rows, a.json, extra)


if __name__ == "__main__":
    main()
