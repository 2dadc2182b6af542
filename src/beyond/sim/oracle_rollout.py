"""Running the ground-truth greedy oracle through the environment (its proof of correctness)."""

from __future__ import annotations

import time

import numpy as np
from tqdm import tqdm

from beyond.sim.oracle import GreedyOracle


def oracle_for(task) -> GreedyOracle:
    """The greedy oracle of the task's current episode (reads ground truth: named as such)."""
    a = task.assets
    return GreedyOracle(a.compiled, a.navgrid, task.goal_field, goal_radius=task.config.task.success_distance,
                        step=task.config.task.forward_step, turn_deg=task.config.task.turn_angle)


def run_oracle_episode(env, index: int, on_step=None) -> dict:
    """One episode of the oracle acting in ``env`` (an ObjectNavEnv); returns its final info."""
    obs, info = env.reset(options={"episode_index": index})
    oracle = oracle_for(env.task)
    t0 = time.perf_counter()
    done = False
    while not done:
        s = env.task.agent_state
        action = oracle.act(s.position[0], s.position[2], s.yaw)
        obs, _, terminated, truncated, info = env.step(action)
        if on_step is not None:
            on_step(obs, info)
        done = terminated or truncated
    info = dict(info)
    info["time_s"] = time.perf_counter() - t0
    return info


def run_oracle(env, indices=None, progress: bool = True) -> list[dict]:
    indices = range(len(env.dataset.episodes)) if indices is None else indices
    return [run_oracle_episode(env, int(k)) for k in tqdm(list(indices), desc="oracle", disable=not progress, unit="ep")]


def summarize(results: list[dict]) -> dict:
    keys = ("success", "spl", "softspl", "distance_to_goal", "num_steps", "num_collisions")
    return {"episodes": len(results), **{k: float(np.mean([r[k] for r in results])) for k in keys}}
