"""Habitat's pose conventions: yaw about +y, quaternions [x, y, z, w], the episodic GPS+compass frame.

World frame: y up, +x right, -z forward. Yaw 0 faces -z; positive yaw is a turn to the left
(counter-clockwise seen from above, a positive rotation about +y).
"""

from __future__ import annotations

import math

import numpy as np


def wrap_angle(a: float) -> float:
    """Angle wrapped into [-pi, pi)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


def forward_vector(yaw: float) -> tuple[float, float]:
    """(dx, dz) of a unit step along the heading ``yaw``."""
    return -math.sin(yaw), -math.cos(yaw)


def yaw_to_quaternion(yaw: float) -> list[float]:
    """Rotation about +y by ``yaw`` as [x, y, z, w]."""
    return [0.0, math.sin(yaw / 2), 0.0, math.cos(yaw / 2)]


def quaternion_to_yaw(q) -> float:
    """Yaw of a rotation [x, y, z, w] that is (up to numerical noise) about +y only."""
    x, y, z, w = (float(v) for v in q)
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not np.isfinite(norm) or norm < 1e-9:
        raise ValueError(f"invalid rotation quaternion {list(q)}")
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    if abs(x) > 1e-3 or abs(z) > 1e-3:
        raise ValueError(f"rotation {list(q)} is not a rotation about the vertical axis")
    return wrap_angle(2 * math.atan2(y, w))


def episodic_gps(start_xz, start_yaw: float, xz) -> np.ndarray:
    """Displacement from the start in the start frame: [metres forward, metres right] (float32)."""
    dx, dz = float(xz[0] - start_xz[0]), float(xz[1] - start_xz[1])
    fx, fz = forward_vector(start_yaw)
    rx, rz = -fz, fx  # right = forward turned 90 degrees clockwise: (cos yaw, -sin yaw)
    return np.array([dx * fx + dz * fz, dx * rx + dz * rz], dtype=np.float32)


def episodic_compass(start_yaw: float, yaw: float) -> np.ndarray:
    """Yaw relative to the start, in [-pi, pi], positive = turned left (float32, shape (1,))."""
    return np.array([wrap_angle(yaw - start_yaw)], dtype=np.float32)


def polar_goal(agent_xz, agent_yaw: float, goal_xz) -> np.ndarray:
    """Habitat pointgoal [rho, phi]: distance and angle to the goal, phi positive = to the left."""
    dx, dz = float(goal_xz[0] - agent_xz[0]), float(goal_xz[1] - agent_xz[1])
    rho = math.hypot(dx, dz)
    if rho < 1e-9:
        return np.array([0.0, 0.0], dtype=np.float32)
    fx, fz = forward_vector(agent_yaw)
    forward, right = dx * fx + dz * fz, dx * (-fz) + dz * fx
    return np.array([rho, math.atan2(-right, forward)], dtype=np.float32)
