"""The Target-Window trajectory generator of thesis Chapter 4."""

from agents.trajectory.planner import TW, DesignLimits, PlanError, Trajectory, design_limits, plan

__all__ = ["TW", "DesignLimits", "PlanError", "Trajectory", "design_limits", "plan"]
