"""Hand-aware grasp synthesis on the GP (issue 12, part 3): palm pose and joints optimized so that
the hand's own pads satisfy the paper's contact constraints (eqs. 10-14), the hand stays out of
the object as the GP knows it and above the table. Seeded by stage 3 (:mod:`gpgrasp.ik`) and by
palm poses sampled around the seen side; the records are stage 3's (CONFIGS.json).

Pieces: :mod:`~gpgrasp.synthesis.kinematics` (the hand's FK as CasADi expressions),
:mod:`~gpgrasp.synthesis.gp_terms` (the GP's values and derivative blocks),
:mod:`~gpgrasp.synthesis.problem` (the NLP), :mod:`~gpgrasp.synthesis.synthesize` (the stage).
"""

from .seeds import closing_seeds, stage3_seeds
from .synthesize import SynthesisOptions, SynthesisResult, synthesize_grasps

__all__ = ["SynthesisOptions", "SynthesisResult", "closing_seeds", "stage3_seeds", "synthesize_grasps"]
