"""Agents by name, for the evaluation runner and the command line.

An explicit if/elif on purpose: every agent the tools can build is listed here, in one place.
"""

from __future__ import annotations

from beyond.agents.base import Agent
from beyond.sim.config import EnvConfig

AGENT_NAMES = ("random", "oracle", "frontier")
PERCEPTIONS = ("gt", "learned")
# Agents that segment the RGB frame; "<name>+learned" is the agent with learned segmentation.
PERCEIVING_AGENTS = ("frontier",)
LEARNED_STOP_MIN_PIXELS = 1000  # at 640x480; chosen on the segmentation val frames (model card)


def learned_map_config():
    """The map of agents with learned segmentation."""
    from beyond.mapping.semantic_map import MapConfig

    # Label votes confirm the stop decision. Points above door height are left out: the network
    # takes some door lintels for pictures or cabinets, and such a point closes the doorway on the
    # occupancy channel A* plans on (label -1 points stop there already, MapConfig.obstacle_max_height).
    return MapConfig(label_votes=True, max_height=MapConfig.obstacle_max_height)


def with_perception(name: str, perception: str) -> str:
    """The agent spec of ``name`` with ``perception`` ("gt" or "learned"); agents that do not
    segment (random, the oracle) are returned unchanged."""
    if perception not in PERCEPTIONS:
        raise ValueError(f"unknown perception {perception!r}; expected one of {', '.join(PERCEPTIONS)}")
    return f"{name}+learned" if perception == "learned" and name in PERCEIVING_AGENTS else name


def build_perception(perception: str):
    if perception == "gt":
        from beyond.perception.ground_truth import GroundTruthPerception

        return GroundTruthPerception()
    if perception == "learned":
        from beyond.perception.learned import LearnedPerception

        return LearnedPerception()
    raise ValueError(f"unknown perception {perception!r}; expected one of {', '.join(PERCEPTIONS)}")


def build_agent(name: str, seed: int = 0, env: EnvConfig = EnvConfig()) -> Agent:
    """A fresh agent called ``name``: one of ``AGENT_NAMES``, or ``"<agent>+learned"`` for an
    agent of ``PERCEIVING_AGENTS`` with learned segmentation (default: ground-truth labels).
    ``seed`` seeds agents that draw random numbers (the others ignore it); ``env`` is the
    environment's config: the agents' camera geometry and step sizes are its sensor's and task's."""
    name, _, perception = name.partition("+")
    if perception and (name not in PERCEIVING_AGENTS or perception != "learned"):
        raise ValueError(f"unknown agent {name + '+' + perception!r}; '+learned' applies to "
                         f"{', '.join(PERCEIVING_AGENTS)}")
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

        if perception == "learned":
            # Learned labels make mistakes that ground truth does not: a stop needs a larger
            # confident target (StopRuleConfig.min_pixels), and the other views of the same place
            # must agree with it (the map's label votes).
            return FrontierAgent(perception=build_perception("learned"), sensor=env.sensor, task=env.task,
                                 stop_config=StopRuleConfig(min_pixels=LEARNED_STOP_MIN_PIXELS),
                                 map_config=learned_map_config())
        return FrontierAgent(perception=build_perception("gt"), sensor=env.sensor, task=env.task)
    raise ValueError(f"unknown agent {name!r}; expected one of {', '.join(AGENT_NAMES)}")
