"""The modular agent: perception -> semantic map -> goal selection -> A* -> local controller,
with the shared stop rule. Every part is a constructor argument, so the learned global policy
and the learned local planner of later issues drop in without touching the rest."""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from collections import defaultdict, deque
from dataclasses import dataclass

import numpy as np

from beyond.agents.base import Agent
from beyond.agents.controller import GreedyController
from beyond.agents.stop_rule import StopRule, StopRuleConfig, mapped_target_within_reach
from beyond.mapping.semantic_map import OBSTACLE, OCCUPIED, MapConfig, SemanticMap, category_channel
from beyond.perception.base import Perception
from beyond.planning.astar import inflate, plan
from beyond.planning.local_goal import local_goal_cell
from beyond.sim.actions import LOOK_DOWN, LOOK_UP, MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from beyond.sim.config import SensorConfig, TaskConfig
from beyond.sim.geometry import body_to_episodic, episodic_polar


@dataclass(frozen=True)
class ModularAgentConfig:
    """The agent's own choices; the camera and the step sizes are the environment's
    (``SensorConfig`` and ``TaskConfig``, given to the agent)."""

    inflation: float = 0.23  # metres: the agent's radius (0.18) plus a margin
    tight_inflation: float = 0.12  # fallback when nothing is reachable (the agent among chair legs)
    local_goal_distance: float = 0.75  # metres along the A* path
    initial_turns: int = 12  # look around (360 deg) before moving
    look_cooldown: int = 20  # steps between two looks up at a target within reach
    stuck_collisions: int = 3  # consecutive blocked steps that trigger a recovery manoeuvre
    # A learned local planner that has not moved the agent planner_min_progress metres in
    # planner_patience navigation steps (turning on the spot, pacing) hands over to the greedy
    # controller for greedy_takeover steps.
    planner_patience: int = 20
    planner_min_progress: float = 0.5
    greedy_takeover: int = 10
    # On the episode's last step a time-out is a failure whatever the agent does: STOP there if a
    # mapped target is within reach, in a straight line (it may be a success)
    last_step_stop: bool = False
    # Before a STOP, turn (30 deg) toward the pixels that fired the stop rule and STOP only if it
    # fires again on the new frame; otherwise the target cells those pixels fell in (and those
    # within confirm_radius of them) are set aside, for the stop rule and the goal selector, for
    # confirm_release steps (0: for good). Learned labels that fire the rule at a look-alike often
    # do not survive another view of it; a real target within reach mostly does. The turn costs
    # no path length. After confirm_attempts unconfirmed STOPs in an episode the rule STOPs on
    # the first view again (a place that fires in one view and not the next kept the agent turning
    # between the two). The second view needs confirm_pixels_share of the rule's min_pixels (a
    # real target within reach can show fewer pixels once turned toward; a look-alike mostly none).
    confirm_stop: bool = False
    confirm_pixels_share: float = 0.5
    confirm_radius: float = 0.5  # metres
    confirm_attempts: int = 1
    confirm_release: int = 100

    def __post_init__(self):
        if self.inflation < 0 or self.tight_inflation < 0 or self.local_goal_distance <= 0:
            raise ValueError("inflation and tight_inflation must be >= 0 and local_goal_distance > 0")
        if self.initial_turns < 0 or self.look_cooldown < 0 or self.stuck_collisions < 1:
            raise ValueError("initial_turns and look_cooldown must be >= 0 and stuck_collisions >= 1")
        if self.planner_patience < 1 or self.planner_min_progress < 0 or self.greedy_takeover < 0:
            raise ValueError("planner_patience must be >= 1, planner_min_progress and greedy_takeover >= 0")
        if not isinstance(self.last_step_stop, bool):
            raise ValueError(f"last_step_stop must be a bool, got {self.last_step_stop!r}")
        if not isinstance(self.confirm_stop, bool):
            raise ValueError(f"confirm_stop must be a bool, got {self.confirm_stop!r}")
        if not 0.0 <= self.confirm_radius <= 2.0:
            raise ValueError(f"confirm_radius must be in [0, 2] metres, got {self.confirm_radius!r}")
        if not 0.0 < self.confirm_pixels_share <= 1.0:
            raise ValueError(f"confirm_pixels_share must be in (0, 1], got {self.confirm_pixels_share!r}")
        for name in ("confirm_attempts", "confirm_release"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{name} must be an integer >= 0, got {value!r}")


class GoalSelector(ABC):
    """Chooses the global goal cell on the map (the paper's global policy has this role).

    On a step on which the agent plans, it calls ``update`` once, then ``select`` once per
    obstacle inflation it tries (two when the first leaves no way to the goal). ``update`` is the
    only place a selector's state may change, so a retry never advances it twice."""

    def reset(self) -> None:
        """Called before every episode."""

    def update(self, semantic_map: SemanticMap, target: int) -> None:
        """Called once on each step on which the agent plans, before ``select``."""

    @abstractmethod
    def select(self, semantic_map: SemanticMap, target: int, obstacles: np.ndarray) -> tuple[int, int] | None:
        """The goal cell for the (inflated) ``obstacles``, or None if there is none; no side effects."""

    def no_goal(self) -> None:
        """Called (once) on a planning step on which ``select`` found no goal at any inflation."""

    def set_aside(self, semantic_map: SemanticMap, cells: np.ndarray) -> None:
        """Called when a STOP on the target cells ``cells`` ((size, size) bool) was not confirmed
        (``ModularAgentConfig.confirm_stop``): a selector that goes to mapped targets goes there no
        more, until ``restore`` is called with the same cells. These two and ``update`` are the
        only places where a selector's state may change."""

    def restore(self, semantic_map: SemanticMap, cells: np.ndarray) -> None:
        """Undoes ``set_aside`` of ``cells`` (aligned with the map as it is now)."""


@dataclass(frozen=True)
class Step:
    """What the agent knows on one step: the observations and what perception made of them."""

    observations: dict
    depth: np.ndarray  # normalised depth (H, W[, 1])
    stop_labels: np.ndarray  # (H, W) task ids that the stop decision trusts
    target: int
    gps: np.ndarray
    compass: float


class ModularAgent(Agent):
    """Each step: perceive (segment, mark collisions, update the map), then the first behaviour
    of ``behaviours`` that has an action gives it: stop at the target, continue or start a
    recovery manoeuvre when stuck, level the camera, look up at a mapped target within reach,
    look around at the start, navigate (goal selection, A*, local controller)."""

    name = "modular"

    def __init__(self, perception: Perception, goal_selector: GoalSelector, *, sensor: SensorConfig = SensorConfig(),
                 task: TaskConfig = TaskConfig(), controller=None, stop_config: StopRuleConfig = StopRuleConfig(),
                 map_config: MapConfig = MapConfig(), config: ModularAgentConfig = ModularAgentConfig()):
        if not isinstance(goal_selector, GoalSelector):
            raise TypeError(f"goal_selector must be a GoalSelector, got {type(goal_selector).__name__}")
        self.perception = perception
        self.goal_selector = goal_selector
        self.controller = controller if controller is not None else GreedyController()
        self.fallback = GreedyController()
        self.sensor, self.task = sensor, task
        self.stop_rule = StopRule(stop_config, sensor)
        self.map = SemanticMap(map_config, sensor)
        self.config = config
        self.required_sensors = frozenset(perception.required_sensors)
        # Seconds spent per stage since construction (``beyond bench agent``); not reset per episode.
        self.stage_seconds: defaultdict[str, float] = defaultdict(float)
        self.behaviours = (self._stop_at_target, self._stop_on_the_last_step, self._continue_recovery,
                           self._recover_if_stuck, self._level_camera, self._look_up_at_target_within_reach,
                           self._look_around, self._navigate)
        self.reset()

    def reset(self) -> None:
        self.perception.reset()
        self.goal_selector.reset()
        self.controller.reset()
        self.map.reset()
        self.steps = 0
        self.last_action = None
        self.last_behaviour = None
        self.last_gps = None
        self.last_labels = None  # the last frame's per-pixel task ids (for pictures)
        # What the last STOP rested on: {"mask": (H, W) the target pixels within reach that fired
        # it, "pixels": their count, "frame_pixels": the count before the map's votes} (failure analysis)
        self.stop_evidence = None
        self.global_goal = None
        self.local_goal = None
        self.path = None
        self.pitch = 0.0  # the camera tilt this agent's LOOK_UP / LOOK_DOWN actions have set
        self.collisions_in_a_row = 0
        self.local_planner_stops = 0
        self.greedy_takeovers = 0
        self.collision_clears = 0
        self.vetoed_stops = 0  # stops the perception's stop check turned down
        self.unconfirmed_stops = 0  # stops the second view did not confirm (ModularAgentConfig.confirm_stop)
        # Episodic (forward, right) centres of map cells, (N, 2): they stay put when the map re-centres.
        self._confirming = None  # after a confirmation turn: the cells the first view fired on
        self._set_aside = None  # the cells of unconfirmed stops (confirm_stop), or None
        self._set_aside_step = 0  # the step they were set aside on
        self._collision_points: list[tuple[float, float]] = []  # episodic points marked by collisions
        self._greedy_steps_left = 0
        # gps at the last planner_patience navigation steps of a learned planner
        self._nav_positions: deque[np.ndarray] = deque(maxlen=self.config.planner_patience)
        self.recovery: list[int] = []
        self._last_look = -10**9

    # ---- one step ------------------------------------------------------------------------------
    def act(self, observations: dict) -> dict:
        return self.act_perceived(self.perceive(observations))

    def act_perceived(self, step: Step) -> dict:
        """The second half of ``act``: the first behaviour that has an action gives it
        (``last_behaviour`` names it)."""
        for behaviour in self.behaviours:
            action = behaviour(step)
            if action is not None:
                break
        return self._finish_step(action, behaviour.__name__.lstrip("_"))

    def _finish_step(self, action: int, behaviour: str) -> dict:
        """What every step does once a behaviour has given its action (``behaviour`` its name)."""
        self.last_behaviour = behaviour
        if action in (LOOK_UP, LOOK_DOWN):
            self.pitch += math.radians(self.task.tilt_angle) * (1 if action == LOOK_UP else -1)
        executed = getattr(self.controller, "executed", None)
        if executed is not None:  # a learned planner's previous-action input is what was really done
            executed(action)
        self.last_action = action
        return {"action": int(action)}

    def perceive(self, observations: dict) -> Step:
        """Segments the frame, marks a blocked step and updates the map: the first half of ``act``
        (a training environment reads the map in between, before the global decision)."""
        target = int(np.asarray(observations["objectgoal"]).reshape(-1)[0])
        gps = np.asarray(observations["gps"], dtype=np.float64)
        compass = float(np.asarray(observations["compass"]).reshape(-1)[0])
        depth = self.sensor.depth_as_normalised(observations["depth"])
        if depth is not observations["depth"]:
            observations = {**observations, "depth": depth}
        t0 = time.perf_counter()
        labels, stop_labels = self.perception.segment(observations)
        self.last_labels = labels
        t1 = time.perf_counter()
        if (self.last_action == MOVE_FORWARD and self.last_gps is not None
                and np.hypot(*(gps - self.last_gps)) < 0.5 * self.task.forward_step):
            self._mark_collision(self.last_gps, gps, compass)
            self.collisions_in_a_row += 1
        elif self.last_action == MOVE_FORWARD:
            self.collisions_in_a_row = 0
        self.map.update(depth, labels, gps, compass, self.pitch)
        t2 = time.perf_counter()
        self.stage_seconds["segmentation"] += t1 - t0
        self.stage_seconds["map"] += t2 - t1
        self.last_gps = gps
        self.steps += 1
        return Step(observations, depth, stop_labels, target, gps, compass)

    def _mark_collision(self, last_gps, gps, compass) -> None:
        """A blocked forward step is evidence of an obstacle that depth may have missed: mark the
        cells just beyond the contact point (the agent's radius past where it stopped)."""
        cos_t, sin_t = math.cos(compass), math.sin(compass)
        moved = float(np.hypot(*(gps - last_gps)))
        for ahead in (moved + 0.2, moved + 0.25):
            for side in np.linspace(-0.15, 0.15, 5):
                df, dr = body_to_episodic(cos_t, sin_t, ahead, float(side))
                row, col = self.map.episodic_to_cell(last_gps[0] + df, last_gps[1] + dr)
                if self.map.in_map(row, col):
                    self.map.grid[OBSTACLE, row, col] = 1
                    self.map.grid[OCCUPIED, row, col] = 1
                    self._collision_points.append((float(last_gps[0] + df), float(last_gps[1] + dr)))

    def _clear_collision_marks(self) -> None:
        """Removes the cells that only collisions marked (the depth camera marks real obstacles
        again as soon as it sees them): marks left by bumps into furniture legs or door frames can
        close a doorway on the map for good."""
        if not self._collision_points:
            return
        rows, cols = self.map.episodic_to_cell(*np.array(self._collision_points).T)
        n = self.map.config.size
        inside = (rows >= 0) & (rows < n) & (cols >= 0) & (cols < n)
        rows, cols = rows[inside], cols[inside]
        labelled = self.map.grid[1:OCCUPIED, rows, cols].any(axis=0)  # a category there: depth saw it
        self.map.grid[OBSTACLE, rows[~labelled], cols[~labelled]] = 0
        self.map.grid[OCCUPIED, rows[~labelled], cols[~labelled]] = 0
        self._collision_points.clear()
        self.collision_clears += 1

    # ---- the behaviours, in the order they are tried (None: not mine to decide) ---------------------
    def _stop_at_target(self, step: Step) -> int | None:
        t0 = time.perf_counter()
        confirming, self._confirming = self._confirming, None
        c = self.config
        if self._set_aside is not None and c.confirm_release and self.steps - self._set_aside_step >= c.confirm_release:
            self.goal_selector.restore(self.map, self._set_aside_mask())
            self._set_aside = None
        try:
            min_pixels = None if confirming is None else \
                max(1, round(self.stop_rule.config.min_pixels * c.confirm_pixels_share))
            fired, frame, checked = self._stop_evidence(step, min_pixels)
            if fired is None:
                if confirming is not None:  # the second view did not fire: not the target
                    self.unconfirmed_stops += 1
                    self._set_aside_cells(confirming)
                return None
            self.stop_evidence = {"mask": fired, "pixels": int(fired.sum()), "frame_pixels": int(frame.sum())}
            if checked is not None:
                self.stop_evidence["check"] = checked
            confidence = self.perception.stop_confidence()
            if confidence is not None:  # the network's mean probability over the pixels that fired
                self.stop_evidence["confidence"] = float(np.asarray(confidence)[fired].mean())
            if confirming is not None:
                self.stop_evidence["confirmed"] = True
            elif c.confirm_stop and self.unconfirmed_stops < c.confirm_attempts and self.steps < self.task.max_steps:
                self._confirming = self._cell_points(self._target_cells_of(step, fired))
                _, u = np.nonzero(fired)
                return TURN_RIGHT if u.mean() + 0.5 > fired.shape[1] / 2 else TURN_LEFT
            return STOP
        finally:
            self.stage_seconds["stop_rule"] += time.perf_counter() - t0

    def _stop_evidence(self, step: Step, min_pixels: int | None = None):
        """(the target pixels within reach that fire the stop rule on this frame, or None; the
        frame's own before the votes; the perception's stop check's probability, or None), with
        ``min_pixels`` instead of the rule's when given: the second opinion, the votes, the
        set-aside cells and the stop check only take pixels away, so they are consulted only when
        the frame alone says STOP."""
        rule = self.stop_rule
        frame, labels = rule.agreed_evidence(step.depth, step.stop_labels, step.target, self.pitch,
                                             self.perception.second_opinion, min_pixels)
        if frame is None:
            return None, None, None
        fired = frame
        if self.map.config.label_votes or self._set_aside is not None:
            fired = rule.evidence(step.depth, self._confirmed_by_votes(step, labels), step.target, self.pitch,
                                  min_pixels)
            if fired is None:
                return None, None, None
        checked = self.perception.check_stop(step.target, self.pitch)
        if checked is not None and checked < self.perception.check_threshold:
            self.vetoed_stops += 1
            return None, None, None
        return fired, frame, checked

    def _target_cells_of(self, step: Step, mask: np.ndarray) -> np.ndarray:
        """(size, size) bool: the map cells of the points the pixels of ``mask`` see."""
        _, _, rows, cols = self.map.pixel_cells(step.depth, mask, step.gps, step.compass, self.pitch)
        return self._cells_mask(rows, cols)

    def _cells_mask(self, rows, cols) -> np.ndarray:
        """(size, size) bool: the cells (rows, cols) that lie on the map."""
        n = self.map.config.size
        inside = (rows >= 0) & (rows < n) & (cols >= 0) & (cols < n)
        cells = np.zeros((n, n), dtype=bool)
        cells[rows[inside], cols[inside]] = True
        return cells

    def _cell_points(self, cells: np.ndarray) -> np.ndarray:
        """(N, 2) episodic centres of the set cells of ``cells``."""
        return np.stack(self.map.cell_to_episodic(*np.nonzero(cells)), axis=1)

    def _set_aside_mask(self) -> np.ndarray:
        """(size, size) bool: the set-aside cells on the map as it is now."""
        return self._cells_mask(*self.map.episodic_to_cell(self._set_aside[:, 0], self._set_aside[:, 1]))

    def _set_aside_cells(self, confirming: np.ndarray) -> None:
        """Sets aside the cells of an unconfirmed STOP (``confirming``: their episodic centres,
        taken the step before), widened by ``confirm_radius``, for the stop rule and the goal
        selector."""
        fired = self._cells_mask(*self.map.episodic_to_cell(confirming[:, 0], confirming[:, 1]))
        grown = inflate(fired, self.config.confirm_radius / self.map.config.resolution)
        self._set_aside = self._cell_points(grown if self._set_aside is None else grown | self._set_aside_mask())
        self._set_aside_step = self.steps
        self.goal_selector.set_aside(self.map, grown)

    def _stop_on_the_last_step(self, step: Step) -> int | None:
        # The last action of the episode (the task's step limit): without STOP it is a time-out, a
        # failure; STOP next to a mapped target may still be a success. Any cell labelled with it
        # counts, confirmed by the votes or not: nothing is left to lose (a towel on a wall seen
        # from close by is outvoted by the wall around it).
        if not self.config.last_step_stop or self.steps < self.task.max_steps:
            return None
        reach_cells = self.stop_rule.config.reach / self.map.config.resolution
        if not mapped_target_within_reach(self.map.grid[category_channel(step.target)] > 0,
                                          self.map.grid[OCCUPIED] > 0, self.map.agent_cell(), reach_cells):
            return None
        self.stop_evidence = {"mask": None, "pixels": 0, "frame_pixels": 0, "last_step": True}
        return STOP

    def _confirmed_by_votes(self, step: Step, labels: np.ndarray) -> np.ndarray:
        """``labels`` (the stop labels) with the target's pixels kept only where the map's votes
        (this frame's included) confirm the target, if the map has votes: a neighbouring seat that
        the network calls a sofa in this frame, but a seat in the other views of it, no longer
        counts as the sofa within reach; and never in cells set aside by an unconfirmed STOP.
        Pixels nearer than the depth sensor's minimum have no point on the map and keep their label."""
        mask = labels == step.target
        if not mask.any():
            return labels
        v, u, rows, cols = self.map.pixel_cells(step.depth, mask, step.gps, step.compass, self.pitch)
        n = self.map.config.size
        inside = (rows >= 0) & (rows < n) & (cols >= 0) & (cols < n)
        unconfirmed = np.ones(len(v), dtype=bool)
        if self.map.config.label_votes:
            unconfirmed[inside] = ~self.map.confirmed(step.target, rows[inside], cols[inside])
        else:
            unconfirmed[inside] = False
        if self._set_aside is not None:  # the cells of unconfirmed STOPs (confirm_stop)
            unconfirmed[inside] |= self._set_aside_mask()[rows[inside], cols[inside]]
        out = np.array(labels, copy=True)
        out[v[unconfirmed], u[unconfirmed]] = -1
        return out

    def _continue_recovery(self, step: Step) -> int | None:
        return self.recovery.pop(0) if self.recovery else None

    def _recover_if_stuck(self, step: Step) -> int | None:
        if self.collisions_in_a_row < self.config.stuck_collisions:
            return None
        # Still blocked after marking the map: turn away (90 deg, alternating sides) and step.
        self.collisions_in_a_row = 0
        side = TURN_LEFT if (self.steps // 7) % 2 == 0 else TURN_RIGHT
        self.recovery = [side, side, MOVE_FORWARD]
        return side

    def _level_camera(self, step: Step) -> int | None:
        # Looked up at a target within reach and it was not there: back to level.
        if self.pitch == 0.0:
            return None
        return LOOK_DOWN if self.pitch > 0 else LOOK_UP

    def _look_up_at_target_within_reach(self, step: Step) -> int | None:
        # Within reach of a mapped target the level camera does not see (a picture above, seen from
        # close by): look up so that the stop rule can check it.
        if self.steps - self._last_look <= self.config.look_cooldown:
            return None
        reach_cells = self.stop_rule.config.reach / self.map.config.resolution
        if not mapped_target_within_reach(self.map.grid[category_channel(step.target)] > 0,
                                          self.map.grid[OCCUPIED] > 0, self.map.agent_cell(), reach_cells):
            return None
        self._last_look = self.steps
        return LOOK_UP

    def _look_around(self, step: Step) -> int | None:
        return TURN_LEFT if self.steps <= self.config.initial_turns else None

    def _navigate(self, step: Step) -> int:
        self._update_goal_selector(step)
        return self._plan_and_control(step)

    def _update_goal_selector(self, step: Step) -> None:
        t0 = time.perf_counter()
        self.goal_selector.update(self.map, step.target)
        self.stage_seconds["goal_selection"] += time.perf_counter() - t0

    def _plan_and_control(self, step: Step) -> int:
        """A* to the selector's goal (on the comfortable, then the tight inflation) and the local
        controller's action toward the local goal along the path."""
        c, res = self.config, self.map.config.resolution
        start = self.map.agent_cell()
        reach_cells = self.stop_rule.config.reach / res
        t0 = time.perf_counter()
        choice = None
        for inflation in (c.inflation, c.tight_inflation):
            # The tight inflation is the fallback for an agent hemmed in by furniture (a pocket
            # between chair legs or gym equipment) where the comfortable margin leaves no way out.
            obstacles = inflate(self.map.grid[OCCUPIED] > 0, inflation / res)
            goal = self.goal_selector.select(self.map, step.target, obstacles)
            if goal is None:
                continue
            result = plan(obstacles, start, goal)
            choice = (goal, result, obstacles)
            if result.reached_goal or math.hypot(result.target[0] - goal[0], result.target[1] - goal[1]) <= reach_cells:
                break
        if choice is None:
            # Nothing to go to: the map may have closed a way out (collision marks), or set aside
            # every target; open both up again for the next step.
            self._clear_collision_marks()
            self.goal_selector.no_goal()
            self.global_goal = None
            return TURN_LEFT
        goal, result, obstacles = choice
        self.global_goal = goal
        self.path = result.path
        at_nearest = len(result.path) < 2
        if at_nearest:
            # At the reachable cell nearest the goal: face the goal itself.
            local = goal
        else:
            local = local_goal_cell(result.path, c.local_goal_distance / res, free=~obstacles)
        self.local_goal = local
        pointgoal = episodic_polar(step.gps, step.compass, self.map.cell_to_episodic(*local))
        t1 = time.perf_counter()
        self.stage_seconds["astar"] += t1 - t0
        learned = not isinstance(self.controller, GreedyController)
        if learned and (at_nearest or self._greedy_takes_over(step)):
            # The greedy controller walks into what blocks the goal, and the collision marks
            # the map (a learned planner that never collides would wait there for ever).
            action = int(self.fallback.act(pointgoal))
        else:
            action = int(self.controller.act(pointgoal, step.observations))
        self.stage_seconds["planner"] += time.perf_counter() - t1
        if action == STOP:
            # A learned planner's STOP means "local goal reached", never the end of the episode
            # (only the stop rule ends it, SPEC.md 6.1): re-plan to the path's end and take the
            # greedy step toward it.
            self.local_planner_stops += 1
            end = tuple(int(v) for v in result.path[-1]) if len(result.path) else goal
            self.local_goal = end
            action = self.fallback.act(episodic_polar(step.gps, step.compass, self.map.cell_to_episodic(*end)))
        return action

    def _greedy_takes_over(self, step: Step) -> bool:
        """Whether the greedy controller acts instead of the learned planner this step (see
        ``ModularAgentConfig.planner_patience``)."""
        c = self.config
        self._nav_positions.append(step.gps)
        if self._greedy_steps_left > 0:
            self._greedy_steps_left -= 1
            return True
        if len(self._nav_positions) == c.planner_patience:
            moved = max(float(np.hypot(*(p - self._nav_positions[0]))) for p in self._nav_positions)
            if moved < c.planner_min_progress and c.greedy_takeover > 0:
                self.greedy_takeovers += 1
                self._greedy_steps_left = c.greedy_takeover - 1
                self._nav_positions.clear()
                return True
        return False

    def debug_state(self) -> dict:
        from beyond.perception.ground_truth import GroundTruthPerception

        return {"map": self.map.grid, "agent_cell": self.map.agent_cell(), "global_goal": self.global_goal,
                "local_goal": self.local_goal, "path": self.path, "explored": self.map.explored,
                "labels": self.last_labels,
                "labels_source": "ground truth" if isinstance(self.perception, GroundTruthPerception) else "learned"}
