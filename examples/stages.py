"""Each stage on its own from Python: model, plan, configure, simulate.

python examples/stages.py
"""

import numpy as np

from gpgrasp.execution import simulate_grasps
from gpgrasp.ik import configure_grasps
from gpgrasp.objects import load_object
from gpgrasp.planning import PlannerSettings, plan_grasps
from gpgrasp.shape.modeling import ViewSpec, model_from_mesh

obj = load_object("cylinder")
model = model_from_mesh(obj.mesh, ViewSpec(view="partial", azimuth_deg=30), rng=np.random.default_rng(0))
print("shape:", model.summary())

plan = plan_grasps(model.gp, PlannerSettings(starts=200, s_thresh=0.03, seed=0))
print(
    "planning:",
    {k: v for k, v in plan.summary().items() if k in ("starts", "grasps", "seconds_per_trial_median")},
)

# the 16 grasps with the smallest summed variance (the surest contacts)
grasps = sorted(plan.grasps, key=lambda g: float(g.variances.sum()))[:16]
configs = configure_grasps(grasps, "allegro", model.gp, table_z_obj=float(obj.mesh.bounds[0, 2]))
usable = [(r.index, r.grasp, list(r.configurations)) for r in configs if r.best is not None]
print("hand configurations:", len(usable), "grasps realizable of", len(configs))

if usable:
    sim = simulate_grasps("allegro", "cylinder", usable[:2], trials=3, seed=0)
    for row in sim.results():
        print(f"grasp {row['grasp']} {row['controller']}: {row['successes']}/{row['trials']} stable")
