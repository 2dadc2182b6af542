"""The learned local planner inside the modular agent: its STOP means 'local goal reached' and
never reaches the environment; only the shared stop rule ends an episode."""

import numpy as np
import torch

from beyond.agents.frontier import FrontierAgent
from beyond.policies.local_planner import LearnedPlanner
from beyond.policies.planner_net import PlannerNet, PlannerNetConfig
from beyond.sim.actions import NAVIGATION_ACTIONS, STOP
from beyond.sim.config import EnvConfig, SensorConfig
from beyond.sim.env import ObjectNavEnv


class ConstantPlanner:
    """A local planner that gives the same action on every step, counting its calls."""

    def __init__(self, action: int):
        self.action = action
        self.calls = 0

    def reset(self):
        pass

    def act(self, pointgoal, observations):
        self.calls += 1
        return self.action


def test_the_planners_stop_never_ends_an_objectnav_episode(open_room):
    cfg = EnvConfig(sensor=SensorConfig(width=64, height=48, semantic_category=True))
    # Start far from the bed, facing away: the stop rule cannot fire for a while.
    env = ObjectNavEnv(cfg, dataset=open_room(start_xz=(10.0, 10.0), yaw=0.0), scene_dir=open_room.scene_dir)
    planner = ConstantPlanner(STOP)  # 'reached' on every step
    agent = FrontierAgent(controller=planner, sensor=cfg.sensor, task=cfg.task)
    agent.reset()
    obs, info = env.reset()
    actions = []
    for _ in range(40):
        a = agent.act(obs)["action"]
        actions.append(a)
        obs, _, term, trunc, info = env.step(a)
        if term or trunc:
            break
    assert planner.calls > 10 and agent.local_planner_stops == planner.calls
    # every planner STOP became a step toward a re-planned goal, never the env's STOP
    assert STOP not in actions[:-1] and not (term and info["success"] == 0.0)
    assert info["num_steps"] >= 20


def test_learned_planner_controller_gives_navigation_actions_and_keeps_its_memory():
    torch.manual_seed(0)
    net = PlannerNet(PlannerNetConfig(input_size=(60, 80)))
    planner = LearnedPlanner(model=net)
    rng = np.random.default_rng(0)
    obs = {"rgb": rng.integers(0, 256, (480, 640, 3), dtype=np.uint8),
           "depth": rng.random((480, 640, 1), dtype=np.float32)}
    # the agent's look-around turns before the first call: the network starts as in training,
    # with a fresh memory and no previous action
    planner.executed(2)
    assert int(planner.prev_action) == 0
    a = planner.act([2.0, 0.1], obs)
    assert a in NAVIGATION_ACTIONS and int(planner.prev_action) == a + 1 and float(planner.mask) == 1.0
    h = planner.hidden.clone()
    planner.act([1.8, 0.1], obs)
    assert not torch.equal(h, planner.hidden)
    planner.executed(4)  # the agent looked up: no navigation action for the network's input
    assert int(planner.prev_action) == 0
    planner.executed(1)
    assert int(planner.prev_action) == 2
    planner.reset()
    assert float(planner.hidden.abs().sum()) == 0.0 and int(planner.prev_action) == 0
    for bad in ([float("nan"), 0.0], [1.0]):
        try:
            planner.act(bad, obs)
        except ValueError as e:
            assert "local goal" in str(e)
        else:
            raise AssertionError("a bad local goal must be an error")


def test_a_planner_that_makes_no_progress_hands_over_to_the_greedy_controller(open_room):
    from beyond.agents.modular import ModularAgentConfig

    cfg = EnvConfig(sensor=SensorConfig(width=64, height=48, semantic_category=True))
    env = ObjectNavEnv(cfg, dataset=open_room(start_xz=(10.0, 10.0), yaw=0.0), scene_dir=open_room.scene_dir)
    planner = ConstantPlanner(2)  # TURN_LEFT for ever: it never moves the agent
    config = ModularAgentConfig(planner_patience=8, planner_min_progress=0.5, greedy_takeover=5)
    agent = FrontierAgent(controller=planner, sensor=cfg.sensor, task=cfg.task, config=config)
    agent.reset()
    obs, info = env.reset()
    start = np.array(obs["gps"])
    # the look around (12 turns), 7 planner steps, and on the 8th without progress 5 greedy steps
    for _ in range(12 + 7 + 5):
        obs, _, term, trunc, info = env.step(agent.act(obs)["action"])
    assert agent.greedy_takeovers == 1 and planner.calls == 7  # the planner was not asked during the takeover
    assert np.hypot(*(np.array(obs["gps"]) - start)) >= 0.5  # the greedy steps moved the agent
    for _ in range(3):
        agent.act(obs)
    assert planner.calls == 10  # and it is back in charge afterwards


def test_no_goal_left_brings_back_the_targets_set_aside():
    from beyond.agents.frontier import FrontierGoalSelector
    from beyond.mapping.semantic_map import SemanticMap

    sel = FrontierGoalSelector()
    m = SemanticMap()
    sel.update(m, 3)
    sel._rejected[10:20, 10:20] = True
    sel.no_goal()
    assert not sel._rejected.any()
