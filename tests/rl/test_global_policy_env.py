"""The global policy's training environment: the paper's reward term by term, K-step aggregation,
the observation (no privileged input) and the replay that resumes it exactly."""

import numpy as np
import pytest

from beyond.agents.beyond_agent import BeyondAgentConfig
from beyond.agents.factory import build_beyond_agent
from beyond.rl.global_policy_env import GlobalPolicyEnv, PaperReward, paper_reward
from beyond.sim.config import EnvConfig, SensorConfig

CFG = EnvConfig(sensor=SensorConfig(width=64, height=48))


def test_each_reward_term_on_a_scripted_step():
    r = PaperReward()
    assert paper_reward(3.0, 3.0, False, False) == pytest.approx(-1e-4)  # slack only
    assert paper_reward(3.0, 3.0, False, True) == pytest.approx(-1e-4 + 1e-3)  # the planner agrees with the oracle
    assert paper_reward(3.0, 2.75, False, False) == pytest.approx(-1e-4 + 0.25)  # progress
    assert paper_reward(3.0, 3.25, False, False) == pytest.approx(-1e-4 - 0.25)  # moving away costs as much
    assert paper_reward(0.1, 0.05, True, True) == pytest.approx(-1e-4 + 1e-3 + 0.05 + 2.5)  # success
    assert paper_reward(3.0, 3.0, False, True, PaperReward(agreement=0.0)) == pytest.approx(r.slack)  # the ablation


def make_env(open_room, start=(10.0, 10.0), yaw=0.0, interval=5, handover=False, reward=PaperReward(),
             teacher="frontier"):
    cfg = BeyondAgentConfig(decision_interval=interval, target_handover=handover)
    return GlobalPolicyEnv(CFG, open_room(start_xz=start, yaw=yaw),
                           lambda: build_beyond_agent(CFG, cfg, "gt", "greedy"), shuffle=False, reward=reward,
                           scene_dir=open_room.scene_dir, teacher=teacher)


def test_one_step_is_one_decision_over_k_simulator_steps(open_room):
    env = make_env(open_room, interval=5)
    obs, _ = env.reset()
    assert set(obs) == {"map", "objectgoal", "compass"}  # no geodesic distance, no oracle action
    assert env.observation_space.contains(obs)
    assert env.agent.steps == env.agent.config.initial_turns + 1  # the look around ran inside reset
    start_steps = env.task.num_steps
    total = 0.0
    for _ in range(3):
        obs, reward, term, trunc, info = env.step(np.array([0.0, 0.0]))  # the goal at the crop's centre-ish
        assert 1 <= info["sim_steps"] <= 5
        terms = info["reward_slack"] + info["reward_agreement"] + info["reward_progress"] + info["reward_success"]
        assert reward == pytest.approx(terms)
        assert info["reward_slack"] == pytest.approx(-1e-4 * info["sim_steps"])
        total += info["sim_steps"]
        if term or trunc:
            break
    assert env.task.num_steps - start_steps == total


def test_progress_and_agreement_reward_a_goal_toward_the_target(open_room):
    # The agent starts at (10, 10) facing -z; the bed is in the far corner near (1, 1), which is
    # forward-left: the crop's top-left (y -> 0). A goal 1.5 m behind-right of the start, at
    # world (11.5, 11.5), is crop cell (128 + 30, 128 + 30): y = 158 / 255, u = logit(y).
    u_away = np.log(158 / 97)
    runs = {}
    for name, u in (("toward", [-2.0, -2.0]), ("away", [u_away, u_away])):
        env = make_env(open_room, interval=20)
        env.reset()
        _, _, _, _, info = env.step(np.array(u))
        runs[name] = info
    assert runs["toward"]["reward_progress"] > 2.0  # 20 steps of 0.25 m, most of them forward
    assert runs["away"]["reward_progress"] < -1.0
    assert runs["toward"]["planner_agreements"] > 10 > runs["away"]["planner_agreements"]
    for info in runs.values():
        assert info["reward_agreement"] == pytest.approx(1e-3 * info["planner_agreements"])


def test_an_undefined_distance_adds_no_progress_and_no_nan(open_room):
    env = make_env(open_room, interval=6)
    env.reset()
    start = env.task.distance_to_goal()
    real_step = env.env.step
    calls = []

    def step(action):  # the 2nd and 3rd steps read inf, as off the navigable grid
        obs, r, term, trunc, info = real_step(action)
        calls.append(info["distance_to_goal"])
        if len(calls) in (2, 3):
            info = dict(info, distance_to_goal=float("inf"))
        return obs, r, term, trunc, info

    env.env.step = step
    _, reward, _, _, info = env.step(np.array([-2.0, -2.0]))
    assert np.isfinite(reward) and info["sim_steps"] == len(calls) >= 4
    # the progress telescopes over the defined distances: start minus the last one
    assert info["reward_progress"] == pytest.approx(start - calls[-1])


def test_handover_steps_belong_to_the_last_decision(open_room):
    # From (10, 10) the bed (near (1, 1), forward-left) is not mapped in the look around; goals toward
    # it map it, and from then on the mapped target leads: no decision is asked until the end.
    env = make_env(open_room, start=(10.0, 10.0), yaw=0.0, interval=1, handover=True)
    env.reset()
    steps = 0
    for _ in range(200):
        decisions = env.agent.decisions
        _, reward, term, trunc, info = env.step(np.array([-2.0, -2.0]))
        steps += 1
        assert env.agent.decisions == decisions + 1  # one decision per RL step, none while handing over
        if term or trunc:
            break
    assert term and info["success"] == 1.0 and info["reward_success"] == pytest.approx(2.5)
    assert info["sim_steps"] > 1  # the hand-over's steps belong to the decision before it
    # with the target mapped from the start, no episode asks for a decision: a named error, no hang
    never = make_env(open_room, start=(4.0, 4.0), yaw=0.0, interval=1, handover=True)
    with pytest.raises(ValueError, match="asked for a decision"):
        never.reset()


def test_training_decides_at_the_steps_the_deployed_agent_does(open_room):
    """The same policy drives the deployed agent and the training env over one episode: the same
    decisions at the same steps (the recoveries, camera moves and the stop rule's steps ask none)."""
    import torch

    from beyond.agents.base import run_episode
    from beyond.policies.global_policy import GlobalPolicyConfig, GlobalPolicyNet
    from beyond.sim.env import ObjectNavEnv

    torch.manual_seed(3)
    net = GlobalPolicyNet(GlobalPolicyConfig(head="spatial")).eval()
    cfg = BeyondAgentConfig(decision_interval=2, target_handover=True)
    sensor_cfg = EnvConfig(sensor=SensorConfig(width=64, height=48, semantic_category=True))
    deployed = build_beyond_agent(sensor_cfg, cfg, "gt", "greedy", net)
    sim = ObjectNavEnv(sensor_cfg, dataset=open_room(start_xz=(10.0, 10.0)), scene_dir=open_room.scene_dir)
    run_episode(deployed, sim, 0)

    env = GlobalPolicyEnv(CFG, open_room(start_xz=(10.0, 10.0)), lambda: build_beyond_agent(CFG, cfg, "gt", "greedy"),
                          shuffle=False, scene_dir=open_room.scene_dir)
    obs, _ = env.reset()
    hidden, mask = net.initial_hidden(1), torch.zeros(1)
    done = False
    while not done:
        tens = {"map": torch.from_numpy(obs["map"])[None], "objectgoal": torch.from_numpy(obs["objectgoal"]),
                "compass": torch.from_numpy(obs["compass"])}
        u, _, _, hidden = net.sample(tens, hidden, mask, deterministic=True)
        mask = torch.ones(1)
        obs, _, term, trunc, _ = env.step(u[0].numpy())
        done = term or trunc
    assert deployed.decisions > 3 and env.agent.decisions == deployed.decisions
    assert [h[2] for h in env.agent.goal_history] == [h[2] for h in deployed.goal_history]  # the same steps
    assert env.task.num_steps == sim.task.num_steps and env.agent.steps == deployed.steps


def test_replay_restores_the_agent_and_the_simulator_exactly(open_room):
    a = make_env(open_room, interval=4)
    a.reset()
    rng = np.random.default_rng(0)
    for _ in range(3):
        a.step(rng.normal(size=2))
    state = a.get_state()
    b = make_env(open_room, interval=4)
    b.reset()
    obs_b = b.set_state(state)
    assert np.array_equal(obs_b["map"], a.agent.policy_observation(a._step.target)["map"])
    assert np.array_equal(b.agent.map.grid, a.agent.map.grid) and b.task.num_steps == a.task.num_steps
    u = rng.normal(size=2)
    ra, rb = a.step(u), b.step(u)
    assert ra[1] == rb[1] and np.array_equal(ra[0]["map"], rb[0]["map"])


def test_bad_actions_are_refused(open_room):
    env = make_env(open_room)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2))
    env.reset()
    with pytest.raises(ValueError, match="2 finite numbers"):
        env.step(np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="2 finite numbers"):
        env.step(np.zeros(3))


def test_the_frontier_teacher_points_at_the_mapped_target(open_room):
    # From (4, 4) the bed (corner near (1, 1)) is mapped during the look around: the teacher's goal
    # is a bed cell, forward-left of the start (the crop's top-left quarter).
    env = make_env(open_room, start=(4.0, 4.0), handover=False)
    env.reset()
    u = env.teacher_action()
    y = 1.0 / (1.0 + np.exp(-u))
    assert u.shape == (2,) and np.all(y < 0.5)
    m = env.agent.map
    r, c = m.agent_cell()
    cell = (r - 128 + round(y[0] * 255), c - 128 + round(y[1] * 255))
    from beyond.mapping.semantic_map import category_channel

    bed = m.grid[category_channel(env._step.target)]
    near = bed[cell[0] - 2:cell[0] + 3, cell[1] - 2:cell[1] + 3]
    assert near.any()


@pytest.mark.parametrize("teacher", ["frontier", "oracle"])
def test_a_resume_inside_behaviour_cloning_restores_the_teacher(open_room, teacher):
    """The teacher is asked before every decision while cloning; its selector remembers where the
    agent has been, so a resumed env must give the labels an uninterrupted one gives."""
    def run(env, decisions, labels):
        for _ in range(decisions):
            u = env.teacher_action()
            labels.append(u.copy())
            _, _, term, trunc, _ = env.step(u)
            assert not (term or trunc)

    a = make_env(open_room, interval=3, teacher=teacher)
    a.reset()
    straight = []
    run(a, 5, straight)
    state = a.get_state()
    assert state["teacher_calls"] == [1] * 5
    run(a, 4, straight)
    b = make_env(open_room, interval=3, teacher=teacher)
    b.reset()
    b.set_state(state)
    resumed = []
    run(b, 4, resumed)
    assert all(np.array_equal(x, y) for x, y in zip(straight[5:], resumed))


def test_episodes_that_end_in_the_look_around_are_counted(open_room):
    env = make_env(open_room)
    real, calls = env.env.step, []

    def step(action):  # the first episode ends on its 2nd step, inside the look around, a success
        obs, r, term, trunc, info = real(action)
        calls.append(action)
        if len(calls) == 2:
            return obs, r, True, False, {**info, "success": 1.0, "spl": 0.5}
        return obs, r, term, trunc, info

    env.env.step = step
    env.reset()  # skips that episode and starts the next
    state = env.get_state()
    _, _, _, _, info = env.step(np.zeros(2))
    assert (info["look_around_episodes"], info["look_around_success"], info["look_around_spl"]) == (1, 1.0, 0.5)
    _, _, _, _, info = env.step(np.zeros(2))
    assert info["look_around_episodes"] == 0  # counted once
    assert state["look_around_ended"] == [{"success": 1.0, "spl": 0.5}]  # a resume keeps the count


def test_the_oracle_teacher_reads_the_episode_s_ground_truth(open_room):
    from beyond.agents.frontier_oracle import OracleInformedSelector

    env = make_env(open_room, start=(10.0, 10.0), teacher="oracle")
    env.reset()
    u = env.teacher_action()
    assert u.shape == (2,) and np.all(np.isfinite(u))
    assert isinstance(env._teacher, OracleInformedSelector) and env._teacher._task is env.task
    with pytest.raises(ValueError, match="teacher must be one of frontier, oracle"):
        make_env(open_room, teacher="human")
