"""`beyond bench planner` / `beyond bench policy`: milliseconds per step at batch 1 on one core.

Planner: what the agent pays per step: the 640 x 480 RGB-D frame area-averaged to the network's
input, the CNN, the GRU and the actor (``LearnedPlanner.act``). Random frames: the cost does not
depend on the content.

Policy: the global policy's ``policy_input`` (crop, pool, target plane) on a default 512-cell map
with random content, then a deterministic batch-1 ``sample``. Both run on one torch thread; medians
over ``repeats`` calls after a warm-up.
"""

from __future__ import annotations

import statistics
import time

import numpy as np
import torch


def bench_planner(repeats: int = 200, width: int = 640, height: int = 480, weights: str | None = None) -> dict:
    from beyond.policies.local_planner import LearnedPlanner
    from beyond.policies.planner_net import PlannerNet
    from beyond.policies.planner_weights import SHIPPED_PLANNER

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        shipped = weights is None and SHIPPED_PLANNER.is_file()
        planner = LearnedPlanner(weights=weights) if (weights or shipped) else LearnedPlanner(model=PlannerNet())
        rng = np.random.default_rng(0)
        obs = {"rgb": rng.integers(0, 256, (height, width, 3), dtype=np.uint8),
               "depth": rng.random((height, width, 1), dtype=np.float32)}
        goal = np.array([2.0, 0.3], dtype=np.float32)
        for _ in range(10):
            planner.act(goal, obs)
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            planner.act(goal, obs)
            times.append(time.perf_counter() - t)
        params = sum(p.numel() for p in planner.model.parameters())
        return {"ms_per_step": 1e3 * statistics.median(times), "ms_p90": 1e3 * float(np.percentile(times, 90)),
                "resolution": [width, height], "network_input": list(planner.model.config.input_size[::-1]),
                "parameters": int(params), "threads": 1, "repeats": int(repeats),
                "weights": "shipped" if shipped else (weights or "untrained")}
    finally:
        torch.set_num_threads(threads)


def bench_policy(repeats: int = 200, decoding: str = "cartesian", weights: str | None = None) -> dict:
    """Per step: ``ms_input`` (policy_input), ``ms_network`` (sample), ``ms_per_step`` (both)."""
    from beyond.mapping.semantic_map import MapConfig, SemanticMap
    from beyond.policies.global_policy import INPUT_CHANNELS, GlobalPolicyConfig, GlobalPolicyNet, policy_input
    from beyond.policies.global_policy_weights import SHIPPED_POLICY, load_global_policy

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        map_cfg = MapConfig()
        shipped = weights is None and SHIPPED_POLICY[decoding].is_file()
        if weights == "prior":
            from beyond.policies.global_policy_weights import untrained_global_policy

            model = untrained_global_policy(decoding)
        elif weights or shipped:
            model, _ = load_global_policy(weights, decoding=decoding, crop=map_cfg.crop)
        else:
            model = GlobalPolicyNet(GlobalPolicyConfig(decoding=decoding, crop=map_cfg.crop)).eval()
        rng = np.random.default_rng(0)
        smap = SemanticMap(map_cfg)
        smap.grid[...] = rng.random(smap.grid.shape) < 0.03
        smap.explored[...] = rng.random(smap.explored.shape) < 0.3
        hidden, masks = model.initial_hidden(1), torch.ones(1)
        goal, compass = torch.tensor([3]), torch.tensor([0.4])

        def step():
            t0 = time.perf_counter()
            x = policy_input(smap, 3, model.config)
            t1 = time.perf_counter()
            obs = {"map": torch.from_numpy(x)[None], "objectgoal": goal, "compass": compass}
            model.sample(obs, hidden, masks, deterministic=True)
            return t1 - t0, time.perf_counter() - t1

        for _ in range(10):
            step()
        t_in, t_net = np.array([step() for _ in range(repeats)]).T
        total = t_in + t_net
        params = sum(p.numel() for p in model.parameters())
        side = model.config.input_side
        return {"ms_per_step": 1e3 * float(np.median(total)), "ms_input": 1e3 * float(np.median(t_in)),
                "ms_network": 1e3 * float(np.median(t_net)), "ms_p90": 1e3 * float(np.percentile(total, 90)),
                "decoding": decoding, "map": [map_cfg.size, map_cfg.crop],
                "network_input": [INPUT_CHANNELS, side, side],
                "parameters": int(params), "threads": 1, "repeats": int(repeats),
                "weights": "shipped" if shipped else (str(weights) if weights else "untrained")}
    finally:
        torch.set_num_threads(threads)
