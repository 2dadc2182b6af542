import math

import numpy as np
import pytest

from beyond.agents.stop_rule import StopRule, StopRuleConfig, target_horizontal_distances
from beyond.sim.config import EnvConfig, EpisodeConfig, SensorConfig
from beyond.sim.env import ObjectNavEnv
from beyond.sim.episodes import generate_dataset


def frame(depth_m, target_rect, target=5, shape=(48, 64)):
    d = np.full(shape, 1.0, np.float32)
    lab = np.full(shape, -1, np.int16)
    r0, r1, c0, c1 = target_rect
    d[r0:r1, c0:c1] = (depth_m - 0.5) / 4.5
    lab[r0:r1, c0:c1] = target
    return d[..., None], lab


def test_stops_only_near_and_in_view():
    rule = StopRule()
    assert rule.should_stop(*frame(0.6, (10, 30, 20, 40)), target=5)
    assert not rule.should_stop(*frame(2.0, (10, 30, 20, 40)), target=5)  # too far
    assert not rule.should_stop(*frame(0.6, (10, 30, 20, 40)), target=3)  # other category
    assert not rule.should_stop(*frame(0.6, (10, 11, 20, 21)), target=5)  # one pixel: noise
    d, lab = frame(0.6, (10, 30, 20, 40))
    d[...] = 0.0  # closer than the depth sensor's minimum: within reach
    assert rule.should_stop(d, lab, target=5)


def test_min_pixels_can_be_lowered_for_one_call():
    rule = StopRule(StopRuleConfig(min_pixels=3000))  # 30 pixels at 48 x 64
    d, lab = frame(0.6, (20, 25, 30, 34))  # 20 target pixels within reach
    assert rule.evidence(d, lab, 5) is None
    assert rule.evidence(d, lab, 5, min_pixels=1500).sum() == 20
    assert rule.agreed_evidence(d, lab, 5, 0.0, lambda t: None, min_pixels=1500)[0].sum() == 20
    assert rule.agreed_evidence(d, lab, 5, 0.0, lambda t: None)[0] is None


def test_horizontal_distance_accounts_for_the_column_angle():
    depth = np.full((1, 2), 1.0)
    dist = target_horizontal_distances(depth, np.ones((1, 2), bool), hfov_deg=90.0)
    # f = 1 pixel: columns at x_c = -0.5 and +0.5; z-depth 1 -> sqrt(1.25)
    assert np.allclose(dist, math.sqrt(1.25))


def test_bad_input():
    with pytest.raises(ValueError, match="reach"):
        StopRuleConfig(reach=1.5)
    with pytest.raises(ValueError, match="differ in shape"):
        StopRule().should_stop(np.zeros((4, 4, 1)), np.zeros((4, 5), np.int16), 1)


def test_never_stops_outside_the_success_region():
    """Precision on the simulator: whenever the rule fires, STOP there would be a success."""
    ds = generate_dataset(EpisodeConfig(split="val", num_scenes=2, episodes_per_scene=3), progress=False)
    env = ObjectNavEnv(EnvConfig(sensor=SensorConfig(width=160, height=120, semantic_category=True)), dataset=ds)
    rule, rng = StopRule(), np.random.default_rng(0)
    fired = 0
    for k in range(len(ds.episodes)):
        obs, _ = env.reset(options={"episode_index": k})
        t, target = env.task, int(obs["objectgoal"][0])
        for _ in range(40):
            g = t.goals[rng.integers(len(t.goals))]
            x, z = g.position[0] + rng.uniform(-2, 2), g.position[2] + rng.uniform(-2, 2)
            if not t.assets.navgrid.is_navigable(x, z):
                continue
            t.agent_state.position[:] = (x, 0.0, z)
            t.agent_state.yaw = math.atan2(-(g.position[0] - x), -(g.position[2] - z)) + rng.uniform(-0.6, 0.6)
            o = t.observations()
            if rule.should_stop(o["depth"], o["semantic_category"][..., 0], target):
                fired += 1
                assert t.distance_to_goal() < 0.1
    assert fired >= 10


def test_pitch_changes_the_horizontal_distance():
    # A pixel on the optical axis at z-depth 1 m: level camera -> 1 m; tilted up 60 deg -> 0.5 m.
    depth = np.ones((1, 1))
    mask = np.ones((1, 1), bool)
    assert np.allclose(target_horizontal_distances(depth, mask, 90.0), 1.0)
    assert np.allclose(target_horizontal_distances(depth, mask, 90.0, pitch=math.radians(60)), 0.5)


def test_mapped_target_within_reach_needs_a_clear_line():
    from beyond.agents.stop_rule import mapped_target_within_reach

    target = np.zeros((40, 40), bool)
    occupied = np.zeros((40, 40), bool)
    target[20, 30] = True
    assert mapped_target_within_reach(target, occupied, (20, 20), reach_cells=12)
    assert not mapped_target_within_reach(target, occupied, (20, 20), reach_cells=8)  # too far
    occupied[15:26, 25] = True  # a wall between the agent and the target
    assert not mapped_target_within_reach(target, occupied, (20, 20), reach_cells=12)


def test_target_labels_on_the_floor_are_not_evidence():
    # Looking down 60 deg, the centre of the frame at z-depth d is 0.88 - 0.866 d above the floor
    # and 0.5 d ahead: at d = 1.016 m the floor 0.51 m ahead, at d = 0.8 m a point 0.19 m up.
    rule = StopRule()
    down = math.radians(-60)
    assert not rule.should_stop(*frame(0.88 / math.sin(math.radians(60)), (21, 27, 22, 42)), target=5, pitch=down)
    assert rule.should_stop(*frame(0.8, (21, 27, 22, 42)), target=5, pitch=down)
    # without the height limit the floor counts (the rule of before)
    assert StopRule(StopRuleConfig(min_height=0.0)).should_stop(
        *frame(0.88 / math.sin(math.radians(60)), (21, 27, 22, 42)), target=5, pitch=down)
    with pytest.raises(ValueError, match="min_height"):
        StopRuleConfig(min_height=-0.1)
