import math

import numpy as np
import pytest

from beyond.sim.geometry import (episodic_compass, episodic_gps, forward_vector, polar_goal, quaternion_to_yaw,
                                 wrap_angle, yaw_to_quaternion)


def test_forward_vector_follows_habitat_axes():
    assert np.allclose(forward_vector(0.0), (0.0, -1.0))  # yaw 0 faces -z
    assert np.allclose(forward_vector(math.pi / 2), (-1.0, 0.0))  # a left turn faces -x (left)
    assert np.allclose(forward_vector(-math.pi / 2), (1.0, 0.0))


@pytest.mark.parametrize("yaw", [0.0, 0.3, -2.0, math.pi / 2, 3.1])
def test_quaternion_round_trip(yaw):
    q = yaw_to_quaternion(yaw)
    assert q[0] == 0.0 and q[2] == 0.0
    assert math.isclose(wrap_angle(quaternion_to_yaw(q) - yaw), 0.0, abs_tol=1e-9)


def test_quaternion_rejects_tilted_and_degenerate():
    with pytest.raises(ValueError, match="vertical axis"):
        quaternion_to_yaw([0.5, 0.0, 0.0, 0.866])
    with pytest.raises(ValueError, match="invalid"):
        quaternion_to_yaw([0, 0, 0, 0])


@pytest.mark.parametrize("start_yaw", [0.0, 0.7, 2.5, -1.2, -3.0])
def test_gps_axes_in_start_frame(start_yaw):
    s = (1.5, -2.0)
    fx, fz = forward_vector(start_yaw)
    ahead = (s[0] + 2 * fx, s[1] + 2 * fz)
    right = (s[0] - fz * 3, s[1] + fx * 3)  # forward turned clockwise
    assert np.allclose(episodic_gps(s, start_yaw, ahead), [2.0, 0.0], atol=1e-6)
    assert np.allclose(episodic_gps(s, start_yaw, right), [0.0, 3.0], atol=1e-6)


@pytest.mark.parametrize("compass_deg", [0, 30, 120, -60, -150, 180])
def test_forward_step_changes_gps_by_cos_minus_sin(compass_deg):
    start_yaw = 0.4
    theta = math.radians(compass_deg)
    fx, fz = forward_vector(start_yaw + theta)
    g = episodic_gps((0.0, 0.0), start_yaw, (0.25 * fx, 0.25 * fz))
    assert np.allclose(g, [0.25 * math.cos(theta), -0.25 * math.sin(theta)], atol=1e-6)


def test_compass_range_and_sign():
    assert math.isclose(episodic_compass(0.0, math.radians(30))[0], math.radians(30), rel_tol=1e-6)
    c = episodic_compass(3.0, -3.0)[0]  # turning left across the +-pi seam
    assert -math.pi <= c <= math.pi and math.isclose(c, 2 * math.pi - 6.0, rel_tol=1e-5)


@pytest.mark.parametrize("yaw", [0.0, 1.0, -2.2])
def test_polar_goal_sign_convention(yaw):
    lx, lz = forward_vector(yaw + math.pi / 2)  # the direction to the agent's left
    rho, phi = polar_goal((1.0, 1.0), yaw, (1.0 + 2 * lx, 1.0 + 2 * lz))
    assert math.isclose(rho, 2.0, rel_tol=1e-6) and math.isclose(phi, math.pi / 2, rel_tol=1e-5)
    fx, fz = forward_vector(yaw)
    rho, phi = polar_goal((0.0, 0.0), yaw, (3 * fx, 3 * fz))
    assert math.isclose(rho, 3.0, rel_tol=1e-6) and abs(phi) < 1e-6
    rho, phi = polar_goal((0.0, 0.0), yaw, (-lx, -lz))  # to the right: negative angle
    assert math.isclose(phi, -math.pi / 2, rel_tol=1e-5)


def test_episodic_to_world_inverts_episodic_gps():
    from beyond.sim.geometry import episodic_gps, episodic_to_world

    rng = np.random.default_rng(0)
    for _ in range(20):
        start, yaw = rng.uniform(-5, 5, 2), rng.uniform(-np.pi, np.pi)
        forward, right = rng.uniform(-5, 5, 2)
        x, z = episodic_to_world(start, yaw, forward, right)
        np.testing.assert_allclose(episodic_gps(start, yaw, (x, z)), [forward, right], atol=1e-5)
