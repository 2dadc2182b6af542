"""The agent interface (Habitat's) and the ground-truth binding used by oracle-style agents."""

from __future__ import annotations

from abc import ABC, abstractmethod


class Agent(ABC):
    """A Habitat agent. ``act`` takes the observation dict exactly as the environment gives it.

    ``required_sensors`` names the optional sensors the agent needs switched on (for example
    ``"semantic_category"`` for ground-truth perception); the evaluation runner enables them.
    ``debug_state()`` returns what the agent wants drawn in videos (map, goals), or ``{}``.
    """

    name: str = "agent"
    required_sensors: frozenset[str] = frozenset()

    @abstractmethod
    def reset(self) -> None:
        """Called before every episode."""

    @abstractmethod
    def act(self, observations: dict) -> dict:
        """The next action as ``{"action": id}``."""

    def debug_state(self) -> dict:
        return {}


def run_episode(agent: Agent, env, index: int) -> dict:
    """Runs ``agent`` (not a ``GroundTruthAgent``: nothing binds it here) through episode ``index``
    of ``env`` (an ObjectNav or PointNav env) until it ends; returns the last step's info."""
    agent.reset()
    obs, info = env.reset(options={"episode_index": index})
    done = False
    while not done:
        obs, _, term, trunc, info = env.step(agent.act(obs)["action"])
        done = term or trunc
    return info


class GroundTruthAgent(Agent):
    """An agent that reads the simulator's ground truth (an upper bound, never a real result).

    The runner calls ``bind_ground_truth(task)`` with the environment's ``ObjectNavTask`` after
    each ``env.reset`` and before the first ``act``; the name makes every such use explicit.
    """

    def bind_ground_truth(self, task) -> None:
        self.task = task
