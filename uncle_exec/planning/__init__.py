"""Planning stage: IK, the fruit-aware collision world, joint-space planning (straight line, OMPL) and
the pick / place entry points. ``trajectory`` (time parameterisation) lives beside it."""

from .collision import CheckContext, CheckStats, CollisionWorld
from .ik import IKResult, solve_ik
from .obstacles import ObstacleError, fruit_obstacles_from_cloud
from .pick import PathSegment, PickPlan, PlanFailure, PlanningScene, grasp_poses, plan_pick, plan_place
from .profile import PlannerProfile, load_profile

__all__ = [
    "CheckContext", "CheckStats", "CollisionWorld", "IKResult", "ObstacleError", "PathSegment", "PickPlan",
    "PlanFailure", "PlannerProfile", "PlanningScene", "fruit_obstacles_from_cloud", "grasp_poses", "load_profile",
    "plan_pick", "plan_place", "solve_ik",
]
