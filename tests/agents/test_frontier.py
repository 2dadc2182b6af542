import math

import numpy as np
import pytest

from beyond.agents.controller import GreedyController
from beyond.agents.frontier import FrontierAgent, FrontierGoalSelector
from beyond.agents.modular import GoalSelector, ModularAgent, ModularAgentConfig
from beyond.sim.actions import STOP
from beyond.perception.base import Perception
from beyond.perception.ground_truth import GroundTruthPerception
from beyond.mapping.semantic_map import OCCUPIED, MapConfig, SemanticMap, category_channel
from beyond.sim.config import EnvConfig, SensorConfig
from beyond.sim.env import ObjectNavEnv


def test_controller_turns_toward_the_goal_then_walks():
    c = GreedyController()
    assert c.act([2.0, math.radians(60)]) == 2  # goal to the left: TURN_LEFT
    assert c.act([2.0, math.radians(-60)]) == 3
    assert c.act([2.0, math.radians(5)]) == 1


def _map_with_room():
    m = SemanticMap(MapConfig(size=64, crop=32, edge_margin=8))
    m.explored[:] = 0
    m.explored[20:44, 20:44] = 1  # a seen square around the start (32, 32)
    m.grid[OCCUPIED, 20:44, 20] = 1
    return m


def test_frontier_is_the_nearest_reachable_edge_of_the_explored_area():
    m = _map_with_room()
    sel = FrontierGoalSelector(seen_radius=0.1)
    sel.update(m, target=3)
    goal = sel.select(m, target=3, obstacles=m.grid[OCCUPIED] > 0)
    # The wall on column 20 closes the left side: the nearest frontier is on another side.
    r, c = goal
    assert m.explored[r, c] and not m.grid[OCCUPIED, r, c]
    assert r in (20, 43) or c == 43
    assert abs(r - 32) + abs(c - 32) <= 12 + 11


def test_target_on_the_map_wins_over_frontiers():
    m = _map_with_room()
    m.grid[category_channel(3), 25, 40] = 1
    sel = FrontierGoalSelector()
    sel.update(m, target=3)
    assert sel.select(m, target=3, obstacles=m.grid[OCCUPIED] > 0) == (25, 40)


def test_a_target_that_never_confirms_is_set_aside():
    """Standing next to a mapped target for give_up_steps selections without the stop rule
    firing: a false detection. Its cells are set aside and a farther real one is chosen."""
    m = _map_with_room()
    m.grid[category_channel(3), 33, 34] = 1  # 0.1 m away: a false detection
    m.grid[category_channel(3), 25, 40] = 1  # 0.53 m from it: also set aside with it (1 m radius)
    m.grid[category_channel(3), 50, 55] = 1  # 1.35 m away: the next candidate
    sel = FrontierGoalSelector(give_up_steps=5, give_up_radius=1.0)
    obstacles = m.grid[OCCUPIED] > 0
    def plan_step():
        sel.update(m, target=3)
        return sel.select(m, target=3, obstacles=obstacles)

    goals = [plan_step() for _ in range(7)]
    assert goals[:5] == [(33, 34)] * 5
    assert goals[5] == (50, 55) and goals[6] == (50, 55)
    # The set-aside region is remembered: re-mapping the false cell does not bring it back.
    m.grid[category_channel(3), 33, 34] = 1
    assert plan_step() == (50, 55)
    # select() alone changes nothing: the same goal however often it is asked.
    assert [sel.select(m, target=3, obstacles=obstacles) for _ in range(20)] == [(50, 55)] * 20
    sel.reset()
    assert plan_step() == (33, 34)


def test_nothing_left_to_explore_gives_none():
    m = SemanticMap(MapConfig(size=64, crop=32, edge_margin=8))
    m.explored[:] = 1
    sel = FrontierGoalSelector()
    with pytest.raises(RuntimeError, match="update"):
        sel.select(m, target=0, obstacles=np.zeros((64, 64), bool))
    sel.update(m, target=0)
    assert sel.select(m, target=0, obstacles=np.zeros((64, 64), bool)) is None


def test_frontier_agent_finds_the_bed_in_an_open_room(open_room):
    cfg = EnvConfig(sensor=SensorConfig(width=160, height=120, semantic_category=True))
    env = ObjectNavEnv(cfg, dataset=open_room(start_xz=(9.0, 9.0), yaw=0.0), scene_dir=open_room.scene_dir)
    agent = FrontierAgent()
    agent.reset()
    obs, info = env.reset()
    done = False
    while not done:
        obs, _, term, trunc, info = env.step(agent.act(obs)["action"])
        done = term or trunc
    assert term and info["success"] == 1.0
    assert info["num_steps"] < 150
    state = agent.debug_state()
    assert state["map"].shape == (25, 512, 512) and state["global_goal"] is not None


class ScriptedPerception(Perception):
    """Returns the given label images in turn (map and stop labels alike); ``opinions``: what
    ``second_opinion`` answers, in turn (None: no second opinion), and the targets it was asked for."""

    def __init__(self, frames, opinions=None):
        self.frames = list(frames)
        self.opinions = None if opinions is None else list(opinions)
        self.asked = []

    def labels(self, observations):
        return self.frames.pop(0)

    def second_opinion(self, target):
        if self.opinions is None:
            return None
        self.asked.append(target)
        return self.opinions.pop(0)


def _facing_a_close_wall(label_frames, map_config, perception=None):
    h, w = 48, 64
    obs = {"depth": np.full((h, w, 1), (0.8 - 0.5) / 4.5, np.float32), "gps": np.zeros(2, np.float32),
           "compass": np.zeros(1, np.float32), "objectgoal": np.array([3]), "rgb": np.zeros((h, w, 3), np.uint8)}
    agent = FrontierAgent(perception=perception or ScriptedPerception(label_frames), map_config=map_config)
    agent.reset()
    return [agent.act(obs)["action"] for _ in label_frames]


def test_the_second_opinion_is_asked_only_when_the_frame_says_stop_and_can_veto_it():
    h, w = 48, 64
    target = np.full((h, w), -1, np.int16)
    target[:, 16:48] = 3  # a target 0.8 m ahead, within reach
    other = np.full((h, w), -1, np.int16)
    right_half = np.zeros((h, w), bool)
    right_half[:, 40:] = True  # agrees on 8 of the 32 target columns: 384 pixels, enough at 64x48
    few = np.zeros((h, w), bool)
    few[0, 16] = True  # agrees on one pixel: too few
    p = ScriptedPerception([other, target, target], opinions=[few, right_half])
    actions = _facing_a_close_wall(list(p.frames), MapConfig(), p)
    assert actions[0] != STOP and actions[1] != STOP and actions[2] == STOP
    assert p.asked == [3, 3]  # not on the first frame: it had no target to confirm


class CheckedPerception(ScriptedPerception):
    """A scripted perception whose stop check answers ``checks`` in turn (below 0.5: a veto)."""

    check_threshold = 0.5

    def __init__(self, frames, checks):
        super().__init__(frames)
        self.checks, self.checked = list(checks), []

    def check_stop(self, target, pitch):
        self.checked.append(target)
        return self.checks.pop(0)


def test_the_stop_check_can_veto_a_stop_and_is_asked_only_when_the_rule_fires():
    h, w = 48, 64
    target = np.full((h, w), -1, np.int16)
    target[:, 16:48] = 3  # a target 0.8 m ahead, within reach
    other = np.full((h, w), -1, np.int16)
    p = CheckedPerception([other, target, target], checks=[0.2, None])
    actions = _facing_a_close_wall(list(p.frames), MapConfig(), p)
    assert actions[0] != STOP and actions[1] != STOP  # vetoed (0.2 < 0.5)
    assert actions[2] == STOP  # None: no region to check, the rule decides
    assert p.checked == [3, 3]  # asked on the frames where the rule fired, not on the first


def test_stop_needs_the_votes_to_confirm_the_target():
    h, w = 48, 64
    target = np.full((h, w), -1, np.int16)
    target[:, 16:48] = 3  # a target 0.8 m ahead, within reach
    other = np.full((h, w), -1, np.int16)
    # Ground-truth-style map: the first sight stops.
    assert _facing_a_close_wall([target], MapConfig())[0] == STOP
    # With votes: one frame is not enough; the second view of the same cells confirms it.
    first, second = _facing_a_close_wall([target, target], MapConfig(label_votes=True))
    assert first != STOP and second == STOP
    # Views that saw no target there outvote the ones that do when they are more than twice as many.
    assert STOP not in _facing_a_close_wall([other] * 5 + [target] * 2, MapConfig(label_votes=True))
    assert _facing_a_close_wall([other] * 4 + [target] * 2, MapConfig(label_votes=True))[-1] == STOP


def test_the_learned_agent_votes_and_maps_nothing_above_door_height():
    from beyond.agents.factory import build_agent
    from beyond.perception.learned import LearnedPerception

    learned, gt = build_agent("frontier+learned"), build_agent("frontier")
    assert isinstance(learned.perception, LearnedPerception)
    cfg = learned.map.config
    assert cfg.label_votes and cfg.max_height <= cfg.obstacle_max_height
    # The ground-truth agent's map is the paper's: no votes, wall-mounted objects up to 2.3 m.
    assert not gt.map.config.label_votes and gt.map.config == MapConfig()


class CountingSelector(GoalSelector):
    """Always the same goal; counts the calls."""

    def __init__(self, goal):
        self.goal, self.updates, self.selects = goal, 0, 0

    def update(self, semantic_map, target):
        self.updates += 1

    def select(self, semantic_map, target, obstacles):
        self.selects += 1
        return self.goal


def test_the_selector_is_updated_once_per_step_when_the_planner_retries():
    """A goal inside a closed box: the comfortable inflation leaves no way to it, so the agent
    retries with the tight one, selecting twice on one step; the selector's state (update) still
    advances once per step."""
    selector = CountingSelector(goal=(256, 300))
    agent = ModularAgent(GroundTruthPerception(), selector, config=ModularAgentConfig(initial_turns=0))
    agent.reset()
    box = np.zeros((512, 512), bool)
    box[236:277, 280:321] = True
    box[237:276, 281:320] = False
    h, w = 48, 64
    obs = {"depth": np.zeros((h, w, 1), np.float32), "semantic_category": np.full((h, w, 1), -1, np.int16),
           "gps": np.zeros(2, np.float32), "compass": np.zeros(1, np.float32), "objectgoal": np.array([3]),
           "rgb": np.zeros((h, w, 3), np.uint8)}
    for _ in range(5):
        agent.map.grid[OCCUPIED][box] = 1
        agent.act(obs)
    assert selector.updates == 5 and selector.selects == 10
    assert agent.global_goal == (256, 300)


def test_goal_selector_is_abstract():
    with pytest.raises(TypeError):
        GoalSelector()


def test_outvoted_target_cells_are_no_goal():
    from beyond.agents.frontier import FrontierGoalSelector
    from beyond.mapping.semantic_map import SemanticMap

    m = SemanticMap(MapConfig(label_votes=True))
    h, w = 48, 64
    depth = np.full((h, w), (2.0 - 0.5) / 4.5, np.float32)
    target = np.full((h, w), -1, np.int16)
    target[:, 16:48] = 3
    m.update(depth, target, np.zeros(2), 0.0)
    selector = FrontierGoalSelector()
    selector.update(m, 3)
    assert selector.mapped_target is not None  # seen once as the target: a goal
    for _ in range(3):  # three views of the same place without it
        m.update(depth, np.full((h, w), -1, np.int16), np.zeros(2), 0.0)
    selector.update(m, 3)
    assert selector.mapped_target is None
    # set aside for good, even if a new view brings its votes back to half the rival's...
    m.update(depth, target, np.zeros(2), 0.0)
    assert not m.outvoted_mask(3).any()
    selector.update(m, 3)
    assert selector.mapped_target is None
    # ...until nothing else is left to go to: then outvoted cells are goals again
    selector.no_goal()
    for _ in range(3):
        m.update(depth, np.full((h, w), -1, np.int16), np.zeros(2), 0.0)
    assert m.outvoted_mask(3).any()
    selector.update(m, 3)
    assert selector.mapped_target is not None


def test_a_target_the_agent_never_gets_closer_to_is_set_aside():
    from beyond.agents.frontier import FrontierGoalSelector
    from beyond.mapping.semantic_map import SemanticMap, category_channel

    m = SemanticMap(MapConfig())
    r, c = m.agent_cell()
    m.grid[category_channel(3), r - 60, c] = 1  # 3 m ahead, behind a wall say
    selector = FrontierGoalSelector(approach_patience=5)
    # Stepping back and forth between two cells 5 cm apart: never next to the target, never
    # standing still, never closer than the first time.
    seen = []
    for k in range(8):
        m.pose = (0.0, 0.05 * (k % 2), 0.0)
        selector.update(m, 3)
        seen.append(selector.mapped_target)
    assert seen[:6] == [(r - 60, c)] * 6 and seen[6] is None  # set aside after 5 steps without approach
    # walking towards it keeps it
    selector = FrontierGoalSelector(approach_patience=5)
    for k in range(8):
        m.pose = (0.1 * k, 0.0, 0.0)
        selector.update(m, 3)
        assert selector.mapped_target == (r - 60, c)
