"""The oracle-informed frontier agent: ground truth, for measurement only.

It is the frontier agent with one change: while the target is not on its map, it goes to the
frontier (of its own map, reachable on that map) from which the nearest goal view point is
geodesically closest in the real home, instead of the nearest frontier. Everything else (its
perception, map, planner, stop rule, the mapped target once seen) is the frontier agent's, so
its success and SPL beside the frontier agent's on the same episodes measure how much better
goal choice alone could do: the headroom of a learned global policy (issue 24).
"""

from __future__ import annotations

import numpy as np

from beyond.agents.base import GroundTruthAgent
from beyond.agents.frontier import FrontierAgent, FrontierGoalSelector
from beyond.mapping.frontier import bfs_steps
from beyond.mapping.semantic_map import SemanticMap
from beyond.sim.geometry import episodic_to_world


class OracleInformedSelector(FrontierGoalSelector):
    """``FrontierGoalSelector`` whose exploration goal is the reachable frontier cell with the
    smallest ground-truth geodesic distance to a goal view point (ties: the nearest to the agent);
    ``bind(task)`` gives it the episode's ``ObjectNavTask`` (its goal field and start pose)."""

    def __init__(self, *args, **kwargs):
        self._task = None  # the episode's ObjectNavTask (bind); it outlives reset, which is per episode
        super().__init__(*args, **kwargs)

    def bind(self, task) -> None:
        self._task = task

    def _explore_goal(self, semantic_map: SemanticMap, frontier: np.ndarray, free: np.ndarray, start):
        task = self._task
        if task is None:
            raise RuntimeError("OracleInformedSelector needs bind(task) before select()")
        # frontier cells are free cells (frontier_cells), so reachability over free covers them
        rr, cc = np.nonzero(frontier & (bfs_steps(free, start[0], start[1]) >= 0))
        if len(rr) == 0:
            return None
        forward, right = semantic_map.cell_to_episodic(rr, cc)
        x, z = episodic_to_world(task.start_xz, task.start_yaw, forward, right)
        d = task.goal_field.distances(np.stack([x, z], axis=1))  # inf off the navigable grid
        if not np.isfinite(d).any():  # no frontier on the real navigable floor: the nearest one
            return super()._explore_goal(semantic_map, frontier, free, start)
        near = (rr - start[0]) ** 2 + (cc - start[1]) ** 2
        k = int(np.lexsort((near, d))[0])
        return int(rr[k]), int(cc[k])


class OracleInformedFrontierAgent(FrontierAgent, GroundTruthAgent):
    """``frontier-oracle``: the frontier agent exploring towards the frontier nearest the goal by
    ground truth (module docstring). Built like the frontier agent (perception, planner, options)."""

    name = "frontier-oracle"

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.goal_selector = OracleInformedSelector()

    def bind_ground_truth(self, task) -> None:
        # Only the selector reads it: ``self.task`` is the modular agent's TaskConfig.
        self.goal_selector.bind(task)
