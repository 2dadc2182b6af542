"""The oracle-informed frontier agent (a measurement of goal choice's headroom)."""

from types import SimpleNamespace

import numpy as np
import pytest

from beyond.agents.frontier_oracle import OracleInformedSelector


class GoalToTheRight:
    """A goal field whose geodesic distance is the distance in x to x = 5 (world metres)."""

    def distances(self, points):
        return np.abs(np.asarray(points)[:, 0] - 5.0)


def grid_map(res=0.1, origin=(10, 10)):
    return SimpleNamespace(cell_to_episodic=lambda r, c: ((origin[0] - np.asarray(r)) * res,
                                                          (np.asarray(c) - origin[1]) * res))


def choose(free, frontier):
    selector = OracleInformedSelector()
    # start at the world origin facing yaw 0 (forward = -z, right = +x): a column to the right is nearer x = 5
    selector.bind(SimpleNamespace(start_xz=(0.0, 0.0), start_yaw=0.0, goal_field=GoalToTheRight()))
    return selector._explore_goal(grid_map(), frontier, free, (10, 10))


def test_it_explores_the_frontier_nearest_the_goal_not_the_nearest_one():
    free = np.ones((21, 21), dtype=bool)
    frontier = np.zeros_like(free)
    frontier[10, 3] = frontier[10, 19] = True  # 7 cells left, 9 cells right
    assert choose(free, frontier) == (10, 19)
    from beyond.agents.frontier import FrontierGoalSelector

    assert FrontierGoalSelector()._explore_goal(grid_map(), frontier, free, (10, 10)) == (10, 3)


def test_a_frontier_it_cannot_reach_on_its_map_is_not_chosen():
    free = np.ones((21, 21), dtype=bool)
    free[:, 15] = False  # a wall between the agent and the right-hand frontier
    frontier = np.zeros_like(free)
    frontier[10, 3] = frontier[10, 19] = True
    assert choose(free, frontier) == (10, 3)
    frontier[10, 3] = False
    assert choose(free, frontier) is None


def test_it_needs_the_episode_bound():
    with pytest.raises(RuntimeError, match="bind"):
        OracleInformedSelector()._explore_goal(grid_map(), np.ones((3, 3), bool), np.ones((3, 3), bool), (1, 1))


def test_it_is_an_agent_of_the_factory_that_reads_ground_truth():
    from beyond.agents.base import GroundTruthAgent
    from beyond.agents.factory import build_agent

    agent = build_agent("frontier-oracle")
    assert isinstance(agent, GroundTruthAgent) and isinstance(agent.goal_selector, OracleInformedSelector)
