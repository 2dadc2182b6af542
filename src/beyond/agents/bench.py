"""``beyond bench agent``: steps/s of the whole BEyond agent on one core, and each stage's share.

The agent (learned segmentation and the learned planner by default, a new goal every step as in
the paper) acts on the 640 x 480 frames of generated val episodes; only ``agent.act`` is timed,
not the simulator. Stages (``ModularAgent.stage_seconds``): segmentation, map, stop rule, goal
selection (the hand-over's mapped-target search), policy (crop, pooling and network), A* (inflation,
search and local goal), planner (the local controller). One torch thread.
"""

from __future__ import annotations

import time
from dataclasses import replace

import torch

STAGES = ("segmentation", "map", "stop_rule", "goal_selection", "policy", "astar", "planner")


def bench_agent(steps: int = 300, decoding: str = "cartesian", perception: str = "learned",
                local_planner: str = "learned", decision_interval: int = 1, config=None) -> dict:
    """The BEyond agent of ``decoding`` with ``config`` (an ``AgentConfig``: its weights and
    options; default: the shipped weights with ``perception``, ``local_planner`` and
    ``decision_interval``)."""
    from beyond.agents.factory import AgentConfig, agent_record, build_agent
    from beyond.sim.config import EnvConfig, EpisodeConfig
    from beyond.sim.env import ObjectNavEnv
    from beyond.sim.episodes import generate_dataset

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        if config is None:
            config = AgentConfig(decision_interval=decision_interval).with_kinds(perception, local_planner)
        name = "beyond" if decoding == "cartesian" else "beyond-polar"
        record = agent_record(name, config)
        env_cfg = EnvConfig()
        agent = build_agent(name, 0, env_cfg, config)
        dataset = generate_dataset(EpisodeConfig(split="val", num_scenes=2, episodes_per_scene=3), progress=False)
        sensors = {"semantic_category": True} if "semantic_category" in agent.required_sensors else {}
        env = ObjectNavEnv(replace(env_cfg, sensor=replace(env_cfg.sensor, **sensors)), dataset=dataset)
        agent_seconds, done_steps, episode = 0.0, 0, 0
        warmup = 5
        while done_steps < steps + warmup:
            agent.reset()
            obs, _ = env.reset(options={"episode_index": episode % len(dataset.episodes)})
            episode += 1
            done = False
            while not done and done_steps < steps + warmup:
                if done_steps == warmup:  # numba compilation and first calls out of the figures
                    agent.stage_seconds.clear()
                    agent_seconds = 0.0
                t = time.perf_counter()
                action = agent.act(obs)["action"]
                agent_seconds += time.perf_counter() - t
                done_steps += 1
                obs, _, term, trunc, _ = env.step(action)
                done = term or trunc
        ms = {k: 1e3 * agent.stage_seconds.get(k, 0.0) / steps for k in STAGES}
        return {"steps_per_s": steps / agent_seconds, "ms_per_step": 1e3 * agent_seconds / steps,
                "stages_ms_per_step": ms, "other_ms_per_step": 1e3 * agent_seconds / steps - sum(ms.values()),
                "steps": steps, "decoding": decoding, "agent": record["label"],
                "perception": record["config"]["perception"]["kind"],
                "local_planner": record["config"]["local_planner"]["kind"],
                "decision_interval": record["config"]["decision_interval"],
                "resolution": [env_cfg.sensor.width, env_cfg.sensor.height],
                "weights": {part: w["weights"] for part, w in record["weights"].items()}, "threads": 1}
    finally:
        torch.set_num_threads(threads)
