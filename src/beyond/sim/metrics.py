"""Habitat's ObjectNav metrics as pure functions (SPEC section 2)."""

from __future__ import annotations

import math


def success(called_stop: bool, distance_to_goal: float, success_distance: float = 0.1) -> float:
    """1.0 if STOP was called within ``success_distance`` of the goal (a view point), else 0.0."""
    return float(bool(called_stop) and distance_to_goal < success_distance)


def spl(success_value: float, start_distance: float, path_length: float) -> float:
    """Success weighted by path length: S * d0 / max(d0, L)."""
    if success_value <= 0:
        return 0.0
    denom = max(start_distance, path_length)
    return float(success_value * start_distance / denom) if denom > 0 else float(success_value)


def soft_spl(distance_to_goal: float, start_distance: float, path_length: float) -> float:
    """max(0, 1 - d_T / d0) * d0 / max(d0, L); needs no STOP."""
    if start_distance <= 0:
        return 1.0 if distance_to_goal <= 0 else 0.0
    progress = max(0.0, 1.0 - distance_to_goal / start_distance)
    return float(progress * start_distance / max(start_distance, path_length))


def path_length(positions) -> float:
    """Sum of Euclidean distances between consecutive positions."""
    return float(sum(math.dist(a, b) for a, b in zip(positions[:-1], positions[1:])))
