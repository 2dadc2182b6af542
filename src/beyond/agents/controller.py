"""Local controllers: from a local goal in episodic polar coordinates to a discrete action.

The learned DD-PPO local planner of a later issue implements the same ``act`` signature.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from beyond.sim.actions import MOVE_FORWARD, TURN_LEFT, TURN_RIGHT


@dataclass(frozen=True)
class GreedyControllerConfig:
    turn_threshold_deg: float = 20.0  # turn first if the local goal is further off the heading


class GreedyController:
    """Turn toward the local goal until it is within the threshold, then step forward."""

    def __init__(self, config: GreedyControllerConfig = GreedyControllerConfig()):
        self.config = config

    def reset(self) -> None:
        pass

    def act(self, pointgoal, observations: dict | None = None) -> int:
        """``pointgoal``: [rho, phi], Habitat's convention (phi positive = goal to the left)."""
        rho, phi = float(pointgoal[0]), float(pointgoal[1])
        if not (math.isfinite(rho) and math.isfinite(phi)):
            raise ValueError(f"local goal must be finite, got {pointgoal!r}")
        if abs(phi) > math.radians(self.config.turn_threshold_deg):
            return TURN_LEFT if phi > 0 else TURN_RIGHT
        return MOVE_FORWARD
