import math

import pytest

from beyond.sim.metrics import path_length, soft_spl, spl, success


def test_success_needs_stop_and_distance():
    assert success(True, 0.05) == 1.0
    assert success(False, 0.05) == 0.0
    assert success(True, 0.1) == 0.0  # strictly below the success distance
    assert success(True, 0.2, success_distance=0.25) == 1.0


def test_spl_hand_computed_episode():
    # d0 = 4 m, walked 5 m, succeeded: 4 / 5.
    assert math.isclose(spl(1.0, 4.0, 5.0), 0.8)
    # Shorter than d0 (possible when stopping inside the view region): capped at 1.
    assert math.isclose(spl(1.0, 4.0, 3.9), 1.0)
    assert spl(0.0, 4.0, 4.0) == 0.0


def test_soft_spl_hand_computed_episode():
    # d0 = 10, ended 4 m away after walking 12 m: (1 - 0.4) * 10 / 12 = 0.5
    assert math.isclose(soft_spl(4.0, 10.0, 12.0), 0.5)
    # Moving away from the goal gives 0, never negative.
    assert soft_spl(12.0, 10.0, 3.0) == 0.0
    # Reached without a long detour.
    assert math.isclose(soft_spl(0.0, 10.0, 10.0), 1.0)


def test_path_length():
    assert math.isclose(path_length([(0, 0), (3, 4), (3, 5)]), 6.0)
    assert path_length([(1, 1)]) == 0.0


@pytest.mark.parametrize("d0,L,dt,expected_spl,expected_soft_spl", [
    # stopped 5 cm short (a success): SPL 2 / 2.5 = 0.8; SoftSPL (1 - 0.05 / 2) * 0.8 = 0.78
    (2.0, 2.5, 0.05, 0.8, 0.78),
    # stopped exactly at the goal: both 7.3 / 9.1
    (7.3, 9.1, 0.0, 7.3 / 9.1, 7.3 / 9.1),
])
def test_spl_and_soft_spl_on_success(d0, L, dt, expected_spl, expected_soft_spl):
    s = success(True, dt)
    assert s == 1.0
    assert math.isclose(spl(s, d0, L), expected_spl, rel_tol=1e-12)
    assert math.isclose(soft_spl(dt, d0, L), expected_soft_spl, rel_tol=1e-12)
    if dt > 0.0:  # SoftSPL also charges the distance left, SPL does not
        assert soft_spl(dt, d0, L) < spl(s, d0, L)
    else:  # on exact success the two agree
        assert math.isclose(spl(s, d0, L), soft_spl(dt, d0, L), rel_tol=1e-12)
