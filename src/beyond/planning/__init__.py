"""Planning on the top-down semantic map: obstacle inflation, A* to the global goal cell, and the
local goal handed to the local planner in episodic polar coordinates."""

from beyond.planning.astar import PlanResult, inflate, path_length, plan
from beyond.planning.local_goal import cell_to_polar, episodic_polar, line_of_sight, local_goal_cell

__all__ = [
    "PlanResult", "inflate", "path_length", "plan",
    "cell_to_polar", "episodic_polar", "line_of_sight", "local_goal_cell",
]
