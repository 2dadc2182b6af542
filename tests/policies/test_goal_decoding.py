"""The global policy's two decodings on hand-made outputs, and the polar conversion they rely on."""

import math

import numpy as np
import pytest

from beyond.mapping.semantic_map import MapConfig, SemanticMap
from beyond.policies.goal_decoding import decode_cartesian, decode_polar
from beyond.sim.geometry import episodic_polar, polar_to_episodic


def test_cartesian_reads_a_cell_of_the_agent_centred_crop():
    agent = (300, 200)
    assert decode_cartesian([0.5, 0.5], agent, 256, 512) == (300 - 128 + 128, 200 - 128 + 128)  # round(127.5) = 128
    assert decode_cartesian([0.0, 0.0], agent, 256, 512) == (172, 72)  # the crop's top-left cell
    assert decode_cartesian([1.0, 0.0], agent, 256, 512) == (172 + 255, 72)  # rows follow y[0]
    # off the map: clamped to the nearest cell on it
    assert decode_cartesian([0.0, 0.0], (10, 500), 256, 512) == (0, 500 - 128)
    assert decode_cartesian([1.0, 1.0], (10, 500), 256, 512) == (10 - 128 + 255, 511)


def test_cartesian_goal_cell_agrees_with_the_crop_the_policy_sees():
    m = SemanticMap(MapConfig())
    m.update(np.full((48, 64), 0.3, np.float32), None, [0.0, 0.0], 0.0)
    cell = decode_cartesian([0.25, 0.75], m.agent_cell(), 256, 512)
    m.grid[0, cell[0], cell[1]] = 1
    crop = m.crop()
    i, j = round(0.25 * 255), round(0.75 * 255)
    assert crop[0, i, j] == 1 and crop[0].sum() == m.grid[0][m.agent_cell()[0] - 128:m.agent_cell()[0] + 128,
                                                             m.agent_cell()[1] - 128:m.agent_cell()[1] + 128].sum()


def test_polar_maps_the_unit_square_to_distance_and_bearing():
    assert decode_polar([0.0, 0.5], 6.4) == (0.0, 0.0)
    rho, phi = decode_polar([1.0, 0.75], 6.4)
    assert rho == pytest.approx(6.4) and phi == pytest.approx(math.pi / 2)  # to the left
    assert decode_polar([0.5, 0.0], 6.4) == (pytest.approx(3.2), pytest.approx(-math.pi))
    # (rho, phi) = 2 m to the left of an agent at the start facing its start heading
    f, r = polar_to_episodic([0.0, 0.0], 0.0, 2.0, math.pi / 2)
    assert (f, r) == (pytest.approx(0.0, abs=1e-9), pytest.approx(-2.0))


@pytest.mark.parametrize("compass", [0.0, 0.7, -2.5, math.pi - 0.01])
def test_polar_to_episodic_inverts_episodic_polar(compass):
    agent = (1.5, -0.75)
    for rho, phi in ((2.0, 0.3), (0.6, -2.9), (4.0, 1.6)):
        point = polar_to_episodic(agent, compass, rho, phi)
        back = episodic_polar(agent, compass, point)
        assert back[0] == pytest.approx(rho, abs=1e-5) and back[1] == pytest.approx(phi, abs=1e-5)


@pytest.mark.parametrize("bad,error", [([0.5], ValueError), ([1.2, 0.5], ValueError), ([float("nan"), 0.5],
                                                                                       FloatingPointError)])
def test_bad_outputs_are_named(bad, error):
    with pytest.raises(error):
        decode_cartesian(bad, (0, 0), 256, 512)
    with pytest.raises(error):
        decode_polar(bad, 6.4)
