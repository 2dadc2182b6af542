"""Agents by name, for the evaluation runner and the command line.

An explicit if/elif on purpose: every agent the tools can build is listed here, in one place.
"""

from __future__ import annotations

from beyond.agents.base import Agent

AGENT_NAMES = ("random", "oracle", "frontier")


def build_agent(name: str, seed: int = 0) -> Agent:
    """A fresh agent called ``name`` (one of ``AGENT_NAMES``); ``seed`` seeds agents that draw
    random numbers (the others ignore it)."""
    if name == "random":
        from beyond.agents.random_agent import RandomAgent

        return RandomAgent(seed=seed)
    elif name == "oracle":
        from beyond.agents.oracle_agent import OracleAgent

        return OracleAgent()
    elif name == "frontier":
        try:
            from beyond.agents.frontier import FrontierAgent
        except ModuleNotFoundError as e:  # only while the module itself is missing
            if e.name != "beyond.agents.frontier":
                raise
            raise ValueError("agent 'frontier' is not available yet (beyond.agents.frontier is missing)") from e
        return FrontierAgent()
    raise ValueError(f"unknown agent {name!r}; expected one of {', '.join(AGENT_NAMES)}")
