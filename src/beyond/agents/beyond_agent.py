"""The BEyond agent (SPEC.md section 5): perception -> map -> learned global policy -> A* -> local
planner -> action, with the shared stop rule as the only source of STOP.

The global policy looks at the agent-centred map crop (``beyond.policies.global_policy``), the
target and the compass, and outputs a point y in [0, 1]^2, decoded (``beyond.policies.
goal_decoding``) into a global goal:

- Cartesian: a cell of the crop; A* plans to it (or to the reachable cell nearest it) on the
  occupied channel and the local planner follows the path, as for the frontier agent.
- Polar: (rho, phi) from the agent, planned to with A* like a Cartesian goal (``polar_planning=
  "astar"``, the default), or handed to the local planner directly as the paper does
  (``"direct"``: with the previous policy head the planner walked at walls between it and goals
  it could not see, 0.33 success against 0.78 with A*; with the path prior's nearby goals the two
  are level, docs/models/beyond_policy.md).

The goal is kept as an episodic point, so it stays where it was chosen when the map re-centres. A
new decision comes every ``decision_interval`` steps (1 by default: the paper's every step, as the
policies were trained; ``beyond+k10``: every 10), or sooner once the goal is reached. With
``target_handover`` (a switch), a mapped target of the episode's category takes over from the
policy's goal, as in the frontier agent (its false-detection give-up included).

``policy`` may be None: a training environment (``beyond.rl.global_policy_env``) then makes the
decisions. One code path decides when a decision is taken, in training and in evaluation alike:
navigation (``_navigate``, after the goal selector's update) asks for one; with a policy the agent
decides there, without one ``act_perceived`` raises ``DecisionNeeded`` and the environment reads
``policy_observation``, calls ``set_goal`` and then ``resume`` for the rest of that step. Steps on
which the stop rule, a recovery, the camera or a look up act ask for no decision.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass

import numpy as np
import torch

from beyond.agents.factory import POLAR_PLANNING, STALL_GOALS
from beyond.agents.frontier import FrontierGoalSelector
from beyond.agents.modular import GoalSelector, ModularAgent, ModularAgentConfig, Step
from beyond.agents.stop_rule import StopRuleConfig
from beyond.mapping.semantic_map import MapConfig, SemanticMap, mark_disk, shift_cells
from beyond.perception.base import Perception
from beyond.policies.goal_decoding import DECODINGS, decode_cartesian, decode_polar
from beyond.sim.actions import STOP, TURN_LEFT
from beyond.sim.config import SensorConfig, TaskConfig
from beyond.sim.geometry import episodic_polar, polar_to_episodic



class DecisionNeeded(Exception):
    """A BeyondAgent without a policy reached a step that needs a global decision: set_goal(y),
    then resume(step)."""


@dataclass(frozen=True)
class BeyondAgentConfig:
    SECTION = "beyond"

    decoding: str = "cartesian"
    # simulator steps between two decisions: 1, the paper's and the shipped policies' training
    # (`beyond+k10`: every 10; with the nearest-frontier-by-path prior, on val 10-19 every step gave
    # SPL 0.57 / 0.54 (cartesian / polar) against 0.48 / 0.48 every 10 steps: a goal held for 10
    # steps goes stale as the frontier moves)
    decision_interval: int = 1
    target_handover: bool = True  # a mapped target takes over from the policy's goal
    max_rho: float = 6.4  # polar: metres for y[0] = 1 (half the 12.8 m crop: the edge of what it sees)
    polar_planning: str = "astar"  # astar: A* to the polar goal; direct: to the local planner (the paper)
    goal_reached: float = 0.5  # metres: a goal this close asks for the next decision early
    # At the reachable cell nearest a goal it cannot reach (a frontier past a gap narrower than
    # the planner's inflation) for give_up_steps steps, the agent counts the cells within
    # give_up_radius of that goal as explored in the policy's input: the frontier there goes, and
    # the prior moves on (on val, without it, the agent bumped there for 350 steps).
    give_up_steps: int = 8
    give_up_radius: float = 0.6
    # ... also when the goal is within goal_reached but the path ends more than give_up_gap
    # metres from it (a frontier beside furniture: each decision picks it again from where the
    # agent stands, and the agent turns on the spot between neighbouring cells of it).
    give_up_gap: float = 0.2
    # An agent that has not moved stall_distance metres in stall_steps navigation steps (a
    # decision every step flipping between two goals on opposite sides, the agent turning to each
    # in turn) keeps its next goal for commit_steps steps, or until it is reached or its path ends.
    # With stall_goal "frontier" that goal is the frontier agent's (the nearest frontier by path)
    # instead of the policy's next one: a policy flipping between two far cells is likely to pick
    # one of the two again. Off (0) by default: on val 0-9 with learned labels, 30 steps kept on
    # the policy's goal cost beyond-polar 3 episodes (0.840 / 0.458 against 0.870 / 0.472) and
    # beyond one (docs/models/beyond_policy.md).
    stall_steps: int = 0
    stall_distance: float = 0.75
    commit_steps: int = 20
    stall_goal: str = "frontier"
    # A decision within goal_reached of the agent says "nothing here to go to" (with no frontier
    # in reach the prior's best cell is the agent's own, and the agent turned on the spot there
    # for 150 steps on held-out episode 10): that decision goes to the frontier agent's goal instead,
    # the nearest frontier by path, or, with none, to the agent's no-goal handling (collision
    # marks cleared, a turn).
    frontier_fallback: bool = True
    deterministic: bool = True  # the Gaussian's mean (evaluation); False samples

    def __post_init__(self):
        if self.decoding not in DECODINGS:
            raise ValueError(f"beyond.decoding must be one of {', '.join(DECODINGS)}, got {self.decoding!r}")
        if self.polar_planning not in POLAR_PLANNING:
            raise ValueError(f"beyond.polar_planning must be one of {', '.join(POLAR_PLANNING)}, "
                             f"got {self.polar_planning!r}")
        if isinstance(self.decision_interval, bool) or not isinstance(self.decision_interval, int) \
                or self.decision_interval < 1:
            raise ValueError(f"beyond.decision_interval must be an integer >= 1, got {self.decision_interval!r}")
        if not (self.max_rho > 0 and self.goal_reached > 0 and self.give_up_gap > 0):
            raise ValueError("beyond.max_rho, beyond.goal_reached and beyond.give_up_gap must be > 0")
        if isinstance(self.give_up_steps, bool) or not isinstance(self.give_up_steps, int) \
                or self.give_up_steps < 1 or not self.give_up_radius > 0:
            raise ValueError(f"beyond.give_up_steps must be an integer >= 1 and beyond.give_up_radius > 0, "
                             f"got {self.give_up_steps!r}, {self.give_up_radius!r}")
        for name in ("stall_steps", "commit_steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"beyond.{name} must be an integer >= 0 (0: off), got {value!r}")
        if not self.stall_distance > 0:
            raise ValueError(f"beyond.stall_distance must be > 0, got {self.stall_distance!r}")
        if self.stall_goal not in STALL_GOALS:
            raise ValueError(f"beyond.stall_goal must be one of {', '.join(STALL_GOALS)}, got {self.stall_goal!r}")


class PolicyGoalSelector(GoalSelector):
    """The policy's goal (an episodic point set by ``set_goal_point``) as a map cell; with the
    hand-over, the frontier selector's mapped target instead, when there is one."""

    def __init__(self, target_handover: bool = True):
        self.target_handover = target_handover
        self.frontier = FrontierGoalSelector()
        self.reset()

    def reset(self) -> None:
        self.frontier.reset()
        self.goal_point: tuple[float, float] | None = None
        # this decision's goal is the frontier selector's (BeyondAgentConfig.frontier_fallback)
        self.use_frontier = False

    def update(self, semantic_map: SemanticMap, target: int) -> None:
        self.frontier.update(semantic_map, target)

    def set_aside(self, semantic_map: SemanticMap, cells: np.ndarray) -> None:
        self.frontier.set_aside(semantic_map, cells)

    def restore(self, semantic_map: SemanticMap, cells: np.ndarray) -> None:
        self.frontier.restore(semantic_map, cells)

    @property
    def handing_over(self) -> bool:
        return self.target_handover and self.frontier.mapped_target is not None

    def select(self, semantic_map: SemanticMap, target: int, obstacles: np.ndarray):
        if self.handing_over:
            return self.frontier.mapped_target
        if self.use_frontier:
            return self.frontier.select(semantic_map, target, obstacles)
        if self.goal_point is None:
            return None
        n = semantic_map.config.size
        row, col = semantic_map.episodic_to_cell(*self.goal_point)
        return min(max(row, 0), n - 1), min(max(col, 0), n - 1)

    def no_goal(self) -> None:
        self.frontier.no_goal()


class BeyondAgent(ModularAgent):
    name = "beyond"

    def __init__(self, policy=None, perception: Perception | None = None, *, sensor: SensorConfig = SensorConfig(),
                 task: TaskConfig = TaskConfig(), beyond: BeyondAgentConfig = BeyondAgentConfig(),
                 config: ModularAgentConfig = ModularAgentConfig(), stop_config: StopRuleConfig = StopRuleConfig(),
                 map_config: MapConfig = MapConfig(), controller=None, seed: int = 0, policy_config=None):
        from beyond.perception.ground_truth import GroundTruthPerception

        self.beyond = beyond
        self.seed = int(seed)  # the Gaussian's samples when not deterministic
        self.policy = policy
        if policy is not None:
            pc = policy.config
            if pc.decoding != beyond.decoding:
                raise ValueError(f"a {pc.decoding} policy cannot drive a {beyond.decoding} agent")
            if pc.crop != map_config.crop:
                raise ValueError(f"the policy was trained on {pc.crop}-cell crops, the map gives {map_config.crop}")
            half_side = map_config.crop * map_config.resolution / 2.0
            if pc.decoding == "polar" and pc.head == "spatial" and not math.isclose(beyond.max_rho, half_side):
                raise ValueError(f"a spatial polar policy reads rho = 1 at half the crop ({half_side} m): "
                                 f"beyond.max_rho is {beyond.max_rho}")
        self.name = "beyond" if beyond.decoding == "cartesian" else "beyond-polar"
        from beyond.policies.global_policy import GlobalPolicyConfig

        # The policy's input geometry; a training environment's agent has no policy of its own and
        # takes the trained network's config (``policy_config``), so its observations fit the network.
        if policy is not None and policy_config is not None and policy_config != policy.config:
            raise ValueError("policy_config must be the policy's own config (or None)")
        self.policy_config = policy.config if policy is not None else (
            policy_config or GlobalPolicyConfig(decoding=beyond.decoding, crop=map_config.crop))
        if self.policy_config.decoding != beyond.decoding or self.policy_config.crop != map_config.crop:
            raise ValueError(f"policy_config is of a {self.policy_config.decoding} policy on {self.policy_config.crop}-"
                             f"cell crops; the agent is {beyond.decoding} on {map_config.crop}-cell crops")
        super().__init__(perception or GroundTruthPerception(), PolicyGoalSelector(beyond.target_handover),
                         sensor=sensor, task=task, controller=controller, stop_config=stop_config,
                         map_config=map_config, config=config)

    def reset(self) -> None:
        super().reset()
        self.decided_at: int | None = None
        self.goal_done = True
        self.decisions = 0
        self.goal_output = None  # the policy's last y in [0, 1]^2
        self.given_up = None  # map-aligned bool mask (see BeyondAgentConfig.give_up_steps)
        self._given_up_origin = None
        self._steps_short_of_goal = 0
        self.give_ups = 0
        self._stall_positions: deque[np.ndarray] = deque(maxlen=max(self.beyond.stall_steps, 1))
        self._committed_until = -1  # the step up to which the current goal is kept (after a stall)
        self.stalls = 0
        self.frontier_fallbacks = 0
        # What the policy decided, for pictures (episodic points, so they stay put when the map
        # re-centres): every decision's goal and step, and the last decision's Gaussian.
        self.goal_history: list[tuple[float, float, int]] = []
        self.gaussian: dict | None = None
        self.generator = torch.Generator().manual_seed(self.seed)
        if self.policy is not None:
            self.hidden = self.policy.initial_hidden(1)
            self.mask = torch.zeros(1)

    # ---- decisions ------------------------------------------------------------------------------
    @property
    def wants_decision(self) -> bool:
        """No goal yet, the goal reached, or ``decision_interval`` steps since the last decision
        (and no commitment after a stall holds the goal)."""
        if self.decided_at is None or self.goal_done:
            return True
        return (self.steps - self.decided_at >= self.beyond.decision_interval
                and self.steps >= self._committed_until)

    @property
    def handing_over(self) -> bool:
        return self.goal_selector.handing_over

    def policy_observation(self, target: int) -> dict:
        """The policy's input from the current map: ``map`` uint8 (C, h, w), ``objectgoal`` (1,)
        int64, ``compass`` (1,) float32 (``beyond.policies.global_policy.policy_input``)."""
        from beyond.policies.global_policy import policy_input

        return {"map": policy_input(self.map, target, self.policy_config, self._aligned_given_up()),
                "objectgoal": np.array([target], dtype=np.int64),
                "compass": np.array([self.map.pose[2]], dtype=np.float32)}

    def _anchor(self) -> tuple:
        """What decoding an output needs of the current pose: the agent's cell centre (episodic),
        its gps and compass."""
        return self.map.cell_to_episodic(*self.map.agent_cell()), tuple(self.map.pose[:2]), float(self.map.pose[2])

    def output_point(self, y, anchor: tuple | None = None) -> tuple[float, float]:
        """The episodic point of policy output ``y`` in [0, 1]^2 from the pose ``anchor``
        (``_anchor``; default the current one), not rounded to a cell (for pictures; ``set_goal``
        rounds a Cartesian goal to its cell)."""
        y = np.asarray(y, dtype=np.float64).reshape(2)
        (forward, right), gps, compass = anchor or self._anchor()
        if self.beyond.decoding == "cartesian":  # the crop cell y * (crop - 1), the agent at crop // 2
            crop, res = self.map.config.crop, self.map.config.resolution
            return forward + (crop // 2 - y[0] * (crop - 1)) * res, right + (y[1] * (crop - 1) - crop // 2) * res
        rho, phi = decode_polar(y, self.beyond.max_rho)
        point = polar_to_episodic(gps, compass, rho, phi)
        return float(point[0]), float(point[1])

    def set_goal(self, y) -> None:
        """Decodes the policy's output ``y`` in [0, 1]^2 into the goal (an episodic point)."""
        gps = self.map.pose[:2]
        if self.beyond.decoding == "cartesian":
            cell = decode_cartesian(y, self.map.agent_cell(), self.map.config.crop, self.map.config.size)
            point = self.map.cell_to_episodic(*cell)
        else:
            point = self.output_point(y)
        self.goal_selector.goal_point = (float(point[0]), float(point[1]))
        self.goal_history.append((float(point[0]), float(point[1]), self.steps))
        self.goal_output = np.asarray(y, dtype=np.float64).reshape(2).copy()
        self.decided_at = self.steps
        self.goal_done = False
        self.decisions += 1
        # A goal at the agent's own feet: this decision goes to the nearest frontier instead.
        near = math.hypot(point[0] - gps[0], point[1] - gps[1]) < self.beyond.goal_reached
        self.goal_selector.use_frontier = self.beyond.frontier_fallback and bool(near)
        self.frontier_fallbacks += int(self.goal_selector.use_frontier)

    def _decide(self, step: Step) -> None:
        t0 = time.perf_counter()
        obs = self.policy_observation(step.target)
        tens = {"map": torch.from_numpy(obs["map"])[None], "objectgoal": torch.from_numpy(obs["objectgoal"]),
                "compass": torch.from_numpy(obs["compass"])}
        try:
            with torch.inference_mode():
                action, _, _, self.hidden, mean = self.policy.sample_with_mean(
                    tens, self.hidden, self.mask, generator=self.generator, deterministic=self.beyond.deterministic)
        except FloatingPointError as e:
            raise FloatingPointError(f"global policy at step {self.steps} (decision {self.decisions + 1}): {e}") from None
        self.mask = torch.ones(1)
        std = torch.exp(self.policy.log_std.detach()).double().numpy()
        # kept for pictures; decoded only when one is drawn (debug_state), not on every decision
        self.gaussian = {"mean": mean[0].double().numpy(), "std": std, "anchor": self._anchor()}
        self.set_goal(torch.sigmoid(action[0]).double().numpy())
        self.stage_seconds["policy"] += time.perf_counter() - t0

    def _gaussian_points(self, mean: np.ndarray, std: np.ndarray, anchor: tuple, n: int = 32) -> dict:
        """The Gaussian's mean and its 1-sigma ellipse (``n`` points) in pre-sigmoid space, each
        pushed through the sigmoid and the decoding (from the decision's pose ``anchor``) to an
        episodic point."""
        t = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
        ring = mean[None] + std[None] * np.stack([np.cos(t), np.sin(t)], axis=1)
        sig = lambda u: 1.0 / (1.0 + np.exp(-u))  # noqa: E731
        return {"mean": self.output_point(sig(mean), anchor),
                "contour": [self.output_point(sig(u), anchor) for u in ring]}

    # ---- navigation -----------------------------------------------------------------------------
    def _navigate(self, step: Step) -> int:
        self._update_goal_selector(step)
        if self.wants_decision and not self.handing_over:
            if self.policy is None:
                raise DecisionNeeded()  # the training environment decides, then resume(step)
            self._decide(step)
        return self._navigate_to_goal(step)

    def resume(self, step: Step) -> dict:
        """After ``DecisionNeeded`` and ``set_goal``: the rest of this step (``act_perceived``'s
        result)."""
        if self.wants_decision and not self.handing_over:
            raise RuntimeError("resume() needs set_goal() first: the step is still waiting for its decision")
        return self._finish_step(self._navigate_to_goal(step), "navigate")

    def _navigate_to_goal(self, step: Step) -> int:
        b = self.beyond
        if b.decoding == "polar" and b.polar_planning == "direct" and not self.handing_over:
            return self._to_polar_goal(step)
        action = self._plan_and_control(step)
        if not self.handing_over:
            self._count_unreachable_goal(step)
            self._check_stall(step)
            at_path_end = self.path is not None and len(self.path) < 2
            if at_path_end or self._goal_distance(step) < b.goal_reached:
                self.goal_done = True
        return action

    def _aligned_given_up(self) -> np.ndarray | None:
        """The given-up mask, shifted with the map when it has re-centred (None before any)."""
        if self.given_up is None:
            return None
        dr = self.map.origin[0] - self._given_up_origin[0]
        dc = self.map.origin[1] - self._given_up_origin[1]
        if dr or dc:
            shift_cells(self.given_up[None], dr, dc)
            self._given_up_origin = self.map.origin
        return self.given_up

    def _count_unreachable_goal(self, step: Step) -> None:
        """Counts the steps spent at the end of a path that stops short of the policy's goal (farther
        than ``goal_reached`` from the agent, or ``give_up_gap`` from the path's end), and
        past ``give_up_steps`` marks the goal's surroundings as given up."""
        b = self.beyond
        a = self.map.agent_cell()
        short = False
        if self.path is not None and self.global_goal is not None:
            end = (int(self.path[-1][0]), int(self.path[-1][1])) if len(self.path) else a
            at_end = len(self.path) < 2 or max(abs(end[0] - a[0]), abs(end[1] - a[1])) <= 2
            gap = math.hypot(end[0] - self.global_goal[0], end[1] - self.global_goal[1])
            short = at_end and (self._goal_distance(step) > b.goal_reached
                                or gap * self.map.config.resolution > b.give_up_gap)
        if not short:
            self._steps_short_of_goal = 0
            return
        self._steps_short_of_goal += 1
        if self._steps_short_of_goal < b.give_up_steps:
            return
        self._steps_short_of_goal = 0
        self.give_ups += 1
        n = self.map.config.size
        if self._aligned_given_up() is None:
            self.given_up = np.zeros((n, n), dtype=bool)
            self._given_up_origin = self.map.origin
        mark_disk(self.given_up, self.global_goal, int(math.ceil(b.give_up_radius / self.map.config.resolution)))

    def _check_stall(self, step: Step) -> None:
        """After ``stall_steps`` navigation steps within ``stall_distance`` of where they began,
        the goal decided next is kept for ``commit_steps`` steps (``wants_decision``)."""
        b = self.beyond
        if b.stall_steps == 0 or b.commit_steps == 0:
            return
        window = self._stall_positions
        window.append(np.asarray(step.gps, dtype=np.float64))
        if len(window) < b.stall_steps:
            return
        first = window[0]
        if max(float(np.hypot(*(p - first))) for p in window) >= b.stall_distance:
            return
        window.clear()
        self.stalls += 1
        self._committed_until = self.steps + b.commit_steps
        if b.stall_goal == "frontier":  # the nearest frontier leads until the commitment ends
            self.goal_selector.use_frontier = True
            self.goal_done = False
        # else the current goal is kept from here if it still stands, else the next decision's.

    def _goal_distance(self, step: Step) -> float:
        g = self.goal_selector.goal_point
        return math.hypot(g[0] - step.gps[0], g[1] - step.gps[1])

    def _to_polar_goal(self, step: Step) -> int:
        """The polar goal straight to the local planner (no A*); its STOP, or a goal within
        ``goal_reached``, ends the goal (the agent turns on the spot until the next decision)."""
        self.global_goal = self.map.episodic_to_cell(*self.goal_selector.goal_point)
        self.local_goal, self.path = self.global_goal, None
        pointgoal = episodic_polar(step.gps, step.compass, self.goal_selector.goal_point)
        if float(pointgoal[0]) < self.beyond.goal_reached:
            self.goal_done = True
            return TURN_LEFT
        t0 = time.perf_counter()
        action = int(self.controller.act(pointgoal, step.observations))
        self.stage_seconds["planner"] += time.perf_counter() - t0
        if action == STOP:
            self.local_planner_stops += 1
            self.goal_done = True
            return TURN_LEFT
        return action

    def debug_state(self) -> dict:
        """The modular agent's state, plus what the policy decided, in map cells: ``goal_history``
        [(row, col, age in steps)] of every decision, oldest first, ``policy_goal`` (the current
        decision's goal) and ``gaussian`` {"mean": (row, col), "contour": [(row, col)]} (the last
        decision's 1-sigma ellipse; None while a mapped target has taken over)."""
        cell = lambda p: tuple(int(v) for v in self.map.episodic_to_cell(p[0], p[1]))  # noqa: E731
        history = [(*cell(h), self.steps - h[2]) for h in self.goal_history]
        gaussian = None
        if self.gaussian is not None and not self.handing_over:  # a mapped target leads: no policy goal now
            points = self._gaussian_points(**self.gaussian)
            gaussian = {"mean": cell(points["mean"]), "contour": [cell(p) for p in points["contour"]]}
        point = self.goal_selector.goal_point
        return {**super().debug_state(), "decisions": self.decisions, "handing_over": self.handing_over,
                "goal_output": self.goal_output, "goal_history": history, "gaussian": gaussian,
                "policy_goal": None if point is None else cell(point)}
