"""The modular agent: perception -> semantic map -> goal selection -> A* -> local controller,
with the shared stop rule. Every part is a constructor argument, so the learned global policy
and the learned local planner of later issues drop in without touching the rest."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from beyond.agents.base import Agent
from beyond.agents.controller import GreedyController
from beyond.agents.stop_rule import StopRule, mapped_target_within_reach
from beyond.mapping.semantic_map import OBSTACLE, OCCUPIED, MapConfig, SemanticMap, category_channel
from beyond.perception.base import Perception
from beyond.planning.astar import inflate, plan
from beyond.planning.local_goal import episodic_polar, local_goal_cell

STOP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT, LOOK_UP, LOOK_DOWN = range(6)


@dataclass(frozen=True)
class ModularAgentConfig:
    hfov: float = 79.0
    inflation: float = 0.23  # metres: the agent's radius (0.18) plus a margin
    tight_inflation: float = 0.12  # fallback when nothing is reachable (the agent among chair legs)
    local_goal_distance: float = 0.75  # metres along the A* path
    initial_turns: int = 12  # look around (360 deg) before moving
    forward_step: float = 0.25
    tilt_angle: float = 30.0  # degrees per LOOK_UP / LOOK_DOWN
    look_cooldown: int = 20  # steps between two looks up at a target within reach
    stuck_collisions: int = 3  # consecutive blocked steps that trigger a recovery manoeuvre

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
        self.pitch = 0.0  # the camera tilt this agent's LOOK_UP / LOOK_DOWN actions have set
        self.collisions_in_a_row = 0
        self.recovery: list[int] = []
        self._last_look = -10**9

    def _mark_collision(self, last_gps, gps, compass) -> None:
        """A blocked forward step is evidence of an obstacle that depth may have missed: mark the
        cells just beyond the contact point (the agent's radius past where it stopped)."""
        th = float(compass)
        moved = float(np.hypot(*(gps - last_gps)))
        for ahead in (moved + 0.2, moved + 0.25):
            for side in np.linspace(-0.15, 0.15, 5):
                f = last_gps[0] + ahead * math.cos(th) + side * math.sin(th)
                r = last_gps[1] - ahead * math.sin(th) + side * math.cos(th)
                row, col = self.map.episodic_to_cell(f, r)
                if self.map.in_map(row, col):
                    self.map.grid[OBSTACLE, row, col] = 1
                    self.map.grid[OCCUPIED, row, col] = 1

    def _confirmed_by_votes(self, stop_labels, depth, target, gps, compass) -> np.ndarray:
        """The stop labels with the target's pixels kept only where the map's votes (this frame's
        included) confirm the target: a neighbouring seat that the network calls a sofa in this
        frame, but a seat in the other views of it, no longer counts as the sofa within reach.
        Pixels nearer than the depth sensor's minimum have no point on the map and keep their label."""
        mask = stop_labels == target
        if not mask.any():
            return stop_labels
        v, u, rows, cols = self.map.pixel_cells(depth, mask, gps, compass, self.config.hfov, self.pitch)
        n = self.map.config.size
        inside = (rows >= 0) & (rows < n) & (cols >= 0) & (cols < n)
        unconfirmed = np.ones(len(v), dtype=bool)
        unconfirmed[inside] = ~self.map.confirmed(target, rows[inside], cols[inside])
        out = np.array(stop_labels, copy=True)
        out[v[unconfirmed], u[unconfirmed]] = -1
        return out

    def act(self, observations: dict) -> dict:
        c = self.config
        target = int(np.asarray(observations["objectgoal"]).reshape(-1)[0])
        gps = np.asarray(observations["gps"], dtype=np.float64)
        compass = float(np.asarray(observations["compass"]).reshape(-1)[0])
        labels, stop_labels = self.perception.segment(observations)
        if (self.last_action == MOVE_FORWARD and self.last_gps is not None
                and np.hypot(*(gps - self.last_gps)) < 0.5 * c.forward_step):
            self._mark_collision(self.last_gps, gps, compass)
            self.collisions_in_a_row += 1
        elif self.last_action == MOVE_FORWARD:
            self.collisions_in_a_row = 0
        self.map.update(observations["depth"], labels, gps, compass, c.hfov, self.pitch)
        self.last_gps = gps
        self.steps += 1
        action = self._decide(observations, stop_labels, target, gps, compass)
        if action in (LOOK_UP, LOOK_DOWN):
            self.pitch += math.radians(c.tilt_angle) * (1 if action == LOOK_UP else -1)
        self.last_action = action
        return {"action": action}

    def _decide(self, observations, stop_labels, target, gps, compass) -> int:
        c = self.config
        depth = observations["depth"]
        # The votes only take pixels away, so they are consulted only when the frame alone says STOP.
        if self.stop_rule.should_stop(depth, stop_labels, target, c.hfov, self.pitch) and (
                not self.map.config.label_votes or self.stop_rule.should_stop(
                    depth, self._confirmed_by_votes(stop_labels, depth, target, gps, compass), target, c.hfov,
                    self.pitch)):
            return STOP
        if self.recovery:
            return self.recovery.pop(0)
        if self.collisions_in_a_row >= c.stuck_collisions:
            # Still blocked after marking the map: turn away (alternating sides) and step.
            self.collisions_in_a_row = 0
            side = TURN_LEFT if (self.steps // 7) % 2 == 0 else TURN_RIGHT
            self.recovery = [side, side, MOVE_FORWARD]
            return side
        if self.pitch != 0.0:  # looked up at a target within reach and it was not there: back to level
            return LOOK_DOWN if self.pitch > 0 else LOOK_UP
        res = self.map.config.resolution
        if (self.steps - self._last_look > c.look_cooldown and mapped_target_within_reach(
                self.map.grid[category_channel(target)] > 0, self.map.grid[OCCUPIED] > 0, self.map.agent_cell(),
                self.stop_rule.config.reach / res)):
            # Within reach of a mapped target the level camera does not see (a picture above, seen
            # from close by): look up so the stop rule can check it.
            self._last_look = self.steps
            return LOOK_UP
        if self.steps <= c.initial_turns:
            return TURN_LEFT
        start = self.map.agent_cell()
        reach_cells = self.stop_rule.config.reach / res
        choice = None
        for inflation in (c.inflation, c.tight_inflation):
            # The tight inflation is the fallback for an agent hemmed in by furniture (a pocket
            # between chair legs or gym equipment) where the comfortable margin leaves no way out.
            obstacles = inflate(self.map.grid[OCCUPIED] > 0, inflation / res)
            goal = self.goal_selector.select(self.map, target, obstacles)
            if goal is None:
                continue
            result = plan(obstacles, start, goal)
            choice = (goal, result, obstacles)
            if result.reached_goal or math.hypot(result.target[0] - goal[0], result.target[1] - goal[1]) <= reach_cells:
                break
        if choice is None:
            self.global_goal = None
            return TURN_LEFT
        goal, result, obstacles = choice
        self.global_goal = goal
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

