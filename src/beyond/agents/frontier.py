"""The classical frontier-exploration agent: explore the nearest frontier until the target
category is on the map, then go to it; the shared stop rule ends the episode."""

from __future__ import annotations

import numpy as np
from numba import njit

from beyond.agents.modular import GoalSelector, ModularAgent, ModularAgentConfig
from beyond.agents.stop_rule import StopRuleConfig
from beyond.mapping.frontier import SEEN_RADIUS, frontier_cells
from beyond.mapping.semantic_map import OCCUPIED, MapConfig, SemanticMap, category_channel, mark_disk, shift_cells
from beyond.perception.base import Perception
from beyond.perception.ground_truth import GroundTruthPerception
from beyond.sim.config import SensorConfig, TaskConfig


@njit(cache=True)
def _nearest_by_bfs(free, targets, sr, sc):
    """4-connected BFS over ``free`` from (sr, sc); the first ``targets`` cell reached, or (-1, -1)."""
    h, w = free.shape
    seen = np.zeros((h, w), np.uint8)
    qr = np.empty(h * w, np.int32)
    qc = np.empty(h * w, np.int32)
    head, tail = 0, 0
    qr[0], qc[0] = sr, sc
    tail = 1
    seen[sr, sc] = 1
    while head < tail:
        r, c = qr[head], qc[head]
        head += 1
        if targets[r, c]:
            return r, c
        for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            nr, nc = r + dr, c + dc
            if 0 <= nr < h and 0 <= nc < w and seen[nr, nc] == 0 and (free[nr, nc] or targets[nr, nc]):
                seen[nr, nc] = 1
                qr[tail], qc[tail] = nr, nc
                tail += 1
    return -1, -1


class FrontierGoalSelector(GoalSelector):
    """The nearest mapped cell of the target category if any, else the nearest (by BFS over the
    free space) frontier: a known-free cell next to an unexplored one. Cells within
    ``seen_radius`` of the trajectory count as explored (the floor right around the camera is
    below its field of view).

    A mapped target the agent has stood next to for ``give_up_steps`` planning steps (``update``
    calls) without the stop rule firing (or without getting closer) was a false detection (learned segmentation makes
    some): the target cells within ``give_up_radius`` of it are set aside for the rest of the
    episode, as are those the agent has not come any closer to in ``approach_patience`` planning
    steps. With label votes, target cells that the other views of the place outvote
    (``SemanticMap.outvoted_mask``) are set aside too: learned labels scatter one-off target cells
    over a home, and walking to each in turn to give up on it ran episodes out of time. When
    nothing is left to go to, the set-aside cells are tried again (``no_goal``), outvoted ones
    included (a real target can be outvoted by the frames that saw it badly)."""

    def __init__(self, seen_radius: float = SEEN_RADIUS, escape_radius: float = 0.3, give_up_steps: int = 12,
                 give_up_radius: float = 1.0, near_goal: float = 1.4, approach_patience: int = 40):
        self.seen_radius = seen_radius
        self.escape_radius = escape_radius
        self.give_up_steps = give_up_steps
        self.give_up_radius = give_up_radius
        self.near_goal = near_goal
        self.approach_patience = approach_patience
        self.reset()

    def reset(self) -> None:
        self._near = None  # cells within seen_radius of where the agent has been, map-aligned
        self._rejected = None  # target cells set aside as false detections, map-aligned
        self._origin = None
        self._steps_at_target = 0
        self._last_start = None
        self._target_goal = None  # this step's mapped target cell, if any (set by update)
        self._set_aside_outvoted = True  # until nothing else is left to go to (no_goal)
        self._approach = None  # (goal cell, closest distance in cells so far, steps since it was reached)

    def _aligned_masks(self, semantic_map: SemanticMap) -> None:
        """Creates the map-aligned masks, and shifts them with the map when it re-centres."""
        n = semantic_map.config.size
        if self._near is None or self._near.shape != (n, n):
            self._near = np.zeros((n, n), dtype=bool)
            self._rejected = np.zeros((n, n), dtype=bool)
            self._origin = semantic_map.origin
        dr, dc = semantic_map.origin[0] - self._origin[0], semantic_map.origin[1] - self._origin[1]
        if dr or dc:
            shift_cells(self._near, dr, dc)
            shift_cells(self._rejected, dr, dc)
            self._origin = semantic_map.origin

    def _mark_near_trajectory(self, semantic_map: SemanticMap, start) -> None:
        mark_disk(self._near, start, int(np.ceil(self.seen_radius / semantic_map.config.resolution)))

    def update(self, semantic_map: SemanticMap, target: int) -> None:
        """Marks the trajectory's surroundings as seen and picks this step's mapped target (the
        nearest cell of the category not set aside), counting the steps spent next to it."""
        self._aligned_masks(semantic_map)
        start = semantic_map.agent_cell()
        self._mark_near_trajectory(semantic_map, start)
        grid, res = semantic_map.grid, semantic_map.config.resolution
        self._target_goal = None
        # Outvoted cells are set aside like given-up ones, for good: a cell near the rival's votes
        # can be outvoted in one step and not in the next, and the agent turned back and forth
        # between it and a frontier behind it until the step limit.
        if self._set_aside_outvoted:
            self._rejected |= semantic_map.outvoted_mask(target)
        while True:
            target_cells = (grid[category_channel(target)] > 0) & ~self._rejected
            if not target_cells.any():
                self._steps_at_target = 0
                break
            # Nearest by straight-line distance: the planner gets as close as it can.
            rr, cc = np.nonzero(target_cells)
            d2 = (rr - start[0]) ** 2 + (cc - start[1]) ** 2
            k = int(np.argmin(d2))
            goal = int(rr[k]), int(cc[k])
            # Next to the target, or not getting any closer (turning on the spot at the reachable
            # cell nearest a target behind furniture): both count towards giving up on it.
            if np.sqrt(d2[k]) * res <= self.near_goal or start == self._last_start:
                self._steps_at_target += 1
            else:
                self._steps_at_target = 0
            self._last_start = start
            if self._steps_at_target <= self.give_up_steps and not self._no_approach(goal, float(np.sqrt(d2[k])), res):
                self._target_goal = goal
                break
            self._steps_at_target = 0
            self._approach = None
            mark_disk(self._rejected, goal, int(np.ceil(self.give_up_radius / res)))

    def _no_approach(self, goal, distance: float, res: float) -> bool:
        """Whether the agent has gone ``approach_patience`` planning steps without coming closer
        (by a cell) to this target than it has been: a target behind a wall whose paths from two
        neighbouring cells lead opposite ways kept the agent stepping back and forth between them
        (neither next to the target nor standing still) until the step limit."""
        if self._approach is None or np.hypot(goal[0] - self._approach[0][0],
                                              goal[1] - self._approach[0][1]) * res > self.give_up_radius:
            self._approach = (goal, distance, 0)  # a new target
            return False
        _, closest, steps = self._approach
        if distance < closest - 1.0:
            self._approach = (goal, distance, 0)
            return False
        self._approach = (self._approach[0], closest, steps + 1)
        return steps + 1 > self.approach_patience

    def no_goal(self) -> None:
        """Nothing left to explore and every mapped target set aside: the give-ups were premature
        (a target approached from a side the stop rule could not confirm), or the votes were
        wrong; try them again, outvoted cells included from now on."""
        self._set_aside_outvoted = False
        if self._rejected is not None and self._rejected.any():
            self._rejected[:] = False

    def set_aside(self, semantic_map: SemanticMap, cells: np.ndarray) -> None:
        self._aligned_masks(semantic_map)
        self._rejected |= cells
        self._steps_at_target = 0
        self._approach = None

    def restore(self, semantic_map: SemanticMap, cells: np.ndarray) -> None:
        self._aligned_masks(semantic_map)
        self._rejected &= ~cells

    @property
    def mapped_target(self) -> tuple[int, int] | None:
        """This step's mapped target cell (set by ``update``), or None: what a hand-over goes to."""
        return self._target_goal

    def select(self, semantic_map: SemanticMap, target: int, obstacles: np.ndarray):
        if self._near is None:
            raise RuntimeError("FrontierGoalSelector.select() before update(): call update() once per step first")
        if self._target_goal is not None:
            return self._target_goal
        grid = semantic_map.grid
        start = semantic_map.agent_cell()
        free = ~obstacles
        # The agent may stand inside the inflation margin (it is wider than the agent's radius):
        # let the search leave through cells near the start that are not actually occupied.
        res = semantic_map.config.resolution
        margin = int(np.ceil(self.escape_radius / res))
        r0, r1 = max(start[0] - margin, 0), start[0] + margin + 1
        c0, c1 = max(start[1] - margin, 0), start[1] + margin + 1
        free[r0:r1, c0:c1] |= grid[OCCUPIED, r0:r1, c0:c1] == 0
        frontier = frontier_cells((semantic_map.explored > 0) | self._near, free)
        return self._explore_goal(semantic_map, frontier, free, start)

    def _explore_goal(self, semantic_map: SemanticMap, frontier: np.ndarray, free: np.ndarray, start):
        """Where to explore while no target is mapped: the nearest ``frontier`` cell by BFS over
        ``free`` from ``start``, or None when none is reachable."""
        r, c = _nearest_by_bfs(free, frontier, start[0], start[1])
        if r < 0:
            return None
        return int(r), int(c)


class FrontierAgent(ModularAgent):
    name = "frontier"

    def __init__(self, perception: Perception | None = None, *, sensor: SensorConfig = SensorConfig(),
                 task: TaskConfig = TaskConfig(), config: ModularAgentConfig = ModularAgentConfig(),
                 stop_config: StopRuleConfig = StopRuleConfig(), map_config: MapConfig = MapConfig(), controller=None):
        super().__init__(perception or GroundTruthPerception(), FrontierGoalSelector(), sensor=sensor, task=task,
                         config=config, stop_config=stop_config, map_config=map_config, controller=controller)
