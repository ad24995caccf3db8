"""Stage 2: contact-level grasp planning under shape uncertainty (paper Sec. 3.2)."""

from .planner import GraspCandidate, PlannerSettings, PlanResult, StartRecord, plan_grasps

__all__ = ["GraspCandidate", "PlanResult", "PlannerSettings", "StartRecord", "plan_grasps"]
