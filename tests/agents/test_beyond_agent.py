"""The BEyond agent: the policy's goal drives A* (or the planner directly, polar), decisions come
every decision_interval steps, only the stop rule sends STOP, and bad policies are named errors."""

import math

import numpy as np
import pytest
import torch

from beyond.agents.beyond_agent import BeyondAgent, BeyondAgentConfig
from beyond.agents.factory import build_agent, build_beyond_agent
from beyond.policies.global_policy import GlobalPolicyConfig, GlobalPolicyNet
from beyond.sim.actions import STOP
from beyond.sim.config import EnvConfig, SensorConfig
from beyond.sim.env import ObjectNavEnv

CFG = EnvConfig(sensor=SensorConfig(width=64, height=48, semantic_category=True))


def run(agent, open_room, steps=60, start=(10.0, 10.0), yaw=0.0):
    env = ObjectNavEnv(CFG, dataset=open_room(start_xz=start, yaw=yaw), scene_dir=open_room.scene_dir)
    agent.reset()
    obs, info = env.reset()
    actions = []
    for _ in range(steps):
        a = agent.act(obs)["action"]
        actions.append(a)
        obs, _, term, trunc, info = env.step(a)
        if term or trunc:
            break
    return actions, info


def policy(decoding="cartesian", seed=0, goal=None):
    """An untrained policy; with ``goal`` (pre-sigmoid), one that always outputs it."""
    torch.manual_seed(seed)
    net = GlobalPolicyNet(GlobalPolicyConfig(decoding=decoding)).eval()
    if goal is not None:
        with torch.no_grad():
            net.actor.weight.zero_()
            net.actor.bias.copy_(torch.tensor(goal))
    return net


@pytest.mark.parametrize("interval", [1, 8])
def test_decisions_come_every_interval_and_only_the_stop_rule_stops(open_room, interval):
    # a goal 5 m ahead-left of wherever the agent is: never reached within 8 steps
    agent = build_beyond_agent(CFG, BeyondAgentConfig(decision_interval=interval, target_handover=False), "gt",
                               "greedy", policy(goal=[-2.0, -2.0]))
    actions, info = run(agent, open_room, steps=50)
    navigating = 50 - (agent.config.initial_turns + 1)
    assert len(actions) == 50 and STOP not in actions  # the bed is out of reach for 50 steps
    if interval == 1:
        assert agent.decisions >= navigating - 2  # every planning step (recoveries aside)
    else:
        assert 2 <= agent.decisions <= math.ceil(navigating / interval) + 3  # sooner only when a goal is reached
    assert agent.global_goal is not None and agent.path is not None


def test_the_cartesian_goal_is_the_decoded_cell_and_survives_a_map_shift(open_room):
    agent = build_beyond_agent(CFG, BeyondAgentConfig(target_handover=False), "gt", "greedy", None)
    env = ObjectNavEnv(CFG, dataset=open_room(), scene_dir=open_room.scene_dir)
    agent.reset()
    obs, _ = env.reset()
    agent.perceive(obs)
    agent.set_goal([0.25, 0.75])
    r, c = agent.map.agent_cell()
    expected = agent.map.cell_to_episodic(r - 128 + round(0.25 * 255), c - 128 + round(0.75 * 255))
    assert agent.goal_selector.goal_point == pytest.approx(expected)
    before = agent.map.episodic_to_cell(*agent.goal_selector.goal_point)
    agent.map._shift(7, -5)
    after = agent.map.episodic_to_cell(*agent.goal_selector.goal_point)
    assert after == (before[0] + 7, before[1] - 5)  # an episodic point moves with the map's contents


def test_polar_goal_goes_to_the_planner_relative_to_the_heading_at_the_decision(open_room):
    seen = []

    class Recorder:
        def reset(self):
            pass

        def act(self, pointgoal, observations=None):
            seen.append(np.array(pointgoal))
            return 1  # forward

    agent = BeyondAgent(None, sensor=CFG.sensor, task=CFG.task, controller=Recorder(),
                        beyond=BeyondAgentConfig(decoding="polar", target_handover=False, decision_interval=100,
                                                   polar_planning="direct"))
    env = ObjectNavEnv(CFG, dataset=open_room(), scene_dir=open_room.scene_dir)
    agent.reset()
    obs, _ = env.reset()
    for _ in range(agent.config.initial_turns):  # the look around: 12 turns of 30 degrees, back to the start heading
        obs, *_ = env.step(agent.act(obs)["action"])
    step = agent.perceive(obs)
    agent.set_goal([0.5, 0.75])  # 3.2 m, 90 degrees to the left
    agent.act_perceived(step)
    assert seen[-1][0] == pytest.approx(3.2, abs=1e-4) and seen[-1][1] == pytest.approx(math.pi / 2, abs=1e-4)
    assert agent.path is None  # no A*: the paper hands the polar goal to the planner


def test_nan_in_the_policy_is_an_error_naming_the_step(open_room):
    net = policy()
    with torch.no_grad():
        for p in net.parameters():
            p.fill_(float("nan"))
    agent = build_beyond_agent(CFG, BeyondAgentConfig(target_handover=False), "gt", "greedy", net)
    with pytest.raises(FloatingPointError, match=r"global policy at step 13 \(decision 1\): .*non-finite"):
        run(agent, open_room, steps=20)


def test_a_policy_of_the_other_decoding_or_crop_is_refused():
    with pytest.raises(ValueError, match="a polar policy cannot drive a cartesian agent"):
        build_beyond_agent(CFG, BeyondAgentConfig(decoding="cartesian"), "gt", "greedy", policy("polar"))
    with pytest.raises(ValueError, match="128-cell crops"):
        build_beyond_agent(CFG, BeyondAgentConfig(), "gt", "greedy", GlobalPolicyNet(GlobalPolicyConfig(crop=128)))


def test_handover_goes_to_the_mapped_target_and_stops_there(open_room):
    agent = build_beyond_agent(CFG, BeyondAgentConfig(target_handover=True), "gt", "greedy", policy())
    actions, info = run(agent, open_room, steps=200, start=(4.0, 4.0))
    assert info["success"] == 1.0 and actions[-1] == STOP
    assert agent.handing_over and agent.debug_state()["gaussian"] is None  # no policy goal is drawn then


def test_beyond_without_shipped_weights_says_how_to_train_them(monkeypatch, tmp_path):
    from beyond.agents import factory
    from beyond.policies import global_policy_weights as w

    monkeypatch.setitem(w.SHIPPED_POLICY, "polar", tmp_path / "missing.pt")
    factory.cached_global_policy.cache_clear()
    with pytest.raises(FileNotFoundError, match="beyond train-policy --decoding polar"):
        build_agent("beyond-polar", env=CFG)
    factory.cached_global_policy.cache_clear()


def test_bench_agent_accounts_for_its_stages():
    from beyond.agents.bench import STAGES, bench_agent

    r = bench_agent(steps=30, perception="gt", local_planner="greedy")  # past the 12-step look around
    stages = r["stages_ms_per_step"]
    assert set(stages) == set(STAGES) and r["steps"] == 30
    assert stages["map"] > 0 and stages["policy"] > 0 and stages["astar"] > 0 and stages["planner"] > 0
    assert sum(stages.values()) <= r["ms_per_step"] and r["other_ms_per_step"] >= 0
    assert r["steps_per_s"] == pytest.approx(1e3 / r["ms_per_step"])


def _perceived(open_room, config):
    """A policy-less BEyond agent that has perceived the open room's first frame, and that step."""
    agent = build_beyond_agent(CFG, config, "gt", "greedy", None)
    env = ObjectNavEnv(CFG, dataset=open_room(), scene_dir=open_room.scene_dir)
    agent.reset()
    obs, _ = env.reset()
    return agent, agent.perceive(obs)


def test_the_surroundings_of_a_goal_it_cannot_reach_count_as_explored(open_room):
    """At the end of a path that stops 1.5 m short of the policy's goal: after give_up_steps
    steps there the cells round the goal count as explored in the policy's input (no frontier
    there), not in the map's own explored plane; a step off the path's end restarts the count."""
    from beyond.policies.global_policy import EXPLORED_CHANNEL, policy_input

    agent, step = _perceived(open_room, BeyondAgentConfig(target_handover=False, give_up_steps=4))
    r, c = agent.map.agent_cell()
    goal = (r - 30, c)  # 1.5 m ahead
    agent.goal_selector.goal_point = agent.map.cell_to_episodic(*goal)
    agent.global_goal = goal
    agent.path = np.array([(r - 1, c), (r, c)])  # A* stopped where the agent stands
    for _ in range(3):
        agent._count_unreachable_goal(step)
    agent.path = np.array([(r, c), (r - 10, c)])  # a way on: the count starts again
    agent._count_unreachable_goal(step)
    agent.path = np.array([(r, c)])
    for _ in range(3):
        agent._count_unreachable_goal(step)
    assert agent.give_ups == 0 and agent.given_up is None
    agent._count_unreachable_goal(step)
    assert agent.give_ups == 1
    mask = agent._aligned_given_up()
    assert mask[goal] and mask[r - 30 + 11, c] and not mask[r - 30 + 13, c] and not mask[r, c]  # 0.6 m round it
    plain = policy_input(agent.map, 0, agent.policy_config)[EXPLORED_CHANNEL]
    given = agent.policy_observation(0)["map"][EXPLORED_CHANNEL]
    assert (given >= plain).all() and (given > plain).any()
    agent.map._shift(7, -5)  # the mask moves with the map's contents
    assert agent._aligned_given_up()[goal[0] + 7, goal[1] - 5]
    with pytest.raises(ValueError, match="give_up_steps"):
        BeyondAgentConfig(give_up_steps=0)


def _flipping_run(open_room, config, steps=90):
    """The agent in the open room driven by decisions that flip between 3 m ahead and 3 m behind
    (in the room's frame) every time it asks; returns the agent and its furthest distance from
    the start."""
    agent = build_beyond_agent(CFG, config, "gt", "greedy", None)
    env = ObjectNavEnv(CFG, dataset=open_room(start_xz=(6.0, 6.0)), scene_dir=open_room.scene_dir)
    agent.reset()
    obs, _ = env.reset()
    start = np.asarray(obs["gps"], dtype=np.float64)
    flips, furthest = 0, 0.0
    for _ in range(steps):
        step = agent.perceive(obs)
        if agent.wants_decision and agent.steps > agent.config.initial_turns:  # past the look around
            ahead = 3.0 if flips % 2 == 0 else -3.0
            agent.goal_selector.goal_point = (float(start[0] + ahead), float(start[1]))
            agent.decided_at, agent.goal_done = agent.steps, False
            agent.decisions += 1
            flips += 1
        obs, _, term, trunc, _ = env.step(agent.act_perceived(step)["action"])
        furthest = max(furthest, float(np.hypot(*(np.asarray(obs["gps"]) - start))))
        if term or trunc:
            break
    return agent, furthest


def test_a_stall_between_flipping_goals_commits_to_one(open_room):
    """Decisions flipping between two goals on opposite sides keep the agent turning on the spot;
    with the stall rule it keeps one goal for commit_steps and gets away from the start."""
    stuck, stuck_far = _flipping_run(open_room, BeyondAgentConfig(target_handover=False, stall_steps=0))
    assert stuck.stalls == 0 and stuck_far < 0.75  # every decision turns it round
    agent, far = _flipping_run(open_room, BeyondAgentConfig(target_handover=False, stall_steps=20,
                                                            commit_steps=20, stall_goal="policy"))
    assert agent.stalls >= 1 and far > 2.0
    assert agent.decisions < stuck.decisions
    for bad in ({"stall_steps": -1}, {"commit_steps": 1.5}, {"stall_distance": 0.0}, {"stall_goal": "nearest"}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            BeyondAgentConfig(**bad)


def test_a_stall_can_hand_the_goal_to_the_nearest_frontier(open_room):
    """With stall_goal "frontier" a stall sets the flipping decisions aside: the frontier
    selector's goal leads for commit_steps steps, and no decision is taken meanwhile."""
    config = BeyondAgentConfig(target_handover=False, stall_steps=20, commit_steps=20, stall_goal="frontier")
    agent = build_beyond_agent(CFG, config, "gt", "greedy", None)
    env = ObjectNavEnv(CFG, dataset=open_room(start_xz=(6.0, 6.0)), scene_dir=open_room.scene_dir)
    agent.reset()
    obs, _ = env.reset()
    start = np.asarray(obs["gps"], dtype=np.float64)
    flips, during = 0, []
    for _ in range(90):
        step = agent.perceive(obs)
        if agent.wants_decision and agent.steps > agent.config.initial_turns:
            agent.goal_selector.goal_point = (float(start[0] + (3.0 if flips % 2 == 0 else -3.0)), float(start[1]))
            agent.decided_at, agent.goal_done = agent.steps, False
            agent.goal_selector.use_frontier = False  # as a fresh decision (set_goal) does
            flips += 1
        if agent.stalls and agent.steps < agent._committed_until:
            during.append((agent.goal_selector.use_frontier, agent.wants_decision))
        obs, _, term, trunc, _ = env.step(agent.act_perceived(step)["action"])
        if term or trunc:
            break
    assert agent.stalls >= 1 and during
    frontier_led = [use for use, wants in during if not wants]
    assert frontier_led and all(frontier_led)  # while committed, the frontier's goal leads


def test_a_near_goal_the_path_stops_short_of_is_given_up_too(open_room):
    """A goal 0.4 m away (within goal_reached) that the path ends 0.3 m short of counts toward
    the give-up; one the path reaches does not."""
    agent, step = _perceived(open_room, BeyondAgentConfig(target_handover=False, give_up_steps=3))
    r, c = agent.map.agent_cell()
    reached = (r - 8, c)  # 0.4 m ahead, the path's end
    agent.goal_selector.goal_point = agent.map.cell_to_episodic(*reached)
    agent.global_goal = reached
    agent.path = np.array([(r, c), (r - 2, c)])  # ends 2 cells on: the agent is at its end...
    agent.global_goal = (r - 2, c)  # ... and so is the goal: reached
    for _ in range(5):
        agent._count_unreachable_goal(step)
    assert agent.give_ups == 0
    agent.global_goal = reached  # 0.3 m past the path's end, 0.4 m from the agent
    for _ in range(3):
        agent._count_unreachable_goal(step)
    assert agent.give_ups == 1 and agent._aligned_given_up()[reached]
    with pytest.raises(ValueError, match="give_up_gap"):
        BeyondAgentConfig(give_up_gap=0.0)


@pytest.mark.parametrize("fallback", [False, True])
def test_a_decision_at_the_agents_feet_goes_to_the_nearest_frontier(open_room, fallback):
    """A policy whose goal is always the agent's own cell (the crop's centre): A* plans to where
    the agent stands; with the frontier fallback it plans to frontier cells metres away."""
    agent = build_beyond_agent(CFG, BeyondAgentConfig(target_handover=False, frontier_fallback=fallback), "gt",
                               "greedy", policy(goal=[0.0, 0.0]))
    env = ObjectNavEnv(CFG, dataset=open_room(start_xz=(9.0, 9.0)), scene_dir=open_room.scene_dir)
    agent.reset()
    obs, _ = env.reset()
    goal_distances = []  # cells from the agent to the goal A* planned to, on navigation steps
    for _ in range(40):
        obs, _, term, trunc, _ = env.step(agent.act(obs)["action"])
        if agent.last_behaviour == "navigate" and agent.global_goal is not None:
            a = agent.map.agent_cell()
            goal_distances.append(math.hypot(agent.global_goal[0] - a[0], agent.global_goal[1] - a[1]))
        if term or trunc:
            break
    assert len(goal_distances) >= 20
    if fallback:
        assert agent.frontier_fallbacks == len(goal_distances) and min(goal_distances) > 10
    else:
        assert agent.frontier_fallbacks == 0 and max(goal_distances) <= 8


@pytest.mark.parametrize("decoding", ["cartesian", "polar"])
def test_debug_state_shows_every_decision_and_the_gaussian(open_room, decoding):
    net = policy(decoding, goal=[0.8, -0.4])
    agent = build_beyond_agent(CFG, BeyondAgentConfig(decoding=decoding, target_handover=False), "gt", "greedy", net)
    run(agent, open_room, steps=20)
    state = agent.debug_state()
    history = state["goal_history"]
    assert len(history) == agent.decisions >= 5
    assert [age for _, _, age in history] == sorted((age for _, _, age in history), reverse=True)  # oldest first
    assert history[-1][2] <= 1
    g = state["gaussian"]
    assert len(g["contour"]) == 32
    # a deterministic policy's goal is the Gaussian's mean (to the cell: Cartesian goals are rounded)
    assert max(abs(a - b) for a, b in zip(g["mean"], state["policy_goal"])) <= 1
    # the 1-sigma ellipse surrounds the mean: its cells lie on both sides of it on both axes
    rows, cols = zip(*g["contour"])
    assert min(rows) < g["mean"][0] < max(rows) and min(cols) < g["mean"][1] < max(cols)


def test_sampled_goals_follow_the_agent_seed(open_room):
    def goals(seed):
        agent = build_beyond_agent(CFG, BeyondAgentConfig(target_handover=False, deterministic=False), "gt", "greedy",
                                   policy(), seed=seed)
        run(agent, open_room, steps=16)
        return [tuple(round(v, 9) for v in h[:2]) for h in agent.goal_history]

    torch.manual_seed(1)
    a = goals(3)
    torch.manual_seed(2)  # the global random state does not matter
    assert goals(3) == a and goals(4) != a
