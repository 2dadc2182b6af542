"""`beyond bench planner`: milliseconds per step of the local planner at batch 1 on one core.

What the agent pays per step: the 640 x 480 RGB-D frame area-averaged to the network's input,
the CNN, the GRU and the actor (``LearnedPlanner.act``). Random frames: the cost does not depend
on the content. Runs on one torch thread; medians over ``repeats`` calls after a warm-up.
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
