"""The global policy's training environment: one RL step is one global decision.

``GlobalPolicyEnv`` runs a BEyond agent without a policy (``BeyondAgent(policy=None)``) in an
``ObjectNavEnv``. ``step(action)`` takes the policy's pre-sigmoid Gaussian sample u (2,), hands
y = sigmoid(u) to the agent as its goal for the step that asked for it (``BeyondAgent.resume``),
and steps the simulator with the agent's actions (stop rule, recoveries, A*, local planner) until
the agent asks for its next decision (``DecisionNeeded``: exactly where the deployed agent would
call its policy) or the episode ends. While a mapped target has taken over (``target_handover``),
or while the stop rule, a recovery or the camera act, no decision is asked for: those steps belong
to the decision before. ``reset`` runs the episode to its first decision (the initial look
around); an episode that ends before one (the stop rule fired at the start) is skipped, and
counted: the next step's info says how many (``look_around_episodes``) and their
``look_around_success`` / ``_spl`` sums, so the trainer's episode counts and success rates include
them.

The reward of an RL step is the sum over its simulator steps of the paper's reward
(``paper_reward``): -1e-4 per step; +1e-3 on each step on which the local planner's action is the
greedy oracle's; + the decrease of the geodesic distance to the nearest goal view point; +2.5 on
success. The oracle's action and the geodesic distance are ground truth: they feed only the
reward, never the observation (the map crop, the target, the compass).

The geodesic distance is undefined (inf) where the agent stands on no navigable cell of the
simulator's grid (its collision sliding reaches a few such spots): such a step's progress is 0,
and the next defined distance is compared with the last defined one, so the progress still sums
to the start distance minus the last one (a NaN reward from inf - inf stopped a run at update 70).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from beyond.policies.global_policy import INPUT_CHANNELS
from beyond.sim.categories import NUM_CATEGORIES


@dataclass(frozen=True)
class PaperReward:
    """The paper's reward per simulator step (SPEC.md section 5)."""

    slack: float = -1e-4
    agreement: float = 1e-3  # the local planner's action equals the greedy oracle's
    success: float = 2.5


def paper_reward_terms(prev_distance: float, distance: float, success: bool, planner_agrees: bool,
                       config: PaperReward = PaperReward()) -> dict[str, float]:
    """One simulator step's reward, term by term: ``reward_slack``, ``reward_agreement``
    (agreement * [the planner agrees with the oracle]), ``reward_progress`` (prev_distance -
    distance) and ``reward_success`` (success * [success])."""
    return {"reward_slack": config.slack, "reward_agreement": config.agreement * float(bool(planner_agrees)),
            "reward_progress": float(prev_distance) - float(distance),
            "reward_success": config.success * float(bool(success))}


def paper_reward(prev_distance: float, distance: float, success: bool, planner_agrees: bool,
                 config: PaperReward = PaperReward()) -> float:
    """One simulator step's reward: the sum of ``paper_reward_terms``."""
    return sum(paper_reward_terms(prev_distance, distance, success, planner_agrees, config).values())


def sigmoid(u) -> np.ndarray:
    u = np.asarray(u, dtype=np.float64).reshape(-1)
    return 1.0 / (1.0 + np.exp(-u))


TEACHERS = ("frontier", "oracle")  # GlobalPolicyEnv.teacher_action's (PolicyTrainConfig.teacher)


class GlobalPolicyEnv(gym.Env):
    """``agent_factory()`` builds the ``BeyondAgent`` (policy None) once; ``env_config`` is the
    simulator's (the ground-truth ``semantic_category`` sensor is switched on when the agent's
    perception needs it). ``info`` of a step adds ``sim_steps``, ``planner_agreements`` and the
    reward's terms (``reward_slack``, ``reward_agreement``, ``reward_progress``, ``reward_success``)."""

    metadata = {"render_modes": []}

    def __init__(self, env_config, dataset, agent_factory, shuffle: bool = True,
                 reward: PaperReward = PaperReward(), scene_dir: str | None = None, teacher: str = "frontier"):
        from beyond.sim.env import ObjectNavEnv

        if teacher not in TEACHERS:
            raise ValueError(f"teacher must be one of {', '.join(TEACHERS)}, got {teacher!r}")
        self.teacher = teacher
        self.agent = agent_factory()
        if self.agent.policy is not None:
            raise ValueError("the training environment makes the decisions: build the agent with policy=None")
        needs = set(self.agent.required_sensors)
        sensor = replace(env_config.sensor, **{k: True for k in needs if hasattr(env_config.sensor, k)})
        self.env = ObjectNavEnv(replace(env_config, sensor=sensor), dataset=dataset, shuffle=shuffle,
                                scene_dir=scene_dir)
        self.reward_config = reward
        k = self.agent.policy_config.input_side

        self.observation_space = spaces.Dict({
            "map": spaces.Box(0, 255, (INPUT_CHANNELS, k, k), np.uint8),  # 0/1 planes and the path plane
            "objectgoal": spaces.Box(0, NUM_CATEGORIES - 1, (1,), np.int64),
            "compass": spaces.Box(-np.pi, np.pi, (1,), np.float32),
        })
        self.action_space = spaces.Box(-np.inf, np.inf, (2,), np.float32)
        self._step = None
        self._look_around_ended: list[dict] = []  # episodes ended in the look around since the last step

    @property
    def task(self):
        return self.env.task

    def _observation(self) -> dict:
        return self.agent.policy_observation(self._step.target)

    def _start_episode(self, obs, info) -> tuple[dict, dict] | None:
        """From the simulator's first observation of an episode: resets the agent and runs its look
        around; the policy's first observation and the info, or None if the episode ended in it
        (the stop rule fired at the start)."""
        self._start_state = self.env.get_state()
        self._distance = self.env.task.distance_to_goal()  # the last defined one (a start is navigable)
        self._actions: list[list[float]] = []
        self._teacher = None
        # teacher_action calls before each decision (behaviour cloning asks before every step),
        # replayed by set_state: the teacher's selector keeps state of its own
        self._teacher_calls: list[int] = []
        self._teacher_pending = 0
        from beyond.agents.beyond_agent import DecisionNeeded

        self.agent.reset()
        self._step = self.agent.perceive(obs)
        while True:
            try:
                action = self.agent.act_perceived(self._step)["action"]
            except DecisionNeeded:
                return self._observation(), info
            obs, _, term, trunc, info = self.env.step(action)
            if term or trunc:
                self._look_around_ended.append({"success": float(info["success"]), "spl": float(info["spl"])})
                return None
            self._step = self.agent.perceive(obs)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        for _ in range(len(self.env.dataset.episodes) + 1):  # a whole pass and one more
            began = self._start_episode(*self.env.reset(seed=seed, options=options))
            if began is not None:
                return began
            if options:
                raise ValueError(f"episode {options}: it ended before its first decision")
            seed = None  # the next episode of the order
        raise ValueError(f"none of the {len(self.env.dataset.episodes)} episodes in a row asked for a decision (each "
                         "ended before one, e.g. a target mapped in the look around and handed over): nothing to train")

    def step(self, action):
        from beyond.agents.beyond_agent import DecisionNeeded
        from beyond.sim.oracle_rollout import oracle_for

        if self._step is None:
            raise RuntimeError("call reset() before step()")
        u = np.asarray(action, dtype=np.float64).reshape(-1)
        if u.shape != (2,) or not np.all(np.isfinite(u)):
            raise ValueError(f"the action must be 2 finite numbers (the pre-sigmoid Gaussian sample), got {action!r}")
        self._actions.append(u.tolist())
        self._teacher_calls.append(self._teacher_pending)
        self._teacher_pending = 0
        self.agent.set_goal(sigmoid(u))
        task, cfg = self.env.task, self.reward_config
        oracle = oracle_for(task)
        terms = dict.fromkeys(("reward_slack", "reward_agreement", "reward_progress", "reward_success"), 0.0)
        sim_steps, agreements = 0, 0
        prev_d = self._distance
        first = True
        while True:
            s = task.agent_state
            oracle_action = oracle.act(s.position[0], s.position[2], s.yaw)
            if first:  # the step that asked for this decision
                act = self.agent.resume(self._step)["action"]
                first = False
            else:
                try:
                    act = self.agent.act_perceived(self._step)["action"]
                except DecisionNeeded:  # the next decision, asked on this step: the RL step ends here
                    break
            agrees = self.agent.last_behaviour == "navigate" and act == oracle_action
            obs, _, term, trunc, info = self.env.step(act)
            d = float(info["distance_to_goal"])
            d = d if math.isfinite(d) else prev_d  # off the navigable grid: no progress measured
            for name, value in paper_reward_terms(prev_d, d, info["success"], agrees, cfg).items():
                terms[name] += value
            prev_d = self._distance = d
            sim_steps += 1
            agreements += int(agrees)
            if term or trunc:
                break
            self._step = self.agent.perceive(obs)
        ended, self._look_around_ended = self._look_around_ended, []
        info = dict(info, sim_steps=sim_steps, planner_agreements=agreements, decisions=self.agent.decisions, **terms,
                    look_around_episodes=len(ended), look_around_success=sum(e["success"] for e in ended),
                    look_around_spl=sum(e["spl"] for e in ended))
        return self._observation(), float(sum(terms.values())), bool(term), bool(trunc), info

    # ---- a teacher for behaviour cloning ---------------------------------------------------------
    def teacher_action(self) -> np.ndarray:
        """The pre-sigmoid output that puts the goal on the teacher's choice, as a crop cell (the
        crop's centre when there is none). Both teachers go to the nearest mapped target cell if
        any; while none is mapped, "frontier" (``FrontierGoalSelector``, the agent's own map only)
        to the nearest frontier, "oracle" (``OracleInformedSelector``, ground truth) to the frontier
        nearest the goal by path in the real home: what the map shows (the rooms, the objects)
        must then predict where the target is. A warm start for PPO (``train.bc_frames``), as
        DAgger from the greedy oracle is the planner's."""
        from beyond.agents.frontier import FrontierGoalSelector
        from beyond.agents.frontier_oracle import OracleInformedSelector
        from beyond.mapping.semantic_map import OCCUPIED
        from beyond.planning.astar import inflate
        from beyond.sim.geometry import episodic_polar

        agent, m = self.agent, self.agent.map
        self._teacher_pending += 1
        if self._teacher is None:  # its own: the agent's selector is updated once a step
            if self.teacher == "oracle":
                self._teacher = OracleInformedSelector()
                self._teacher.bind(self.env.task)
            else:
                self._teacher = FrontierGoalSelector()
        frontier = self._teacher
        frontier.update(m, self._step.target)
        obstacles = inflate(m.grid[OCCUPIED] > 0, agent.config.inflation / m.config.resolution)
        goal = frontier.select(m, self._step.target, obstacles)
        k = m.config.crop
        if agent.beyond.decoding == "polar":
            rho, phi = episodic_polar(m.pose[:2], m.pose[2], m.cell_to_episodic(*(goal or m.agent_cell())))
            y = np.array([min(rho / agent.beyond.max_rho, 1.0), (phi / np.pi + 1.0) / 2.0])
        elif goal is None:
            y = np.full(2, 0.5)
        else:
            y = (np.array(goal, dtype=np.float64) - m.agent_cell() + k // 2) / (k - 1)
        y = np.clip(y, 0.5 / k, 1.0 - 0.5 / k)
        return np.log(y / (1.0 - y))

    # ---- ground-truth goal distances (supervision of the spatial head) ----------------------------
    def goal_distance_plane(self) -> np.ndarray:
        """(side, side) float32 over the policy's pooled input cells: the smallest ground-truth
        geodesic distance (m) from a map cell inside each pooled cell to the nearest goal view
        point (inf where none is navigable, or off the map). Ground truth, for supervision only
        (``beyond.rl.goal_head``): the observation never holds it."""
        if self._step is None:
            raise RuntimeError("goal_distance_plane() before the first reset()")
        from beyond.sim.geometry import episodic_to_world

        m, task, pool = self.agent.map, self.env.task, self.agent.policy_config.pool
        k, n = m.config.crop, m.config.size
        row, col = m.agent_cell()
        rr, cc = np.meshgrid(np.arange(k) + row - k // 2, np.arange(k) + col - k // 2, indexing="ij")
        on_map = (rr >= 0) & (rr < n) & (cc >= 0) & (cc < n)
        forward, right = m.cell_to_episodic(rr[on_map], cc[on_map])
        x, z = episodic_to_world(task.start_xz, task.start_yaw, forward, right)
        d = np.full((k, k), np.inf)
        d[on_map] = task.goal_field.distances(np.stack([x, z], axis=1))
        side = k // pool
        return d.reshape(side, pool, side, pool).min(axis=(1, 3)).astype(np.float32)

    # ---- exact resume -----------------------------------------------------------------------------
    def get_state(self) -> dict:
        """The simulator's state at the start of the current episode, the decisions taken in it
        since and the frontier teacher's calls before each: ``set_state`` replays them (the
        simulator, the agent and the teacher are deterministic), which restores the agent's map and
        memory and the teacher's state exactly without serialising them."""
        if self._step is None:
            raise RuntimeError("get_state() before the first reset()")
        return {"start": self._start_state, "actions": [list(a) for a in self._actions],
                "teacher_calls": list(self._teacher_calls), "teacher_pending": self._teacher_pending,
                "look_around_ended": [dict(e) for e in self._look_around_ended]}

    def set_state(self, state: dict) -> dict:
        """Restores ``get_state``'s state; returns the policy's observation."""
        obs = self.env.set_state(state["start"])
        if self._start_episode(obs, {}) is None:
            raise ValueError("the saved episode ends during its initial look around: not a state get_state() gives")
        calls = state.get("teacher_calls", [0] * len(state["actions"]))
        if len(calls) != len(state["actions"]):
            raise ValueError(f"a saved state of {len(state['actions'])} decisions with {len(calls)} teacher counts")
        for a, n in zip(state["actions"], calls):
            for _ in range(n):
                self.teacher_action()
            _, _, term, trunc, _ = self.step(np.asarray(a, dtype=np.float64))
            if term or trunc:
                raise ValueError("replaying the saved decisions ended the episode early: the state does not "
                                 "belong to this dataset or config")
        for _ in range(state.get("teacher_pending", 0)):
            self.teacher_action()
        self._look_around_ended = [dict(e) for e in state.get("look_around_ended", [])]
        return self._observation()
