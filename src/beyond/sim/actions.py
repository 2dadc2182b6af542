"""Habitat's discrete actions: the one definition of their ids and names in the project.

Habitat Challenge 2021 ObjectNav (SPEC.md section 1): 0 STOP, 1 MOVE_FORWARD (0.25 m),
2 TURN_LEFT / 3 TURN_RIGHT (30 deg), 4 LOOK_UP / 5 LOOK_DOWN (30 deg). The step sizes are the
environment's (``TaskConfig``); the paper's agent and the local planners use the first four.
"""

from __future__ import annotations

import numpy as np

STOP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT, LOOK_UP, LOOK_DOWN = range(6)
ACTION_NAMES = ("STOP", "MOVE_FORWARD", "TURN_LEFT", "TURN_RIGHT", "LOOK_UP", "LOOK_DOWN")
NUM_ACTIONS = len(ACTION_NAMES)
NAVIGATION_ACTIONS = (STOP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT)  # the local planner's action set

__all__ = ["ACTION_NAMES", "LOOK_DOWN", "LOOK_UP", "MOVE_FORWARD", "NAVIGATION_ACTIONS", "NUM_ACTIONS", "STOP",
           "TURN_LEFT", "TURN_RIGHT", "parse_action"]


def parse_action(action) -> int:
    """An action id from an int, a numpy integer, an action name, or Habitat's {"action": ...}."""
    if isinstance(action, dict):
        if "action" not in action:
            raise ValueError(f"action dict {action!r} has no 'action' key")
        action = action["action"]
    if isinstance(action, str):
        if action.upper() not in ACTION_NAMES:
            raise ValueError(f"unknown action name {action!r}; expected one of {', '.join(ACTION_NAMES)}")
        return ACTION_NAMES.index(action.upper())
    if isinstance(action, np.ndarray) and action.size == 1:
        action = action.reshape(()).item()
    if isinstance(action, (bool, np.bool_)) or not isinstance(action, (int, np.integer)):
        raise ValueError(f"action must be an integer id 0-{NUM_ACTIONS - 1} or a name, got {action!r}")
    if not 0 <= int(action) < NUM_ACTIONS:
        raise ValueError(f"action {int(action)} is outside 0-{NUM_ACTIONS - 1} ({', '.join(ACTION_NAMES)})")
    return int(action)
