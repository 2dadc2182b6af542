"""The modular agent: perception -> semantic map -> goal selection -> A* -> local controller,
with the shared stop rule. Every part is a constructor argument, so the learned global policy
and the learned local planner of later issues drop in without touching the rest."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from beyond.agents.base import Agent
from beyond.agents.controller import GreedyController
from beyond.agents.stop_rule import StopRule
from beyond.mapping.semantic_map import OBSTACLE, OCCUPIED, MapConfig, SemanticMap, category_channel
from beyond.perception.base import Perception
from beyond.planning.astar import inflate, plan
from beyond.planning.local_goal import episodic_polar, local_goal_cell

STOP, MOVE_FORWARD, TURN_LEFT = 0, 1, 2


@dataclass(frozen=True)
class ModularAgentConfig:
    hfov: float = 79.0
    inflation: float = 0.23  # metres: the agent's radius (0.18) plus a margin
    local_goal_distance: float = 0.75  # metres along the A* path
    initial_turns: int = 12  # look around (360 deg) before moving
    forward_step: float = 0.25

    def __post_init__(self):
        if not 0 < self.hfov < 180:
            raise ValueError(f"hfov must be in (0, 180), got {self.hfov}")
        if self.inflation < 0 or self.local_goal_distance <= 0:
            raise ValueError("inflation must be >= 0 and local_goal_distance > 0")


class GoalSelector:
    """Chooses the global goal cell on the map (the paper's global policy has this role)."""

    def reset(self) -> None:
        pass

    def select(self, semantic_map: SemanticMap, target: int, obstacles: np.ndarray) -> tuple[int, int] | None:
        raise NotImplementedError


class ModularAgent(Agent):
    name = "modular"

    def __init__(self, perception: Perception, goal_selector: GoalSelector, controller=None,
                 stop_rule: StopRule | None = None, map_config: MapConfig = MapConfig(),
                 config: ModularAgentConfig = ModularAgentConfig()):
        self.perception = perception
        self.goal_selector = goal_selector
        self.controller = controller if controller is not None else GreedyController()
        self.stop_rule = stop_rule if stop_rule is not None else StopRule()
        self.map = SemanticMap(map_config)
        self.config = config
        self.required_sensors = frozenset(perception.required_sensors)
        self.reset()

    def reset(self) -> None:
        self.perception.reset()
        self.goal_selector.reset()
        self.controller.reset()
        self.map.reset()
        self.steps = 0
        self.last_action = None
        self.last_gps = None
        self.global_goal = None
        self.local_goal = None
        self.path = None

    def _mark_collision(self, gps, compass) -> None:
        """A blocked forward step is evidence of an obstacle ahead that depth may have missed."""
        th = float(compass)
        res = self.map.config.resolution
        for ahead in (0.25, 0.3):
            for side in np.linspace(-0.15, 0.15, 5):
                f = gps[0] + ahead * math.cos(th) + side * math.sin(th)
                r = gps[1] - ahead * math.sin(th) + side * math.cos(th)
                row, col = self.map.episodic_to_cell(f, r)
                if self.map.in_map(row, col):
                    self.map.grid[OBSTACLE, row, col] = 1
                    self.map.grid[OCCUPIED, row, col] = 1
        del res

    def act(self, observations: dict) -> dict:
        c = self.config
        target = int(np.asarray(observations["objectgoal"]).reshape(-1)[0])
        gps = np.asarray(observations["gps"], dtype=np.float64)
        compass = float(np.asarray(observations["compass"]).reshape(-1)[0])
        labels = self.perception.labels(observations)
        if (self.last_action == MOVE_FORWARD and self.last_gps is not None
                and np.hypot(*(gps - self.last_gps)) < 0.5 * c.forward_step):
            self._mark_collision(self.last_gps, compass)
        self.map.update(observations["depth"], labels, gps, compass, c.hfov)
        self.last_gps = gps
        self.steps += 1
        action = self._decide(observations, labels, target, gps, compass)
        self.last_action = action
        return {"action": action}

    def _decide(self, observations, labels, target, gps, compass) -> int:
        c = self.config
        if self.stop_rule.should_stop(observations["depth"], labels, target, c.hfov):
            return STOP
        if self.steps <= c.initial_turns:
            return TURN_LEFT
        res = self.map.config.resolution
        obstacles = inflate(self.map.grid[OCCUPIED] > 0, c.inflation / res)
        goal = self.goal_selector.select(self.map, target, obstacles)
        self.global_goal = goal
        if goal is None:
            return TURN_LEFT
        start = self.map.agent_cell()
        result = plan(obstacles, start, goal)
        self.path = result.path
        if len(result.path) < 2:
            # At the reachable cell nearest the goal: face the goal itself.
            local = goal
        else:
            local = local_goal_cell(result.path, c.local_goal_distance / res, free=~obstacles)
        self.local_goal = local
        pointgoal = episodic_polar(gps, compass, self.map.cell_to_episodic(*local))
        return int(self.controller.act(pointgoal, observations))

    def debug_state(self) -> dict:
        return {"map": self.map.grid, "agent_cell": self.map.agent_cell(), "global_goal": self.global_goal,
                "local_goal": self.local_goal, "path": self.path, "explored": self.map.explored}


def target_channel(target: int) -> int:
    return category_channel(target)
