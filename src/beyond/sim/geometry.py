"""Habitat's pose conventions: yaw about +y, quaternions [x, y, z, w], the episodic GPS+compass frame.

World frame: y up, +x right, -z forward. Yaw 0 faces -z; positive yaw is a turn to the left
(counter-clockwise seen from above, a positive rotation about +y).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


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


def _in_frame(origin_xz, yaw: float, xz) -> tuple[float, float]:
    """World point ``xz`` as (metres forward, metres right) of a frame at ``origin_xz`` facing ``yaw``."""
    dx, dz = float(xz[0] - origin_xz[0]), float(xz[1] - origin_xz[1])
    fx, fz = forward_vector(yaw)
    rx, rz = -fz, fx  # right = forward turned 90 degrees clockwise: (cos yaw, -sin yaw)
    return dx * fx + dz * fz, dx * rx + dz * rz


def episodic_gps(start_xz, start_yaw: float, xz) -> np.ndarray:
    """Displacement from the start in the start frame: [metres forward, metres right] (float32)."""
    return np.array(_in_frame(start_xz, start_yaw, xz), dtype=np.float32)


def episodic_to_world(start_xz, start_yaw: float, forward, right):
    """World (x, z) of episodic point(s) (metres forward, metres right of the start): the
    inverse of ``episodic_gps``. Scalars or arrays."""
    fx, fz = forward_vector(start_yaw)
    forward, right = np.asarray(forward, dtype=np.float64), np.asarray(right, dtype=np.float64)
    return start_xz[0] + forward * fx - right * fz, start_xz[1] + forward * fz + right * fx


def episodic_compass(start_yaw: float, yaw: float) -> np.ndarray:
    """Yaw relative to the start, in [-pi, pi], positive = turned left (float32, shape (1,))."""
    return np.array([wrap_angle(yaw - start_yaw)], dtype=np.float32)


@njit(cache=True, nogil=True)
def body_to_episodic(cos_heading, sin_heading, ahead, right):
    """The episodic (forward, right) offset of a point ``ahead`` / ``right`` metres of an agent
    whose compass is ``heading`` (positive = turned left), given as its cosine and sine: one step
    ahead moves the GPS by (cos, -sin), one step right by (sin, cos). Scalars or arrays; compiled,
    so the mapping kernels share it. Rotating by ``-heading`` (``sin_heading`` negated) is the
    inverse: an episodic offset in the agent's own (ahead, right) frame."""
    return ahead * cos_heading + right * sin_heading, right * cos_heading - ahead * sin_heading


def polar(ahead: float, right: float) -> np.ndarray:
    """Habitat's pointgoal [rho (m), phi (rad)] of a point ``ahead`` / ``right`` metres of the
    agent: rho = hypot, phi = atan2(-right, ahead) (positive = to the left). float32 (2,)."""
    rho = math.hypot(ahead, right)
    if rho < 1e-9:
        return np.zeros(2, dtype=np.float32)
    return np.array([rho, math.atan2(-right, ahead)], dtype=np.float32)


def episodic_polar(agent_forward_right, agent_compass: float, goal_forward_right) -> np.ndarray:
    """Pointgoal [rho, phi] (``polar``) from an agent at episodic position ``agent_forward_right``
    with compass ``agent_compass`` to the episodic point ``goal_forward_right``."""
    df = float(goal_forward_right[0]) - float(agent_forward_right[0])
    dr = float(goal_forward_right[1]) - float(agent_forward_right[1])
    th = float(agent_compass)
    ahead, right = body_to_episodic(math.cos(th), -math.sin(th), df, dr)
    return polar(ahead, right)


def polar_goal(agent_xz, agent_yaw: float, goal_xz) -> np.ndarray:
    """Pointgoal [rho, phi] (``polar``) from an agent at world ``agent_xz`` facing ``agent_yaw`` to
    the world point ``goal_xz``."""
    return polar(*_in_frame(agent_xz, agent_yaw, goal_xz))


def polar_to_episodic(agent_forward_right, agent_compass: float, rho: float, phi: float) -> tuple[float, float]:
    """The episodic (forward, right) point at pointgoal [rho, phi] (``polar``'s convention, phi
    positive = to the left) of an agent at ``agent_forward_right`` with ``agent_compass``: the
    inverse of ``episodic_polar``."""
    ahead, right = rho * math.cos(phi), -rho * math.sin(phi)
    th = float(agent_compass)
    df, dr = body_to_episodic(math.cos(th), math.sin(th), ahead, right)
    return float(agent_forward_right[0]) + df, float(agent_forward_right[1]) + dr
