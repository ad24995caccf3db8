"""The whole pipeline on one object in a few lines: partial view -> GPIS -> IPOPT contacts ->
Allegro configuration -> simulated lift, with report.html in the result folder.

    python examples/pipeline.py [OBJECT] [OUT]
"""

import sys

from gpgrasp import Pipeline

obj = sys.argv[1] if len(sys.argv) > 1 else "cylinder"
out = sys.argv[2] if len(sys.argv) > 2 else "example-output"

result = Pipeline(hand="allegro", view="partial", s_thresh=0.03, quick=True).run(obj, out, progress=True)
summary = result.summary()
for stage, figures in summary["stages"].items():
    print(stage, figures)
print("best grasp:", summary["best_grasp"])
print("open", f"{out}/report.html")
