"""Agents by name, for the evaluation runner and the command line.

An explicit if/elif on purpose: every agent the tools can build is listed here, in one place.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

from beyond.agents.base import Agent
from beyond.sim.config import EnvConfig

AGENT_NAMES = ("random", "oracle", "frontier", "ddppo", "beyond", "beyond-polar")
PERCEPTIONS = ("gt", "learned")
LOCAL_PLANNERS = ("greedy", "learned")
LOCAL_PLANNER_CHOICES = ("default", *LOCAL_PLANNERS)  # default: the agent's own (PERCEIVING_AGENTS)
# Agents built of the modular parts, and the local planner each has unless told otherwise: the
# frontier agent the greedy controller, the BEyond agents the learned planner (the paper's).
PERCEIVING_AGENTS = {"frontier": "greedy", "beyond": "learned", "beyond-polar": "learned"}
# Spec modifiers, in this order: "+learned" learned segmentation; "+planner" the learned local
# planner for an agent whose default is greedy, "+greedy" the greedy controller for one whose
# default is the learned planner (e.g. "frontier+learned+planner", "beyond+greedy").
MODIFIERS = ("learned", "planner", "greedy")
LEARNED_STOP_MIN_PIXELS = 1000  # at 640x480; chosen on the segmentation val frames (model card)
# The learned planner's local goal, metres along the A* path (the greedy controller's is
# ModularAgentConfig.local_goal_distance); chosen on val scenes 0-9 (docs/models/local_planner.md).
LEARNED_PLANNER_LOCAL_GOAL = 2.5


def learned_map_config():
    """The map of agents with learned segmentation."""
    from beyond.mapping.semantic_map import MapConfig

    # Label votes confirm the stop decision. Points above door height are left out: the network
    # takes some door lintels for pictures or cabinets, and such a point closes the doorway on the
    # occupancy channel A* plans on (label -1 points stop there already, MapConfig.obstacle_max_height).
    return MapConfig(label_votes=True, max_height=MapConfig.obstacle_max_height)


@dataclass(frozen=True)
class AgentPartsConfig:
    """The parts of the agents that map (the ``agent:`` section of ``configs/objectnav.yaml``;
    ``beyond eval --perception / --local-planner`` override it)."""

    SECTION = "agent"
    perception: str = "gt"  # gt: the simulator's labels; learned: the shipped segmentation network
    # default: each agent's own (frontier greedy, beyond learned); greedy: turn-then-step
    # controller; learned: the shipped DD-PPO planner
    local_planner: str = "default"

    def __post_init__(self):
        if self.perception not in PERCEPTIONS:
            raise ValueError(f"agent.perception must be one of {', '.join(PERCEPTIONS)}, got {self.perception!r}")
        if self.local_planner not in LOCAL_PLANNER_CHOICES:
            raise ValueError(f"agent.local_planner must be one of {', '.join(LOCAL_PLANNER_CHOICES)}, "
                             f"got {self.local_planner!r}")


def agent_spec(name: str, perception: str = "gt", local_planner: str = "default") -> str:
    """The agent spec of ``name`` (a bare name or a spec with modifiers) with learned segmentation
    if ``perception`` is "learned" and the local planner ``local_planner`` ("default": the spec's
    own, "greedy" or "learned"); agents without those parts (random, the oracle, ddppo) are
    returned as they are."""
    if perception not in PERCEPTIONS:
        raise ValueError(f"unknown perception {perception!r}; expected one of {', '.join(PERCEPTIONS)}")
    if local_planner not in LOCAL_PLANNER_CHOICES:
        raise ValueError(f"unknown local planner {local_planner!r}; expected one of "
                         f"{', '.join(LOCAL_PLANNER_CHOICES)}")
    spec = parse_spec(name)
    if spec.name not in PERCEIVING_AGENTS:
        return name
    if perception == "learned":
        spec = spec._replace(perception="learned")
    if local_planner != "default":
        spec = spec._replace(local_planner=local_planner)
    return format_spec(spec)


def format_spec(spec: "AgentSpec") -> str:
    """The spec string of ``spec`` (``parse_spec``'s inverse)."""
    out = spec.name + ("+learned" if spec.perception == "learned" else "")
    if spec.local_planner != PERCEIVING_AGENTS.get(spec.name, spec.local_planner):
        out += "+planner" if spec.local_planner == "learned" else "+greedy"
    if spec.decision_interval is not None:
        out += f"+k{spec.decision_interval}"
    out += "" if spec.target_handover else "+nohandover"
    return out + ("+direct" if spec.polar_direct else "")


class AgentSpec(NamedTuple):
    name: str
    perception: str
    local_planner: str
    decision_interval: int | None = None  # BEyond ablations: "+k<N>" a decision every N steps
    target_handover: bool = True  # "+nohandover": the policy's goal even with the target mapped
    polar_direct: bool = False  # "+direct" (beyond-polar): the polar goal to the local planner, no A*


def parse_spec(spec: str) -> AgentSpec:
    """The parts of an agent spec (``agent_spec``'s inverse, plus the BEyond ablations:
    ``+k<N>`` a decision every N steps instead of the default (every step, the paper's:
    ``BeyondAgentConfig.decision_interval``), ``+nohandover`` no hand-over to a mapped target,
    and for beyond-polar ``+direct``, the polar goal handed to the local planner as the paper does
    instead of planned to with A*; they come last, e.g.
    ``beyond+learned+k10+nohandover``)."""
    name, *mods = spec.split("+")
    interval, handover, direct = None, True, False
    flags = ("nohandover", "direct") if name == "beyond-polar" else ("nohandover",)
    if name in ("beyond", "beyond-polar"):
        while mods and (mods[-1] in flags or (mods[-1][:1] == "k" and mods[-1][1:].isdigit())):
            last = mods.pop()
            if last == "nohandover" and handover:
                handover = False
            elif last == "direct" and not direct:
                direct = True
            elif last not in flags and interval is None and int(last[1:]) >= 1:
                interval = int(last[1:])
            else:
                raise ValueError(f"unknown agent {spec!r}: {last!r} given twice or out of range")
    if mods:
        swap = "planner" if PERCEIVING_AGENTS.get(name) == "greedy" else "greedy"
        allowed = ("learned", swap)
        if (name not in PERCEIVING_AGENTS or any(m not in allowed for m in mods) or len(set(mods)) < len(mods)
                or mods != sorted(mods, key=MODIFIERS.index)):
            raise ValueError(f"unknown agent {spec!r}; '+learned' (learned segmentation) and then '+planner' "
                             f"(the learned local planner, for frontier) or '+greedy' (the greedy controller, for "
                             f"beyond and beyond-polar) apply to {', '.join(PERCEIVING_AGENTS)}; beyond and "
                             f"beyond-polar take '+k<N>' (a decision every N steps) and '+nohandover' last, "
                             f"beyond-polar also '+direct' (no A* to its goal)")
    perception = "learned" if "learned" in mods else "gt"
    planner = PERCEIVING_AGENTS.get(name, "greedy")
    if "planner" in mods:
        planner = "learned"
    if "greedy" in mods:
        planner = "greedy"
    return AgentSpec(name, perception, planner, interval, handover, direct)


def build_perception(perception: str):
    if perception == "gt":
        from beyond.perception.ground_truth import GroundTruthPerception

        return GroundTruthPerception()
    if perception == "learned":
        from beyond.perception.learned import LearnedPerception

        return LearnedPerception()
    raise ValueError(f"unknown perception {perception!r}; expected one of {', '.join(PERCEPTIONS)}")


@lru_cache(maxsize=2)
def cached_global_policy(decoding: str):
    """The shipped global policy of ``decoding``, loaded once per process (agents are built per
    episode; inference only, so they share it)."""
    from beyond.policies.global_policy_weights import load_global_policy

    return load_global_policy(None, decoding=decoding)


def build_beyond_agent(env: EnvConfig, beyond=None, perception: str = "gt", local_planner: str = "learned",
                       policy=None):
    """The BEyond agent (``beyond.agents.beyond_agent``) with ``perception`` ("gt" or "learned") and
    ``local_planner`` ("learned": the shipped planner with its 2.5 m local goal, or "greedy"), driven
    by ``policy`` (a ``GlobalPolicyNet``), or by a training environment when None. The evaluation
    and the training environment both build it here, so they run the same agent."""
    from beyond.agents.beyond_agent import BeyondAgent, BeyondAgentConfig

    return BeyondAgent(policy, sensor=env.sensor, task=env.task, beyond=beyond or BeyondAgentConfig(),
                       **modular_parts(perception, local_planner))


def modular_parts(perception: str, local_planner: str) -> dict:
    """The constructor arguments of a modular agent (frontier, BEyond) for ``perception`` and
    ``local_planner``: learned labels make mistakes that ground truth does not, so a stop needs a
    larger confident target (``StopRuleConfig.min_pixels``) and the other views of the same place
    must agree with it (the map's label votes); the learned planner follows a local goal further
    along the path than the greedy controller."""
    from beyond.agents.modular import ModularAgentConfig
    from beyond.agents.stop_rule import StopRuleConfig

    if local_planner not in LOCAL_PLANNERS:
        raise ValueError(f"unknown local planner {local_planner!r}; expected one of {', '.join(LOCAL_PLANNERS)}")
    parts = {"perception": build_perception(perception), "controller": None, "config": ModularAgentConfig()}
    if local_planner == "learned":
        from beyond.policies.local_planner import LearnedPlanner

        parts["controller"] = LearnedPlanner()
        parts["config"] = ModularAgentConfig(local_goal_distance=LEARNED_PLANNER_LOCAL_GOAL)
    if perception == "learned":
        parts["stop_config"] = StopRuleConfig(min_pixels=LEARNED_STOP_MIN_PIXELS)
        parts["map_config"] = learned_map_config()
    return parts


def build_agent(name: str, seed: int = 0, env: EnvConfig = EnvConfig()) -> Agent:
    """A fresh agent called ``name``: one of ``AGENT_NAMES``, or for an agent of
    ``PERCEIVING_AGENTS`` a spec with modifiers (``agent_spec``): ``"<agent>+learned"`` (learned
    segmentation instead of ground-truth labels), ``"frontier+planner"`` (the learned local planner
    instead of the greedy controller), ``"beyond+greedy"`` (the other way round), or both, as
    ``"frontier+learned+planner"``.
    ``seed`` seeds agents that draw random numbers (the others ignore it); ``env`` is the
    environment's config: the agents' camera geometry and step sizes are its sensor's and task's."""
    name, perception, local_planner, decision_interval, handover, polar_direct = parse_spec(name)
    if not isinstance(env, EnvConfig):
        raise TypeError(f"env must be an EnvConfig, got {type(env).__name__}")
    if name == "random":
        from beyond.agents.random_agent import RandomAgent

        return RandomAgent(seed=seed)
    elif name == "oracle":
        from beyond.agents.oracle_agent import OracleAgent

        return OracleAgent()
    elif name == "frontier":
        from beyond.agents.frontier import FrontierAgent

        return FrontierAgent(sensor=env.sensor, task=env.task, **modular_parts(perception, local_planner))
    elif name in ("beyond", "beyond-polar"):
        from beyond.agents.beyond_agent import BeyondAgentConfig

        decoding = "cartesian" if name == "beyond" else "polar"
        policy, _ = cached_global_policy(decoding)
        beyond = BeyondAgentConfig(decoding=decoding, target_handover=handover,
                                   decision_interval=decision_interval or BeyondAgentConfig.decision_interval,
                                   polar_planning="direct" if polar_direct else "astar")
        return build_beyond_agent(env, beyond, perception, local_planner, policy)
    elif name == "ddppo":
        from beyond.agents.ddppo_agent import DDPPOAgent

        return DDPPOAgent()
    raise ValueError(f"unknown agent {name!r}; expected one of {', '.join(AGENT_NAMES)}")
