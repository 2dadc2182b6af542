"""Agents by name, for the evaluation runner and the command line.

An explicit if/elif on purpose: every agent the tools can build is listed here, in one place.
"""

from __future__ import annotations

from dataclasses import dataclass

from beyond.agents.base import Agent
from beyond.sim.config import EnvConfig

AGENT_NAMES = ("random", "oracle", "frontier", "ddppo")
PERCEPTIONS = ("gt", "learned")
LOCAL_PLANNERS = ("greedy", "learned")
# Agents built of the modular parts: "<name>+learned" has learned segmentation, "<name>+planner"
# the learned local planner (both: "<name>+learned+planner").
PERCEIVING_AGENTS = ("frontier",)
MODIFIERS = ("learned", "planner")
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
    local_planner: str = "greedy"  # greedy: turn-then-step controller; learned: the shipped DD-PPO planner

    def __post_init__(self):
        if self.perception not in PERCEPTIONS:
            raise ValueError(f"agent.perception must be one of {', '.join(PERCEPTIONS)}, got {self.perception!r}")
        if self.local_planner not in LOCAL_PLANNERS:
            raise ValueError(f"agent.local_planner must be one of {', '.join(LOCAL_PLANNERS)}, "
                             f"got {self.local_planner!r}")


def agent_spec(name: str, perception: str = "gt", local_planner: str = "greedy") -> str:
    """The agent spec of ``name`` with ``perception`` ("gt" or "learned") and ``local_planner``
    ("greedy" or "learned"); agents without those parts (random, the oracle) are returned as they are."""
    if perception not in PERCEPTIONS:
        raise ValueError(f"unknown perception {perception!r}; expected one of {', '.join(PERCEPTIONS)}")
    if local_planner not in LOCAL_PLANNERS:
        raise ValueError(f"unknown local planner {local_planner!r}; expected one of {', '.join(LOCAL_PLANNERS)}")
    if name not in PERCEIVING_AGENTS:
        return name
    return name + ("+learned" if perception == "learned" else "") + ("+planner" if local_planner == "learned" else "")


def with_perception(name: str, perception: str) -> str:
    """``agent_spec`` with the greedy local planner."""
    return agent_spec(name, perception)


def build_perception(perception: str):
    if perception == "gt":
        from beyond.perception.ground_truth import GroundTruthPerception

        return GroundTruthPerception()
    if perception == "learned":
        from beyond.perception.learned import LearnedPerception

        return LearnedPerception()
    raise ValueError(f"unknown perception {perception!r}; expected one of {', '.join(PERCEPTIONS)}")


def build_agent(name: str, seed: int = 0, env: EnvConfig = EnvConfig()) -> Agent:
    """A fresh agent called ``name``: one of ``AGENT_NAMES``, or for an agent of
    ``PERCEIVING_AGENTS`` ``"<agent>+learned"`` (learned segmentation instead of ground-truth
    labels), ``"<agent>+planner"`` (the learned local planner instead of the greedy controller) or
    ``"<agent>+learned+planner"``.
    ``seed`` seeds agents that draw random numbers (the others ignore it); ``env`` is the
    environment's config: the agents' camera geometry and step sizes are its sensor's and task's."""
    spec = name
    name, *mods = name.split("+")
    if mods and (name not in PERCEIVING_AGENTS or any(m not in MODIFIERS for m in mods) or len(set(mods)) < len(mods)
                 or mods != sorted(mods, key=MODIFIERS.index)):
        raise ValueError(f"unknown agent {spec!r}; '+learned' (learned segmentation) and then '+planner' (learned "
                         f"local planner) apply to {', '.join(PERCEIVING_AGENTS)}")
    perception = "learned" if "learned" in mods else "gt"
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
        from beyond.agents.stop_rule import StopRuleConfig

        from beyond.agents.modular import ModularAgentConfig

        controller, config = None, ModularAgentConfig()
        if "planner" in mods:
            from beyond.policies.local_planner import LearnedPlanner

            controller = LearnedPlanner()
            config = ModularAgentConfig(local_goal_distance=LEARNED_PLANNER_LOCAL_GOAL)
        if perception == "learned":
            # Learned labels make mistakes that ground truth does not: a stop needs a larger
            # confident target (StopRuleConfig.min_pixels), and the other views of the same place
            # must agree with it (the map's label votes).
            return FrontierAgent(perception=build_perception("learned"), sensor=env.sensor, task=env.task,
                                 stop_config=StopRuleConfig(min_pixels=LEARNED_STOP_MIN_PIXELS),
                                 map_config=learned_map_config(), controller=controller, config=config)
        return FrontierAgent(perception=build_perception("gt"), sensor=env.sensor, task=env.task,
                             controller=controller, config=config)
    elif name == "ddppo":
        from beyond.agents.ddppo_agent import DDPPOAgent

        return DDPPOAgent()
    raise ValueError(f"unknown agent {name!r}; expected one of {', '.join(AGENT_NAMES)}")
