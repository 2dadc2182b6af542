"""The global policy's two decodings of its output y in [0, 1]^2 (SPEC.md section 5).

Cartesian: y times the side of the crop the policy sees (256 cells, 12.8 m, centred on the agent
and in map orientation), rounded, is a cell of that crop: the global goal. The paper says "times
the map's size"; the crop is the only part of the map the policy sees, so a goal outside it could
not be grounded in its input; and a crop cell is a map cell once the crop's offset is added. A*
then plans to it (or to the reachable cell nearest it).

Polar: rho = y[0] times ``max_rho`` metres, phi = y[1] mapped from [0, 1] to [-pi, pi] (Habitat's
pointgoal convention: positive = to the left of the agent's heading at the decision), handed to
the local planner as the paper does.
"""

from __future__ import annotations

import math

import numpy as np

DECODINGS = ("cartesian", "polar")


def _check(y) -> np.ndarray:
    y = np.asarray(y, dtype=np.float64).reshape(-1)
    if y.shape != (2,):
        raise ValueError(f"a policy output must be 2 numbers, got shape {y.shape}")
    if not np.all(np.isfinite(y)):
        raise FloatingPointError(f"non-finite policy output {y.tolist()}")
    if np.any(y < 0.0) or np.any(y > 1.0):
        raise ValueError(f"a policy output must lie in [0, 1]^2, got {y.tolist()}")
    return y


def decode_cartesian(y, agent_cell, crop: int, map_size: int) -> tuple[int, int]:
    """The map cell (row, col) of output ``y``: row y[0], column y[1] of the ``crop`` x ``crop``
    window centred on ``agent_cell`` (the agent at crop // 2), clamped to the ``map_size`` map
    (a goal off the map becomes the nearest cell on it; A* handles one on an obstacle)."""
    y = _check(y)
    i, j = (int(round(v * (crop - 1))) for v in y)
    row = int(agent_cell[0]) - crop // 2 + i
    col = int(agent_cell[1]) - crop // 2 + j
    return min(max(row, 0), map_size - 1), min(max(col, 0), map_size - 1)


def decode_polar(y, max_rho: float) -> tuple[float, float]:
    """(rho metres, phi radians) of output ``y``: rho = y[0] * max_rho, phi = (2 y[1] - 1) pi."""
    y = _check(y)
    if not max_rho > 0:
        raise ValueError(f"max_rho must be > 0, got {max_rho}")
    return float(y[0] * max_rho), float((2.0 * y[1] - 1.0) * math.pi)
