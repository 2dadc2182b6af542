"""The greedy shortest-path oracle: action semantics, consistency and success / SPL in scenes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from beyond.sim.apartment import generate_apartment
from beyond.sim.builder import SceneBuilder, single_room_scene, two_closed_rooms_scene, wall_with_gap_scene
from beyond.sim.navigation import NavGrid
from beyond.sim.actions import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from beyond.sim.oracle import GreedyOracle, apply_action, oracle_action_for


def three_rooms_with_doors():
    """Two rooms side by side and a hallway above them, joined by 0.9 m doors; a table and a sofa."""
    b = SceneBuilder("three_rooms", 0, (-0.1, -0.1, 8.1, 7.1), 2.6)
    a = b.add_room("bedroom", (0, 0, 4, 4))
    c = b.add_room("office", (4, 0, 8, 4))
    b.add_room("hallway", (0, 4, 8, 7))
    for w in ((0, 0, 8, 0), (0, 7, 8, 7), (0, 0, 0, 7), (8, 0, 8, 7)):
        b.add_wall(*w)
    h = 0.05
    b.add_wall(4, 0, 4, 1.5 - h)          # door between the rooms at z in (1.5, 2.4)
    b.add_wall(4, 2.4 + h, 4, 4)
    b.add_wall(0, 4, 2.0 - h, 4)          # door bedroom -> hallway at x in (2.0, 2.9)
    b.add_wall(2.9 + h, 4, 6.0 - h, 4)    # door office -> hallway at x in (6.0, 6.9)
    b.add_wall(6.9 + h, 4, 8, 4)
    b.add_box_object("table", "table", a.room_id, (1.0, 0, 1.2), (2.2, 0.75, 2.0))
    b.add_box_object("sofa", "sofa", c.room_id, (5.0, 0, 0.3), (7.0, 0.8, 1.1))
    b.add_box_object("picture", "picture", c.room_id, (7.9, 1.2, 2.0), (7.95, 1.8, 3.0))  # not an obstacle
    return b.build()


def cluttered_room():
    objs = [("table", (2.0, 0, 1.5), (3.0, 0.75, 2.5)), ("bed", (4.0, 0, 0.2), (5.5, 0.6, 2.0)),
            ("chair", (1.0, 0, 3.0), (1.5, 0.9, 3.5)), ("cabinet", (3.2, 0, 3.2), (3.8, 1.8, 3.9)),
            ("plant", (0.3, 0, 0.3), (0.6, 1.2, 0.6))]
    return single_room_scene(6, 4, objects=objs)


def run_episodes(scene, n_goals, n_starts, seed, max_steps=500, goal_sets=False):
    g = NavGrid.build(scene)
    comp = g.largest_component()
    rng = np.random.default_rng(seed)
    results = []
    for _ in range(n_goals):
        goal = np.array(g.sample_navigable(rng, comp))
        if goal_sets:  # a patch of view points, 0.1 m lattice, around the goal point
            offs = np.stack(np.meshgrid(np.arange(-3, 4), np.arange(-3, 4)), -1).reshape(-1, 2) * 0.1
            pts = [goal + o for o in offs if g.is_navigable(*(goal + o)) and g.component_at(*(goal + o)) == comp]
            sources = np.array(pts)
        else:
            sources = goal[None]
        f = g.distance_field(sources)
        oracle = GreedyOracle(g.scene, g, f)
        for _ in range(n_starts):
            s = g.sample_navigable(rng, comp)
            if f.distance(*s) < 0.5:
                continue
            ep = oracle.rollout(s[0], s[1], rng.uniform(-math.pi, math.pi), max_steps=max_steps)
            results.append(ep)
    return results


def assert_no_repeated_state(ep):
    seen = set()
    for x, z, yaw in ep.states:
        key = (round(x, 6), round(z, 6), round(math.remainder(yaw, 2 * math.pi), 6))
        assert key not in seen, f"the oracle revisited state {key}"
        seen.add(key)


# ------------------------------------------------------------------------------------------
def test_apply_action_semantics():
    g = NavGrid.build(single_room_scene(6, 4))
    x, z, yaw, col = apply_action(g, 3.0, 2.0, 0.0, TURN_LEFT)
    assert (x, z, col) == (3.0, 2.0, False) and yaw == pytest.approx(math.radians(30))
    x, z, _, col = apply_action(g, 3.0, 2.0, math.pi / 2, MOVE_FORWARD)
    assert not col and (x, z) == pytest.approx((2.75, 2.0))  # turned left from -z faces -x
    assert apply_action(g, 3.0, 2.0, 0.0, TURN_RIGHT)[2] == pytest.approx(-math.radians(30))
    assert apply_action(g, 3.0, 2.0, 0.5, STOP) == (3.0, 2.0, 0.5, False)
    x, z, _, col = apply_action(g, 3.0, 0.3, 0.0, MOVE_FORWARD)  # into the wall at z = 0.05
    assert col and z == pytest.approx(0.05 + g.radius, abs=2e-4)
    with pytest.raises(ValueError, match="unknown action"):
        apply_action(g, 3.0, 2.0, 0.0, 7)


def test_first_actions_and_stop():
    g = NavGrid.build(single_room_scene(8, 6))
    f = g.distance_field([(4.0, 3.0)])
    o = GreedyOracle(g.scene, g, f)
    assert o.act(4.0, 3.0, 0.3) == STOP and o.act(4.05, 3.02, 0.0) == STOP
    assert o.act(4.0, 5.0, 0.0) == MOVE_FORWARD   # goal straight ahead (-z)
    assert o.act(6.0, 3.0, 0.0) == TURN_LEFT      # goal at -x: turn left
    assert o.act(2.0, 3.0, 0.0) == TURN_RIGHT     # goal at +x: turn right
    assert o.act(4.0, 1.0, 0.0) in (TURN_LEFT, TURN_RIGHT)  # goal behind
    assert oracle_action_for(g, f, 4.0, 5.0, 0.0) == MOVE_FORWARD
    with pytest.raises(ValueError, match="finite"):
        o.act(float("nan"), 3.0, 0.0)
    other = NavGrid.build(single_room_scene(8, 6))
    with pytest.raises(ValueError, match="navgrid"):
        GreedyOracle(g.scene, other, f)


def test_unreachable_goal_stops():
    g = NavGrid.build(two_closed_rooms_scene())
    f = g.distance_field([(6.0, 2.0)])
    ep = GreedyOracle(g.scene, g, f).rollout(2.0, 2.0, 0.0)
    assert ep.actions == [STOP] and not ep.success and ep.spl == 0.0


@pytest.mark.parametrize("make_scene", [wall_with_gap_scene, cluttered_room, three_rooms_with_doors])
def test_oracle_reaches_point_goals(make_scene):
    eps = run_episodes(make_scene(), n_goals=12, n_starts=10, seed=0)
    assert len(eps) >= 100
    success = np.mean([e.success for e in eps])
    spl = np.mean([e.spl for e in eps])
    assert success >= 0.99, f"success {success:.3f}"
    assert spl >= 0.9, f"SPL {spl:.3f}"
    for e in eps:
        assert_no_repeated_state(e)
        assert e.actions[-1] == STOP or len(e.actions) == 500


def test_oracle_reaches_view_point_sets():
    eps = run_episodes(three_rooms_with_doors(), n_goals=8, n_starts=8, seed=1, goal_sets=True)
    assert len(eps) >= 50
    assert np.mean([e.success for e in eps]) >= 0.99
    assert np.mean([e.spl for e in eps]) >= 0.9


def test_oracle_on_generated_apartments():
    eps = []
    for seed in (0, 1, 2):
        eps += run_episodes(generate_apartment(seed), n_goals=5, n_starts=8, seed=seed)
    assert len(eps) >= 100
    assert np.mean([e.success for e in eps]) >= 0.99
    assert np.mean([e.spl for e in eps]) >= 0.9


